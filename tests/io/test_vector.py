"""GeoPackage / GeoJSON / FlatGeobuf export of segmentations."""

from __future__ import annotations

import numpy as np
import pyogrio
import pytest
import shapely

import citymesh_seg as cms
from citymesh_seg.classify import classify
from citymesh_seg.errors import InputError
from citymesh_seg.io.vector import COLUMNS
from citymesh_seg.polygons import newell
from citymesh_seg.sample_data import neighbourhood

from .test_vector_classes import _area_3d

gpd = pytest.importorskip("geopandas")


@pytest.fixture(scope="module")
def berlin(data_dir):
    return [classify(m) for m in cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml")]


@pytest.mark.parametrize("suffix", [".gpkg", ".geojson", ".fgb"])
@pytest.mark.parametrize("level", ["segment", "polygon", "face"])
def test_layers_crs_type_and_areas(berlin, tmp_path, suffix, level):
    out = tmp_path / f"b{suffix}"
    cms.save(berlin, out, level=level)
    info = pyogrio.read_info(out)
    assert info["geometry_type"] == "MultiPolygon Z"
    g = gpd.read_file(out)
    assert g.crs.to_epsg() == 25833
    assert set(COLUMNS) <= set(g.columns)
    # one feature per (segment, class), (polygon piece, class) or face; classify() without
    # labels makes one segment per source polygon, some of whose faces have two classes
    expect = {
        "segment": sum(len(set(zip(s.labels, s.classes))) for s in berlin),
        "polygon": sum(len(set(zip(s.mesh.face_polygon, s.labels, s.classes))) for s in berlin),
        "face": sum(s.mesh.n_faces for s in berlin),
    }[level]
    assert len(g) == expect and expect >= (1125 if level != "face" else 4879)
    assert g["surface_id"].is_unique
    # per building the rows sum to the building's area
    per_b = g.groupby("building_id")["area"].sum()
    for s in berlin:
        assert per_b[s.mesh.id] == pytest.approx(s.mesh.face_areas.sum(), rel=1e-9)
    assert set(g["class"]) <= {"RoofSurface", "WallSurface", "GroundSurface", "OuterCeilingSurface"}
    walls = g[(g["class"] == "WallSurface") & (g["area"] > 0)]
    assert (walls["slope"] > 80).all() and walls["azimuth"].between(0, 360).all()
    assert (g["z_min"] <= g["z_max"]).all() and g["z_min"].min() >= 27.5


def test_polygon_level_keeps_ids_and_holes(tmp_path):
    meshes = neighbourhood()
    out = tmp_path / "n.gpkg"
    cms.save([classify(m) for m in meshes], out, level="polygon")
    g = gpd.read_file(out)
    ids = {p.id for m in meshes for p in m.polygons}
    assert set(g["polygon_id"]) == ids
    # a polygon written whole keeps its gml:id as surface_id
    whole = g[~g.duplicated("polygon_id", keep=False)]
    assert len(whole) > 100 and (whole["surface_id"] == whole["polygon_id"]).all()
    holed = [p.id for m in meshes for p in m.polygons if len(p.rings) > 1]
    assert holed
    for pid in holed:
        geom = g.loc[g["polygon_id"] == pid, "geometry"]
        assert sum(len(p.interiors) for mp in geom for p in mp.geoms) >= 1


def test_polygon_split_only_where_labels_disagree(data_dir, tmp_path):
    m = next(cms.read(data_dir / "citygml/fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml"))
    # split every polygon's triangles into two labels by x of the centroid
    x = m.face_centroids[:, 0]
    labels = (x > np.median(x)).astype(np.int64)
    seg = classify(m, labels)
    out = tmp_path / "split.gpkg"
    cms.save([seg], out, level="polygon")
    g = gpd.read_file(out)
    n_pieces = len({(p, s, c) for p, s, c in zip(m.face_polygon, labels, seg.classes)})
    assert len(g) == n_pieces > len(m.polygons)
    assert g["surface_id"].is_unique
    # the pieces of a polygon add up to the polygon; a split polygon's pieces are named
    # <polygon id>/segment<k>
    for pid, rows in g.groupby("polygon_id"):
        poly = next(p for p in m.polygons if p.id == pid)
        assert rows["area"].sum() == pytest.approx(poly.area, rel=1e-6)
        if len(rows) > 1:
            assert set(rows["surface_id"]) == {f"{pid}/segment{k}" for k in rows["segment"]}
        else:
            assert rows["surface_id"].iloc[0] == pid
    # the pieces of these plane polygons are the unions of their triangles: one polygon each,
    # of the triangles' area
    assert (g.geometry.apply(lambda mp: len(mp.geoms)) == 1).all()
    np.testing.assert_allclose(_area_3d(g.geometry.values), g["area"], rtol=1e-9)
    # ... and face the way the polygon does (ring orientation = outward normal)
    by_id = {p.id: p for p in m.polygons}
    for pid, geom in zip(g["polygon_id"], g.geometry):
        ring = np.asarray(geom.geoms[0].exterior.coords)
        assert newell(ring - ring[0]) @ newell(by_id[pid].rings[0]) > 0, pid


def test_pieces_of_a_polygon_out_of_plane_keep_their_vertices(data_dir, tmp_path):
    """A Lyon roof polygon is 2.3 cm out of plane: split into its two triangles, the pieces
    keep the file's 3D points (not flattened onto the polygon's plane) and their area."""
    m = next(cms.read(data_dir / "citygml/lyon/LYON_1ER_BATI_2015_small_house.gml"))
    poly = m.polygons[0]
    assert poly.planarity > 0.02 and (m.face_polygon == 0).sum() == 2
    seg = classify(m, np.arange(m.n_faces))  # every triangle its own segment
    out = tmp_path / "lyon.gpkg"
    cms.save([seg], out, level="polygon")
    g = gpd.read_file(out)
    rows = g[g["polygon_id"] == poly.id]
    assert len(rows) == 2
    np.testing.assert_allclose(_area_3d(rows.geometry.values), rows["area"], rtol=1e-9)
    pts = shapely.get_coordinates(rows.geometry.values, include_z=True)
    real = m.vertices[m.faces[m.face_polygon == 0]].reshape(-1, 3) + m.origin
    d = np.linalg.norm(pts[:, None, :] - real[None, :, :], axis=2).min(axis=1)
    assert d.max() < 1e-6
    for geom in rows.geometry:
        ring = np.asarray(geom.geoms[0].exterior.coords)
        assert newell(ring - ring[0]) @ newell(poly.rings[0]) > 0


def test_geographic_input_written_back_in_its_crs_or_to_crs(data_dir, tmp_path):
    segs = [classify(m) for m in cms.read(data_dir / "citygml/plateau/52397519_bldg_6697_op.gml", lod=2)]
    a = tmp_path / "p.gpkg"
    cms.save(segs, a)
    g = gpd.read_file(a)
    assert g.crs.to_epsg() == 6697
    b0 = g.total_bounds
    assert 139.7 < b0[0] < 139.75 and 35.2 < b0[1] < 35.3
    b = tmp_path / "p_utm.gpkg"
    cms.save(segs, b, to_crs="EPSG:6691")
    h = gpd.read_file(b)
    assert h.crs.to_epsg() == 6691
    # azimuth relative to the output CRS's north: true north vs UTM grid north differ by the
    # meridian convergence (about 0.7° here), never more
    d = (g["azimuth"] - h["azimuth"] + 180) % 360 - 180
    ok = d.notna()
    assert ok.any() and (d[ok].abs() < 1.5).all() and (d[ok].abs() > 0.1).mean() > 0.9


def test_never_overwrites_input(data_dir, tmp_path):
    import shutil

    src = tmp_path / "in.gpkg"
    shutil.copy(data_dir / "citygml/sig3d/v2/Building_LOD2-EPSG25832.gml", tmp_path / "x.gml")
    m = next(cms.read(tmp_path / "x.gml"))
    seg = classify(m)
    with pytest.raises(InputError, match="overwrite"):
        cms.save([seg], tmp_path / "x.gml")
    assert (tmp_path / "x.gml").read_bytes() == (data_dir / "citygml/sig3d/v2/Building_LOD2-EPSG25832.gml").read_bytes()
    cms.save([seg], src)
    assert src.exists() and not list(tmp_path.glob(".*part*"))


def test_one_layer_one_crs_for_buildings_from_two_crs(data_dir, sample_dir, tmp_path):
    """Sample (EPSG:25832) and Berlin (EPSG:25833) in one layer: all in the first one's CRS."""
    a = [classify(m) for m in cms.read(sample_dir / "neighbourhood.gml")][:2]
    b = [classify(m) for m in cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml")][:2]
    out = tmp_path / "mixed.gpkg"
    cms.save(a + b, out)
    g = gpd.read_file(out)
    assert g.crs.to_epsg() == 25832
    berlin = g[g["building_id"] == b[0].mesh.id].to_crs(25833).total_bounds
    lo = b[0].mesh.bounds[0]
    assert abs(berlin[0] - lo[0]) < 0.01 and abs(berlin[1] - lo[1]) < 0.01


def test_polygon_level_planar_on_berlin(data_dir, tmp_path):
    from citymesh_seg.pipeline import segment_mesh

    segs = [
        segment_mesh(m, "planar") for m in cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml")
    ]
    out = tmp_path / "p.gpkg"
    cms.save(segs, out, level="polygon")
    g = gpd.read_file(out)
    assert g["area"].sum() == pytest.approx(sum(s.mesh.face_areas.sum() for s in segs), rel=1e-9)


def test_a_mesh_as_read_is_a_layer_with_the_files_classes(data_dir, tmp_path):
    """save() of plain BuildingMesh objects (not segmented) to a GIS format: one feature
    per source polygon with the class the file gave it, areas per class as read."""
    import numpy as np
    import pyogrio

    import citymesh_seg as cms

    meshes = list(cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"))
    out = tmp_path / "asread.gpkg"
    cms.save(meshes, out, level="polygon")
    cms.save(meshes[0], tmp_path / "one.geojson")  # a single mesh too
    g = pyogrio.read_dataframe(out)
    assert len(g) == sum(len(m.polygons) for m in meshes)
    want = {}
    for m in meshes:
        for c in np.unique(m.truth):
            want[c] = want.get(c, 0.0) + float(m.face_areas[m.truth == c].sum())
    got = g.groupby("class")["area"].sum().to_dict()
    assert got.keys() == want.keys() and all(abs(got[c] - a) <= 1e-6 * a for c, a in want.items())
    assert set(g["method"]) == {"none (as read)"}


def test_segment_layer_is_the_segmentations_parts(data_dir):
    """The segment level writes ``Segmentation.parts`` (planar segments, a class per face:
    some segments are two features); to_crs turns only the azimuth, by the meridian
    convergence (UTM 33 grid north vs true north in Berlin: about -1.3°)."""
    import pyproj

    from citymesh_seg.io.vector import to_geodataframe

    meshes = list(cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"))[:8]
    segs = [cms.segment_mesh(m, "planar", per="face") for m in meshes]
    g = to_geodataframe(segs)
    assert len(g) > sum(s.n_segments for s in segs)
    for col in ("segment", "class", "area", "slope", "azimuth", "confidence", "z_min", "z_max"):
        parts = np.concatenate([s.parts[col] for s in segs])
        np.testing.assert_array_equal(g[col].to_numpy(parts.dtype if col != "class" else object), parts)
    w = to_geodataframe(segs, to_crs="EPSG:4326")
    for col in ("segment", "class", "area", "slope", "confidence"):
        assert g[col].equals(w[col])
    c = g.geometry.centroid
    lon, lat = pyproj.Transformer.from_crs(g.crs, "EPSG:4326", always_xy=True).transform(c.x, c.y)
    gamma = pyproj.Proj(meshes[0].crs).get_factors(lon, lat).meridian_convergence
    turn = (w["azimuth"] - g["azimuth"] + 180) % 360 - 180
    ok = turn.notna()
    # the geodesic azimuth on the ellipsoid: the convergence to 1e-4° (a planar
    # lon * cos(lat) approximation was up to 0.07° off)
    assert ok.sum() > 50 and np.all(np.abs(turn[ok] - gamma[ok]) < 1e-4) and np.all(gamma < -1.0)


def test_an_invalid_union_of_a_split_polygon_is_mended(data_dir, tmp_path, monkeypatch):
    """The triangles of each split polygon piece are unioned in the polygon's plane;
    only an invalid union is mended with buffer(0) (a valid one it would only
    reorder). GEOS's unions of the shared files are all valid, so here every union
    gets a spike (invalid: the ring goes out and back along its first edge): the
    layer must come out as it does without them."""
    import shapely

    from citymesh_seg.io import vector_geometry

    meshes = list(cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"))[:25]
    results = [cms.segment_mesh(m, random_state=0) for m in meshes]  # the default method
    plain = tmp_path / "plain.gpkg"
    cms.save(results, plain)

    unions = vector_geometry._unions
    spiked = []

    def with_spikes(tris, piece, bounds):
        out = unions(tris, piece, bounds)
        for i, g in enumerate(out):
            if g is not None and shapely.get_type_id(g) == shapely.GeometryType.POLYGON:
                c = np.asarray(g.exterior.coords)
                spike = c[0] - 0.5 * (c[1] - c[0])
                out[i] = shapely.Polygon(np.vstack([c[:1], [spike], c]), g.interiors)
                assert not out[i].is_valid
                spiked.append(i)
        return out

    monkeypatch.setattr(vector_geometry, "_unions", with_spikes)
    mended = tmp_path / "mended.gpkg"
    cms.save(results, mended)
    assert len(spiked) > 50  # the default's segments split many of the tile's polygons
    a, b = pyogrio.read_dataframe(plain), pyogrio.read_dataframe(mended)
    assert a.drop(columns="geometry").equals(b.drop(columns="geometry"))
    ga, gb = np.asarray(a.geometry.values), np.asarray(b.geometry.values)
    assert shapely.equals_exact(shapely.normalize(ga), shapely.normalize(gb), 1e-9).all()
