"""citymesh-seg compare: every method and preset on the same inputs, a report read back."""

from __future__ import annotations

import csv
import re

import numpy as np
import pytest

from citymesh_seg.cli import main
from citymesh_seg.compare import variants
from citymesh_seg.segment import available_methods

pytest.importorskip("matplotlib")


def test_variants_are_every_method_and_its_presets():
    got = variants()
    assert [v[1] for v in got if not v[2]] == list(available_methods())
    assert ("spectral (building)", "spectral", {"preset": "building"}) in got
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        variants(["nope"])


def test_compare_writes_a_report_that_matches_evaluate(sample_dir, tmp_path, capsys):
    """Two methods on the sample neighbourhood: report.csv holds each method's mean of
    the buildings' rows (buildings.csv), the same as ``evaluate`` gives alone; the HTML
    embeds its pictures (no external resource)."""
    out = tmp_path / "report"
    src = str(sample_dir / "neighbourhood.gml")
    assert main(["compare", src, "--methods", "planar,kmeans++", "-o", str(out), "--jobs", "1", "--pictures", "1"]) == 0
    capsys.readouterr()
    for name in ("report.md", "report.csv", "buildings.csv", "metrics.png", "time.png", "pictures.png", "report.html"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    with open(out / "report.csv", newline="") as f:
        report = {r["variant"]: r for r in csv.DictReader(f)}
    with open(out / "buildings.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert set(report) == {"planar", "kmeans++", "kmeans++ (building)"}  # each method and its presets
    for variant, rep in report.items():
        mine = [float(r["voted_accuracy"]) for r in rows if r["variant"] == variant]
        assert int(rep["buildings"]) == len(mine) == 15
        assert float(rep["voted_accuracy"]) == pytest.approx(np.mean(mine))
        assert float(rep["seconds_per_10k_faces"]) > 0
    assert main(["evaluate", src, "--method", "planar", "--json", "--jobs", "1"]) == 0
    summary = capsys.readouterr().out.splitlines()[-1]
    acc = float(re.search(r'"voted_accuracy": ([0-9.e-]+)', summary).group(1))
    assert float(report["planar"]["voted_accuracy"]) == pytest.approx(acc)
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 3 and "http" not in page
