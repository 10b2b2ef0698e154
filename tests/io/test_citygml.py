"""CityGML reader and writer on the real files in ../shared/data/citygml."""

from __future__ import annotations

import gzip
import shutil

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.errors import InputError

CITYGML_FILES = ["berlin/berlin_open_data_sample_data.citygml"]


def _all_citygml(data):
    return sorted(p for p in (data / "citygml").rglob("*") if p.suffix in (".gml", ".citygml"))


def _summary(path, **opts):
    meshes = list(cms.read(path, **opts))
    classes: dict = {}
    for m in meshes:
        for k, v in m.truth_polygon_counts().items():
            classes[k] = classes.get(k, 0) + v
    return meshes, sum(len(m.polygons) for m in meshes), classes


def test_every_citygml_file_reads_or_fails_with_our_error(data_dir):
    files = _all_citygml(data_dir)
    assert len(files) >= 25
    read = 0
    for path in files:
        try:
            meshes = list(cms.read(path))
        except InputError as exc:
            assert str(path) in str(exc)
            continue
        read += 1
        assert meshes, f"{path} gave no building"
        for m in meshes:
            assert m.n_faces > 0 and np.isfinite(m.vertices).all()
            assert m.face_polygon.max() < len(m.polygons)
    assert read == len(files)  # every shared CityGML file is readable today


# independent counts of the polygons that belong to thematic surfaces
COUNTS = {
    "berlin/berlin_open_data_sample_data.citygml": (
        1125,
        {"RoofSurface": 249, "WallSurface": 793, "GroundSurface": 83},
    ),
    "citygml4j/LOD2_Buildings_v100.gml": (700, {"RoofSurface": 200, "WallSurface": 400, "GroundSurface": 100}),
    "citygml4j/lod2_buildings_v3.gml": (700, {"RoofSurface": 200, "WallSurface": 400, "GroundSurface": 100}),
    "nrw/LoD2_32_280_5657_1_NW.gml": (
        1144,
        {"RoofSurface": 181, "WallSurface": 747, "GroundSurface": 124, "ClosureSurface": 92},
    ),
    "plateau/52397519_bldg_6697_op.gml": (582, {"RoofSurface": 335, "WallSurface": 244, "GroundSurface": 3}),
    "karlsruhe/lindenallee_kranichweg_v1.gml": (745, {"RoofSurface": 146, "WallSurface": 504, "GroundSurface": 95}),
}


@pytest.mark.parametrize("name", sorted(COUNTS))
def test_polygon_and_class_counts(data_dir, name):
    n_poly, classes = COUNTS[name]
    meshes, polys, got = _summary(data_dir / "citygml" / name, lod=2)
    assert polys == n_poly
    assert got == classes
    # at the default LoD (highest per building) the thematic polygons are the same
    _, _, got_default = _summary(data_dir / "citygml" / name)
    assert got_default == classes


@pytest.mark.parametrize("name", sorted(COUNTS))
def test_triangle_area_equals_polygon_area(data_dir, name):
    """Planar polygons (within 1 mm): summed triangle areas equal the polygon areas
    (holes subtracted) within 1e-6. A non-planar polygon's triangles are a bent
    surface whose area exceeds its projected (Newell) area, never falls short."""
    meshes = list(cms.read(data_dir / "citygml" / name))
    tri = poly = 0.0
    for m in meshes:
        per_poly = np.bincount(m.face_polygon, m.face_areas, len(m.polygons))
        for a, p in zip(per_poly, m.polygons):
            assert a >= p.area * (1 - 1e-9)
            if p.planarity < 1e-3:
                tri += a
                poly += p.area
    assert poly > 0
    assert tri == pytest.approx(poly, rel=1e-6)


def test_plateau_latitude_first_and_metric_conversion(data_dir):
    """EPSG:6697 is latitude first: walls come out vertical and roofs up only if the
    axes are swapped and the degrees are converted to metres."""
    meshes = list(cms.read(data_dir / "citygml/plateau/52397519_bldg_6697_op.gml", lod=2))
    assert meshes
    for m in meshes:
        assert m.source_crs.to_epsg() == 6697
        assert "UTM zone 54N" in m.crs.name and "JGD2011" in m.crs.name
        n = m.face_normals
        walls = m.truth == "WallSurface"
        roofs = m.truth == "RoofSurface"
        assert walls.any() and roofs.any()
        assert np.degrees(np.arcsin(np.abs(n[walls, 2]))).max() < 2.0
        assert (n[roofs, 2] > 0).all()
        ext = np.ptp(m.vertices, axis=0)
        assert 5 < ext[0] < 200 and 5 < ext[1] < 200 and 3 < ext[2] < 40  # metres, not degrees


def test_berlin_walls_vertical_roofs_up(data_dir):
    meshes = list(cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"))
    for m in meshes:
        n, a = m.face_normals, m.face_areas
        w = m.truth == "WallSurface"
        # area-weighted: earcut leaves a few slivers (< 0.04 m²) whose normals are noise
        vertical = np.abs(n[:, 2]) < np.sin(np.radians(5))
        assert a[w & vertical].sum() >= 0.999 * a[w].sum()
        g = m.truth == "GroundSurface"
        r = m.truth == "RoofSurface"
        horizontal = np.abs(n[:, 2]) > np.cos(np.radians(5))
        assert a[g & horizontal].sum() >= 0.999 * a[g].sum()
        # ground polygons (terrain steps of a few metres) lie below every roof
        zc = m.face_centroids[:, 2]
        assert zc[g].max() < zc[r].min()
    assert meshes[0].crs.to_epsg() == 25833


def test_solid_and_thematic_polygon_counted_once(data_dir):
    """NRW buildings reference their thematic polygons from lod2Solid by xlink."""
    meshes = list(cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"))
    for m in meshes:
        ids = [p.id for p in m.polygons]
        assert len(ids) == len(set(ids))
        assert all(p.truth for p in m.polygons)  # reached through both, labeled once
    parts = [m for m in meshes if m.attributes["type"] == "BuildingPart"]
    assert parts and all(m.attributes["parent"] for m in parts)


def test_lod_choice(data_dir):
    path = data_dir / "citygml/plateau/52397519_bldg_6697_op.gml"
    lod1, polys1, classes1 = _summary(path, lod=1)
    assert len(lod1) == 14 and classes1 == {}
    assert all(m.attributes["lod"] == 1 for m in lod1)
    default = list(cms.read(path))
    assert sorted(m.attributes["lod"] for m in default).count(2) == 3
    with pytest.raises(InputError):
        list(cms.read(path, lod=7))


def test_gzip_read_directly(data_dir, tmp_path):
    src = data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"
    gz = tmp_path / "berlin.gml.gz"
    with open(src, "rb") as f, gzip.open(gz, "wb") as g:
        shutil.copyfileobj(f, g)
    _, polys, classes = _summary(gz)
    assert polys == 1125 and classes == COUNTS["berlin/berlin_open_data_sample_data.citygml"][1]


def test_local_engineering_crs_anchor(data_dir):
    """#local-CRS-1 is translated by its anchor into EPSG:25832 + DHHN92."""
    for name in ("ogc3/LocalCRS_CityGML3.gml", "sig3d/v2/Building_LOD1-LocalEngineeringCRS.gml"):
        m = next(cms.read(data_dir / "citygml" / name))
        assert m.crs.to_epsg() is not None or "UTM zone 32N" in m.crs.name
        lo = m.bounds[0]
        assert 458868 <= lo[0] < 458868 + 100 and 5438343 <= lo[1] < 5438343 + 100 and lo[2] >= 112


# ------------------------------------------------------------- small files
CITYMODEL = """<?xml version="1.0" encoding="UTF-8"?>
<core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0" xmlns:bldg="http://www.opengis.net/citygml/building/2.0"
 xmlns:gml="http://www.opengis.net/gml" xmlns:xlink="http://www.w3.org/1999/xlink">
{envelope}
<core:cityObjectMember><bldg:Building gml:id="B1">
{body}
</bldg:Building></core:cityObjectMember>
</core:CityModel>
"""


def _write(tmp_path, body, envelope="", name="t.gml"):
    p = tmp_path / name
    p.write_text(CITYMODEL.format(body=body, envelope=envelope))
    return p


def _roof(coords, srs='srsName="EPSG:25832"', extra=""):
    return (
        f'<bldg:boundedBy><bldg:RoofSurface gml:id="R1"><bldg:lod2MultiSurface><gml:MultiSurface {srs}>'
        f'<gml:surfaceMember><gml:Polygon gml:id="P1">{coords}{extra}</gml:Polygon></gml:surfaceMember>'
        f"</gml:MultiSurface></bldg:lod2MultiSurface></bldg:RoofSurface></bldg:boundedBy>"
    )


def test_pos_coordinates_and_holes(tmp_path):
    sq = [(0, 0, 10), (10, 0, 10), (10, 10, 10), (0, 10, 10), (0, 0, 10)]
    hole = [(2, 2, 10), (2, 4, 10), (4, 4, 10), (4, 2, 10), (2, 2, 10)]
    pos = "".join(f"<gml:pos>{x + 500000} {y + 5e6} {z}</gml:pos>" for x, y, z in sq)
    coords = " ".join(f"{x + 500000},{y + 5e6},{z}" for x, y, z in hole)
    body = _roof(
        f"<gml:exterior><gml:LinearRing>{pos}</gml:LinearRing></gml:exterior>",
        extra=f"<gml:interior><gml:LinearRing><gml:coordinates>{coords}</gml:coordinates>"
        f"</gml:LinearRing></gml:interior>",
    )
    m = next(cms.read(_write(tmp_path, body)))
    assert len(m.polygons) == 1 and len(m.polygons[0].rings) == 2
    assert m.face_areas.sum() == pytest.approx(100 - 4)
    assert m.truth.tolist() == ["RoofSurface"] * m.n_faces
    assert m.truth_surface[0] == "R1" and m.polygons[0].id == "P1"


def test_srs_dimension_from_envelope_and_2d(tmp_path):
    env = (
        '<gml:boundedBy><gml:Envelope srsName="EPSG:25832" srsDimension="2"><gml:lowerCorner>0 0</gml:lowerCorner>'
        "<gml:upperCorner>1 1</gml:upperCorner></gml:Envelope></gml:boundedBy>"
    )
    body = _roof(
        "<gml:exterior><gml:LinearRing><gml:posList>500000 5000000 500010 5000000 500010 5000010 "
        "500000 5000000</gml:posList></gml:LinearRing></gml:exterior>",
        srs="",
    )
    m = next(cms.read(_write(tmp_path, body, env)))
    assert m.crs.to_epsg() == 25832
    assert m.face_areas.sum() == pytest.approx(50)


def test_short_epsg_4326_is_lon_first_urn_is_lat_first(tmp_path):
    lon, lat = 8.40, 49.01
    d = 1e-4
    ring = [(lon, lat, 100), (lon + d, lat, 100), (lon + d, lat + d, 100), (lon, lat, 100)]
    lonlat = " ".join(f"{a} {b} {c}" for a, b, c in ring)
    latlon = " ".join(f"{b} {a} {c}" for a, b, c in ring)
    ext = "<gml:exterior><gml:LinearRing><gml:posList>{}</gml:posList></gml:LinearRing></gml:exterior>"
    a = next(cms.read(_write(tmp_path, _roof(ext.format(lonlat), srs='srsName="EPSG:4326"'), name="a.gml")))
    b = next(
        cms.read(_write(tmp_path, _roof(ext.format(latlon), srs='srsName="urn:ogc:def:crs:EPSG::4326"'), name="b.gml"))
    )
    assert a.crs == b.crs and "UTM zone 32N" in a.crs.name
    np.testing.assert_allclose(a.real_vertices, b.real_vertices, atol=1e-6)
    # 1e-4 degree of longitude at 49°N is about 7.3 m
    assert np.ptp(a.vertices[:, 0]) == pytest.approx(7.3, abs=0.2)


def test_writer_round_trip(data_dir, tmp_path):
    src = data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"
    meshes = list(cms.read(src))
    out = tmp_path / "out.gml"
    cms.save(meshes, out)
    back = list(cms.read(out))
    assert [m.id for m in back] == [m.id for m in meshes]
    assert sum(len(m.polygons) for m in back) == 1125
    _, _, classes = _summary(out)
    assert classes == COUNTS["berlin/berlin_open_data_sample_data.citygml"][1]
    for a, b in zip(meshes, back):
        assert b.crs.to_epsg() == 25833
        np.testing.assert_allclose(np.sort(a.real_vertices, axis=0), np.sort(b.real_vertices, axis=0), atol=1e-3)
    with pytest.raises(InputError, match="overwrite"):
        cms.save(back, out)


def test_writer_geographic_round_trip(data_dir, tmp_path):
    """PLATEAU is segmented in metres and written back in EPSG:6697, latitude first."""
    meshes = list(cms.read(data_dir / "citygml/plateau/52397519_bldg_6697_op.gml", lod=2))
    out = tmp_path / "plateau.gml"
    cms.save(meshes, out)
    assert "http://www.opengis.net/def/crs/EPSG/0/6697" in out.read_text()[:3000]
    back = list(cms.read(out))
    for a, b in zip(meshes, back):
        assert b.crs == a.crs
        assert np.abs(np.sort(a.real_vertices, axis=0) - np.sort(b.real_vertices, axis=0)).max() < 1e-3


def test_progress_bytes_follow_each_building_of_a_group(data_dir):
    """Meshes are built in groups of buildings (``from_polygons_many``), but
    ``meta["bytes_read"]`` as each mesh is yielded is where its own building ended:
    non-decreasing, small for the first buildings, and many steps over the file
    (progress bars and QGIS cancel between buildings rely on it)."""
    path = data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
    stream = cms.open_stream(path)
    seen = [stream.meta["bytes_read"] for _ in stream]
    size = path.stat().st_size
    assert len(seen) == 113
    assert all(a <= b for a, b in zip(seen, seen[1:])) and seen[-1] <= size
    assert seen[0] < size / 4 and len(set(seen[:32])) > 3  # the first group is not one jump
    assert len(set(seen)) >= 10


@pytest.mark.parametrize("damage", ["cut", "mismatched tag"])
def test_buildings_before_a_break_come_before_the_error(data_dir, tmp_path, damage):
    """A file cut in the middle of a member, or with a mismatched tag in one (which
    the recovering parser reads past, and the reader refuses before that member),
    fails with our error, and the buildings read before the break are yielded
    first, every group of them (the reader builds meshes in groups of 32: none
    read is held back by the failure)."""
    path = data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
    src = path.read_bytes()
    at = src.index(b"<core:cityObjectMember>", int(len(src) * 0.6))
    bad = src[:at] if damage == "cut" else src[:at] + b"<core:cityObjectMember><x></y>" + src[at + 23 :]
    (tmp_path / "bad.gml").write_bytes(bad)
    got = []
    with pytest.raises(InputError, match="not well-formed"):
        for mesh in cms.open_stream(tmp_path / "bad.gml"):
            got.append(mesh.id)
    # every mesh (buildings and their parts) of the members that ended before the break, in order
    (tmp_path / "before.gml").write_bytes(src[:at] + src[src.rindex(b"</core:CityModel>") :])
    before = [m.id for m in cms.read(tmp_path / "before.gml")]
    if damage == "cut":
        assert got == before and len(got) > 32
    else:  # the parser reads ahead: the error can show before the last members' checks
        assert got == before[: len(got)] and len(before) - 8 <= len(got), (len(got), len(before))


@pytest.mark.parametrize(
    "name", ["fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml", "sig3d/v2/Building_and_garage_LOD2-EPSG25832.gml"]
)
def test_a_building_as_the_root_element_is_read(data_dir, tmp_path, name):
    """A file whose root is one bldg:Building (a single feature, as a WFS gives it) is
    that building, as it reads inside its CityModel: same meshes, points, faces and
    classes (it used to read as no building at all)."""
    from lxml import etree

    from citymesh_seg.io.citygml.elements import _gml_id

    path = data_dir / "citygml" / name
    doc = etree.parse(str(path))
    root = doc.getroot()
    first = next(root.iter("{*}Building"))
    # the building's meshes (its own, its parts') as the whole file gives them
    ids = {_gml_id(e) for e in first.iter("{*}Building", "{*}BuildingPart")}
    alone = etree.Element(first.tag, nsmap={**root.nsmap, **first.nsmap})
    for k, v in first.attrib.items():
        alone.set(k, v)
    env = root.find("{*}boundedBy")
    if env is not None:  # the file's Envelope (its srsName) becomes the building's own
        alone.append(env)
    for child in list(first):
        alone.append(child)
    (tmp_path / "one.gml").write_bytes(etree.tostring(alone, xml_declaration=True, encoding="UTF-8"))
    got = list(cms.read(tmp_path / "one.gml"))
    expected = [m for m in cms.read(path) if m.id in ids]
    assert expected and [m.id for m in got] == [m.id for m in expected]
    for a, b in zip(expected, got):
        assert a.n_faces == b.n_faces > 5
        np.testing.assert_array_equal(a.faces, b.faces)
        np.testing.assert_allclose(a.vertices + a.origin, b.vertices + b.origin, atol=1e-9)
        np.testing.assert_array_equal(a.truth, b.truth)
        assert a.crs == b.crs and a.crs is not None


@pytest.mark.parametrize("wrap", ["featureMember", "featureMembers"])
def test_buildings_in_gml_feature_members_read_as_in_city_object_members(data_dir, tmp_path, wrap):
    """The NRW tile with its buildings in gml:featureMember elements, or all in one
    gml:featureMembers (GML's own containers instead of core:cityObjectMember): the
    same meshes in the same order (the reader reads each building when it ends and
    frees those before it in their container)."""
    path = data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
    src = path.read_bytes()
    start = src.index(b"<core:cityObjectMember>")
    end = src.rindex(b"</core:CityModel>")
    body = src[start:end].replace(b"</core:cityObjectMember>", b"")
    if wrap == "featureMember":
        body = body.replace(b"<core:cityObjectMember>", b"<gml:featureMember>").replace(
            b"</bldg:Building>", b"</bldg:Building></gml:featureMember>"
        )
    else:
        body = b"<gml:featureMembers>" + body.replace(b"<core:cityObjectMember>", b"") + b"</gml:featureMembers>"
    (tmp_path / "wrapped.gml").write_bytes(src[:start] + body + src[end:])
    want = list(cms.read(path))
    got = list(cms.read(tmp_path / "wrapped.gml"))
    assert [m.id for m in got] == [m.id for m in want] and len(want) > 100
    for a, b in zip(want, got):
        np.testing.assert_array_equal(a.faces, b.faces)
        np.testing.assert_array_equal(a.vertices + a.origin, b.vertices + b.origin)
        assert list(a.truth) == list(b.truth)
