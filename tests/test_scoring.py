"""citymesh-seg evaluate: the benchmark's metrics against human segmentations and the
semantic / instance scores against a file's own surfaces, per building and summed up."""

from __future__ import annotations

import json

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.cli import main
from citymesh_seg.evaluate import psb_meshes, psb_rand_index
from citymesh_seg.pipeline import segment_mesh


def _json_lines(capsys):
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.strip()]
    return lines[:-1], lines[-1]["summary"]


def test_evaluate_against_human_segmentations(data_dir, capsys):
    meshes = list(psb_meshes(data_dir))[:2]
    offs = [str(off) for _, off, _ in meshes]
    args = ["evaluate", *offs, "--method", "spectral", "--k", "4", "--truth", str(data_dir / "psb/seg"), "--json"]
    assert main([*args, "--jobs", "1"]) == 0
    rows, total = _json_lines(capsys)
    assert [r["building_id"] for r in rows] == [mid for mid, _, _ in meshes]
    for (_, off, segs), row in zip(meshes, rows):
        (mesh,) = list(cms.read(off))
        seg = segment_mesh(mesh, "spectral", k=4, random_state=0)
        assert row["rand_index_error"] == pytest.approx(psb_rand_index(seg.labels, segs))
        assert row["human_segmentations"] == len(segs) and row["segments"] == 4
        for key in ("hamming", "rm", "rf", "gce", "lce", "cut_discrepancy", "rand_index_error_area"):
            assert 0 <= row[key] <= 1, key
    for key in ("rand_index_error", "hamming", "cut_discrepancy", "gce", "lce"):
        assert total[key] == pytest.approx(np.mean([r[key] for r in rows]))
    assert total["buildings"] == 2


def test_evaluate_against_the_files_surfaces(data_dir, capsys):
    """planar on the Berlin sample: per-face accuracy over roof / wall / ground faces, the
    same after the per-segment vote, and the instance scores against its surfaces."""
    src = data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"
    assert main(["evaluate", str(src), "--method", "planar", "--json", "--jobs", "1"]) == 0
    rows, total = _json_lines(capsys)
    assert len(rows) == total["buildings"] == 61
    assert total["accuracy"] >= 0.999 and total["voted_accuracy"] >= 0.99
    assert all(r["confusion"]["classes"] for r in rows)
    assert 0 <= total["instance_rand_index_error"] <= 0.2
    # the table form prints one line per building and the mean
    assert main(["evaluate", str(src), "--method", "planar", "--jobs", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("building") and out[-1].startswith("mean (61)") and len(out) == 63


def test_evaluate_refuses_a_missing_truth_folder(sample_dir, tmp_path, capsys):
    gml = str(sample_dir / "neighbourhood.gml")
    assert main(["evaluate", gml, "--truth", str(tmp_path / "nowhere")]) == 2
    assert "not a folder" in capsys.readouterr().err
