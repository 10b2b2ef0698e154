"""citymesh_seg:load through processing.run: a city model's own surfaces as layers."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import SAMPLE_GML, SHARED

NRW = SHARED / "data" / "citygml" / "nrw" / "LoD2_32_280_5657_1_NW.gml"
DAE = SHARED / "data" / "collada" / "sketchup" / "threejs_building.dae"  # no semantics, no CRS


def run(params):
    import processing

    return processing.run("citymesh_seg:load", params)


def test_extent_in_another_crs_keeps_the_buildings_it_meets(plugin, tmp_path):
    """An extent given in WGS 84 around the west half of the NRW tile (in UTM): the layer
    holds exactly the buildings whose bounds meet it, with their own classes and areas."""
    import pyogrio
    from pyproj import Transformer

    import citymesh_seg as cms

    meshes = list(cms.read(NRW))
    b = np.array([m.bounds for m in meshes])  # (n, 2, 3) real UTM
    x_mid = float(np.median(b[:, 0, 0]))
    x0, y0 = b[:, 0, 0].min() - 5, b[:, 0, 1].min() - 5
    y1 = b[:, 1, 1].max() + 5
    to_wgs = Transformer.from_crs("EPSG:25832", "EPSG:4326", always_xy=True)
    lon0, lat0, lon1, lat1 = to_wgs.transform_bounds(x0, y0, x_mid, y1)
    back = Transformer.from_crs("EPSG:4326", "EPSG:25832", always_xy=True)
    bx0, by0, bx1, by1 = back.transform_bounds(lon0, lat0, lon1, lat1, densify_pts=21)
    meets = (b[:, 0, 0] <= bx1) & (b[:, 1, 0] >= bx0) & (b[:, 0, 1] <= by1) & (b[:, 1, 1] >= by0)
    want = {m.id for m, keep in zip(meshes, meets) if keep}
    assert 0 < len(want) < len(meshes)
    out = tmp_path / "nrw.gpkg"
    res = run({"INPUT": [str(NRW)], "EXTENT": f"{lon0},{lon1},{lat0},{lat1} [EPSG:4326]", "OUTPUT": str(out)})
    assert res["BUILDINGS"] == len(want) and res["OUTSIDE"] == len(meshes) - len(want)
    g = pyogrio.read_dataframe(out, layer="surfaces")
    assert set(g["building_id"]) == want and set(g["method"]) == {"file"}
    by_id = {m.id: m for m in meshes}
    for bid, rows in g.groupby("building_id"):
        m = by_id[bid]
        for c, a in rows.groupby("class")["area"].sum().items():
            assert a == pytest.approx(m.face_areas[np.asarray(m.truth) == c].sum(), rel=1e-6)
    assert "roofType" in g.columns and "measuredHeight" in g.columns  # the buildings' own attributes


def test_split_and_types_and_derived_classes(plugin, tmp_path):
    """The CityGML sample and a SketchUp model (no classes, no CRS: read in INPUT_CRS) in
    one run, split by type and LoD: the GML's own surfaces (file) and the model's derived
    classes, each layer loaded on completion."""
    import processing
    import pyogrio
    from qgis.core import QgsProcessingContext, QgsProject

    out = tmp_path / "two.gpkg"
    ctx = QgsProcessingContext()
    ctx.setProject(QgsProject.instance())
    res = processing.run(
        "citymesh_seg:load",
        {"INPUT": [str(SAMPLE_GML), str(DAE)], "SPLIT": True, "INPUT_CRS": "EPSG:25832", "OUTPUT": str(out)},
        context=ctx,
    )
    names = sorted(pyogrio.list_layers(out)[:, 0])
    assert names == ["Building_lod2", "Building_lodx"] and len(res["LAYERS"]) == 2
    gml = pyogrio.read_dataframe(out, layer="Building_lod2")
    dae = pyogrio.read_dataframe(out, layer="Building_lodx")
    assert set(gml["method"]) == {"file"} and set(dae["method"]) == {"derived (classify)"}
    assert set(dae["class"]) >= {"RoofSurface", "WallSurface", "GroundSurface"}
    assert res["BUILDINGS"] == 16 and len(ctx.layersToLoadOnCompletion()) == 2
    # only BuildingParts: none in these files
    with pytest.raises(Exception, match="no building to load"):
        run({"INPUT": [str(SAMPLE_GML)], "TYPES": [1], "OUTPUT": str(tmp_path / "none.gpkg")})
    assert not (tmp_path / "none.gpkg").exists()


def test_point_cloud_gives_a_point_layer(plugin, tmp_path):
    """A City3D cloud (no CRS: INPUT_CRS) loads as a PointZ layer of every point, its
    derived class per point; the class style (fills) is left to polygon layers."""
    from qgis.core import QgsVectorLayer, QgsWkbTypes

    import citymesh_seg as cms

    ply = SHARED / "data" / "pointcloud" / "city3d" / "001.ply"
    out = tmp_path / "cloud.gpkg"
    res = run({"INPUT": [str(ply)], "INPUT_CRS": "EPSG:25832", "OUTPUT": str(out)})
    layer = QgsVectorLayer(f"{out}|layername=points", "p", "ogr")
    assert layer.isValid() and QgsWkbTypes.geometryType(layer.wkbType()) == QgsWkbTypes.PointGeometry
    assert layer.featureCount() == next(iter(cms.read(ply))).points.shape[0] and res["BUILDINGS"] == 1
    assert layer.crs().authid() == "EPSG:25832"
