"""Principal curvatures of a triangle mesh from the normal-cycle curvature tensor.

The estimator of Cohen-Steiner & Morvan ("Restricted Delaunay triangulations
and normal cycle", SoCG 2003), in the form used by Alliez et al. (2003):

    T(B) = 1/|B| · Σ_e β(e) · |e ∩ B| · ē ēᵀ

summed over the mesh edges ``e``, with ``β(e)`` the signed dihedral angle of
the edge (the angle between the normals of its two faces), ``ē`` its unit
direction and ``|e ∩ B|`` the length of the edge inside the neighbourhood
``B``. ``T`` is symmetric 3×3; restricted to the tangent plane its two
eigenvalues are the principal curvatures and the curvature of each eigenvalue
lies along the *other* eigenvector (an edge bends the surface across itself:
the axial edges of a cylinder carry all of its dihedral angle, and the
cylinder curves around the axis, not along it).

Neighbourhood ``B`` of vertex ``v`` (``rings`` parameter)
    the union of the barycentric cells of ``v`` and of every vertex within
    ``rings`` edges of ``v``. A barycentric cell (a third of each incident
    face) holds exactly the half of every incident edge from the vertex to the
    edge's midpoint, so ``|e ∩ B| = ℓ_e / 2`` for each endpoint of ``e`` in the
    ring and ``|B| = Σ_u area_u / 3`` over the ring's vertices, exact for the
    discrete sum, no clipping of edges needed. ``rings=0`` is the vertex's own
    cell (its incident edges only); the default ``rings=1`` adds the one-ring,
    which halves the noise on irregular meshes at little cost in resolution.

Sign convention
    ``β > 0`` on a convex edge: a sphere, or a box, seen from outside with
    outward normals (faces wound counter-clockwise seen from outside) has
    positive curvatures; a concave crease (the inner corner of an L-shaped
    block) has a negative ``k_min``. Flipping every face flips every sign. The
    signed angle is ``atan2((n₁ × n₂) · ē₁, n₁ · n₂)`` with ``ē₁`` the edge
    direction as face 1 traverses it.

Units: curvature is 1 / (the vertices' length unit); ``k · r`` is scale-free
(normalize the mesh first, e.g. with :func:`citymesh_seg.normalize.normalize`,
when thresholds must not depend on the model's size).

Edges used: manifold edges only (exactly two faces). Boundary edges have no
dihedral angle and non-manifold edges (three or more faces) have no single one:
both contribute nothing, so curvature near a boundary or a non-manifold edge
is underestimated. A pair of faces that traverse their shared edge in the
same direction (inconsistent winding) is read as if face 2 were flipped; run
:func:`citymesh_seg.orient.orient` first on meshes of unknown winding.
Faces of zero area carry no normal: their edges contribute nothing.

Everything is vectorized: per-edge numpy arithmetic, per-vertex sums with
``np.bincount``, the ring sums with a sparse (n, n) matrix and the 2×2
eigenproblems with a closed form; no Python loop over vertices or faces.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from .features import edge_face_incidence, face_cross, face_normals

logger = logging.getLogger(__name__)

__all__ = ["vertex_curvatures", "face_curvatures", "curvature_tensors", "edge_dihedral_signed"]

#: upper-triangle components (i, j) of a symmetric 3×3 tensor, stored as (…, 6)
_SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def _check(vertices, faces):
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"faces must have shape (m, 3), got {f.shape}")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"faces index vertices outside 0..{len(v) - 1}")
    return v, f


def edge_dihedral_signed(vertices, faces):
    """Manifold edges with their signed dihedral angle.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64, consistently wound (outward normals for the sign convention)

    Returns
    -------
    edges : (e, 2) int64 vertex indices of the manifold edges (exactly two faces)
    face_pairs : (e, 2) int64 the two faces of each edge
    beta : (e,) float64 radians in (-π, π], positive on convex edges, 0 where a
        face has zero area
    """
    v, f = _check(vertices, faces)
    m = len(f)
    if m == 0:
        return np.empty((0, 2), np.int64), np.empty((0, 2), np.int64), np.empty(0)
    edges, eoc = edge_face_incidence(f)
    e_id = eoc.ravel()
    order = np.argsort(e_id, kind="stable")
    e_sorted = e_id[order]
    starts = np.flatnonzero(np.r_[True, e_sorted[1:] != e_sorted[:-1]])
    counts = np.diff(np.r_[starts, len(e_sorted)])
    s = starts[counts == 2]
    c1, c2 = order[s], order[s + 1]  # flat corner ids (face * 3 + corner)
    f1, f2 = c1 // 3, c2 // 3
    keep = f1 != f2  # a degenerate face may use an edge twice
    c1, c2, f1, f2, s = c1[keep], c2[keep], f1[keep], f2[keep], s[keep]
    # directed edge of face 1: corner k goes from f[k] to f[k + 1]
    a = f[f1, c1 % 3]
    b = f[f1, (c1 % 3 + 1) % 3]
    a2 = f[f2, c2 % 3]
    n = face_normals(v, f)  # zero rows for zero-area faces
    flat = ~n.any(axis=1)
    n1 = n[f1]
    n2 = n[f2] * np.where(a2 == a, -1.0, 1.0)[:, None]  # same traversal: inconsistent winding
    d = v[b] - v[a]
    ln = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.divide(d, ln, out=np.zeros_like(d), where=ln > 0)
    beta = np.arctan2(np.einsum("ij,ij->i", np.cross(n1, n2), d), np.einsum("ij,ij->i", n1, n2))
    beta[flat[f1] | flat[f2]] = 0.0
    return edges[e_sorted[s]], np.stack([f1, f2], axis=1), beta


def _ring_matrix(edges: np.ndarray, n: int, rings: int) -> sp.csr_matrix:
    """(n, n) 0/1 CSR: row v marks v and the vertices within ``rings`` edges."""
    eye = sp.identity(n, dtype=np.float64, format="csr")
    if rings == 0 or len(edges) == 0:
        return eye
    a = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    step = (a + a.T + eye).tocsr()
    r = step
    for _ in range(rings - 1):  # loop over rings, not vertices
        r = r @ step
    r.data[:] = 1.0
    return r


def curvature_tensors(vertices, faces, *, rings: int = 1):
    """Per-vertex normal-cycle tensors ``T(B_v)`` and the data behind them.

    Returns
    -------
    T : (n, 3, 3) float64, 1/length units; zero for vertices without faces
    normals : (n, 3) float64 unit area-weighted vertex normals (zero where none)
    area : (n,) float64 |B_v|, squared length units
    """
    v, f = _check(vertices, faces)
    if isinstance(rings, bool) or not isinstance(rings, (int, np.integer)) or rings < 0:
        raise ValueError(f"rings must be an integer >= 0, got {rings!r}")
    n = len(v)
    all_edges = edge_face_incidence(f)[0] if len(f) else np.empty((0, 2), np.int64)
    edges, _, beta = edge_dihedral_signed(v, f)
    d = v[edges[:, 1]] - v[edges[:, 0]]
    length = np.linalg.norm(d, axis=1)
    u = np.divide(d, length[:, None], out=np.zeros_like(d), where=length[:, None] > 0)
    w = 0.5 * beta * length  # β |e ∩ cell| for each endpoint
    M = np.empty((n, 6))
    for k, (i, j) in enumerate(_SYM):  # six tensor components
        c = w * u[:, i] * u[:, j]
        M[:, k] = np.bincount(edges[:, 0], c, minlength=n) + np.bincount(edges[:, 1], c, minlength=n)
    cross = face_cross(v, f)
    fa = 0.5 * np.linalg.norm(cross, axis=1)
    cell = np.bincount(f.ravel(), np.repeat(fa / 3.0, 3), minlength=n)
    vn = np.zeros((n, 3))
    for j in range(3):
        vn[:, j] = np.bincount(f.ravel(), np.repeat(cross[:, j], 3), minlength=n)
    ln = np.linalg.norm(vn, axis=1, keepdims=True)
    vn = np.divide(vn, ln, out=np.zeros_like(vn), where=ln > 0)
    R = _ring_matrix(all_edges, n, rings)
    M = R @ M
    area = R @ cell
    M = np.divide(M, area[:, None], out=np.zeros_like(M), where=area[:, None] > 0)
    T = np.empty((n, 3, 3))
    for k, (i, j) in enumerate(_SYM):
        T[:, i, j] = M[:, k]
        T[:, j, i] = M[:, k]
    return T, vn, area


def _tangent_frames(normals: np.ndarray):
    """Orthonormal (t1, t2), each (n, 3), perpendicular to the unit ``normals``."""
    n = normals
    helper = np.zeros_like(n)
    helper[np.arange(len(n)), np.argmin(np.abs(n), axis=1)] = 1.0
    t1 = np.cross(n, helper)
    l1 = np.linalg.norm(t1, axis=1, keepdims=True)
    t1 = np.divide(t1, l1, out=np.zeros_like(t1), where=l1 > 0)
    t2 = np.cross(n, t1)
    return t1, t2


def vertex_curvatures(vertices, faces, *, rings: int = 1):
    """Principal curvatures and directions at every vertex.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64, consistently wound with outward normals
    rings : int >= 0, neighbourhood of the tensor (see the module docstring)

    Returns
    -------
    k_min : (n,) float64, 1/length units, k_min <= k_max; convex > 0
    k_max : (n,) float64
    dir_min : (n, 3) float64 unit tangent direction of k_min (sign arbitrary)
    dir_max : (n, 3) float64 unit tangent direction of k_max, ⟂ dir_min
    Vertices without faces get 0 curvatures and zero directions.
    """
    T, vn, _ = curvature_tensors(vertices, faces, rings=rings)
    t1, t2 = _tangent_frames(vn)
    Tt1 = np.einsum("nij,nj->ni", T, t1)
    Tt2 = np.einsum("nij,nj->ni", T, t2)
    a = np.einsum("ni,ni->n", t1, Tt1)
    b = np.einsum("ni,ni->n", t1, Tt2)
    c = np.einsum("ni,ni->n", t2, Tt2)
    # closed-form eigen-decomposition of [[a, b], [b, c]]
    mean = 0.5 * (a + c)
    rad = np.hypot(0.5 * (a - c), b)
    lam1, lam2 = mean - rad, mean + rad
    phi = 0.5 * np.arctan2(2.0 * b, a - c)  # angle of the λ2 eigenvector in (t1, t2)
    e2 = np.cos(phi)[:, None] * t1 + np.sin(phi)[:, None] * t2
    e1 = -np.sin(phi)[:, None] * t1 + np.cos(phi)[:, None] * t2
    # the curvature of an eigenvalue lies along the other eigenvector
    return lam1, lam2, e2, e1


def face_curvatures(vertices, faces, *, rings: int = 1):
    """Principal curvatures per face: the mean of its three vertices' values.

    ``k_min`` and ``k_max`` are averaged separately (the three corners weigh
    the same; the tensors are not averaged), so ``k_min <= k_max`` holds per
    face.

    Returns
    -------
    k_min : (m,) float64, 1/length units; convex > 0
    k_max : (m,) float64
    """
    v, f = _check(vertices, faces)
    kmin, kmax, _, _ = vertex_curvatures(v, f, rings=rings)
    return kmin[f].mean(axis=1), kmax[f].mean(axis=1)
