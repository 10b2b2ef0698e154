"""Every CLI option in the GUI: the methods' own parameters generated from the registry,
the METHOD order pinned, a help text on every parameter (issue 17)."""

from __future__ import annotations

import pytest
from qgis.core import QgsApplication, QgsProcessingParameterDefinition, QgsVectorLayer

from .conftest import SAMPLE_GML

ALGS = ("segment", "export", "compare", "generalize", "load")


def test_method_order_is_pinned_and_new_methods_are_appended(plugin):
    """Saved models store METHOD's index: the four methods keep 0..3, a method registered
    later comes after them whatever its name."""
    from citymesh_seg.segment import SEGMENTERS, register
    from citymesh_seg.segment.base import Segmenter
    from citymesh_seg_qgis.algorithms.base import methods

    assert methods() == ("kmeans++", "planar", "sharp-vertex", "spectral")

    @register("aaa-first-by-name")
    class Dummy(Segmenter):
        parameters: dict = {}

        def _fit(self, mesh, progress):  # pragma: no cover - never run
            raise NotImplementedError

    try:
        assert methods() == ("kmeans++", "planar", "sharp-vertex", "spectral", "aaa-first-by-name")
    finally:
        del SEGMENTERS["aaa-first-by-name"]


def test_every_declared_method_parameter_is_an_advanced_parameter_with_help(plugin):
    from citymesh_seg.api import available_methods, method_parameters
    from citymesh_seg_qgis.algorithms.base import param_name

    alg = QgsApplication.processingRegistry().algorithmById("citymesh_seg:segment")
    n = 0
    for method in available_methods():
        for d in method_parameters(method):
            p = alg.parameterDefinition(param_name(method, d["name"]))
            assert p is not None, (method, d["name"])
            assert p.flags() & QgsProcessingParameterDefinition.FlagAdvanced
            assert p.flags() & QgsProcessingParameterDefinition.FlagOptional
            assert d["help"] in p.help() and f"--param {d['name']}=" in p.help()
            n += 1
    assert n >= 30  # kmeans++ 7, planar 5, spectral 10, sharp-vertex 9


@pytest.mark.parametrize("alg_id", ALGS)
def test_every_parameter_has_a_help_text(plugin, alg_id):
    alg = QgsApplication.processingRegistry().algorithmById(f"citymesh_seg:{alg_id}")
    missing = [p.name() for p in alg.parameterDefinitions() if not p.help() and not p.isDestination()]
    assert missing == [] and len(alg.shortHelpString()) > 200


def test_a_method_parameter_reaches_the_method(plugin, tmp_path):
    """METHOD=planar with PLANAR__ANGLE_TOL=30 and PLANAR__RELATIVE=True gives the
    package's segment_files(method="planar", angle_tol=30, relative=True) layer, which
    differs from the default planar's."""
    import processing

    from citymesh_seg.api import segment_files, to_layer
    from citymesh_seg_qgis.algorithms.base import methods

    got = {}
    for name, extra in (("default", {}), ("tuned", {"PLANAR__ANGLE_TOL": 30.0, "PLANAR__RELATIVE": 1})):
        out = tmp_path / f"{name}.gpkg"
        params = {"INPUT": [str(SAMPLE_GML)], "METHOD": methods().index("planar"), "OUTPUT": str(out), **extra}
        processing.run("citymesh_seg:segment", params)
        layer = QgsVectorLayer(str(out), name, "ogr")
        got[name] = sorted((f["building_id"], f["segment"], f["class"]) for f in layer.getFeatures())
    results, _ = segment_files([SAMPLE_GML], "planar", angle_tol=30.0, relative=True)
    gdf = to_layer(results)
    assert got["tuned"] == sorted(zip(gdf["building_id"], gdf["segment"], gdf["class"]))
    assert got["tuned"] != got["default"]


@pytest.mark.parametrize("alg", ["segment", "load"])
def test_files_without_crs_take_the_project_crs(plugin, tmp_path, alg):
    """A SketchUp model without CRS and an empty INPUT_CRS: read in the project's CRS (the
    log says so); INPUT_CRS given wins over it."""
    import processing
    from qgis.core import QgsCoordinateReferenceSystem, QgsProcessingContext, QgsProcessingFeedback, QgsProject

    from .conftest import SHARED

    dae = SHARED / "data" / "collada" / "sketchup" / "threejs_building.dae"
    project = QgsProject.instance()
    before = project.crs()
    project.setCrs(QgsCoordinateReferenceSystem("EPSG:25832"))
    try:
        for given, want in ((None, "EPSG:25832"), ("EPSG:32633", "EPSG:32633")):
            out = tmp_path / f"{alg}_{want[5:]}.gpkg"
            ctx = QgsProcessingContext()
            ctx.setProject(project)
            params = {"INPUT": [str(dae)], "OUTPUT": str(out)}
            if given:
                params["INPUT_CRS"] = given
            processing.run(f"citymesh_seg:{alg}", params, context=ctx, feedback=QgsProcessingFeedback())
            uri = str(out) if alg == "segment" else f"{out}|layername=surfaces"
            layer = QgsVectorLayer(uri, "x", "ogr")
            assert layer.isValid() and layer.crs().authid() == want
    finally:
        project.setCrs(before)
