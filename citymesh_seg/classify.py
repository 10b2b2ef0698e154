"""Roof / wall / ground classification of the faces of a building.

Rules (on consistently outward-oriented normals, see ``orient.py``; the input's
orientation and its ``truth`` are never read):

* ``φ = asin(n_z)``, the normal's elevation above the horizontal, degrees.
* ``|φ| < wall_angle`` (default 10°): **WallSurface**.
* ``φ ≥ wall_angle``: **RoofSurface** (up-facing).
* ``φ ≤ −wall_angle`` (down-facing): **GroundSurface** when the face is at the
  bottom of the building, **OuterCeilingSurface** otherwise (overhang, eaves,
  passage or arcade ceiling). "Not at the bottom" means either that a vertical
  ray from the face's centroid downwards hits another face of the building
  (something of the building is below it), or that a face sharing an edge with
  it reaches more than ``clearance`` (default 1.8 m, an opening a person walks
  under) below it while the face is more than ``clearance`` above the
  building's lowest point. A connected region of down-facing faces is decided
  as a whole (one eaves strip, one ground plate).
* ClosureSurface and OuterFloorSurface are not produced from geometry alone: a
  closure face or a balcony floor looks like a wall or a roof; they are kept only
  when a segment-level vote of a labeled model says so (never from ``truth``).

Confidence per face: the distance of ``φ`` from the nearest class boundary,
divided by ``wall_angle`` and clipped to [0, 1] (1 = clearly that class); for
``per="segment"`` the area share of the winning class in the segment.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .classes import FACE_CLASSES, SurfaceClass
from .features import joined_meshes, ranges
from .figures import vote
from .mesh import BuildingMesh, _frozen
from .result import Segmentation

ROOF, WALL, GROUND = SurfaceClass.ROOF, SurfaceClass.WALL, SurfaceClass.GROUND
CEILING = SurfaceClass.OUTER_CEILING  # overhangs, eaves, passage ceilings (not a room's CeilingSurface)
#: the classes a segmentation gives a face (the last two only by a segment vote of a labeled model)
CLASSES = FACE_CLASSES


#: (query, target) pairs tested at once by ``_rays_hit_below``
RAY_PAIRS = 4_000_000


def _rays_hit_below(vertices, faces, normals, queries, eps, group=None):
    """For each query face, does a vertical ray down from its centroid hit another face?

    ``group`` (m,) int64, non-decreasing: the building of each face when several are
    back to back (a ray only meets its own building's faces); ``eps`` a scalar or
    (q,) per query. Vectorized over (query, target) pairs of one building, in
    chunks, with an xy bounding-box prefilter; vertical faces (zero xy area) are not
    targets. Returns (q,) bool.
    """
    tri = vertices[faces]  # (m, 3, 3)
    group = np.zeros(len(faces), np.int64) if group is None else group
    targets = np.flatnonzero(np.abs(normals[:, 2]) > 1e-6)
    t = tri[targets]
    lo, hi = t[:, :, :2].min(axis=1), t[:, :, :2].max(axis=1)
    ng = int(group[-1]) + 1 if len(group) else 0
    t_count = np.bincount(group[targets], minlength=ng)
    t_start = np.r_[0, np.cumsum(t_count)[:-1]]
    c = tri[queries].mean(axis=1)
    qg = group[queries]
    per_q = t_count[qg]
    z_top = c[:, 2] - np.broadcast_to(eps, (len(queries),))
    hit = np.zeros(len(queries), bool)
    upto = np.cumsum(per_q)
    s = 0
    while s < len(queries):
        e = max(s + 1, int(np.searchsorted(upto, (upto[s - 1] if s else 0) + RAY_PAIRS, side="right")))
        qi = np.repeat(np.arange(s, e), per_q[s:e])
        ti = ranges(t_start[qg[s:e]], per_q[s:e])
        p = c[qi, :2]
        inside = (p[:, 0] >= lo[ti, 0]) & (p[:, 0] <= hi[ti, 0]) & (p[:, 1] >= lo[ti, 1]) & (p[:, 1] <= hi[ti, 1])
        qi, ti, p = qi[inside], ti[inside], p[inside]
        s = e
        if not len(qi):
            continue
        a, b, d = t[ti, 0], t[ti, 1], t[ti, 2]
        v0, v1, v2 = b[:, :2] - a[:, :2], d[:, :2] - a[:, :2], p - a[:, :2]
        den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
        ok = np.abs(den) > 1e-12
        den = np.where(ok, den, 1.0)
        u = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
        v = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
        w = 1 - u - v
        tol = -1e-9
        in_tri = ok & (u >= tol) & (v >= tol) & (w >= tol)
        z = w * a[:, 2] + u * b[:, 2] + v * d[:, 2]
        below = in_tri & (z < z_top[qi])
        hit[np.unique(qi[below])] = True
    return hit


def face_classes(
    mesh: BuildingMesh, *, wall_angle: float = 10.0, clearance: float = 1.8, normals: np.ndarray | None = None
):
    """Class and confidence of every face.

    Returns classes (m,) str, confidence (m,) float64 in [0, 1], normals (m, 3)
    oriented outward. With the mesh's own normals, a result ``cache_face_classes``
    made for the same ``wall_angle`` and ``clearance`` is used.
    """
    if normals is None:
        normals = mesh.outward_normals  # the orientation repair, cached on the mesh
        got = vars(mesh).get("_face_classes", {}).get((wall_angle, clearance))
        if got is not None:
            return got[0], got[1], normals
    cls, conf = _classes([mesh], [normals], wall_angle, clearance)[0]
    return cls, conf, normals


def cache_face_classes(meshes, wall_angle: float = 10.0, clearance: float = 1.8) -> None:
    """``face_classes`` of many small meshes in one pass (faces back to back, each
    mesh its own building), cached on each mesh for these parameters: the same
    classes and confidences as one call each, without the per-call overhead
    (``batch`` does this for a chunk's buildings, after ``orient_meshes``)."""
    todo = [m for m in meshes if m.n_faces and (wall_angle, clearance) not in vars(m).get("_face_classes", {})]
    for m, (cls, conf) in zip(todo, _classes(todo, [m.outward_normals for m in todo], wall_angle, clearance)):
        vars(m).setdefault("_face_classes", {})[(wall_angle, clearance)] = (_frozen(cls), _frozen(conf))


def _classes(meshes, normals, wall_angle, clearance):
    """[(classes (m_i,) str, confidence (m_i,))] of ``meshes`` with outward ``normals``
    (m_i, 3), computed for all of them at once (the rules of the module docstring)."""
    if not meshes:
        return []
    v, f, v0, nf = joined_meshes(meshes)
    nv = np.array([m.n_vertices for m in meshes], np.int64)
    f0 = np.concatenate([[0], np.cumsum(nf)[:-1]])
    group = np.repeat(np.arange(len(meshes)), nf)
    normals = np.concatenate(normals)
    phi = np.degrees(np.arcsin(np.clip(normals[:, 2], -1, 1)))
    cls = np.full(len(f), WALL, dtype=object)
    cls[phi >= wall_angle] = ROOF
    down = np.flatnonzero(phi <= -wall_angle)
    if len(down):
        has_v = nv > 0
        zmin, extent = np.zeros(len(meshes)), np.ones(len(meshes))
        if has_v.any():
            vlo, vhi = np.minimum.reduceat(v, v0[has_v]), np.maximum.reduceat(v, v0[has_v])
            zmin[has_v], extent[has_v] = vlo[:, 2], (vhi - vlo).max(axis=1)
        eps = np.maximum(1e-3 * extent, 1e-6)
        below = _rays_hit_below(v, f, normals, down, eps[group[down]], group)
        # faces sharing an edge with a down-facing face that reach far below it
        pairs = np.concatenate([m.face_adjacency + o for m, o in zip(meshes, f0)])
        fz = v[f][:, :, 2]
        zc = fz.mean(axis=1)
        reach = np.full(len(f), np.inf)
        lowest = fz.min(axis=1)
        for a, b in ((0, 1), (1, 0)):
            np.minimum.at(reach, pairs[:, a], lowest[pairs[:, b]])
        deep = (zc - reach > clearance) & (zc - zmin[group] > clearance)
        # a connected region of down-facing faces (one ceiling strip, one ground
        # plate) is decided as a whole: ceiling when any of its faces is
        is_down = np.zeros(len(f), bool)
        is_down[down] = True
        both = is_down[pairs[:, 0]] & is_down[pairs[:, 1]]
        g = sp.coo_matrix((np.ones(both.sum()), (pairs[both, 0], pairs[both, 1])), shape=(len(f), len(f)))
        _, region = connected_components(g, directed=False)
        up = np.zeros(len(f), bool)
        up[down] = below | deep[down]
        region_up = np.bincount(region[down], up[down], region.max() + 1) > 0
        cls[down] = np.where(region_up[region[down]], CEILING, GROUND)
    margin = np.minimum(np.abs(phi - wall_angle), np.abs(phi + wall_angle))
    conf = np.clip(margin / wall_angle, 0.0, 1.0)
    out = []
    for i, m in enumerate(meshes):  # str per mesh: the dtype of a call for that mesh alone
        c, k = cls[f0[i] : f0[i] + nf[i]].astype(str), conf[f0[i] : f0[i] + nf[i]]
        # zero-area slivers have no normal: they take their source polygon's class
        degenerate = ~np.any(normals[f0[i] : f0[i] + nf[i]], axis=1)
        if degenerate.any():
            poly_cls, _ = vote(m.face_polygon, c, m.face_areas)
            k = k.copy()
            c[degenerate] = poly_cls[degenerate]
            k[degenerate] = 0.0
        out.append((c, k))
    return out


def classify(
    mesh: BuildingMesh,
    labels: np.ndarray | None = None,
    *,
    per: str = "face",
    method: str | None = None,
    params: dict | None = None,
    wall_angle: float = 10.0,
    clearance: float = 1.8,
) -> Segmentation:
    """Classify the faces of ``mesh`` and summarize the segments given by ``labels``.

    Parameters
    ----------
    mesh : BuildingMesh (metric local coordinates)
    labels : (m,) int64 segment per face (default: one segment per source polygon)
    per : "face" (each face its own class) or "segment" (area-weighted vote of
        the face classes inside each segment; shows what a segmentation is worth)
    method, params : recorded in the result
    wall_angle : degrees, faces whose normal is within this of horizontal are walls
    clearance : metres, see the module docstring

    Returns a ``Segmentation``.
    """
    if per not in ("face", "segment"):
        raise ValueError(f"per={per!r}: use 'face' or 'segment'")
    m = mesh.n_faces
    if labels is None:
        labels = mesh.face_polygon
    labels = np.asarray(labels, dtype=np.int64)
    if labels.shape != (m,):
        raise ValueError(f"labels has shape {labels.shape}, building {mesh.id} has {m} faces")
    cls, conf, normals = face_classes(mesh, wall_angle=wall_angle, clearance=clearance)
    if per == "segment":
        cls, conf = vote(labels, cls, mesh.face_areas)
    return Segmentation.build(mesh, labels, cls, conf, normals, method=method, params=params or {})
