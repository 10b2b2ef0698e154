"""Splitting one cloud into buildings: by footprints, by DBSCAN, by LAS point source id.

Every function takes the kept points' real x, y (n,) float64 and returns groups
``(positions, ...)``: positions (k,) int64 into those points, ascending (file
order), each point in at most one group; points in no group are dropped.

Footprints (:func:`read_footprints`, :func:`by_footprints`): any vector file
geopandas / pyogrio reads (GeoPackage, SpatiaLite, Shapefile, GeoJSON, ...),
its first layer, polygons and multipolygons only (other geometries are left out
with a warning, invalid ones repaired with ``shapely.make_valid``). They are
reprojected to the cloud's horizontal CRS; a cloud or footprints without a CRS
while the other has one is a CRSError (nothing can say they match). A point
belongs to a footprint that contains it (``shapely.contains_xy``: the boundary
is outside); a point inside two overlapping footprints goes to the first in the
file's order. The building id is the first column of :data:`ID_COLUMNS` the
layer has (case-insensitive; the BGT's ``gml_id``), else ``<footprints
stem>/<row number from 1>``; an id given twice gets ``#2``, ``#3``, ...

DBSCAN (:func:`by_dbscan`): Open3D's ``cluster_dbscan`` on the points' x, y
(z = 0, so that a building's roof and walls are one cluster), with
:data:`DBSCAN_EPS` and :data:`DBSCAN_MIN_POINTS`; noise (label -1) is dropped;
clusters are numbered from 1 in the order of their first point in the file.
"""

from __future__ import annotations

import logging
import math
import os

import numpy as np

from ... import georef
from ...errors import CRSError, InputError, require

log = logging.getLogger(__name__)

#: DBSCAN neighbourhood radius in the x, y plane (metres). Airborne LiDAR has 4-25
#: points/m2 (0.2-0.5 m spacing) on roofs: 1 m bridges a roof's gaps (chimneys, a
#: missed scan line) and stays below the 2-4 m between detached houses; semi-detached
#: houses that touch are one cluster (footprints split those).
DBSCAN_EPS = 1.0
#: points within DBSCAN_EPS (itself included) that make a core point: 10 is a disc of
#: 1 m radius at 3 points/m2, so sparse noise (birds, cranes' cables) is dropped
DBSCAN_MIN_POINTS = 10
#: columns taken as the footprint's building id, first present wins (case-insensitive)
ID_COLUMNS = ("identificatie", "gml_id", "id", "fid")


def _values(row: dict) -> dict:
    """The footprint's columns as attributes: strings and numbers as they are (numpy
    scalars as Python ones), dates and others as text; None / NaN left out."""
    out = {}
    for k, v in row.items():
        if hasattr(v, "item") and not isinstance(v, (str, bytes)):
            v = v.item()
        if v is None or (isinstance(v, float) and math.isnan(v)):
            continue
        out[str(k)] = v if isinstance(v, (str, int, float, bool)) else str(v)
    return out


def read_footprints(footprints, cloud_crs, cloud_path):
    """The footprint polygons of ``footprints`` in the cloud's horizontal CRS.

    Returns
    -------
    ids : list[str]                 building id of each footprint
    geoms : list[shapely geometry]  Polygon / MultiPolygon in real x, y of ``cloud_crs``
    rows : list[dict]               the footprint's other columns (see :func:`_values`)
    """
    path = os.fspath(footprints)
    if not os.path.isfile(path):
        raise InputError(
            path,
            "footprints file " + ("does not exist" if not os.path.exists(path) else "is not a file"),
            fix="give --footprints the path of a vector file (GeoPackage, SpatiaLite, Shapefile, ...)",
        )
    gpd = require("geopandas", "gis", "reading footprints")
    shapely = require("shapely", "gis", "reading footprints")
    try:
        df = gpd.read_file(path)
    except Exception as exc:  # pyogrio's DataSourceError, a missing driver, ...
        raise InputError(path, f"cannot be read as footprints ({exc})", fix="give a vector file GDAL reads") from None
    if df.crs is None and cloud_crs is not None:
        raise CRSError(
            path,
            f"the footprints have no CRS, the cloud is in {cloud_crs.name}: they cannot be matched",
            fix="give the footprints file a CRS (ogr2ogr -a_srs EPSG:XXXX)",
        )
    if cloud_crs is None and df.crs is not None:
        raise CRSError(
            cloud_path,
            f"the cloud has no CRS, the footprints {path} are in {df.crs.name}: they cannot be matched",
            fix="give the cloud's CRS with --crs EPSG:XXXX (Python: crs=; AHN: EPSG:7415)",
        )
    if cloud_crs is not None and not georef.horizontal(cloud_crs).equals(df.crs, ignore_axis_order=True):
        df = df.to_crs(georef.horizontal(cloud_crs))
    geom = df.geometry.values
    poly = np.asarray(df.geom_type.isin(["Polygon", "MultiPolygon"])) & ~np.asarray(shapely.is_empty(geom))
    if not poly.all():
        log.warning("%s: %d footprints that are not polygons left out", path, int((~poly).sum()))
    df = df[poly]
    if not len(df):
        raise InputError(path, "has no polygon footprints", fix="give the building footprint polygons")
    geoms = np.asarray(df.geometry.values)
    bad = ~shapely.is_valid(geoms)
    if bad.any():
        geoms[bad] = shapely.make_valid(geoms[bad])
        log.info("%s: %d invalid footprints repaired (make_valid)", path, int(bad.sum()))
    lower = {c.lower(): c for c in df.columns if c != df.geometry.name}
    col = next((lower[c] for c in ID_COLUMNS if c in lower), None)
    stem = os.path.splitext(os.path.basename(path))[0]
    raw = [str(v) for v in df[col]] if col else [f"{stem}/{k + 1}" for k in range(len(df))]
    seen: dict = {}
    ids = []
    for i in raw:
        seen[i] = seen.get(i, 0) + 1
        ids.append(i if seen[i] == 1 else f"{i}#{seen[i]}")
    rows = [_values(r) for r in df.drop(columns=df.geometry.name).to_dict("records")]
    return ids, list(geoms), rows


def by_footprints(x: np.ndarray, y: np.ndarray, geoms) -> list:
    """``[(footprint number, positions)]`` of the footprints that contain points.

    A loop over the footprints, vectorized over the points: the candidates of a
    footprint are the points in its bounding box (a binary search on the points
    sorted by x), tested with ``shapely.contains_xy``; a point already taken by an
    earlier footprint is not taken again.
    """
    import shapely

    order = np.argsort(x, kind="stable")
    xs = x[order]
    free = np.ones(len(x), bool)
    out = []
    for k, g in enumerate(geoms):
        x0, y0, x1, y1 = g.bounds
        cand = order[np.searchsorted(xs, x0, "left") : np.searchsorted(xs, x1, "right")]
        cand = cand[free[cand] & (y[cand] >= y0) & (y[cand] <= y1)]
        inside = np.sort(cand[shapely.contains_xy(g, x[cand], y[cand])])
        if len(inside):
            free[inside] = False
            out.append((k, inside))
    return out


def by_dbscan(x: np.ndarray, y: np.ndarray, eps: float = DBSCAN_EPS, min_points: int = DBSCAN_MIN_POINTS) -> list:
    """``[positions]`` of the DBSCAN clusters of the points in x, y, in the order of
    their first point; noise dropped (see the module docstring)."""
    o3d = require("open3d", "pointcloud", "splitting a cloud into buildings (DBSCAN)")
    xyz = np.stack([x, y, np.zeros_like(x)], axis=1)
    xyz -= np.floor(xyz.min(axis=0)) if len(xyz) else 0.0  # local: Open3D's KD tree in float64 anyway
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        labels = np.asarray(pc.cluster_dbscan(eps=float(eps), min_points=int(min_points), print_progress=False))
    return groups_of(labels)[1]


def groups_of(labels: np.ndarray) -> tuple:
    """The values of ``labels`` (n,) int (negative: none) and ``[positions]`` of each,
    in the order of their first position."""
    ok = np.flatnonzero(labels >= 0)
    if not len(ok):
        return np.zeros(0, labels.dtype), []
    values, first = np.unique(labels[ok], return_index=True)
    rank = np.argsort(first, kind="stable")
    by_value = ok[np.argsort(labels[ok], kind="stable")]
    parts = np.split(by_value, np.cumsum(np.bincount(np.searchsorted(values, labels[ok]), minlength=len(values)))[:-1])
    return values[rank], [parts[r] for r in rank]
