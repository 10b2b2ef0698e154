"""One building's segmentation scored against its own truth (``citymesh-seg evaluate``).

Two kinds of truth, each where it exists:

* **Human segmentations** of a mesh (the Princeton benchmark's ``.seg`` files,
  ``--truth SEGDIR`` laid out as ``SEGDIR/<mesh id>/*.seg``, the id being the
  input's file stem): every benchmark metric, the mean over the human
  segmentations: ``rand_index_error`` (face pairs, as the benchmark counts),
  ``rand_index_error_area`` (pairs weighted by area), ``hamming``, ``rm``,
  ``rf``, ``gce``, ``lce`` (area-weighted) and ``cut_discrepancy``.
* **The file's semantic surfaces** (``mesh.truth``, ``mesh.truth_surface`` of
  CityGML / CityJSON; the methods never see them): ``accuracy``,
  ``iou_<class>`` and ``f1_<class>`` per face, the same after the per-segment
  area vote (``voted_accuracy``, ``voted_iou_<class>``, ...), and against the
  thematic surfaces ``instance_rand_index_error``, ``instance_hamming``,
  ``split_surfaces``, ``merged_segments``. Faces whose truth is a class the
  geometry cannot tell (ClosureSurface, OuterFloorSurface: ``UNSCORED``) are
  left out of the semantic scores.

:func:`summary` is the mean of every numeric metric over the buildings that
have it, under the metric's name.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .evaluate import rand_index_error
from .figures import vote
from .partition_metrics import consistency_errors, cut_discrepancy, hamming
from .semantic_metrics import instance_scores, semantic_scores

#: truth classes left out of the semantic scores (not told from geometry alone, see classify.py)
UNSCORED = ("ClosureSurface", "OuterFloorSurface")


def human_segmentations(truth_dir, mesh_id: str) -> list[Path]:
    """The ``.seg`` files of ``truth_dir/<mesh_id>/``, sorted (the benchmark's layout)."""
    folder = Path(truth_dir) / str(mesh_id)
    return sorted(folder.glob("*.seg"))


def benchmark_scores(seg, humans) -> dict:
    """The mean of every benchmark metric over the human label arrays ``humans``."""
    mesh, lab, w = seg.mesh, seg.labels, seg.mesh.face_areas
    rows = []
    for h in humans:
        h = np.asarray(h)
        if len(h) != mesh.n_faces:
            raise ValueError(f"a human segmentation labels {len(h)} faces, {mesh.id} has {mesh.n_faces}")
        row = {"rand_index_error": rand_index_error(lab, h), "rand_index_error_area": rand_index_error(lab, h, w)}
        row.update(hamming(lab, h, w))
        row.update(consistency_errors(lab, h, w))
        row["cut_discrepancy"] = cut_discrepancy(mesh.vertices, mesh.faces, lab, h)
        rows.append(row)
    return {k: _mean([r[k] for r in rows]) for k in rows[0]} if rows else {}


def _mean(values) -> float:
    """Mean of the values that are numbers (NaN: undefined for that truth, e.g. a cut
    discrepancy without cuts); NaN when none is."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan")


def truth_scores(seg) -> dict:
    """Semantic (per face and voted) and instance scores against the file's surfaces."""
    mesh = seg.mesh
    if mesh.truth is None:
        return {}
    w = mesh.face_areas
    truth = np.where(np.isin(mesh.truth, UNSCORED), "", mesh.truth)
    out = {}
    face = semantic_scores(truth, seg.classes, w)
    voted_classes, _ = vote(seg.labels, seg.classes, w)
    voted = semantic_scores(truth, voted_classes, w, classes=face["classes"])
    for k, v in face.items():
        if k not in ("classes", "confusion"):
            out[k] = v
            out[f"voted_{k}"] = voted.get(k, float("nan"))
    out["confusion"] = {"classes": face["classes"], "area": face["confusion"]}
    if mesh.truth_surface is not None:
        inst = instance_scores(seg.labels, mesh.truth_surface, w)
        for k in ("rand_index_error", "hamming", "rm", "rf"):
            out[f"instance_{k}"] = inst[k]
        out.update({k: inst[k] for k in ("split_surfaces", "merged_segments", "surfaces")})
    return out


def score(seg, truth_dir=None) -> dict:
    """One building's row: its id, file, method, faces, segments and every score it
    has truth for (module docstring)."""
    mesh = seg.mesh
    src = mesh.attributes.get("source_path") or ""
    row = {
        "building_id": mesh.id,
        "file": os.path.basename(src),
        "method": seg.method,
        "faces": int(mesh.n_faces),
        "segments": int(len(np.unique(seg.labels))),
    }
    if truth_dir is not None:
        stem = Path(src).name.split(".")[0] if src else mesh.id
        humans = human_segmentations(truth_dir, stem)
        if humans:
            from .io.segfile import read_seg

            row.update(benchmark_scores(seg, [read_seg(h) for h in humans]))
            row["human_segmentations"] = len(humans)
    row.update(truth_scores(seg))
    return row


def summary(rows) -> dict:
    """Mean of every numeric metric over the rows that have it (NaN left out), and the
    number of buildings."""
    keys = []
    for r in rows:
        keys += [k for k, v in r.items() if k not in keys and isinstance(v, (int, float)) and not isinstance(v, bool)]
    out = {"buildings": len(rows)}
    for k in keys:
        vals = [float(r[k]) for r in rows if isinstance(r.get(k), (int, float)) and not math.isnan(float(r[k]))]
        if vals:
            out[k] = float(np.mean(vals))
    return out
