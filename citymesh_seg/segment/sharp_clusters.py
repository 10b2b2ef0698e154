"""Steps 6-8 of the sharp-vertex method (Yoo et al. 2009): average-linkage clustering
of the sharp vertices, the merge curve G(h) and the number of clusters, and
eq. 4's distances from every vertex to each cluster.

Used by :class:`citymesh_seg.segment.sharp_vertices.SharpVertexHierarchical`.
The readings of eqs. 2-4 and of §4's rule for k (``"jump"`` / ``"knee"``), and
the curvature unit of eq. 4: ``docs/methods/sharp_vertex.md``, "Steps 5-9".
Python loops run over clusters, merges and Dijkstra chunks, never over vertices.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial.distance import cdist

from ..features import dijkstra_chunks
from .base import Choice

__all__ = [
    "medoids",
    "merge_curve",
    "choose_n_clusters",
    "cut_tree",
    "curvature_unit",
    "nearest_member_distances",
    "N_CLUSTERS_RULES",
]

#: rules of :func:`choose_n_clusters`, the preset first
N_CLUSTERS_RULES = ("jump", "knee")


# -------------------------------------------------------- 6-7. clustering, G(h)
def medoids(D: np.ndarray, labels: np.ndarray, n_clusters: int, ids=None) -> np.ndarray:
    """Member with the smallest summed distance to its cluster, per cluster: (k,) positions.

    D : (s, s) distances, labels : (s,) ints 0..k-1; ties go to the smallest
    ``ids`` (default the position).
    """
    ids = np.arange(len(labels)) if ids is None else np.asarray(ids)
    out = np.empty(n_clusters, np.int64)
    for c in range(n_clusters):  # loop over clusters
        mem = np.flatnonzero(labels == c)
        tot = D[np.ix_(mem, mem)].sum(axis=1)
        best = mem[tot <= tot.min()]
        out[c] = best[np.argmin(ids[best])]
    return out


def merge_curve(D: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """G(h) of eq. 3 along a merge sequence: (s + 1,) float64, ``G[h]`` for h clusters.

    Parameters
    ----------
    D : (s, s) symmetric distances between the leaves
    Z : (s − 1, 4) scipy linkage matrix (merge j joins clusters ``Z[j, 0]``
        and ``Z[j, 1]`` into cluster ``s + j``)

    Returns
    -------
    G : G[h] = smallest distance between two cluster centroids (medoids: the
    member with the smallest summed distance to the others, ties to the
    smallest leaf index) when h clusters remain; NaN for h < 2 (and G[0]).
    """
    s = len(D)
    G = np.full(s + 1, np.nan)
    if s < 2:
        return G
    med = np.full(2 * s - 1, -1, np.int64)
    med[:s] = np.arange(s)
    members = {i: np.array([i]) for i in range(s)}
    sums = {i: np.zeros(1) for i in range(s)}
    active = np.zeros(2 * s - 1, bool)
    active[:s] = True
    Dm = D.copy()
    np.fill_diagonal(Dm, np.inf)
    nnd = np.full(2 * s - 1, np.inf)
    nni = np.full(2 * s - 1, -1, np.int64)
    nnd[:s] = Dm.min(axis=1)
    nni[:s] = Dm.argmin(axis=1)  # leaf id == position
    G[s] = nnd[:s].min()
    for j in range(s - 1):  # loop over merges (clusters), not vertices
        a, b, c = int(Z[j, 0]), int(Z[j, 1]), s + j
        ma, mb = members.pop(a), members.pop(b)
        sa, sb = sums.pop(a), sums.pop(b)
        cross = D[np.ix_(ma, mb)]
        mem = np.r_[ma, mb]
        tot = np.r_[sa + cross.sum(axis=1), sb + cross.sum(axis=0)]
        best = mem[tot <= tot.min()]
        med[c] = best.min()
        members[c], sums[c] = mem, tot
        active[a] = active[b] = False
        others = np.flatnonzero(active)
        active[c] = True
        h = s - j - 1
        if h < 2:
            break
        r = D[med[c], med[others]]
        nnd[c], nni[c] = r.min(), others[np.argmin(r)]
        stale = (nni[others] == a) | (nni[others] == b)
        upd = ~stale & (r < nnd[others])
        nnd[others[upd]] = r[upd]
        nni[others[upd]] = c
        st = others[stale]
        if len(st):
            act = np.flatnonzero(active)
            sub = D[np.ix_(med[st], med[act])]
            sub[st[:, None] == act[None, :]] = np.inf
            nnd[st] = sub.min(axis=1)
            nni[st] = act[np.argmin(sub, axis=1)]
        G[h] = nnd[active].min()
    return G


def choose_n_clusters(G: np.ndarray, rule: str = "jump") -> int:
    """Number of clusters from G(h) (step 7).

    ``G`` as returned by :func:`merge_curve` (``G[h]`` for h = 2..s).

    * ``rule="jump"`` (the preset): the h after the largest single increase,
      ``argmax G(h) − G(h+1)`` over h = 2..s−1.
    * ``rule="knee"``: the h where the increase of G speeds up the most, the
      knee of the curve: with h and G both scaled to [0, 1] over h = 2..s,
      the point farthest below the chord from (2, G(2)) to (s, G(s)). When no
      point is below the chord (G not convex in h) or G is constant, the
      ``"jump"`` rule decides.

    Ties go to the largest h (the first met while merging). s ≤ 2 returns s.
    """
    s = len(G) - 1
    if s <= 2:
        return max(s, 0)
    Choice(*N_CLUSTERS_RULES).check("rule", rule)
    g = np.asarray(G[2 : s + 1], dtype=np.float64)  # g[h - 2] = G(h), h = 2..s
    if rule == "knee" and np.isfinite(g).all() and g.max() > g.min():
        x = np.arange(len(g)) / (len(g) - 1.0)
        y = (g - g.min()) / (g.max() - g.min())
        below = (y[0] + (y[-1] - y[0]) * x) - y
        if below.max() > 1e-12:
            return int(np.flatnonzero(below >= below.max() - 1e-12).max()) + 2
    jump = g[:-1] - g[1:]  # jump[h - 2] = G(h) − G(h + 1), h = 2..s-1
    jump = np.where(np.isfinite(jump), jump, -np.inf)
    best = np.flatnonzero(jump >= jump.max())
    return int(best.max()) + 2


def cut_tree(Z: np.ndarray, s: int, k: int) -> np.ndarray:
    """Leaf labels (s,) int64 after the first s − k merges of ``Z``: exactly k clusters, 0..k-1
    numbered by their smallest leaf."""
    parent = np.arange(2 * s - 1)
    for j in range(s - k):  # loop over merges
        parent[int(Z[j, 0])] = parent[int(Z[j, 1])] = s + j
    root = parent.copy()
    while True:
        nxt = root[root]
        if np.array_equal(nxt, root):
            break
        root = nxt
    lab = root[:s]
    _, first = np.unique(lab, return_index=True)
    order = np.argsort(first)  # number clusters by smallest leaf
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    return rank[np.unique(lab, return_inverse=True)[1].reshape(-1)]


# ------------------------------------------------------------ 8. assignment
def curvature_unit(C: np.ndarray, quantile) -> float:
    """The unit by which eq. 4's curvature is divided: the ``quantile`` of ``|C|``.

    ``C`` (n,) vertex curvatures (1 / length on the normalized mesh);
    ``quantile`` in (0, 1], or None for no scaling (returns 1.0). A mesh whose
    quantile is 0 (flat) or not finite also gets 1.0.
    """
    finite = np.abs(C[np.isfinite(C)])
    if quantile is None or len(finite) == 0:
        return 1.0
    q = float(np.quantile(finite, float(quantile)))
    return q if q > 0 else 1.0


def nearest_member_distances(
    graph: sp.csr_matrix,
    members,
    member_labels,
    n_clusters: int,
    C: np.ndarray,
    w1: float,
    w2: float,
    vertices=None,
    callback=None,
    fraction=(0.0, 1.0),
) -> np.ndarray:
    """Eq. 4 from every vertex to its nearest member of each cluster: (k, n) float64.

    ``d[c, v] = min over members q of cluster c of w1·gd(v, q) + w2·|C_v − C_q|``.

    Parameters
    ----------
    graph : (n, n) sparse, ``features.vertex_graph``
    members : (s,) int vertex indices (the sharp vertices), ``member_labels``
        (s,) their clusters 0..k-1
    C : (n,) float64 vertex curvatures; w1, w2 the weights of eq. 4
    vertices : (n, 3) or None; when given, a vertex with no path to any
        member (another shell) gets eq. 4 with the Euclidean distance
    callback, fraction : progress between Dijkstra chunks (``features.dijkstra_chunks``)

    Dijkstra runs from the members in chunks sorted by cluster; each (chunk,
    n) block is reduced to per-cluster minima at once (``np.minimum.reduceat``),
    so memory is one block (``features.DIJKSTRA_CHUNK_ELEMENTS``) plus the (k, n) result.
    """
    members = np.asarray(members, dtype=np.int64)
    member_labels = np.asarray(member_labels, dtype=np.int64)
    n = graph.shape[0]
    order = np.argsort(member_labels, kind="stable")
    src_all, lab_all = members[order], member_labels[order]
    out = np.full((n_clusters, n), np.inf)
    for i, d in dijkstra_chunks(graph, src_all, callback, fraction, "assignment"):
        src, lab = src_all[i : i + len(d)], lab_all[i : i + len(d)]
        blk = w1 * d
        blk += w2 * np.abs(C[None, :] - C[src][:, None])
        starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
        red = np.minimum.reduceat(blk, starts, axis=0)
        cl = lab[starts]
        out[cl] = np.minimum(out[cl], red)
    if vertices is not None:
        lost = ~np.isfinite(out).any(axis=0)
        if lost.any():  # shells without a member: Euclidean
            c = np.flatnonzero(lost)
            e = w1 * cdist(vertices[members], vertices[c]) + w2 * np.abs(C[c][None, :] - C[members][:, None])
            for j in range(n_clusters):  # loop over clusters
                sel = member_labels == j
                if sel.any():
                    out[j, c] = e[sel].min(axis=0)
    return out
