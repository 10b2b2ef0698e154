"""Point cloud readers: LAS / LAZ (laspy; lazrs for LAZ), PCD and XYZ (Open3D), and PLY
point clouds (Open3D; ``io.meshfile`` hands a PLY without faces over to :func:`read_ply_points`).

Each reader yields one :class:`~citymesh_seg.points.BuildingPoints` per building:

* ``points`` local to ``origin`` = the floor of the building's min corner (as meshes);
  ``index`` (k,) int64 the points' positions in the file (0-based, file order,
  ascending within a building), which the LAS writer uses to write results back;
* ``point_attributes``: LAS ``intensity``, ``return_number``, ``number_of_returns``,
  ``classification``, ``point_source_id``, ``red`` / ``green`` / ``blue`` where the
  point format has them; PLY / PCD: ``red`` / ``green`` / ``blue`` (uint8, Open3D's
  colours * 255 rounded) and ``file_normals`` (k, 3) where the file has them;
* ``attributes``: ``source_path`` (absolute), ``format`` ("LAS", "PLY", "PCD", "XYZ"),
  ``split``, for a footprint split the footprint's columns, and ``ground_z`` (real
  z, metres) where terrain points (``GROUND_CLASSES``) lie near the building: the
  classifier's ground level;
* ``footprint``: the building's footprint in local x, y (footprint split only).

Options (keyword-only, the same for every reader):

``crs``
    the CRS of the coordinates: sets it where the file has none (the AHN tiles'
    headers have none: EPSG:7415, i.e. EPSG:28992 + NAP), overrides the file's
    with a warning where they differ. LAS: the header's WKT VLR or GeoTIFF keys
    (``LasHeader.parse_crs``); PLY / PCD / XYZ carry none.
``point_classes``
    ASPRS classes kept as building points (LAS). Default: ``(6,)`` (building)
    when the file has class 6 points, else every point. PLY / PCD / XYZ have no
    classes: every point is kept.
``footprints``
    a vector file of building footprints (any geopandas / pyogrio reads, e.g. the
    BGT SpatiaLite): see ``split``.
``split``
    how the kept points become buildings (``SPLITS``): ``"footprints"`` (the
    default when ``footprints`` is given; ids from the footprints, see
    :mod:`.split`), ``"dbscan"`` (the default for a LAS file with class 6 points
    and no footprints; ids ``<stem>/building<k>``, k from 1 in file order),
    ``"point_source_id"`` (LAS; ids ``<stem>/source<psid>``), ``"none"`` (one cloud,
    id ``<stem>``; the default otherwise).

Bad input is an InputError naming the file: unreadable or truncated LAS / LAZ
(laspy / lazrs fail on the first missing byte), no points, no points of the
kept classes, no points in any footprint or cluster, a footprints file that
does not exist or has no polygons. Points with non-finite coordinates (NaN /
inf, possible in PLY / PCD / XYZ, not in LAS's integers) are left out with one
warning naming their count; ``index`` keeps the file positions of the others.

Memory: a file is read whole (``laspy.read``, 640 510 points in 0.1 s) and only
the kept points' coordinates and attributes are kept per building; streaming
LAS in chunks (``laspy.open(...).chunk_iterator``) would bound the first step
too, but the default ``point_classes`` needs to know whether the file has class
6 points before it keeps any: not done yet.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field

import numpy as np

from ... import georef
from ...errors import InputError, require
from ...points import BuildingPoints
from .. import register_reader
from . import split as splits

log = logging.getLogger(__name__)

#: the options every point cloud reader takes (the mesh reader passes them on for PLY)
CLOUD_OPTIONS = ("crs", "footprints", "split", "point_classes")
SPLITS = ("footprints", "dbscan", "point_source_id", "none")
#: ASPRS class of buildings
BUILDING_CLASS = 6
#: ASPRS classes kept as context: ground (2) and water (9) give each building its
#: ground level, the median height of those within ``GROUND_RADIUS`` metres of it
GROUND_CLASSES = (2, 9)
GROUND_RADIUS = 3.0
#: LAS dimensions kept per point (where the point format has them)
LAS_ATTRIBUTES = (
    "intensity",
    "return_number",
    "number_of_returns",
    "classification",
    "point_source_id",
    "red",
    "green",
    "blue",
)


@dataclass
class Cloud:
    """A file's points before the split: ``xyz`` (n, 3) float64 real coordinates,
    ``attrs`` name -> (n,) or (n, 3) arrays, the header's ``crs`` (or None)."""

    path: str
    format: str
    xyz: np.ndarray
    attrs: dict = field(default_factory=dict)
    crs: object = None
    version: str | None = None


def las_cloud(path: str) -> Cloud:
    """The points of a LAS / LAZ file; InputError when laspy / lazrs cannot read it."""
    laspy = require("laspy", "pointcloud", "reading LAS / LAZ files")
    quiet = logging.getLogger("laspy")  # it logs the error it then raises: the InputError says it
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)
    try:
        las = laspy.read(path)
    except Exception as exc:  # LaspyException, lazrs.LazrsError (truncated LAZ), ValueError (truncated LAS)
        raise InputError(
            path,
            f"cannot be read as LAS / LAZ ({type(exc).__name__}: {exc})",
            fix="the file is truncated or not a LAS / LAZ file: compare its size with the source's",
        ) from None
    finally:
        quiet.setLevel(level)
    try:
        crs = las.header.parse_crs()
    except Exception as exc:  # a malformed WKT VLR or GeoTIFF keys
        log.warning("%s: the header's CRS cannot be read (%s): give it with --crs EPSG:XXXX", path, exc)
        crs = None
    dims = set(las.point_format.dimension_names)
    # copies, not views of laspy's point records: the records are freed on return
    attrs = {name: np.array(las[name]) for name in LAS_ATTRIBUTES if name in dims}
    xyz = np.empty((len(las.points), 3))
    for i, axis in enumerate("xyz"):
        xyz[:, i] = las[axis]
    return Cloud(path, "LAS", xyz, attrs, crs, str(las.header.version))


def open3d_cloud(path: str, format: str) -> Cloud:
    """The points of a PLY / PCD / XYZ file through ``o3d.io.read_point_cloud`` (Open3D
    reports unreadable files with an empty cloud: an InputError here)."""
    o3d = require("open3d", "pointcloud", f"reading {format} point clouds")
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        pc = o3d.io.read_point_cloud(path, remove_nan_points=False, remove_infinite_points=False)
    xyz = np.asarray(pc.points, dtype=np.float64)
    attrs = {}
    if pc.has_colors():
        rgb = np.clip(np.rint(np.asarray(pc.colors) * 255.0), 0, 255).astype(np.uint8)
        attrs.update(red=rgb[:, 0], green=rgb[:, 1], blue=rgb[:, 2])
    if pc.has_normals():
        attrs["file_normals"] = np.asarray(pc.normals, dtype=np.float64)
    return Cloud(path, format, xyz, attrs)


@register_reader("LAS", ".las", ".laz")
def read_las(path, meta: dict, *, crs=None, footprints=None, split=None, point_classes=None):
    """Yield the buildings of a LAS / LAZ file (see the module docstring).

    meta: ``format`` "LAS", ``version`` ("1.2", ...), ``crs``, ``n_points`` (the file's),
    ``n_kept`` (after classes and NaN), ``split``, ``point_classes``.
    """
    path = str(path)
    yield from buildings(las_cloud(path), meta, crs, footprints, split, point_classes)


def read_open3d(path, meta: dict, *, crs=None, footprints=None, split=None, point_classes=None):
    """Yield the buildings of a PCD / XYZ file (``format`` from the suffix)."""
    path = str(path)
    fmt = os.path.splitext(path)[1].lower().lstrip(".").upper()
    yield from buildings(open3d_cloud(path, fmt), meta, crs, footprints, split, point_classes)


register_reader("PCD", ".pcd")(read_open3d)
register_reader("XYZ", ".xyz")(read_open3d)


def read_ply_points(path, meta: dict, *, crs=None, footprints=None, split=None, point_classes=None):
    """Yield the buildings of a PLY point cloud (a PLY with vertices and no faces)."""
    path = str(path)
    yield from buildings(open3d_cloud(path, "PLY"), meta, crs, footprints, split, point_classes)


def _kept(cloud: Cloud, point_classes):
    """(n,) bool: the points with finite coordinates of the kept classes, and those
    classes (tuple, or None: every class)."""
    path, n = cloud.path, len(cloud.xyz)
    ok = np.isfinite(cloud.xyz).all(axis=1)
    if not ok.all():
        log.warning("%s: %d of %d points have non-finite coordinates (NaN / inf): left out", path, int((~ok).sum()), n)
    cls = cloud.attrs.get("classification")
    if point_classes is not None:
        if cls is None:
            raise ValueError(
                f"point_classes={point_classes!r}: {path} is a {cloud.format} file, which has no ASPRS classes"
            )
        wanted = tuple(int(c) for c in np.atleast_1d(point_classes))
    elif cls is not None and (cls == BUILDING_CLASS).any():
        wanted = (BUILDING_CLASS,)
    else:
        wanted = None
    keep = ok if wanted is None else ok & np.isin(cls, wanted)
    if not keep.any():
        if wanted is None:
            raise InputError(path, "has no points with finite coordinates", fix="check the file's content")
        have = ", ".join(str(c) for c in np.unique(cls)) or "none"
        raise InputError(
            path,
            f"has no points of ASPRS class{'es' if len(wanted) > 1 else ''} {', '.join(map(str, wanted))} "
            f"(its classes: {have})",
            fix="give the classes of the building points with point_classes=",
        )
    return keep, wanted


def _split_mode(cloud: Cloud, footprints, split, wanted) -> str:
    if split is None:
        if footprints is not None:
            return "footprints"
        return "dbscan" if wanted is not None and BUILDING_CLASS in wanted else "none"
    if split not in SPLITS:
        raise ValueError(f"split={split!r} is not one of {', '.join(SPLITS)}")
    if split == "footprints" and footprints is None:
        raise ValueError("split='footprints' needs the footprints (footprints=, --footprints FILE)")
    if split != "footprints" and footprints is not None:
        raise ValueError(f"footprints= is used by split='footprints', not by split={split!r}")
    if split == "point_source_id" and "point_source_id" not in cloud.attrs:
        raise InputError(cloud.path, f"a {cloud.format} file has no point source ids", fix="use split='dbscan'")
    return split


def buildings(cloud: Cloud, meta: dict, crs, footprints, split, point_classes):
    """Yield the BuildingPoints of ``cloud`` (see the module docstring)."""
    path = cloud.path
    given = georef.as_crs(crs, path)
    if given is not None and cloud.crs is not None and not given.equals(cloud.crs):
        log.warning("%s: crs=%s replaces the file's CRS %s", path, given.name, cloud.crs.name)
    crs = given if given is not None else cloud.crs
    n = len(cloud.xyz)
    meta.update(format=cloud.format, version=cloud.version, crs=crs, n_points=n)
    if n == 0:
        raise InputError(path, "has no points", fix=f"check that this is a non-empty {cloud.format} point cloud")
    keep, wanted = _kept(cloud, point_classes)
    mode = _split_mode(cloud, footprints, split, wanted)
    pos = np.flatnonzero(keep)
    meta.update(n_kept=len(pos), split=mode, point_classes=wanted)
    x, y = cloud.xyz[pos, 0], cloud.xyz[pos, 1]
    stem = os.path.splitext(os.path.basename(path))[0]
    if mode == "footprints":
        ids, geoms, rows = splits.read_footprints(footprints, crs, path)
        groups = [(ids[k], sel, geoms[k], rows[k]) for k, sel in splits.by_footprints(x, y, geoms)]
        where = f"in any of the {len(ids)} footprints of {os.fspath(footprints)}"
        fix = "check that the footprints cover the cloud and that both CRSs are right"
    elif mode == "dbscan":
        groups = [(f"{stem}/building{k}", sel, None, {}) for k, sel in enumerate(splits.by_dbscan(x, y), 1)]
        where = f"in a DBSCAN cluster ({splits.DBSCAN_MIN_POINTS} points within {splits.DBSCAN_EPS} m)"
        fix = "use split='none'"
    elif mode == "point_source_id":
        values, sels = splits.groups_of(cloud.attrs["point_source_id"][pos].astype(np.int64))
        groups = [(f"{stem}/source{v}", sel, None, {}) for v, sel in zip(values, sels)]
        where, fix = "with a point source id", None
    else:
        groups = [(stem, np.arange(len(pos)), None, {})]
    del x, y  # held for the whole read otherwise
    if not groups:
        raise InputError(path, f"none of the {len(pos)} building points lies {where}", fix=fix)
    taken = sum(len(g[1]) for g in groups)
    log.info("%s: %d buildings (split %s), %d of %d kept points", path, len(groups), mode, taken, len(pos))
    base = {"source_path": os.path.abspath(path), "format": cloud.format, "split": mode}
    ground = _ground_points(cloud, wanted)
    for bid, sel, geom, extra in groups:
        attrs = {**extra, **base}
        z = _ground_z(ground, cloud.xyz[pos[sel]])
        if z is not None:
            attrs["ground_z"] = z
        yield _building(cloud, pos[sel], bid, crs, geom, attrs)


def _ground_points(cloud: Cloud, wanted):
    """(g, 3) the terrain points (ASPRS ``GROUND_CLASSES``) kept as context when the
    building points are chosen by class; None otherwise."""
    cls = cloud.attrs.get("classification")
    if cls is None or wanted is None:
        return None
    g = np.isin(cls, GROUND_CLASSES) & ~np.isin(cls, wanted) & np.isfinite(cloud.xyz).all(axis=1)
    return cloud.xyz[g] if g.any() else None


def _ground_z(ground, building):
    """Median height of the terrain points within ``GROUND_RADIUS`` (x, y) of a
    building's points (k, 3): its ground level (``attributes["ground_z"]``, real z),
    or None without terrain points near it."""
    if ground is None or not len(building):
        return None
    from scipy.spatial import cKDTree

    lo, hi = building[:, :2].min(axis=0) - GROUND_RADIUS, building[:, :2].max(axis=0) + GROUND_RADIUS
    near = ground[((ground[:, :2] >= lo) & (ground[:, :2] <= hi)).all(axis=1)]
    if not len(near):
        return None
    d, _ = cKDTree(building[:, :2]).query(near[:, :2], distance_upper_bound=GROUND_RADIUS)
    z = near[np.isfinite(d), 2]
    return float(np.median(z)) if len(z) else None


def _building(cloud: Cloud, p: np.ndarray, bid: str, crs, footprint, attributes: dict) -> BuildingPoints:
    """The BuildingPoints of the file's points ``p`` (k,) int64; ``footprint`` in real x, y."""
    real = cloud.xyz[p]
    origin = np.floor(real.min(axis=0))
    if footprint is not None:
        import shapely

        footprint = shapely.affinity.translate(footprint, -origin[0], -origin[1])
    return BuildingPoints(
        id=bid,
        points=real - origin,
        origin=origin,
        crs=crs,
        index=p,
        point_attributes={k: v[p] for k, v in cloud.attrs.items()},
        footprint=footprint,
        attributes=attributes,
    )
