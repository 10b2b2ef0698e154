"""Hierarchical clustering of global sharp vertices (``--method sharp-vertex``).

Yoo, Park, Park & Ha, "Hierarchical Mesh Segmentation Based on Global Sharp
Vertices", International Journal of Contents 5(4), 2009
(``shared/seeds/yoo-hierarchical-global-sharp-vertices.txt``).

:class:`SharpVertexHierarchical` follows the paper's steps in order, each a
public function of its own module:

1-4. convex edges, approximate convex patches, vertex marks (Table 1),
     priorities (Table 2): :mod:`citymesh_seg.segment.sharp_marks`;
5.   vertex graph and geodesic distances (eq. 1): :mod:`citymesh_seg.features`;
6-8. clustering, G(h), number of clusters, eq. 4: :mod:`citymesh_seg.segment.sharp_clusters`;
9.   faces take the majority label of their vertices (here).

All distances and curvatures are computed on the normalized mesh (unit max
radius), faces oriented consistently and outward first. Where the paper is
ambiguous and what is implemented, the options beyond the paper and the
benchmark figures behind the preset: ``docs/methods/sharp_vertex.md``.

The names of the step modules and of ``features`` used here are re-exported,
so ``from citymesh_seg.segment.sharp_vertices import vertex_marks`` keeps working.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from scipy.cluster.hierarchy import linkage as _linkage
from scipy.spatial.distance import cdist, squareform

from ..features import DIJKSTRA_CHUNK_ELEMENTS as _CHUNK_ELEMENTS  # noqa: F401  (benchmarks read it)
from ..features import adjacent_pairs as face_pairs
from ..features import edge_face_incidence as edge_table
from ..features import edge_graph, geodesic_distances, vertex_graph
from .base import Choice, Int, Real, Segmenter, register, report, reporter
from .sharp_clusters import (
    N_CLUSTERS_RULES,
    choose_n_clusters,
    curvature_unit,
    cut_tree,
    medoids,
    merge_curve,
    nearest_member_distances,
)
from .sharp_marks import Mark, approximate_convex_patches, convex_edges, sharp_priorities, vertex_marks

logger = logging.getLogger(__name__)

__all__ = [
    "Mark",
    "SharpVertexHierarchical",
    "split_along_creases",
    "convex_edges",
    "approximate_convex_patches",
    "vertex_marks",
    "sharp_priorities",
    "edge_table",
    "face_pairs",
    "vertex_graph",
    "geodesic_distances",
    "merge_curve",
    "choose_n_clusters",
    "cut_tree",
    "medoids",
    "curvature_unit",
    "nearest_member_distances",
]


#: presets: the paper's steps, and the building preset (creases as borders)
PRESETS = ("paper", "building")


def split_along_creases(mesh, labels) -> np.ndarray:
    """Cut segments along creases: (m,) int64 labels, one per (segment, planar region)
    pair present, numbered 0..n-1 by first face. ``labels`` (m,) int; the planar
    regions are ``planar``'s (its defaults, in the mesh's units)."""
    regions = mesh.planar_regions
    pairs = np.asarray(labels, np.int64) * (int(regions.max()) + 1) + regions
    _, first, inv = np.unique(pairs, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))  # renumber by first face
    return order[inv.ravel()].astype(np.int64)


# -------------------------------------------------------------- the segmenter
@register("sharp-vertex")
class SharpVertexHierarchical(Segmenter):
    """Hierarchical clustering of global sharp vertices (Yoo et al. 2009).

    Parameters
    ----------
    n_segments : int or None, number of clusters; None (the paper) chooses it from G(h)
    tolerance_angle : float, degrees, concave bend still counted as a convex edge (step 1);
        20 (the paper gives no value; 10 before: ``docs/methods/sharp_vertex.md``)
    normal_angle_weight : float >= 0, λ: every edge of the vertex graph (eq. 1) weighs its
        length times ``1 + λ·θ/π``, θ the angle between its vertices' normals: the paper's
        §3.2 metric "composed of the geodesic distance on the surface and the angle between
        the normal vectors of vertices", whose weight it does not give; 3 (the preset, since
        issue 15; 0 is eq. 1 as printed); 20 is best on the benchmark meshes with k given
        but breaks the automatic k: ``docs/methods/sharp_vertex.md``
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
    preset : "paper" (steps 1-9 as above) or "building": creases as borders. Step 9
        gives a face the majority label of its vertices, and on a building every sharp
        vertex is a corner shared by a roof and its walls, so a cluster spreads over
        both sides of an eave. The building preset then cuts every segment along the
        creases: a segment's faces in different planar regions (``planar``'s defaults)
        become different segments, so no segment crosses an eave, ridge or wall
        corner and K follows the data (the G(h) clusters times the planes they
        touch). With the per-segment vote the class of each segment is then its
        plane's (``docs/methods/sharp_vertex.md``, "The building preset").

    Fitted attributes
    -----------------
    ``labels_ (m,) int64``, ``n_segments_``, and for inspection:
    ``vertex_labels_ (n,) int64``, ``marks_ (n,) uint8`` (bits of :class:`Mark`),
    ``priority_ (n,) int8`` (0 = not sharp), ``acp_ (m,) int64`` (patch of each
    face), ``sharp_ (s,) int64`` (priority-1/2 vertices, the leaves of the
    clustering), ``linkage_ (s−1, 4)``, ``merge_curve_ (s+1,)`` (``G[h]``, NaN for
    h < 2), ``n_clusters_auto_`` (the k of the G rule, also when ``n_segments``
    is given), ``centroids_ (k,) int64`` vertex indices, ``curvature_unit_``
    (float, the unit eq. 4's curvature is divided by).

    Cost: two Dijkstra passes, from each priority-1/2 vertex and from each sharp
    vertex, O((s12 + s) · n log n); no dense array larger than (sharp vertices ×
    vertices) (``docs/methods/sharp_vertex.md``, "Cost").
    """

    parameters = {
        "n_segments": Int(1, none="automatic: the G(h) rule"),
        "tolerance_angle": Real(0, 180, high_open=True, unit="degrees"),
        "w1": Real(0),
        "w2": Real(0),
        "linkage": Choice("average", "single", "complete"),
        "curvature": Choice("mean", "curvedness"),
        "curvature_scale": Real(0, 1, low_open=True, none="raw curvature"),
        "assignment": Choice("nearest", "centroid", "path"),
        "n_clusters_rule": Choice(*N_CLUSTERS_RULES),
        "preset": Choice(*PRESETS),
        "normal_angle_weight": Real(0),
    }

    def __init__(
        self,
        *,
        n_segments=None,
        tolerance_angle=20.0,
        w1=0.4,
        w2=0.6,
        linkage="average",
        curvature="mean",
        curvature_scale=0.95,
        assignment="nearest",
        n_clusters_rule="jump",
        preset="paper",
        normal_angle_weight=3.0,
    ):
        self.n_segments = n_segments
        self.tolerance_angle = tolerance_angle
        self.w1 = w1
        self.w2 = w2
        self.linkage = linkage
        self.curvature = curvature
        self.curvature_scale = curvature_scale
        self.assignment = assignment
        self.n_clusters_rule = n_clusters_rule
        self.preset = preset
        self.normal_angle_weight = normal_angle_weight

    def _validate_params(self):
        super()._validate_params()
        if self.w1 + self.w2 <= 0:
            raise ValueError(f"w1={self.w1}, w2={self.w2}: the weights of eq. 4 must not both be 0")

    def _fit(self, mesh, progress):
        labels = self._fit_paper(mesh, progress)
        if self.preset == "building":
            labels = split_along_creases(mesh, labels)
            report(progress, 1.0, f"{labels.max() + 1} segments after cutting along the creases")
        return labels

    def _fit_paper(self, mesh, progress):
        from ..normalize import normalize
        from ..orient import flipped_faces

        norm, _ = normalize(mesh, with_orientation=True)  # the input's cached orientation
        v = norm.vertices
        f = flipped_faces(norm.faces, norm.face_flip)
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
        logger.info(
            "building %s: %d vertices, %d sharp (priority 1: %d, 2: %d, 3: %d)",
            mesh.id,
            n,
            len(p12) + len(p3),
            int((prio == 1).sum()),
            int((prio == 2).sum()),
            len(p3),
        )
        report(progress, 0.25, f"{len(p12)} sharp vertices of priority 1-2, {len(p3)} of priority 3")
        if len(p12) == 0:
            logger.warning(
                "building %s has no sharp vertex of priority 1 or 2 (every extreme point "
                "lies on an ACP boundary); it is left as one segment",
                mesh.id,
            )
            self.linkage_ = np.empty((0, 4))
            self.merge_curve_ = np.full(1, np.nan)
            self.n_clusters_auto_ = 1
            self.centroids_ = np.empty(0, np.int64)
            self.vertex_labels_ = np.zeros(n, np.int64)
            return np.zeros(m, np.int64)

        # 5. geodesic distances from the priority-1/2 vertices to all sharp vertices (priority 1-3)
        graph = self._graph(v, f, edges)
        sharp_all = np.r_[p12, p3]
        s = len(p12)
        far = v * (1.0 + self.normal_angle_weight)  # shells without a path: Euclidean, at the graph's largest factor
        D = geodesic_distances(graph, p12, sharp_all, far, reporter(progress), (0.25, 0.6))  # (s, s + s3)
        D12 = 0.5 * (D[:, :s] + D[:, :s].T)
        np.fill_diagonal(D12, 0.0)
        D3 = D[:, s:].T  # (s3, s)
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
                logger.warning(
                    "n_segments=%d exceeds the %d sharp vertices of priority 1-2 of building "
                    "%s; using %d clusters (lower n_segments or tolerance_angle)",
                    k,
                    s,
                    mesh.id,
                    s,
                )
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

    def _graph(self, v, f, edges):
        """The vertex graph of eq. 1: edge lengths; with ``normal_angle_weight`` λ > 0 each
        edge's length times ``1 + λ·θ/π``, θ the angle between its vertices' normals (the
        paper's §3.2 reading of a metric "composed of the geodesic distance on the surface
        and the angle between the normal vectors of vertices")."""
        if not self.normal_angle_weight:
            return vertex_graph(v, f, edges)
        from ..features import face_areas, face_normals

        vn = np.zeros_like(v)
        fn = face_normals(v, f) * face_areas(v, f)[:, None]
        for j in range(3):
            np.add.at(vn, f[:, j], fn)
        vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
        a, b = edges[:, 0], edges[:, 1]
        # atan2 of |n_a x n_b| and n_a . n_b: exact near 0, where arccos turns rounding into angle
        theta = np.arctan2(np.linalg.norm(np.cross(vn[a], vn[b]), axis=1), np.einsum("ij,ij->i", vn[a], vn[b]))
        theta = np.round(theta, 9)  # rounding noise of the normals is no angle: ties stay ties
        length = np.linalg.norm(v[b] - v[a], axis=1) * (1.0 + self.normal_angle_weight * theta / np.pi)
        # rounded to 1e-9 of the radius (the normalized unit): the same mesh moved or scaled
        # gets the same weights bit for bit, so that the clustering's ties break the same way
        return edge_graph(len(v), edges, np.round(length, 9))

    def _assign(self, v, f, edges, graph, sharp_all, sharp_lab, cent, progress):
        """Steps 8b-9: every non-sharp vertex joins a cluster by eq. 4, faces by majority.

        ``v`` (n, 3) normalized vertices, ``f`` (m, 3) outward faces, ``edges``
        (e, 2), ``graph`` (n, n) of ``features.vertex_graph``, ``sharp_all`` (s,) the
        sharp vertices with their labels ``sharp_lab`` (s,), ``cent`` (k,) the
        centroid vertices. Returns face labels (m,) int64.
        """
        from ..curvature import vertex_curvatures

        n, m = len(v), len(f)
        # 8b. every other vertex: eq. 4
        kmin, kmax, _, _ = vertex_curvatures(v, f)
        C = 0.5 * (kmin + kmax) if self.curvature == "mean" else np.sqrt(0.5 * (kmin**2 + kmax**2))
        self.curvature_unit_ = unit = curvature_unit(C, self.curvature_scale)
        C = C / unit
        w1, w2 = float(self.w1), float(self.w2)
        k = len(cent)
        if self.assignment == "nearest":
            far = v * (1.0 + self.normal_angle_weight)
            rep = reporter(progress)
            d = nearest_member_distances(graph, sharp_all, sharp_lab, k, C, w1, w2, far, rep, (0.75, 0.9))
        else:
            dC = np.abs(C[None, :] - C[cent][:, None])  # (k, n)
            if self.assignment == "centroid":
                d = w1 * geodesic_distances(graph, cent, None, None, reporter(progress), (0.75, 0.9))
                d += w2 * dC
            else:  # "path": eq. 4 summed along the path
                a, b = edges[:, 0], edges[:, 1]
                pg = edge_graph(n, edges, w1 * np.linalg.norm(v[b] - v[a], axis=1) + w2 * np.abs(C[b] - C[a]))
                d = geodesic_distances(pg, cent, None, None, reporter(progress), (0.75, 0.9))
            lost = ~np.isfinite(d).any(axis=0)  # shells without a centroid: Euclidean
            if lost.any():
                c = np.flatnonzero(lost)
                d[:, c] = w1 * (1.0 + self.normal_angle_weight) * cdist(v[cent], v[c]) + w2 * dC[:, c]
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
