"""Hamming distance, consistency errors and cut discrepancy between two segmentations.

The Princeton mesh segmentation benchmark's metrics (Chen, Golovinskiy &
Funkhouser, "A Benchmark for 3D Mesh Segmentation", SIGGRAPH 2009, §4.2),
beside its Rand Index (``evaluate.rand_index_error``). ``a`` is the segmentation
scored, ``b`` the ground truth; ``weights`` are the face areas (the benchmark
measures sets by their surface area; None counts faces). All are computed from
the sparse area contingency table ``N[i, j]`` (area of the faces in segment i
of ``a`` and j of ``b``) with row sums ``A_i`` and column sums ``B_j``, in
O(m): no loop over faces or segments.

Hamming distance (Huang & Dom 1995, as the benchmark states it)
    ``D_H(a => b) = sum_j (B_j - max_i N_ij)``: for each segment of ``b``, what
    of it lies outside the segment of ``a`` that covers most of it. Missing
    rate ``Rm = D_H(a => b) / total``, false alarm rate ``Rf = D_H(b => a) /
    total``, Hamming distance ``(Rm + Rf) / 2``. An over-segmentation (every
    face its own segment) has Rm near 1 and Rf 0; one segment for the whole
    mesh has Rm 0 and Rf near 1.

Consistency errors (Martin et al. 2001)
    The local refinement error of face f, ``E(a, b, f) = |R(a, f) \\ R(b, f)| /
    |R(a, f)|`` (R the segment holding f): for a face in cell (i, j),
    ``1 - N_ij / A_i``. ``GCE = min(sum_f w_f E(a, b, f), sum_f w_f E(b, a, f)) /
    total`` (one direction of refinement for the whole mesh) and ``LCE = sum_f
    w_f min(E(a, b, f), E(b, a, f)) / total`` (per face). Both are 0 when one
    segmentation refines the other: they do not penalize a coarser or finer
    segmentation, only crossing boundaries. Symmetric.

Cut discrepancy
    The cuts of a segmentation are the mesh edges between faces of different
    segments. ``DCD(a => b)`` is the mean (weighted by edge length) over the
    cut edges of ``a`` of the geodesic distance from the edge to the nearest
    cut of ``b`` (along mesh edges: one multi-source Dijkstra from every vertex
    on a cut of ``b``; an edge's distance is the mean of its two vertices').
    ``CD = (DCD(a => b) + DCD(b => a)) / 2 / avg_radius``, with ``avg_radius``
    the area-weighted mean distance of the faces' centroids from the mesh's
    area-weighted centroid. When exactly one of the two has no cut, the
    distance towards it is undefined: NaN; both without cuts: 0.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["contingency", "hamming", "consistency_errors", "cut_discrepancy"]


def _weights(w, m: int) -> np.ndarray:
    if w is None:
        return np.ones(m)
    w = np.asarray(w, np.float64)
    if w.shape != (m,) or not np.isfinite(w).all() or (w < 0).any():
        raise ValueError(f"weights must be {m} finite values >= 0 (one per face), got shape {w.shape}")
    return w


def contingency(labels_a, labels_b, weights=None):
    """(N (s_a, s_b) csr, A (s_a,), B (s_b,), total, codes_a (m,), codes_b (m,)):
    the weighted contingency table of two labelings of the same m faces."""
    a = np.unique(np.asarray(labels_a), return_inverse=True)[1].reshape(-1)
    b = np.unique(np.asarray(labels_b), return_inverse=True)[1].reshape(-1)
    if len(a) != len(b):
        raise ValueError(f"labels_a has {len(a)} faces and labels_b {len(b)}; they must label the same faces")
    w = _weights(weights, len(a))
    na, nb = (int(a.max()) + 1, int(b.max()) + 1) if len(a) else (0, 0)
    n = sp.coo_matrix((w, (a, b)), shape=(na, nb)).tocsr()
    n.sum_duplicates()
    # the sums of the table itself (not of the faces again): a segment in one cell has
    # exactly its cell's value, so identical partitions score exactly 0
    a_sum, b_sum = np.asarray(n.sum(axis=1)).ravel(), np.asarray(n.sum(axis=0)).ravel()
    return n, a_sum, b_sum, float(a_sum.sum()), a, b


def hamming(labels, truth, weights=None) -> dict:
    """``{"rm", "rf", "hamming"}`` of ``labels`` against ``truth`` (module docstring);
    all 0 for identical partitions; 0 for an empty or zero-area mesh."""
    n, a_sum, b_sum, total, _, _ = contingency(labels, truth, weights)
    if not total > 0:
        return {"rm": 0.0, "rf": 0.0, "hamming": 0.0}
    rm = float((b_sum - n.max(axis=0).toarray().ravel()).sum()) / total  # sum_j B_j - max_i N_ij
    rf = float((a_sum - n.max(axis=1).toarray().ravel()).sum()) / total
    return {"rm": rm, "rf": rf, "hamming": 0.5 * (rm + rf)}


def consistency_errors(labels_a, labels_b, weights=None) -> dict:
    """``{"gce", "lce"}`` between two labelings (module docstring), in [0, 1]."""
    n, a_sum, b_sum, total, _, _ = contingency(labels_a, labels_b, weights)
    if not total > 0:
        return {"gce": 0.0, "lce": 0.0}
    coo = n.tocoo()
    nij = coo.data
    e_ab = 1.0 - nij / a_sum[coo.row]  # the faces of cell (i, j): R(a) \ R(b) over R(a)
    e_ba = 1.0 - nij / b_sum[coo.col]
    gce = min(float(nij @ e_ab), float(nij @ e_ba)) / total
    lce = float(nij @ np.minimum(e_ab, e_ba)) / total
    return {"gce": gce, "lce": lce}


def _cut_edges(faces: np.ndarray, codes: np.ndarray):
    """(e, 2) vertex pairs of the mesh edges between two faces of different segments."""
    from .features import face_adjacency

    pairs, edges = face_adjacency(faces)
    cut = codes[pairs[:, 0]] != codes[pairs[:, 1]]
    return np.unique(np.sort(edges[cut], axis=1), axis=0)


def cut_discrepancy(vertices, faces, labels_a, labels_b) -> float:
    """Cut discrepancy between two segmentations of the mesh (vertices (n, 3), faces
    (m, 3)); see the module docstring. NaN when exactly one has no cut."""
    from scipy.sparse.csgraph import dijkstra

    from .features import face_areas, face_centroids, vertex_graph

    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    _, _, _, _, a, b = contingency(labels_a, labels_b)
    cuts = [_cut_edges(f, a), _cut_edges(f, b)]
    if not len(cuts[0]) and not len(cuts[1]):
        return 0.0
    if not len(cuts[0]) or not len(cuts[1]):
        return float("nan")
    graph = vertex_graph(v, f)
    dcd = []
    for mine, other in ((cuts[0], cuts[1]), (cuts[1], cuts[0])):
        dist = dijkstra(graph, directed=False, indices=np.unique(other), min_only=True)
        length = np.linalg.norm(v[mine[:, 0]] - v[mine[:, 1]], axis=1)
        d = 0.5 * (dist[mine[:, 0]] + dist[mine[:, 1]])
        d = np.where(np.isfinite(d), d, np.nan)  # a cut in a part the other's cuts do not reach
        ok = np.isfinite(d)
        dcd.append(float(length[ok] @ d[ok] / length[ok].sum()) if length[ok].sum() > 0 else float(d[ok].mean()))
    areas = face_areas(v, f)
    cen = face_centroids(v, f)
    g = areas @ cen / areas.sum()
    radius = float(areas @ np.linalg.norm(cen - g, axis=1) / areas.sum())
    return 0.5 * (dcd[0] + dcd[1]) / radius if radius > 0 else float("nan")
