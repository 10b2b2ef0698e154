"""Roof / wall / ground per point, from the segments' planes and heights.

Rules (the mesh classifier's, ``classify.py``, on the point's segment plane; a
point in no segment uses its own oriented normal):

* ``phi``: elevation of the plane's normal above the horizontal, degrees.
  ``phi < wall_angle`` (10 degrees, as for meshes): **WallSurface**; otherwise
  **RoofSurface**, unless the segment is the building's ground:
* **GroundSurface**: the segments within ``ground_angle`` (10 degrees) of
  horizontal whose lowest point is within ``ground_tol`` (1 m: terrain steps)
  of the building's ground level, when the building stands over them: at
  least half of the points of the other non-vertical segments (the roofs) lie
  above their outline (x, y inside the convex hull of all their points, and
  higher). They are decided together: a ground plate is often several segments.
  The ground level is ``attributes["ground_z"]`` (terrain points around the
  building, where the reader had them), else the
  building's lowest point. A low flat roof (a garage at the building's lowest
  level) is a roof: the rest of the building is beside it, not over it.
* OuterCeilingSurface needs to know which side of a horizontal plane is
  outside, which a point's normal does not tell: not produced from points.

Confidence: as for meshes, the distance of ``phi`` from the wall / roof
boundary divided by ``wall_angle``, clipped to [0, 1]; halved for points in no
segment (their own normal, noisier than a plane fitted to many points).
"""

from __future__ import annotations

import numpy as np

from ..classes import SurfaceClass
from .planes import Planes

ROOF, WALL, GROUND = str(SurfaceClass.ROOF), str(SurfaceClass.WALL), str(SurfaceClass.GROUND)
WALL_ANGLE = 10.0
GROUND_ANGLE = 10.0
GROUND_TOL = 1.0


def orient_planes(planes: Planes, center_xy: np.ndarray) -> np.ndarray:
    """(s, 3) plane normals up (non-vertical planes, as ``fit_planes`` gives them) or,
    for planes within ``WALL_ANGLE`` of vertical, outward: pointing away from
    ``center_xy`` (2,) (the footprint's centroid) in the horizontal plane."""
    n = np.array(planes.normal, np.float64, copy=True)
    if not len(n):
        return n
    vertical = np.abs(n[:, 2]) < np.sin(np.radians(WALL_ANGLE))
    out = np.einsum("ij,ij->i", n[:, :2], planes.centroid[:, :2] - center_xy) < 0
    n[vertical & out] *= -1.0
    return n


def _ground_segments(points, labels, planes: Planes, normals, ground_z, ground_angle, ground_tol):
    """(s,) bool: the segments that are the building's ground (see the module rules).

    The candidates (near-horizontal, lowest point within ``ground_tol`` of the
    ground level) are decided together: a ground plate is often several
    segments (steps of the terrain, parts split by a courtyard), and the
    building stands over their union, not over each."""
    from scipy.spatial import Delaunay

    s = len(planes.count)
    out = np.zeros(s, bool)
    ok = labels >= 0
    z_min = np.full(s, np.inf)
    np.minimum.at(z_min, labels[ok], points[ok, 2])
    flat = np.abs(normals[:, 2]) >= np.cos(np.radians(ground_angle))
    cand = flat & (z_min - ground_z <= ground_tol)
    if not cand.any():
        return out
    roofish = np.abs(normals[:, 2]) >= np.sin(np.radians(WALL_ANGLE))  # not a wall
    on_cand = ok & cand[np.maximum(labels, 0)]
    # what stands over the ground: the points of the other non-vertical segments (walls
    # stand on its outline, half in and half out of it)
    rest = points[ok & (roofish & ~cand)[np.maximum(labels, 0)]]
    if len(rest) == 0 or on_cand.sum() < 3:
        return out
    try:
        hull = Delaunay(points[on_cand, :2])
    except Exception:  # noqa: BLE001 - collinear points: no outline
        return out
    top = float(points[on_cand, 2].max())
    above = (hull.find_simplex(rest[:, :2]) >= 0) & (rest[:, 2] > top + ground_tol)
    if above.mean() >= 0.5:
        out[cand] = True
    return out


def classify_points(
    points: np.ndarray,
    labels: np.ndarray,
    planes: Planes,
    point_normals: np.ndarray,
    center_xy: np.ndarray,
    *,
    ground_z: float | None = None,
    wall_angle: float = WALL_ANGLE,
    ground_angle: float = GROUND_ANGLE,
    ground_tol: float = GROUND_TOL,
):
    """Class, confidence and normal of each point.

    points (n, 3), labels (n,) (-1: no segment), planes of the segments,
    point_normals (n, 3) oriented unit normals, center_xy (2,) the footprint's centroid.
    Returns classes (n,) str, confidence (n,) float64, normals (n, 3) (the segment's
    oriented plane normal, or the point's own) and the segments' oriented normals
    (s, 3): up for roofs, out for walls, down for the ground.
    """
    n = len(points)
    seg_n = orient_planes(planes, center_xy)
    has = labels >= 0
    normals = np.where(has[:, None], seg_n[np.maximum(labels, 0)] if len(seg_n) else 0.0, point_normals)
    phi = np.degrees(np.arcsin(np.clip(np.abs(normals[:, 2]), 0.0, 1.0)))
    classes = np.where(phi < wall_angle, WALL, ROOF).astype(object)
    if n and len(seg_n):
        gz = float(points[:, 2].min()) if ground_z is None else float(ground_z)
        ground = _ground_segments(points, labels, planes, seg_n, gz, ground_angle, ground_tol)
        on = has & ground[np.maximum(labels, 0)]
        classes[on] = GROUND
        seg_n[ground] *= -1.0  # the ground's outside is below it
        normals[on] *= -1.0
    conf = np.clip(np.abs(phi - wall_angle) / wall_angle, 0.0, 1.0)
    conf = np.where(has, conf, 0.5 * conf)
    return classes.astype(str), conf, normals, seg_n
