"""What importing the package and starting the command imports (issue 13: lazy imports).

Each check runs in a fresh interpreter and looks at ``sys.modules``: ``import
citymesh_seg``, the command's parser and every ``--help`` import none of the heavy
libraries (not even numpy), ``citymesh-seg info`` none of the segmentation, GIS
writer, plotting, point-cloud or cluster ones. The public names still resolve, and
the method registry lists its methods without importing them.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import citymesh_seg
from citymesh_seg.segment import SEGMENTERS, Segmenter, available_methods, get_segmenter, register
from citymesh_seg.segment.base import Int
from citymesh_seg.segment.registry import BUILTIN

#: none of these is imported by ``import citymesh_seg`` or by the command's --help
STARTUP_FREE = (
    "numpy",
    "scipy",
    "sklearn",
    "pyproj",
    "shapely",
    "geopandas",
    "pyogrio",
    "pandas",
    "matplotlib",
    "open3d",
    "dask",
    "lxml",
    "collada",
)
#: nor these by ``citymesh-seg info`` (reading needs numpy, pyproj, lxml; Collada pycollada)
INFO_FREE = ("scipy", "sklearn", "shapely", "geopandas", "pyogrio", "pandas", "matplotlib", "open3d", "dask", "pyamg")
METHOD_MODULES = tuple(target.partition(":")[0] for target in BUILTIN.values())

REPORT = "import json, sys; print(json.dumps(sorted(sys.modules)))"


def loaded_after(code: str, *args: str) -> set[str]:
    """The modules in ``sys.modules`` after ``code`` ran in a fresh interpreter (top-level
    names and the full dotted names)."""
    done = subprocess.run(
        [sys.executable, "-c", f"{code}\n{REPORT}", *args], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    names = json.loads(done.stdout.splitlines()[-1])
    return set(names) | {n.split(".")[0] for n in names}


def test_import_package_is_light():
    assert not loaded_after("import citymesh_seg").intersection(STARTUP_FREE)


@pytest.mark.parametrize("argv", [[], ["info"], ["segment"], ["sample-data"]], ids=lambda a: " ".join(a) or "top")
def test_help_imports_nothing_heavy(argv):
    code = (
        "import contextlib, io, sys, citymesh_seg.cli as cli\n"
        "cli.build_parser()\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        f"    cli.main({argv + ['--help']!r})"
    )
    loaded = loaded_after(code)
    assert not loaded.intersection(STARTUP_FREE)
    assert not loaded.intersection(METHOD_MODULES)  # the method choices come from the registry's table


@pytest.mark.parametrize("name", ["neighbourhood.gml", "neighbourhood.city.json", "neighbourhood.dae"])
def test_info_imports_no_segmentation_or_gis_library(sample_dir, name):
    code = (
        "import contextlib, io, sys, citymesh_seg.cli as cli\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert cli.main(['info', sys.argv[1]]) == 0"
    )
    loaded = loaded_after(code, str(sample_dir / name))
    assert not loaded.intersection(INFO_FREE)
    assert "numpy" in loaded and "citymesh_seg.info" in loaded  # it did read
    assert not loaded.intersection(METHOD_MODULES + ("citymesh_seg.api", "citymesh_seg.io.vector"))


def test_every_public_name_resolves():
    code = (
        "import citymesh_seg as cms\n"
        "import citymesh_seg.pipeline, citymesh_seg.normalize  # submodules named like functions\n"
        "from citymesh_seg import *\n"
        "assert callable(cms.classify) and callable(cms.normalize), (cms.classify, cms.normalize)\n"
        "missing = [n for n in cms.__all__ if getattr(cms, n, None) is None]\n"
        "assert not missing, missing\n"
        "assert set(cms.__all__) <= set(dir(cms)) and 'georef' in dir(cms)\n"
        "assert cms.georef.as_crs and cms.io.read is cms.read and cms.segment.get_segmenter is cms.get_segmenter"
    )
    loaded_after(code)
    for name in citymesh_seg.__all__:
        assert getattr(citymesh_seg, name) is not None
    with pytest.raises(AttributeError):
        citymesh_seg.no_such_name  # noqa: B018
    assert not hasattr(citymesh_seg, "a.b")


def test_registry_lists_without_importing():
    code = (
        "from citymesh_seg.segment import SEGMENTERS, available_methods\n"
        "names = available_methods()\n"
        "assert names == tuple(sorted(SEGMENTERS)) and 'planar' in SEGMENTERS and len(SEGMENTERS) >= 4, names"
    )
    assert not loaded_after(code).intersection(METHOD_MODULES + ("numpy",))


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_builtin_table_names_the_registered_classes(name):
    cls = SEGMENTERS[name]
    assert f"{cls.__module__}:{cls.__qualname__}" == BUILTIN[name]
    assert cls.name == name and name in available_methods()


def test_registering_at_run_time():
    @register("test-one-segment")
    class OneSegment(Segmenter):
        parameters = {"n_segments": Int(1)}

        def __init__(self, *, n_segments=1):
            self.n_segments = n_segments

    try:
        assert "test-one-segment" in available_methods() and SEGMENTERS["test-one-segment"] is OneSegment
        assert isinstance(get_segmenter("test-one-segment", n_segments=2), OneSegment)
        assert list(SEGMENTERS)[-1] == "test-one-segment"

        class Other(Segmenter):
            pass

        with pytest.raises(ValueError, match="'planar' is already registered by citymesh_seg.segment.planar"):
            register("planar")(Other)
    finally:
        del SEGMENTERS["test-one-segment"]
    assert "test-one-segment" not in available_methods()


def test_info_finds_the_files_as_the_api_does(sample_dir, tmp_path):
    """``inputs`` (light, for ``info``) is where ``api`` takes its file list from: a
    folder gives its readable files, sorted and recursively, flagged as found in a
    folder; a named file is taken as it is; only a NotACityModelError is a notice."""
    from citymesh_seg import api, inputs
    from citymesh_seg.errors import InputError, NotACityModelError

    assert api.expand_paths_found is inputs.expand_paths_found and api.skip_notice is inputs.skip_notice
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.gml").write_text("")
    (tmp_path / "a.city.json").write_text("")
    (tmp_path / "notes.txt").write_text("")
    paths = [tmp_path, sample_dir / "neighbourhood.gml", tmp_path / "notes.txt"]
    assert inputs.expand_paths_found(paths) == [
        (str(tmp_path / "a.city.json"), True),
        (str(tmp_path / "sub" / "b.gml"), True),
        (str((sample_dir / "neighbourhood.gml").resolve()), False),
        (str(tmp_path / "notes.txt"), False),
    ]
    assert inputs.skip_notice("x", NotACityModelError("x.json", "a JSON document")).startswith("skipped x: not a city")
    assert inputs.skip_notice("x", InputError("x.gml", "broken")) is None


def test_the_pool_starts_before_the_parent_imports_numpy(tmp_path):
    """``citymesh-seg segment`` starts the pool's forkserver first (its imports then run
    beside the parent's): ``batch`` and ``batch.start_workers`` import no heavy library
    (the forkserver itself is replaced here: what it imports is not this process's)."""
    for name in ("a.gml", "b.gml"):  # two files: a pool is likely
        (tmp_path / name).write_bytes(b"x")
    code = (
        "import sys\n"
        "from multiprocessing import forkserver\n"
        "from citymesh_seg import batch\n"
        "started = []\n"
        "forkserver.ensure_running = lambda: started.append(True)\n"
        "assert batch.start_workers([sys.argv[1]], batch.Job(method='planar'), 2) and started\n"
    )
    assert not loaded_after(code, str(tmp_path)).intersection(STARTUP_FREE)


def test_start_workers_only_where_a_pool_is_likely(tmp_path, monkeypatch):
    """One small file (it runs in this process) or ``--jobs 1``: no forkserver; several
    files, named or in a folder, or one large file: started."""
    from multiprocessing import forkserver

    from citymesh_seg import batch

    started = []
    monkeypatch.setattr(forkserver, "ensure_running", lambda: started.append(True))
    job = batch.Job(method="planar")
    small = tmp_path / "a.gml"
    small.write_bytes(b"x" * 1000)
    folder = tmp_path / "folder"
    folder.mkdir()
    (folder / "a.gml").write_bytes(b"x" * 1000)
    big = tmp_path / "big.gml"
    big.write_bytes(b"x" * (2 * batch.MIN_CHUNK_BYTES + 1))
    assert not batch.start_workers([small], job, 2)
    assert not batch.start_workers([folder], job, 2)
    assert not batch.start_workers([big, small], job, 1)
    assert not started
    assert batch.start_workers([big], job, 2)
    assert batch.start_workers([small, folder], job, 2)
    for sidecar in ("a.gml.aux.xml.txt", "metadata.pdf", "README", "a.prj"):  # files no reader takes
        (folder / sidecar).write_bytes(b"x" * 1000)
    assert not batch.start_workers([folder], job, 2)
    assert len(started) == 2
    (folder / "b.GML").write_bytes(b"x" * 1000)  # a second model (suffixes ignore case, as the run's)
    assert batch.start_workers([folder], job, 2)
    assert len(started) == 3


def test_start_workers_knows_the_suffixes_a_folder_is_read_by():
    """``batch.FOLDER_SUFFIXES`` (from ``suffixes.py``, which imports nothing, so that
    the early start imports no reader) are the registry's."""
    from citymesh_seg import batch
    from citymesh_seg.io import readable_suffixes

    assert sorted(batch.FOLDER_SUFFIXES) == sorted(readable_suffixes(in_folders=True))


#: what the parent of a pool run does not import: its workers make and write the GIS
#: features to part GeoPackages, which it appends in SQLite (``batch_parts``)
POOL_PARENT_FREE = ("geopandas", "pyogrio", "pandas", "matplotlib", "open3d", "dask", "sklearn")


def test_a_pool_run_leaves_the_gis_libraries_to_its_workers(data_dir, tmp_path):
    """``citymesh-seg segment`` with two files and ``--jobs 2``: the parent never imports
    geopandas, pyogrio or pandas (0.3-0.4 s of its start on these machines, while the
    forkserver imports the workers' own), and the output holds both files' features."""
    import pyogrio

    nrw = data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
    folder = tmp_path / "in"
    folder.mkdir()
    for name in ("a.gml", "b.gml"):  # two files of one CRS: both parts are appended
        (folder / name).symlink_to(nrw)
    one, two = tmp_path / "one.gpkg", tmp_path / "two.gpkg"
    code = (
        "import sys\n"
        "from citymesh_seg.cli import main\n"
        "assert main(['segment', *sys.argv[1:], '--method', 'planar']) == 0\n"
    )
    assert not loaded_after(code, str(folder), "-o", str(two), "--jobs", "2").intersection(POOL_PARENT_FREE)
    loaded_after(code, str(nrw), "-o", str(one), "--jobs", "1")
    n_one = pyogrio.read_info(one, layer="segments")["features"]
    assert n_one > 0
    assert pyogrio.read_info(two, layer="segments")["features"] == 2 * n_one


#: the package's format modules, by the name of their file or folder under ``io``
FORMAT_MODULES = ("citygml", "cityjson", "collada", "kml", "meshfile", "pointcloud", "gislayer", "vector", "segfile")


def test_the_spelled_out_suffix_tables_are_what_the_format_modules_register():
    """``io._READER_SUFFIXES`` / ``_WRITER_SUFFIXES`` let a lookup import one format's
    modules: they must be exactly what those modules register (and ``_WITH`` what
    completes a registration: the streaming classes of the GIS layers)."""
    from citymesh_seg import io as cio

    cio._load_modules()

    def by_module(table):
        out: dict = {}
        for suffix, entry in table.items():
            out.setdefault(entry.func.__module__.split(".")[2], set()).add(suffix)
        return out

    assert by_module(cio._READERS) == {m: set(s) for m, s in cio._READER_SUFFIXES.items()}
    assert by_module(cio._WRITERS) == {m: set(s) for m, s in cio._WRITER_SUFFIXES.items()}
    streams = {w.stream.__module__.split(".")[2] for w in cio._WRITERS.values() if w.stream is not None}
    assert streams - set(cio._WRITER_SUFFIXES) == {m for ms in cio._WITH.values() for m in ms}


@pytest.mark.parametrize(
    "name, own",
    [("neighbourhood.gml", "citygml"), ("neighbourhood.city.json", "cityjson"), ("neighbourhood.dae", "collada")],
)
def test_info_imports_only_the_format_it_reads(sample_dir, name, own):
    """Finding a file's reader imports that format's modules alone (about 60 ms of the
    other formats' code otherwise, on every start of ``info`` and of every worker)."""
    code = (
        "import contextlib, io, sys, citymesh_seg.cli as cli\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert cli.main(['info', sys.argv[1]]) == 0"
    )
    loaded = loaded_after(code, str(sample_dir / name))
    formats = {m for m in FORMAT_MODULES if f"citymesh_seg.io.{m}" in loaded}
    assert formats == {own}


def test_a_layer_output_is_found_without_the_city_model_writers():
    """The GeoPackage writer (and its streaming class) come with ``vector`` and
    ``vector_stream`` alone."""
    code = (
        "from citymesh_seg import io\n"
        "w = io.writer_for('out.gpkg')\n"
        "assert w.format == 'GeoPackage' and w.stream.__name__ == 'GeoPackageStream', w"
    )
    loaded = loaded_after(code)
    assert {m for m in FORMAT_MODULES if f"citymesh_seg.io.{m}" in loaded} == {"vector"}
    assert "citymesh_seg.io.vector_stream" in loaded
