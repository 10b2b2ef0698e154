"""K-means++ segmentation of building meshes (kmeanspp-building-models-3dgeoinfo2016).

The paper (§3.2) clusters the *triangle centroids of the normalized model*
(§3.2.1: translation by the area-weighted centroid, scaling by 1 / max radius,
see :func:`citymesh_seg.normalize.normalize`) into K = 5 clusters, "because,
generally speaking, each building model has one roof and four walls", with
K-means++ seeding (Steps 1–4) followed by Lloyd iterations (Steps 5–7).

Seeding: D, not D²
------------------
The paper cites Arthur & Vassilvitskii (2007), whose k-means++ draws the next
centre with probability proportional to D(x)², but its own steps say D:

    "Step2. For each point g_i, compute the distance D(g_i, z_j) from g_i to
    nearest centroid z_j. And then add these distance up to Sum(D(g_i, z_j)).
    We use Euclidean distance to get D(g_i, z_j) [...] D(X,Y) = sqrt(Σ (x_i − y_i)²)"

    "Step3. Take a value V from Sum(D(g_i, z_j)) in a random manner, then
    iteratively V = V − D(g_i, z_j) until V ≤ 0. At this moment, g_i is the
    next centroid z."

Algorithm 1 (lines 11–17) repeats it: the sum is of the Euclidean distances
(Eq. 6, with the square root) and V is decreased by D, not D². A value V drawn
uniformly from [0, ΣD] and walked down by D picks g_i with probability
D(g_i) / ΣD. The preset ``seeding="paper"`` therefore samples proportionally to
D, as written; ``seeding="d2"`` is Arthur & Vassilvitskii's D² (the cited
method, and what scikit-learn does, without its greedy local trials), kept as
a named option for comparison. Where the paper is silent or loose we chose:

* "Take a value V from Sum(...) in a random manner": V uniform on (0, ΣD]
  (``(1 − u)·ΣD`` with ``u = rng.random()`` in [0, 1)), so a point with D = 0
  (an already chosen centre or a duplicate of one) is never chosen again.
* Algorithm 1's loop has no ``break`` after ``V ≤ 0`` (read literally every
  later point would overwrite the choice); Step 3 says to stop "at this
  moment", which is what is implemented: the first i whose running sum of D
  reaches V (a ``searchsorted`` on the cumulative sum).
* Step 1 "Randomly select a point": uniform over the faces.
* If fewer than K distinct centroids exist, ΣD becomes 0: seeding stops and
  the result has fewer clusters (a warning is logged).

Iterations
----------
Step 5 assigns each centroid to the nearest mean (Eq. 7, ties to the lowest
cluster index), Step 6 recomputes every mean (Eq. 8, plain unweighted means),
Step 7 repeats "until convergence", which Algorithm 1 states as
``while clusterChanged``: the loop stops when an assignment step changes no
label. On return the labels are the nearest-centre assignment for
``cluster_centers_`` and those are the means of their members (a fixed point),
unless ``max_iter`` stopped the loop (a :class:`ConvergenceWarning`).

Empty clusters (not in the paper): a cluster left without members in Step 6
is re-seeded at the point farthest from its current centre (that point leaves
its old cluster), as scikit-learn does; several empty clusters take the
farthest points in order. If every point already sits on a centre nothing can
be re-seeded and the cluster stays empty; empty clusters are dropped from the
result, so labels are always contiguous 0..n-1.

Options beyond the paper (all off in the preset)
------------------------------------------------
* ``area_weighted=True``: weights = face areas; the first centre is drawn with
  probability ∝ area, the next ∝ area·D (or area·D²), means are area-weighted
  and the inertia is Σ area·‖x − c‖². Zero-area faces then never seed and do
  not move the means.
* ``features="centroid+normal"``: the features are ``[g, normal_weight · n]``
  (m, 6): normalized centroid and unit face normal.
* ``tol > 0``: also stop when the total squared centre shift of one update is
  at most ``tol · mean(var(X, axis=0))`` (scikit-learn's criterion; its default
  is 1e-4). The preset ``tol=0`` runs until no assignment changes.

Implementation
--------------
Vectorized numpy, no loop over faces and never an (m, m) array: the nearest
centre is found in chunks of faces that stay in cache, with one BLAS product
``[−2C, ‖C‖² + s] @ [Xᵀ; 1]`` per chunk, i.e. ‖x − c‖² − ‖x‖² + s with a shift
s ≥ max ‖x‖² that makes every value positive. For positive float64 numbers the
order of their bit patterns as int64 is their numeric order, so the cluster
index is written into the lowest ⌈log2 K⌉ mantissa bits and one integer
``min`` over the K rows gives distance and index together (ties → lowest
index). This resolves distances to about 2^(⌈log2 K⌉−52)·s, ~1e-15 for
normalized features, the same order as the rounding of the ‖x‖² − 2x·c + ‖c‖²
expansion itself. Means are updated from the faces whose label changed
(``np.bincount`` on that subset) and recomputed exactly with a full bincount
before convergence is accepted. Input is computed in float64.
"""
from __future__ import annotations

import logging
import numbers
import warnings
from typing import NamedTuple

import numpy as np

from ..mesh import BuildingMesh
from ..normalize import normalize
from .base import Progress, Segmenter, check_count, register, report

logger = logging.getLogger(__name__)

__all__ = ["KMeansPP", "kmeans_pp", "seed_centers", "assign_labels", "update_centers",
           "KMeansResult", "ConvergenceWarning", "SEEDINGS", "FEATURES"]

#: seeding rules: "paper" = P ∝ D (Steps 2–3 as written), "d2" = P ∝ D² (Arthur & Vassilvitskii)
SEEDINGS = ("paper", "d2")
#: feature sets of :class:`KMeansPP`
FEATURES = ("centroid", "centroid+normal")

# faces per chunk of the assignment: chunk · K · (d + 1) <= this budget keeps the
# (K, chunk) block in L2 cache and each BLAS call below OpenBLAS's threading
# threshold (2^18 multiply-adds), so no BLAS thread pool spins beside other work
_CHUNK_BUDGET = 1 << 18
# up to this many clusters the index is packed into the distance's low bits
_MAX_PACKED_BITS = 16


class ConvergenceWarning(UserWarning):
    """K-means stopped at ``max_iter`` before the assignments stopped changing."""


class KMeansResult(NamedTuple):
    """Result of :func:`kmeans_pp`.

    labels : (n,) int64          cluster of each row, contiguous 0..k'-1
    centers : (k', d) float64    cluster means (weighted when weights are given)
    inertia : float              Σ w_i ‖x_i − c_{labels_i}‖² (w = 1 without weights)
    n_iter : int                 number of update steps (Step 6) performed
    converged : bool             False when max_iter stopped the loop
    """

    labels: np.ndarray
    centers: np.ndarray
    inertia: float
    n_iter: int
    converged: bool


# ---------------------------------------------------------------- checks
def _as_features(X) -> np.ndarray:
    X = np.asarray(X)
    if X.ndim != 2:
        raise ValueError(f"features must be a 2-d (n, d) array, got shape {X.shape}")
    if X.shape[0] == 0 or X.shape[1] == 0:
        raise ValueError(f"features of shape {X.shape} are empty; k-means needs at least one row and column")
    X = np.ascontiguousarray(X, dtype=np.float64)
    if not np.isfinite(X).all():
        raise ValueError("features contain NaN or infinite values")
    return X


def _as_weights(weights, n: int) -> np.ndarray | None:
    if weights is None:
        return None
    w = np.ascontiguousarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (n,):
        raise ValueError(f"weights has {w.size} entries for {n} rows")
    if not np.isfinite(w).all() or (w < 0).any():
        raise ValueError("weights must be finite and >= 0")
    if not w.sum() > 0:
        raise ValueError("weights sum to 0; at least one row needs a positive weight")
    return w


def _check_k(k, n: int) -> int:
    check_count("k", k)
    if k > n:
        raise ValueError(f"k={k} exceeds the {n} rows to cluster")
    return int(k)


def _check_seeding(seeding) -> str:
    if seeding not in SEEDINGS:
        raise ValueError(f"seeding={seeding!r} is not one of {', '.join(map(repr, SEEDINGS))}")
    return seeding


# --------------------------------------------------------------- seeding
def _sq_dist_to(XT: np.ndarray, c: np.ndarray, out: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """‖x − c‖² for every column x of XT (d, n), written to ``out`` (n,)."""
    np.subtract(XT[0], c[0], out=out)
    np.multiply(out, out, out=out)
    for j in range(1, len(c)):
        np.subtract(XT[j], c[j], out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        out += tmp
    return out


def _draw(cum: np.ndarray, rng: np.random.Generator) -> int:
    """Index i with probability (cum[i] − cum[i−1]) / cum[−1] (Step 3's walk V −= D until V ≤ 0)."""
    v = (1.0 - rng.random()) * cum[-1]              # V in (0, ΣD]
    return min(int(np.searchsorted(cum, v, side="left")), len(cum) - 1)


def seed_centers(X, k: int, *, seeding: str = "paper", weights=None, rng=None) -> np.ndarray:
    """K-means++ seeding, Steps 1–4: indices of the initial centres, (k',) int64.

    Parameters
    ----------
    X : (n, d) array of features
    k : number of centres wanted (1 <= k <= n)
    seeding : "paper" (next centre ∝ D, the distance to the nearest chosen
        centre) or "d2" (∝ D²)
    weights : (n,) >= 0 or None; when given the first centre is drawn ∝ w and
        the next ∝ w·D (or w·D²)
    rng : None, int seed or numpy Generator

    Returns fewer than k indices (k' < k) only when every remaining point lies
    on a chosen centre (fewer than k distinct points with positive weight).
    """
    X = _as_features(X)
    n = len(X)
    k = _check_k(k, n)
    seeding = _check_seeding(seeding)
    w = _as_weights(weights, n)
    rng = np.random.default_rng(rng)
    XT = np.ascontiguousarray(X.T)

    # Step 1: a random point (uniform, or ∝ area when weighted)
    first = int(rng.integers(n)) if w is None else _draw(np.cumsum(w), rng)
    chosen = [first]
    d2 = np.empty(n)
    tmp = np.empty(n)
    p = np.empty(n)
    _sq_dist_to(XT, X[first], d2, tmp)
    for _ in range(1, k):
        # Step 2: D (or D²) to the nearest chosen centre, and its sum
        if seeding == "paper":
            np.sqrt(d2, out=p)
        else:
            p[:] = d2
        if w is not None:
            p *= w
        cum = np.cumsum(p, out=p)
        if not cum[-1] > 0:
            logger.warning("k-means++ seeding: only %d distinct points (with positive weight); "
                           "%d centres instead of %d", len(chosen), len(chosen), k)
            break
        # Step 3: V uniform in (0, ΣD], walk down by D until V <= 0
        i = _draw(cum, rng)
        chosen.append(i)
        # Step 4: update the nearest-centre distances and repeat
        np.minimum(d2, _sq_dist_to(XT, X[i], tmp, p), out=d2)
    return np.asarray(chosen, dtype=np.int64)


# ------------------------------------------------------------ assignment
class _Workspace:
    """Transposed, augmented copy of X and buffers for repeated nearest-centre searches."""

    def __init__(self, X: np.ndarray, weights: np.ndarray | None):
        n, d = X.shape
        self.X, self.n, self.d, self.w = X, n, d, weights
        self.XA = np.empty((d + 1, n))                 # [Xᵀ; 1], rows contiguous
        self.XA[:d] = X.T
        self.XA[d] = 1.0
        self.max_sq = float(np.einsum("ij,ij->i", X, X).max())
        # weighted coordinates for the weighted sums, (d, n)
        self.XW = self.XA[:d] if weights is None else self.XA[:d] * weights
        self._bufs: dict[int, tuple] = {}

    def _buffers(self, k: int):
        b = self._bufs.get(k)
        if b is None:
            chunk = max(1024, min(self.n, _CHUNK_BUDGET // (k * (self.d + 1))))
            b = (chunk, np.empty(k * chunk), np.empty(chunk, np.int64), np.empty(chunk, bool))
            self._bufs = {k: b}
        return b

    def assign(self, centers: np.ndarray, out: np.ndarray, prev: np.ndarray | None = None):
        """Step 5: nearest centre of every row, into ``out`` (n,) int64.

        With ``prev`` also returns the (sorted) indices of rows whose label
        differs from ``prev``; otherwise None.
        """
        k, d = centers.shape
        n = self.n
        if k == 1:
            out[:] = 0
            return None if prev is None else np.flatnonzero(prev != 0)
        cc = np.einsum("ij,ij->i", centers, centers)
        margin = 1e-8 * (self.max_sq + float(cc.max())) or 1.0
        shift = self.max_sq + margin                    # D + shift − ‖x‖² > 0
        CA = np.empty((k, d + 1))
        CA[:, :d] = -2.0 * centers
        CA[:, d] = cc + shift
        bits = (k - 1).bit_length()
        packed = bits <= _MAX_PACKED_BITS
        if packed:
            lowmask = np.int64((1 << bits) - 1)
            himask = ~lowmask
            idx_col = np.arange(k, dtype=np.int64)[:, None]
        chunk, buf, pbuf, nebuf = self._buffers(k)
        changed = [] if prev is not None else None
        for s in range(0, n, chunk):
            e = min(s + chunk, n)
            wdt = e - s
            D = buf[: k * wdt].reshape(k, wdt)
            np.matmul(CA, self.XA[:, s:e], out=D)
            o = out[s:e]
            if packed:
                Dv = D.view(np.int64)
                np.bitwise_and(Dv, himask, out=Dv)
                np.bitwise_or(Dv, idx_col, out=Dv)
                pk = np.minimum.reduce(Dv, axis=0, out=pbuf[:wdt])
                np.bitwise_and(pk, lowmask, out=o)
            else:
                o[:] = D.argmin(axis=0)
            if prev is not None:
                ne = np.not_equal(o, prev[s:e], out=nebuf[:wdt])
                if ne.any():
                    changed.append(np.flatnonzero(ne) + s)
        if prev is None:
            return None
        return np.concatenate(changed) if changed else np.empty(0, np.int64)

    def sums(self, labels: np.ndarray, k: int):
        """Full Step 6 sums: (k, d) Σ w·x and (k,) Σ w per cluster."""
        S = np.empty((k, self.d))
        for j in range(self.d):                          # loop over coordinates, not faces
            S[:, j] = np.bincount(labels, weights=self.XW[j], minlength=k)
        W = np.bincount(labels, weights=self.w, minlength=k).astype(np.float64)
        return S, W

    def delta(self, idx, old, new, S, W):
        """Move rows ``idx`` from clusters ``old`` to ``new`` in the sums (in place)."""
        k = len(W)
        for j in range(self.d):
            x = self.XW[j, idx]
            S[:, j] += np.bincount(new, weights=x, minlength=k) - np.bincount(old, weights=x, minlength=k)
        w = None if self.w is None else self.w[idx]
        W += np.bincount(new, weights=w, minlength=k) - np.bincount(old, weights=w, minlength=k)


def assign_labels(X, centers) -> np.ndarray:
    """Step 5 (Eq. 7): index of the nearest centre of every row, (n,) int64.

    Ties go to the lowest centre index; distances closer than ~1e-15 (relative
    to the squared radius of the data) count as ties. Uses the same chunked
    kernel as :func:`kmeans_pp`.
    """
    X = _as_features(X)
    C = np.ascontiguousarray(centers, dtype=np.float64)
    if C.ndim != 2 or C.shape[1] != X.shape[1] or len(C) == 0:
        raise ValueError(f"centers of shape {C.shape} do not match features of shape {X.shape}")
    out = np.empty(len(X), np.int64)
    _Workspace(X, None).assign(C, out)
    return out


def update_centers(X, labels, k: int, *, weights=None, previous=None) -> np.ndarray:
    """Step 6 (Eq. 8): (k, d) mean of the rows of each cluster (weighted by ``weights``).

    Clusters without members (or without positive weight) keep their row of
    ``previous`` (NaN when not given).
    """
    X = _as_features(X)
    lab = np.asarray(labels, dtype=np.int64)
    w = _as_weights(weights, len(X))
    S, W = _Workspace(X, w).sums(lab, k)
    C = np.full((k, X.shape[1]), np.nan) if previous is None else np.array(previous, dtype=np.float64)
    ok = W > 0
    C[ok] = S[ok] / W[ok, None]
    return C


# ----------------------------------------------------------------- Lloyd
def _relocate_empty(ws: _Workspace, centers, labels, S, W, empty: np.ndarray) -> int:
    """Re-seed each empty cluster at the point farthest from its centre; returns how many."""
    X, w = ws.X, ws.w
    diff = X - centers[labels]
    d2 = np.einsum("ij,ij->i", diff, diff)
    if w is not None:
        d2[w <= 0] = -1.0                                # would leave the cluster empty
    n_far = min(len(empty), len(d2))
    far = np.argpartition(d2, len(d2) - n_far)[len(d2) - n_far:]
    far = far[np.argsort(-d2[far], kind="stable")]
    moved = 0
    for j, p in zip(empty, far):                         # loop over empty clusters only
        if not d2[p] > 0:
            break
        old = labels[p]
        wp = 1.0 if w is None else w[p]
        S[old] -= wp * X[p]
        W[old] -= wp
        S[j] = wp * X[p]
        W[j] = wp
        labels[p] = j
        centers[j] = X[p]
        moved += 1
    return moved


def _means(S, W, previous):
    C = previous.copy()
    ok = W > 0
    C[ok] = S[ok] / W[ok, None]
    return C


def _lloyd(ws: _Workspace, centers: np.ndarray, *, max_iter: int, tol: float, progress, frac):
    n = ws.n
    k = len(centers)
    centers = centers.copy()
    labels = np.empty(n, np.int64)
    ws.assign(centers, labels)                           # Step 5 on the seeds
    S, W = ws.sums(labels, k)
    exact = True                                         # S, W from a full bincount of labels
    tol_abs = tol * float(ws.XA[:-1].var(axis=1).mean()) if tol > 0 else 0.0   # sklearn's scale
    new = np.empty(n, np.int64)
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        # Step 6: means (re-seeding empty clusters first)
        empty = np.flatnonzero(W <= 0)
        if len(empty) and _relocate_empty(ws, centers, labels, S, W, empty):
            exact = False
            logger.debug("k-means iteration %d: re-seeded %d empty clusters", it, len(empty))
        c_new = _means(S, W, centers)
        shift = float(((c_new - centers) ** 2).sum())
        centers = c_new
        # Step 5: reassign
        changed = ws.assign(centers, new, prev=labels)
        if len(changed) == 0 and not exact:
            # candidate fixed point: accept it only for the exact means of its members
            S, W = ws.sums(labels, k)
            exact = True
            c_exact = _means(S, W, centers)
            if not np.array_equal(c_exact, centers):
                centers = c_exact
                changed = ws.assign(centers, new, prev=labels)
        if len(changed) == 0:
            converged = True
            break
        # Step 7: repeat, updating the sums by the faces that moved
        if len(changed) > n // 8:
            S, W = ws.sums(new, k)
            exact = True
        else:
            ws.delta(changed, labels[changed], new[changed], S, W)
            exact = False
        labels, new = new, labels
        if tol_abs and shift <= tol_abs:
            converged = True                             # labels are nearest to centers
            break
        report(progress, frac(it / max_iter), f"k-means iteration {it}: {len(changed)} faces moved")
    return labels, centers, it, converged


def _inertia(XT, labels, centers, w) -> float:
    """Σ w ‖x − c_label‖² from the rows of XT (d, n), one coordinate at a time."""
    total = 0.0
    for j in range(len(centers[0])):
        dj = XT[j] - centers[labels, j]
        total += float(dj @ dj) if w is None else float((dj * dj) @ w)
    return total


def kmeans_pp(X, k: int, *, seeding: str = "paper", weights=None, max_iter: int = 300,
              rng=None, tol: float = 0.0, init=None, progress: Progress | None = None,
              warn: bool = True) -> KMeansResult:
    """K-means++ on any (n, d) array: seeding (Steps 1–4) and Lloyd (Steps 5–7).

    Parameters
    ----------
    X : (n, d) array of features (float64 is used for the computation)
    k : number of clusters, 1 <= k <= n
    seeding : "paper" (P ∝ D, the preset) or "d2" (P ∝ D²)
    weights : (n,) >= 0 or None: weighted seeding, weighted means and inertia
    max_iter : maximum number of update steps
    rng : None, int seed or numpy Generator (consumed in place)
    tol : 0 stops when no assignment changes (the paper); > 0 also stops when
        the squared centre shift is <= tol · mean(var(X, axis=0))
    init : (k, d) initial centres instead of the seeding (skips Steps 1–4)
    progress : ``progress(fraction, message) -> bool``; False raises Cancelled
    warn : emit a :class:`ConvergenceWarning` when max_iter is reached

    Returns
    -------
    KMeansResult(labels (n,) int64, centers (k', d), inertia, n_iter, converged);
    k' < k only when there are fewer than k distinct points (empty clusters are
    dropped and the labels renumbered 0..k'-1).
    """
    X = _as_features(X)
    n = len(X)
    k = _check_k(k, n)
    seeding = _check_seeding(seeding)
    w = _as_weights(weights, n)
    check_count("max_iter", max_iter)
    if not (isinstance(tol, numbers.Real) and np.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol must be a finite number >= 0, got {tol!r}")
    rng = np.random.default_rng(rng)

    report(progress, 0.0, "k-means++ seeding")
    if init is None:
        centers = X[seed_centers(X, k, seeding=seeding, weights=w, rng=rng)]
    else:
        centers = np.array(init, dtype=np.float64)
        if centers.shape != (k, X.shape[1]) or not np.isfinite(centers).all():
            raise ValueError(f"init of shape {centers.shape} does not fit k={k} and features of "
                             f"shape {X.shape}: need finite ({k}, {X.shape[1]}) centres")
    report(progress, 0.05, f"k-means++: {len(centers)} seeds")
    ws = _Workspace(X, w)
    labels, centers, n_iter, converged = _lloyd(
        ws, centers, max_iter=int(max_iter), tol=float(tol), progress=progress,
        frac=lambda f: 0.05 + 0.95 * f)
    if not converged:
        msg = (f"k-means stopped at max_iter={max_iter} with assignments still changing; "
               f"raise max_iter for a fixed point")
        logger.warning(msg)
        if warn:
            warnings.warn(msg, ConvergenceWarning, stacklevel=2)
    # drop clusters that stayed empty, renumber 0..k'-1
    counts = np.bincount(labels, minlength=len(centers))
    if (counts == 0).any():
        keep = counts > 0
        labels = (np.cumsum(keep) - 1)[labels]
        centers = centers[keep]
    return KMeansResult(labels, centers, _inertia(ws.XA, labels, centers, w), int(n_iter), bool(converged))


# ---------------------------------------------------------------- segmenter
@register("kmeans++")
class KMeansPP(Segmenter):
    """K-means++ clustering of the normalized triangle centroids (paper §3.2).

    Parameters (defaults = the paper's preset)
    ------------------------------------------
    n_segments : int, 5      K: "one roof and four walls"
    seeding : "paper"        next seed ∝ D as Steps 2–3 say; "d2": ∝ D² (Arthur & Vassilvitskii)
    n_init : int, 1          runs from different seeds; the lowest inertia is kept
    max_iter : int, 300      guard on Steps 5–7; a ConvergenceWarning when reached
    tol : float, 0.0         beyond the paper: > 0 stops on a small centre shift (sklearn's rule)
    random_state : None | int | numpy Generator   an int makes every run reproducible
    area_weighted : bool, False   beyond the paper: area-weighted seeding, means and inertia
    features : "centroid"    or "centroid+normal" (beyond the paper): [g, normal_weight · n]
    normal_weight : float, 1.0    weight of the unit normals with "centroid+normal"

    Attributes after ``fit``
    ------------------------
    labels_ : (m,) int64             segment of each face, 0..n-1
    cluster_centers_ : (n, d) float64   means in normalized feature space
                                     (d = 3, or 6 with "centroid+normal")
    inertia_ : float                 Σ (area ·) ‖x − c‖² in normalized feature units
    n_iter_ : int                    update steps of the kept run
    converged_ : bool                False when max_iter stopped the kept run
    normalization_ : Normalization   the §3.2.1 transform that gave the features
    """

    def __init__(self, *, n_segments=5, seeding="paper", n_init=1, max_iter=300, tol=0.0,
                 random_state=None, area_weighted=False, features="centroid", normal_weight=1.0):
        self.n_segments = n_segments
        self.seeding = seeding
        self.n_init = n_init
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state
        self.area_weighted = area_weighted
        self.features = features
        self.normal_weight = normal_weight

    def _validate_params(self):
        for name in ("n_segments", "n_init", "max_iter"):
            check_count(name, getattr(self, name))
        _check_seeding(self.seeding)
        if self.features not in FEATURES:
            raise ValueError(f"features={self.features!r} is not one of {', '.join(map(repr, FEATURES))}")
        if not isinstance(self.area_weighted, (bool, np.bool_)):
            raise ValueError(f"area_weighted must be True or False, got {self.area_weighted!r}")
        for name in ("tol", "normal_weight"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not np.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        rs = self.random_state
        if not (rs is None or isinstance(rs, np.random.Generator)
                or (isinstance(rs, numbers.Integral) and not isinstance(rs, bool) and rs >= 0)):
            raise ValueError(f"random_state must be None, an int >= 0 or a numpy Generator, got {rs!r}")

    def feature_matrix(self, mesh: BuildingMesh):
        """The features this segmenter clusters, their weights and the normalization.

        Returns (X (m, d) float64, weights (m,) or None, Normalization): X are the
        triangle centroids of the normalized mesh (§3.2.1), with
        ``normal_weight ·`` unit normals appended for "centroid+normal";
        weights are the normalized face areas when ``area_weighted``.
        """
        normed, tf = normalize(mesh)
        X = normed.face_centroids
        if self.features == "centroid+normal":
            X = np.hstack([X, self.normal_weight * normed.face_normals])
        w = normed.face_areas if self.area_weighted else None
        return np.ascontiguousarray(X, dtype=np.float64), w, tf

    def _fit(self, mesh: BuildingMesh, progress):
        k, m = self.n_segments, mesh.n_faces
        if k > m:
            raise ValueError(f"n_segments={k} exceeds the {m} faces of building {mesh.id}")
        X, w, tf = self.feature_matrix(mesh)
        rng = np.random.default_rng(self.random_state)
        best = None
        for r in range(self.n_init):
            def sub(f, msg, r=r):
                return None if progress is None else progress((r + f) / self.n_init, msg)
            res = kmeans_pp(X, k, seeding=self.seeding, weights=w, max_iter=self.max_iter,
                            rng=rng, tol=self.tol, progress=sub if progress else None, warn=False)
            logger.debug("kmeans++ building %s run %d: inertia %.6g, %d iterations",
                         mesh.id, r, res.inertia, res.n_iter)
            if best is None or res.inertia < best.inertia:
                best = res
        if not best.converged:
            msg = (f"kmeans++ on building {mesh.id} stopped at max_iter={self.max_iter} "
                   f"before the assignments stopped changing; raise max_iter")
            logger.warning(msg)
            warnings.warn(msg, ConvergenceWarning, stacklevel=3)
        if len(best.centers) < k:
            logger.warning("building %s has fewer than %d distinct face centroids: %d segments",
                           mesh.id, k, len(best.centers))
        self.cluster_centers_ = best.centers
        self.inertia_ = best.inertia
        self.n_iter_ = best.n_iter
        self.converged_ = best.converged
        self.normalization_ = tf
        return best.labels
