"""citymesh_seg:export: models to CityGML / CityJSON with semantic surfaces."""

from __future__ import annotations

from collections import Counter

import pytest
from qgis.core import QgsProcessingException

from .conftest import ROOT, SAMPLE_GML

DAE = ROOT / "sample_data" / "neighbourhood.dae"


def export(params, feedback=None):
    import processing

    return processing.run("citymesh_seg:export", params, feedback=feedback)


def classes_of(path):
    import citymesh_seg as cms

    meshes = list(cms.read(str(path)))
    return meshes, Counter(p.truth for m in meshes for p in m.polygons)


@pytest.mark.parametrize("suffix", [".gml", ".city.json"])
def test_collada_gets_semantic_surfaces(plugin, tmp_path, suffix):
    """Classes from the segmentation (the same as the package's own), written as semantic surfaces."""
    out = tmp_path / f"from_collada{suffix}"
    res = export({"INPUT": [str(DAE)], "METHOD": 0, "OUTPUT": str(out)})
    assert res["OUTPUT"] == str(out) and res["BUILDINGS"] == 15 and res["FAILED"] == 0
    meshes, classes = classes_of(out)
    assert len(meshes) == 15
    assert {"RoofSurface", "WallSurface", "GroundSurface"} <= set(classes)
    assert sum(classes.values()) == sum(len(m.polygons) for m in meshes)
    assert classes[""] == 0, "every polygon has a class"
    from citymesh_seg.api import segment_files
    from citymesh_seg.facets import facet_mesh

    results, _ = segment_files([DAE], random_state=0)
    # a soup is written by facets: a polygon per planar facet of one class (the sample's 143)
    assert classes == Counter(p.truth for r in results for p in facet_mesh(r).polygons)
    assert sum(classes.values()) == 143


def test_export_target_crs(plugin, tmp_path):
    import citymesh_seg as cms

    out = tmp_path / "wgs84.gml"
    export({"INPUT": [str(SAMPLE_GML)], "TARGET_CRS": "EPSG:4326", "OUTPUT": str(out)})
    meshes = list(cms.read(str(out)))
    src = meshes[0].source_crs
    assert src is not None and src.to_epsg() == 4326, src


def test_keep_input_classes_is_a_conversion(plugin, tmp_path):
    out = tmp_path / "same.city.json"
    res = export({"INPUT": [str(SAMPLE_GML)], "CLASSES": 1, "OUTPUT": str(out)})
    assert res["BUILDINGS"] == 15
    _, before = classes_of(SAMPLE_GML)
    _, after = classes_of(out)
    assert after == before


def test_export_refuses_bad_output(plugin, tmp_path):
    with pytest.raises(QgsProcessingException, match="CityGML"):
        export({"INPUT": [str(SAMPLE_GML)], "OUTPUT": str(tmp_path / "x.gpkg")})
    assert list(tmp_path.iterdir()) == []


def test_export_from_an_edited_layer_keeps_the_edit(plugin, tmp_path):
    """load the CityGML sample, change the class of three wall features and add an
    attribute in QGIS, export the layer (LAYER, no files) to CityGML: read back, those
    surfaces are roofs, every other polygon keeps its class, and the attribute is there."""
    import processing
    from qgis.core import QgsField, QgsVectorLayer
    from qgis.PyQt.QtCore import QVariant

    import citymesh_seg as cms

    gpkg = tmp_path / "sample.gpkg"
    processing.run("citymesh_seg:load", {"INPUT": [str(SAMPLE_GML)], "OUTPUT": str(gpkg)})
    layer = QgsVectorLayer(f"{gpkg}|layername=surfaces", "surfaces", "ogr")
    assert layer.isValid() and layer.featureCount() > 0
    walls = [f for f in layer.getFeatures() if f["class"] == "WallSurface"][:3]
    edited = {f["surface_id"] for f in walls}
    ci = layer.fields().indexOf("class")
    layer.startEditing()
    layer.addAttribute(QgsField("checked_by", QVariant.String))
    layer.updateFields()
    ai = layer.fields().indexOf("checked_by")
    for f in walls:
        layer.changeAttributeValue(f.id(), ci, "RoofSurface")
    for f in layer.getFeatures():
        layer.changeAttributeValue(f.id(), ai, "QGIS")
    assert layer.commitChanges()
    out = tmp_path / "edited.gml"
    res = processing.run("citymesh_seg:export", {"LAYER": layer, "OUTPUT": str(out)})
    assert res["BUILDINGS"] == 15
    back = {m.id: m for m in cms.read(out)}
    orig = {m.id: m for m in cms.read(SAMPLE_GML)}
    n_roof = 0
    for bid, m in orig.items():
        b = back[bid]
        assert b.attributes["attributes"]["checked_by"] == "QGIS"
        want = {}
        for p in m.polygons:
            want[p.truth_surface] = "RoofSurface" if p.truth_surface in edited else p.truth
        got = {p.truth_surface: p.truth for p in b.polygons}
        assert got == want
        n_roof += sum(c == "RoofSurface" for c in got.values())
        assert b.face_areas.sum() == pytest.approx(m.face_areas.sum(), rel=1e-6)
    assert n_roof == sum(p.truth == "RoofSurface" for m in orig.values() for p in m.polygons) + 3
