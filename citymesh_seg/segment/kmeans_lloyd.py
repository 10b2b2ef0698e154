"""Steps 5-7 of k-means (assignment, update, repeat) for :mod:`citymesh_seg.segment.kmeans`.

The nearest-centre kernel works in chunks of rows that stay in cache, one BLAS
product per chunk, with the cluster index packed into the low mantissa bits of
the (shifted, positive) squared distances so that one integer ``min`` gives
distance and index together (ties to the lowest index); the means are
updated from the rows whose label changed and recomputed exactly before
convergence is accepted. Empty clusters are re-seeded at the farthest point.
The derivation and its precision: ``docs/methods/kmeans.md``, "Implementation".
No Python loop over rows, never an (n, n) array; float64 throughout.
"""

from __future__ import annotations

import logging

import numpy as np

from .base import report

logger = logging.getLogger(__name__)

__all__ = ["assign_labels", "update_centers"]

# faces per chunk of the assignment: chunk · K · (d + 1) <= this budget keeps the
# (K, chunk) block in L2 cache and each BLAS call below OpenBLAS's threading
# threshold (2^18 multiply-adds), so no BLAS thread pool spins beside other work
_CHUNK_BUDGET = 1 << 18
# up to this many clusters the index is packed into the distance's low bits
_MAX_PACKED_BITS = 16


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


# ------------------------------------------------------------ assignment
class _Workspace:
    """Transposed, augmented copy of X and buffers for repeated nearest-centre searches."""

    def __init__(self, X: np.ndarray, weights: np.ndarray | None):
        n, d = X.shape
        self.X, self.n, self.d, self.w = X, n, d, weights
        self.XA = np.empty((d + 1, n))  # [Xᵀ; 1], rows contiguous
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
        shift = self.max_sq + margin  # D + shift − ‖x‖² > 0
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
        for j in range(self.d):  # loop over coordinates, not faces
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
        d2[w <= 0] = -1.0  # would leave the cluster empty
    n_far = min(len(empty), len(d2))
    far = np.argpartition(d2, len(d2) - n_far)[len(d2) - n_far :]
    far = far[np.argsort(-d2[far], kind="stable")]
    moved = 0
    for j, p in zip(empty, far):  # loop over empty clusters only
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
    ws.assign(centers, labels)  # Step 5 on the seeds
    S, W = ws.sums(labels, k)
    exact = True  # S, W from a full bincount of labels
    tol_abs = tol * float(ws.XA[:-1].var(axis=1).mean()) if tol > 0 else 0.0  # sklearn's scale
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
            converged = True  # labels are nearest to centers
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
