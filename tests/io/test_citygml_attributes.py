"""CityGML attributes in mesh.attributes["attributes"]: gml:name, building properties
(numbers as numbers), generic attributes (2.0 and 3.0), addresses; parents of parts."""

from __future__ import annotations

import json

import pytest

import citymesh_seg as cms

SIG3D_ADDRESS = {
    "CountryName": "Germany",
    "LocalityName": "Eggenstein-Leopoldshafen",
    "ThoroughfareNumber": "1",
    "ThoroughfareName": "Hermann-von-Helmholtz-Platz",
    "PostalCodeNumber": "76344",
}


def _read(data_dir, name, **opts):
    return list(cms.read(data_dir / "citygml" / name, **opts))


def test_building_properties_and_address_2_0(data_dir):
    (m,) = _read(data_dir, "sig3d/v2/Building_LOD2-EPSG25832.gml")
    assert m.attributes["attributes"] == {
        "name": "Example Building LOD2",
        "function": "1000",
        "yearOfConstruction": 1985,
        "roofType": "1030",
        "measuredHeight": 5.0,
        "storeysAboveGround": 1,
        "storeyHeightsAboveGround": [3.0],
        "address": SIG3D_ADDRESS,
    }


def test_all_building_properties_1_0_and_their_3_0_spelling(data_dir):
    """The citygml4j test buildings in CityGML 1.0 and 3.0: the same values; 3.0 gives
    dates for the years and a con:height for measuredHeight."""
    v1 = _read(data_dir, "citygml4j/LOD2_Buildings_v100.gml")
    v3 = _read(data_dir, "citygml4j/lod2_buildings_v3.gml")
    assert [m.id for m in v1] == [m.id for m in v3] and len(v1) == 100
    a1 = v1[0].attributes["attributes"]
    assert a1 == {
        "name": "Testcase-0-0_LoD2",
        "class": "1100",
        "yearOfConstruction": 1929,
        "yearOfDemolition": 2044,
        "roofType": "1030",
        "measuredHeight": 11.0,
        "storeysAboveGround": 5,
        "storeysBelowGround": 0,
        "storeyHeightsAboveGround": [2.0],
        "storeyHeightsBelowGround": [0.0],
    }
    for a, b in zip(v1, v3):
        x, y = dict(a.attributes["attributes"]), dict(b.attributes["attributes"])
        for what in ("Construction", "Demolition"):
            year = x.pop(f"yearOf{what}")
            assert y.pop(f"dateOf{what}") == f"{year:04d}-01-01"
        assert x == y
        assert isinstance(y["measuredHeight"], float) and isinstance(y["storeysAboveGround"], int)


def test_generic_attributes_2_0_and_3_0_are_the_same(data_dir):
    """Berlin Moabit in CityGML 2.0 (gen:stringAttribute, ...) and 3.0 (genericAttribute)."""
    (a,) = _read(data_dir, "moabit/Berlin_Moabit_1Bldg_v2.gml")
    (b,) = _read(data_dir, "moabit/Berlin_Moabit_1Bldg_v3.gml")
    attrs = a.attributes["attributes"]
    assert attrs == b.attributes["attributes"]
    assert len(attrs) == 21  # function, measuredHeight, 18 generic attributes, address
    assert attrs["EIG_KL_ST"] == 1 and isinstance(attrs["EIG_KL_ST"], int)  # intAttribute
    assert attrs["H_First_Min"] == 37.13551 and isinstance(attrs["H_First_Min"], float)  # doubleAttribute
    assert attrs["FOLIE"] == "011"  # stringAttribute: the text as written (leading zero kept)
    assert attrs["measuredHeight"] == pytest.approx(4.08551)
    assert attrs["address"] == {
        "LocalityName": "Berlin",
        "ThoroughfareNumber": "18",
        "ThoroughfareName": "Hildebrandstr.",
    }


def test_citygml_3_attributes_and_xal3_address(data_dir):
    (m,) = _read(data_dir, "ogc3/Building_CityGML3.0_LOD2_with_several_attributes.gml")
    assert m.attributes["attributes"] == {
        "name": "DEBY_LOD2_5744682",
        "measuredHeight": 8.55,
        "function": "31001_9998",
        "roofType": "3100",
        "StandLK": "2014-07-28",
        "Gemeindeschluessel": "09175128",
        "address": {
            "CountryName": "Germany",
            "LocalityName": "Moosach",
            "ThoroughfareName": "Am Hang",
            "ThoroughfareNumber": "15",
            "PostalCodeNumber": "85665",
        },
    }
    (fzk,) = _read(data_dir, "fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml")
    a = fzk.attributes["attributes"]
    assert a["GrossPlannedArea"] == 120.0  # MeasureAttribute as a number
    assert a["usage"] == "1000" and a["class"] == "1000" and a["storeysBelowGround"] == 0
    assert a["address"]["ThoroughfareName"] == "Spöcker Straße"


def test_plateau_generic_types_and_no_ade(data_dir):
    meshes = _read(data_dir, "plateau/52397519_bldg_6697_op.gml")
    a = meshes[0].attributes["attributes"]
    assert a == {
        "name": "横須賀美術館",
        "usage": "422",
        "measuredHeight": 6.0,
        "storeysAboveGround": 1,
        "図形ID": 16943,
        "総建物階数": 1,
        "１階床面積": 42.0,
        "床面積換算係数": 0.9,
    }
    # uro: ADE properties (buildingDetailAttribute, ...) are not read
    assert not any(k.startswith("uro") or "Attribute" in k for m in meshes for k in m.attributes["attributes"])


def test_karlsruhe_string_attributes(data_dir):
    meshes = _read(data_dir, "karlsruhe/lindenallee_kranichweg_v1.gml")
    n_generic = sum(len(set(m.attributes["attributes"]) - {"name", "roofType"}) for m in meshes)
    assert n_generic == 285  # every gen:stringAttribute of the file
    assert all(isinstance(v, str) for m in meshes for v in m.attributes["attributes"].values())


def test_parts_carry_their_parent(data_dir):
    meshes = _read(data_dir, "sig3d/v2/Building_and_garage_LOD2-EPSG25832.gml")
    bldg, part = meshes
    assert bldg.attributes["type"] == "Building" and "parent" not in bldg.attributes
    assert part.attributes["type"] == "BuildingPart" and part.attributes["parent"] == bldg.id
    assert part.attributes["parent_type"] == "Building"
    assert part.attributes["parent_attributes"] == bldg.attributes["attributes"]
    assert part.attributes["attributes"] == {
        "name": "Example BuildingPart LOD2",
        "function": "1630",
        "yearOfConstruction": 1985,
        "roofType": "1010",
        "measuredHeight": 2.5,
    }
    assert bldg.attributes["attributes"]["address"] == SIG3D_ADDRESS


def test_nrw_parents_without_geometry(data_dir):
    """NRW buildings made of parts have no geometry of their own: the parts carry the
    parent's attributes (address, generic attributes) so that a writer can write it."""
    meshes = _read(data_dir, "nrw/LoD2_32_280_5657_1_NW.gml")
    parts = [m for m in meshes if m.attributes["type"] == "BuildingPart"]
    own = {m.id for m in meshes if m.attributes["type"] == "Building"}
    assert len(parts) == 50
    parents = {m.attributes["parent"] for m in parts}
    assert not parents & own  # the parents are no meshes
    for m in parts:
        assert m.attributes["parent_type"] == "Building"
        pa = m.attributes["parent_attributes"]
        assert pa["Gemeindeschluessel"] == "05370024" and "function" in pa
    # the file's 73 addresses: 53 of buildings with geometry, 20 of the 20 parents of parts
    assert sum("address" in m.attributes["attributes"] for m in meshes) == 53
    assert len({m.attributes["parent"] for m in parts if "address" in m.attributes["parent_attributes"]}) == 20
    assert len(parents) == 20
    heights = [m.attributes["attributes"]["measuredHeight"] for m in meshes]
    assert all(isinstance(h, float) and 0 < h < 60 for h in heights)


def test_generic_attribute_sets(tmp_path):
    body2 = (
        '<gen:genericAttributeSet name="survey"><gen:intAttribute name="year"><gen:value>2019</gen:value>'
        '</gen:intAttribute><gen:stringAttribute name="by"><gen:value>city</gen:value></gen:stringAttribute>'
        '</gen:genericAttributeSet><gen:uriAttribute name="src"><gen:value>http://x.org/a</gen:value>'
        "</gen:uriAttribute>"
    )
    body3 = (
        "<genericAttribute><gen:GenericAttributeSet><gen:name>survey</gen:name><gen:genericAttribute>"
        "<gen:IntAttribute><gen:name>year</gen:name><gen:value>2019</gen:value></gen:IntAttribute>"
        "</gen:genericAttribute><gen:genericAttribute><gen:StringAttribute><gen:name>by</gen:name>"
        "<gen:value>city</gen:value></gen:StringAttribute></gen:genericAttribute></gen:GenericAttributeSet>"
        "</genericAttribute><genericAttribute><gen:UriAttribute><gen:name>src</gen:name>"
        "<gen:value>http://x.org/a</gen:value></gen:UriAttribute></genericAttribute>"
    )
    roof2 = (
        '<bldg:boundedBy><bldg:RoofSurface><bldg:lod2MultiSurface><gml:MultiSurface srsName="EPSG:25832">'
        "<gml:surfaceMember><gml:Polygon><gml:exterior><gml:LinearRing><gml:posList>0 0 5 4 0 5 4 4 5 0 0 5"
        "</gml:posList></gml:LinearRing></gml:exterior></gml:Polygon></gml:surfaceMember></gml:MultiSurface>"
        "</bldg:lod2MultiSurface></bldg:RoofSurface></bldg:boundedBy>"
    )
    roof3 = (
        roof2.replace("bldg:boundedBy", "boundary")
        .replace("bldg:RoofSurface", "con:RoofSurface")
        .replace("bldg:lod2MultiSurface", "lod2MultiSurface")
    )
    expected = {"survey": {"year": 2019, "by": "city"}, "src": "http://x.org/a"}
    for v, body, roof, ns in (
        ("2.0", body2, roof2, 'xmlns:core="http://www.opengis.net/citygml/2.0"'),
        (
            "3.0",
            body3,
            roof3,
            'xmlns="http://www.opengis.net/citygml/3.0" xmlns:core='
            '"http://www.opengis.net/citygml/3.0" xmlns:con="http://www.opengis.net/citygml/'
            'construction/3.0"',
        ),
    ):
        gml = "http://www.opengis.net/gml" + ("/3.2" if v == "3.0" else "")
        p = tmp_path / f"set{v}.gml"
        p.write_text(
            f'<core:CityModel {ns} xmlns:bldg="http://www.opengis.net/citygml/building/{v}" '
            f'xmlns:gen="http://www.opengis.net/citygml/generics/{v}" xmlns:gml="{gml}">'
            f'<core:cityObjectMember><bldg:Building gml:id="B1">{body}{roof}</bldg:Building>'
            f"</core:cityObjectMember></core:CityModel>"
        )
        (m,) = cms.read(p)
        assert m.attributes["attributes"] == expected, v


def test_every_file_gives_json_attributes(data_dir):
    n = 0
    for path in sorted((data_dir / "citygml").rglob("*.gml")):
        for m in cms.read(path):
            a = m.attributes["attributes"]
            assert json.loads(json.dumps(a)) == a
            n += bool(a)
    assert n > 500
