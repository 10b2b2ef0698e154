"""Outputs are never half-written, never another run's, never stale; checked before the work."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pyogrio
import pytest

import citymesh_seg as cms
from citymesh_seg.classify import classify
from citymesh_seg.cli import main
from citymesh_seg.io.atomic import atomic_output, remove_stale, temp_path


def test_output_checked_before_reading(sample_dir, tmp_path, capsys):
    src = str(sample_dir / "neighbourhood.gml")
    ro = tmp_path / "ro"
    ro.mkdir()
    (tmp_path / "dir.gpkg").mkdir()
    ro.chmod(0o555)
    cases = [
        ([src, "-o", str(tmp_path / "nope" / "o.gpkg")], "does not exist"),
        ([src, "-o", str(tmp_path / "dir.gpkg")], "is a folder"),
        ([src, "-o", str(tmp_path / "o.gpkg"), "--to-crs", "EPSG:99999999"], "unknown CRS"),
    ]
    if os.geteuid() != 0:  # root writes anywhere
        cases.append(([src, "-o", str(ro / "o.gpkg")], "not writable"))
    for args, words in cases:
        t0 = time.perf_counter()
        assert main(["segment", *args]) == 2
        err = capsys.readouterr().err
        assert words in err and "segmented" not in err, (args, err)
        assert time.perf_counter() - t0 < 5  # at once: nothing was segmented
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.gpkg", "ro"]  # and nothing left behind


def test_failure_removes_the_temporary_file_and_keeps_the_old_output(tmp_path):
    out = tmp_path / "o.gpkg"
    out.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_output(out) as tmp:
            open(tmp, "w").write("half")
            raise RuntimeError("boom")
    assert out.read_bytes() == b"old" and sorted(os.listdir(tmp_path)) == ["o.gpkg"]


def test_temporary_names_are_unique_and_file_mode_kept(tmp_path):
    out = tmp_path / "o.geojson"
    names = {temp_path(out) for _ in range(100)}
    assert len(names) == 100 and all(os.path.dirname(n) == str(tmp_path) for n in names)
    out.write_text("{}")
    out.chmod(0o640)
    with atomic_output(out) as tmp:
        open(tmp, "w").write("new")
    assert out.read_text() == "new" and (out.stat().st_mode & 0o777) == 0o640


def test_stale_temporaries_of_dead_runs_are_removed(tmp_path):
    out = tmp_path / "o.gpkg"
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    ).stdout.strip()
    stale = tmp_path / f".o.gpkg.citymesh-{dead}-deadbeef.part.gpkg"
    stale.write_text("x")
    mine = tmp_path / f".o.gpkg.citymesh-{os.getpid()}-00000000.part.gpkg"  # a live run's
    mine.write_text("x")
    other = tmp_path / ".other.gpkg.citymesh-1-00000000.part.gpkg"
    other.write_text("x")
    assert remove_stale(out) == 1
    assert not stale.exists() and mine.exists() and other.exists()


def test_geopackage_keeps_its_other_layers(sample_dir, tmp_path):
    import geopandas as gpd
    import shapely

    out = tmp_path / "multi.gpkg"
    roads = gpd.GeoDataFrame({"name": ["A1"]}, geometry=[shapely.LineString([(0, 0), (1, 1)])], crs=25832)
    pyogrio.write_dataframe(roads, out, layer="roads")
    segs = [classify(m) for m in cms.read(sample_dir / "neighbourhood.gml")]
    cms.save(segs, out)
    cms.save(segs[:3], out)  # again: the layer replaced, not appended to
    layers = dict(pyogrio.list_layers(out))
    assert set(layers) == {"roads", "segments"}
    assert pyogrio.read_dataframe(out, layer="roads")["name"].tolist() == ["A1"]
    assert set(pyogrio.read_dataframe(out, layer="segments")["building_id"]) == {s.mesh.id for s in segs[:3]}


def test_concurrent_runs_do_not_corrupt_the_output(sample_dir, tmp_path):
    out = tmp_path / "same.geojson"
    code = (
        "import sys, citymesh_seg as cms; from citymesh_seg.classify import classify; "
        "segs=[classify(m) for m in cms.read(sys.argv[1])]; "
        "[cms.save(segs, sys.argv[2], level='face') for _ in range(3)]"
    )
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, str(sample_dir / "neighbourhood.gml"), str(out)],
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(3)
    ]
    errs = [p.communicate(timeout=300)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), errs
    g = pyogrio.read_dataframe(out)  # a complete, valid layer
    assert len(g) == sum(m.n_faces for m in cms.read(sample_dir / "neighbourhood.gml"))
    assert sorted(os.listdir(tmp_path)) == ["same.geojson"]


def test_sigterm_during_a_write_leaves_no_temporary_file(sample_dir, tmp_path):
    out = tmp_path / "t.gml"
    code = (
        "import sys, time, citymesh_seg.io.atomic as a, citymesh_seg.cli as c\n"
        "orig = a.atomic_output\n"
        "import contextlib\n"
        "@contextlib.contextmanager\n"
        "def slow(*x, **k):\n"
        "    with orig(*x, **k) as tmp:\n"
        "        yield tmp\n"
        "        open(tmp + '.started', 'w').close(); time.sleep(60)\n"
        "a.atomic_output = slow\n"
        "import citymesh_seg.io.citygml as g; g.atomic_output = slow\n"
        "sys.exit(c.main(['segment', sys.argv[1], '-o', sys.argv[2]]))\n"
    )
    p = subprocess.Popen(
        [sys.executable, "-c", code, str(sample_dir / "neighbourhood.gml"), str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 600  # a loaded machine: the child may take long to get there
    while not any(f.endswith(".started") for f in os.listdir(tmp_path)) and time.time() < deadline:
        time.sleep(0.1)
    assert any(f.endswith(".started") for f in os.listdir(tmp_path)), "the write never started"
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) == 128 + signal.SIGTERM
    left = [f for f in os.listdir(tmp_path) if not f.endswith(".started")]
    assert left == []


@pytest.mark.parametrize("name", ["neighbourhood.gml", "neighbourhood.city.json", "neighbourhood.dae"])
def test_every_reader_records_its_file_so_no_writer_overwrites_it(sample_dir, tmp_path, name):
    """One provenance key (``source_path``, absolute) from every reader: a model writer
    asked to write onto the file the buildings came from refuses, the input unchanged."""
    src = tmp_path / name
    src.write_bytes((sample_dir / name).read_bytes())
    before = src.read_bytes()
    meshes = list(cms.read(str(src)))
    assert {m.attributes["source_path"] for m in meshes} == {str(src.resolve())}
    with pytest.raises(cms.CityMeshError, match="input"):
        cms.save(meshes, str(src))
    assert src.read_bytes() == before


def test_mesh_file_reader_records_its_file(tmp_path):
    obj = tmp_path / "house.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n")
    (mesh,) = cms.read(str(obj))
    assert mesh.attributes["source_path"] == str(obj.resolve())
    from citymesh_seg.io.atomic import check_output_path, input_paths

    assert input_paths([mesh]) == [str(obj.resolve())]
    with pytest.raises(cms.CityMeshError, match="input"):  # the guard every writer runs
        check_output_path(str(obj), input_paths([mesh]))
