"""Steps 1-4 of the sharp-vertex method (Yoo et al. 2009): convex edges, approximate
convex patches (ACPs), the vertex marks of Table 1 and the priorities of Table 2.

Used by :class:`citymesh_seg.segment.sharp_vertices.SharpVertexHierarchical`;
every step is a public function so it can be tested and reused on its own.
Where the paper is ambiguous and what is implemented (tolerance angle, ACP
boundary, hull / pocket / lid faces, degenerate patches, priorities):
``docs/methods/sharp_vertex.md``, "Steps 1-4".

Shapes: ``vertices (n, 3) float64``, ``faces (m, 3) int64`` wound consistently
with outward normals. Python loops run over ACPs (one qhull call each), never
over faces or vertices.
"""

from __future__ import annotations

import enum
import logging
import math

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from ..features import edge_face_incidence, face_normals
from .base import report

logger = logging.getLogger(__name__)

__all__ = ["Mark", "convex_edges", "approximate_convex_patches", "vertex_marks", "sharp_priorities"]

#: relative tolerance (of a patch's extent) for "on a hull plane" and "flat patch"
_PLANE_RTOL = 1e-9
#: angle tolerance (radians) for "the hull around a vertex is covered by ACP faces"
_ANGLE_ATOL = 1e-6


class Mark(enum.IntFlag):
    """Vertex marks of Table 1 (bits of ``marks_``)."""

    EXTREME = 1  #: an extreme point of the convex hull of an ACP
    IN_POCKET_FACE = 2  #: a vertex of an ACP face that is not on the ACP's hull
    IN_HULL_FACE = 4  #: a vertex of an ACP face that is on the ACP's hull
    IN_LID_FACE = 8  #: on the part of the hull surface the ACP does not cover
    IN_BOUNDARY_EDGE = 16  #: on an edge of an ACP's boundary


# ------------------------------------------------------------------ geometry
def _corner_angles(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Interior angle at each corner of each triangle, (t, 3) float64 radians (0 when degenerate)."""
    p = points[tris]  # (t, 3, d)
    out = np.zeros(tris.shape, dtype=np.float64)
    for i in range(3):
        u = p[:, (i + 1) % 3] - p[:, i]
        w = p[:, (i + 2) % 3] - p[:, i]
        lu = np.linalg.norm(u, axis=1)
        lw = np.linalg.norm(w, axis=1)
        den = lu * lw
        cos = np.divide(np.einsum("ij,ij->i", u, w), den, out=np.ones_like(den), where=den > 0)
        out[:, i] = np.where(den > 0, np.arccos(np.clip(cos, -1.0, 1.0)), 0.0)
    return out


# -------------------------------------------------------------- 1. convexity
def convex_edges(
    vertices: np.ndarray, faces: np.ndarray, pairs: np.ndarray, shared: np.ndarray, tolerance_angle: float = 10.0
) -> np.ndarray:
    """Convexity of each pair of adjacent faces (step 1).

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64, consistently wound with outward normals
    pairs : (p, 2) int64 adjacent faces (``features.face_adjacency``)
    shared : (p, 2) int64 the vertices of the edge each pair shares
    tolerance_angle : float, degrees: concave bends up to this angle between
        the normals count as convex

    Returns
    -------
    (p,) bool, True where the edge is convex (within the tolerance)
    """
    if len(pairs) == 0:
        return np.zeros(0, bool)
    f1, f2 = faces[pairs[:, 0]], faces[pairs[:, 1]]
    a, b = shared[:, 0], shared[:, 1]
    o1 = f1.sum(axis=1) - a - b  # the vertex of f1 not on the edge
    o2 = f2.sum(axis=1) - a - b
    normals = face_normals(vertices, faces)
    n1, n2 = normals[pairs[:, 0]], normals[pairs[:, 1]]
    below2 = np.einsum("ij,ij->i", n1, vertices[o2] - vertices[a]) < 0
    below1 = np.einsum("ij,ij->i", n2, vertices[o1] - vertices[a]) < 0
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", n1, n2), -1.0, 1.0))
    return (below1 & below2) | (angle <= math.radians(float(tolerance_angle)))


# -------------------------------------------------------------------- 2. ACPs
def approximate_convex_patches(n_faces: int, pairs: np.ndarray, convex: np.ndarray) -> np.ndarray:
    """ACP of each face (step 2): components of the dual graph over convex edges.

    Returns (m,) int64 patch ids 0..P-1 (scipy's component order: by smallest face index).
    """
    a = pairs[np.asarray(convex, bool)]
    g = sp.coo_matrix((np.ones(len(a)), (a[:, 0], a[:, 1])), shape=(n_faces, n_faces))
    return connected_components(g, directed=False)[1].astype(np.int64)


# ------------------------------------------------------------------- 3. marks
def _acp_boundary(faces: np.ndarray, acp: np.ndarray, n: int, eoc=None) -> np.ndarray:
    """(n,) bool: vertex on an edge that no other face of the same ACP shares."""
    m = len(faces)
    if m == 0:
        return np.zeros(n, bool)
    if eoc is None:
        _, eoc = edge_face_incidence(faces)
    n_acp = int(acp.max()) + 1
    key = eoc.ravel() * n_acp + np.repeat(acp, 3)
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    lonely = (cnt[inv.ravel()] == 1).reshape(m, 3)  # corner edge (f[i], f[i+1]) is on the boundary
    out = np.zeros(n, bool)
    out[faces[lonely]] = True
    out[np.roll(faces, -1, axis=1)[lonely]] = True
    return out


def _hull_3d(P: np.ndarray, loc: np.ndarray, angles: np.ndarray, extent: float):
    """Hull data of one ACP from a 3-d hull; raises QhullError when qhull cannot build it.

    Returns (extreme (np,) bool, on_hull (k,) bool, lid (np,) bool) in the patch's local indices.
    """
    hull = ConvexHull(P, qhull_options="Qc")
    npts, k = len(P), len(loc)
    simp, eq = hull.simplices, hull.equations
    nf = len(simp)
    extreme = np.zeros(npts, bool)
    extreme[hull.vertices] = True
    cop = hull.coplanar
    coplanar = np.zeros(npts, bool)
    if len(cop):
        coplanar[cop[:, 0]] = True
    rows = np.r_[simp.ravel(), cop[:, 0]] if len(cop) else simp.ravel()
    cols = np.r_[np.repeat(np.arange(nf), 3), cop[:, 1]] if len(cop) else np.repeat(np.arange(nf), 3)
    inc = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(npts, nf))
    fp = sp.csr_matrix((np.ones(3 * k), (np.repeat(np.arange(k), 3), loc.ravel())), shape=(k, npts))
    cand = (fp @ inc).tocoo()  # (ACP face, hull facet) sharing a point
    on_hull = np.zeros(k, bool)
    if cand.nnz:
        fi, hi = cand.row, cand.col
        dist = np.abs(np.einsum("ijk,ik->ij", P[loc[fi]], eq[hi, :3]) + eq[hi, 3:4])
        ok = (dist <= _PLANE_RTOL * extent).all(axis=1)
        on_hull[fi[ok]] = True
    hull_angle = np.bincount(simp.ravel(), _corner_angles(P, simp).ravel(), npts)
    on_surface = extreme | coplanar
    on_surface[loc[on_hull].ravel()] = True
    hull_angle[on_surface & ~extreme] = 2 * np.pi
    covered = np.bincount(loc[on_hull].ravel(), angles[on_hull].ravel(), npts)
    lid = on_surface & (covered < hull_angle - _ANGLE_ATOL)
    return extreme, on_hull, lid


def _hull_2d(P: np.ndarray, loc: np.ndarray, angles: np.ndarray, basis: np.ndarray):
    """Hull data of a flat ACP from the 2-d hull of its points on their best-fit plane.

    Returns (extreme, on_hull, lid) like :func:`_hull_3d`, or None when the points are collinear.
    """
    Q = (P - P.mean(axis=0)) @ basis  # (np, 2)
    try:
        hull = ConvexHull(Q, qhull_options="Qc")
    except QhullError:
        return None
    npts = len(P)
    ring = hull.vertices  # counter-clockwise
    extreme = np.zeros(npts, bool)
    extreme[ring] = True
    prev, nxt = Q[np.roll(ring, 1)] - Q[ring], Q[np.roll(ring, -1)] - Q[ring]
    cos = np.einsum("ij,ij->i", prev, nxt) / np.maximum(
        np.linalg.norm(prev, axis=1) * np.linalg.norm(nxt, axis=1), 1e-300
    )
    hull_angle = np.full(npts, 2 * np.pi)
    if len(hull.coplanar):
        hull_angle[hull.coplanar[:, 0]] = np.pi
    hull_angle[ring] = np.arccos(np.clip(cos, -1.0, 1.0))
    on_hull = np.ones(len(loc), bool)
    covered = np.bincount(loc.ravel(), angles.ravel(), npts)
    present = np.zeros(npts, bool)
    present[loc.ravel()] = True
    lid = present & (covered < hull_angle - _ANGLE_ATOL)
    return extreme, on_hull, lid


def vertex_marks(
    vertices: np.ndarray, faces: np.ndarray, acp: np.ndarray, progress=None, fraction=(0.0, 1.0), eoc=None
):
    """VERTEX MARKING (step 3): the marks of Table 1 for every vertex.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    acp : (m,) int64 ACP of each face (:func:`approximate_convex_patches`)
    progress, fraction : optional progress callback, called every few hundred
        ACPs with a fraction inside ``fraction = (start, end)``
    eoc : (m, 3) edge of each face corner (``features.edge_face_incidence``), computed when None

    Returns
    -------
    marks : (n,) uint8, bits of :class:`Mark`
    on_hull : (m,) bool, the face is on its ACP's convex hull (False: pocket face)
    """
    n, m = len(vertices), len(faces)
    boundary = _acp_boundary(faces, acp, n, eoc)
    extreme = np.zeros(n, bool)
    lid = np.zeros(n, bool)
    on_hull = np.zeros(m, bool)
    if m == 0:
        return np.where(boundary, np.uint8(Mark.IN_BOUNDARY_EDGE), np.uint8(0)), on_hull
    angles = _corner_angles(vertices, faces)
    n_acp = int(acp.max()) + 1
    order = np.argsort(acp, kind="stable")
    counts = np.bincount(acp, minlength=n_acp)
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    # single triangles: their three vertices are extreme and they are their own hull
    single = order[starts[counts == 1]]
    good = angles[single].min(axis=1) > 0
    extreme[faces[single[good]].ravel()] = True
    on_hull[single] = True
    collinear = int((~good).sum())
    big = np.flatnonzero(counts > 1)
    f0, f1 = fraction
    for i, p in enumerate(big):  # loop over ACPs, not faces
        if progress is not None and i % 256 == 0:
            report(progress, f0 + (f1 - f0) * i / max(len(big), 1), f"convex hulls {i}/{len(big)}")
        idx = order[starts[p] : starts[p] + counts[p]]
        vids, loc = np.unique(faces[idx], return_inverse=True)
        loc = loc.reshape(-1, 3)
        P = vertices[vids]
        extent = float(np.ptp(P, axis=0).max())
        if not extent > 0:
            collinear += 1
            continue
        X = P - P.mean(axis=0)
        w, V = np.linalg.eigh(X.T @ X)
        thickness = float(np.abs(X @ V[:, 0]).max())
        res = None
        if len(P) >= 4 and thickness > _PLANE_RTOL * extent:
            try:
                res = _hull_3d(P, loc, angles[idx], extent)
            except QhullError:
                res = None
        if res is None:
            res = _hull_2d(P, loc, angles[idx], V[:, 1:])
        if res is None:
            collinear += 1
            continue
        ex, oh, ld = res
        extreme[vids[ex]] = True
        lid[vids[ld]] = True
        on_hull[idx[oh]] = True
    if collinear:
        logger.warning(
            "%d approximate convex patches have no area (collinear points); they get no hull marks", collinear
        )
    inner = ~boundary
    hull_v = np.zeros(n, bool)
    hull_v[faces[on_hull].ravel()] = True
    pocket_v = np.zeros(n, bool)
    pocket_v[faces[~on_hull].ravel()] = True
    marks = np.zeros(n, np.uint8)
    marks[extreme] |= np.uint8(Mark.EXTREME)
    marks[pocket_v & inner] |= np.uint8(Mark.IN_POCKET_FACE)
    marks[hull_v & inner] |= np.uint8(Mark.IN_HULL_FACE)
    marks[lid & inner] |= np.uint8(Mark.IN_LID_FACE)
    marks[boundary] |= np.uint8(Mark.IN_BOUNDARY_EDGE)
    return marks, on_hull


def sharp_priorities(marks: np.ndarray) -> np.ndarray:
    """Priorities of Table 2 (step 4): (n,) int8, 1, 2, 3, or 0 for vertices that are not sharp.

    1 = EXTREME and not IN_HULL_FACE, 2 = EXTREME and not IN_LID_FACE,
    3 = EXTREME and IN_HULL_FACE and IN_LID_FACE; ACP boundary vertices get 0.
    """
    mk = np.asarray(marks)
    ext = (mk & Mark.EXTREME) > 0
    hull = (mk & Mark.IN_HULL_FACE) > 0
    lid = (mk & Mark.IN_LID_FACE) > 0
    sharp = ext & ((mk & Mark.IN_BOUNDARY_EDGE) == 0)
    out = np.zeros(len(mk), np.int8)
    out[sharp & ~hull] = 1
    out[sharp & hull & ~lid] = 2
    out[sharp & hull & lid] = 3
    return out
