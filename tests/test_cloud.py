"""Point clouds: regions, classes and facets on labelled clouds sampled from real LoD2
buildings, and the whole command on the AHN3 tile with the BGT footprints."""

from __future__ import annotations

import pickle

import numpy as np
import pyogrio
import pytest
import shapely

import citymesh_seg as cms
from citymesh_seg import batch
from citymesh_seg.cli import LEVELS, main
from citymesh_seg.cloud import CLASS_CODES, segment_points
from citymesh_seg.cloud.planes import fit_planes
from citymesh_seg.cloud.sample import sample_mesh
from citymesh_seg.points import BuildingPoints

pytest.importorskip("open3d")

NRW = "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
AHN = "pointcloud/ahn3_delft/ahn3_cropped_1.laz"
BGT = "pointcloud/ahn3_delft/bgt_pand.sqlite"
CLASSES = ("RoofSurface", "WallSurface", "GroundSurface")


@pytest.fixture(scope="module")
def nrw_meshes(data_dir):
    return [m for m in cms.read(data_dir / NRW) if m.truth is not None][:25]


@pytest.fixture(scope="module")
def sampled(nrw_meshes):
    """(mesh, cloud, result) at 10 points/m2 with 2 cm noise, walls sampled fully."""
    out = []
    for i, m in enumerate(nrw_meshes):
        pc = sample_mesh(m, 10.0, 0.02, 1.0, rng=i)
        out.append((m, pc, segment_points(pc.without_truth())))
    return out


def test_points_accuracy_on_sampled_lod2_buildings(sampled):
    """Per-point roof / wall / ground accuracy over 25 NRW buildings (10 points/m2, 2 cm
    noise): the benchmark measures 0.99 on the full grid; the wrong points are the
    ones within noise of an edge between two classes."""
    right = total = 0
    for _, pc, res in sampled:
        known = np.isin(pc.truth, CLASSES)
        right += int((res.classes[known] == pc.truth[known]).sum())
        total += int(known.sum())
    assert total > 50_000
    assert right / total >= 0.98


def test_every_point_on_a_near_vertical_plane_is_a_wall(sampled):
    for _, _, res in sampled:
        steep = res.slope > 88.0
        assert steep.any()
        assert (res.classes[steep] == "WallSurface").all()
        flat_high = (res.slope < 60.0) & (res.classes != "GroundSurface")
        assert (res.classes[flat_high] == "RoofSurface").all()


def test_segment_planes_are_least_squares_fits(sampled):
    """Each segment's slope is that of the least-squares plane of its points, and its
    points lie within the region-growing distance (15 cm) of it."""
    _, pc, res = sampled[0]
    seg = res.labels
    planes = fit_planes(pc.points, seg, int(seg.max()) + 1)
    slope = np.degrees(np.arccos(np.clip(np.abs(planes.normal[:, 2]), 0, 1)))
    has = seg >= 0
    assert np.allclose(res.slope[has], slope[seg[has]], atol=1e-6)
    d = np.abs(np.einsum("ij,ij->i", pc.points[has], planes.normal[seg[has]]) - planes.offset[seg[has]])
    assert d.max() < 0.15


def test_roof_slopes_match_the_source_surfaces(sampled):
    ok = total = 0
    for _, pc, res in sampled:
        roof = pc.truth == "RoofSurface"
        tn = pc.point_attributes["truth_normal"][roof]
        src = np.degrees(np.arccos(np.clip(np.abs(tn[:, 2]), 0, 1)))
        ok += int((np.abs(res.slope[roof] - src) <= 2.0).sum())
        total += int(roof.sum())
    assert ok / total >= 0.95


def test_facet_areas_follow_the_source_surfaces(sampled):
    """The facets' area per class is within 10 % of the sampled mesh's over the 25
    buildings, and every facet polygon lies in its plane (1 mm)."""
    for cls in CLASSES:
        truth = sum(float(m.face_areas[m.truth == cls].sum()) for m, _, _ in sampled)
        got = sum(res.class_areas().get(cls, 0.0) for _, _, res in sampled)
        assert abs(got - truth) <= 0.10 * truth, cls
    for _, _, res in sampled:
        assert all(p.planarity < 1e-3 for p in res.facets.mesh.polygons)


def test_kmeans_segments_with_the_planar_classes(sampled):
    """kmeans++ (the paper's K = 5) gives K-means segments; classes, slopes and facet
    areas come from the same planar regions as planar's."""
    _, pc, planar = sampled[1]
    km = segment_points(pc.without_truth(), "kmeans++", random_state=0)
    assert len(np.unique(km.labels)) == 5
    assert (km.classes == planar.classes).all()
    assert np.allclose(km.slope, planar.slope, equal_nan=True)
    assert km.class_areas() == pytest.approx(planar.class_areas())


def test_points_and_results_pickle_to_equal_read_only_objects(sampled):
    _, pc, res = sampled[0]
    back = pickle.loads(pickle.dumps(res))
    assert isinstance(back.points, BuildingPoints)
    for name in ("labels", "classes", "confidence", "slope"):
        a, b = getattr(res, name), getattr(back, name)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f") and not b.flags.writeable
    assert np.array_equal(back.points.points, pc.points) and not back.points.points.flags.writeable
    assert not back.points.point_attributes["truth_normal"].flags.writeable
    assert np.array_equal(back.facets.labels, res.facets.labels)


@pytest.mark.parametrize(
    ("points", "message"),
    [
        (np.zeros((1, 3)), "1 points: at least 3"),
        (np.column_stack([np.arange(50.0), np.zeros(50), np.zeros(50)]), None),
    ],
)
def test_one_point_and_collinear_points(points, message):
    cloud = BuildingPoints("b", points)
    if message:
        with pytest.raises(ValueError, match=message):
            segment_points(cloud)
        return
    res = segment_points(cloud)  # a line has no plane: no segment, no facet
    assert (res.labels == -1).all() and res.facets is None and np.isnan(res.slope).all()


def test_unknown_methods_are_refused():
    cloud = BuildingPoints("b", np.random.default_rng(0).random((100, 3)))
    with pytest.raises(ValueError, match="does not take point clouds; use one of planar, kmeans"):
        segment_points(cloud, "watershed")


@pytest.mark.parametrize("method", ["spectral", "sharp-vertex"])
def test_mesh_methods_run_on_the_meshed_points(sampled, method):
    """spectral and sharp-vertex segment the ball-pivoting surface through the points:
    every point gets a segment, and the classes are the planar regions' as for kmeans++."""
    from citymesh_seg.cloud.surface import reconstruct

    _, pc, planar = sampled[1]
    mesh = reconstruct(pc)
    assert np.array_equal(mesh.vertices, pc.points) and mesh.n_faces > pc.n_points
    res = segment_points(pc.without_truth(), method, random_state=0)
    assert (res.labels >= 0).all() and len(np.unique(res.labels)) >= 2
    assert (res.classes == planar.classes).all()


def test_cli_levels_are_the_writers():
    from citymesh_seg.io.vector_columns import LEVELS as WRITER_LEVELS

    assert tuple(LEVELS) == WRITER_LEVELS


@pytest.fixture(scope="module")
def ahn_outputs(data_dir, tmp_path_factory):
    """The command on the AHN3 tile with the BGT footprints: planar facets (GPKG), and with
    the default method the points (GPKG, --level point) and the LAZ written back."""
    out = tmp_path_factory.mktemp("ahn")
    args = [str(data_dir / AHN), "--crs", "EPSG:7415", "--footprints", str(data_dir / BGT), "--jobs", "1"]
    runs = (
        ("facets.gpkg", ["--method", "planar"]),
        ("points.gpkg", ["--level", "point"]),
        ("out.laz", []),
        ("facets.gml", ["--method", "planar"]),
        ("facets.city.json", ["--method", "planar"]),
    )
    for name, extra in runs:
        assert main(["segment", *args, "-o", str(out / name), *extra]) == 0
    return out


def test_ahn3_facets_layer(data_dir, ahn_outputs):
    """Planar roof facets of the BGT buildings: in the input CRS, inside their footprint
    (1 cm), their areas the polygons' own (shapely in plan, / cos(slope) in the plane)."""
    import geopandas as gpd

    facets = pyogrio.read_dataframe(ahn_outputs / "facets.gpkg")
    assert facets.crs.to_epsg() == 7415
    assert len(facets.building_id.unique()) == 139
    roofs = facets[facets["class"] == "RoofSurface"]
    assert len(roofs) >= 139 and (roofs["slope"] < 90 - 10).all()
    bgt = gpd.read_file(data_dir / BGT).set_index("gml_id")
    for bid, grp in roofs.groupby("building_id"):
        fp = bgt.loc[bid].geometry.buffer(0.01)
        assert shapely.covered_by(shapely.force_2d(grp.geometry.values), fp).all(), bid
    plan = shapely.area(shapely.force_2d(roofs.geometry.values))
    assert np.allclose(plan / np.cos(np.radians(roofs["slope"])), roofs["area"], rtol=1e-3)


def test_ahn3_point_layer_and_laz(data_dir, ahn_outputs):
    """The point layer and the LAZ tell the same classes; every input point is in the
    LAZ with its ASPRS class untouched."""
    import laspy

    pts = pyogrio.read_dataframe(ahn_outputs / "points.gpkg")
    assert len(pts) == 61_046 and set(pts.geometry.geom_type) == {"Point"}
    src, las = laspy.read(data_dir / AHN), laspy.read(ahn_outputs / "out.laz")
    assert len(las.points) == len(src.points)
    assert np.array_equal(np.asarray(las.classification), np.asarray(src.classification))
    code = np.asarray(las.surface_class)
    assert (code > 0).sum() == len(pts)
    assert set(np.unique(code[code > 0])) <= set(CLASS_CODES.values())
    # the same classes in both outputs (per class count)
    names = {v: k for k, v in CLASS_CODES.items()}
    las_counts = {names[c]: int((code == c).sum()) for c in np.unique(code[code > 0])}
    assert las_counts == pts["class"].value_counts().to_dict()
    assert (np.asarray(las.classification)[code > 0] == 6).all()


def test_pool_equals_in_process_on_clouds(data_dir):
    plys = sorted((data_dir / "pointcloud/city3d/building_instances").glob("*.ply"))[:4]
    job = batch.Job(method="planar")
    one = [r for c in batch.run(plys, job, jobs=1) for r in c.results]
    two = [r for c in batch.run(plys, job, jobs=2) for r in c.results]
    assert len(one) == len(two) == 4
    for a, b in zip(one, two):
        assert np.array_equal(a.labels, b.labels) and np.array_equal(a.classes, b.classes)


def test_ahn3_facets_as_citygml_and_cityjson(ahn_outputs, citygml_schemas):
    """The facets as city models: CityGML valid against the official schema, and both
    read back with the facets' classes and areas (the GeoPackage's)."""
    from lxml import etree

    doc = etree.parse(str(ahn_outputs / "facets.gml"))
    assert citygml_schemas["2.0"].validate(doc), citygml_schemas["2.0"].error_log
    layer = pyogrio.read_dataframe(ahn_outputs / "facets.gpkg")
    want = layer.groupby("class")["area"].sum()
    for name in ("facets.gml", "facets.city.json"):
        meshes = list(cms.read(ahn_outputs / name))
        assert len({m.id for m in meshes}) == 139
        for cls, area in want.items():
            got = sum(float(m.face_areas[m.truth == cls].sum()) for m in meshes)
            assert got == pytest.approx(area, rel=1e-4), (name, cls)  # coordinates written to the mm


def test_info_counts_the_buildings_points(data_dir):
    from citymesh_seg.info import file_info, format_info

    info = file_info(data_dir / AHN, crs="EPSG:7415", footprints=data_dir / BGT)
    assert (info["buildings"], info["points"], info["format"]) == (139, 61_046, "LAS")
    assert str(info["crs"]["epsg"]) == "7415" and "points     61046" in format_info(info)


def test_a_large_cloud_is_handed_on_in_parts(data_dir, monkeypatch):
    """In this process a chunk of many points comes in parts (bounded memory), with the
    results of the whole chunk, in order, and the caches dropped from the results."""
    job = batch.Job(method="planar", reader_options={"crs": "EPSG:7415", "footprints": str(data_dir / BGT)})
    whole = [r for c in batch.run([data_dir / AHN], job, resume=None, jobs=1, chunk_bytes=1 << 40) for r in c.results]
    monkeypatch.setattr(batch, "PART_ELEMENTS", 10_000)
    parts = list(batch.run([data_dir / AHN], job, jobs=1))
    assert len(parts) >= 6 and {p.chunk.index for p in parts} == {0}
    assert sum(p.n_buildings for p in parts) == 139
    got = [r for p in parts for r in p.results]
    assert [r.id for r in got] == [r.id for r in whole]
    assert all(np.array_equal(a.labels, b.labels) for a, b in zip(got, whole))
    assert not any(name in got[0].points.__dict__ for name in BuildingPoints.CACHES)
