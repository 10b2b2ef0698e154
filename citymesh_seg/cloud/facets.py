"""Facets: each planar region of a building's points as polygons in its plane.

For each region the points are projected into its plane's 2D frame (x, y for a
plane more than ``WALL_ANGLE`` from vertical, so that a footprint can clip it;
along-wall and z for a wall) and outlined by an **alpha shape**: the union of
the Delaunay triangles whose circumradius is below ``ALPHA`` times the median
distance between neighbouring points (holes larger than that are kept: a
chimney, a courtyard). Each point stands for a patch of about two median
spacings (uniformly random points at density rho are 0.5 / sqrt(rho) from
their nearest neighbour, the patch side is 1 / sqrt(rho)), so the outline is
grown by half a patch, ``GROW`` spacings (mitred), to the surface the points
sampled, then simplified by half a spacing. A roof facet is clipped
to the building's footprint where the split gave one (``snap_to_footprint``).
The polygons are lifted back onto the plane and become a mesh (``BuildingMesh
.from_polygons``) whose Segmentation has the facet's segment, class, confidence
and oriented normal: the GIS, CityGML and CityJSON writers take it as they take
any building.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import Delaunay, cKDTree

from ..mesh import BuildingMesh
from ..polygons import SourcePolygon
from ..result import Segmentation
from .labels import WALL_ANGLE

#: alpha of the outline, in median neighbour spacings
ALPHA = 3.0
#: the outline grows by this many median spacings: half the side of the patch each
#: point stands for (a point's nearest neighbour is about half that side away)
GROW = 1.0


def _spacing(uv: np.ndarray) -> float:
    d, _ = cKDTree(uv).query(uv, k=2)
    return float(np.median(d[:, 1]))


def outline(uv: np.ndarray, alpha: float = ALPHA):
    """Polygon (or MultiPolygon, holes kept) of 2D points (m, 2): the alpha shape,
    grown by half the median spacing and simplified; None when the points span
    no area."""
    if len(uv) < 3:
        return None
    try:
        tri = Delaunay(uv).simplices
    except Exception:  # noqa: BLE001 - qhull: collinear or coincident points
        return None
    spacing = _spacing(uv)
    if not spacing > 0:
        return None
    a, b, c = uv[tri[:, 0]], uv[tri[:, 1]], uv[tri[:, 2]]
    la, lb, lc = np.linalg.norm(b - c, axis=1), np.linalg.norm(c - a, axis=1), np.linalg.norm(a - b, axis=1)
    area2 = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = la * lb * lc / (2.0 * area2)
    keep = np.isfinite(radius) & (radius < alpha * spacing)
    if not keep.any():
        return None
    shape = shapely.coverage_union_all(shapely.polygons(uv[tri[keep]]))
    shape = shape.buffer(GROW * spacing, join_style="mitre", mitre_limit=2.0)
    shape = shapely.simplify(shape, 0.5 * spacing, preserve_topology=True)
    return None if shape.is_empty else shape


def _parts(shape):
    return [g for g in getattr(shape, "geoms", [shape]) if g.geom_type == "Polygon" and not g.is_empty]


def _frame(normal: np.ndarray):
    """2D frame of a plane: ("xy", None) when it is more than WALL_ANGLE from vertical,
    else ("wall", along) with ``along`` the horizontal unit vector in the plane."""
    if abs(normal[2]) >= np.sin(np.radians(WALL_ANGLE)):
        return "xy", None
    along = np.array([-normal[1], normal[0], 0.0])
    return "wall", along / (np.linalg.norm(along) or 1.0)


def _lift(ring2d: np.ndarray, kind, along, normal, offset) -> np.ndarray:
    """(k, 2) frame coordinates -> (k, 3) points on the plane ``normal . x = offset``."""
    if kind == "xy":
        z = (offset - ring2d @ normal[:2]) / normal[2]
        return np.column_stack([ring2d, z])
    base = normal * offset  # the plane's point nearest the origin
    h = base + ring2d[:, :1] * along
    return np.column_stack([h[:, :2], ring2d[:, 1]])


def facet_polygons(points, regions, planes, normals, *, footprint=None, snap_to_footprint=True):
    """SourcePolygons (rings in local coordinates) of every region and the region of
    each: ``(polygons, region_of_polygon (p,) int64)``.

    points (n, 3) local, regions (n,) (-1: none), planes (``planes.Planes``),
    normals (s, 3) the regions' oriented normals, footprint in local x, y or None.
    """
    polys, owner = [], []
    for r in range(len(planes.count)):
        mine = regions == r
        if mine.sum() < 3:
            continue
        nrm, off = planes.normal[r], planes.offset[r]
        kind, along = _frame(nrm)
        p = points[mine]
        uv = p[:, :2] if kind == "xy" else np.column_stack([p[:, :2] @ along[:2], p[:, 2]])
        shape = outline(uv)
        if shape is not None and kind == "xy" and snap_to_footprint and footprint is not None:
            shape = shape.intersection(footprint)
        for part in _parts(shape) if shape is not None else []:
            rings = [np.asarray(part.exterior.coords)[:-1]] + [np.asarray(h.coords)[:-1] for h in part.interiors]
            rings3 = tuple(_lift(np.asarray(rg)[:, :2], kind, along, nrm, off) for rg in rings if len(rg) >= 3)
            if rings3:
                polys.append(SourcePolygon(id=None, rings=rings3))
                owner.append(r)
    return polys, np.asarray(owner, np.int64)


def facet_segmentation(cloud, regions, segments, planes, normals, classes, confidence, *, method=None, params=None):
    """The facets of one building as a Segmentation of a mesh of facet polygons, or None.

    cloud : BuildingPoints; regions (n,) planar region of each point; segments (n,)
    the method's segment of each point (the facet's segment is its points' most
    common one); planes / normals (s, 3) of the regions; classes (n,) and
    confidence (n,) per point (a facet takes its points' majority class and mean
    confidence).
    """
    polys, owner = facet_polygons(cloud.points, regions, planes, normals, footprint=cloud.footprint)
    if not polys:
        return None
    s = len(planes.count)
    ok = regions >= 0
    r, seg, cls = regions[ok], segments[ok], classes[ok]
    seg_of = _majority(r, seg, s)
    names, ci = np.unique(cls, return_inverse=True)
    cls_of = names[_majority(r, ci.reshape(-1), s)]
    conf_of = np.bincount(r, confidence[ok], s) / np.maximum(np.bincount(r, minlength=s), 1)
    real = [SourcePolygon(p.id, tuple(rg + cloud.origin for rg in p.rings)) for p in polys]
    ids = [f"{cloud.id}/facet{i}" for i in range(len(real))]
    real = [SourcePolygon(i, p.rings) for i, p in zip(ids, real)]
    mesh = BuildingMesh.from_polygons(
        cloud.id, real, origin=cloud.origin, crs=cloud.crs, source_crs=cloud.source_crs, attributes=cloud.attributes
    )
    if mesh.n_faces == 0:
        return None
    kept = np.array([ids.index(p.id) for p in mesh.polygons], np.int64)
    face_region = owner[kept][mesh.face_polygon]
    return Segmentation.build(
        mesh,
        seg_of[face_region],
        cls_of[face_region],
        conf_of[face_region],
        normals[face_region],
        method=method,
        params=params,
    )


def _majority(groups: np.ndarray, values: np.ndarray, n_groups: int) -> np.ndarray:
    """(n_groups,) the most common value (ints >= 0) within each group (0 for an empty group)."""
    if not len(values):
        return np.zeros(n_groups, np.int64)
    nv = int(values.max()) + 1
    counts = np.bincount(groups * nv + values, minlength=n_groups * nv).reshape(n_groups, nv)
    return counts.argmax(axis=1)
