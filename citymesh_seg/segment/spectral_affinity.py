"""Steps 3-6 of the spectral method (Arhid et al. §3): concave and convex candidate
faces, their post-processing and the sparse affinity W of eq. 9; and the
edge-based affinity of the building preset.

Used by :class:`citymesh_seg.segment.spectral.SpectralNCC`. Where the paper is
ambiguous (neighbours, eq. 9's missing cases, the post-processing threshold,
vertex-connected components) and why the building preset classifies edges:
``docs/methods/spectral.md``.

Shapes: ``pairs (p, 2) int64`` adjacent faces (``BuildingMesh.face_adjacency``),
per-face arrays ``(m,)``; W is a symmetric (m, m) CSR matrix, 0 off the dual graph.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..features import adjacency_matrix

__all__ = [
    "concave_candidates",
    "mean_dihedral_degrees",
    "convex_candidates",
    "drop_small_components",
    "affinity_matrix",
    "signed_pair_dihedral",
    "edge_affinity_matrix",
]


def _neighbour_max(values: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(m,) max of ``values`` over each face and its dual-graph neighbours."""
    out = np.array(values, dtype=np.float64, copy=True)
    if len(pairs):
        np.maximum.at(out, pairs[:, 0], values[pairs[:, 1]])
        np.maximum.at(out, pairs[:, 1], values[pairs[:, 0]])
    return out


def concave_candidates(k_min: np.ndarray, pairs: np.ndarray, mu: float) -> np.ndarray:
    """Step 3: faces whose ``k_min`` and every neighbour's ``k_min`` are <= ``mu``.

    k_min : (m,) float64 per-face minimal curvature (normalized mesh, convex > 0)
    pairs : (p, 2) int64 adjacent faces
    Returns (m,) bool.
    """
    return _neighbour_max(np.asarray(k_min, np.float64), pairs) <= mu


def mean_dihedral_degrees(normals: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(m,) mean angle between each face's unit normal and its neighbours' (eq. 7), degrees.

    Faces with a zero normal (zero area) are left out of every mean; a face
    without any (valid) neighbour gets NaN.
    """
    m = len(normals)
    ok = np.linalg.norm(normals, axis=1) > 0
    p = pairs[ok[pairs[:, 0]] & ok[pairs[:, 1]]] if len(pairs) else pairs
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", normals[p[:, 0]], normals[p[:, 1]]), -1, 1)))
    s = np.bincount(p[:, 0], ang, m) + np.bincount(p[:, 1], ang, m)
    c = np.bincount(p[:, 0], minlength=m) + np.bincount(p[:, 1], minlength=m)
    return np.divide(s, c, out=np.full(m, np.nan), where=c > 0)


def convex_candidates(normals: np.ndarray, pairs: np.ndarray, theta_min: float, theta_max: float) -> np.ndarray:
    """Step 4 (eq. 8): faces whose mean dihedral angle lies in [theta_min, theta_max] degrees.

    normals : (m, 3) unit face normals (consistently oriented); Returns (m,) bool.
    """
    mean = mean_dihedral_degrees(normals, pairs)
    with np.errstate(invalid="ignore"):
        return (mean >= theta_min) & (mean <= theta_max)


def drop_small_components(mask: np.ndarray, faces: np.ndarray, areas: np.ndarray, min_area: float) -> np.ndarray:
    """Step 5: ``mask`` without its components of total area < ``min_area``.

    Components join candidate faces that share a vertex: a boundary strip of a
    triangulated crease is a zig-zag of faces that touch only at vertices.

    mask : (m,) bool, faces : (m, 3) int64, areas : (m,) float64 (same units as min_area)
    """
    mask = np.asarray(mask, bool)
    if min_area <= 0 or not mask.any():
        return mask.copy()
    m = len(mask)
    n = int(faces.max()) + 1
    idx = np.flatnonzero(mask)
    # bipartite graph: candidate face i -- its three vertices (nodes m + v)
    rows = np.repeat(idx, 3)
    cols = m + faces[idx].ravel()
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(m + n, m + n))
    _, comp = connected_components(g, directed=False)
    comp = comp[:m]
    area = np.bincount(comp[idx], areas[idx], comp.max() + 1)
    return mask & (area[comp] >= min_area)


def affinity_matrix(
    pairs: np.ndarray, m: int, concave: np.ndarray, convex: np.ndarray, weights=(0.1, 0.2, 1.0)
) -> sp.csr_matrix:
    """Step 6 (eq. 9): sparse symmetric (m, m) W of the face-based affinity.

    ``weights = (both concave, both convex, otherwise)``; 0 off the dual graph.
    """
    w_cc, w_cv, w_1 = weights
    a, b = pairs[:, 0], pairs[:, 1]
    w = np.full(len(pairs), float(w_1))
    w[convex[a] & convex[b]] = w_cv
    w[concave[a] & concave[b]] = w_cc  # eq. 9's first case wins
    return adjacency_matrix(pairs, m, w)


def signed_pair_dihedral(vertices, faces, normals, pairs, shared_edges) -> np.ndarray:
    """(p,) signed angle between the normals of each adjacent pair, degrees; convex > 0.

    The sign: convex when face 2's far vertex lies below face 1's plane.
    """
    f2 = faces[pairs[:, 1]]
    far = f2.sum(axis=1) - shared_edges.sum(axis=1)  # the vertex of face 2 off the edge
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", normals[pairs[:, 0]], normals[pairs[:, 1]]), -1, 1)))
    below = np.einsum("ij,ij->i", vertices[far] - vertices[shared_edges[:, 0]], normals[pairs[:, 0]])
    return np.where(below > 0, -ang, ang)


def edge_affinity_matrix(
    signed_deg: np.ndarray, pairs: np.ndarray, m: int, theta_min: float, theta_max: float, weights=(0.1, 0.2, 1.0)
) -> sp.csr_matrix:
    """Building preset: W from each adjacent pair's own signed dihedral angle (degrees).

    concave (<= −theta_min): weights[0]; convex in [theta_min, theta_max]: weights[1];
    otherwise weights[2].
    """
    w = np.full(len(pairs), float(weights[2]))
    w[(signed_deg >= theta_min) & (signed_deg <= theta_max)] = weights[1]
    w[signed_deg <= -theta_min] = weights[0]
    return adjacency_matrix(pairs, m, w)
