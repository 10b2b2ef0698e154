"""CityJSON 2.0 writer: what was read is what is written.

LoD strings as read, a Solid for a closed input shell, the objects' attributes, types
and hierarchy (parents without geometry included), installations, and a
``referenceSystem`` for every CRS a writer can be given. Round trips on the real
3D BAG, Rotterdam, Zurich and Den Haag files (read, write, read back) and a structural
check of every output against the rules of the CityJSON 2.0 specification; the
official validator (cjio + cjvalpy) is used when it is installed.
"""

from __future__ import annotations

import collections
import json
import logging
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyproj
import pytest
from pyproj.crs import CompoundCRS

import citymesh_seg as cms
from citymesh_seg import georef
from citymesh_seg.errors import InputError
from citymesh_seg.io.cityjson import epsg_url, write_cityjson
from citymesh_seg.mesh import BuildingMesh
from citymesh_seg.polygons import SourcePolygon

BAG = "3dbag/5870_ext.jsonl"
ROTTERDAM = "rotterdam/rotterdam_subset.json"
ZURICH = "zurich/zurich_subset_lod2.json"
DENHAAG = "denhaag/DH_01_subs.city.json"
MULTILOD = "multilod/multi_lod.json"
C4J = "citygml4j/lod2_buildings_v2.json"
ROUND_TRIP = [BAG, ROTTERDAM, ZURICH, DENHAAG, MULTILOD, C4J]

#: CityJSON 2.0 schema: metadata.referenceSystem pattern
REFSYS = re.compile(r"^(http|https)://www.opengis.net/def/crs/")
LOD = re.compile(r"^\d(\.\d)?$")
SECOND_LEVEL = {
    "BuildingPart",
    "BuildingInstallation",
    "BuildingConstructiveElement",
    "BuildingFurniture",
    "BuildingStorey",
    "BuildingRoom",
    "BuildingUnit",
}
BUILDING_GEOMETRIES = {"Solid", "CompositeSolid", "MultiSurface"}
DEPTH = {"MultiSurface": 1, "CompositeSurface": 1, "Solid": 2}


# ============================================================== helpers
def check_cityjson(doc: dict) -> None:
    """Assert the rules of CityJSON 2.0 that a schema validator and cjval check for what
    this writer writes: members, transform, referenceSystem pattern, object types,
    reciprocal parents / children, geometry nesting, LoD strings, semantics values with the
    nesting of boundaries without the ring level, vertex indices, integer vertices."""
    assert doc["type"] == "CityJSON" and doc["version"] == "2.0"
    assert len(doc["transform"]["scale"]) == 3 and len(doc["transform"]["translate"]) == 3
    rs = doc.get("metadata", {}).get("referenceSystem")
    assert rs is None or REFSYS.match(rs), rs
    n = len(doc["vertices"])
    assert all(len(v) == 3 and all(isinstance(c, int) for c in v) for v in doc["vertices"])
    assert len({tuple(v) for v in doc["vertices"]}) == n  # no duplicate vertices
    used = np.zeros(n, dtype=bool)
    objs = doc["CityObjects"]
    for oid, o in objs.items():
        t = o["type"]
        assert t in {"Building"} | SECOND_LEVEL or t.startswith("+"), (oid, t)
        if t in SECOND_LEVEL:
            assert o.get("parents"), (oid, "2nd-level object without parents")
        for pid in o.get("parents", ()):
            assert pid in objs and oid in objs[pid].get("children", ()), (oid, pid)
        for cid in o.get("children", ()):
            assert cid in objs and oid in objs[cid].get("parents", ()), (oid, cid)
        assert "attributes" not in o or isinstance(o["attributes"], dict)
        for g in o.get("geometry", ()):
            assert LOD.match(g["lod"]), g["lod"]
            if t in ("Building", "BuildingPart"):
                assert g["type"] in BUILDING_GEOMETRIES, (oid, g["type"])
            depth = DEPTH[g["type"]]
            surfaces = [g["boundaries"]]
            for _ in range(depth):
                assert all(isinstance(x, list) for x in surfaces)
                surfaces = [s for x in surfaces for s in x]
            for s in surfaces:
                assert s and all(len(r) >= 3 and all(isinstance(i, int) and 0 <= i < n for i in r) for r in s)
                for r in s:
                    used[r] = True
            sem = g.get("semantics")
            if sem is not None:
                vals, b = [sem["values"]], [g["boundaries"]]
                for _ in range(depth):  # same nesting as boundaries, without the ring level
                    assert [len(x) for x in vals] == [len(x) for x in b]
                    vals, b = [v for x in vals for v in x], [s for x in b for s in x]
                assert all(v is None or 0 <= v < len(sem["surfaces"]) for v in vals)
                assert all(isinstance(s.get("type"), str) for s in sem["surfaces"])
    assert used.all()  # no orphan vertices


def validate_officially(doc: dict, tmp_path) -> None:
    """cjio (the CityJSON tool) reads the file, and validates it (cjval) when cjvalpy is
    installed. Run as a command: importing cjio changes ``json.encoder`` process-wide."""
    exe = shutil.which("cjio") or str(Path(sys.executable).with_name("cjio"))
    if not Path(exe).exists():
        pytest.skip("cjio is not installed (pip install cjio)")
    path = tmp_path / "check.city.json"
    path.write_text(json.dumps(doc))
    info = subprocess.run([exe, str(path), "info"], capture_output=True, text=True, timeout=300)
    assert info.returncode == 0, info.stderr  # walks the parent / children tree: fails on a dangling child
    assert "CityJSON version = 2.0" in info.stdout
    rs = doc["metadata"].get("referenceSystem")
    if rs is not None:
        assert f"EPSG = {int(rs.rsplit('/', 1)[1])}" in info.stdout
    has_cjval = subprocess.run([sys.executable, "-c", "import cjvalpy"], capture_output=True).returncode == 0
    if not has_cjval:
        pytest.skip(
            "cjio's validate needs cjvalpy (the cjval validator's Python binding), which has "
            "no wheel for this platform on PyPI; the structural check and cjio info ran instead"
        )
    val = subprocess.run([exe, str(path), "validate"], capture_output=True, text=True, timeout=300)
    out = val.stdout + val.stderr
    assert val.returncode == 0 and "invalid" not in out.lower(), out


def _cj(data_dir, name):
    return data_dir / "cityjson" / name


def _input_objects(path) -> dict:
    """All CityObjects of a CityJSON or CityJSONSeq file."""
    text = path.read_text()
    if path.name.endswith(".jsonl"):
        objs = {}
        for line in text.splitlines()[1:]:
            objs.update(json.loads(line)["CityObjects"])
        return objs
    return json.loads(text)["CityObjects"]


def _class_areas(meshes) -> dict:
    out: dict = collections.Counter()
    for m in meshes:
        for c in np.unique(m.truth) if m.truth is not None else ():
            out[str(c)] += float(m.face_areas[m.truth == c].sum())
    return out


def _cube_mesh(mid="b1", crs="EPSG:25832", attributes=None, origin=(500000.0, 5700000.0, 40.0), source_crs=None):
    """A 10 m cube BuildingMesh made without any reader (classes per face), its corner at ``origin``."""
    v = np.array(
        [[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0], [0, 0, 10], [10, 0, 10], [10, 10, 10], [0, 10, 10]], float
    )
    faces = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    cls = ["GroundSurface", "RoofSurface"] + ["WallSurface"] * 4
    v = v + np.asarray(origin)  # real coordinates: the cube's south-west bottom corner at origin
    polys = [SourcePolygon(f"{mid}_p{k}", (v[f],), c, f"{mid}_{c}") for k, (f, c) in enumerate(zip(faces, cls))]
    crs = crs if crs is None or isinstance(crs, pyproj.CRS) else pyproj.CRS(crs)
    return BuildingMesh.from_polygons(
        mid, polys, origin=np.asarray(origin), crs=crs, source_crs=source_crs, attributes=attributes or {}
    )


# ============================================================== LoD
def test_lod_strings_are_written_as_read(data_dir, tmp_path):
    multi = list(cms.read(_cj(data_dir, MULTILOD)))
    assert {m.attributes["lod"] for m in multi} == {"2.2"}
    out = tmp_path / "multi.city.json"
    write_cityjson(multi, out)
    doc = json.loads(out.read_text())
    assert {g["lod"] for o in doc["CityObjects"].values() for g in o["geometry"]} == {"2.2"}
    # per mesh: read with lod=0 and by default (the parts' LoD 2.2; the Buildings whose
    # own LoD 0 footprint is coarser than their parts' are written from the parts, without geometry)
    for lod, want in ((0, {("Building", "0"): 54}), (None, {("Building", "0"): 1, ("BuildingPart", "2.2"): 54})):
        bag = list(cms.read(_cj(data_dir, BAG), lod=lod))
        write_cityjson(bag, tmp_path / "bag.city.json")
        doc = json.loads((tmp_path / "bag.city.json").read_text())
        lods = collections.Counter(
            (o["type"], g["lod"]) for o in doc["CityObjects"].values() for g in o.get("geometry", [])
        )
        assert lods == want, lod
    # an explicit lod= wins; lod=1.3 (a number) is the string "1.3"
    for lod, want in (("1.3", "1.3"), (1.3, "1.3"), (2, "2")):
        write_cityjson(multi, out, lod=lod)
        doc = json.loads(out.read_text())
        assert {g["lod"] for o in doc["CityObjects"].values() for g in o["geometry"]} == {want}
    # a mesh read from CityGML carries an int; a mesh of no city model carries none: "2"
    write_cityjson([_cube_mesh("a", attributes={"lod": 1}), _cube_mesh("b", origin=(500020.0, 5700000.0, 40.0))], out)
    doc = json.loads(out.read_text())
    assert {k: o["geometry"][0]["lod"] for k, o in doc["CityObjects"].items()} == {"a": "1", "b": "2"}
    with pytest.raises(ValueError, match="not a CityJSON LoD"):
        write_cityjson(multi, out, lod="2.x")


# ============================================================== Solid
def test_a_closed_input_shell_is_written_as_a_solid_with_semantics(data_dir, tmp_path):
    c4j = list(cms.read(_cj(data_dir, C4J)))[:10]
    assert all(m.attributes["geometry_types"] == ["Solid"] for m in c4j)
    out = tmp_path / "solid.city.json"
    write_cityjson(c4j, out)
    doc = json.loads(out.read_text())
    check_cityjson(doc)
    for m in c4j:
        (g,) = doc["CityObjects"][m.id]["geometry"]
        assert g["type"] == "Solid" and len(g["boundaries"]) == 1  # [shell][surface][ring]
        assert len(g["boundaries"][0]) == len(m.polygons)
        (vals,) = g["semantics"]["values"]  # [shell][surface]
        assert [g["semantics"]["surfaces"][v]["type"] for v in vals] == [p.truth for p in m.polygons]
    back = {b.id: b for b in cms.read(out)}
    assert all(back[m.id].attributes["geometry_types"] == ["Solid"] for m in c4j)
    # a MultiSurface input stays a MultiSurface; geometry= still forces either
    zurich = list(cms.read(_cj(data_dir, ZURICH)))[:5]
    write_cityjson(zurich, out)
    assert {g["type"] for o in json.loads(out.read_text())["CityObjects"].values() for g in o.get("geometry", [])} == {
        "MultiSurface"
    }
    for forced, meshes in (("MultiSurface", c4j), ("Solid", zurich)):
        write_cityjson(meshes, out, geometry=forced)
        doc = json.loads(out.read_text())
        assert {g["type"] for o in doc["CityObjects"].values() for g in o.get("geometry", [])} == {forced}
    with pytest.raises(ValueError, match="geometry="):
        write_cityjson(c4j, out, geometry="MultiSolid")


def test_solid_beside_a_complementary_multisurface_keeps_both(tmp_path):
    """A Solid cube and a canopy MultiSurface at LoD 2 read as one mesh are written back as
    the two geometries: the Solid stays a closed shell."""
    from tests.io.test_cityjson_geometries import FACES, V, _doc, _solid

    verts = V + [[0, 0, 10000], [0, -2000, 10000], [10000, -2000, 10000], [10000, 0, 10000]]
    canopy = {
        "type": "MultiSurface",
        "lod": "2",
        "boundaries": [[[8, 9, 10, 11]]],
        "semantics": {"surfaces": [{"type": "OuterCeilingSurface"}], "values": [0]},
    }
    src = tmp_path / "canopy.city.json"
    src.write_text(
        json.dumps(_doc({"b": {"type": "Building", "geometry": [_solid([[f] for f in FACES]), canopy]}}, verts))
    )
    (m,) = cms.read(src)
    out = tmp_path / "canopy_out.city.json"
    write_cityjson(m, out)
    doc = json.loads(out.read_text())
    check_cityjson(doc)
    assert [
        (g["type"], len(g["boundaries"][0]) if g["type"] == "Solid" else len(g["boundaries"]))
        for g in doc["CityObjects"]["b"]["geometry"]
    ] == [("Solid", 6), ("MultiSurface", 1)]
    (b,) = cms.read(out)
    assert [p.truth for p in b.polygons] == [p.truth for p in m.polygons]
    assert b.attributes["geometry_types"] == ["Solid", "MultiSurface"]
    assert b.face_areas.sum() == pytest.approx(m.face_areas.sum())


# ============================================================== attributes and hierarchy
def test_parents_without_geometry_are_written_once_with_attributes_and_children(data_dir, tmp_path):
    path = _cj(data_dir, ZURICH)
    src = _input_objects(path)
    parts = list(cms.read(path))
    assert all(m.attributes["parent_type"] == "Building" for m in parts)
    assert all(m.attributes["parent_attributes"] == src[m.attributes["parent"]].get("attributes", {}) for m in parts)
    out = tmp_path / "zurich.city.json"
    summary = write_cityjson(parts, out)
    doc = json.loads(out.read_text())
    check_cityjson(doc)
    objs = doc["CityObjects"]
    assert summary["objects"] == len(objs) == len(src) == 210
    parents = {k for k, o in src.items() if o["type"] == "Building"}
    assert len(parents) == 49
    for k in parents:
        o = objs[k]
        assert o["type"] == "Building" and not o.get("geometry")
        assert o.get("attributes", {}) == src[k].get("attributes", {})
        assert sorted(o["children"]) == sorted(src[k]["children"])  # order is not relevant (spec)
    # parts=flatten: every mesh a Building, no hierarchy
    write_cityjson(parts, out, parts="flatten")
    doc = json.loads(out.read_text())
    check_cityjson(doc)
    assert len(doc["CityObjects"]) == 161 and {o["type"] for o in doc["CityObjects"].values()} == {"Building"}
    assert not any("parents" in o or "children" in o for o in doc["CityObjects"].values())


def test_3dbag_lod2_parts_get_their_parents_from_what_they_carry(data_dir, tmp_path, caplog):
    """At LoD 2 the 3D BAG Buildings (only a LoD 0 footprint) are not meshes: written from the
    parts' parent_type / parent_attributes. The one parent of the non-standard type
    "BuildingZ" is written as a Building, with a warning."""
    path = _cj(data_dir, BAG)
    src = _input_objects(path)
    parts = list(cms.read(path, lod=2))
    out = tmp_path / "bag2.city.json"
    with caplog.at_level(logging.WARNING, logger="citymesh_seg.io.cityjson"):
        write_cityjson(parts, out)
    assert "BuildingZ" in caplog.text and "written as a Building" in caplog.text
    doc = json.loads(out.read_text())
    check_cityjson(doc)
    objs = doc["CityObjects"]
    # one Building has no part at all (children []) and only its footprint: nothing of it at LoD 2
    alone = {k for k, o in src.items() if o["type"] == "Building" and not o.get("children")}
    assert len(alone) == 1 and {g["lod"] for g in src[next(iter(alone))]["geometry"]} == {0}
    assert set(objs) == set(src) - alone and len(objs) == 108
    for k, o in src.items():
        if k in alone:
            continue
        w = objs[k]
        assert w["type"] == ("Building" if o["type"] == "BuildingZ" else o["type"])
        assert w.get("attributes", {}) == (o.get("attributes") or {})
        assert sorted(w.get("children", [])) == sorted(o.get("children", [])) and w.get("parents") == o.get("parents")
        if o["type"] != "BuildingPart":
            assert not w.get("geometry")  # the LoD 0 footprint was not read at lod=2


def test_meshes_of_any_reader_carry_the_same_keys(tmp_path):
    """What the CityGML reader gives (int LoD, "Solid" geometry type, typed attributes, a
    parent known only by its type and attributes): written the same way."""
    pa = {"name": "Rathaus", "address": {"street": "Marktplatz", "number": "1"}}
    keys = {
        "type": "BuildingPart",
        "parent": "B1",
        "parent_type": "Building",
        "parent_attributes": pa,
        "lod": 2,
        "geometry_types": ["Solid"],
        "format": "CityGML",
    }
    m1 = _cube_mesh(
        "B1_p1",
        attributes={**keys, "attributes": {"roofType": "1030", "measuredHeight": 10.0, "storeysAboveGround": 3}},
    )
    m2 = _cube_mesh("B1_p2", origin=(500010.0, 5700000.0, 40.0), attributes={**keys, "attributes": {}})
    lone = _cube_mesh(
        "B2",
        origin=(500040.0, 5700000.0, 40.0),
        attributes={
            "type": "Building",
            "lod": 1,
            "geometry_types": ["MultiSurface"],
            "attributes": {"yearOfConstruction": 1911, "gen:height": 9.5},
        },
    )
    out = tmp_path / "gml.city.json"
    write_cityjson([m1, m2, lone], out)
    doc = json.loads(out.read_text())
    check_cityjson(doc)
    objs = doc["CityObjects"]
    assert set(objs) == {"B1", "B1_p1", "B1_p2", "B2"}
    assert objs["B1"] == {"type": "Building", "attributes": pa, "children": ["B1_p1", "B1_p2"]}
    assert objs["B1_p1"]["attributes"] == {"roofType": "1030", "measuredHeight": 10.0, "storeysAboveGround": 3}
    assert "attributes" not in objs["B1_p2"] and objs["B1_p2"]["parents"] == ["B1"]
    assert [(g["type"], g["lod"]) for g in objs["B1_p1"]["geometry"]] == [("Solid", "2")]
    assert [(g["type"], g["lod"]) for g in objs["B2"]["geometry"]] == [("MultiSurface", "1")]
    back = {b.id: b for b in cms.read(out)}
    assert back["B1_p1"].attributes["parent_attributes"] == pa
    assert back["B2"].attributes["attributes"] == {"yearOfConstruction": 1911, "gen:height": 9.5}
    assert back["B2"].attributes["lod"] == "1" and back["B1_p2"].attributes["geometry_types"] == ["Solid"]


def test_installations_are_written_as_their_own_objects(tmp_path):
    from tests.io.test_cityjson import _cube

    doc = _cube(extra_obj={"children": ["inst"]})
    doc["vertices"] += [[0, 0, 10000], [0, -2000, 10000], [10000, -2000, 10000], [10000, 0, 10000]]
    doc["CityObjects"]["inst"] = {
        "type": "BuildingInstallation",
        "parents": ["abc"],
        "geometry": [
            {
                "type": "MultiSurface",
                "lod": "2",
                "boundaries": [[[8, 9, 10, 11]]],
                "semantics": {"surfaces": [{"type": "OuterCeilingSurface"}], "values": [0]},
            }
        ],
    }
    src = tmp_path / "inst.city.json"
    src.write_text(json.dumps(doc))
    (m,) = cms.read(src)
    assert len(m.polygons) == 7
    out = tmp_path / "inst_out.city.json"
    write_cityjson(m, out)
    w = json.loads(out.read_text())
    check_cityjson(w)
    objs = w["CityObjects"]
    assert objs["abc"]["children"] == ["inst"] and objs["abc"]["attributes"] == {"name": "cube"}
    assert objs["abc"]["geometry"][0]["type"] == "Solid" and len(objs["abc"]["geometry"][0]["boundaries"][0]) == 6
    assert objs["inst"]["type"] == "BuildingInstallation" and objs["inst"]["parents"] == ["abc"]
    assert [s["type"] for s in objs["inst"]["geometry"][0]["semantics"]["surfaces"]] == ["OuterCeilingSurface"]
    (b,) = cms.read(out)
    assert [p.id for p in b.polygons] == [p.id for p in m.polygons]
    assert b.attributes["installations"] == ["inst"] and b.face_areas.sum() == pytest.approx(620)


# ============================================================== referenceSystem
_COMPOUND_DHHN = CompoundCRS(
    name="ETRS89 / UTM 32N + DHHN2016", components=[pyproj.CRS.from_epsg(25832), pyproj.CRS.from_epsg(7837)]
)
_COMPOUND_RDNAP = CompoundCRS(name="RD New + NAP", components=[pyproj.CRS.from_epsg(28992), pyproj.CRS.from_epsg(5709)])
_UTM_3D = georef.metric_crs_for(georef._WGS84_3D, 13.4, 52.5)  # what Collada / KML placement makes
_NO_CODE = pyproj.CRS.from_proj4("+proj=tmerc +lat_0=0 +lon_0=10.3 +k=1 +x_0=0 +y_0=0 +ellps=GRS80 +units=m")


@pytest.mark.parametrize(
    "crs, code, warns",
    [
        (pyproj.CRS.from_epsg(25832), 25832, False),
        (pyproj.CRS.from_epsg(7415), 7415, False),  # registered compound: its own code
        (_COMPOUND_RDNAP, 7415, False),  # built from its parts, found in the registry
        (_COMPOUND_DHHN, 25832, True),  # no code of its own: horizontal, vertical warned
        (_UTM_3D, 32633, False),  # 3D UTM without code: its horizontal code
        (pyproj.CRS.from_epsg(4979), 4979, False),
        (_NO_CODE, None, True),
    ],
    ids=["epsg", "7415", "28992+5709", "25832+7837", "utm3d", "4979", "no-code"],
)
def test_reference_system_for_every_crs(tmp_path, caplog, crs, code, warns):
    with caplog.at_level(logging.WARNING, logger="citymesh_seg.io.cityjson"):
        url = epsg_url(crs)
    assert url == (None if code is None else f"https://www.opengis.net/def/crs/EPSG/0/{code}")
    assert bool(caplog.records) == warns
    if crs is _COMPOUND_DHHN:
        assert "DHHN2016" in caplog.text and "EPSG:7837" in caplog.text and "not recorded" in caplog.text
    if code is None or georef.is_geographic(crs):
        return
    # a mesh in that CRS is written with it and reads back in it (its horizontal part)
    out = tmp_path / "crs.city.json"
    summary = write_cityjson(_cube_mesh(crs=crs), out)
    doc = json.loads(out.read_text())
    assert doc["metadata"]["referenceSystem"] == summary["referenceSystem"] == url
    check_cityjson(doc)
    (b,) = cms.read(out)
    assert b.crs.to_epsg() == code
    np.testing.assert_allclose(b.bounds, _cube_mesh(crs=crs).bounds, atol=1e-3)


def test_collada_placement_crs_gets_a_reference_system(tmp_path):
    """A mesh placed by Collada / KML geolocation has the 3D UTM CRS without EPSG code."""
    m = _cube_mesh(crs=_UTM_3D, origin=(391000.0, 5818000.0, 35.0))
    assert m.crs.to_epsg() is None
    out = tmp_path / "dae.city.json"
    assert write_cityjson(m, out)["referenceSystem"].endswith("/EPSG/0/32633")
    (b,) = cms.read(out)
    assert b.crs.to_epsg() == 32633 and b.face_areas.sum() == pytest.approx(600)


# ============================================================== round trips on real files
@pytest.fixture(scope="module")
def round_trips(data_dir, tmp_path_factory):
    """{name: (input path, meshes read, output doc, meshes read back)} for ROUND_TRIP."""
    out_dir = tmp_path_factory.mktemp("cityjson_rt")
    res = {}
    for name in ROUND_TRIP:
        path = _cj(data_dir, name)
        meshes = list(cms.read(path))
        out = out_dir / (name.split("/")[0] + ".city.json")
        write_cityjson(meshes, out)
        res[name] = (path, meshes, json.loads(out.read_text()), list(cms.read(out)))
    return res


@pytest.mark.parametrize("name", ROUND_TRIP)
def test_round_trip_keeps_objects_hierarchy_attributes_and_geometry(round_trips, name):
    path, meshes, doc, back = round_trips[name]
    check_cityjson(doc)
    src = _input_objects(path)
    objs = doc["CityObjects"]
    # every object of the input (parents without geometry included), same type, same hierarchy
    assert set(objs) == set(src)
    for k, o in src.items():
        w = objs[k]
        assert w["type"] == ("Building" if o["type"] == "BuildingZ" else o["type"]), k  # BuildingZ: not 2.0
        assert w.get("parents") == o.get("parents"), k
        assert sorted(w.get("children", [])) == sorted(o.get("children", [])), k  # order is not relevant (spec)
        assert w.get("attributes", {}) == (o.get("attributes") or {}), k
    # meshes: same ids, LoD strings, attributes, parents, classes per area, Solid where it was
    assert [b.id for b in back] == [m.id for m in meshes]
    for m, b in zip(meshes, back):
        for key in ("type", "lod", "attributes", "parent", "parent_attributes", "children"):
            assert b.attributes.get(key) == m.attributes.get(key), (m.id, key)
        if m.attributes.get("parent_type") != "BuildingZ":
            assert b.attributes.get("parent_type") == m.attributes.get("parent_type"), m.id
        assert ("Solid" in b.attributes["geometry_types"]) == ("Solid" in m.attributes["geometry_types"]), m.id
        assert [g["type"] for g in objs[m.id]["geometry"]] == [
            "Solid" if "Solid" in m.attributes["geometry_types"] else "MultiSurface"
        ]
        assert len(b.polygons) == len(m.polygons) and not b.skipped, m.id
        assert [p.truth for p in b.polygons] == [p.truth for p in m.polygons], m.id
        assert b.crs == m.crs
    area = sum(float(m.face_areas.sum()) for m in meshes)
    assert sum(float(b.face_areas.sum()) for b in back) == pytest.approx(area, rel=1e-6)
    ca, cb = _class_areas(meshes), _class_areas(back)
    assert ca.keys() == cb.keys() and all(cb[k] == pytest.approx(v, rel=1e-6) for k, v in ca.items())


def test_round_trip_figures(round_trips):
    """What the four public models amount to (so a regression in what is read shows)."""
    got = {
        n: (
            len(d["CityObjects"]),
            sum(len(m.polygons) for m in ms),
            collections.Counter(g["type"] for o in d["CityObjects"].values() for g in o.get("geometry", [])),
        )
        for n, (_, ms, d, _) in round_trips.items()
    }
    assert got[BAG] == (109, 1959, {"Solid": 54, "MultiSurface": 1})
    assert got[ROTTERDAM] == (16, 236, {"MultiSurface": 16})
    assert got[ZURICH] == (210, 2039, {"MultiSurface": 161})
    assert got[DENHAAG] == (12, 70, {"Solid": 9})


@pytest.mark.parametrize("name", [BAG, ZURICH])
def test_round_trip_output_validates(round_trips, tmp_path, name):
    validate_officially(round_trips[name][2], tmp_path)


def test_every_citygml_file_writes_valid_cityjson_with_its_hierarchy(data_dir, tmp_path):
    """Meshes of the CityGML reader: every shared CityGML file with buildings is written as
    CityJSON 2.0 that passes the structural check and reads back with the same polygons,
    classes, LoD and attributes; a part's parent is written with what the part carries."""
    files = sorted(p for p in (data_dir / "citygml").rglob("*") if p.suffix in (".gml", ".citygml"))
    n_files = 0
    for path in files:
        try:
            meshes = list(cms.read(path))
        except InputError:
            continue  # broken on purpose (the bad-input tests cover them)
        if not meshes:
            continue
        n_files += 1
        out = tmp_path / "gml.city.json"
        write_cityjson(meshes, out)
        doc = json.loads(out.read_text())
        check_cityjson(doc)
        objs = doc["CityObjects"]
        back = {b.id: b for b in cms.read(out)}
        assert set(back) == {m.id for m in meshes}, path
        for m in meshes:
            b = back[m.id]
            assert [p.truth for p in b.polygons] == [p.truth for p in m.polygons], (path, m.id)
            assert b.attributes["lod"] == str(m.attributes["lod"]), (path, m.id)
            assert b.attributes["attributes"] == json.loads(json.dumps(m.attributes.get("attributes") or {}))
            assert ("Solid" in b.attributes["geometry_types"]) == ("Solid" in m.attributes.get("geometry_types", ()))
            if m.attributes.get("type") == "BuildingPart" and m.attributes.get("parent"):
                par = objs[m.attributes["parent"]]
                assert m.id in par["children"], (path, m.id)
                if "parent_attributes" in m.attributes and m.attributes["parent"] not in back:
                    assert par.get("attributes", {}) == json.loads(json.dumps(m.attributes["parent_attributes"]))
    assert n_files >= 25


def test_writing_is_immune_to_a_library_that_changes_json_floats(tmp_path, monkeypatch):
    """cjio replaces json.encoder.float on import (6 decimals, no C encoder): the geographic
    scale 1e-9 would be written as 0.000000 and the file could not be read back."""
    import json.encoder as enc

    class SixDecimals(float):
        __repr__ = staticmethod(lambda x: format(x, ".6f"))

    monkeypatch.setattr(enc, "float", SixDecimals, raising=False)
    monkeypatch.setattr(enc, "c_make_encoder", None)
    lon, lat = 8.5, 47.4
    m = _cube_mesh(
        crs=georef.metric_crs_for(pyproj.CRS.from_epsg(4979), lon, lat),
        origin=(464000.0, 5250000.0, 500.0),
        source_crs=pyproj.CRS.from_epsg(4979),
    )
    out = tmp_path / "geo.city.json"
    write_cityjson(m, out)
    assert enc.float is SixDecimals and enc.c_make_encoder is None  # put back as it was
    doc = json.loads(out.read_text())
    assert doc["transform"]["scale"] == [1e-9, 1e-9, 1e-3]
    (b,) = cms.read(out)
    np.testing.assert_allclose(b.real_vertices, m.real_vertices, atol=1e-3)
