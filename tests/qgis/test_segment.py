"""citymesh_seg:segment through processing.run on real files: the layer QGIS gets."""

from __future__ import annotations

import math
from collections import Counter

import pytest
from qgis.core import (
    QgsApplication,
    QgsCategorizedSymbolRenderer,
    QgsProcessingException,
    QgsProject,
    QgsVectorLayer,
    QgsWkbTypes,
)

from .conftest import SAMPLE_GML

FIELDS = [
    "building_id",
    "surface_id",
    "segment",
    "class",
    "confidence",
    "area",
    "slope",
    "azimuth",
    "z_min",
    "z_max",
    "method",
    "type",
    "parent_id",
    "lod",
    "polygon_id",
    "roof_type",
    "roof_type_code",
]


@pytest.fixture(scope="module")
def package_frames():
    """What the package itself makes of the inputs (same method, seed, level): the reference."""
    from citymesh_seg.api import segment_files, to_layer

    cache = {}

    def get(path, level="segment", **kw):
        key = (str(path), level, tuple(sorted(kw.items())))
        if key not in cache:
            results, failures = segment_files([path], random_state=0, **kw)  # the default: kmeans++, preset=building
            assert not failures
            cache[key] = to_layer(results, level=level)
        return cache[key]

    return get


def run_segment(params, feedback=None, context=None):
    import processing

    return processing.run("citymesh_seg:segment", params, feedback=feedback, context=context)


def check_layer(path, gdf, crs):
    layer = QgsVectorLayer(str(path), "segments", "ogr")
    assert layer.isValid()
    assert layer.wkbType() == QgsWkbTypes.MultiPolygonZ
    assert layer.crs().authid() == crs
    assert [f.name() for f in layer.fields() if f.name() != "fid"] == FIELDS
    assert layer.featureCount() == len(gdf)
    feats = list(layer.getFeatures())
    assert Counter(f["class"] for f in feats) == Counter(gdf["class"])
    assert Counter(f["building_id"] for f in feats) == Counter(gdf["building_id"])
    assert math.isclose(sum(f["area"] for f in feats), float(gdf["area"].sum()), rel_tol=1e-9)
    zs = [v.z() for f in feats for v in f.geometry().vertices()]
    assert math.isclose(min(zs), float(gdf["z_min"].min()), abs_tol=1e-6)
    assert math.isclose(max(zs), float(gdf["z_max"].max()), abs_tol=1e-6)
    # azimuth is NULL where the package has NaN (horizontal surfaces), a number elsewhere
    nulls = [f for f in feats if is_null(f["azimuth"])]
    assert len(nulls) == int(gdf["azimuth"].isna().sum())
    assert all(isinstance(f["azimuth"], float) and 0 <= f["azimuth"] < 360 for f in feats if f not in nulls)
    assert all(f["method"] == "kmeans++" for f in feats)
    return layer, feats


def is_null(v) -> bool:
    from qgis.PyQt.QtCore import QVariant

    return v is None or (isinstance(v, QVariant) and v.isNull())


def test_sample_gml_to_geopackage(plugin, tmp_path, package_frames, feedback):
    out = tmp_path / "segments.gpkg"
    res = run_segment({"INPUT": [str(SAMPLE_GML)], "OUTPUT": str(out)}, feedback=feedback)
    assert res["OUTPUT"] == str(out) and out.is_file()
    assert res["BUILDINGS"] == 15 and res["FAILED"] == 0
    gdf = package_frames(SAMPLE_GML)
    assert res["FEATURES"] == len(gdf)
    layer, feats = check_layer(out, gdf, "EPSG:25832")
    assert {"RoofSurface", "WallSurface", "GroundSurface"} <= {f["class"] for f in feats}
    assert feedback.progress() == 100


def test_berlin_citygml(plugin, tmp_path, berlin, package_frames):
    out = tmp_path / "berlin.gpkg"
    res = run_segment({"INPUT": [str(berlin)], "OUTPUT": str(out)})
    gdf = package_frames(berlin)
    assert res["BUILDINGS"] == gdf["building_id"].nunique()
    layer, feats = check_layer(out, gdf, "EPSG:25833")
    assert {"RoofSurface", "WallSurface", "GroundSurface"} <= {f["class"] for f in feats}


@pytest.mark.parametrize("level", [1, 2])
def test_levels(plugin, tmp_path, package_frames, level):
    name = ["segment", "polygon", "face"][level]
    out = tmp_path / f"{name}.gpkg"
    res = run_segment({"INPUT": [str(SAMPLE_GML)], "LEVEL": level, "OUTPUT": str(out)})
    check_layer(out, package_frames(SAMPLE_GML, name), "EPSG:25832")
    assert res["FEATURES"] == len(package_frames(SAMPLE_GML, name))


def test_k_target_crs_and_two_files_in_two_crs(plugin, tmp_path, berlin, package_frames):
    """K=3 segments at most per building; both files into one WGS 84 layer."""
    out = tmp_path / "both.gpkg"
    res = run_segment({"INPUT": [str(SAMPLE_GML), str(berlin)], "K": 3, "TARGET_CRS": "EPSG:4326", "OUTPUT": str(out)})
    layer = QgsVectorLayer(str(out), "both", "ogr")
    assert layer.isValid() and layer.crs().authid() == "EPSG:4326"
    n = len(package_frames(SAMPLE_GML, k=3)) + len(package_frames(berlin, k=3))
    assert layer.featureCount() == n == res["FEATURES"]
    # at most 3 segments per building (a segment with several classes is one feature per class)
    segments = {(f["building_id"], f["segment"]) for f in layer.getFeatures()}
    per_building = Counter(b for b, _ in segments)
    assert max(per_building.values()) <= 3
    ext = layer.extent()  # Hesse-ish (sample) to Berlin, in degrees
    assert 5 < ext.xMinimum() < ext.xMaximum() < 15 and 47 < ext.yMinimum() < ext.yMaximum() < 55


def test_memory_output_loaded_with_class_style(plugin, package_frames):
    """Loaded into the project (as the dialog does), the layer gets the class style, 2D and 3D."""
    import processing

    from citymesh_seg.api import CLASS_COLORS

    res = processing.runAndLoadResults(
        "citymesh_seg:segment", {"INPUT": [str(SAMPLE_GML)], "OUTPUT": "TEMPORARY_OUTPUT"}
    )
    layer = QgsProject.instance().mapLayer(res["OUTPUT"])
    try:
        assert isinstance(layer, QgsVectorLayer) and layer.isValid()
        assert layer.wkbType() == QgsWkbTypes.MultiPolygonZ
        assert layer.featureCount() == len(package_frames(SAMPLE_GML))
        r = layer.renderer()
        assert isinstance(r, QgsCategorizedSymbolRenderer) and r.classAttribute() == "class"
        colors = {c.value(): c.symbol().color().name() for c in r.categories()}
        for name, col in CLASS_COLORS.items():
            assert colors[name] == col, name
        assert colors["RoofSurface"] == "#d7301f" and colors["WallSurface"] == "#d9d9d9"
        assert colors["GroundSurface"] == "#525252" and colors["OuterCeilingSurface"] == "#fd8d3c"
        assert any(c.value() in (None, "") for c in r.categories()), "an 'all other values' category"
        assert r.orderByEnabled() and r.orderBy().list()[0].expression().expression() == "z_max"
        try:
            from qgis._3d import QgsRuleBased3DRenderer
        except ImportError:
            pytest.skip("QGIS without its 3D module: 2D style only")
        r3 = layer.renderer3D()
        assert isinstance(r3, QgsRuleBased3DRenderer)
        rules = {c.description(): c for c in r3.rootRule().children()}
        assert rules["Roof"].filterExpression() == "\"class\" = 'RoofSurface'"
        assert rules["other"].isElse()
    finally:
        QgsProject.instance().removeMapLayer(res["OUTPUT"])


def test_errors_are_processing_exceptions_with_the_package_message(plugin, tmp_path):
    out = tmp_path / "none.gpkg"
    missing = tmp_path / "nothere.gml"
    with pytest.raises(QgsProcessingException) as err:
        run_segment({"INPUT": [str(missing)], "OUTPUT": str(out)})
    assert f"{missing}: no such file" in str(err.value)
    assert not out.exists()
    bad = tmp_path / "bad.gml"
    bad.write_text("<CityModel><oops")
    with pytest.raises(QgsProcessingException) as err:
        run_segment({"INPUT": [str(bad)], "OUTPUT": str(out)})
    assert str(bad) in str(err.value)
    with pytest.raises(QgsProcessingException) as err:
        run_segment({"INPUT": [str(SAMPLE_GML)], "K": 100000, "OUTPUT": str(out)})
    assert "exceeds" in str(err.value)
    assert not out.exists()


def test_a_bad_file_is_reported_and_the_others_go_on(plugin, tmp_path, feedback, package_frames):
    out = tmp_path / "some.gpkg"
    bad = tmp_path / "bad.city.json"
    bad.write_text("{not json")
    errors = []
    feedback.reportError = lambda msg, fatal=False: errors.append(msg)
    res = run_segment({"INPUT": [str(bad), str(SAMPLE_GML)], "OUTPUT": str(out)}, feedback=feedback)
    assert res["FAILED"] == 1 and res["BUILDINGS"] == 15
    assert len(errors) == 1 and str(bad) in errors[0]
    assert QgsVectorLayer(str(out), "x", "ogr").featureCount() == len(package_frames(SAMPLE_GML))


def test_runs_in_a_background_task(plugin, tmp_path):
    """What the dialog does: the algorithm runs in a QgsProcessingAlgRunnerTask (not on the GUI thread)."""
    from qgis.core import QgsProcessingAlgRunnerTask, QgsProcessingContext, QgsProcessingFeedback

    alg = QgsApplication.processingRegistry().algorithmById("citymesh_seg:segment")
    assert not (alg.flags() & alg.FlagNoThreading)
    out = tmp_path / "task.gpkg"
    context, fb = QgsProcessingContext(), QgsProcessingFeedback()
    task = QgsProcessingAlgRunnerTask(alg, {"INPUT": [str(SAMPLE_GML)], "OUTPUT": str(out)}, context, fb)
    done = {}
    task.executed.connect(lambda ok, results: done.update(ok=ok, results=results))
    QgsApplication.taskManager().addTask(task)
    import time

    t0 = time.time()
    while "ok" not in done and time.time() - t0 < 120:
        QgsApplication.processEvents()
        time.sleep(0.02)
    assert done.get("ok"), done
    assert done["results"]["OUTPUT"] == str(out) and out.is_file()


def test_polygon_level_with_sliver_pieces(plugin, tmp_path, berlin):
    methods = __import__("citymesh_seg.api", fromlist=["available_methods"]).available_methods()
    res = run_segment(
        {"INPUT": [str(berlin)], "METHOD": methods.index("planar"), "LEVEL": 1, "OUTPUT": str(tmp_path / "p.gpkg")}
    )
    assert res["FEATURES"] > 0


def test_footprint_view_shows_roofs_on_top(plugin):
    """Rendered from above with the class style, the buildings look like their roofs:
    roofs are drawn last (order by z_max), walls (vertical) and ground stay underneath.
    (Polygon level: each feature one class. A segment-level feature can mix roof and
    wall faces, and then shows the class of its majority.)"""
    import processing
    from qgis.core import QgsMapRendererCustomPainterJob, QgsMapSettings
    from qgis.PyQt.QtCore import QSize
    from qgis.PyQt.QtGui import QColor, QImage, QPainter

    res = processing.runAndLoadResults(
        "citymesh_seg:segment", {"INPUT": [str(SAMPLE_GML)], "LEVEL": 1, "OUTPUT": "TEMPORARY_OUTPUT"}
    )
    layer = QgsProject.instance().mapLayer(res["OUTPUT"])
    try:
        settings = QgsMapSettings()
        settings.setLayers([layer])
        settings.setDestinationCrs(layer.crs())
        settings.setOutputSize(QSize(400, 400))
        settings.setExtent(layer.extent().buffered(2.0))
        settings.setBackgroundColor(QColor(255, 255, 255))
        image = QImage(QSize(400, 400), QImage.Format_ARGB32)
        image.fill(QColor(255, 255, 255))
        painter = QPainter(image)
        job = QgsMapRendererCustomPainterJob(settings, painter)
        job.start()
        job.waitForFinished()
        painter.end()
        roof, dark, drawn = 0, 0, 0
        for x in range(0, 400, 2):
            for y in range(0, 400, 2):
                c = QColor(image.pixel(x, y))
                if (c.red(), c.green(), c.blue()) == (255, 255, 255):
                    continue
                drawn += 1
                if c.red() > 150 and c.green() < 120 and c.blue() < 120:
                    roof += 1
                elif max(c.red(), c.green(), c.blue()) < 110:
                    dark += 1
        assert drawn > 1000
        assert roof / drawn > 0.7, (roof, dark, drawn)  # seen from above: roofs
        assert dark / drawn < 0.1, (roof, dark, drawn)  # ground hidden under the roofs
    finally:
        QgsProject.instance().removeMapLayer(res["OUTPUT"])


def test_lod(plugin, tmp_path, package_frames):
    out = tmp_path / "lod2.gpkg"
    res = run_segment({"INPUT": [str(SAMPLE_GML)], "LOD": "2", "OUTPUT": str(out)})
    assert res["FEATURES"] == len(package_frames(SAMPLE_GML))
    with pytest.raises(QgsProcessingException, match="the inputs hold none at LoD 1"):
        run_segment({"INPUT": [str(SAMPLE_GML)], "LOD": "1", "OUTPUT": str(tmp_path / "lod1.gpkg")})
    cityjson = SAMPLE_GML.with_suffix(".city.json")
    with pytest.raises(QgsProcessingException, match="the inputs hold none at LoD 2.2"):
        run_segment({"INPUT": [str(cityjson)], "LOD": "2.2", "OUTPUT": str(tmp_path / "lod22.gpkg")})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lod2.gpkg"]


def test_in_a_processing_model(plugin, tmp_path, package_frames):
    """The algorithm as a step of a graphical model (model builder)."""
    import processing
    from qgis.core import (
        QgsProcessing,
        QgsProcessingModelAlgorithm,
        QgsProcessingModelChildAlgorithm,
        QgsProcessingModelChildParameterSource,
        QgsProcessingModelOutput,
        QgsProcessingModelParameter,
        QgsProcessingParameterFeatureSink,
        QgsProcessingParameterMultipleLayers,
    )

    model = QgsProcessingModelAlgorithm("segment then buffer", "tests")
    model.addModelParameter(
        QgsProcessingParameterMultipleLayers("models", "models", QgsProcessing.TypeFile),
        QgsProcessingModelParameter("models"),
    )
    seg = QgsProcessingModelChildAlgorithm("citymesh_seg:segment")
    seg.setChildId("segment")
    seg.addParameterSources("INPUT", [QgsProcessingModelChildParameterSource.fromModelParameter("models")])
    seg.addParameterSources("LEVEL", [QgsProcessingModelChildParameterSource.fromStaticValue(1)])
    model.addChildAlgorithm(seg)
    count = QgsProcessingModelChildAlgorithm("native:buffer")
    count.setChildId("buffer")
    count.addParameterSources("INPUT", [QgsProcessingModelChildParameterSource.fromChildOutput("segment", "OUTPUT")])
    count.addParameterSources("DISTANCE", [QgsProcessingModelChildParameterSource.fromStaticValue(0.0)])
    out = QgsProcessingModelOutput("buffered", "buffered")
    out.setChildOutputName("OUTPUT")
    count.setModelOutputs({"buffered": out})
    model.addChildAlgorithm(count)
    model.addModelParameter(
        QgsProcessingParameterFeatureSink("buffer:buffered", "buffered"), QgsProcessingModelParameter("buffer:buffered")
    )
    path = tmp_path / "buffered.gpkg"
    res = processing.run(model, {"models": [str(SAMPLE_GML)], "buffer:buffered": str(path)})
    layer = QgsVectorLayer(res["buffer:buffered"], "b", "ogr")
    assert layer.isValid() and layer.featureCount() == len(package_frames(SAMPLE_GML, "polygon"))


def test_every_registered_method_runs_in_qgis(plugin, tmp_path):
    """Each method of the registry (the METHOD enum) on one building, in QGIS's Python
    (numpy < 2, QGIS's GEOS/PROJ): their own dependencies (pyamg, ...) work there too."""
    import citymesh_seg as cms
    from citymesh_seg.api import available_methods

    one = tmp_path / "one.gml"
    cms.save([next(iter(cms.read(str(SAMPLE_GML))))], str(one))
    for i, method in enumerate(available_methods()):
        out = tmp_path / f"{i}.gpkg"
        res = run_segment({"INPUT": [str(one)], "METHOD": i, "OUTPUT": str(out)})
        assert res["BUILDINGS"] == 1 and res["FEATURES"] >= 1, method
        assert {f["method"] for f in QgsVectorLayer(str(out), "m", "ogr").getFeatures()} == {method}


def test_preset_parameter_runs_the_building_or_the_paper_preset(plugin, tmp_path):
    """PRESET (advanced; default building): kmeans++ by default gives the package's default
    (preset=building: every segment one surface, so the voted class of each segment is that
    of every face); PRESET=paper gives the package's ``--method kmeans++`` (K = 5)."""
    from citymesh_seg.api import segment_files, to_layer
    from citymesh_seg_qgis.algorithms.base import PRESETS

    assert PRESETS.index("paper") == 1
    alg = QgsApplication.processingRegistry().algorithmById("citymesh_seg:segment")
    text = alg.parameterDefinition("PRESET").help()
    assert "building (default)" in text and "K = 5" in text
    assert "building preset" in alg.parameterDefinition("METHOD").help()
    got = {}
    for preset in (None, 1):
        out = tmp_path / f"p{preset}.gpkg"
        params = {"INPUT": [str(SAMPLE_GML)], "OUTPUT": str(out)}
        if preset is not None:
            params["PRESET"] = preset
        run_segment(params)
        layer = QgsVectorLayer(str(out), "p", "ogr")
        got[preset] = sorted((f["building_id"], f["segment"], f["class"]) for f in layer.getFeatures())
    for preset, kw in ((None, {}), (1, {"method": "kmeans++"})):
        results, _ = segment_files([SAMPLE_GML], random_state=0, **kw)
        gdf = to_layer(results)
        assert got[preset] == sorted(zip(gdf["building_id"], gdf["segment"], gdf["class"]))
    assert len(got[None]) > len(got[1])  # K twice the planar regions instead of 5


def test_jobs_give_the_layer_of_one_process(plugin, tmp_path, berlin):
    """JOBS=2 runs the files in worker processes started by QGIS's Python: the same layer."""
    layers = {}
    for jobs in (1, 2):
        out = tmp_path / f"j{jobs}.gpkg"
        res = run_segment({"INPUT": [str(SAMPLE_GML), str(berlin)], "JOBS": jobs, "OUTPUT": str(out)})
        assert res["BUILDINGS"] == 15 + 61 and res["FAILED"] == 0
        layer = QgsVectorLayer(str(out), "segments", "ogr")
        layers[jobs] = [
            (f["surface_id"], f["class"], round(f["area"], 9), f.geometry().asWkt(6)) for f in layer.getFeatures()
        ]
    assert len(layers[1]) > 100 and layers[1] == layers[2]


def test_point_cloud_gives_its_facets(plugin, tmp_path):
    """A building's point cloud (City3D PLY, local coordinates) through the algorithm:
    its roof facets and walls as MultiPolygonZ, the figures the package computes."""
    from citymesh_seg.api import segment_files, to_layer

    from .conftest import SHARED

    ply = SHARED / "data" / "pointcloud" / "city3d" / "001.ply"
    out = tmp_path / "cloud.gpkg"
    res = run_segment({"INPUT": [str(ply)], "OUTPUT": str(out)})
    assert res["BUILDINGS"] == 1 and res["FAILED"] == 0
    results, failures = segment_files([ply], random_state=0)
    assert not failures
    gdf = to_layer(results, level="segment")
    layer = QgsVectorLayer(str(out), "cloud", "ogr")
    assert layer.isValid() and layer.wkbType() == QgsWkbTypes.MultiPolygonZ
    feats = list(layer.getFeatures())
    assert len(feats) == len(gdf) and {"RoofSurface", "WallSurface"} <= {f["class"] for f in feats}
    assert math.isclose(sum(f["area"] for f in feats), float(gdf["area"].sum()), rel_tol=1e-9)
    for f in feats:  # a roof facet's slope is that of a roof, a wall's within 10 degrees of vertical
        assert (f["slope"] > 80) == (f["class"] == "WallSurface")


def test_lidar_tile_split_by_footprints(plugin, tmp_path):
    """The AHN3 LAZ (no CRS in its header) with INPUT_CRS and the BGT FOOTPRINTS: one
    building per footprint with points, in EPSG:7415, the package's features."""
    import pyogrio

    from citymesh_seg.api import save, segment_files, to_layer

    from .conftest import SHARED

    d = SHARED / "data" / "pointcloud" / "ahn3_delft"
    out = tmp_path / "ahn.gpkg"
    params = {
        "INPUT": [str(d / "ahn3_cropped_1.laz")],
        "INPUT_CRS": "EPSG:7415",
        "FOOTPRINTS": str(d / "bgt_pand.sqlite"),
        "JOBS": 1,
        "OUTPUT": str(out),
    }
    res = run_segment(params)
    assert res["BUILDINGS"] == 139 and res["FAILED"] == 0
    footprints = {"footprints": str(d / "bgt_pand.sqlite")}
    results, _ = segment_files([d / "ahn3_cropped_1.laz"], crs="EPSG:7415", reader_options=footprints)
    gdf = to_layer(results)
    layer = QgsVectorLayer(str(out), "ahn", "ogr")
    # the CRS the CLI writes for the same input (EPSG:7415 itself, not QGIS's horizontal EPSG:28992)
    cli = tmp_path / "cli.gpkg"
    save(results, cli)
    assert layer.isValid() and layer.crs().authid() == pyogrio.read_info(cli)["crs"] == "EPSG:7415"
    feats = list(layer.getFeatures())
    assert len(feats) == len(gdf) and len({f["building_id"] for f in feats}) == 139
    assert math.isclose(sum(f["area"] for f in feats), float(gdf["area"].sum()), rel_tol=1e-9)


@pytest.mark.parametrize("name", ["plateau/52397519_bldg_6697_op.gml", "nrw/LoD2_32_280_5657_1_NW.gml"])
def test_output_crs_is_the_cli_one(plugin, tmp_path, name):
    """The segment layer's CRS equals what `citymesh-seg segment` writes for the same
    input: PLATEAU's compound EPSG:6697 (QGIS 3.22's writer alone gave EPSG:6668), NRW's
    EPSG:25832 + DHHN2016 as the CLI names it."""
    import pyogrio

    from citymesh_seg.cli import main

    from .conftest import SHARED

    src = SHARED / "data" / "citygml" / name
    cli_out, qgis_out = tmp_path / "cli.gpkg", tmp_path / "qgis.gpkg"
    assert main(["segment", str(src), "-o", str(cli_out), "--method", "planar"]) == 0
    run_segment({"INPUT": [str(src)], "METHOD": 1, "OUTPUT": str(qgis_out)})
    want = pyogrio.read_info(cli_out)["crs"]
    assert pyogrio.read_info(qgis_out)["crs"] == want
    cli_layer = QgsVectorLayer(str(cli_out), "c", "ogr")
    layer = QgsVectorLayer(str(qgis_out), "q", "ogr")
    assert layer.crs() == cli_layer.crs() and layer.crs().isValid()


def test_attributes_skip_missing_and_citygml_version(plugin, tmp_path):
    """ATTRIBUTES adds the input's attributes after the package's columns, with the
    package's values and types; SKIP_MISSING reads a KML whose linked model is missing;
    export's VERSION=1 writes CityGML 3.0."""
    from qgis.PyQt.QtCore import QVariant

    from citymesh_seg.api import segment_files, to_layer

    from .conftest import SHARED

    nrw = SHARED / "data" / "citygml" / "nrw" / "LoD2_32_280_5657_1_NW.gml"
    out = tmp_path / "attrs.gpkg"
    run_segment({"INPUT": [str(nrw)], "METHOD": 1, "ATTRIBUTES": True, "OUTPUT": str(out)})
    layer = QgsVectorLayer(str(out), "a", "ogr")
    names = [f.name() for f in layer.fields() if f.name() != "fid"]
    results, _ = segment_files([nrw], "planar")
    gdf = to_layer(results, attributes=True)
    assert names == [c for c in gdf.columns if c != "geometry"] and "measuredHeight" in names
    got = sorted((f["building_id"], f["segment"], f["class"], f["measuredHeight"]) for f in layer.getFeatures())
    assert got == sorted(zip(gdf["building_id"], gdf["segment"], gdf["class"], gdf["measuredHeight"]))
    assert layer.fields().field("measuredHeight").type() == QVariant.Double

    kml = SHARED / "data" / "collada" / "kml-samples" / "shared-textures" / "shared-textures.kml"
    with pytest.raises(QgsProcessingException, match="wall"):
        run_segment({"INPUT": [str(kml)], "OUTPUT": str(tmp_path / "k0.gpkg")})
    res = run_segment({"INPUT": [str(kml)], "SKIP_MISSING": True, "OUTPUT": str(tmp_path / "k1.gpkg")})
    assert res["BUILDINGS"] >= 1

    import processing

    gml3 = tmp_path / "v3.gml"
    processing.run("citymesh_seg:export", {"INPUT": [str(SAMPLE_GML)], "VERSION": 1, "OUTPUT": str(gml3)})
    assert "http://www.opengis.net/citygml/3.0" in gml3.read_text()[:3000]
