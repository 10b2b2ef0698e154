"""A graphical model that chains citymesh_seg:load -> citymesh_seg:segment ->
citymesh_seg:export by algorithm id (issue 17): the loaded GeoPackage is a building model
the segment step reads, and its layer is what the export step writes as CityGML."""

from __future__ import annotations

from .conftest import SAMPLE_GML


def test_load_segment_export_model(plugin, tmp_path):
    import processing
    from qgis.core import (
        QgsProcessing,
        QgsProcessingModelAlgorithm,
        QgsProcessingModelChildAlgorithm,
        QgsProcessingModelChildParameterSource,
        QgsProcessingModelOutput,
        QgsProcessingModelParameter,
        QgsProcessingParameterFileDestination,
        QgsProcessingParameterMultipleLayers,
    )

    import citymesh_seg as cms

    src = QgsProcessingModelChildParameterSource
    model = QgsProcessingModelAlgorithm("load segment export", "tests")
    model.addModelParameter(
        QgsProcessingParameterMultipleLayers("models", "models", QgsProcessing.TypeFile),
        QgsProcessingModelParameter("models"),
    )
    load = QgsProcessingModelChildAlgorithm("citymesh_seg:load")
    load.setChildId("load")
    load.addParameterSources("INPUT", [src.fromModelParameter("models")])
    load.addParameterSources("OUTPUT", [src.fromStaticValue(str(tmp_path / "loaded.gpkg"))])
    model.addChildAlgorithm(load)
    seg = QgsProcessingModelChildAlgorithm("citymesh_seg:segment")
    seg.setChildId("segment")
    seg.addParameterSources("INPUT", [src.fromChildOutput("load", "OUTPUT")])
    seg.addParameterSources("METHOD", [src.fromStaticValue(1)])  # planar
    seg.addParameterSources("OUTPUT", [src.fromStaticValue(str(tmp_path / "segments.gpkg"))])
    model.addChildAlgorithm(seg)
    exp = QgsProcessingModelChildAlgorithm("citymesh_seg:export")
    exp.setChildId("export")
    exp.addParameterSources("LAYER", [src.fromChildOutput("segment", "OUTPUT")])
    out = QgsProcessingModelOutput("city", "city")
    out.setChildOutputName("OUTPUT")
    exp.setModelOutputs({"city": out})
    model.addChildAlgorithm(exp)
    model.addModelParameter(
        QgsProcessingParameterFileDestination("export:city", "city", "CityGML (*.gml)"),
        QgsProcessingModelParameter("export:city"),
    )
    assert [model.childAlgorithm(c).algorithmId() for c in ("load", "segment", "export")] == [
        "citymesh_seg:load",
        "citymesh_seg:segment",
        "citymesh_seg:export",
    ]
    city = tmp_path / "city.gml"
    res = processing.run(model, {"models": [str(SAMPLE_GML)], "export:city": str(city)})
    assert res["export:city"] == str(city)
    back = {m.id: m for m in cms.read(city)}
    orig = {m.id: m for m in cms.read(SAMPLE_GML)}
    assert set(back) == set(orig)
    for bid, m in orig.items():  # the same surfaces, classified by the segment step
        assert abs(back[bid].face_areas.sum() - m.face_areas.sum()) < 1e-3 * m.face_areas.sum()
        assert {p.truth for p in back[bid].polygons} >= {"RoofSurface", "WallSurface", "GroundSurface"}
