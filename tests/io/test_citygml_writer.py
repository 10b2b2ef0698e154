"""CityGML writer: LoD as read, Solids by xlink, attributes, BuildingParts in their parent;
every output valid against the official schemas; real files round-trip."""

from __future__ import annotations

import logging

import pytest
from lxml import etree

import citymesh_seg as cms
from citymesh_seg.classify import classify

NS = {
    "gml": "http://www.opengis.net/gml",
    "gml32": "http://www.opengis.net/gml/3.2",
    "xlink": "http://www.w3.org/1999/xlink",
}
HREF = "{http://www.w3.org/1999/xlink}href"


@pytest.fixture(scope="module")
def schemas(citygml_schemas):
    """The official CityGML 2.0 and 3.0 building and generics schemas (tests/conftest.py)."""
    return citygml_schemas


def _write(meshes, path, schemas, version="2.0", **opts):
    cms.save(meshes, path, version=version, **opts)
    doc = etree.parse(str(path))
    assert schemas[version].validate(doc), schemas[version].error_log
    return doc


def _local(el):
    return etree.QName(el).localname


def _class_areas(meshes):
    out: dict = {}
    for m in meshes:
        if m.truth is None:
            continue
        for c, a in zip(m.truth, m.face_areas):
            out[str(c)] = out.get(str(c), 0.0) + float(a)
    return out


ROUND_TRIPS = [  # (file, version, decimals): the file's version, coordinates as precise as the file's
    ("nrw/LoD2_32_280_5657_1_NW.gml", "2.0", 3),
    ("sig3d/v2/Building_and_garage_LOD2-EPSG25832.gml", "2.0", 3),
    ("berlin/berlin_open_data_sample_data.citygml", "2.0", 6),
    ("potsdam/Potsdam_LoD1.gml", "2.0", 6),
    ("fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml", "3.0", 6),
    ("moabit/Berlin_Moabit_1Bldg_v3.gml", "3.0", 6),
    ("sig3d/v3/Building_and_garage_LOD2-EPSG25832.gml", "3.0", 3),
]


@pytest.mark.parametrize("name,version,decimals", ROUND_TRIPS)
def test_round_trip_keeps_what_was_read(data_dir, tmp_path, schemas, name, version, decimals):
    src = list(cms.read(data_dir / "citygml" / name))
    out = tmp_path / "rt.gml"
    _write(src, out, schemas, version, decimals=decimals)
    back = list(cms.read(out))
    # an id that is no xs:ID (Potsdam's start with a digit) is written with the prefix id_
    assert [m.id for m in back] == [a.id if a.id[0].isalpha() else "id_" + a.id for a in src]
    assert sum(len(m.polygons) for m in back) == sum(len(m.polygons) for m in src)
    area = sum(m.face_areas.sum() for m in src)
    assert sum(m.face_areas.sum() for m in back) == pytest.approx(area, rel=1e-6)
    ca, cb = _class_areas(src), _class_areas(back)
    assert set(ca) == set(cb) and all(cb[k] == pytest.approx(ca[k], rel=1e-6) for k in ca)
    for a, b in zip(src, back):
        for key in ("lod", "geometry_types", "attributes", "type", "parent", "parent_type", "parent_attributes"):
            assert b.attributes.get(key) == a.attributes.get(key), (a.id, key)
        assert b.attributes["skipped_geometries"] == []


def test_lod1_building_is_written_as_lod1(data_dir, tmp_path, schemas):
    src = list(cms.read(data_dir / "citygml/potsdam/Potsdam_LoD1.gml"))
    assert {m.attributes["lod"] for m in src} == {1}
    for version in ("2.0", "3.0"):
        text = (
            _write(src, tmp_path / f"lod1_{version}.gml", schemas, version)
            and (tmp_path / f"lod1_{version}.gml").read_text()
        )
        assert text.count("lod1Solid>") == 2 * len(src)
        assert "lod2" not in text and "lod1MultiSurface" not in text
        assert "bldg:boundedBy" not in text and "core:boundary" not in text


def test_explicit_lod_wins(data_dir, tmp_path, schemas):
    src = list(cms.read(data_dir / "citygml/potsdam/Potsdam_LoD1.gml"))
    _write(src, tmp_path / "as2.gml", schemas, lod=2)
    text = (tmp_path / "as2.gml").read_text()
    assert "lod1" not in text and text.count("bldg:lod2Solid>") == 2 * len(src)
    assert {m.attributes["lod"] for m in cms.read(tmp_path / "as2.gml")} == {2}


def test_lod1_classes_need_citygml_3(data_dir, tmp_path, schemas, caplog):
    """CityGML 2.0 has no LoD 1 thematic surfaces: the classes of a segmented LoD 1 model
    are dropped with one warning; CityGML 3.0 keeps them (boundary surfaces with
    lod1MultiSurface, the lod1Solid referencing their polygons)."""
    segs = [classify(m) for m in cms.read(data_dir / "citygml/potsdam/Potsdam_LoD1.gml")]
    with caplog.at_level(logging.WARNING, logger="citymesh_seg"):
        _write(segs, tmp_path / "seg2.gml", schemas, "2.0")
    warned = [r.getMessage() for r in caplog.records if "no thematic surfaces below LoD 2" in r.getMessage()]
    assert len(warned) == 1 and f"of {len(segs)} LoD 0/1 building(s)" in warned[0]
    assert all(m.truth is None for m in cms.read(tmp_path / "seg2.gml"))
    doc = _write(segs, tmp_path / "seg3.gml", schemas, "3.0")
    back = list(cms.read(tmp_path / "seg3.gml"))
    for seg, b in zip(segs, back):
        pc, _ = seg.polygon_classes()
        assert sorted(map(str, pc)) == sorted(p.truth for p in b.polygons)
        assert b.attributes["lod"] == 1 and b.attributes["geometry_types"] == ["Solid"]
    surfaces = doc.findall(".//{*}boundary/*")
    assert {_local(s) for s in surfaces} >= {"RoofSurface", "WallSurface", "GroundSurface"}
    assert all(s.find("{*}lod1MultiSurface") is not None for s in surfaces)
    refs = [m for s in doc.findall(".//{*}lod1Solid") for m in s.iter("{*}surfaceMember")]
    assert len(refs) == sum(len(m.polygons) for m in back) and all(m.get(HREF) for m in refs)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_solid_references_the_thematic_polygons(data_dir, tmp_path, schemas, version):
    src = list(cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"))
    doc = _write(src, tmp_path / "solid.gml", schemas, version)
    solids = doc.findall(".//{*}lod2Solid")
    assert len(solids) == len(src)  # every building and part of NRW is a Solid
    n_refs = 0
    for prop in solids:
        owner = prop.getparent()
        ids = {el.get(f"{{{NS['gml32' if version == '3.0' else 'gml']}}}id"): el for el in owner.iter("{*}Polygon")}
        members = prop.findall(".//{*}surfaceMember")
        assert members and all(len(m) == 0 for m in members)  # all references, no copies
        for m in members:
            target = ids[m.get(HREF)[1:]]
            anc = target.getparent()
            while _local(anc) not in ("RoofSurface", "WallSurface", "GroundSurface", "ClosureSurface"):
                anc = anc.getparent()
            n_refs += 1
    assert n_refs == sum(len(m.polygons) for m in src) == 1144
    back = list(cms.read(tmp_path / "solid.gml"))
    assert all(m.attributes["geometry_types"] == ["Solid"] for m in back)
    assert sum(len(m.polygons) for m in back) == 1144  # read once, not twice


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_parts_are_written_inside_their_parent(data_dir, tmp_path, schemas, version):
    src = list(cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"))
    doc = _write(src, tmp_path / "parts.gml", schemas, version)
    top = [el for el in doc.getroot().iterfind("{*}cityObjectMember/{*}Building")]
    parents = {m.attributes["parent"]: m for m in src if m.attributes["type"] == "BuildingPart"}
    assert len(top) == 63 + len(parents) == 83
    gml_id = f"{{{NS['gml32' if version == '3.0' else 'gml']}}}id"
    by_id = {b.get(gml_id): b for b in top}
    prop = "consistsOfBuildingPart" if version == "2.0" else "buildingPart"
    for pid, part in parents.items():
        b = by_id[pid]
        assert b.find(f"{{*}}{prop}/{{*}}BuildingPart") is not None
        own = [c for c in b if _local(c).startswith("lod") or _local(c) in ("boundedBy", "boundary")]
        assert own == []  # the parent has no geometry of its own
        assert b.find(".//{*}address") is not None or "address" not in part.attributes["parent_attributes"]
    assert len(doc.findall(f".//{{*}}{prop}/{{*}}BuildingPart")) == 50


def test_parts_of_a_parent_given_after_its_parts(data_dir, tmp_path, schemas):
    """A parent mesh that comes right after its parts joins them (one Building)."""
    src = list(cms.read(data_dir / "citygml/sig3d/v2/Building_and_garage_LOD2-EPSG25832.gml"))
    doc = _write(src[::-1], tmp_path / "rev.gml", schemas)
    assert len(doc.getroot().findall("{*}cityObjectMember")) == 1
    back = list(cms.read(tmp_path / "rev.gml"))
    assert [m.id for m in back] == [m.id for m in src]


def test_ids_stay_unique(data_dir, tmp_path, schemas):
    """The same buildings twice: every gml:id gets a suffix the second time; still valid."""
    src = list(cms.read(data_dir / "citygml/sig3d/v2/Building_and_garage_LOD2-EPSG25832.gml"))

    def ids(doc):
        return [v for el in doc.iter() for k, v in el.attrib.items() if k.endswith("}id")]

    once = ids(_write(src, tmp_path / "once.gml", schemas))
    twice = ids(_write(src + src, tmp_path / "twice.gml", schemas))
    assert len(once) > 13 and len(set(twice)) == len(twice) == 2 * len(once)
    back = list(cms.read(tmp_path / "twice.gml"))
    assert [m.id for m in back] == [src[0].id, src[1].id, src[0].id + "_2", src[1].id + "_2"]
    assert back[3].attributes["parent"] == src[0].id + "_2"


def test_scattered_parts_are_gathered_in_their_parent(data_dir, tmp_path, schemas):
    """CityJSON lists parts in any order (Zurich: the parts of one building far apart):
    each parent is written once, with all its parts."""
    src = list(cms.read(data_dir / "cityjson/zurich/zurich_subset_lod2.json"))
    parts = [m for m in src if m.attributes.get("type") == "BuildingPart"]
    parents = [m.attributes["parent"] for m in parts]
    seen, scattered = set(), 0
    for a, b in zip(parents, parents[1:]):
        scattered += b != a and b in seen
        seen.add(a)
    assert scattered > 10  # the case: a parent's parts are not consecutive
    doc = _write(src, tmp_path / "zurich.gml", schemas)
    top = doc.getroot().findall("{*}cityObjectMember/{*}Building")
    own = {m.id for m in src if m.attributes.get("type") != "BuildingPart"}
    assert len(top) == len(set(parents) | own)
    n_parts = {b.get(f"{{{NS['gml']}}}id"): len(b.findall("{*}consistsOfBuildingPart")) for b in top}
    for pid in set(parents):
        assert n_parts[pid] == parents.count(pid)
    back = list(cms.read(tmp_path / "zurich.gml"))
    assert sorted(m.id for m in back) == sorted(m.id for m in src)
    assert sum(len(m.polygons) for m in back) == sum(len(m.polygons) for m in src)
    assert {m.id: m.attributes.get("parent") for m in back} == {m.id: m.attributes.get("parent") for m in src}


ODD = {
    "name": ["first", "second"],
    "function": ["1000", "2000"],
    "yearOfConstruction": 1990,
    "storeysAboveGround": -1,
    "measuredHeight": "tall",
    "flag": True,
    "n": 3,
    "x": 2.5,
    "big": 10**20,
    "text": "a < b & c",
    "list": [1, 2],
    "set": {"a": 1, "b": {"c": "d"}},
    "empty": {},
    "none": None,
    "address": [
        {"LocalityName": "Köln", "ThoroughfareName": "Domkloster", "ThoroughfareNumber": "4"},
        {"CountryName": "Germany", "PostalCodeNumber": "50667", "Unknown": "dropped"},
    ],
}


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_attribute_values_of_any_type(data_dir, tmp_path, schemas, version):
    """Values that do not fit their property (storeysAboveGround -1, measuredHeight
    'tall') become generic attributes of the same name; other values by their type."""
    m = next(cms.read(data_dir / "citygml/sig3d/v2/Building_LOD2-EPSG25832.gml"))
    m = m.replace(attributes={**m.attributes, "attributes": ODD})
    _write([m], tmp_path / "odd.gml", schemas, version)
    got = next(cms.read(tmp_path / "odd.gml")).attributes["attributes"]
    expected = {
        **ODD,
        "flag": "true",
        "list": "[1, 2]",
        "address": [ODD["address"][0], {"CountryName": "Germany", "PostalCodeNumber": "50667"}],
    }
    del expected["empty"], expected["none"]
    if version == "3.0":
        expected["dateOfConstruction"] = "1990-01-01"
        del expected["yearOfConstruction"]
    assert got == expected


def test_attributes_false_writes_geometry_only(data_dir, tmp_path, schemas):
    src = list(cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"))
    _write(src, tmp_path / "bare.gml", schemas, attributes=False)
    text = (tmp_path / "bare.gml").read_text()
    assert "gen:" not in text and "address" not in text and "measuredHeight" not in text
    assert sum(len(m.polygons) for m in cms.read(tmp_path / "bare.gml")) == 1144
