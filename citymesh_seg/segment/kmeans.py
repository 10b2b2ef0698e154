"""K-means++ segmentation of building meshes (kmeanspp-building-models-3dgeoinfo2016).

The paper (§3.2) clusters the *triangle centroids of the normalized model*
(§3.2.1, :func:`citymesh_seg.normalize.normalize`) into K = 5 clusters ("one
roof and four walls") with K-means++ seeding (Steps 1–4, :func:`seed_centers`)
followed by Lloyd iterations (Steps 5–7, :mod:`citymesh_seg.segment.kmeans_lloyd`)
until no assignment changes.

The preset draws the next seed with probability proportional to D, as the
paper's steps say, not to D² as the cited Arthur & Vassilvitskii do
(``seeding="d2"``). That reading, the choices where the paper is silent (how V
is drawn, empty clusters, fewer distinct points than K) and the options beyond
the paper: ``docs/methods/kmeans.md``.
"""

from __future__ import annotations

import logging
import warnings
from typing import NamedTuple

import numpy as np

from .. import features
from ..mesh import BuildingMesh
from ..normalize import normalization
from .base import Bool, Choice, Int, Progress, Real, Seed, Segmenter, check_count, register, report
from .kmeans_lloyd import _as_features, _as_weights, _inertia, _lloyd, _Workspace, assign_labels, update_centers

logger = logging.getLogger(__name__)

__all__ = [
    "KMeansPP",
    "kmeans_pp",
    "seed_centers",
    "assign_labels",
    "update_centers",
    "KMeansResult",
    "ConvergenceWarning",
    "SEEDINGS",
    "FEATURES",
]

#: seeding rules: "paper" = P ∝ D (Steps 2–3 as written), "d2" = P ∝ D² (Arthur & Vassilvitskii)
SEEDINGS = ("paper", "d2")
#: feature sets of :class:`KMeansPP`
FEATURES = ("centroid", "centroid+normal")
#: the paper's K ("one roof and four walls"), when no K is given
PAPER_K = 5
#: presets: the paper's, and one for buildings (see :class:`KMeansPP`)
PRESETS = ("paper", "building")
#: weight of the outward normals beside the normalized centroids in the building preset
BUILDING_NORMAL_WEIGHT = 3.0
#: the building preset's K: this many clusters per planar region of the building. K-means
#: splits a large surface before it separates two small ones; spare clusters keep the
#: small ones apart, and the per-segment vote loses nothing to a split surface
BUILDING_REGIONS_FACTOR = 2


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
def _check_k(k, n: int) -> int:
    check_count("k", k)
    if k > n:
        raise ValueError(f"k={k} exceeds the {n} rows to cluster")
    return int(k)


def _check_seeding(seeding) -> str:
    Choice(*SEEDINGS).check("seeding", seeding)
    return seeding


# --------------------------------------------------------------- seeding
#: columns of the seeding's scratch block (``_sq_dist_to``): d · this many floats at most
_SEED_BLOCK = 1 << 16


def _sq_dist_to(XT: np.ndarray, c: np.ndarray, out: np.ndarray, buf: np.ndarray) -> np.ndarray:
    """‖x − c‖² for every column x of XT (d, n), written to ``out`` (n,); ``buf``: (d, b)
    scratch, b <= n columns at a time. The squares are summed coordinate by coordinate
    in order (a reduction over the rows of a C-ordered block adds them one row after
    the other), three numpy calls per block instead of three per coordinate: a
    building's seeding makes K of these calls on a few hundred faces."""
    n, b = XT.shape[1], buf.shape[1]
    col = c[:, None]
    if b == n:  # one block (a building's faces): no slicing
        np.subtract(XT, col, out=buf)
        np.multiply(buf, buf, out=buf)
        return np.add.reduce(buf, axis=0, out=out)
    for s in range(0, n, b):
        e = min(s + b, n)
        blk = buf[:, : e - s]
        np.subtract(XT[:, s:e], col, out=blk)
        np.multiply(blk, blk, out=blk)
        np.add.reduce(blk, axis=0, out=out[s:e])
    return out


def _draw(cum: np.ndarray, rng: np.random.Generator) -> int:
    """Index i with probability (cum[i] − cum[i−1]) / cum[−1] (Step 3's walk V −= D until V ≤ 0)."""
    v = (1.0 - rng.random()) * cum[-1]  # V in (0, ΣD]
    return min(int(cum.searchsorted(v, side="left")), len(cum) - 1)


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
    k = _check_k(k, len(X))
    return _seed(X, k, _check_seeding(seeding), _as_weights(weights, len(X)), np.random.default_rng(rng))


def _seed(X: np.ndarray, k: int, seeding: str, w: np.ndarray | None, rng: np.random.Generator) -> np.ndarray:
    """:func:`seed_centers` of checked arguments (X (n, d) float64 C-ordered and finite,
    1 <= k <= n, ``w`` from ``_as_weights``): ``kmeans_pp`` checks them once."""
    n = len(X)
    XT = np.ascontiguousarray(X.T)

    # Step 1: a random point (uniform, or ∝ area when weighted)
    first = int(rng.integers(n)) if w is None else _draw(np.cumsum(w), rng)
    chosen = [first]
    d2 = np.empty(n)
    tmp = np.empty(n)
    p = np.empty(n)
    buf = np.empty((XT.shape[0], min(n, _SEED_BLOCK)))
    _sq_dist_to(XT, X[first], d2, buf)
    for _ in range(1, k):
        # Step 2: D (or D²) to the nearest chosen centre, and its sum
        if seeding == "paper":
            np.sqrt(d2, out=p)
        else:
            p[:] = d2
        if w is not None:
            p *= w
        cum = p.cumsum(out=p)
        if not cum[-1] > 0:
            logger.warning(
                "k-means++ seeding: only %d distinct points (with positive weight); %d centres instead of %d",
                len(chosen),
                len(chosen),
                k,
            )
            break
        # Step 3: V uniform in (0, ΣD], walk down by D until V <= 0
        i = _draw(cum, rng)
        chosen.append(i)
        # Step 4: update the nearest-centre distances and repeat
        np.minimum(d2, _sq_dist_to(XT, X[i], tmp, buf), out=d2)
    return np.asarray(chosen, dtype=np.int64)


def kmeans_pp(
    X,
    k: int,
    *,
    seeding: str = "paper",
    weights=None,
    max_iter: int = 300,
    rng=None,
    tol: float = 0.0,
    init=None,
    progress: Progress | None = None,
    warn: bool = True,
) -> KMeansResult:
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
    Real(0).check("tol", tol)
    rng = np.random.default_rng(rng)

    report(progress, 0.0, "k-means++ seeding")
    if init is None:
        centers = X[_seed(X, k, seeding, w, rng)]
    else:
        centers = np.array(init, dtype=np.float64)
        if centers.shape != (k, X.shape[1]) or not np.isfinite(centers).all():
            raise ValueError(
                f"init of shape {centers.shape} does not fit k={k} and features of "
                f"shape {X.shape}: need finite ({k}, {X.shape[1]}) centres"
            )
    report(progress, 0.05, f"k-means++: {len(centers)} seeds")
    ws = _Workspace(X, w)
    labels, centers, n_iter, converged = _lloyd(
        ws, centers, max_iter=int(max_iter), tol=float(tol), progress=progress, frac=lambda f: 0.05 + 0.95 * f
    )
    if not converged:
        msg = (
            f"k-means stopped at max_iter={max_iter} with assignments still changing; raise max_iter for a fixed point"
        )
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
    n_segments : int | None  K; None (default): the preset's, 5 for the paper ("one roof and
                             four walls"; fewer on a building of fewer faces), chosen per
                             building for "building" (below); a K given is used as it is
    seeding : "paper"        next seed ∝ D as Steps 2–3 say; "d2": ∝ D² (Arthur & Vassilvitskii)
    n_init : int, 1          runs from different seeds; the lowest inertia is kept
    max_iter : int, 300      guard on Steps 5–7; a ConvergenceWarning when reached
    tol : float, 0.0         beyond the paper: > 0 stops on a small centre shift (sklearn's rule)
    random_state : None | int | numpy Generator   an int makes every run reproducible
    area_weighted : bool, False   beyond the paper: area-weighted seeding, means and inertia
    features : "centroid"    or "centroid+normal" (beyond the paper): [g, normal_weight · n]
    normal_weight : float, 1.0    weight of the unit normals with "centroid+normal"
    preset : "paper"         the paper's method with the parameters above; "building":
                             features [g, 3 · n] with the *outward* normals (orientation
                             repaired: a face's side is its wall's or roof's), area-weighted,
                             and K chosen per building from the data (unless ``n_segments``
                             is given): twice the planar regions the ``planar`` method
                             finds, at least 5.
                             Clusters then follow surfaces (roof planes, walls) instead of
                             cutting the building into spatial chunks: with the per-segment
                             vote, area accuracy median 1.000 / mean 0.997 on the 31 labelled
                             files instead of 0.665 / 0.674 (``benchmarks/classify_accuracy.py
                             --method kmeans++ --param preset=building``)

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

    parameters = {
        "n_segments": Int(1, none="the preset's K: 5 (paper), twice the planar regions (building)"),
        "seeding": Choice(*SEEDINGS),
        "n_init": Int(1),
        "max_iter": Int(1),
        "tol": Real(0),
        "random_state": Seed(),
        "area_weighted": Bool(),
        "features": Choice(*FEATURES),
        "normal_weight": Real(0),
        "preset": Choice(*PRESETS),
    }

    def __init__(
        self,
        *,
        n_segments=None,
        seeding="paper",
        n_init=1,
        max_iter=300,
        tol=0.0,
        random_state=None,
        area_weighted=False,
        features="centroid",
        normal_weight=1.0,
        preset="paper",
    ):
        self.n_segments = n_segments
        self.seeding = seeding
        self.n_init = n_init
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state
        self.area_weighted = area_weighted
        self.features = features
        self.normal_weight = normal_weight
        self.preset = preset

    def feature_matrix(self, mesh: BuildingMesh):
        """The features this segmenter clusters, their weights and the normalization.

        Returns (X (m, d) float64, weights (m,) or None, Normalization): X are the
        triangle centroids of the normalized mesh (§3.2.1), with
        ``normal_weight ·`` unit normals appended for "centroid+normal";
        weights are the normalized face areas when ``area_weighted``.
        """
        # the normalized mesh's centroids, normals and areas (``normalize``), without
        # making the mesh: its polygons are not clustered
        tf = normalization(mesh)
        v = tf.apply(mesh.vertices)
        X = features.face_centroids(v, mesh.faces)
        if self.preset == "building":
            X = np.hstack([X, BUILDING_NORMAL_WEIGHT * mesh.outward_normals])
        elif self.features == "centroid+normal":
            X = np.hstack([X, self.normal_weight * features.face_normals(v, mesh.faces)])
        w = features.face_areas(v, mesh.faces) if (self.area_weighted or self.preset == "building") else None
        return np.ascontiguousarray(X, dtype=np.float64), w, tf

    def building_k(self, mesh: BuildingMesh) -> int:
        """The building preset's K: ``BUILDING_REGIONS_FACTOR`` times the planar regions of
        ``mesh`` (``planar``'s defaults), at least :data:`PAPER_K`, at most the faces."""
        regions = np.count_nonzero(np.bincount(mesh.planar_regions))  # the distinct labels (>= 0), unsorted
        return int(min(max(BUILDING_REGIONS_FACTOR * regions, PAPER_K), mesh.n_faces))

    def preset_k(self, mesh: BuildingMesh) -> int:
        """K when ``n_segments`` is None: the building preset's :meth:`building_k`, or the
        paper's :data:`PAPER_K` (the faces of a building with fewer, logged)."""
        if self.preset == "building":
            return self.building_k(mesh)
        if mesh.n_faces < PAPER_K:
            logger.info("building %s has %d faces, fewer than K = %d", mesh.id, mesh.n_faces, PAPER_K)
        return max(min(PAPER_K, mesh.n_faces), 1)

    def _fit(self, mesh: BuildingMesh, progress):
        k, m = self.n_segments, mesh.n_faces
        if k is None:
            k = self.preset_k(mesh)
        if k > m:
            raise ValueError(f"n_segments={k} exceeds the {m} faces of building {mesh.id}")
        X, w, tf = self.feature_matrix(mesh)
        rng = np.random.default_rng(self.random_state)
        best = None
        for r in range(self.n_init):

            def sub(f, msg, r=r):
                return None if progress is None else progress((r + f) / self.n_init, msg)

            res = kmeans_pp(
                X,
                k,
                seeding=self.seeding,
                weights=w,
                max_iter=self.max_iter,
                rng=rng,
                tol=self.tol,
                progress=sub if progress else None,
                warn=False,
            )
            logger.debug(
                "kmeans++ building %s run %d: inertia %.6g, %d iterations", mesh.id, r, res.inertia, res.n_iter
            )
            if best is None or res.inertia < best.inertia:
                best = res
        if not best.converged:
            msg = (
                f"kmeans++ on building {mesh.id} stopped at max_iter={self.max_iter} "
                f"before the assignments stopped changing; raise max_iter"
            )
            logger.warning(msg)
            warnings.warn(msg, ConvergenceWarning, stacklevel=3)
        if len(best.centers) < k:
            logger.warning(
                "building %s has fewer than %d distinct face centroids: %d segments", mesh.id, k, len(best.centers)
            )
        self.cluster_centers_ = best.centers
        self.inertia_ = best.inertia
        self.n_iter_ = best.n_iter
        self.converged_ = best.converged
        self.normalization_ = tf
        return best.labels
