"""KML / KMZ reader: COLLADA models placed by <Model><Location>/<Orientation>/<Scale>."""

from __future__ import annotations

import shutil
import zipfile

import numpy as np
import pyproj
import pytest
from scipy.spatial import cKDTree

from citymesh_seg import georef
from citymesh_seg.errors import InputError
from citymesh_seg.io import open_stream, read
from citymesh_seg.io.kml import orientation_matrix

MACKY_LON, MACKY_LAT = -105.272774533734, 40.009993372683


def used(m):
    return m.real_vertices[np.unique(m.faces)]


def hausdorff(a, b) -> float:
    return float(max(cKDTree(a).query(b)[0].max(), cKDTree(b).query(a)[0].max()))


def macky_kml(
    data_dir,
    href=None,
    heading=0,
    tilt=0,
    roll=0,
    scale=(1, 1, 1),
    mode="relativeToGround",
    lon=MACKY_LON,
    lat=MACKY_LAT,
    alt=0,
):
    """The text of macky-normal.kml with other placement values (href geometry/CU-Macky.dae unless given)."""
    text = (data_dir / "collada/kml-samples/macky-normal.kml").read_text()
    if href:
        text = text.replace("<href>geometry/CU-Macky.dae</href>", f"<href>{href}</href>")
    text = text.replace(
        "<heading>0</heading>\n        <tilt>0</tilt>\n        <roll>0</roll>",
        f"<heading>{heading}</heading><tilt>{tilt}</tilt><roll>{roll}</roll>",
    )
    text = text.replace(
        "<x>1</x>\n        <y>1</y>\n        <z>1</z>", f"<x>{scale[0]}</x><y>{scale[1]}</y><z>{scale[2]}</z>"
    )
    text = text.replace("<altitudeMode>relativeToGround</altitudeMode>", f"<altitudeMode>{mode}</altitudeMode>")
    text = text.replace(
        f"<longitude>{MACKY_LON}</longitude>\n        <latitude>{MACKY_LAT}</latitude>\n        <altitude>0</altitude>",
        f"<longitude>{lon}</longitude><latitude>{lat}</latitude><altitude>{alt}</altitude>",
    )
    return text


def write(tmp_path, name, text):
    """``tmp_path / name`` holding ``text``, with geometry/CU-Macky.dae beside it (links stay in the folder)."""
    from tests.conftest import DATA

    dae = tmp_path / "geometry" / "CU-Macky.dae"
    src = DATA / "collada/kml-samples/geometry/CU-Macky.dae"
    if not dae.exists() and src.exists():  # without the shared data: tests that need it skip
        dae.parent.mkdir(exist_ok=True)
        shutil.copyfile(src, dae)
    p = tmp_path / name
    p.write_text(text)
    return p


# ------------------------------------------------------------- real data
def _kmls():
    from tests.conftest import DATA

    return sorted((DATA / "collada").rglob("*.kml"))


# which KML files of the data set miss some of their .dae files (not staged), and the first missing href
MISSING = {
    "shared-textures.kml": "geometry/wall.dae",
    "Railway_Scene_LoD3.kml": "45/GMLID_SO0260143_1214_1315.dae",
    "Railway_Scene_LoD3_Tile_0_0_collada.kml": "45/GMLID_SO0260143_1214_1315.dae",
}


@pytest.mark.parametrize("path", _kmls(), ids=lambda p: p.name)
def test_every_kml_reads_or_names_the_missing_dae(path):
    if path.name in MISSING:
        with pytest.raises(InputError) as exc:
            list(read(path))
        assert MISSING[path.name] in str(exc.value) and "missing" in str(exc.value)
        s = open_stream(path, missing="skip")
    else:
        s = open_stream(path)
    ms = list(s)
    assert s.meta["format"] == "KML" and s.meta["version"] == "2.2"
    assert ms and all(m.n_faces > 0 and m.crs is not None for m in ms)
    assert all("UTM zone" in m.crs.name and m.attributes["georef"] == "kml_location" for m in ms)
    assert len({m.id for m in ms}) == len(ms)


def test_macky_is_placed_at_its_location(data_dir):
    s = open_stream(data_dir / "collada/kml-samples/macky-normal.kml")
    (m,) = list(s)
    assert m.id == "SketchUp Model of Macky Auditorium"
    assert "UTM zone 13N" in m.crs.name and s.meta["crs"] == m.crs
    e, n = pyproj.Transformer.from_crs(4326, 32613, always_xy=True).transform(MACKY_LON, MACKY_LAT)
    d = np.linalg.norm(m.real_vertices[:, :2] - [e, n], axis=1)
    assert d.max() < 100
    # the auditorium: about 70 x 71 m, 35 m high (inches turned to metres), standing at altitude 0
    np.testing.assert_allclose(np.ptp(m.real_vertices, axis=0), [69.6, 71.2, 34.6], rtol=0.02)
    assert -5 < m.real_vertices[:, 2].min() < 0.5
    assert m.attributes["altitude_mode"] == "relativeToGround"
    assert "terrain" in m.attributes["height_reference"]


def test_heading_rotates_clockwise_from_north(tmp_path, data_dir):
    m0 = next(read(write(tmp_path, "h0.kml", macky_kml(data_dir, heading=0))))
    m90 = next(read(write(tmp_path, "h90.kml", macky_kml(data_dir, heading=90))))
    e, n = pyproj.Transformer.from_crs(4326, 32613, always_xy=True).transform(MACKY_LON, MACKY_LAT)
    d0, d90 = used(m0) - [e, n, 0], used(m90) - [e, n, 0]
    cw = np.c_[d0[:, 1], -d0[:, 0], d0[:, 2]]  # north -> east
    ccw = np.c_[-d0[:, 1], d0[:, 0], d0[:, 2]]
    assert hausdorff(d90, cw) < 0.01
    assert hausdorff(d90, ccw) > 5


def test_orientation_matrix_conventions():
    north, east, up = np.eye(3)[1], np.eye(3)[0], np.eye(3)[2]
    np.testing.assert_allclose(orientation_matrix(90, 0, 0) @ north, east, atol=1e-12)
    np.testing.assert_allclose(orientation_matrix(0, 90, 0) @ up, north, atol=1e-12)  # tilt cw about x
    np.testing.assert_allclose(orientation_matrix(0, 0, 90) @ east, up, atol=1e-12)  # roll cw about y
    R = orientation_matrix(30, 20, 10)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1)


def test_scale_and_several_models(tmp_path, data_dir):
    base = macky_kml(data_dir)
    pm = base[base.index("<Placemark>") : base.index("</Placemark>") + len("</Placemark>")]
    assert "<x>1</x><y>1</y><z>1</z>" in pm
    second = (
        pm.replace("<Placemark>", '<Placemark id="twice">')
        .replace("<x>1</x><y>1</y><z>1</z>", "<x>2</x><y>2</y><z>0.5</z>")
        .replace(f"<longitude>{MACKY_LON}</longitude>", f"<longitude>{MACKY_LON + 0.002}</longitude>")
    )
    third = pm.replace("<name>SketchUp Model of Macky Auditorium</name>", "")
    text = base.replace("</Placemark>", "</Placemark><Folder>" + second + third + "</Folder>", 1)
    s = open_stream(write(tmp_path, "three.kml", text))
    a, b, c = list(s)
    assert (a.id, b.id, c.id) == ("SketchUp Model of Macky Auditorium", "twice", "three/2")
    assert s.meta["n_models"] == 3
    np.testing.assert_allclose(np.ptp(used(b), axis=0), np.ptp(used(a), axis=0) * [2, 2, 0.5], rtol=1e-3)
    # 0.002 deg of longitude east, ~170 m at 40 deg N
    shift = used(b).mean(axis=0)[0] - used(a).mean(axis=0)[0]
    assert 100 < shift < 250
    assert hausdorff(used(a), used(c)) < 1e-6


def test_kmz(tmp_path, data_dir):
    kmz = tmp_path / "macky.kmz"
    with zipfile.ZipFile(kmz, "w") as z:
        z.writestr("doc.kml", (data_dir / "collada/kml-samples/macky-normal.kml").read_text())
        z.writestr("geometry/CU-Macky.dae", (data_dir / "collada/kml-samples/geometry/CU-Macky.dae").read_bytes())
    s = open_stream(kmz)
    (m,) = list(s)
    (ref,) = list(read(data_dir / "collada/kml-samples/macky-normal.kml"))
    assert s.meta["version"] == "2.2" and m.attributes["dae"].endswith("macky.kmz!geometry/CU-Macky.dae")
    assert hausdorff(used(m), used(ref)) < 1e-9
    assert m.n_faces == ref.n_faces


def test_railway_scene_network_links(data_dir):
    """Railway_Scene_LoD3.kml links its tile KML with a Windows path; 12 of its 65 .dae files are staged."""
    path = data_dir / "collada/railway/Railway_Scene_LoD3.kml"
    s = open_stream(path, missing="skip")
    ms = list(s)
    assert s.meta["n_models"] == 65 and len(s.meta["missing"]) == 53 and len(ms) == 12
    assert all(m.id.startswith("COLLADA_GMLID_") for m in ms)
    assert all(m.attributes["kml"].endswith("Railway_Scene_LoD3_Tile_0_0_collada.kml") for m in ms)
    # absolute altitudes are heights above sea level: UTM 33N + EGM96 height
    crs = s.meta["crs"]
    assert crs.is_compound and georef.vertical(crs).to_epsg() == 5773
    assert georef.horizontal(crs).to_epsg() == 32633
    # every model lies in the tile's border box (its LineString in the scene KML), within 5 m
    tr = pyproj.Transformer.from_crs(4326, 32633, always_xy=True)
    x0, y0 = tr.transform(13.030096681170717, 52.32964881460045)
    x1, y1 = tr.transform(13.035437956019035, 52.33157345076934)
    v = np.concatenate([m.real_vertices for m in ms])
    assert (v[:, 0] > x0 - 5).all() and (v[:, 0] < x1 + 5).all()
    assert (v[:, 1] > y0 - 5).all() and (v[:, 1] < y1 + 5).all()
    assert 0 < v[:, 2].min() and v[:, 2].max() < 80  # metres above sea level in Potsdam
    # the same as reading the tile KML directly
    tile = list(read(data_dir / "collada/railway/Tiles/0/0/Railway_Scene_LoD3_Tile_0_0_collada.kml", missing="skip"))
    assert [m.id for m in tile] == [m.id for m in ms]
    assert not follow_links_models(path)


def follow_links_models(path):
    return list(read(path, follow_network_links=False))


# -------------------------------------------------------------- bad input
def test_bad_missing_dae_names_href(tmp_path, data_dir):
    text = macky_kml(data_dir, href="nowhere/ghost.dae")
    with pytest.raises(InputError, match=r"ghost.kml.*'nowhere/ghost.dae'"):
        list(read(write(tmp_path, "ghost.kml", text)))


def test_bad_not_xml(tmp_path):
    p = tmp_path / "junk.kml"
    p.write_bytes(b"\x00\x01garbage<<<")
    with pytest.raises(InputError, match="junk.kml.*not well-formed XML"):
        list(read(p))


def test_bad_not_kml_root(tmp_path, data_dir):
    p = tmp_path / "dae.kml"
    p.write_bytes((data_dir / "collada/gazebo/house_1.dae").read_bytes())
    with pytest.raises(InputError, match=r"dae.kml.*<COLLADA>, not <kml>"):
        list(read(p))


def test_bad_model_without_location(tmp_path, data_dir):
    text = macky_kml(data_dir)
    a, b = text.index("<Location>"), text.index("</Location>") + len("</Location>")
    with pytest.raises(InputError, match=r"noloc.kml.*<Location>"):
        list(read(write(tmp_path, "noloc.kml", text[:a] + text[b:])))


def test_bad_location_not_a_number(tmp_path, data_dir):
    text = macky_kml(data_dir).replace(f"<latitude>{MACKY_LAT}</latitude>", "<latitude>north</latitude>")
    with pytest.raises(InputError, match=r"nan.kml.*latitude"):
        list(read(write(tmp_path, "nan.kml", text)))


def test_bad_kmz_not_zip(tmp_path):
    p = tmp_path / "fake.kmz"
    p.write_bytes(b"<kml/>")
    with pytest.raises(InputError, match="fake.kmz.*zip"):
        list(read(p))


def test_bad_kmz_without_kml(tmp_path):
    p = tmp_path / "empty.kmz"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("readme.txt", "nothing")
    with pytest.raises(InputError, match="empty.kmz.*no .kml"):
        list(read(p))


def test_bad_network_link_target(tmp_path):
    text = (
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document><NetworkLink><Link>'
        "<href>tiles\\missing.kml</href></Link></NetworkLink></Document></kml>"
    )
    with pytest.raises(InputError, match=r"links.kml.*tiles\\\\missing.kml"):
        list(read(write(tmp_path, "links.kml", text)))


def test_bad_broken_dae_names_the_dae(tmp_path, data_dir):
    (tmp_path / "broken.dae").write_text("<COLLADA><asset>")
    text = macky_kml(data_dir, href="broken.dae")
    with pytest.raises(InputError, match="broken.dae.*truncated"):
        list(read(write(tmp_path, "b.kml", text)))


def test_bad_entity_refused(tmp_path):
    text = (
        '<?xml version="1.0"?><!DOCTYPE kml [<!ENTITY e SYSTEM "file:///etc/passwd">]>'
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document><name>&e;</name></Document></kml>'
    )
    with pytest.raises(InputError, match="xxe.kml.*entit"):
        list(read(write(tmp_path, "xxe.kml", text)))
