"""Semantic and instance scores of a segmentation against a labelled model's own surfaces.

The truth is what a CityGML / CityJSON file says (``mesh.truth``: the class of
each face, ``mesh.truth_surface``: the id of its thematic surface); the methods
never see it. Every figure is area-weighted (``weights`` = face areas).

Semantic (:func:`semantic_scores`): ``accuracy`` (area share of the faces whose
class is the truth's), per class ``iou_<class>`` (area of faces both true and
predicted as the class over the area of either) and ``f1_<class>`` (2 TP / (2
TP + FP + FN)), and the ``confusion`` matrix (area, rows = truth, columns =
predicted) over ``classes``. Faces without truth ('') are left out.

Instance (:func:`instance_scores`, the truth's segments are its thematic
surfaces; coplanar surfaces of one class are not merged, so a wall the file
cut in two is two truth segments): ``rand_index_error`` (area-weighted),
``hamming`` / ``rm`` / ``rf`` (``partition_metrics.hamming``), ``split_surfaces``
(truth surfaces of which two or more segments each hold at least
``PIECE_SHARE`` of the area: over-segmentation) and ``merged_segments``
(segments of which two or more truth surfaces each hold that share:
under-segmentation), with the numbers of surfaces and segments.
"""

from __future__ import annotations

import numpy as np

from .evaluate import rand_index_error
from .partition_metrics import contingency, hamming

__all__ = ["semantic_scores", "instance_scores", "PIECE_SHARE"]

#: a piece of a surface (or segment) counts when it holds this share of its area
PIECE_SHARE = 0.05


def semantic_scores(truth, predicted, weights=None, classes=None) -> dict:
    """Accuracy, per-class IoU and F1 and the confusion matrix (module docstring).

    truth, predicted : (m,) class names ('' in truth: no truth, left out)
    weights : (m,) face areas (None: every face 1)
    classes : the classes of the matrix and the per-class scores (default: those
        in truth or predicted, sorted)
    Returns ``{"accuracy", "iou_<c>", "f1_<c>", ..., "classes": [...], "confusion":
    (c, c) list of lists}``; a class absent from both has NaN IoU and F1.
    """
    t, p = np.asarray(truth, dtype=str), np.asarray(predicted, dtype=str)
    if t.shape != p.shape:
        raise ValueError(f"truth has {len(t)} faces and predicted {len(p)}; they must label the same faces")
    w = np.ones(len(t)) if weights is None else np.asarray(weights, np.float64)
    known = t != ""
    t, p, w = t[known], p[known], w[known]
    names = sorted(set(t) | set(p)) if classes is None else list(classes)
    index = {c: i for i, c in enumerate(names)}
    ti = np.array([index.get(c, -1) for c in t], np.int64)
    pi = np.array([index.get(c, -1) for c in p], np.int64)
    ok = (ti >= 0) & (pi >= 0)
    k = len(names)
    conf = np.bincount(ti[ok] * k + pi[ok], w[ok], k * k).reshape(k, k)
    total = float(w.sum())
    out = {"accuracy": float(w[t == p].sum()) / total if total > 0 else float("nan")}
    tp = np.diag(conf)
    fp, fn = conf.sum(axis=0) - tp, conf.sum(axis=1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = tp / (tp + fp + fn)
        f1 = 2 * tp / (2 * tp + fp + fn)
    for c, i, f in zip(names, iou, f1):
        out[f"iou_{c}"], out[f"f1_{c}"] = float(i), float(f)
    out["classes"], out["confusion"] = names, conf.tolist()
    return out


def instance_scores(labels, truth_surface, weights=None, share: float = PIECE_SHARE) -> dict:
    """Rand Index error, Hamming distance and split / merged counts of ``labels``
    against the thematic surfaces ``truth_surface`` (faces without one left out)."""
    s = np.asarray(truth_surface, dtype=str)
    lab = np.asarray(labels)
    w = np.ones(len(s)) if weights is None else np.asarray(weights, np.float64)
    known = s != ""
    lab, s, w = lab[known], s[known], w[known]
    n, a_sum, b_sum, _, _, _ = contingency(lab, s, w)
    coo = n.tocoo()
    big_in_surface = coo.data >= share * b_sum[coo.col]  # a piece of surface j
    big_in_segment = coo.data >= share * a_sum[coo.row]  # a piece of segment i
    pieces_of_surface = np.bincount(coo.col[big_in_surface], minlength=len(b_sum))
    pieces_of_segment = np.bincount(coo.row[big_in_segment], minlength=len(a_sum))
    return {
        "rand_index_error": rand_index_error(lab, s, w),
        **hamming(lab, s, w),
        "split_surfaces": int((pieces_of_surface >= 2).sum()),
        "merged_segments": int((pieces_of_segment >= 2).sum()),
        "surfaces": len(b_sum),
        "segments": len(a_sum),
    }
