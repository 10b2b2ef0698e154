"""GIS layers from every reader, their CRS, layer names, GeoPackage version and RFC 7946 GeoJSON."""

from __future__ import annotations

import json
import logging
import sqlite3

import numpy as np
import pyogrio
import pyproj
import pytest
import shapely

import citymesh_seg as cms
from citymesh_seg.classify import classify
from citymesh_seg.cli import main
from citymesh_seg.io.vector import to_geodataframe

SUFFIXES = [".gpkg", ".geojson", ".fgb"]
GPKG_APPLICATION_ID = 0x47504B47  # "GPKG"


def _epsg(info) -> int | None:
    return None if info["crs"] is None else pyproj.CRS(info["crs"]).to_epsg()


def _real_bounds(meshes):
    pts = np.concatenate([m.real_vertices for m in meshes])
    return pts.min(axis=0), pts.max(axis=0)


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_collada_cli_writes_every_gis_format_in_the_utm_zone(sample_dir, tmp_path, suffix, capsys):
    """`citymesh-seg segment neighbourhood.dae -o x.gpkg` failed with CRSError (WKT1_GDAL): the
    metric CRS of a geolocated model is a 3D UTM without EPSG code."""
    src = sample_dir / "neighbourhood.dae"
    out = tmp_path / f"x{suffix}"
    assert main(["segment", str(src), "-o", str(out)]) == 0
    info = pyogrio.read_info(out)
    assert _epsg(info) == 32632 and info["geometry_type"] == "MultiPolygon Z" and info["features"] > 15
    g = pyogrio.read_dataframe(out)
    assert g.crs.to_epsg() == 32632
    # x, y are the UTM coordinates of the model and Z its ellipsoidal height, unchanged
    meshes = list(cms.read(src))
    lo, hi = _real_bounds(meshes)
    pts = shapely.get_coordinates(g.geometry.values, include_z=True)
    np.testing.assert_allclose(pts.min(axis=0), lo, atol=1e-6)
    np.testing.assert_allclose(pts.max(axis=0), hi, atol=1e-6)
    assert 500 < lo[2] < 501  # the model's altitude (500.48 m above the ellipsoid)


def _reader_samples(sample_dir, data_dir):
    return {
        "CityGML": (sample_dir / "neighbourhood.gml", 25832),
        "CityJSON": (sample_dir / "neighbourhood.city.json", 25832),
        "Collada": (sample_dir / "neighbourhood.dae", 32632),
        "KML": (data_dir / "collada/kml-samples/macky-normal.kml", 32613),
        "Mesh": (data_dir / "psb/off/1.off", None),
    }


@pytest.mark.parametrize("reader", ["CityGML", "CityJSON", "Collada", "KML", "Mesh"])
def test_every_reader_sample_through_every_gis_writer(sample_dir, data_dir, tmp_path, reader, caplog):
    path, epsg = _reader_samples(sample_dir, data_dir)[reader]
    logging.disable(logging.WARNING)  # "no CRS in the file" for the mesh
    try:
        segs = [classify(m) for m in cms.read(path)]
    finally:
        logging.disable(logging.NOTSET)
    lo, hi = _real_bounds([s.mesh for s in segs])
    for suffix in SUFFIXES:
        out = tmp_path / f"{reader}{suffix}"
        with caplog.at_level(logging.WARNING, logger="citymesh_seg.io.vector"):
            cms.save(segs, out, level="polygon")
        assert ("written without a CRS" in caplog.text) == (epsg is None)
        caplog.clear()
        info = pyogrio.read_info(out)
        # GeoJSON cannot say "no CRS": GDAL reads a GeoJSON without crs member as WGS 84
        assert _epsg(info) == (4979 if epsg is None and suffix == ".geojson" else epsg), (reader, suffix)
        assert info["features"] >= sum(len(s.mesh.polygons) for s in segs)
        g = pyogrio.read_dataframe(out)
        assert g["area"].sum() == pytest.approx(sum(s.mesh.face_areas.sum() for s in segs), rel=1e-9)
        pts = shapely.get_coordinates(g.geometry.values, include_z=True)
        np.testing.assert_allclose(pts.min(axis=0), lo, atol=1e-6)
        np.testing.assert_allclose(pts.max(axis=0), hi, atol=1e-6)


@pytest.fixture(scope="module")
def segs(sample_dir):
    return [classify(m) for m in cms.read(sample_dir / "neighbourhood.gml")]


@pytest.mark.parametrize("suffix", [".geojson", ".fgb"])
def test_geojson_and_flatgeobuf_layers_named_after_the_file(segs, tmp_path, suffix):
    out = tmp_path / f"my roofs{suffix}"
    cms.save(segs, out)
    assert pyogrio.list_layers(out).tolist() == [["my roofs", "MultiPolygon Z"]]
    assert not list(tmp_path.glob(".*part*"))
    cms.save(segs, out, layer="segments")
    assert pyogrio.list_layers(out)[0][0] == "segments"


def _gpkg_header(path):
    with sqlite3.connect(path) as con:
        return (con.execute("PRAGMA application_id").fetchone()[0], con.execute("PRAGMA user_version").fetchone()[0])


def test_geopackage_is_version_1_3_unless_asked(segs, tmp_path):
    out = tmp_path / "n.gpkg"
    cms.save(segs, out)
    assert _gpkg_header(out) == (GPKG_APPLICATION_ID, 10300)
    assert pyogrio.list_layers(out).tolist() == [["segments", "MultiPolygon Z"]]
    assert pyogrio.read_info(out)["features"] == len(to_geodataframe(segs))
    for version, user_version in (("1.4", 10400), ("1.2", 10200)):
        cms.save(segs, out, gpkg_version=version)
        assert _gpkg_header(out) == (GPKG_APPLICATION_ID, user_version)
    with pytest.raises(ValueError, match="gpkg_version='2.0'"):
        cms.save(segs, tmp_path / "bad.gpkg", gpkg_version="2.0")
    assert not (tmp_path / "bad.gpkg").exists() and not list(tmp_path.glob(".*part*"))


@pytest.mark.parametrize("to_crs", ["EPSG:4326", "OGC:CRS84", "EPSG:4979"])
def test_geojson_in_wgs84_is_rfc7946_and_keeps_every_point(data_dir, tmp_path, to_crs):
    """RFC 7946: no crs member, exteriors counter-clockwise in plan view. GDAL's default 7
    decimals would snap-round every geometry with GEOS and reshape a fifth of the walls:
    every point of every feature must come back."""
    segs = [classify(m) for m in cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml")]
    out = tmp_path / "b.geojson"
    cms.save(segs, out, level="polygon", to_crs=to_crs)
    doc = json.loads(out.read_text())
    assert "crs" not in doc and doc["name"] == "b"
    crs = pyproj.CRS(pyogrio.read_info(out)["crs"])
    assert crs.to_2d().equals(pyproj.CRS("OGC:CRS84"), ignore_axis_order=True)
    back = pyogrio.read_dataframe(out)
    ref = to_geodataframe(segs, level="polygon", to_crs=to_crs)
    assert len(back) == len(ref)
    for a, b in zip(back.geometry, ref.geometry):
        pa = shapely.get_coordinates(a, include_z=True)
        pb = shapely.get_coordinates(b, include_z=True)
        assert len(pa) == len(pb)
        assert np.abs(np.sort(pa, axis=0) - np.sort(pb, axis=0)).max() < 1e-9
    # plan-view winding of RFC 7946: every exterior that is a proper polygon in plan view
    # (not a wall seen edge-on) is counter-clockwise
    ext = shapely.get_exterior_ring(shapely.get_parts(back.geometry.values))
    plan = shapely.polygons(shapely.force_2d(ext))
    seen = (shapely.area(plan) > 1e-14) & shapely.is_valid(plan)
    assert seen.sum() > 100 and shapely.is_ccw(ext[seen]).all()


@pytest.mark.parametrize(
    "source, epsg",
    [
        ("citygml/berlin/berlin_open_data_sample_data.citygml", 25833),
        ("citygml/plateau/52397519_bldg_6697_op.gml", 6697),
    ],
)
def test_geojson_in_other_crs_keeps_the_crs_member(data_dir, tmp_path, source, epsg):
    segs = [classify(m) for m in cms.read(data_dir / source)]
    out = tmp_path / "o.geojson"
    cms.save(segs, out)
    doc = json.loads(out.read_text())
    assert doc["crs"]["properties"]["name"] == f"urn:ogc:def:crs:EPSG::{epsg}"
    assert _epsg(pyogrio.read_info(out)) == epsg
    # full precision (not RFC 7946's 7 decimals)
    ref = to_geodataframe(segs)
    np.testing.assert_allclose(
        shapely.get_coordinates(pyogrio.read_dataframe(out).geometry.values, include_z=True),
        shapely.get_coordinates(ref.geometry.values, include_z=True),
        rtol=0,
        atol=1e-9,
    )
