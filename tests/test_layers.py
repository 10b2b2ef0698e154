"""City models as GIS layers and back (issue 17, package side): load_layers,
meshes_from_layer, the GeoPackage reader, GeoPackage layer CRSs."""

from __future__ import annotations

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.errors import NotACityModelError
from citymesh_seg.inputs import expand_paths_found
from citymesh_seg.layers import DERIVED, FROM_FILE, load_layers, meshes_from_layer


def _class_areas(meshes):
    out = {}
    for m in meshes:
        for c in np.unique(m.truth):
            out[c] = out.get(c, 0.0) + float(m.face_areas[np.asarray(m.truth) == c].sum())
    return out


def test_load_layers_and_back_keep_classes_areas_ids(sample_dir, data_dir):
    """The sample GML loaded (its own classes, its surface ids) and read back from the
    layer: the same buildings, classes and areas; the PLATEAU file (geographic EPSG:6697)
    comes back in the same metric CRS and areas as read from the GML."""
    gml = sample_dir / "neighbourhood.gml"
    layers, rep = load_layers([gml])
    g = layers["surfaces"]
    orig = list(cms.read(gml))
    assert rep["buildings"] == 15 and set(g["method"]) == {FROM_FILE}
    assert set(g["surface_id"]) == {s for m in orig for s in np.unique(m.truth_surface) if s}
    back = meshes_from_layer(g)
    assert {m.id for m in back} == {m.id for m in orig}
    for c, a in _class_areas(orig).items():
        assert _class_areas(back)[c] == pytest.approx(a, rel=1e-9)
    pl = data_dir / "citygml/plateau/52397519_bldg_6697_op.gml"
    src = {m.id: m for m in cms.read(pl)}
    again = meshes_from_layer(load_layers([pl])[0]["surfaces"])
    for m in again:
        assert m.crs == src[m.id].crs and m.face_areas.sum() == pytest.approx(src[m.id].face_areas.sum(), rel=1e-6)


def test_derived_classes_and_filters(data_dir):
    """A SketchUp model has no classes: derived, and marked so; the types filter keeps none
    when none is of the type; the extent filter leaves out what it does not meet."""
    dae = data_dir / "collada/sketchup/threejs_building.dae"
    layers, rep = load_layers([dae])
    assert set(layers["surfaces"]["method"]) == {DERIVED}
    assert {"RoofSurface", "WallSurface"} <= set(layers["surfaces"]["class"])
    with pytest.raises(ValueError, match="no building to load"):
        load_layers([dae], types=["BuildingPart"])
    nrw = data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
    meshes = list(cms.read(nrw))
    b = np.array([m.bounds for m in meshes])
    x_mid = float(np.median(b[:, 0, 0]))
    box = (b[:, 0, 0].min() - 1, b[:, 0, 1].min() - 1, x_mid, b[:, 1, 1].max() + 1)
    want = {m.id for m, bb in zip(meshes, b) if bb[0, 0] <= box[2]}
    layers, rep = load_layers([nrw], bbox=box, bbox_crs="EPSG:25832")
    assert set(layers["surfaces"]["building_id"]) == want and rep["outside"] == len(meshes) - len(want)


def test_geopackage_of_surfaces_is_a_building_model(sample_dir, tmp_path):
    """segment's GeoPackage read as buildings (the classes it wrote as truth); a
    GeoPackage without a class column is not a city model; a folder's GeoPackages are
    not read (outputs, footprints), a named one is."""
    from citymesh_seg.cli import main

    out = tmp_path / "seg.gpkg"
    assert main(["segment", str(sample_dir / "neighbourhood.gml"), "-o", str(out), "--method", "planar"]) == 0
    meshes = list(cms.read(out))
    assert len(meshes) == 15 and all(m.attributes["format"] == "GeoPackage" for m in meshes)
    orig = list(cms.read(sample_dir / "neighbourhood.gml"))
    assert sum(m.face_areas.sum() for m in meshes) == pytest.approx(sum(m.face_areas.sum() for m in orig), rel=1e-6)
    assert {p.truth for m in meshes for p in m.polygons} >= {"RoofSurface", "WallSurface", "GroundSurface"}
    assert [p for p, _ in expand_paths_found([tmp_path])] == []
    import geopandas as gpd
    import shapely

    plain = tmp_path / "plain.gpkg"
    gpd.GeoDataFrame({"name": ["a"]}, geometry=[shapely.Point(0, 0)], crs="EPSG:25832").to_file(plain)
    with pytest.raises(NotACityModelError, match="class"):
        list(cms.read(plain))


def test_set_gpkg_crs_as_gdal_writes_it(tmp_path):
    """A layer written in EPSG:6668 gets EPSG:6697 (a code) and a compound CRS without a
    code gets a NONE row with its WKT, as pyogrio / GDAL read it back."""
    import geopandas as gpd
    import pyogrio
    import shapely

    from citymesh_seg.api import set_gpkg_crs

    p = tmp_path / "x.gpkg"
    gpd.GeoDataFrame({"a": [1]}, geometry=[shapely.Point(139.0, 35.0, 1.0)], crs="EPSG:6668").to_file(p)
    assert set_gpkg_crs(p, "EPSG:6697") and pyogrio.read_info(p)["crs"] == "EPSG:6697"
    assert not set_gpkg_crs(p, "EPSG:6697")  # nothing to change
    import pyproj

    compound = pyproj.CRS.from_user_input("EPSG:25832+7837")
    q = tmp_path / "y.gpkg"
    gpd.GeoDataFrame({"a": [1]}, geometry=[shapely.Point(280000.0, 5657000.0, 1.0)], crs="EPSG:25832").to_file(q)
    assert set_gpkg_crs(q, compound)
    assert pyproj.CRS.from_user_input(pyogrio.read_info(q)["crs"]).equals(compound, ignore_axis_order=True)


def test_default_crs_only_for_files_without_one(data_dir, sample_dir, caplog):
    """``default_crs`` (QGIS's project CRS) goes to buildings without a CRS, with one warning
    per file; a file's own CRS stays; a geographic default is refused."""
    import logging

    from citymesh_seg.errors import CRSError

    dae = data_dir / "collada/sketchup/threejs_building.dae"
    with caplog.at_level(logging.WARNING, logger="citymesh_seg"):
        m = next(iter(cms.read(dae, default_crs="EPSG:25832")))
    assert m.crs.to_epsg() == 25832 and sum("the default CRS" in r.getMessage() for r in caplog.records) == 1
    own = next(iter(cms.read(sample_dir / "neighbourhood.gml", default_crs="EPSG:32633")))
    assert own.crs.to_epsg() == 25832
    with pytest.raises(CRSError, match="geographic"):
        next(iter(cms.read(dae, default_crs="EPSG:4326")))


def test_point_cloud_is_loaded_as_points_with_derived_classes(data_dir, sample_dir):
    """A City3D cloud beside the CityGML sample: the surfaces layer of the model and a
    PointZ layer of every point with its derived class (roofs, walls, ground)."""
    ply = data_dir / "pointcloud/city3d/001.ply"
    layers, rep = load_layers([ply, sample_dir / "neighbourhood.gml"], fallback_crs="EPSG:25832")
    pts = layers["points"]
    n = next(iter(cms.read(ply))).points.shape[0]
    assert len(pts) == n and set(pts.geometry.geom_type) == {"Point"} and set(pts["method"]) == {DERIVED}
    assert {"RoofSurface", "WallSurface"} <= set(pts["class"]) and rep["buildings"] == 16
    assert set(layers["surfaces"]["method"]) == {FROM_FILE}
