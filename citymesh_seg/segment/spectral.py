"""Spectral segmentation from negative minimal curvature and dihedral angles (``--method spectral``).

Arhid, Zakani, Bouksim, Aboulfatah & Gadi, "An Efficient Hierarchical 3D Mesh
Segmentation Using Negative Curvature and Dihedral Angle" (§3), recursive
2-way spectral clustering with the Normalized Cheeger Cut. The paper's preset
(``preset="paper"``), step by step:

1. **Dual graph.** Faces are nodes; two faces are adjacent when they share an
   edge (``BuildingMesh.face_adjacency``: a non-manifold edge of k faces links
   all k(k−1)/2 pairs). Each connected component of the dual graph is its own
   segment before any cut.
2. **Principal curvatures per face** on the normalized mesh
   (:func:`citymesh_seg.normalize.normalize`: unit maximum radius, so that μ is
   scale-free) with the normal-cycle tensor of Cohen-Steiner & Morvan
   (:mod:`citymesh_seg.curvature`, one-ring of barycentric cells, vertex values
   averaged to faces) instead of the paper's Chen & Wang (2005) estimator.
   Convex curvature is positive. Faces are first wound consistently and
   outward (:func:`citymesh_seg.orient.orient`), which changes nothing on a
   mesh that already is.
3. **Concave candidates**: faces ``f`` with ``max(k_min(f), k_min(g) for g
   adjacent to f) <= μ``, μ = −5.
4. **Convex candidates**: faces whose mean dihedral angle with their
   neighbours (eq. 7: the unsigned angle between unit normals, degrees) lies
   in [θ_min, θ_max] = [9°, 50°] (eq. 8).
5. **Post-processing**: connected components (faces sharing a vertex) of
   each candidate set whose total face area is below ``min_boundary_area`` (a
   fraction of the mesh area) are dropped.
6. **Affinity** W (eq. 9), sparse: 0.1 between adjacent faces both concave,
   0.2 both convex, 1 for every other adjacent pair, 0 for non-adjacent faces.
7. **Cut**: the Fiedler vector of ``L v = λ D v`` (``L = D − W``, ``D`` the
   degrees) of the segment's induced subgraph; the faces sorted by it are
   swept and the segment is cut at the threshold of smallest Normalized
   Cheeger Cut (eq. 6) ``NCC = Cut(C1, C2) / min(vol C1, vol C2)``, ``vol`` the
   sum of the degrees.
8. **Recursion** until k segments: every segment keeps its best cut; each step
   splits the segment whose best cut has the lowest NCC. Without k
   (``n_segments=None``) a segment is final once its best cut no longer
   follows a boundary (below), and the recursion stops when every segment is
   final or at ``max_segments``.

Where the paper is ambiguous, and what is done here
---------------------------------------------------
- *Curvature estimator*: Chen & Wang (2005) is replaced by the normal-cycle
  tensor (allowed by the issue; shared with the sharp-vertex method). Vertex
  values are averaged to faces (mean of the three corners).
- *Scale of μ*: the paper does not say in which units curvature is; μ is
  applied to curvatures of the mesh normalized to a unit maximum radius
  (curvature × radius), the only scale-free reading.
- *"All n neighbours"* (step 3) and the neighbours of the mean dihedral angle
  (step 4) are the edge-adjacent faces of the dual graph (not the vertex
  one-ring). Faces of zero area (no normal) are left out of both means.
- *Eq. 9 has no case for a pair with one concave and one convex face (or one
  candidate and one plain face)*: such pairs get 1 ("otherwise", as the issue
  states). A pair that is both concave and convex gets 0.1 (eq. 9's first case).
- *Post-processing threshold*: the paper says small boundaries are removed by
  the area of their faces but gives no number: ``min_boundary_area = 0.002``
  of the mesh area, applied to the components of each candidate set
  separately. Components are vertex-connected: along a triangulated crease
  the faces that carry the dihedral angle alternate sides and share only
  vertices, so edge-connected components would cut every boundary into
  pairs of faces and drop them all.
- *Laplacian of a sub-segment*: the induced subgraph's own ``L`` and ``D``
  (degrees inside the segment), as in recursive 2-way spectral clustering.
- *Which segment to split next*: the paper only says "recursive … until the
  desired k clusters"; the issue's rule is used: the segment whose best cut has
  the lowest NCC (a cut across a weak boundary first, whatever the segment's
  size).
- *Disconnected sides*: a sweep cut can leave a side in several pieces (rare
  with an exact Fiedler vector); the paper does not say what then. Each side
  keeps its largest piece (by volume) and the other pieces move across, which
  keeps every segment connected and every step +1 segment.
- *Automatic k*: the paper always takes k. ``n_segments=None`` makes a
  segment final when its best cut crosses edges of mean affinity above
  ``max_cut_affinity = 0.5``, i.e. when less than about half of the cut runs
  along detected concave (0.1) or convex (0.2) boundaries; the others are
  split in NCC order until none is left or ``max_segments``. A fixed NCC
  threshold would not do: NCC of the same cut falls as 1/sqrt(faces) when the
  mesh is refined, the mean affinity along it does not.
- *k below the number of components*: components are never merged; the result
  then has more than k segments (a warning says so).

The building preset (``preset="building"``)
-------------------------------------------
CAD-like building models have few, large triangles and all their curvature
sits on sharp roof/wall edges: a curvature tensor over one-ring neighbourhoods
says more about the triangulation than the shape, and with face-based
candidate regions nearly every face of a box-like building touches a crease,
so eq. 9 makes W almost uniform. The building preset therefore classifies
*edges* (``affinity="edges"``) by their signed dihedral angle: a concave edge
(bending inward by at least θ_min) weighs 0.1, a convex edge with dihedral
angle in [θ_min, θ_max] weighs 0.2, every other edge 1; θ_min = 20°,
θ_max = 180°, no curvature, no post-processing. Everything else (steps 1, 7,
8) is the paper's. Any of its values can be overridden by the explicit
parameters.

Solvers
-------
``solver="lobpcg-amg"`` (default): LOBPCG (``scipy.sparse.linalg.lobpcg``) on
the equivalent standard problem of the normalized Laplacian
``N = D^-1/2 L D^-1/2`` (``v = D^-1/2 x``; the constant vector of ``L v = λ D v``
is ``D^1/2 1`` there and is deflated as a constraint, i.e. the Fiedler vector
is D-orthogonal to the constant), preconditioned by one V-cycle of a pyamg
smoothed-aggregation hierarchy of ``N + 1e-6 I`` built with the exact null
space ``D^1/2 1``. A child segment starts from its parent's Fiedler vector
restricted to it (``warm_start=True``, as the issue asks; on the benchmark
meshes it is no faster than a random start, within the noise: the parent's
vector is nearly monotone on a child and LOBPCG + AMG needs about ten
iterations from anywhere). ``solver="eigsh"``: ARPACK shift-invert
``eigsh(L, k=2, M=D, sigma=-1e-3, which="LM")`` (a sparse LU factorization),
the second eigenvector. Segments of at most ``DENSE_MAX`` faces are solved
densely (a 256 × 256 matrix at most); nothing larger is ever dense.
``fit`` limits BLAS to one thread while it runs (:func:`single_threaded_blas`,
through threadpoolctl when installed): the solver's dense work is on (n, 1)
blocks, where BLAS threads only spin and, on a busy machine, took the core
from the solver (10-15x slower measured on 2 shared cores).
"""
from __future__ import annotations

import contextlib
import heapq
import logging
import numbers
import warnings

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..curvature import face_curvatures
from ..mesh import BuildingMesh
from ..normalize import normalize
from ..orient import orient, oriented_normals
from .base import Segmenter, check_count, register, report

logger = logging.getLogger(__name__)

__all__ = ["SpectralNCC", "PRESETS", "concave_candidates", "convex_candidates",
           "drop_small_components", "affinity_matrix", "edge_affinity_matrix",
           "fiedler_vector", "ncc_sweep", "normalized_cheeger_cut", "single_threaded_blas",
           "DENSE_MAX"]

#: segments with at most this many faces are solved with a dense eigensolver
DENSE_MAX = 256

#: parameter values of each preset (``None`` parameters of SpectralNCC take these)
PRESETS = {
    "paper": dict(affinity="faces", mu=-5.0, theta_min=9.0, theta_max=50.0,
                  min_boundary_area=0.002, weights=(0.1, 0.2, 1.0)),
    "building": dict(affinity="edges", mu=None, theta_min=20.0, theta_max=180.0,
                     min_boundary_area=0.0, weights=(0.1, 0.2, 1.0)),
}

SOLVERS = ("lobpcg-amg", "eigsh")


# ------------------------------------------------------------ steps 3 - 6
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


def convex_candidates(normals: np.ndarray, pairs: np.ndarray, theta_min: float,
                      theta_max: float) -> np.ndarray:
    """Step 4 (eq. 8): faces whose mean dihedral angle lies in [theta_min, theta_max] degrees.

    normals : (m, 3) unit face normals (consistently oriented); Returns (m,) bool.
    """
    mean = mean_dihedral_degrees(normals, pairs)
    with np.errstate(invalid="ignore"):
        return (mean >= theta_min) & (mean <= theta_max)


def drop_small_components(mask: np.ndarray, faces: np.ndarray, areas: np.ndarray,
                          min_area: float) -> np.ndarray:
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


def _sym(pairs: np.ndarray, w: np.ndarray, m: int) -> sp.csr_matrix:
    a = sp.coo_matrix((w, (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    return (a + a.T).tocsr()


def affinity_matrix(pairs: np.ndarray, m: int, concave: np.ndarray, convex: np.ndarray,
                    weights=(0.1, 0.2, 1.0)) -> sp.csr_matrix:
    """Step 6 (eq. 9): sparse symmetric (m, m) W of the face-based affinity.

    ``weights = (both concave, both convex, otherwise)``; 0 off the dual graph.
    """
    w_cc, w_cv, w_1 = weights
    a, b = pairs[:, 0], pairs[:, 1]
    w = np.full(len(pairs), float(w_1))
    w[convex[a] & convex[b]] = w_cv
    w[concave[a] & concave[b]] = w_cc                 # eq. 9's first case wins
    return _sym(pairs, w, m)


def signed_pair_dihedral(vertices, faces, normals, pairs, shared_edges) -> np.ndarray:
    """(p,) signed angle between the normals of each adjacent pair, degrees; convex > 0.

    The sign: convex when face 2's far vertex lies below face 1's plane.
    """
    f2 = faces[pairs[:, 1]]
    far = f2.sum(axis=1) - shared_edges.sum(axis=1)   # the vertex of face 2 off the edge
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", normals[pairs[:, 0]], normals[pairs[:, 1]]), -1, 1)))
    below = np.einsum("ij,ij->i", vertices[far] - vertices[shared_edges[:, 0]], normals[pairs[:, 0]])
    return np.where(below > 0, -ang, ang)


def edge_affinity_matrix(signed_deg: np.ndarray, pairs: np.ndarray, m: int, theta_min: float,
                         theta_max: float, weights=(0.1, 0.2, 1.0)) -> sp.csr_matrix:
    """Building preset: W from each adjacent pair's own signed dihedral angle (degrees).

    concave (<= −theta_min): weights[0]; convex in [theta_min, theta_max]: weights[1];
    otherwise weights[2].
    """
    w = np.full(len(pairs), float(weights[2]))
    w[(signed_deg >= theta_min) & (signed_deg <= theta_max)] = weights[1]
    w[signed_deg <= -theta_min] = weights[0]
    return _sym(pairs, w, m)


# ------------------------------------------------------------------ step 7
def _degrees(W: sp.csr_matrix) -> np.ndarray:
    return np.asarray(W.sum(axis=1)).ravel()


def normalized_cheeger_cut(W: sp.csr_matrix, side: np.ndarray) -> float:
    """NCC (eq. 6) of the cut ``side`` / ``~side`` of the graph W: Cut / min(vol, vol)."""
    side = np.asarray(side, bool)
    d = _degrees(W)
    c = W.tocoo()
    cut = float(c.data[side[c.row] & ~side[c.col]].sum())
    vol = min(float(d[side].sum()), float(d[~side].sum()))
    return cut / vol if vol > 0 else np.inf


def mean_cut_affinity(W: sp.csr_matrix, side: np.ndarray) -> float:
    """Mean weight of the edges a cut crosses: 0.1-0.2 along detected boundaries, 1 across none."""
    c = W.tocoo()
    x = side[c.row] & ~side[c.col]
    return float(c.data[x].mean()) if x.any() else np.nan


def ncc_sweep(W: sp.csr_matrix, v: np.ndarray):
    """Sweep the faces sorted by ``v``: the threshold of smallest NCC.

    For every split of the sorted order into its first t and last n − t nodes
    (t = 1..n−1) the cut weight comes from one difference array over the edges
    (an edge between sorted positions a < b is cut for a < t <= b) and the
    volumes from cumulative degree sums: O(n log n + nnz), vectorized.

    Returns
    -------
    ncc : float, the smallest NCC (inf for fewer than 2 nodes)
    side : (n,) bool, the first t nodes of the sorted order at that minimum
    """
    n = W.shape[0]
    if n < 2:
        return np.inf, np.zeros(n, bool)
    order = np.argsort(v, kind="stable")
    pos = np.empty(n, np.int64)
    pos[order] = np.arange(n)
    c = sp.triu(W, k=1).tocoo()
    a = np.minimum(pos[c.row], pos[c.col])
    b = np.maximum(pos[c.row], pos[c.col])
    diff = np.bincount(a + 1, c.data, n + 1) - np.bincount(b + 1, c.data, n + 1)
    cut = np.cumsum(diff)[1:n]                         # cut[t-1]: first t nodes vs the rest
    d = _degrees(W)
    vol = np.cumsum(d[order])[:-1]
    small = np.minimum(vol, d.sum() - vol)
    with np.errstate(divide="ignore", invalid="ignore"):
        ncc = np.where(small > 0, cut / small, np.inf)
    t = int(np.argmin(ncc))
    side = np.zeros(n, bool)
    side[order[:t + 1]] = True
    return float(ncc[t]), side


def _random_start(n: int, rng: np.random.Generator) -> np.ndarray:
    return rng.standard_normal(n)


def fiedler_vector(W: sp.csr_matrix, *, x0=None, solver: str = "lobpcg-amg", rng=None,
                   tol: float = 1e-5, maxiter: int = 400):
    """Fiedler vector of ``L v = λ D v`` (``L = D − W``) of a connected graph.

    Parameters
    ----------
    W : (n, n) sparse symmetric affinity, n >= 2, connected, positive weights
    x0 : (n,) initial guess (e.g. the parent segment's vector restricted), or None
    solver : "lobpcg-amg" or "eigsh" (see the module docstring)
    rng : numpy Generator / seed for the random start
    tol, maxiter : LOBPCG residual tolerance and iteration limit

    Returns
    -------
    v : (n,) float64, D-orthogonal to the constant, unit D-norm
    lam : float, its eigenvalue λ₂ in [0, 2]
    """
    n = W.shape[0]
    if n < 2:
        raise ValueError(f"a Fiedler vector needs at least 2 nodes, got {n}")
    d = _degrees(W)
    if not (d > 0).all():
        raise ValueError("the graph has isolated nodes; split it into connected components first")
    rng = np.random.default_rng(rng)
    sq = np.sqrt(d)
    if n <= DENSE_MAX:
        from scipy.linalg import eigh
        N = np.eye(n) - (W.toarray() / sq[:, None]) / sq[None, :]
        lam, x = eigh(N, subset_by_index=[1, 1])
        v = x[:, 0] / sq
        return v / np.sqrt(v @ (d * v)), float(lam[0])
    if solver == "eigsh":
        from scipy.sparse.linalg import eigsh
        L = (sp.diags(d) - W).tocsc()
        v0 = None if x0 is None else np.asarray(x0, np.float64)
        lam, V = eigsh(L, k=2, M=sp.diags(d).tocsc(), sigma=-1e-3, which="LM", v0=v0)
        i = int(np.argsort(lam)[1])
        v = V[:, i]
        v = v - (v @ d) / d.sum()
        return v / np.sqrt(v @ (d * v)), float(lam[i])
    if solver != "lobpcg-amg":
        raise ValueError(f"solver={solver!r} is not one of {', '.join(map(repr, SOLVERS))}")
    import pyamg
    from scipy.sparse.linalg import lobpcg
    inv = 1.0 / sq
    Dm = sp.diags(inv)
    N = (sp.identity(n, format="csr") - Dm @ W @ Dm).tocsr()
    ml = pyamg.smoothed_aggregation_solver((N + 1e-6 * sp.identity(n, format="csr")).tocsr(),
                                           B=sq[:, None], symmetry="symmetric",
                                           improve_candidates=None, max_coarse=500)
    M = ml.aspreconditioner(cycle="V")
    if x0 is None:
        x = _random_start(n, rng)
    else:
        x = np.asarray(x0, np.float64) * sq            # v -> x = D^1/2 v
        x = x - (x @ sq) / (sq @ sq) * sq
        if not np.linalg.norm(x) > 1e-12 * np.linalg.norm(sq):
            x = _random_start(n, rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")               # "not reaching the requested tolerance"
        lam, X = lobpcg(N, x[:, None], M=M, Y=sq[:, None], tol=tol, maxiter=maxiter, largest=False)
    v = X[:, 0] * inv
    v = v - (v @ d) / d.sum()
    return v / np.sqrt(v @ (d * v)), float(lam[0])


def single_threaded_blas():
    """Context limiting BLAS to one thread (threadpoolctl), a no-op without threadpoolctl.

    LOBPCG works on tall-skinny (n, 1..3) blocks, where BLAS threads gain
    nothing; on a busy machine their spinning steals the core from the
    solver (measured 10-15x slower on 2 shared cores). Batch runs use one
    process per building, where one thread each is right anyway.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                                # optional: the solve is correct without it
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def _connected_sides(W: sp.csr_matrix, side: np.ndarray) -> np.ndarray:
    """Make both sides of a cut connected: each keeps its largest-volume piece,
    the other pieces move to the other side (two passes suffice, see the module doc)."""
    d = _degrees(W)
    side = side.copy()
    for s in (True, False):
        idx = np.flatnonzero(side == s)
        ncomp, comp = connected_components(W[idx][:, idx], directed=False)
        if ncomp > 1:
            vol = np.bincount(comp, d[idx], ncomp)
            side[idx[comp != int(np.argmax(vol))]] = not s
    return side


# --------------------------------------------------------------- segmenter
class _Segment:
    __slots__ = ("faces", "v", "ncc", "side", "lam", "cut_affinity")

    def __init__(self, faces, v=None):
        self.faces = faces
        self.v = v
        self.ncc = np.inf
        self.side = None
        self.lam = np.nan
        self.cut_affinity = np.nan


@register("spectral")
class SpectralNCC(Segmenter):
    """Recursive 2-way spectral segmentation with the Normalized Cheeger Cut (Arhid et al. §3).

    Parameters (``None`` = the preset's value; the paper preset's values shown)
    ---------------------------------------------------------------------------
    n_segments : int | None, None   k; None = automatic (max_cut_affinity, max_segments)
    preset : "paper" | "building"   the paper's steps, or edge-based affinity for CAD buildings
    mu : float, −5                  concave threshold on k_min of the normalized mesh (step 3)
    theta_min, theta_max : float, 9, 50   convex range of the mean dihedral angle, degrees (step 4)
    min_boundary_area : float, 0.002      candidate components below this fraction of the
                                    mesh area are dropped (step 5)
    max_cut_affinity : float, 0.5   automatic k: a segment whose best cut crosses edges of mean
                                    affinity above this is final (the cut follows no boundary)
    max_segments : int, 20          automatic k: at most this many segments
    solver : "lobpcg-amg" | "eigsh" Fiedler vector solver (module docstring)
    tol : float, 1e-5               LOBPCG residual tolerance
    warm_start : bool, True         start a child's solve from its parent's Fiedler vector
                                    (False: a random vector; benchmarks/spectral_speed.py
                                    compares both)
    curvature_rings : int, 1        neighbourhood of the curvature tensor (curvature.py)
    random_state : None | int | Generator   seeds LOBPCG's random start vectors

    Attributes after ``fit``
    ------------------------
    labels_ : (m,) int64
    concave_, convex_ : (m,) bool candidate faces after post-processing (paper preset;
                                  building preset: faces on a concave / convex edge)
    affinity_ : (m, m) sparse CSR W
    cut_ncc_ : list[float] NCC of each cut made, in order
    cut_affinity_ : list[float] mean affinity of the edges each cut crossed
    n_components_ : int connected components of the dual graph
    params_ : dict the resolved parameter values used
    """

    def __init__(self, *, n_segments=None, preset="paper", mu=None, theta_min=None, theta_max=None,
                 min_boundary_area=None, max_cut_affinity=0.5, max_segments=20, solver="lobpcg-amg",
                 tol=1e-5, warm_start=True, curvature_rings=1, random_state=None):
        self.n_segments = n_segments
        self.preset = preset
        self.mu = mu
        self.theta_min = theta_min
        self.theta_max = theta_max
        self.min_boundary_area = min_boundary_area
        self.max_cut_affinity = max_cut_affinity
        self.max_segments = max_segments
        self.solver = solver
        self.tol = tol
        self.warm_start = warm_start
        self.curvature_rings = curvature_rings
        self.random_state = random_state

    # --------------------------------------------------------- parameters
    def resolved_params(self) -> dict:
        """The preset's values with the explicit (non-None) parameters on top."""
        if self.preset not in PRESETS:
            raise ValueError(f"preset={self.preset!r} is not one of {', '.join(map(repr, PRESETS))}")
        p = dict(PRESETS[self.preset])
        for name in ("mu", "theta_min", "theta_max", "min_boundary_area"):
            if getattr(self, name) is not None:
                p[name] = getattr(self, name)
        return p

    def _validate_params(self):
        p = self.resolved_params()
        check_count("n_segments", self.n_segments, automatic=True)
        for name in ("theta_min", "theta_max"):
            v = p[name]
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not 0 <= v <= 180:
                raise ValueError(f"{name} must be an angle in degrees within [0, 180], got {v!r}")
        if p["theta_min"] > p["theta_max"]:
            raise ValueError(f"theta_min={p['theta_min']} exceeds theta_max={p['theta_max']}")
        if p["affinity"] == "faces" and (isinstance(p["mu"], bool) or not isinstance(p["mu"], numbers.Real)
                                         or not np.isfinite(p["mu"])):
            raise ValueError(f"mu must be a finite number (the paper uses -5), got {p['mu']!r}")
        mba = p["min_boundary_area"]
        if isinstance(mba, bool) or not isinstance(mba, numbers.Real) or not 0 <= mba < 1:
            raise ValueError(f"min_boundary_area is a fraction of the mesh area in [0, 1), got {mba!r}")
        for name in ("max_cut_affinity", "tol"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not v > 0:
                raise ValueError(f"{name} must be a number > 0, got {v!r}")
        check_count("max_segments", self.max_segments)
        if self.solver not in SOLVERS:
            raise ValueError(f"solver={self.solver!r} is not one of {', '.join(map(repr, SOLVERS))}")
        if not isinstance(self.warm_start, (bool, np.bool_)):
            raise ValueError(f"warm_start must be True or False, got {self.warm_start!r}")
        r = self.curvature_rings
        if isinstance(r, bool) or not isinstance(r, numbers.Integral) or r < 0:
            raise ValueError(f"curvature_rings must be an integer >= 0, got {r!r}")
        rs = self.random_state
        if not (rs is None or isinstance(rs, np.random.Generator)
                or (isinstance(rs, numbers.Integral) and not isinstance(rs, bool) and rs >= 0)):
            raise ValueError(f"random_state must be None, an int >= 0 or a numpy Generator, got {rs!r}")

    # ------------------------------------------------------------ graph
    def affinity(self, mesh: BuildingMesh) -> sp.csr_matrix:
        """Steps 1–6: the sparse (m, m) affinity W of ``mesh`` (sets concave_, convex_)."""
        p = self.resolved_params()
        m = mesh.n_faces
        pairs = mesh.face_adjacency
        normed, _ = normalize(mesh)
        flip = orient(normed.vertices, normed.faces, normed.face_areas)
        faces = normed.faces.copy()
        faces[flip] = faces[flip][:, [0, 2, 1]]
        normals = oriented_normals(normed.vertices, normed.faces, flip)
        if p["affinity"] == "edges":
            sd = signed_pair_dihedral(normed.vertices, faces, normals, pairs, mesh.face_adjacency_edges)
            th0, th1 = p["theta_min"], p["theta_max"]
            cc = sd <= -th0
            cv = (sd >= th0) & (sd <= th1)
            self.concave_ = np.zeros(m, bool)
            self.convex_ = np.zeros(m, bool)
            self.concave_[pairs[cc].ravel()] = True
            self.convex_[pairs[cv].ravel()] = True
            return edge_affinity_matrix(sd, pairs, m, th0, th1, p["weights"])
        kmin, _ = face_curvatures(normed.vertices, faces, rings=self.curvature_rings)
        concave = concave_candidates(kmin, pairs, p["mu"])
        convex = convex_candidates(normals, pairs, p["theta_min"], p["theta_max"])
        min_area = p["min_boundary_area"] * float(normed.face_areas.sum())
        concave = drop_small_components(concave, faces, normed.face_areas, min_area)
        convex = drop_small_components(convex, faces, normed.face_areas, min_area)
        self.concave_, self.convex_ = concave, convex
        logger.debug("spectral building %s: %d concave, %d convex candidate faces of %d",
                     mesh.id, concave.sum(), convex.sum(), m)
        return affinity_matrix(pairs, m, concave, convex, p["weights"])

    # -------------------------------------------------------------- fit
    def _best_cut(self, W, seg: _Segment, rng):
        idx = seg.faces
        if len(idx) < 2:
            seg.ncc = np.inf
            return
        Ws = W[idx][:, idx].tocsr()
        x0 = seg.v if self.warm_start else None
        v, lam = fiedler_vector(Ws, x0=x0, solver=self.solver, rng=rng, tol=self.tol)
        ncc, side = ncc_sweep(Ws, v)
        side = _connected_sides(Ws, side)
        if side.all() or not side.any():
            seg.ncc = np.inf
            return
        seg.v, seg.lam, seg.side = v, lam, side
        seg.ncc = normalized_cheeger_cut(Ws, side)
        seg.cut_affinity = mean_cut_affinity(Ws, side)

    def _fit(self, mesh: BuildingMesh, progress):
        with single_threaded_blas():
            return self._fit_single_threaded(mesh, progress)

    def _fit_single_threaded(self, mesh: BuildingMesh, progress):
        m = mesh.n_faces
        k = self.n_segments
        if k is not None and k > m:
            raise ValueError(f"n_segments={k} exceeds the {m} faces of building {mesh.id}")
        rng = np.random.default_rng(self.random_state)
        self.params_ = self.resolved_params()
        report(progress, 0.0, "spectral: affinity (curvature, dihedral angles)")
        W = self.affinity(mesh)
        self.affinity_ = W
        ncomp, comp = connected_components(W, directed=False)
        self.n_components_ = int(ncomp)
        order = np.argsort(comp, kind="stable")
        bounds = np.r_[0, np.cumsum(np.bincount(comp, minlength=ncomp))]
        segments = [_Segment(order[bounds[i]:bounds[i + 1]]) for i in range(ncomp)]
        target = k if k is not None else self.max_segments
        if k is not None and ncomp > k:
            msg = (f"building {mesh.id} has {ncomp} disconnected parts, more than n_segments={k}: "
                   f"each part stays its own segment (merge the parts or raise n_segments)")
            logger.warning(msg)
        self.cut_ncc_ = []
        self.cut_affinity_ = []
        heap = []
        report(progress, 0.05, f"spectral: {ncomp} connected parts")
        if len(segments) < target:
            for i, seg in enumerate(segments):
                self._best_cut(W, seg, rng)
                heapq.heappush(heap, (seg.ncc, i))
                report(progress, 0.05 + 0.1 * (i + 1) / ncomp, f"spectral: part {i + 1}/{ncomp} solved")
        while len(segments) < target and heap:
            ncc, i = heapq.heappop(heap)
            if not np.isfinite(ncc):
                break
            seg = segments[i]
            if k is None and not seg.cut_affinity <= self.max_cut_affinity:
                continue                               # automatic k: no boundary left in it
            a = _Segment(seg.faces[seg.side], seg.v[seg.side])
            b = _Segment(seg.faces[~seg.side], seg.v[~seg.side])
            self.cut_ncc_.append(float(ncc))
            self.cut_affinity_.append(seg.cut_affinity)
            segments[i] = a
            segments.append(b)
            report(progress, 0.15 + 0.85 * len(segments) / target,
                   f"spectral: cut {len(self.cut_ncc_)} (NCC {ncc:.4g}), {len(segments)} segments")
            if len(segments) >= target:
                break
            for j, s in ((i, a), (len(segments) - 1, b)):
                self._best_cut(W, s, rng)
                heapq.heappush(heap, (s.ncc, j))
        if k is not None and len(segments) < k:
            logger.warning("building %s: only %d segments could be made of the %d asked",
                           mesh.id, len(segments), k)
        labels = np.empty(m, np.int64)
        for i, seg in enumerate(segments):
            labels[seg.faces] = i
        return labels
