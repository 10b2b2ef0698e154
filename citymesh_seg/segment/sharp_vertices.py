"""Hierarchical clustering of global sharp vertices (``--method sharp-vertex``).

Yoo, Park, Park & Ha, "Hierarchical Mesh Segmentation Based on Global Sharp
Vertices", International Journal of Contents 5(4), 2009
(``shared/seeds/yoo-hierarchical-global-sharp-vertices.txt``).

The preset follows the paper's steps in order; every step is a public
function of this module so it can be tested (and reused) on its own:

1. :func:`convex_edges` — an edge is convex when each adjacent face's opposite
   vertex lies below the other face's plane; a tolerance angle lets slightly
   concave edges count as convex (§2.2: "a mesh is usually an approximation of
   a curved surface").
2. :func:`approximate_convex_patches` — ACPs: connected components of the dual
   graph restricted to convex edges (``scipy.sparse.csgraph``).
3. :func:`vertex_marks` — per ACP its convex hull (qhull), pocket and lid, and
   the marks of Table 1 by the VERTEX MARKING algorithm.
4. :func:`sharp_priorities` — priorities 1, 2, 3 of Table 2.
5. :func:`vertex_graph`, :func:`geodesic_distances` — eq. 1, Dijkstra over the
   vertex graph with Euclidean edge lengths, from the sharp vertices only.
6. :func:`merge_curve` — average-linkage hierarchical clustering of the
   priority-1/2 vertices on geodesic distance (eq. 2), cluster centroids and
   G(h) (eq. 3).
7. :func:`choose_n_clusters` — the number of clusters from G(h) (§4), unless
   ``n_segments`` is given.
8. priority-3 vertices join a cluster, then every other vertex joins the
   cluster minimizing eq. 4, ``d = w1·gd + w2·|C_vp − C_vq|``, to the
   cluster's nearest sharp vertex (:func:`nearest_member_distances`).
9. faces take the majority label of their three vertices.

All distances and curvatures are computed on the normalized mesh
(:func:`citymesh_seg.normalize.normalize`: unit max radius), so ``w1 = 0.4``
and ``w2 = 0.6`` weigh quantities of comparable size whatever the model's
units. Faces are oriented consistently and outward first
(:func:`citymesh_seg.orient.orient`): convexity and the sign of the curvature
need it.

Where the paper is ambiguous, and what is implemented
------------------------------------------------------
Convexity and tolerance (step 1)
    The paper gives no tolerance value. ``tolerance_angle`` (degrees) is the
    largest *concave* bend that still counts as convex: an edge between faces
    with unit normals n1, n2 and opposite vertices o1, o2 is convex when
    ``n1·(o2 − a) < 0`` and ``n2·(o1 − a) < 0`` (both opposite vertices below
    the other plane), or when the angle between the normals is at most the
    tolerance. Coplanar faces are therefore always joined. The preset uses
    ``tolerance_angle = 10``: on the benchmark's animals it reproduces the
    profile of the paper's Table 3 (priority 1 dominant, priority 2 near zero,
    5-16 % of the vertices sharp, most of the surface in one ACP), while 0°
    and 5° split smooth parts into hundreds of patches and make priority 2
    dominant (33-54 % of the vertices sharp at 0°); 20° changes little. Non-
    manifold edges give one test per pair of faces around them.

ACP boundary (VERTEX MARKING line 6)
    A face edge is on the boundary of its ACP when no other face of the same
    ACP shares it (an edge between two ACPs, or an open edge of the mesh).
    Lines 11 and 19 ("if V_k is not marked with IN_BOUNDARY_EDGE") are read
    against the final boundary marks of *all* ACPs, so the result does not
    depend on the order in which ACPs are visited.

Hull faces, pocket and lid (steps 3-4)
    The marking algorithm's lines 7-9 and 15-17 are garbled (a pocket face is
    by definition not on the hull, a lid face always is). They are read with
    Table 1: the vertices of ACP faces that lie on the hull get IN_HULL_FACE,
    those of ACP faces not on the hull (the pocket) get IN_POCKET_FACE, and
    the vertices of the lid (hull surface not covered by the ACP) get
    IN_LID_FACE; marks accumulate (a vertex can carry several).
    qhull triangulates coplanar hull facets arbitrarily, so hull triangles are
    never compared with mesh triangles. Instead:

    * an ACP face is *on the hull* when its three vertices lie (within
      ``1e-9`` of the patch's extent) on the plane of one hull facet incident
      to one of them (qhull's facets of its vertices, or the facet a
      coplanar point was assigned to with option ``Qc``);
    * a vertex is *in the lid* when it lies on the hull surface (an extreme
      point, a point qhull reports as coplanar with a facet, or a vertex of an
      on-hull face) and the ACP faces on the hull do not cover the hull
      surface around it: the sum of their corner angles at the vertex is
      smaller (by more than 1e-6 rad) than the hull's total angle there (the
      sum of the hull facets' corner angles at an extreme point; 2π at a
      non-extreme point of the hull surface).

    For a hull in general position this is exactly "the vertex belongs to a
    hull triangle that is not a face of the ACP"; on coplanar configurations
    it marks the vertices of the true (regularized-difference) lid whatever
    qhull's triangulation. The paper states that IN_HULL_FACE and IN_LID_FACE
    vertices are EXTREME; that holds in general position only: a non-extreme
    vertex on a flat hull face (the rim of a pit cut into a cube's face) can
    carry IN_HULL_FACE and IN_LID_FACE. It gets no priority, since priorities
    require EXTREME.

Degenerate patches (step 3)
    A single triangle is handled without qhull (its three vertices are
    extreme, it is on its hull, nothing is lid). A patch whose points lie
    within 1e-9 of its extent from one plane, or for which 3-d qhull raises
    ``QhullError`` (flat or nearly flat input), gets the 2-d hull of its
    points projected on their best-fit plane: the hull is that convex
    polygon, counted once (on the patch's side), every face is on it, the hull
    angle is the polygon's interior angle at an extreme point, π on its edges
    and 2π inside, and the lid is the part of the polygon the faces do not
    cover. A patch whose points are collinear (2-d qhull fails as well, zero
    area) gets no EXTREME, hull, lid or pocket marks; a warning counts them.

Priorities (step 4, Table 2)
    Table 2 is garbled in the text; the reading of the issue is used:
    1 = EXTREME and not IN_HULL_FACE (every hull face around it is lid: a tip,
    vertex 'b' of Fig. 2), 2 = EXTREME and not IN_LID_FACE (the hull around it
    is all ACP faces, 'd'), 3 = EXTREME and IN_HULL_FACE and IN_LID_FACE
    ('c'). Vertices on an ACP boundary get no priority: Fig. 2 sets the
    boundary vertices 'a' and 'e' apart from the sharp ones, and the marking
    algorithm gives them no hull or lid tag, which would make every extreme
    boundary vertex satisfy both rows 1 and 2 at once.

Geodesic distance (step 5, eq. 1)
    Dijkstra (``scipy.sparse.csgraph.dijkstra``) over the mesh edges weighted by
    their length, run from the priority-1/2 vertices in chunks, of which only
    the (s × sharp) block towards the sharp vertices of priorities 1-3 is
    kept; for eq. 4 again from every sharp vertex, reduced chunk by chunk to
    the (k × n) per-cluster minima (preset), or from the k medoids
    (``assignment="centroid"`` / ``"path"``). Vertices of different connected
    components (shells) have no path (not in the paper, whose meshes are
    connected): between sharp vertices the Euclidean distance stands in, so
    that the clustering sees finite distances; in step 8 a vertex joins only
    clusters with a sharp vertex (a medoid) on its own shell, and a shell
    without any uses the Euclidean distance in eq. 4.

Clustering and centroids (step 6, eqs. 2-3)
    ``scipy.cluster.hierarchy.linkage(method="average")`` on the condensed
    geodesic distances of the priority-1 and priority-2 vertices (the paper
    uses the average of eq. 2; ``linkage="single"`` or ``"complete"`` gives its
    minimum / maximum variants). A cluster's centroid is its member with the
    smallest summed geodesic distance to the other members (ties: the smallest
    vertex index). The merge sequence is replayed to follow the centroids and
    G(h), the smallest geodesic distance between two centroids when there are
    h clusters, for h = s, s−1, …, 2 (s = number of priority-1/2 vertices).

Number of clusters (step 7, §4)
    "find the place when the measure is increased the most rapidly" (as in
    Katz & Tal 2003, who maximize the first derivative of their G). G(h)
    grows as clusters merge (the centroids left are farther apart), slowly
    while near-by sharp vertices merge and steeply at the end. Two readings
    are implemented (:func:`choose_n_clusters`):

    * ``n_clusters_rule="jump"`` (the preset, the first derivative): the
      largest single increase, ``k = argmax ΔG(h)``, ``ΔG(h) = G(h) − G(h+1)``
      (the increase caused by the merge that leaves h clusters) over
      h = 2 … s−1;
    * ``"knee"``: the h where the increase of G speeds up the most, the knee
      of the curve (the point farthest below the chord from h = 2 to h = s,
      both axes scaled to [0, 1]; no point below the chord falls back to the
      jump).

    Ties go to the largest h (the first met while merging); s ≤ 2 gives k = s.
    The jump finds the three parts of two cubes joined by a bar (the knee
    finds 6: the two cubes and four pieces of the bar, where G stops being
    flat). On the benchmark's 19 meshes it picks the last merges, where the
    centroids are far apart and every increase is large: k = 2-6 (2 on 13 of
    them, also on copies decimated to the paper's vertex counts), where the
    paper's Fig. 2 chooses 13 of 49 and 15 of 52 initial clusters and its
    Table 3 reports 11-18; the knee gives k = 12-46 on 17 of the 19 meshes,
    the paper's order of magnitude, and lowers the mean Rand Index error with
    automatic k from 0.349 to 0.276 (``benchmarks/psb_sharp_vertex.py``). The
    paper's plots of G are not in the text, so neither reading can be checked
    against them. A given ``n_segments`` replaces the rule; when it exceeds
    s, the s priority-1/2 vertices are all kept as clusters and a warning is
    logged.

Priority-3 and other vertices (step 8, eq. 4)
    "Sharp vertices with the priority 3 are used for the detailed
    segmentation as the secondary vertices": each priority-3 vertex joins the
    cluster with the smallest average geodesic distance to its members (the
    clustering's own metric, eq. 2), before and independently of eq. 4.

    Which vertex ``v_q`` of a cluster eq. 4 measures to is not said outright.
    §3.3 says the priority-1/2 vertices "are hierarchically clustered by being
    regarded as the centroids" (of the features), and §4 that the borders
    depend on "the geodesic distance between the non-sharp vertices and the
    centroids of clusters of sharp vertices", while eq. 3 names one centroid
    per cluster. The preset (``assignment="nearest"``) reads "the centroids of
    clusters" as the sharp vertices the clusters are made of and "merged into
    the nearest cluster" as eq. 2's *minimum* metric applied to eq. 4: every
    other vertex v joins the cluster c minimizing
    ``d(v, c) = min over sharp vertices q of c (priorities 1-3) of
    w1·gd(v, q) + w2·|C_v − C_q|`` (ties: the lowest cluster index).
    ``assignment="centroid"`` takes eq. 4 to the one medoid of eq. 3 instead,
    ``d(v, c) = w1·gd(v, m_c) + w2·|C_v − C_{m_c}|``: the borders are then
    geodesic bisectors between medoids, which cut across limbs (see
    ``benchmarks/psb_sharp_vertex.py``: mean Rand Index error with k given
    0.290 for the centroid reading with raw curvature, 0.231 for the preset).
    The cost is one more Dijkstra run per sharp vertex (priorities 1-3),
    reduced to the (k × n) per-cluster minima chunk by chunk
    (:func:`nearest_member_distances`).

    C is the **mean curvature** ``(k_min + k_max) / 2`` of
    :func:`citymesh_seg.curvature.vertex_curvatures` (normal-cycle tensor, one
    ring) on the normalized, outward-oriented mesh: it is the usual scalar
    "vertex curvature" of a curvature tensor and, being signed, tells convex
    parts (C > 0) from the concave creases between them (C < 0), the minima
    rule the paper cites ([16], [17]); the curvedness
    ``sqrt((k_min² + k_max²)/2)`` is unsigned and would put a concave crease
    next to a convex tip of the same magnitude. ``curvature="curvedness"`` is
    kept as an option. Sharp vertices keep their cluster.

Curvature unit (eq. 4's weights)
    The weights 0.4 and 0.6 only mean something when both terms are of
    comparable size; the paper does not give units (its meshes are the
    benchmark's, in their own units). Normalizing the mesh (unit max radius)
    makes geodesic distances dimensionless, ≤ ~3, but not the curvature: a
    one-ring estimate grows as 1 / edge length at creases, and on the
    normalized benchmark meshes ``|C|`` spans ~1-80, so the raw second term
    outweighs the first by one to two orders and the assignment follows the
    curvature alone. The preset divides C by its own scale,
    ``curvature_scale = 0.95``: the 95th percentile of ``|C|`` over the mesh
    (:func:`curvature_unit`, fitted as ``curvature_unit_``), so that ``|C|``
    is ≤ 1 on 95 % of the vertices, like the distances; a flat mesh (the
    percentile is 0) is not scaled. ``curvature_scale=None`` keeps the raw
    curvature. Measured with k given (mean Rand Index error over the 19
    benchmark meshes): nearest reading 0.262 raw, 0.231 scaled; centroid
    reading 0.290 raw, 0.260 scaled; the choice of percentile matters little
    (0.90: 0.232, 0.95: 0.231, 0.99: 0.232; twice or half the 95 % unit:
    0.234, 0.238).

Faces (step 9)
    A face takes the label of at least two of its vertices; when all three
    differ, the label of the vertex with the smallest ``d`` to its own
    cluster (ties: the first corner).

Fallbacks (not in the paper)
    No priority-1/2 vertex (a flat open patch, a mesh whose every extreme
    point is on an ACP boundary): one segment, with a warning.

Options beyond the paper (off in the preset)
    ``assignment="path"``: eq. 4 summed along the path instead of taken
    between the two end points, ``d(v, c) = min over paths Σ_e (w1·ℓ_e +
    w2·|C_i − C_j|)`` (Dijkstra from the k centroids on these edge weights):
    every change of curvature on the way costs, which puts the borders on the
    creases (0.237 with k given). ``curvature="curvedness"``,
    ``linkage="single"`` / ``"complete"`` (eq. 2's other two metrics).

Fitted attributes
-----------------
``labels_ (m,) int64``, ``n_segments_``, and for inspection:
``vertex_labels_ (n,) int64``, ``marks_ (n,) uint8`` (bits of :class:`Mark`),
``priority_ (n,) int8`` (0 = not sharp), ``acp_ (m,) int64`` (patch of each
face), ``sharp_ (s,) int64`` (priority-1/2 vertices, the leaves of the
clustering), ``linkage_ (s−1, 4)``, ``merge_curve_ (s+1,)`` (``G[h]``, NaN for
h < 2), ``n_clusters_auto_`` (the k of the G rule, also when ``n_segments``
is given), ``centroids_ (k,) int64`` vertex indices, ``curvature_unit_`` (float, the
unit eq. 4's curvature is divided by).

Cost
----
Vectorized numpy / scipy.sparse; Python loops run over ACPs (one qhull call
each, single triangles excluded), over Dijkstra chunks and over the s − 1
merges, never over faces or vertices. The largest dense arrays are the
(s × sharp) geodesic block, a (chunk × n) Dijkstra chunk with
chunk·n ≤ 4·10⁶ and the (k × n) eq. 4 distances to the clusters; no dense
array is larger than (sharp vertices × vertices). Time: two Dijkstra passes,
one per priority-1/2 vertex (the clustering) and one per sharp vertex
(eq. 4), O((s12 + s) · n log n).
"""
from __future__ import annotations

import enum
import logging
import math

import numpy as np
import scipy.sparse as sp
from scipy.cluster.hierarchy import linkage as _linkage
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.distance import cdist, squareform

from .base import Segmenter, check_count, register, report

logger = logging.getLogger(__name__)

__all__ = ["Mark", "SharpVertexHierarchical", "convex_edges", "approximate_convex_patches",
           "vertex_marks", "sharp_priorities", "edge_table", "face_pairs", "vertex_graph", "geodesic_distances",
           "merge_curve", "choose_n_clusters", "cut_tree", "medoids", "curvature_unit",
           "nearest_member_distances"]

#: relative tolerance (of a patch's extent) for "on a hull plane" and "flat patch"
_PLANE_RTOL = 1e-9
#: angle tolerance (radians) for "the hull around a vertex is covered by ACP faces"
_ANGLE_ATOL = 1e-6
#: Dijkstra chunks hold at most this many float64 distances (32 MB)
_CHUNK_ELEMENTS = 4_000_000


class Mark(enum.IntFlag):
    """Vertex marks of Table 1 (bits of ``marks_``)."""

    EXTREME = 1           #: an extreme point of the convex hull of an ACP
    IN_POCKET_FACE = 2    #: a vertex of an ACP face that is not on the ACP's hull
    IN_HULL_FACE = 4      #: a vertex of an ACP face that is on the ACP's hull
    IN_LID_FACE = 8       #: on the part of the hull surface the ACP does not cover
    IN_BOUNDARY_EDGE = 16  #: on an edge of an ACP's boundary


# ------------------------------------------------------------------ geometry
def _corner_angles(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Interior angle at each corner of each triangle, (t, 3) float64 radians (0 when degenerate)."""
    p = points[tris]                                   # (t, 3, d)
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


def _unit_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    c = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    n = np.linalg.norm(c, axis=1, keepdims=True)
    return np.divide(c, n, out=np.zeros_like(c), where=n > 0)


def edge_table(faces: np.ndarray, n_vertices: int | None = None):
    """Undirected edges and the edge of each face corner, like ``features.edge_face_incidence``.

    Same output (edges sorted lexicographically, ``edges[:, 0] < edges[:, 1]``),
    computed with one 1-d ``np.unique`` over integer keys ``lo · n + hi``
    instead of a row-wise ``unique(axis=0)`` (about 10x faster on 10⁵ faces).

    Returns edges (e, 2) int64 and edge_of_corner (m, 3) int64 (face edge
    ``(f[i], f[i+1])``).
    """
    f = np.asarray(faces, dtype=np.int64)
    m = len(f)
    n = int(f.max()) + 1 if n_vertices is None and m else int(n_vertices or 0)
    a, b = f.ravel(), np.roll(f, -1, axis=1).ravel()
    key = np.minimum(a, b) * max(n, 1) + np.maximum(a, b)
    uk, inv = np.unique(key, return_inverse=True)
    edges = np.stack([uk // max(n, 1), uk % max(n, 1)], axis=1)
    return edges, inv.reshape(m, 3).astype(np.int64)


def face_pairs(edges: np.ndarray, eoc: np.ndarray):
    """Adjacent face pairs from :func:`edge_table`, like ``features.face_adjacency``.

    Returns pairs (p, 2) int64 (``pairs[:, 0] < pairs[:, 1]``, unique) and the
    vertices (p, 2) of the shared edge; an edge of k faces gives k(k-1)/2 pairs.
    """
    m = len(eoc)
    edge_id = eoc.ravel()
    face_id = np.repeat(np.arange(m, dtype=np.int64), 3)
    order = np.argsort(edge_id, kind="stable")
    e_sorted, f_sorted = edge_id[order], face_id[order]
    starts = np.flatnonzero(np.r_[True, e_sorted[1:] != e_sorted[:-1]]) if m else np.zeros(0, np.int64)
    counts = np.diff(np.r_[starts, len(e_sorted)])
    if len(counts) == 0 or counts.max() < 2:
        return np.empty((0, 2), np.int64), np.empty((0, 2), np.int64)
    pa, pb, pe = [], [], []
    for k in np.unique(counts[counts >= 2]):           # loop over edge multiplicities
        st = starts[counts == k]
        block = f_sorted[st[:, None] + np.arange(k)]
        i, j = np.triu_indices(k, 1)
        pa.append(block[:, i].ravel())
        pb.append(block[:, j].ravel())
        pe.append(np.repeat(e_sorted[st], len(i)))
    a, b, e = np.concatenate(pa), np.concatenate(pb), np.concatenate(pe)
    keep = a != b
    a, b, e = a[keep], b[keep], e[keep]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * m + hi
    _, idx = np.unique(key, return_index=True)
    return np.stack([lo[idx], hi[idx]], axis=1), edges[e[idx]]


# -------------------------------------------------------------- 1. convexity
def convex_edges(vertices: np.ndarray, faces: np.ndarray, pairs: np.ndarray, shared: np.ndarray,
                 tolerance_angle: float = 10.0) -> np.ndarray:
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
    o1 = f1.sum(axis=1) - a - b                         # the vertex of f1 not on the edge
    o2 = f2.sum(axis=1) - a - b
    normals = _unit_normals(vertices, faces)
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
        _, eoc = edge_table(faces, n)
    n_acp = int(acp.max()) + 1
    key = eoc.ravel() * n_acp + np.repeat(acp, 3)
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    lonely = (cnt[inv.ravel()] == 1).reshape(m, 3)     # corner edge (f[i], f[i+1]) is on the boundary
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
    cand = (fp @ inc).tocoo()                          # (ACP face, hull facet) sharing a point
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
    Q = (P - P.mean(axis=0)) @ basis                  # (np, 2)
    try:
        hull = ConvexHull(Q, qhull_options="Qc")
    except QhullError:
        return None
    npts = len(P)
    ring = hull.vertices                              # counter-clockwise
    extreme = np.zeros(npts, bool)
    extreme[ring] = True
    prev, nxt = Q[np.roll(ring, 1)] - Q[ring], Q[np.roll(ring, -1)] - Q[ring]
    cos = np.einsum("ij,ij->i", prev, nxt) / np.maximum(
        np.linalg.norm(prev, axis=1) * np.linalg.norm(nxt, axis=1), 1e-300)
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


def vertex_marks(vertices: np.ndarray, faces: np.ndarray, acp: np.ndarray, progress=None,
                 fraction=(0.0, 1.0), eoc=None):
    """VERTEX MARKING (step 3): the marks of Table 1 for every vertex.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    acp : (m,) int64 ACP of each face (:func:`approximate_convex_patches`)
    progress, fraction : optional progress callback, called every few hundred
        ACPs with a fraction inside ``fraction = (start, end)``
    eoc : (m, 3) edge of each face corner (:func:`edge_table`), computed when None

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
    for i, p in enumerate(big):                        # loop over ACPs, not faces
        if progress is not None and i % 256 == 0:
            report(progress, f0 + (f1 - f0) * i / max(len(big), 1), f"convex hulls {i}/{len(big)}")
        idx = order[starts[p]:starts[p] + counts[p]]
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
        logger.warning("%d approximate convex patches have no area (collinear points); "
                       "they get no hull marks", collinear)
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


# ---------------------------------------------------------------- 5. geodesics
def vertex_graph(vertices: np.ndarray, faces: np.ndarray, edges=None) -> sp.csr_matrix:
    """Symmetric sparse (n, n) graph of the mesh edges weighted by their Euclidean length (eq. 1).

    ``edges`` (e, 2) from :func:`edge_table` (computed when None). Zero-length
    edges (coincident vertices) get a tiny positive weight so that they stay
    edges of the graph.
    """
    n = len(vertices)
    if edges is None:
        edges, _ = edge_table(faces, n)
    edges = edges[edges[:, 0] != edges[:, 1]]
    w = np.linalg.norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], axis=1)
    w = np.maximum(w, 1e-12 * max(float(w.max()) if len(w) else 1.0, 1e-300))
    g = sp.coo_matrix((w, (edges[:, 0], edges[:, 1])), shape=(n, n))
    return (g + g.T).tocsr()


def geodesic_distances(graph: sp.csr_matrix, sources, targets=None, vertices=None,
                       progress=None, fraction=(0.0, 1.0)) -> np.ndarray:
    """Graph geodesic distances from ``sources`` (eq. 1), Dijkstra in chunks of sources.

    Parameters
    ----------
    graph : (n, n) sparse symmetric, :func:`vertex_graph`
    sources : (s,) int vertex indices
    targets : (t,) int vertex indices, or None for all n vertices
    vertices : (n, 3) float64 or None; when given, pairs without a path
        (different connected components) get their Euclidean distance
        instead of ``inf``
    progress, fraction : optional progress callback between chunks

    Returns
    -------
    (s, t) float64, in the units of the graph's weights. Memory: the result
    plus one (chunk, n) block with chunk·n ≤ 4·10⁶.
    """
    sources = np.asarray(sources, dtype=np.int64)
    n = graph.shape[0]
    tg = np.arange(n) if targets is None else np.asarray(targets, dtype=np.int64)
    out = np.empty((len(sources), len(tg)))
    chunk = max(1, _CHUNK_ELEMENTS // max(n, 1))
    f0, f1 = fraction
    for i in range(0, len(sources), chunk):            # loop over chunks of sources
        if progress is not None:
            report(progress, f0 + (f1 - f0) * i / max(len(sources), 1), f"geodesics {i}/{len(sources)}")
        src = sources[i:i + chunk]
        d = dijkstra(graph, directed=True, indices=src)
        out[i:i + len(src)] = d if targets is None else d[:, tg]
    if vertices is not None and len(out) and not np.isfinite(out).all():
        r, c = np.nonzero(~np.isfinite(out))
        out[r, c] = np.linalg.norm(vertices[sources[r]] - vertices[tg[c]], axis=1)
    return out


# -------------------------------------------------------- 6-7. clustering, G(h)
def medoids(D: np.ndarray, labels: np.ndarray, n_clusters: int, ids=None) -> np.ndarray:
    """Member with the smallest summed distance to its cluster, per cluster: (k,) positions.

    D : (s, s) distances, labels : (s,) ints 0..k-1; ties go to the smallest
    ``ids`` (default the position).
    """
    ids = np.arange(len(labels)) if ids is None else np.asarray(ids)
    out = np.empty(n_clusters, np.int64)
    for c in range(n_clusters):                        # loop over clusters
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
    nni[:s] = Dm.argmin(axis=1)                       # leaf id == position
    G[s] = nnd[:s].min()
    for j in range(s - 1):                             # loop over merges (clusters), not vertices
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
    if rule not in ("knee", "jump"):
        raise ValueError(f"rule={rule!r} must be 'knee' or 'jump'")
    g = np.asarray(G[2:s + 1], dtype=np.float64)          # g[h - 2] = G(h), h = 2..s
    if rule == "knee" and np.isfinite(g).all() and g.max() > g.min():
        x = np.arange(len(g)) / (len(g) - 1.0)
        y = (g - g.min()) / (g.max() - g.min())
        below = (y[0] + (y[-1] - y[0]) * x) - y
        if below.max() > 1e-12:
            return int(np.flatnonzero(below >= below.max() - 1e-12).max()) + 2
    jump = g[:-1] - g[1:]                                  # jump[h - 2] = G(h) − G(h + 1), h = 2..s-1
    jump = np.where(np.isfinite(jump), jump, -np.inf)
    best = np.flatnonzero(jump >= jump.max())
    return int(best.max()) + 2


def cut_tree(Z: np.ndarray, s: int, k: int) -> np.ndarray:
    """Leaf labels (s,) int64 after the first s − k merges of ``Z``: exactly k clusters, 0..k-1
    numbered by their smallest leaf."""
    parent = np.arange(2 * s - 1)
    for j in range(s - k):                             # loop over merges
        parent[int(Z[j, 0])] = parent[int(Z[j, 1])] = s + j
    root = parent.copy()
    while True:
        nxt = root[root]
        if np.array_equal(nxt, root):
            break
        root = nxt
    lab = root[:s]
    _, first = np.unique(lab, return_index=True)
    order = np.argsort(first)                          # number clusters by smallest leaf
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


def nearest_member_distances(graph: sp.csr_matrix, members, member_labels, n_clusters: int,
                             C: np.ndarray, w1: float, w2: float, vertices=None,
                             progress=None, fraction=(0.0, 1.0)) -> np.ndarray:
    """Eq. 4 from every vertex to its nearest member of each cluster: (k, n) float64.

    ``d[c, v] = min over members q of cluster c of w1·gd(v, q) + w2·|C_v − C_q|``.

    Parameters
    ----------
    graph : (n, n) sparse, :func:`vertex_graph`
    members : (s,) int vertex indices (the sharp vertices), ``member_labels``
        (s,) their clusters 0..k-1
    C : (n,) float64 vertex curvatures; w1, w2 the weights of eq. 4
    vertices : (n, 3) or None; when given, a vertex with no path to any
        member (another shell) gets eq. 4 with the Euclidean distance

    Dijkstra runs from the members in chunks sorted by cluster; each (chunk,
    n) block is reduced to per-cluster minima at once (``np.minimum.reduceat``),
    so memory is one block (chunk·n ≤ 4·10⁶) plus the (k, n) result.
    """
    members = np.asarray(members, dtype=np.int64)
    member_labels = np.asarray(member_labels, dtype=np.int64)
    n = graph.shape[0]
    order = np.argsort(member_labels, kind="stable")
    src_all, lab_all = members[order], member_labels[order]
    out = np.full((n_clusters, n), np.inf)
    chunk = max(1, _CHUNK_ELEMENTS // max(n, 1))
    f0, f1 = fraction
    for i in range(0, len(src_all), chunk):             # loop over chunks of sources
        if progress is not None:
            report(progress, f0 + (f1 - f0) * i / max(len(src_all), 1), f"assignment {i}/{len(src_all)}")
        src, lab = src_all[i:i + chunk], lab_all[i:i + chunk]
        blk = w1 * dijkstra(graph, directed=True, indices=src)
        blk += w2 * np.abs(C[None, :] - C[src][:, None])
        starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
        red = np.minimum.reduceat(blk, starts, axis=0)
        cl = lab[starts]
        out[cl] = np.minimum(out[cl], red)
    if vertices is not None:
        lost = ~np.isfinite(out).any(axis=0)
        if lost.any():                                  # shells without a member: Euclidean
            c = np.flatnonzero(lost)
            e = w1 * cdist(vertices[members], vertices[c]) + w2 * np.abs(C[c][None, :] - C[members][:, None])
            for j in range(n_clusters):                 # loop over clusters
                sel = member_labels == j
                if sel.any():
                    out[j, c] = e[sel].min(axis=0)
    return out


# -------------------------------------------------------------- the segmenter
@register("sharp-vertex")
class SharpVertexHierarchical(Segmenter):
    """Hierarchical clustering of global sharp vertices (Yoo et al. 2009).

    Parameters
    ----------
    n_segments : int or None, number of clusters; None (the paper) chooses it from G(h)
    tolerance_angle : float, degrees, concave bend still counted as a convex edge (step 1)
    w1, w2 : float, weights of geodesic distance and curvature difference in eq. 4
    linkage : "average" (the paper), "single" or "complete": eq. 2's average, minimum or maximum
    curvature : "mean" (the preset) or "curvedness": the vertex curvature C of eq. 4
    curvature_scale : float in (0, 1] or None; C is divided by this quantile of |C| (0.95)
        so that eq. 4's two terms are comparable; None keeps the raw curvature
    assignment : "nearest" (the preset: eq. 4 to the nearest sharp vertex of each cluster),
        "centroid" (eq. 4 to each cluster's medoid) or "path" (not in the paper: eq. 4
        summed over the edges of the path, ``min Σ w1·ℓ_e + w2·|ΔC_e|``)
    n_clusters_rule : "jump" (the preset) or "knee": how k is read from G(h) when
        ``n_segments`` is None (:func:`choose_n_clusters`)
    """

    def __init__(self, *, n_segments=None, tolerance_angle=10.0, w1=0.4, w2=0.6,
                 linkage="average", curvature="mean", curvature_scale=0.95, assignment="nearest",
                 n_clusters_rule="jump"):
        self.n_segments = n_segments
        self.tolerance_angle = tolerance_angle
        self.w1 = w1
        self.w2 = w2
        self.linkage = linkage
        self.curvature = curvature
        self.curvature_scale = curvature_scale
        self.assignment = assignment
        self.n_clusters_rule = n_clusters_rule

    def _validate_params(self):
        check_count("n_segments", self.n_segments, automatic=True)
        if not 0 <= float(self.tolerance_angle) < 180:
            raise ValueError(f"tolerance_angle={self.tolerance_angle} must be in [0, 180) degrees")
        if float(self.w1) < 0 or float(self.w2) < 0 or float(self.w1) + float(self.w2) <= 0:
            raise ValueError(f"w1={self.w1}, w2={self.w2} must be >= 0 and not both 0")
        if self.linkage not in ("average", "single", "complete"):
            raise ValueError(f"linkage={self.linkage!r} must be 'average', 'single' or 'complete'")
        if self.curvature not in ("mean", "curvedness"):
            raise ValueError(f"curvature={self.curvature!r} must be 'mean' or 'curvedness'")
        if self.assignment not in ("nearest", "centroid", "path"):
            raise ValueError(f"assignment={self.assignment!r} must be 'nearest' (the preset), 'centroid' or 'path'")
        if self.n_clusters_rule not in ("knee", "jump"):
            raise ValueError(f"n_clusters_rule={self.n_clusters_rule!r} must be 'jump' (the preset) or 'knee'")
        q = self.curvature_scale
        if q is not None and (isinstance(q, bool) or not isinstance(q, (int, float, np.floating))
                              or not 0 < float(q) <= 1):
            raise ValueError(f"curvature_scale={q!r} must be a quantile in (0, 1] or None (raw curvature)")

    def _fit(self, mesh, progress):
        from ..normalize import normalize
        from ..orient import orient

        norm, _ = normalize(mesh)
        v = norm.vertices
        f = np.array(mesh.faces)
        flip = orient(v, f, norm.face_areas)
        f[flip] = f[flip][:, [0, 2, 1]]
        n, m = len(v), len(f)
        report(progress, 0.02, "oriented and normalized")

        # 1-2. convex edges and approximate convex patches
        edges, eoc = edge_table(f, n)
        pairs, shared = face_pairs(edges, eoc)
        convex = convex_edges(v, f, pairs, shared, self.tolerance_angle)
        acp = approximate_convex_patches(m, pairs, convex)
        self.acp_ = acp
        report(progress, 0.05, f"{acp.max() + 1} approximate convex patches")

        # 3-4. marks and priorities
        marks, _ = vertex_marks(v, f, acp, progress, (0.05, 0.25), eoc)
        prio = sharp_priorities(marks)
        self.marks_, self.priority_ = marks, prio
        p12 = np.flatnonzero((prio == 1) | (prio == 2))
        p3 = np.flatnonzero(prio == 3)
        self.sharp_ = p12
        logger.info("building %s: %d vertices, %d sharp (priority 1: %d, 2: %d, 3: %d)", mesh.id, n,
                    len(p12) + len(p3), int((prio == 1).sum()), int((prio == 2).sum()), len(p3))
        report(progress, 0.25, f"{len(p12)} sharp vertices of priority 1-2, {len(p3)} of priority 3")
        if len(p12) == 0:
            logger.warning("building %s has no sharp vertex of priority 1 or 2 (every extreme point "
                           "lies on an ACP boundary); it is left as one segment", mesh.id)
            self.linkage_ = np.empty((0, 4))
            self.merge_curve_ = np.full(1, np.nan)
            self.n_clusters_auto_ = 1
            self.centroids_ = np.empty(0, np.int64)
            self.vertex_labels_ = np.zeros(n, np.int64)
            return np.zeros(m, np.int64)

        # 5. geodesic distances from the priority-1/2 vertices to all sharp vertices (priority 1-3)
        graph = vertex_graph(v, f, edges)
        sharp_all = np.r_[p12, p3]
        s = len(p12)
        D = geodesic_distances(graph, p12, sharp_all, v, progress, (0.25, 0.6))   # (s, s + s3)
        D12 = 0.5 * (D[:, :s] + D[:, :s].T)
        np.fill_diagonal(D12, 0.0)
        D3 = D[:, s:].T                                                           # (s3, s)
        del D
        report(progress, 0.6, "geodesic distances")

        # 6-7. hierarchical clustering and the number of clusters
        if s >= 2:
            Z = _linkage(squareform(D12, checks=False), method=self.linkage)
            G = merge_curve(D12, Z)
        else:
            Z, G = np.empty((0, 4)), np.full(2, np.nan)
        self.linkage_, self.merge_curve_ = Z, G
        self.n_clusters_auto_ = k_auto = choose_n_clusters(G, self.n_clusters_rule)
        if self.n_segments is None:
            k = k_auto
        else:
            k = int(self.n_segments)
            if k > s:
                logger.warning("n_segments=%d exceeds the %d sharp vertices of priority 1-2 of building "
                               "%s; using %d clusters (lower n_segments or tolerance_angle)", k, s, mesh.id, s)
                k = s
        leaf = cut_tree(Z, s, k) if s >= 2 else np.zeros(1, np.int64)
        report(progress, 0.7, f"{k} clusters (G rule: {k_auto})")

        # 8a. priority-3 vertices join the cluster of smallest average distance (eq. 2)
        sharp_lab = np.empty(len(sharp_all), np.int64)
        sharp_lab[:s] = leaf
        if len(p3):
            memb = sp.csr_matrix((np.ones(s), (np.arange(s), leaf)), shape=(s, k))
            avg = np.asarray(memb.T @ D3.T).T / np.bincount(leaf, minlength=k)
            sharp_lab[s:] = np.argmin(avg, axis=1)
        cent = p12[medoids(D12, leaf, k, ids=p12)]
        self.centroids_ = cent
        report(progress, 0.75, "priority-3 vertices joined")

        return self._assign(v, f, edges, graph, sharp_all, sharp_lab, cent, progress)

    def _assign(self, v, f, edges, graph, sharp_all, sharp_lab, cent, progress):
        """Steps 8b-9: every non-sharp vertex joins a cluster by eq. 4, faces by majority.

        ``v`` (n, 3) normalized vertices, ``f`` (m, 3) outward faces, ``edges``
        (e, 2), ``graph`` (n, n) of :func:`vertex_graph`, ``sharp_all`` (s,) the
        sharp vertices with their labels ``sharp_lab`` (s,), ``cent`` (k,) the
        centroid vertices. Returns face labels (m,) int64.
        """
        from ..curvature import vertex_curvatures

        n, m = len(v), len(f)
        # 8b. every other vertex: eq. 4
        kmin, kmax, _, _ = vertex_curvatures(v, f)
        C = 0.5 * (kmin + kmax) if self.curvature == "mean" else np.sqrt(0.5 * (kmin ** 2 + kmax ** 2))
        self.curvature_unit_ = unit = curvature_unit(C, self.curvature_scale)
        C = C / unit
        w1, w2 = float(self.w1), float(self.w2)
        k = len(cent)
        if self.assignment == "nearest":
            d = nearest_member_distances(graph, sharp_all, sharp_lab, k, C, w1, w2, v, progress, (0.75, 0.9))
        else:
            dC = np.abs(C[None, :] - C[cent][:, None])                          # (k, n)
            if self.assignment == "centroid":
                d = w1 * geodesic_distances(graph, cent, None, None, progress, (0.75, 0.9))
                d += w2 * dC
            else:                                   # "path": eq. 4 summed along the path
                a, b = edges[:, 0], edges[:, 1]
                w = w1 * np.linalg.norm(v[b] - v[a], axis=1) + w2 * np.abs(C[b] - C[a])
                w = np.maximum(w, 1e-12 * max(float(w.max()) if len(w) else 1.0, 1e-300))
                pg = sp.coo_matrix((w, (a, b)), shape=(n, n))
                d = geodesic_distances((pg + pg.T).tocsr(), cent, None, None, progress, (0.75, 0.9))
            lost = ~np.isfinite(d).any(axis=0)      # shells without a centroid: Euclidean
            if lost.any():
                c = np.flatnonzero(lost)
                d[:, c] = w1 * cdist(v[cent], v[c]) + w2 * dC[:, c]
            del dC
        vlab = np.argmin(d, axis=0)
        vlab[sharp_all] = sharp_lab
        d_own = d[vlab, np.arange(n)]
        del d
        self.vertex_labels_ = vlab
        report(progress, 0.95, "vertices assigned")

        # 9. faces: majority of their vertices, ties by the smallest d
        l0, l1, l2 = vlab[f[:, 0]], vlab[f[:, 1]], vlab[f[:, 2]]
        corner = np.argmin(d_own[f], axis=1)
        tie = vlab[f[np.arange(m), corner]]
        labels = np.where((l0 == l1) | (l0 == l2), l0, np.where(l1 == l2, l1, tie))
        return labels
