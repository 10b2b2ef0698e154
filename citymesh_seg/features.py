"""Per-face geometric quantities of a triangle mesh, vectorized over all faces.

Every function takes plain arrays so it can be used on any mesh; ``BuildingMesh``
exposes them as cached properties. Also the vertex graph of the mesh edges and
geodesic (graph) distances over it.

Shapes: ``vertices (n, 3) float64`` and ``faces (m, 3) int64``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # scipy is imported by the graph functions: reading a mesh needs none of it
    import scipy.sparse as sp


def unique_rows(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct rows of an integer array ``a`` (n, c), in lexicographic order, as
    ``np.unique(a, axis=0, return_index=True, return_inverse=True,
    return_counts=True)`` gives them but without the rows themselves: (first (u,)
    int64 index of each distinct row's first occurrence, inverse (n,) int64,
    counts (u,) int64). One ``lexsort`` of the columns, about twice as fast as
    ``np.unique(axis=0)`` (which sorts the rows as opaque byte strings); equal
    results (``tests/test_features.py``)."""
    a = np.asarray(a)
    n = len(a)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = np.lexsort(a.T[::-1])  # stable: equal rows keep their order, the first leads
    s = a[order]
    new = np.empty(n, bool)
    new[0] = True
    np.any(s[1:] != s[:-1], axis=1, out=new[1:])
    starts = np.flatnonzero(new)
    inverse = np.empty(n, np.int64)
    inverse[order] = new.cumsum() - 1
    return order[starts].astype(np.int64), inverse, np.diff(np.append(starts, n)).astype(np.int64)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (k, 3) arrays: ``np.cross`` for 3-vectors, the same
    products and differences (bitwise equal results) without its axis handling,
    which costs more than the arithmetic on the small arrays of one building."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def face_cross(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Cross product of the two edges from each face's first vertex.

    Returns (m, 3) float64; its length is twice the face area, its direction the
    face normal (right-hand rule on the vertex order).
    """
    v = vertices
    f = faces
    a = v[f[:, 0]]
    return cross(v[f[:, 1]] - a, v[f[:, 2]] - a)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Face areas, (m,) float64 in squared units of the vertices."""
    return 0.5 * np.linalg.norm(face_cross(vertices, faces), axis=1)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit face normals, (m, 3) float64; zero rows for zero-area faces."""
    c = face_cross(vertices, faces)
    n = np.linalg.norm(c, axis=1, keepdims=True)
    return np.divide(c, n, out=np.zeros_like(c), where=n > 0)


def ranges(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s, s + l) for s, l in zip(starts, lengths)])``, vectorized (int64)."""
    lengths = np.asarray(lengths, np.int64)
    if not len(lengths):
        return np.zeros(0, np.int64)
    return np.repeat(
        np.asarray(starts, np.int64) - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths
    ) + np.arange(int(lengths.sum()))


def face_centroids(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Triangle centroids, (m, 3) float64."""
    return vertices[faces].mean(axis=1)


def edge_face_incidence(faces: np.ndarray, n_vertices: int | None = None):
    """Undirected edges of a triangle mesh and the faces around each.

    Returns
    -------
    edges : (e, 2) int64, vertex indices with ``edges[:, 0] < edges[:, 1]``
    edge_of_corner : (m, 3) int64, the edge index of face edge (v_i, v_{i+1})
    """
    f = np.asarray(faces, dtype=np.int64)
    m = len(f)
    half = np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)  # (3m, 2)
    half = np.sort(half, axis=1)
    # unique over 1-D int64 keys: much faster than np.unique(axis=0) on rows
    n = int(half.max()) + 1 if len(half) else 1
    keys, inverse = np.unique(half[:, 0] * n + half[:, 1], return_inverse=True)
    edges = np.stack([keys // n, keys % n], axis=1)
    return edges, inverse.reshape(m, 3)


def face_adjacency(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of faces that share an edge (dual graph), non-manifold edges included.

    An edge shared by k faces yields all k(k-1)/2 pairs.

    Returns
    -------
    pairs : (p, 2) int64, face indices with ``pairs[:, 0] < pairs[:, 1]``, unique
    shared_edge : (p, 2) int64, the vertex indices of the shared edge
    """
    return adjacent_pairs(*edge_face_incidence(faces))


def joined_meshes(meshes):
    """Meshes back to back, for one vectorized pass over a group of buildings: vertices
    (N, 3) of all (each mesh in its own local frame), faces (M, 3) int64 into them, the
    first vertex (k,) and the number of faces (k,) of each mesh."""
    nv = np.array([len(m.vertices) for m in meshes], np.int64)
    nf = np.array([len(m.faces) for m in meshes], np.int64)
    v0 = np.concatenate([[0], np.cumsum(nv)[:-1]]).astype(np.int64)
    f = np.concatenate([np.asarray(m.faces, np.int64).reshape(-1, 3) + v0[i] for i, m in enumerate(meshes)])
    return np.concatenate([m.vertices for m in meshes]), f, v0, nf


def face_adjacency_many(faces: list) -> list:
    """:func:`face_adjacency` of many small meshes in one call: ``faces`` a list of
    (m_i, 3) arrays, each indexing its own vertices; returns ``(pairs, shared_edge)``
    per mesh, equal to one call each. The meshes go back to back (vertex and face
    indices shifted), so pairs never join two meshes and come out grouped by mesh
    in each mesh's own order."""
    if not faces:
        return []
    nf = np.array([len(f) for f in faces], np.int64)
    nv = np.array([int(np.max(f)) + 1 if len(f) else 0 for f in faces], np.int64)
    v0, f0 = np.concatenate([[0], np.cumsum(nv)[:-1]]), np.concatenate([[0], np.cumsum(nf)])
    allf = np.concatenate([np.asarray(f, np.int64).reshape(-1, 3) + v for f, v in zip(faces, v0)])
    pairs, shared = face_adjacency(allf)
    cut = np.searchsorted(pairs[:, 0], f0)
    return [(pairs[a:b] - f0[i], shared[a:b] - v0[i]) for i, (a, b) in enumerate(zip(cut[:-1], cut[1:]))]


def adjacent_pairs(edges: np.ndarray, edge_of_corner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`face_adjacency` from the output of :func:`edge_face_incidence` (when it is at hand).

    ``edges (e, 2)``, ``edge_of_corner (m, 3)``. Returns the same ``pairs (p, 2)``
    and ``shared_edge (p, 2)`` int64, sorted by (first, second) face; a pair
    that shares two edges (a degenerate face) keeps the first in edge-multiplicity
    then edge order.
    """
    m = len(edge_of_corner)
    edge_id = edge_of_corner.ravel()
    face_id = np.repeat(np.arange(m, dtype=np.int64), 3)
    order = np.argsort(edge_id, kind="stable")
    e_sorted, f_sorted = edge_id[order], face_id[order]
    starts = np.flatnonzero(np.concatenate([[True], e_sorted[1:] != e_sorted[:-1]])) if m else np.zeros(0, np.int64)
    counts = np.diff(np.concatenate([starts, [len(e_sorted)]]))
    if len(counts) == 0 or counts.max() < 2:
        return np.empty((0, 2), np.int64), np.empty((0, 2), np.int64)
    pa, pb, pe = [], [], []
    # loop over the (few) distinct edge multiplicities, never over faces
    for k in np.unique(counts[counts >= 2]):
        s = starts[counts == k]
        block = f_sorted[s[:, None] + np.arange(k)]  # (n_k, k)
        i, j = np.triu_indices(k, 1)
        pa.append(block[:, i].ravel())
        pb.append(block[:, j].ravel())
        pe.append(np.repeat(e_sorted[s], len(i)))
    a, b, e = np.concatenate(pa), np.concatenate(pb), np.concatenate(pe)
    keep = a != b  # a degenerate face can use the same edge twice
    a, b, e = a[keep], b[keep], e[keep]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    # unique over 1-D int64 keys (first occurrence): much faster than np.unique(axis=0) on rows
    _, idx = np.unique(lo * m + hi, return_index=True)
    return np.stack([lo[idx], hi[idx]], axis=1), edges[e[idx]]


def adjacency_matrix(pairs: np.ndarray, m: int, weights: np.ndarray | None = None) -> sp.csr_matrix:
    """Symmetric sparse (m, m) matrix of face adjacency from ``pairs (p, 2)``."""
    import scipy.sparse as sp

    w = np.ones(len(pairs)) if weights is None else np.asarray(weights, dtype=np.float64)
    a = sp.coo_matrix((w, (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    return (a + a.T).tocsr()


def dihedral_angles(normals: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Angle between the normals of each adjacent face pair, (p,) float64 radians in [0, pi]."""
    d = np.einsum("ij,ij->i", normals[pairs[:, 0]], normals[pairs[:, 1]])
    return np.arccos(np.clip(d, -1.0, 1.0))


# ------------------------------------------------------------------ geodesics
#: Dijkstra runs over chunks of sources holding at most this many float64 distances (32 MB)
DIJKSTRA_CHUNK_ELEMENTS = 4_000_000


def edge_graph(n_vertices: int, edges: np.ndarray, weights: np.ndarray) -> sp.csr_matrix:
    """Symmetric sparse (n, n) graph over the mesh edges with the given positive weights.

    ``edges (e, 2)`` vertex indices, ``weights (e,)``. Self-loops are dropped;
    weights are raised to at least 1e-12 of the largest, so that a zero-length
    edge (coincident vertices) stays an edge of the graph.
    """
    import scipy.sparse as sp

    keep = edges[:, 0] != edges[:, 1]
    e, w = edges[keep], np.asarray(weights, dtype=np.float64)[keep]
    w = np.maximum(w, 1e-12 * max(float(w.max()) if len(w) else 1.0, 1e-300))
    g = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    return (g + g.T).tocsr()


def vertex_graph(vertices: np.ndarray, faces: np.ndarray, edges: np.ndarray | None = None) -> sp.csr_matrix:
    """Symmetric sparse (n, n) graph of the mesh edges weighted by their Euclidean length.

    ``edges (e, 2)`` from :func:`edge_face_incidence` (computed when None);
    weights in the vertices' length unit (see :func:`edge_graph`).
    """
    if edges is None:
        edges, _ = edge_face_incidence(faces)
    return edge_graph(len(vertices), edges, np.linalg.norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], axis=1))


def dijkstra_chunks(graph: sp.csr_matrix, sources, callback=None, fraction=(0.0, 1.0), label: str = "geodesics"):
    """Dijkstra from ``sources`` a chunk at a time: yields ``(start, block)``, ``block (c, n)``
    float64 the distances from ``sources[start:start + c]`` (inf where there is no path).

    ``c · n <= DIJKSTRA_CHUNK_ELEMENTS`` (at least one source). ``callback(fraction,
    message)``, if given, is called before each chunk with a fraction inside
    ``fraction = (start, end)``; it may raise to stop.
    """
    from scipy.sparse.csgraph import dijkstra

    sources = np.asarray(sources, dtype=np.int64)
    n = graph.shape[0]
    chunk = max(1, DIJKSTRA_CHUNK_ELEMENTS // max(n, 1))
    f0, f1 = fraction
    for i in range(0, len(sources), chunk):  # loop over chunks of sources
        if callback is not None:
            callback(f0 + (f1 - f0) * i / max(len(sources), 1), f"{label} {i}/{len(sources)}")
        yield i, dijkstra(graph, directed=True, indices=sources[i : i + chunk])


def geodesic_distances(
    graph: sp.csr_matrix, sources, targets=None, vertices=None, callback=None, fraction=(0.0, 1.0)
) -> np.ndarray:
    """Graph geodesic distances from ``sources`` (Dijkstra in chunks of sources).

    Parameters
    ----------
    graph : (n, n) sparse symmetric, e.g. :func:`vertex_graph`
    sources : (s,) int vertex indices
    targets : (t,) int vertex indices, or None for all n vertices
    vertices : (n, 3) float64 or None; when given, pairs without a path
        (different connected components) get their Euclidean distance
        instead of ``inf``
    callback, fraction : as :func:`dijkstra_chunks`

    Returns
    -------
    (s, t) float64, in the units of the graph's weights. Memory: the result
    plus one (chunk, n) block (:data:`DIJKSTRA_CHUNK_ELEMENTS`).
    """
    sources = np.asarray(sources, dtype=np.int64)
    tg = np.arange(graph.shape[0]) if targets is None else np.asarray(targets, dtype=np.int64)
    out = np.empty((len(sources), len(tg)))
    for i, d in dijkstra_chunks(graph, sources, callback, fraction):
        out[i : i + len(d)] = d if targets is None else d[:, tg]
    if vertices is not None and len(out) and not np.isfinite(out).all():
        r, c = np.nonzero(~np.isfinite(out))
        out[r, c] = np.linalg.norm(vertices[sources[r]] - vertices[tg[c]], axis=1)
    return out
