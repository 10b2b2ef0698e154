"""Point cloud readers (LAS / LAZ, PLY, PCD, XYZ), the LAS / LAZ writer and the point layer,
on the AHN3 tile of Delft with its BGT footprints and the City3D clouds."""

from __future__ import annotations

import csv
import logging
import shutil

import numpy as np
import pytest

from citymesh_seg import io
from citymesh_seg.cloud.result import CLASS_CODES, PointSegmentation
from citymesh_seg.errors import CRSError, InputError
from citymesh_seg.points import BuildingPoints

laspy = pytest.importorskip("laspy")
gpd = pytest.importorskip("geopandas")
o3d = pytest.importorskip("open3d")
shapely = pytest.importorskip("shapely")

N_AHN = 640_510


@pytest.fixture(scope="module")
def ahn(data_dir):
    d = data_dir / "pointcloud" / "ahn3_delft"
    return d / "ahn3_cropped_1.laz", d / "bgt_pand.sqlite"


@pytest.fixture(scope="module")
def las(ahn):
    return laspy.read(ahn[0])


@pytest.fixture(scope="module")
def by_footprints(ahn):
    stream = io.open_stream(ahn[0], crs="EPSG:7415", footprints=ahn[1])
    return list(stream), stream.meta


def _indices(buildings) -> np.ndarray:
    return np.concatenate([b.index for b in buildings])


def test_footprints_split_is_the_class_6_points_in_the_footprints(ahn, las, by_footprints):
    buildings, meta = by_footprints
    assert meta["format"] == "LAS" and meta["version"] == "1.2" and meta["crs"].to_epsg() == 7415
    assert meta["n_points"] == N_AHN and meta["split"] == "footprints" and meta["point_classes"] == (6,)
    idx = _indices(buildings)
    assert len(np.unique(idx)) == len(idx)  # each point in one building
    # independent: geopandas' spatial join of the class 6 points with the footprints
    fp = gpd.read_file(ahn[1])
    c6 = np.flatnonzero(np.asarray(las.classification) == 6)
    pts = gpd.GeoDataFrame(geometry=gpd.points_from_xy(np.asarray(las.x)[c6], np.asarray(las.y)[c6]), crs=fp.crs)
    joined = gpd.sjoin(pts, fp[["gml_id", "geometry"]], predicate="within")
    np.testing.assert_array_equal(np.sort(idx), np.unique(c6[joined.index.to_numpy()]))
    assert len(buildings) == joined["gml_id"].nunique() == 139
    assert {b.id for b in buildings} <= set(fp["gml_id"])


def test_each_building_lies_in_its_bgt_footprint(ahn, las, by_footprints):
    buildings, _ = by_footprints
    fp = gpd.read_file(ahn[1]).set_index("gml_id")
    xyz = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1)
    for b in buildings:
        assert isinstance(b, BuildingPoints) and b.crs.to_epsg() == 7415
        np.testing.assert_array_equal(b.index, np.sort(b.index))
        np.testing.assert_allclose(b.real_points, xyz[b.index], atol=1e-9, rtol=0)
        np.testing.assert_array_equal(b.origin, np.floor(xyz[b.index].min(axis=0)))
        assert shapely.contains_xy(fp.geometry[b.id], *b.real_points[:, :2].T).all()
        assert shapely.contains_xy(b.footprint, *b.points[:, :2].T).all()  # local footprint
        assert (b.point_attributes["classification"] == 6).all()
        np.testing.assert_array_equal(b.point_attributes["intensity"], np.asarray(las.intensity)[b.index])
        assert b.attributes["identificatiebagpnd"] == fp.loc[b.id, "identificatiebagpnd"]
        assert b.attributes["format"] == "LAS" and b.attributes["source_path"] == str(ahn[0].resolve())


def test_footprints_against_a_cloud_without_crs_is_a_crs_error(ahn):
    with pytest.raises(CRSError, match=r"ahn3_cropped_1\.laz.*no CRS.*--crs"):
        list(io.read(ahn[0], footprints=ahn[1]))


def test_dbscan_clusters_are_apart_and_warn_once_about_the_crs(ahn, las, caplog):
    from scipy.spatial import cKDTree

    from citymesh_seg.io.pointcloud.split import DBSCAN_EPS, DBSCAN_MIN_POINTS

    with caplog.at_level(logging.WARNING):
        stream = io.open_stream(ahn[0])
        buildings = list(stream)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "--crs" in warnings[0].getMessage()
    assert stream.meta["split"] == "dbscan" and stream.meta["crs"] is None
    assert [b.id for b in buildings] == [f"ahn3_cropped_1/building{k}" for k in range(1, len(buildings) + 1)]
    assert len(buildings) == 53
    first = [b.index[0] for b in buildings]
    assert first == sorted(first)
    c6 = np.flatnonzero(np.asarray(las.classification) == 6)
    idx = _indices(buildings)
    assert len(np.unique(idx)) == len(idx) and np.isin(idx, c6).all()
    assert len(c6) - len(idx) == 83  # noise
    # DBSCAN's fact: two points within eps in different clusters are not both core points
    xy = np.stack([np.asarray(las.x)[idx], np.asarray(las.y)[idx]], axis=1)
    label = np.repeat(np.arange(len(buildings)), [b.n_points for b in buildings])
    tree = cKDTree(xy)
    core = tree.query_ball_point(xy, DBSCAN_EPS, return_length=True) >= DBSCAN_MIN_POINTS
    pairs = tree.query_pairs(DBSCAN_EPS * 0.999, output_type="ndarray")
    across = pairs[label[pairs[:, 0]] != label[pairs[:, 1]]]
    assert not (core[across[:, 0]] & core[across[:, 1]]).any()


def test_point_source_id_and_no_split(ahn, las):
    psid = np.asarray(las.point_source_id)
    cls = np.asarray(las.classification)
    buildings = list(io.read(ahn[0], crs="EPSG:28992", split="point_source_id"))
    c6 = cls == 6
    assert sorted(b.id for b in buildings) == sorted(f"ahn3_cropped_1/source{v}" for v in np.unique(psid[c6]))
    for b in buildings:
        assert (psid[b.index] == int(b.id.rsplit("source", 1)[1])).all()
    np.testing.assert_array_equal(np.sort(_indices(buildings)), np.flatnonzero(c6))
    (one,) = io.read(ahn[0], crs="EPSG:28992", split="none", point_classes=(2, 6))
    assert one.id == "ahn3_cropped_1"
    np.testing.assert_array_equal(one.index, np.flatnonzero(np.isin(cls, (2, 6))))


def _ply_vertices(path) -> np.ndarray:
    """The vertices of City3D's binary PLY (x y z nx ny nz float, red green blue uchar), parsed here."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    dt = np.dtype([(n, "<f4") for n in ("x", "y", "z", "nx", "ny", "nz")] + [(c, "u1") for c in ("r", "g", "b")])
    return np.frombuffer(data[end:], dtype=dt)


def test_ply_point_clouds_are_read_as_points(data_dir):
    d = data_dir / "pointcloud" / "city3d"
    files = [d / "001.ply", *sorted((d / "building_instances").glob("*.ply"))]
    assert len(files) == 101
    for path in files:
        stream = io.open_stream(path)
        (b,) = stream
        v = _ply_vertices(path)
        assert isinstance(b, BuildingPoints) and b.id == path.stem and stream.meta["format"] == "PLY"
        assert b.crs is None and b.attributes["format"] == "PLY" and b.n_points == len(v)
        np.testing.assert_array_equal(b.real_points, np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64))
        np.testing.assert_allclose(
            b.point_attributes["file_normals"], np.stack([v["nx"], v["ny"], v["nz"]], 1), rtol=0, atol=1e-7
        )
        for name, c in (("red", "r"), ("green", "g"), ("blue", "b")):
            np.testing.assert_array_equal(b.point_attributes[name], v[c])


def test_ply_with_faces_stays_a_mesh_and_with_zero_faces_is_points(tmp_path):
    head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    (tmp_path / "tri.ply").write_text(
        head + "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    )
    (tmp_path / "pts.ply").write_text(
        head + "element face 0\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
    )
    (mesh,) = io.read(tmp_path / "tri.ply")
    assert mesh.n_faces == 1 and not isinstance(mesh, BuildingPoints)
    (pts,) = io.read(tmp_path / "pts.ply", crs="EPSG:28992")
    assert isinstance(pts, BuildingPoints) and pts.n_points == 3 and pts.crs.to_epsg() == 28992


def test_pcd_and_xyz_with_nan_points(data_dir, tmp_path, caplog):
    pc = o3d.io.read_point_cloud(str(data_dir / "pointcloud" / "city3d" / "001.ply"))
    o3d.io.write_point_cloud(str(tmp_path / "a.pcd"), pc)
    stream = io.open_stream(tmp_path / "a.pcd")
    (b,) = stream
    assert stream.meta["format"] == "PCD" and b.n_points == 57379
    np.testing.assert_allclose(b.real_points, np.asarray(pc.points), rtol=0, atol=1e-9)
    (tmp_path / "n.xyz").write_text("10 20 30\n11 nan 31\n12 22 inf\n13 23 33\n")
    with caplog.at_level(logging.WARNING):
        (b,) = io.read(tmp_path / "n.xyz")
    assert "2 of 4 points have non-finite coordinates" in caplog.text
    np.testing.assert_array_equal(b.index, [0, 3])
    np.testing.assert_array_equal(b.real_points, [[10, 20, 30], [13, 23, 33]])


def test_bad_inputs_name_the_file(ahn, tmp_path):
    (tmp_path / "empty.xyz").write_text("")
    with pytest.raises(InputError, match=r"empty\.xyz: has no points"):
        list(io.read(tmp_path / "empty.xyz"))
    cut = tmp_path / "cut.laz"
    data = ahn[0].read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"cut\.laz: cannot be read as LAS / LAZ.*truncated"):
        list(io.read(cut, crs="EPSG:7415"))
    cut.write_bytes(data[:100])
    with pytest.raises(InputError, match=r"cut\.laz: cannot be read"):
        list(io.read(cut))
    with pytest.raises(InputError, match=r"nowhere\.gpkg: footprints file does not exist"):
        list(io.read(ahn[0], crs="EPSG:7415", footprints=tmp_path / "nowhere.gpkg"))
    with pytest.raises(InputError, match=r"ahn3_cropped_1\.laz: has no points of ASPRS class 17 \(its classes: 1, 2"):
        list(io.read(ahn[0], point_classes=17))
    far = gpd.GeoDataFrame(geometry=[shapely.box(0, 0, 10, 10)], crs="EPSG:28992")
    far.to_file(tmp_path / "far.gpkg")
    with pytest.raises(InputError, match=r"none of the 246753 building points lies in any of the 1 footprints"):
        list(io.read(ahn[0], crs="EPSG:28992", footprints=tmp_path / "far.gpkg"))
    with pytest.raises(ValueError, match="split='bogus' is not one of"):
        list(io.read(ahn[0], split="bogus"))


# ------------------------------------------------------------------ writing
def _segmentation(b: BuildingPoints) -> PointSegmentation:
    """Labels chosen here: segment 0 above the building's median height (roof), 1 below
    (wall); every 7th point in no segment."""
    z = b.points[:, 2]
    labels = np.where(z >= np.median(z), 0, 1)
    labels[::7] = -1
    classes = np.where(labels == 0, "RoofSurface", np.where(labels == 1, "WallSurface", ""))
    n = b.n_points
    slope = np.where(labels == 0, 30.0, np.where(labels == 1, 90.0, np.nan))
    return PointSegmentation(b, labels, classes, np.full(n, 0.5), np.tile([0, 0, 1.0], (n, 1)), slope, slope * 2)


def test_las_written_back_has_every_input_point_and_the_labels(ahn, las, by_footprints, tmp_path):
    results = [_segmentation(b) for b in by_footprints[0]]
    for out in (tmp_path / "out.laz", tmp_path / "out.las"):
        assert io.save(results, out) == str(out)
        back = laspy.read(out)
        assert len(back.points) == N_AHN
        assert back.header.point_format.id == las.header.point_format.id and back.header.version == las.header.version
        np.testing.assert_array_equal(back.header.scales, las.header.scales)
        np.testing.assert_array_equal(back.header.offsets, las.header.offsets)
        for dim in las.point_format.dimension_names:  # X, Y, Z integers, classification, ... bit-identical
            np.testing.assert_array_equal(np.asarray(back[dim]), np.asarray(las[dim]), err_msg=dim)
        assert back.header.parse_crs().to_epsg() == 7415  # the input had none, crs= gave it
        seg, cls, num = (np.asarray(back[d]) for d in ("segment", "surface_class", "building"))
        assert seg.dtype == np.int32 and cls.dtype == np.uint8 and num.dtype == np.int32
        inside = np.zeros(N_AHN, bool)
        for k, r in enumerate(results, 1):
            i = r.points.index
            inside[i] = True
            np.testing.assert_array_equal(seg[i], r.labels)
            np.testing.assert_array_equal(cls[i], [CLASS_CODES[c] for c in r.classes])
            assert (num[i] == k).all()
        assert (seg[~inside] == -1).all() and (cls[~inside] == 0).all() and (num[~inside] == 0).all()
        with open(tmp_path / "out.buildings.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        assert [(int(r["number"]), r["building_id"]) for r in rows] == [(k, r.id) for k, r in enumerate(results, 1)]


def test_las_stream_writer_and_refusals(ahn, by_footprints, tmp_path):
    results = [_segmentation(b) for b in by_footprints[0][:5]]
    with io.open_writer(tmp_path / "s.laz") as w:
        w.write(results[:2])
        w.write(results[2:])
    num = np.asarray(laspy.read(tmp_path / "s.laz").building)
    assert np.bincount(num).tolist()[1:] == [r.points.n_points for r in results]
    copy = tmp_path / "copy.laz"
    shutil.copyfile(ahn[0], copy)
    other = [_segmentation(b) for b in io.read(copy, crs="EPSG:7415", split="none")]
    with pytest.raises(InputError, match="several files.*one output per input file"):
        io.save(results + other, tmp_path / "two.laz")
    with pytest.raises(InputError, match="refusing to overwrite the input file"):
        io.save(other, copy)
    assert not (tmp_path / "two.laz").exists() and copy.read_bytes() == ahn[0].read_bytes()
    (tmp_path / "p.xyz").write_text("0 0 0\n1 0 0\n0 1 1\n")
    with pytest.raises(InputError, match=r"building p was not read from a LAS / LAZ file \(XYZ\).*\.gpkg"):
        io.save([_segmentation(b) for b in io.read(tmp_path / "p.xyz")], tmp_path / "p.laz")
    with io.open_writer(tmp_path / "none.las"):
        pass  # no buildings: a valid LAS of no points, and a CSV of the header only
    assert len(laspy.read(tmp_path / "none.las").points) == 0
    assert (tmp_path / "none.buildings.csv").read_text().strip() == "number,building_id,n_points"


def test_point_layer(by_footprints):
    from citymesh_seg.io.pointcloud import point_layer

    results = [_segmentation(b) for b in by_footprints[0][:3]]
    layer = point_layer(results)
    n = sum(r.points.n_points for r in results)
    assert len(layer) == n and layer.crs.to_epsg() == 7415
    assert list(layer.columns) == ["building_id", "segment", "class", "confidence", "slope", "azimuth", "geometry"]
    assert set(layer.geom_type) == {"Point"} and layer.has_z.all()
    xyz = shapely.get_coordinates(layer.geometry.values, include_z=True)
    np.testing.assert_allclose(xyz, np.concatenate([r.points.real_points for r in results]), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(layer["segment"], np.concatenate([r.labels for r in results]))
    assert layer["building_id"].tolist() == [r.id for r in results for _ in range(r.points.n_points)]
    wgs = point_layer(results, to_crs="EPSG:4979")
    assert wgs.crs.to_epsg() == 4979 and 4.3 < wgs.geometry.x.mean() < 4.4 and 51.9 < wgs.geometry.y.mean() < 52.1
    turned = wgs["azimuth"] - layer["azimuth"]
    ok = np.isfinite(turned)
    assert ok.any() and (np.abs(turned[ok]) < 3).all() and (np.abs(turned[ok]) > 0).all()


def test_terrain_points_give_each_building_its_ground_level(data_dir):
    """Ground and water points (ASPRS 2, 9) are kept as context: each BGT building gets
    the median height of those within 3 m of its points (an independent computation)."""
    import laspy
    from scipy.spatial import cKDTree

    las = laspy.read(data_dir / "pointcloud/ahn3_delft/ahn3_cropped_1.laz")
    xyz = np.column_stack([las.x, las.y, las.z])
    ground = xyz[np.isin(np.asarray(las.classification), (2, 9))]
    tree = cKDTree(ground[:, :2])
    opts = {"crs": "EPSG:7415", "footprints": data_dir / "pointcloud/ahn3_delft/bgt_pand.sqlite"}
    blds = list(io.read(data_dir / "pointcloud/ahn3_delft/ahn3_cropped_1.laz", **opts))[:20]
    for b in blds:
        near = sorted({i for js in tree.query_ball_point(b.real_points[:, :2], 3.0) for i in js})
        assert b.attributes["ground_z"] == pytest.approx(float(np.median(ground[near, 2])))
        assert b.attributes["ground_z"] < b.real_points[:, 2].max() - 2.0
