"""High-level convenience API: files in, segmentations out (used by the QGIS plugin).

    from citymesh_seg.api import segment_files, to_geodataframe
    results, failures = segment_files(["a.gml", "b.city.json"], method="kmeans++", k=5,
                                      progress=lambda f, msg: print(f"{f:.0%} {msg}"))
    gdf = to_geodataframe(results, level="segment", to_crs="EPSG:4326")

Everything a front end (CLI, QGIS, notebooks) needs lives here or in the
top-level package; nothing here imports a GUI toolkit.

Progress follows the package protocol: ``progress(fraction, message) -> bool``
with ``fraction`` in [0, 1] over the whole run; returning ``False`` cancels,
between buildings and inside a segmentation, by raising :class:`Cancelled`.
Nothing is written by :func:`segment_files`, so a cancelled run leaves nothing
behind.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable

from . import generalize_params as _gp
from .classes import CLASS_COLORS, OTHER_COLOR
from .errors import CityMeshError, CRSError
from .georef import as_crs
from .inputs import expand_paths_found, skip_notice
from .io import check_reader_options, open_stream, readable_suffixes, save
from .io.vector import COLUMNS, LEVELS, to_geodataframe
from .segment import Cancelled, Progress, available_methods, report

__all__ = [
    "segment_files",
    "read_files",
    "expand_paths",
    "expand_paths_found",
    "skip_notice",
    "common_crs",
    "to_layer",
    "output_crs",
    "crs_string",
    "available_methods",
    "to_geodataframe",
    "save",
    "readable_suffixes",
    "Cancelled",
    "CityMeshError",
    "CLASS_COLORS",
    "OTHER_COLOR",
    "LEVELS",
    "COLUMNS",
    "method_presets",
    "method_parameters",
    "run_compare",
    "lod1_blocks",
    "generalized",
    "load_layers",
    "write_layers",
    "meshes_from_features",
    "set_gpkg_crs",
    "GENERALIZE_DEFAULTS",
]

log = logging.getLogger(__name__)


#: the default tolerances of ``generalized`` (``generalize.simplify``): angle in degrees,
#: min_area in m², max_distance in m; the QGIS algorithm's defaults are these
GENERALIZE_DEFAULTS = {"angle": _gp.ANGLE, "min_area": _gp.MIN_AREA, "max_distance": _gp.MAX_DISTANCE}

#: parameters every method shares, set by their own options (K, the seed, the preset)
SHARED_PARAMS = ("n_segments", "random_state", "preset")


def method_parameters(method: str) -> list[dict]:
    """The declared parameters of ``method`` (``Segmenter.parameters``) but
    :data:`SHARED_PARAMS`, for a GUI that generates its fields from the registry: per
    parameter ``{"name", "kind"`` ("int", "real", "choice", "bool"), ``"low", "high"``,
    ``"choices", "default"`` (the ``__init__`` default), ``"help"`` (the allowed values in
    words)``}``, in declaration order."""
    import inspect

    from .segment import SEGMENTERS
    from .segment.base import Bool, Choice, Int, Real

    cls = SEGMENTERS[method]
    defaults = {k: p.default for k, p in inspect.signature(cls.__init__).parameters.items() if k != "self"}
    out = []
    for name, decl in cls.parameters.items():
        if name in SHARED_PARAMS:
            continue
        kind = {Int: "int", Real: "real", Choice: "choice", Bool: "bool"}.get(type(decl))
        if kind is None:
            continue
        out.append(
            {
                "name": name,
                "kind": kind,
                "low": getattr(decl, "low", None),
                "high": getattr(decl, "high", None),
                "choices": tuple(getattr(decl, "choices", ())),
                "default": defaults.get(name),
                "help": decl.allowed(),
            }
        )
    return out


def method_presets(method: str) -> tuple[str, ...]:
    """The values of ``method``'s ``preset`` parameter (``("paper", "building")``), or ()
    for a method without presets (planar). Imports the method's module."""
    from .segment import SEGMENTERS
    from .segment.base import Choice

    preset = SEGMENTERS[method].parameters.get("preset")
    return tuple(preset.choices) if isinstance(preset, Choice) else ()


def generalized(
    paths,
    to: str = "lod1",
    *,
    height: str = "roof_p70",
    angle: float | None = None,
    min_area: float | None = None,
    method: str | None = None,
    lod=None,
    crs=None,
    default_crs=None,
    progress: Progress | None = None,
):
    """The derived model ``to`` (``generalize.TARGETS``: lod1, lod0, facets, simplified;
    ``generalize.derive``) of every building of ``paths``: ``(models, failures)``,
    failures ``(file or building id, message)`` as :func:`segment_files` gives them.
    ValueError for a bad target, ``height`` rule or tolerance before anything is read;
    Cancelled when ``progress`` returns False."""
    from .generalize import ANGLE, MIN_AREA, TARGETS, derive
    from .lod1 import height_rule

    if to not in TARGETS:
        raise ValueError(f"unknown target {to!r}: use one of {', '.join(TARGETS)}")
    height_rule(height)
    angle = ANGLE if angle is None else float(angle)
    min_area = MIN_AREA if min_area is None else float(min_area)
    if not 0 <= angle < 90 or min_area < 0:
        raise ValueError(f"angle in [0, 90) degrees and min_area >= 0 m², got {angle}, {min_area}")
    extra = {} if default_crs is None else {"default_crs": default_crs}  # for buildings without a CRS
    meshes, failures = read_files(paths, lod=lod, crs=crs, progress=progress, **extra)
    models = []
    for m in meshes:
        try:
            models.append(derive(m, to, height=height, angle=angle, min_area=min_area, method=method))
        except ValueError as exc:
            failures.append((m.id, str(exc)))
    return models, failures


def lod1_blocks(paths, *, height: str = "roof_p70", lod=None, crs=None, progress: Progress | None = None):
    """The LoD1 block (``lod1.lod1``) of every building of ``paths``: :func:`generalized`
    with ``to="lod1"``."""
    return generalized(paths, "lod1", height=height, lod=lod, crs=crs, progress=progress)


def load_layers(paths, **options):
    """``citymesh_seg:load``: the buildings of ``paths`` as GIS layers without segmenting
    (:func:`citymesh_seg.layers.load_layers`: the files' own semantic surfaces, derived
    classes where they have none, an extent and types filter while streaming)."""
    from .layers import load_layers as load

    return load(paths, **options)


def write_layers(layers: dict, path) -> list[str]:
    """Write ``{name: GeoDataFrame}`` as the layers of one GeoPackage (:func:`citymesh_seg.layers.write_layers`)."""
    from .layers import write_layers as write

    return write(layers, path)


def meshes_from_features(wkbs, columns: dict, crs=None) -> list:
    """BuildingMesh objects from a GIS layer's features (WKB MultiPolygonZ geometries and
    ``{column: values}`` with a ``class`` column): :func:`citymesh_seg.layers.meshes_from_layer`."""
    from .layers import frame, meshes_from_layer

    return meshes_from_layer(frame(wkbs, columns, crs))


def set_gpkg_crs(path, crs, layer: str | None = None) -> bool:
    """Give a GeoPackage layer written by another program the CRS the package writes
    (:func:`citymesh_seg.io.gpkg_crs.set_layer_crs`; QGIS 3.22 keeps only the horizontal
    part of a compound CRS)."""
    from .io.gpkg_crs import set_layer_crs

    return set_layer_crs(path, crs, layer)


def run_compare(inputs, out_dir, **options):
    """``citymesh-seg compare``: :func:`citymesh_seg.compare.run_compare` (every method and
    preset on ``inputs``, scored, the report written to ``out_dir``); ``{variant: summary}``."""
    from .compare import run_compare as run

    return run(inputs, out_dir, **options)


def expand_paths(paths: Iterable) -> list[str]:
    """Files of ``paths`` (a folder gives its readable files, recursively, sorted), absolute."""
    return [p for p, _ in expand_paths_found(paths)]


#: reader meta keys that list the parts of a file (buildings, CityJSONSeq lines,
#: objects) that could not be read while the rest of the file was
PART_FAILURE_KEYS = ("failed_buildings", "failed_features")


def part_failures(path, meta: dict) -> list[tuple[str, str]]:
    """``(file: part, message)`` for the parts of a file its reader skipped as broken."""
    return [(f"{path}: {what}", str(why)) for key in PART_FAILURE_KEYS for what, why in meta.get(key) or ()]


def _reader_options(lod=None, crs=None, **options) -> dict:
    opts = {k: v for k, v in options.items() if v is not None}
    if lod is not None:
        opts["lod"] = lod
    if crs is not None:
        opts["crs"] = crs
    return opts


def read_files(paths, *, lod=None, crs=None, progress: Progress | None = None, share: float = 1.0, **options):
    """Read every building of ``paths`` (files or folders).

    Returns ``(meshes, failures)``: the BuildingMesh objects in file order, and
    ``(path, message)`` for each file that could not be read (the others go on).
    ``progress`` gets fractions in [0, ``share``]; returning False raises Cancelled.
    """
    found = expand_paths_found(paths)
    files = [p for p, _ in found]
    meshes, failures = [], []
    skipped = unread = 0
    opts = _reader_options(lod, crs, **options)
    check_reader_options(opts)  # a typo in an option fails before anything is read
    for i, (path, in_folder) in enumerate(found):
        report(progress, share * i / max(len(files), 1), f"reading {os.path.basename(path)}")
        try:
            got = []
            stream = open_stream(path, **opts)
            for mesh in stream:
                got.append(mesh)
                report(
                    progress, share * i / max(len(files), 1), f"reading {os.path.basename(path)}: {len(got)} buildings"
                )
            meshes.extend(got)
            failures.extend(part_failures(path, stream.meta))
        except Cancelled:
            raise
        except CityMeshError as exc:
            notice = skip_notice(path, exc) if in_folder else None
            if notice:
                log.warning("%s", notice)
                skipped += 1
            else:
                failures.append((path, str(exc)))
                unread += 1
    report(progress, share, f"read {len(meshes)} buildings from {len(files) - unread - skipped} files")
    return meshes, failures


def segment_files(
    paths,
    method: str | None = None,
    *,
    k: int | None = None,
    per: str = "face",
    lod=None,
    crs=None,
    random_state=0,
    progress: Progress | None = None,
    reader_options: dict | None = None,
    jobs: int = 1,
    **params,
):
    """Read, segment and classify every building of ``paths`` (files or folders).

    Parameters
    ----------
    paths : file or folder paths (str / PathLike); a single path is accepted too
    method : a name from :func:`available_methods`, run with its paper preset unless
        ``preset`` is among ``params``; None (default): kmeans++ with preset="building",
        the project's main method with K and features chosen per building
        (``segment.DEFAULT_METHOD`` / ``DEFAULT_PARAMS``)
    k : number of segments for methods that take one (None: the method's default)
    per : "face" or "segment" (class per face or area-weighted vote per segment)
    lod : LoD to read (CityGML: int; CityJSON: "2.2" or 2); None = the highest
    crs : CRS to assume instead of the files' own
    random_state : seed of randomized methods (default 0: reproducible)
    progress : ``progress(fraction, message) -> bool``; False cancels (raises Cancelled)
    reader_options : further reader options, e.g. ``{"missing": "skip"}`` for KML
    jobs : worker processes (``citymesh_seg.batch``; None: the cores); 1 (default)
        runs in this process, building by building as they are read (progress by
        bytes read, a message per building); more run the files' chunks in a pool,
        progress per chunk
    params : further parameters of the method

    Returns
    -------
    results : list of Segmentation, in input order
    failures : list of ``(file or building id, message)``: files that could not be
        read and buildings that could not be segmented (the others go on)

    Raises Cancelled when ``progress`` returns False; ValueError for an unknown
    method or parameter (before anything is read).
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    from .segment import resolve_method

    method, params = resolve_method(method, params)
    if method not in available_methods():
        raise ValueError(f"unknown segmentation method {method!r}; known methods: {', '.join(available_methods())}")
    from .pipeline import make_segmenter

    make_segmenter(method, k=k, random_state=random_state, **params)  # bad parameters fail before reading
    return _segment_in_pool(paths, method, k, per, lod, crs, random_state, progress, reader_options, jobs, params)


def _segment_in_pool(paths, method, k, per, lod, crs, random_state, progress, reader_options, jobs, params):
    """``segment_files`` through ``batch.run`` (``jobs`` 1: in this process)."""
    from . import batch

    job = batch.Job(
        method=method,
        k=k,
        per=per,
        random_state=random_state,
        params=dict(params),
        reader_options=_reader_options(lod, crs, **(reader_options or {})),
    )
    results, failures = [], []
    for item in batch.iter_buildings(batch.run(paths, job, jobs=jobs, progress=progress)):
        if isinstance(item, batch.Failure):
            failures.append(item.as_pair())
        else:
            results.append(item)
    report(progress, 1.0, f"{len(results)} buildings segmented, {len(failures)} failed")
    return results, failures


def output_crs(results, to_crs=None):
    """The CRS a layer of ``results`` is written in: ``to_crs`` (pyproj.CRS), else
    the input CRS of the first building (``source_crs``, else ``crs``), or None."""
    results = list(results)
    crs = common_crs(results, to_crs)
    if crs is not None:
        return crs
    return next(
        (
            c
            for c in (getattr(it, "mesh", it).source_crs or getattr(it, "mesh", it).crs for it in results)
            if c is not None
        ),
        None,
    )


def common_crs(items, to_crs=None):
    """The one CRS a run's output is written in, or None to keep the input's.

    ``items`` are Segmentation or BuildingMesh objects. ``to_crs`` wins. When the
    inputs are in different CRSs (files in different UTM zones, say), they are
    not silently merged: everything is reprojected to the first file's CRS, with
    one warning that names each file's CRS and says ``--to-crs`` chooses another.
    Georeferenced buildings mixed with buildings without CRS are refused
    (CRSError): the output could only place one of the two.
    """
    if to_crs is not None:
        return as_crs(to_crs, name="to_crs")
    by_file: dict = {}
    for it in items:
        mesh = getattr(it, "mesh", it)
        src = mesh.attributes.get("source_path") or mesh.id
        by_file.setdefault(src, mesh.source_crs or mesh.crs)
    crss = list(by_file.values())
    known = [c for c in crss if c is not None]
    if known and len(known) < len(crss):
        none = [f for f, c in by_file.items() if c is None]
        raise CRSError(
            none[0],
            f"has no CRS, unlike {len(known)} other input(s) of this run",
            fix="give its CRS with --crs (Python: crs=), or write it to another output",
        )
    if not known or all(c == known[0] for c in known):
        return None
    names = "; ".join(f"{os.path.basename(str(f))}: {crs_string(c)}" for f, c in by_file.items())
    log.warning(
        "inputs in %d different CRSs (%s): all written in %s, the first file's; --to-crs chooses another",
        len({c.to_wkt() for c in known}),
        names,
        crs_string(known[0]),
    )
    return known[0]


def to_layer(results, level: str = "segment", to_crs=None, attributes: bool = False):
    """``to_geodataframe`` with every building in one CRS (see :func:`common_crs`);
    ``attributes=True`` adds the input's attributes as columns."""
    results = list(results)
    return to_geodataframe(results, level=level, to_crs=common_crs(results, to_crs), attributes=attributes)


def crs_string(crs) -> str | None:
    """``"EPSG:25832"`` for a CRS with an EPSG code, for a compound or 3D CRS that of
    its horizontal part (GIS layers carry heights as Z); else its WKT; None for None."""
    if crs is None:
        return None
    crs = as_crs(crs)
    candidates = [crs]
    if crs.is_compound and crs.sub_crs_list:
        candidates.append(crs.sub_crs_list[0])
    try:
        candidates.append(crs.to_2d())
    except Exception:  # pragma: no cover - very old pyproj
        pass
    for c in candidates:
        auth = c.to_authority(min_confidence=90)
        if auth is not None:
            return f"{auth[0]}:{auth[1]}"
    return crs.to_wkt()
