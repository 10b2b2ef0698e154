"""COLLADA (.dae) reader: the buildings of a document, placed by its geographic location.

The document is read into polygons by ``model.load_model`` (safety and
the scene graph are described there, units and axes in ``document``).

Georeference: COLLADA 1.5 ``<asset><coverage><geographic_location>``
(longitude, latitude, altitude in WGS84; pycollada does not parse it, it is read
from the XML here, in 1.4.1 documents too) places the model with a topocentric
east-north-up frame at that point (``georef.enu_to_crs``): the output is in the
local UTM zone, 3D, ellipsoidal heights; the altitude is taken as ellipsoidal
whatever its ``mode`` (recorded in ``attributes["altitude_mode"]``). Without it
the model is local: ``crs=None``, ``attributes["georef"] == "none"``.

Splitting (``split=``): ``"node"`` (default) one building per top-level node of
the visual scene that holds geometry (id = node name or id, else
``<file stem>/<index>``); ``"scene"`` the whole scene as one building (id = file
stem); ``"component"`` one building per connected component of the scene's
polygons over shared (coincident) vertices (id = ``<file stem>/<index>``).

Material names equal to a surface class (``RoofSurface``, ``WallSurface``, ...,
as the writer here writes them) become the polygons' ``truth`` unless
``truth_from_material=False``; every polygon's ``attributes["material"]`` is the
bound material's name.
"""

from __future__ import annotations

import logging
import os

import numpy as np
import pyproj

from ... import georef
from ...classes import NAMES
from ...errors import InputError
from ...features import unique_rows
from ...mesh import BuildingMesh
from ...polygons import SourcePolygon, split_rings
from .. import register_reader
from .model import ColladaModel, ModelPart, _stem, load_model

#: one logger for the format (reader and writer), named as before the split
log = logging.getLogger("citymesh_seg.io.collada")

_SPLITS = ("node", "scene", "component")
_WGS84_3D = pyproj.CRS.from_epsg(4979)


# --------------------------------------------------------- building assembly
def components(points: np.ndarray, sizes: np.ndarray, tol: float | None = None) -> np.ndarray:
    """(P,) int64 connected-component label of each polygon over shared vertices.

    Points closer than about ``tol`` (default 1e-9 of the extent, at least 1e-9,
    as ``BuildingMesh.from_polygons`` merges them) count as one vertex. Labels are
    numbered in order of first appearance.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    P = len(sizes)
    if P == 0:
        return np.zeros(0, np.int64)
    lo = points.min(axis=0)
    extent = float(np.ptp(points, axis=0).max())
    tol = max(extent * 1e-9, 1e-9) if tol is None else tol
    q = np.round((points - lo) / tol).astype(np.int64)
    _, vid, _ = unique_rows(q)
    poly = np.repeat(np.arange(P), sizes)
    nv = int(vid.max()) + 1
    g = coo_matrix((np.ones(len(vid)), (poly, P + vid)), shape=(P + nv, P + nv))
    _, lab = connected_components(g, directed=False)
    lab = lab[:P]
    _, first = np.unique(lab, return_index=True)
    order = np.argsort(np.argsort(first))  # component -> rank of its first polygon
    uniq = np.unique(lab)
    return order[np.searchsorted(uniq, lab)].astype(np.int64)


def select(part: ModelPart, mask: np.ndarray, id: str) -> ModelPart:
    """The polygons of ``part`` where ``mask`` (P,) is true."""
    pt_mask = np.repeat(mask, part.sizes)
    return ModelPart(id, part.points[pt_mask], part.sizes[mask], part.materials[mask], part.node)


def build_mesh(
    part: ModelPart, points: np.ndarray, *, crs=None, attributes=None, truth_from_material: bool = True
) -> BuildingMesh:
    """A BuildingMesh from a part's polygons with ``points`` (N, 3) as real coordinates.

    Polygons with non-finite coordinates are left out and listed in ``skipped``.
    """
    sizes = part.sizes
    starts = np.r_[0, np.cumsum(sizes)[:-1]]
    finite = np.isfinite(points).all(axis=1)
    ok = np.logical_and.reduceat(finite, starts) if len(sizes) else np.zeros(0, bool)
    ok &= sizes > 0
    skipped = tuple((f"{part.id}/polygon{i}", "non-finite coordinates") for i in np.flatnonzero(~ok & (sizes > 0)))
    rings = split_rings(points, sizes)
    mats = part.materials
    attr_of = {m: {"material": m} for m in set(mats.tolist())}
    truth_of = {m: (m if truth_from_material and m in NAMES else None) for m in attr_of}
    polys = [
        SourcePolygon(None, (rings[i],), truth=truth_of[mats[i]], attributes=attr_of[mats[i]])
        for i in np.flatnonzero(ok)
    ]
    return BuildingMesh.from_polygons(part.id, polys, crs=crs, attributes=attributes or {}, skipped=skipped)


def _unique_ids(ids):
    seen: dict = {}
    out = []
    for i in ids:
        if i in seen:
            seen[i] += 1
            out.append(f"{i}/{seen[i]}")
        else:
            seen[i] = 0
            out.append(i)
    return out


def split_parts(model: ColladaModel, split: str, stem: str) -> list:
    """ModelParts for one split mode (``node``, ``scene`` or ``component``)."""
    if split not in _SPLITS:
        raise ValueError(f"split={split!r}: choose one of {', '.join(_SPLITS)}")
    if split == "node":
        parts = list(model.parts)
        for p, new in zip(parts, _unique_ids([p.id for p in parts])):
            p.id = new
        return parts
    whole = model.merged(stem)
    if split == "scene":
        return [whole] if whole.n_polygons else []
    lab = components(whole.points, whole.sizes)
    return [select(whole, lab == k, f"{stem}/{k}") for k in range(int(lab.max()) + 1 if len(lab) else 0)]


@register_reader("Collada", ".dae")
def read_collada(path, meta: dict, *, split: str = "node", truth_from_material: bool = True, georeference: bool = True):
    """Yield the buildings of a COLLADA file (see the module docstring).

    Parameters
    ----------
    path : str | PathLike
    meta : dict filled with ``format``, ``version``, ``crs``, ``unit_meter``, ``up_axis``, ``georef``
    split : "node" | "scene" | "component"
    truth_from_material : material names equal to a surface class become ``truth``
    georeference : place the model at its ``<geographic_location>`` when it has one

    Yields
    ------
    BuildingMesh, real coordinates in metres: local model frame (crs None) or the
    local UTM zone (3D) when georeferenced.
    """
    if split not in _SPLITS:
        raise ValueError(f"split={split!r}: choose one of {', '.join(_SPLITS)}")
    path = str(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise InputError(path, f"cannot be opened ({exc.strerror})") from None
    model = load_model(data, path)
    stem = _stem(path)
    geo = model.geographic_location if georeference else None
    crs = None
    if geo is not None:
        crs = georef.metric_crs_for(_WGS84_3D, geo.longitude, geo.latitude)
        kind = "collada_geographic_location"
    else:
        kind = "none"
        # the registry warns once per file that has no CRS (and says how to give one)
        log.info("%s: the model is not georeferenced (no <geographic_location>); coordinates are local metres", path)
    meta.update(version=model.version, crs=crs, unit_meter=model.unit_meter, up_axis=model.up_axis, georef=kind)
    base = {
        "format": "Collada",
        "version": model.version,
        "unit_meter": model.unit_meter,
        "unit_name": model.unit_name,
        "up_axis": model.up_axis,
        "georef": kind,
        "source_path": os.path.abspath(path),
        "authoring_tool": model.authoring_tool,
    }
    if geo is not None:
        base.update(geographic_location=(geo.longitude, geo.latitude, geo.altitude), altitude_mode=geo.altitude_mode)
    parts = split_parts(model, split, stem)
    if not parts:
        raise InputError(path, "the scene has no polygons (only lines, points or empty geometry)")
    for part in parts:
        pts = part.points
        if geo is not None:
            pts, _ = georef.enu_to_crs(pts, geo.longitude, geo.latitude, geo.altitude, dst=crs)
        attrs = dict(base, node=part.node, split=split)
        yield build_mesh(part, pts, crs=crs, attributes=attrs, truth_from_material=truth_from_material)
