"""citymesh_seg:generalize through processing.run: the package's LoD1 blocks."""

from __future__ import annotations

import pytest
from qgis.core import QgsProcessingException

from .conftest import BERLIN, SAMPLE_GML


def run(params):
    import processing

    return processing.run("citymesh_seg:generalize", params)


@pytest.mark.parametrize("suffix", [".gml", ".city.json"])
def test_generalize_writes_the_package_blocks(plugin, tmp_path, suffix):
    """Two files, a height rule: the blocks read back are the package's lod1_blocks
    (same ids, lod 1, the same measuredHeight; the same surface areas for the first
    file's buildings, whose CRS the output takes: Berlin's are reprojected)."""
    import citymesh_seg as cms
    from citymesh_seg.api import lod1_blocks

    out = tmp_path / f"b{suffix}"
    res = run({"INPUT": [str(SAMPLE_GML), str(BERLIN)], "HEIGHT": "roof_p50", "OUTPUT": str(out)})
    want, _ = lod1_blocks([SAMPLE_GML, BERLIN], height="roof_p50")
    assert res["BUILDINGS"] == len(want) == 15 + 61 and res["FAILED"] == 0
    back = {m.id: m for m in cms.read(out)}
    assert set(back) == {b.id for b in want}
    for b in want:
        r = back[b.id]
        assert r.attributes["lod"] in (1, "1")
        assert float(r.attributes["attributes"]["measuredHeight"]) == b.attributes["attributes"]["measuredHeight"]
        if b.id.startswith("bldg_"):  # the sample's, in the output's CRS
            assert sum(p.area for p in r.polygons) == pytest.approx(sum(p.area for p in b.polygons), rel=1e-4)


def test_bad_height_rule_is_refused(plugin, tmp_path):
    out = tmp_path / "x.gml"
    with pytest.raises(QgsProcessingException, match="height rule 'top'"):
        run({"INPUT": [str(SAMPLE_GML)], "HEIGHT": "top", "OUTPUT": str(out)})
    assert not out.exists()


@pytest.mark.parametrize("to", ["lod0", "facets", "simplified"])
def test_generalize_targets_are_the_package_models(plugin, tmp_path, to):
    """TO = lod0 / facets / simplified (non-default ANGLE and MIN_AREA for simplified): the
    models read back have the package's polygon count and area per building
    (``api.generalized`` with the same parameters)."""
    import citymesh_seg as cms
    from citymesh_seg.api import generalized
    from citymesh_seg_qgis.algorithms.generalize import TARGETS

    out = tmp_path / f"{to}.gml"
    res = run({"INPUT": [str(SAMPLE_GML)], "TO": TARGETS.index(to), "ANGLE": 5.0, "MIN_AREA": 2.0, "OUTPUT": str(out)})
    want, _ = generalized([SAMPLE_GML], to, angle=5.0, min_area=2.0)
    assert res["BUILDINGS"] == len(want) == 15 and res["FAILED"] == 0
    back = {m.id: m for m in cms.read(out)}
    for w in want:
        r = back[w.id]
        assert len(r.polygons) == len(w.polygons)
        assert r.face_areas.sum() == pytest.approx(w.face_areas.sum(), rel=1e-5)


def test_generalize_defaults_and_targets_are_the_package_s(plugin):
    """The algorithm's ANGLE / MIN_AREA defaults are ``generalize`` 's own, and TO offers
    every target the package derives (in the algorithm's pinned order: a saved model
    stores the index), so the two cannot drift apart."""
    from qgis.core import QgsApplication

    from citymesh_seg import generalize_params
    from citymesh_seg_qgis.algorithms.generalize import FALLBACK_DEFAULTS, TARGETS

    alg = QgsApplication.processingRegistry().algorithmById("citymesh_seg:generalize")
    assert FALLBACK_DEFAULTS == {"angle": generalize_params.ANGLE, "min_area": generalize_params.MIN_AREA}
    assert alg.parameterDefinition("ANGLE").defaultValue() == generalize_params.ANGLE
    assert alg.parameterDefinition("MIN_AREA").defaultValue() == generalize_params.MIN_AREA
    assert sorted(TARGETS) == sorted(generalize_params.TARGETS)
    assert alg.parameterDefinition("TO").options() == list(TARGETS)
