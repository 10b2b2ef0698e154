"""One geometry per object and LoD: an lodNSolid (or lodNMultiSurface) whose own polygon
copies repeat the thematic surfaces is left out, recorded, and its type kept."""

from __future__ import annotations

import json

import numpy as np
import pytest

import citymesh_seg as cms

X0, Y0 = 500000.0, 5000000.0
# a 10 x 8 x 6 m box: (class, ring) with outward orientation
BOX = [
    ("GroundSurface", [(0, 0, 0), (0, 8, 0), (10, 8, 0), (10, 0, 0)]),
    ("RoofSurface", [(0, 0, 6), (10, 0, 6), (10, 8, 6), (0, 8, 6)]),
    ("WallSurface", [(0, 0, 0), (10, 0, 0), (10, 0, 6), (0, 0, 6)]),
    ("WallSurface", [(10, 0, 0), (10, 8, 0), (10, 8, 6), (10, 0, 6)]),
    ("WallSurface", [(10, 8, 0), (0, 8, 0), (0, 8, 6), (10, 8, 6)]),
    ("WallSurface", [(0, 8, 0), (0, 0, 0), (0, 0, 6), (0, 8, 6)]),
]
BOX_AREA = 2 * 10 * 8 + 2 * 10 * 6 + 2 * 8 * 6
BOX_CLASS_AREA = {"GroundSurface": 80.0, "RoofSurface": 80.0, "WallSurface": 2 * 60.0 + 2 * 48.0}


def _polygon(gid, ring, shift=0, reverse=False, jitter=0.0):
    """A gml:Polygon of ``ring`` (open), its start vertex moved by ``shift``, reversed
    when asked, every point moved by ``jitter`` metres in x."""
    pts = np.asarray(ring, dtype=float)
    pts = np.roll(pts, -shift, axis=0)
    if reverse:
        pts = pts[::-1]
    pts = pts + [X0 + jitter, Y0, 0.0]
    closed = np.vstack([pts, pts[:1]])
    pos = " ".join(f"{v:.4f}" for v in closed.ravel())
    ident = f' gml:id="{gid}"' if gid else ""
    return (
        f"<gml:surfaceMember><gml:Polygon{ident}><gml:exterior><gml:LinearRing><gml:posList>{pos}"
        f"</gml:posList></gml:LinearRing></gml:exterior></gml:Polygon></gml:surfaceMember>"
    )


def _boundaries(faces=BOX, lod=2):
    out = []
    for i, (cls, ring) in enumerate(faces):
        out.append(
            f'<bldg:boundedBy><bldg:{cls} gml:id="T{i}"><bldg:lod{lod}MultiSurface><gml:MultiSurface>'
            f"{_polygon(f'P{i}', ring)}</gml:MultiSurface></bldg:lod{lod}MultiSurface></bldg:{cls}>"
            f"</bldg:boundedBy>"
        )
    return "".join(out)


def _copies(faces=BOX, jitter=0.0004):
    """Own copies of the faces: other ids, other start vertex, every second one reversed,
    the first one 0.4 mm off."""
    return "".join(
        _polygon(f"S{i}", ring, shift=i % 4, reverse=bool(i % 2), jitter=jitter if i == 0 else 0.0)
        for i, (_, ring) in enumerate(faces)
    )


def _solid(members, lod=2, gid="SOLID1"):
    return (
        f'<bldg:lod{lod}Solid><gml:Solid gml:id="{gid}"><gml:exterior><gml:CompositeSurface>{members}'
        f"</gml:CompositeSurface></gml:exterior></gml:Solid></bldg:lod{lod}Solid>"
    )


def _multisurface(members, lod=2):
    return f"<bldg:lod{lod}MultiSurface><gml:MultiSurface>{members}</gml:MultiSurface></bldg:lod{lod}MultiSurface>"


def _file(tmp_path, body, name="b.gml"):
    p = tmp_path / name
    p.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0" '
        'xmlns:bldg="http://www.opengis.net/citygml/building/2.0" xmlns:gml="http://www.opengis.net/gml" '
        'xmlns:xlink="http://www.w3.org/1999/xlink">\n'
        '<gml:boundedBy><gml:Envelope srsName="EPSG:25832" srsDimension="3"><gml:lowerCorner>'
        f"{X0} {Y0} 0</gml:lowerCorner><gml:upperCorner>{X0 + 10} {Y0 + 8} 6</gml:upperCorner>"
        "</gml:Envelope></gml:boundedBy>\n"
        f'<core:cityObjectMember><bldg:Building gml:id="B1">{body}</bldg:Building></core:cityObjectMember>\n'
        "</core:CityModel>\n"
    )
    return p


def _class_areas(m):
    out: dict = {}
    for c, a in zip(m.truth, m.face_areas):
        out[str(c)] = out.get(str(c), 0.0) + float(a)
    return out


def test_solid_with_own_copies_beside_boundary_surfaces_is_read_once(tmp_path):
    m = next(cms.read(_file(tmp_path, _solid(_copies()) + _boundaries())))
    assert [p.id for p in m.polygons] == [f"P{i}" for i in range(6)]
    assert m.face_areas.sum() == pytest.approx(BOX_AREA, rel=1e-9)
    assert _class_areas(m) == pytest.approx(BOX_CLASS_AREA)
    assert m.attributes["geometry_types"] == ["Solid"]
    ((desc, reason),) = m.attributes["skipped_geometries"]
    assert "lod2Solid" in desc and "SOLID1" in desc
    assert "6 polygon(s) duplicate" in reason and "thematic" in reason
    json.dumps(dict(m.attributes))  # the attributes stay JSON-able


def test_multisurface_copy_beside_boundary_surfaces_is_read_once(tmp_path):
    m = next(cms.read(_file(tmp_path, _multisurface(_copies()) + _boundaries())))
    assert len(m.polygons) == 6 and m.face_areas.sum() == pytest.approx(BOX_AREA)
    assert all(p.truth for p in m.polygons)
    assert m.attributes["geometry_types"] == ["MultiSurface"]
    ((desc, _),) = m.attributes["skipped_geometries"]
    assert desc.startswith("lod2MultiSurface")


def test_without_semantics_the_solid_wins_over_a_multisurface_copy(tmp_path):
    body = _multisurface(_copies(jitter=0.0)) + _solid("".join(_polygon(f"Q{i}", r) for i, (_, r) in enumerate(BOX)))
    m = next(cms.read(_file(tmp_path, body)))
    assert [p.id for p in m.polygons] == [f"Q{i}" for i in range(6)]
    assert m.attributes["geometry_types"] == ["Solid"]
    assert m.attributes["skipped_geometries"][0][0].startswith("lod2MultiSurface")


def test_solid_by_xlink_is_no_duplicate(tmp_path):
    hrefs = "".join(f'<gml:surfaceMember xlink:href="#P{i}"/>' for i in range(6))
    m = next(cms.read(_file(tmp_path, _solid(hrefs) + _boundaries())))
    assert len(m.polygons) == 6 and m.attributes["skipped_geometries"] == []
    assert m.attributes["geometry_types"] == ["Solid"]


def test_complementary_geometry_is_kept(tmp_path):
    """A chimney face in lod2MultiSurface is no copy of a boundary surface: kept; and a copy
    2 mm off (beyond the 1 mm tolerance) is kept as a face of its own."""
    chimney = [(2, 2, 6), (3, 2, 6), (3, 2, 7), (2, 2, 7)]
    m = next(cms.read(_file(tmp_path, _multisurface(_polygon("C1", chimney)) + _boundaries())))
    assert len(m.polygons) == 7 and m.attributes["skipped_geometries"] == []
    assert m.face_areas.sum() == pytest.approx(BOX_AREA + 1.0)
    assert m.attributes["geometry_types"] == ["MultiSurface"]
    far = _multisurface(_polygon("F1", BOX[1][1], jitter=0.002))
    m = next(cms.read(_file(tmp_path, far + _boundaries(), name="far.gml")))
    assert len(m.polygons) == 7 and m.attributes["skipped_geometries"] == []


def test_other_lod_is_not_compared(tmp_path):
    """An lod1Solid with the same faces is another LoD: read when asked for, never mixed."""
    body = _solid(_copies(jitter=0.0), lod=1) + _boundaries()
    m2 = next(cms.read(_file(tmp_path, body)))
    assert m2.attributes["lod"] == 2 and len(m2.polygons) == 6 and m2.attributes["skipped_geometries"] == []
    m1 = next(cms.read(_file(tmp_path, body), lod=1))
    assert m1.attributes["lod"] == 1 and [p.id for p in m1.polygons] == [f"S{i}" for i in range(6)]
    assert m1.attributes["geometry_types"] == ["Solid"] and m1.truth is None


def _all_citygml(data):
    return sorted(p for p in (data / "citygml").rglob("*") if p.suffix in (".gml", ".citygml"))


def test_real_files_have_no_duplicate_geometries_and_their_types(data_dir):
    """None of the shared files repeats its faces in own copies, so nothing is skipped;
    the solid ones (by xlink or with own polygons) say Solid."""
    types = {}
    for path in _all_citygml(data_dir):
        meshes = list(cms.read(path))
        for m in meshes:
            assert m.attributes["skipped_geometries"] == [], (path, m.id)
            ids = [p.id for p in m.polygons if p.id]
            assert len(ids) == len(set(ids))
            json.dumps(dict(m.attributes))
        types[path.relative_to(data_dir / "citygml").as_posix()] = sorted(
            {t for m in meshes for t in m.attributes["geometry_types"]}
        )
    assert types["nrw/LoD2_32_280_5657_1_NW.gml"] == ["Solid"]
    assert types["fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml"] == ["Solid"]
    assert types["fzk/FZK-Haus-LoD1-KIT-IAI-KHH-B36-V1__v3.gml"] == ["Solid"]  # own polygons
    assert types["potsdam/Potsdam_LoD1.gml"] == ["Solid"]
    assert types["berlin/berlin_open_data_sample_data.citygml"] == ["MultiSurface"]
    assert types["libcitygml/b1_lod2_cs_w_sem.gml"] == ["CompositeSolid"]
    # LoD 3: the openings (windows, doors) are not in the solid, so the object is no Solid
    assert types["sig3d/v2/Building_LOD3-EPSG25832.gml"] == ["MultiSurface"]
