"""Segmentation metrics of the Princeton mesh segmentation benchmark.

Chen, Golovinskiy & Funkhouser, "A Benchmark for 3D Mesh Segmentation",
SIGGRAPH 2009; the benchmark data of one mesh per category is in
``shared/data/psb`` (``off/<id>.off``, ``seg/<id>/<id>_<k>.seg`` human
segmentations, one label per face in file order).

Rand Index
    ``1 − RI`` over unordered pairs of distinct faces: the fraction of pairs on
    which two segmentations disagree (same segment in one, different segments
    in the other); 0 = identical partitions, labels are free names. The
    benchmark's own program (``segEval``, ``EvaluateRandIndex`` in
    ``src/apps/include/EvaluationMethods.h``) counts faces, it does **not**
    weight by area (its Hamming distance and consistency errors have area
    variants, the Rand Index has none):

        1 − RI = (Σ_i C(a_i, 2) + Σ_j C(b_j, 2) − 2 Σ_ij C(n_ij, 2)) / C(m, 2)

    with ``n_ij`` the contingency table of the two labelings and ``a_i``,
    ``b_j`` its row and column sums. :func:`psb_rand_index` follows it
    (``areas=None``); passing face areas gives the area-weighted variant
    (a pair counts ``area_f · area_g``). The benchmark divides by
    ``m · ((m − 1) / 2)`` in C integer arithmetic, which differs from
    ``C(m, 2)`` by a relative ``1/m`` on meshes with an even face count; the
    exact ``C(m, 2)`` is used here.

All computations use a sparse contingency table: O(m) time and memory
whatever the number of segments, never a loop or an array over face pairs.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import scipy.sparse as sp

logger = logging.getLogger(__name__)

__all__ = ["rand_index_error", "psb_meshes", "psb_rand_index", "psb_human_rand_index", "psb_category", "PSB_CATEGORIES"]

#: first mesh id of each Princeton benchmark category (20 meshes each; 261-280 Spring excluded)
PSB_CATEGORIES = {
    1: "Human",
    21: "Cup",
    41: "Glasses",
    61: "Airplane",
    81: "Ant",
    101: "Chair",
    121: "Octopus",
    141: "Table",
    161: "Teddy",
    181: "Hand",
    201: "Plier",
    221: "Fish",
    241: "Bird",
    261: "Spring",
    281: "Armadillo",
    301: "Bust",
    321: "Mech",
    341: "Bearing",
    361: "Vase",
    381: "Fourleg",
}


def _codes(labels, name: str) -> np.ndarray:
    lab = np.asarray(labels)
    if lab.ndim != 1:
        raise ValueError(f"{name} must be a 1-d array of labels, got shape {lab.shape}")
    return np.unique(lab, return_inverse=True)[1].reshape(-1)


def rand_index_error(labels_a, labels_b, weights=None) -> float:
    """1 − Rand Index between two labelings of the same faces.

    Parameters
    ----------
    labels_a, labels_b : (m,) labels (any hashable numpy dtype; only equality matters)
    weights : (m,) float >= 0 or None. None counts every face pair once (the
        benchmark's definition); with face areas a pair (f, g) weighs
        ``w_f · w_g``.

    Returns
    -------
    float in [0, 1]: the (weighted) fraction of pairs of distinct faces that one
    labeling puts in the same segment and the other does not. 0.0 for fewer
    than two faces (or zero total pair weight).
    """
    a = _codes(labels_a, "labels_a")
    b = _codes(labels_b, "labels_b")
    m = len(a)
    if len(b) != m:
        raise ValueError(f"labels_a has {m} faces and labels_b {len(b)}; they must label the same faces")
    if weights is None:
        w = np.ones(m)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (m,) or not np.isfinite(w).all() or (w < 0).any():
            raise ValueError(f"weights must be {m} finite values >= 0 (one per face), got shape {w.shape}")
    if m < 2:
        return 0.0
    w2 = float(w @ w)
    total = 0.5 * (float(w.sum()) ** 2 - w2)  # Σ_{f<g} w_f w_g
    if not total > 0:
        return 0.0
    sa = np.bincount(a, w)
    sb = np.bincount(b, w)
    joint = sp.coo_matrix((w, (a, b)), shape=(len(sa), len(sb))).tocsr()  # sums duplicates
    same_a = 0.5 * (float(sa @ sa) - w2)
    same_b = 0.5 * (float(sb @ sb) - w2)
    same_ab = 0.5 * (float(joint.data @ joint.data) - w2)
    err = (same_a + same_b - 2.0 * same_ab) / total
    return float(min(max(err, 0.0), 1.0))


def psb_category(mesh_id) -> str:
    """Category name of a benchmark mesh id (1-400), e.g. ``psb_category(21) == "Cup"``."""
    i = int(mesh_id)
    if not 1 <= i <= 400:
        raise ValueError(f"Princeton benchmark mesh ids are 1..400, got {mesh_id!r}")
    return PSB_CATEGORIES[(i - 1) // 20 * 20 + 1]


def _psb_root(data_dir) -> Path:
    d = Path(data_dir)
    for cand in (d, d / "psb"):
        if (cand / "off").is_dir() and (cand / "seg").is_dir():
            return cand
    raise FileNotFoundError(
        f"no Princeton benchmark data (off/ and seg/ folders) in {d} or {d / 'psb'}; "
        f"pass the shared data folder (shared/data) or its psb/ folder"
    )


def _seg_index(path: Path) -> int:
    m = re.search(r"_(\d+)\.seg$", path.name)
    return int(m.group(1)) if m else 1 << 30


def psb_meshes(data_dir) -> Iterator[tuple[str, Path, list[Path]]]:
    """The benchmark meshes that have human segmentations, in mesh-id order.

    Parameters
    ----------
    data_dir : the shared data folder (holding ``psb/``) or the ``psb`` folder itself

    Yields
    ------
    (mesh id as a string, path of ``off/<id>.off``, human ``.seg`` paths sorted
    by their number: ``<id>_0.seg`` first)
    """
    root = _psb_root(data_dir)
    offs = sorted(
        root.glob("off/*.off"), key=lambda p: (not p.stem.isdigit(), int(p.stem) if p.stem.isdigit() else 0, p.stem)
    )
    for off in offs:
        segs = sorted((root / "seg" / off.stem).glob("*.seg"), key=lambda p: (_seg_index(p), p.name))
        if not segs:
            logger.warning(
                "benchmark mesh %s has no human segmentations in %s; skipped", off.stem, root / "seg" / off.stem
            )
            continue
        yield off.stem, off, segs


def _as_labels(seg, m: int | None):
    if isinstance(seg, (str, os.PathLike)):
        from .io.segfile import read_seg

        lab, name = read_seg(seg), os.fspath(seg)
    else:
        lab, name = np.asarray(seg), "a human segmentation"
    if m is not None and len(lab) != m:
        raise ValueError(
            f"{name} labels {len(lab)} faces, the segmentation has {m}; "
            f"the .seg must come from the same mesh, faces in file order"
        )
    return lab


def psb_rand_index(labels, human_segs: Sequence, areas=None) -> float:
    """Benchmark score of one segmentation: mean ``1 − RI`` over the human segmentations.

    Parameters
    ----------
    labels : (m,) labels of the mesh's faces in file order
    human_segs : sequence of ``.seg`` paths or (m,) label arrays
    areas : (m,) face areas for the area-weighted variant; None (default) is the
        benchmark's own, face-count Rand Index

    Returns
    -------
    float in [0, 1]
    """
    lab = np.asarray(labels)
    if len(human_segs) == 0:
        raise ValueError("psb_rand_index needs at least one human segmentation")
    return float(np.mean([rand_index_error(lab, _as_labels(h, len(lab)), areas) for h in human_segs]))


def psb_human_rand_index(human_segs: Sequence, areas=None) -> float:
    """The human baseline of one mesh: each human segmentation scored against the others.

    Mean over ``i`` of the mean ``1 − RI`` between segmentation ``i`` and every
    other human segmentation ``j ≠ i`` (the "Human" row of the benchmark).
    Needs at least two segmentations.
    """
    labs = [_as_labels(h, None) for h in human_segs]
    if len(labs) < 2:
        raise ValueError(f"the human baseline needs two or more segmentations, got {len(labs)}")
    scores = []
    for i, li in enumerate(labs):
        scores.append(psb_rand_index(li, labs[:i] + labs[i + 1 :], areas))
    return float(np.mean(scores))


# the benchmark's other metrics and the semantic / instance scores have modules of their
# own; their names are importable from here too
from .partition_metrics import consistency_errors, cut_discrepancy, hamming  # noqa: E402
from .semantic_metrics import instance_scores, semantic_scores  # noqa: E402

__all__ += ["hamming", "consistency_errors", "cut_discrepancy", "semantic_scores", "instance_scores"]
