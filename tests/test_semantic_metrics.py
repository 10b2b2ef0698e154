"""Semantic and instance scores: worked examples by hand and the labelled real files."""

from __future__ import annotations

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.pipeline import segment_mesh
from citymesh_seg.semantic_metrics import instance_scores, semantic_scores


def test_semantic_scores_by_hand():
    truth = ["RoofSurface", "RoofSurface", "WallSurface", "WallSurface", "GroundSurface", ""]
    pred = ["RoofSurface", "WallSurface", "WallSurface", "WallSurface", "GroundSurface", "RoofSurface"]
    area = [1.0, 1.0, 2.0, 2.0, 4.0, 100.0]  # the last face has no truth: left out
    got = semantic_scores(truth, pred, area)
    assert got["accuracy"] == pytest.approx(9 / 10)
    # roof: TP 1, FN 1, FP 0; wall: TP 4, FP 1, FN 0; ground: TP 4
    assert got["iou_RoofSurface"] == pytest.approx(1 / 2) and got["f1_RoofSurface"] == pytest.approx(2 / 3)
    assert got["iou_WallSurface"] == pytest.approx(4 / 5) and got["f1_WallSurface"] == pytest.approx(8 / 9)
    assert got["iou_GroundSurface"] == 1.0
    assert got["classes"] == ["GroundSurface", "RoofSurface", "WallSurface"]
    assert got["confusion"] == [[4, 0, 0], [0, 1, 1], [0, 0, 4]]
    same = semantic_scores(truth, truth, area)
    assert same["accuracy"] == 1.0 and all(same[f"iou_{c}"] == 1.0 for c in same["classes"])


def test_instance_scores_by_hand():
    surf = ["r1", "r1", "r1", "r1", "w1", "w2"]
    lab = [0, 0, 1, 1, 2, 2]  # r1 split in two halves, w1 and w2 merged
    got = instance_scores(lab, surf)
    assert (got["split_surfaces"], got["merged_segments"]) == (1, 1)
    assert (got["surfaces"], got["segments"]) == (3, 3)
    # pairs of 6 faces: 15; disagreements: r1's 4 cross pairs (0|1 halves) + (w1, w2) = 5
    assert got["rand_index_error"] == pytest.approx(5 / 15)
    ident = instance_scores(surf, surf)
    assert ident["rand_index_error"] == 0 and ident["hamming"] == 0 and ident["split_surfaces"] == 0
    # a sliver below 5 % of a surface is not a piece
    assert instance_scores([0] * 99 + [1], ["s"] * 100)["split_surfaces"] == 0


def test_scores_on_a_labelled_file(data_dir):
    """planar on the NRW tile, truth stripped: area accuracy over the roof / wall / ground
    faces and instance figures from the file's own surfaces."""
    meshes = [m for m in cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml") if m.truth is not None][:20]
    acc = []
    for m in meshes:
        seg = segment_mesh(m.without_truth(), "planar")
        # ClosureSurface (virtual walls between parts) is not told from geometry: left out
        truth = np.where(np.isin(m.truth, ("RoofSurface", "WallSurface", "GroundSurface")), m.truth, "")
        sem = semantic_scores(truth, seg.classes, m.face_areas)
        inst = instance_scores(seg.labels, m.truth_surface, m.face_areas)
        acc.append(sem["accuracy"])
        assert 0 <= inst["rand_index_error"] <= 1 and inst["segments"] >= 1
    assert np.mean(acc) >= 0.99
