"""Cancel through the feedback object: the run stops early and leaves no output behind."""

from __future__ import annotations

import pytest
from qgis.core import QgsProcessingException, QgsProcessingFeedback

from .conftest import SAMPLE_GML


class CancelingFeedback(QgsProcessingFeedback):
    """Records what the algorithm reports and cancels when ``when(kind, value)`` says so."""

    def __init__(self, when):
        super().__init__()
        self.when = when
        self.infos, self.debug, self.texts, self.progresses = [], [], [], []

    def pushInfo(self, info):  # noqa: N802
        self.infos.append(info)
        super().pushInfo(info)
        if self.when("info", info):
            self.cancel()

    def pushDebugInfo(self, info):  # noqa: N802
        self.debug.append(info)
        super().pushDebugInfo(info)
        if self.when("debug", info):
            self.cancel()

    def setProgressText(self, text):  # noqa: N802
        self.texts.append(text)
        super().setProgressText(text)
        if self.when("text", text):
            self.cancel()

    def setProgress(self, value):  # noqa: N802
        self.progresses.append(value)
        super().setProgress(value)
        if self.when("progress", value):
            self.cancel()

    def buildings_started(self):
        return [i for i in self.infos if i.startswith("building ")]


def run(params, feedback):
    import processing

    with pytest.raises(QgsProcessingException) as err:
        processing.run("citymesh_seg:segment", params, feedback=feedback)
    assert "Canceled" in str(err.value)
    return err


def leftovers(tmp_path):
    return sorted(p.name for p in tmp_path.iterdir())


def test_cancel_between_buildings(plugin, tmp_path):
    fb = CancelingFeedback(lambda kind, v: kind == "info" and str(v).startswith("building 3:"))
    run({"INPUT": [str(SAMPLE_GML)], "OUTPUT": str(tmp_path / "out.gpkg")}, fb)
    assert len(fb.buildings_started()) == 3  # of 15: it stopped at once
    assert max(fb.progresses) < 50
    assert leftovers(tmp_path) == []


def test_cancel_inside_a_segmentation(plugin, tmp_path):
    """Canceled while the first building is being segmented: the segmenter's own progress
    callback stops it, before the second building starts."""

    def inside_first(kind, v):
        return kind == "debug" and str(v).startswith("bldg_01: ") and "segments" not in str(v)

    fb = CancelingFeedback(inside_first)
    run({"INPUT": [str(SAMPLE_GML)], "OUTPUT": str(tmp_path / "out.gpkg")}, fb)
    assert len(fb.buildings_started()) == 1
    assert fb.debug[-1].startswith("bldg_01: "), fb.debug[-3:]
    assert not any(d.endswith(" segments") for d in fb.debug), "the segmentation did not finish"
    assert leftovers(tmp_path) == []


def test_cancel_while_reading(plugin, tmp_path, berlin):
    fb = CancelingFeedback(lambda kind, v: kind == "debug" and str(v).startswith("reading "))
    run({"INPUT": [str(berlin)], "OUTPUT": str(tmp_path / "out.gpkg")}, fb)
    assert fb.buildings_started() == []
    assert leftovers(tmp_path) == []


def test_cancel_while_writing_removes_the_file(plugin, tmp_path):
    """Canceled once features are being written (face level: thousands): the file goes away."""
    out = tmp_path / "faces.gpkg"
    fb = CancelingFeedback(lambda kind, v: kind == "progress" and v > 90.0)  # 0-90 %: segmenting
    run({"INPUT": [str(SAMPLE_GML)], "LEVEL": 2, "OUTPUT": str(out)}, fb)
    assert len(fb.buildings_started()) == 15
    assert "building the face layer" in fb.texts
    assert 90 < max(fb.progresses) < 100, "canceled while writing features"
    assert leftovers(tmp_path) == []


def test_cancel_export_writes_nothing(plugin, tmp_path):
    import processing

    fb = CancelingFeedback(lambda kind, v: kind == "info" and str(v).startswith("building 2:"))
    with pytest.raises(QgsProcessingException, match="Canceled"):
        processing.run(
            "citymesh_seg:export", {"INPUT": [str(SAMPLE_GML)], "OUTPUT": str(tmp_path / "x.gml")}, feedback=fb
        )
    assert leftovers(tmp_path) == []


def test_cancel_stops_the_worker_processes(plugin, tmp_path, berlin):
    """JOBS=2: canceled once the first chunk is back, the pool's workers are terminated."""
    import multiprocessing

    fb = CancelingFeedback(lambda kind, v: kind == "progress" and v > 0)
    run({"INPUT": [str(SAMPLE_GML), str(berlin), str(SAMPLE_GML)], "JOBS": 2, "OUTPUT": str(tmp_path / "out.gpkg")}, fb)
    assert not multiprocessing.active_children()
    assert leftovers(tmp_path) == []
