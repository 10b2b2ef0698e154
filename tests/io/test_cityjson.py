"""CityJSON / CityJSONSeq reader and CityJSON 2.0 writer on the real files in ../shared/data/cityjson.

Broken and synthetic inputs are written into ``tmp_path``; no data file is copied
into the project.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil

import numpy as np
import pyproj
import pytest

import citymesh_seg as cms
from citymesh_seg.errors import CRSError, GeometryError, InputError
from citymesh_seg.io import reader_for, writer_for
from citymesh_seg.io.cityjson import write_cityjson
from citymesh_seg.polygons import newell

from ..support import polygon_classes

ZURICH = "zurich/zurich_subset_lod2.json"
ROTTERDAM = "rotterdam/rotterdam_subset.json"
MULTILOD = "multilod/multi_lod.json"
BAG = "3dbag/5870_ext.jsonl"
C4J_SEQ = "citygml4j/lod2_buildings_as_CityJSON_features.jsonl"
C4J_DOC = "citygml4j/lod2_buildings_v2.json"
TWO = "val3dity/twobuildings_m.json"

# What each shared file gives: (meshes, polygons, version, EPSG of the file's CRS).
# corpus/semantic_all_types has one GenericCityObject and no building: 0 meshes.
# val3dity/twobuildings_m says "1.0" but has CityJSON 0.x semantics (a list of
# names, "Wall" for every surface, roofs included) and 0.x metadata.crs.epsg:
# read without truth, CRS from metadata.crs.
# 3dbag: 54 BuildingParts at LoD2.2 + 54 Buildings whose only geometry is the
# LoD0 footprint; one feature's parent has the non-standard type "BuildingZ" (ignored).
EXPECTED = {
    BAG: (
        55,
        1959,
        "1.1",
        7415,
    ),  # 54 parts + 1 Building without parts; 53 LoD 0 footprints of parted Buildings left out
    C4J_SEQ: (100, 700, "2.0", None),
    C4J_DOC: (100, 700, "2.0", 3068),
    "corpus/semantic_all_types.city.json": (0, 0, "2.0", None),
    "denhaag/DH_01_subs.city.json": (9, 70, "1.1", None),
    MULTILOD: (10, 348, "2.0", None),
    ROTTERDAM: (16, 236, "2.0", None),
    TWO: (2, 154, "1.0", 7415),
    ZURICH: (161, 2039, "1.1", 2056),
}

# independent counts of the polygons that belong to semantic surfaces
COUNTS = {
    ZURICH: (2039, {"RoofSurface": 644, "WallSurface": 1340, "GroundSurface": 55}),
    ROTTERDAM: (236, {"RoofSurface": 41, "WallSurface": 179, "GroundSurface": 16}),
}


def _cj(data):
    return data / "cityjson"


def _all_cityjson(data):
    return sorted(p for p in _cj(data).rglob("*") if p.is_file() and p.name.endswith((".json", ".jsonl")))


def _n_polys(meshes) -> int:
    return sum(len(m.polygons) for m in meshes)


@pytest.fixture(scope="module")
def zurich(data_dir):
    return list(cms.read(_cj(data_dir) / ZURICH))


@pytest.fixture(scope="module")
def rotterdam(data_dir):
    return list(cms.read(_cj(data_dir) / ROTTERDAM))


def _write(tmp_path, name, content) -> str:
    p = tmp_path / name
    if isinstance(content, (dict, list)):
        p.write_text(json.dumps(content))
    elif isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content)
    return str(p)


def _cube(extra_obj=None, **top):
    """A CityJSON 2.0 document: one Building, a 10 m cube Solid with semantics."""
    v = [
        [0, 0, 0],
        [10000, 0, 0],
        [10000, 10000, 0],
        [0, 10000, 0],
        [0, 0, 10000],
        [10000, 0, 10000],
        [10000, 10000, 10000],
        [0, 10000, 10000],
    ]
    shell = [[[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 7]]]
    obj = {
        "type": "Building",
        "attributes": {"name": "cube"},
        "geometry": [
            {
                "type": "Solid",
                "lod": "2",
                "boundaries": [shell],
                "semantics": {
                    "surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}],
                    "values": [[0, 1, 2, 2, 2, 2]],
                },
            }
        ],
    }
    if extra_obj:
        obj.update(extra_obj)
    doc = {
        "type": "CityJSON",
        "version": "2.0",
        "transform": {"scale": [0.001, 0.001, 0.001], "translate": [100000.0, 400000.0, 0.0]},
        "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"},
        "CityObjects": {"abc": obj},
        "vertices": v,
    }
    doc.update(top)
    return doc


# ============================================================== every file
def test_registry_picks_cityjson_for_every_suffix():
    for name in ("a.json", "a.city.json", "a.jsonl", "a.city.jsonl", "A.CITY.JSON"):
        assert reader_for(name).format == "CityJSON"
    for name in ("a.json", "a.city.json"):
        assert writer_for(name).format == "CityJSON"


def test_every_cityjson_file_reads_or_fails_with_our_error(data_dir):
    files = _all_cityjson(data_dir)
    assert len(files) >= len(EXPECTED)
    read = {}
    for path in files:
        rel = path.relative_to(_cj(data_dir)).as_posix()
        try:
            stream = cms.open_stream(path)
            meshes = list(stream)
        except InputError as exc:  # a file added later may be broken: then our error must name it
            assert str(path) in str(exc)
            continue
        read[rel] = meshes
        for m in meshes:
            assert m.n_faces > 0 and np.isfinite(m.vertices).all()
            assert m.face_polygon.max() < len(m.polygons)
            assert m.attributes["format"] == "CityJSON" and m.attributes["source_path"] == str(path)
        if rel in EXPECTED:
            n, npoly, version, epsg = EXPECTED[rel]
            assert (len(meshes), _n_polys(meshes)) == (n, npoly), rel
            assert stream.meta["version"] == version, rel
            crs = stream.meta["crs"]
            assert (crs.to_epsg() if crs is not None else None) == epsg, rel
    assert set(EXPECTED) <= set(read)  # every shared CityJSON file is readable today


# ============================================================== counts, areas, geometry
@pytest.mark.parametrize("name", sorted(COUNTS))
def test_polygon_and_class_counts(data_dir, name):
    meshes = list(cms.read(_cj(data_dir) / name))
    n, classes = COUNTS[name]
    assert _n_polys(meshes) == n
    assert polygon_classes(meshes) == classes
    assert all(p.truth for m in meshes for p in m.polygons)  # every polygon of these files has semantics


def test_rotterdam_reports_its_12_zero_area_polygons(rotterdam, data_dir):
    skipped = [s for m in rotterdam for s in m.skipped]
    assert len(skipped) == 12
    assert all(re.search("zero area|distinct points", reason) for _, reason in skipped)
    # ids are <object id>/<geometry index>/<flat surface index>: the file's surface has zero area
    doc = json.loads((_cj(data_dir) / ROTTERDAM).read_text())
    v = np.asarray(doc["vertices"], float) * doc["transform"]["scale"]
    for m in rotterdam:
        for pid, _ in m.skipped:
            oid, gi, k = pid.rsplit("/", 2)
            assert oid == m.id and gi == "0"
            g = doc["CityObjects"][oid]["geometry"][0]
            ring = v[g["boundaries"][int(k)][0]]
            assert np.linalg.norm(newell(ring - ring[0])) < 1e-9
            assert g["semantics"]["surfaces"][g["semantics"]["values"][int(k)]]["type"] == "WallSurface"
    # kept + skipped = every surface of the file (248)
    assert _n_polys(rotterdam) + len(skipped) == 248


@pytest.mark.parametrize("fixture", ["zurich", "rotterdam"])
def test_triangle_area_equals_polygon_area(fixture, request):
    meshes = request.getfixturevalue(fixture)
    tri = sum(float(m.face_areas.sum()) for m in meshes)
    poly = sum(p.area for m in meshes for p in m.polygons)
    assert tri == pytest.approx(poly, rel=1e-6)
    assert poly > 1000  # m²: real buildings, not an empty read


@pytest.mark.parametrize("fixture", ["zurich", "rotterdam"])
def test_walls_are_vertical(fixture, request):
    """≥ 99 % of the WallSurface area has a normal within 10° of horizontal."""
    wall = ok = 0.0
    for m in request.getfixturevalue(fixture):
        w = m.truth == "WallSurface"
        vertical = np.abs(m.face_normals[:, 2]) < np.sin(np.radians(10))
        wall += m.face_areas[w].sum()
        ok += m.face_areas[w & vertical].sum()
    assert wall > 0 and ok / wall >= 0.99


def test_rotterdam_ground_is_the_bottom_of_each_building(rotterdam):
    for m in rotterdam:
        zmin = m.real_vertices[:, 2].min()
        grounds = [p for p in m.polygons if p.truth == "GroundSurface"]
        assert grounds, m.id
        for p in grounds:
            z = np.concatenate(p.rings)[:, 2] + m.origin[2]
            assert z.max() - zmin < 0.5, p.id


def test_zurich_ground_is_at_the_bottom(zurich):
    """Zurich is on a hillside: ground polygons tilt up to ~12° and one part has a
    stepped ground, so not every ground vertex is within 0.5 m of the lowest point;
    but the lowest point of every part is ground, grounds are near-horizontal, and
    ≥ 99 % of the ground area lies in the lower half of its part."""
    total = low = 0.0
    n_with_ground = 0
    for m in zurich:
        z = m.vertices[:, 2]
        grounds = [p for p in m.polygons if p.truth == "GroundSurface"]
        if not grounds:
            continue
        n_with_ground += 1
        assert min(p.rings[0][:, 2].min() for p in grounds) - z.min() < 0.5, m.id
        for p in grounds:
            n = newell(p.rings[0])
            assert abs(n[2]) / np.linalg.norm(n) > np.cos(np.radians(15)), p.id
            total += p.area
            if np.concatenate(p.rings)[:, 2].mean() - z.min() <= 0.5 * np.ptp(z):
                low += p.area
    assert n_with_ground == 49
    assert low / total >= 0.99


def test_zurich_structure_and_crs(data_dir, zurich):
    stream = cms.open_stream(_cj(data_dir) / ZURICH)
    first = next(stream)
    assert stream.meta["version"] == "1.1"
    assert stream.meta["crs"].to_epsg() == 2056 and stream.meta["metric_crs"].to_epsg() == 2056
    assert first.crs == first.source_crs == pyproj.CRS.from_epsg(2056)
    doc = json.loads((_cj(data_dir) / ZURICH).read_text())
    objs = doc["CityObjects"]
    for m in zurich:
        o = objs[m.id]
        assert m.attributes["type"] == "BuildingPart" == o["type"]
        assert m.attributes["parent"] == o["parents"][0] and objs[o["parents"][0]]["type"] == "Building"
        assert m.attributes["lod"] == "2" and m.attributes["attributes"] == o.get("attributes", {})
        for k, p in enumerate(m.polygons):
            assert p.id == f"{m.id}/0/{k}"  # no polygon of Zurich is degenerate, so k is the file's index
            i = o["geometry"][0]["semantics"]["values"][k]
            assert p.truth_surface == f"{m.id}/surface{i}"
    # real coordinates are the file's: the first ring of the first building, vertex by vertex
    o = objs[zurich[0].id]
    tr = doc["transform"]
    ring = np.asarray([doc["vertices"][i] for i in o["geometry"][0]["boundaries"][0][0]], float)
    real = ring * tr["scale"] + tr["translate"]
    np.testing.assert_allclose(zurich[0].polygons[0].rings[0] + zurich[0].origin, real, atol=1e-6)


def test_semantic_surface_types_all_read(data_dir, tmp_path):
    """The semantics fixture (one GenericCityObject, every semantic type once, one null)
    with its collinear triangle replaced by a real one, one triangle per surface (the
    same triangle 19 times would be one face listed 19 times)."""
    doc = json.loads((_cj(data_dir) / "corpus/semantic_all_types.city.json").read_text())
    assert list(cms.read(_cj(data_dir) / "corpus/semantic_all_types.city.json")) == []  # no building
    names = [s["type"] for s in doc["CityObjects"]["fixture"]["geometry"][0]["semantics"]["surfaces"]]
    skipped = list(cms.read(_cj(data_dir) / "corpus/semantic_all_types.city.json", types=["GenericCityObject"]))
    assert len(skipped) == 1 and len(skipped[0].skipped) == 19  # the fixture's triangle is collinear
    g = doc["CityObjects"]["fixture"]["geometry"][0]
    g["boundaries"] = [[[3 * i, 3 * i + 1, 3 * i + 2]] for i in range(len(g["boundaries"]))]
    doc["vertices"] = [v for i in range(len(g["boundaries"])) for v in ([0, 0, i], [1, 0, i], [0, 1, i])]
    (m,) = cms.read(_write(tmp_path, "sem.city.json", doc), types="GenericCityObject")
    assert [p.truth for p in m.polygons] == names + [None]
    assert m.truth_polygon_counts() == {n: 1 for n in names}


# ============================================================== LoD, versions, templates
def test_multi_lod_selection(data_dir):
    path = _cj(data_dir) / MULTILOD
    got = {}
    for lod in (None, 1, "1.2", "1.3", 1.3, 2, "2", "2.2"):
        meshes = list(cms.read(path, lod=lod))
        assert len(meshes) == 10
        got[lod] = ({m.attributes["lod"] for m in meshes}, _n_polys(meshes), polygon_classes(meshes))
        for m in meshes:
            assert m.attributes["lods"] == ["1.2", "1.3", "2.2"]
    assert got[None] == got[2] == got["2"] == got["2.2"]
    assert got[None][0] == {"2.2"} and got[1][0] == {"1.3"} and got["1.2"][0] == {"1.2"}
    assert got[1] == got["1.3"] == got[1.3]
    n12, n13, n22 = got["1.2"][1], got["1.3"][1], got["2.2"][1]
    assert n12 < n13 < n22 and (n12, n13, n22) == (180, 224, 348)
    assert got["1.2"][2] == {} and got["1.3"][2] == {}  # only LoD2.2 carries semantics here
    assert sum(got["2.2"][2].values()) == 348
    stream = cms.open_stream(path, lod=3)
    assert list(stream) == []
    assert len(stream.meta["skipped_objects"]) == 10
    assert "LoD 3" in stream.meta["skipped_objects"][0][1] and "2.2" in stream.meta["skipped_objects"][0][1]


def test_3dbag_lod2_gives_only_the_parts(data_dir):
    stream = cms.open_stream(_cj(data_dir) / BAG, lod=2)
    meshes = list(stream)
    assert len(meshes) == 54 and {m.attributes["type"] for m in meshes} == {"BuildingPart"}
    assert {m.attributes["lod"] for m in meshes} == {"2.2"}
    assert len(stream.meta["skipped_objects"]) == 54  # the Buildings have only a LoD0 footprint
    assert stream.meta["ignored_types"] == {"BuildingZ": 1}
    assert stream.meta["n_features"] == 55


def test_versions_1_0_1_1_2_0(data_dir, caplog):
    for name, version in ((TWO, "1.0"), (ZURICH, "1.1"), (ROTTERDAM, "2.0")):
        stream = cms.open_stream(_cj(data_dir) / name)
        next(stream)
        assert stream.meta["version"] == version
    # 1.0 without transform: float vertices are the real coordinates
    doc = json.loads((_cj(data_dir) / TWO).read_text())
    assert "transform" not in doc
    with caplog.at_level(logging.WARNING, logger="citymesh_seg.io.cityjson"):
        meshes = list(cms.read(_cj(data_dir) / TWO))
    assert "0.x list of names" in caplog.text
    assert all(m.truth is None for m in meshes)  # "Wall" for roofs too: not used as truth
    m = meshes[0]
    ring = np.asarray([doc["vertices"][i] for i in doc["CityObjects"][m.id]["geometry"][0]["boundaries"][0][0]])
    np.testing.assert_allclose(m.polygons[0].rings[0] + m.origin, ring, atol=1e-9)
    assert m.crs.to_epsg() == 7415  # from the 0.x metadata.crs.epsg


def _template_doc():
    """Two instances of a 1 x 2 x 3 m box template (semantics in the template)."""
    tv = [[0, 0, 0], [1, 0, 0], [1, 2, 0], [0, 2, 0], [0, 0, 3], [1, 0, 3], [1, 2, 3], [0, 2, 3]]
    shell = [[[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 7]]]
    template = {
        "type": "Solid",
        "lod": "2.1",
        "boundaries": [shell],
        "semantics": {
            "surfaces": [{"type": "GroundSurface", "id": "g"}, {"type": "RoofSurface"}, {"type": "WallSurface"}],
            "values": [[0, 1, 2, 2, 2, 2]],
        },
    }
    rot90_scale2 = [0, -2, 0, 5, 2, 0, 0, 0, 0, 0, 2, 1, 0, 0, 0, 1]
    return {
        "type": "CityJSON",
        "version": "2.0",
        "transform": {"scale": [0.01, 0.01, 0.01], "translate": [1000.0, 2000.0, 10.0]},
        "geometry-templates": {"templates": [template], "vertices-templates": tv},
        "CityObjects": {
            "plain": {
                "type": "Building",
                "geometry": [
                    {
                        "type": "GeometryInstance",
                        "template": 0,
                        "boundaries": [0],
                        "transformationMatrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
                    }
                ],
            },
            "turned": {
                "type": "Building",
                "geometry": [
                    {"type": "GeometryInstance", "template": 0, "boundaries": [1], "transformationMatrix": rot90_scale2}
                ],
            },
        },
        "vertices": [[0, 0, 0], [10000, 0, 0]],
    }


def test_geometry_templates(tmp_path):
    path = _write(tmp_path, "templates.city.json", _template_doc())
    meshes = {m.id: m for m in cms.read(path)}
    plain, turned = meshes["plain"], meshes["turned"]
    tv = np.asarray(_template_doc()["geometry-templates"]["vertices-templates"], float)
    # reference point (1000, 2000, 10) + template vertices (not scaled by "transform")
    np.testing.assert_allclose(np.sort(plain.real_vertices, axis=0), np.sort(tv + [1000, 2000, 10], axis=0))
    assert plain.face_areas.sum() == pytest.approx(2 * (1 * 2 + 1 * 3 + 2 * 3))
    # rotated 90° about z, scaled 2, translated (5, 0, 1), then put at the reference point (1100, 2000, 10)
    M = np.asarray(_template_doc()["CityObjects"]["turned"]["geometry"][0]["transformationMatrix"], float).reshape(4, 4)
    expect = tv @ M[:3, :3].T + M[:3, 3] + [1100, 2000, 10]
    np.testing.assert_allclose(np.sort(turned.real_vertices, axis=0), np.sort(expect, axis=0), atol=1e-9)
    assert turned.face_areas.sum() == pytest.approx(4 * plain.face_areas.sum())
    for m in (plain, turned):
        assert m.attributes["lod"] == "2.1" and m.attributes["geometry_types"] == ["GeometryInstance"]
        assert m.truth_polygon_counts() == {"GroundSurface": 1, "RoofSurface": 1, "WallSurface": 4}
        assert [p.truth_surface for p in m.polygons][:2] == ["g", f"{m.id}/surface1"]
        assert [p.id for p in m.polygons] == [f"{m.id}/0/{k}" for k in range(6)]
    assert list(cms.read(path, lod="2.2")) == [] and len(list(cms.read(path, lod=2))) == 2


def test_installation_joins_its_building_and_multisolid(tmp_path):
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
    # the same cube again as a MultiSolid of one solid, as a second building
    g = doc["CityObjects"]["abc"]["geometry"][0]
    doc["CityObjects"]["ms"] = {
        "type": "Building",
        "geometry": [
            {
                "type": "MultiSolid",
                "lod": "2",
                "boundaries": [g["boundaries"]],
                "semantics": {"surfaces": g["semantics"]["surfaces"], "values": [g["semantics"]["values"]]},
            }
        ],
    }
    meshes = {m.id: m for m in cms.read(_write(tmp_path, "inst.city.json", doc))}
    assert set(meshes) == {"abc", "ms"}
    m = meshes["abc"]
    assert m.attributes["installations"] == ["inst"] and m.attributes["children"] == ["inst"]
    assert len(m.polygons) == 7 and m.polygons[-1].id == "inst/0/0"
    assert m.polygons[-1].truth == "OuterCeilingSurface" and m.polygons[-1].truth_surface == "inst/surface0"
    assert m.polygons[-1].attributes["object"] == "inst"
    assert m.face_areas.sum() == pytest.approx(6 * 100 + 20)
    assert meshes["ms"].truth_polygon_counts() == {"GroundSurface": 1, "RoofSurface": 1, "WallSurface": 4}
    assert meshes["ms"].face_areas.sum() == pytest.approx(600)
    assert m.crs.to_epsg() == 7415


def test_installation_without_parents_joins_the_building_that_names_it(tmp_path):
    """A part without "parents" is found through its parent's "children" (one index of the
    children, not a scan of every object per part): with 3 000 buildings and an
    installation per building, each joins its own building."""
    doc = _cube(extra_obj={"children": ["inst"]})
    doc["vertices"] += [[0, 0, 10000], [0, -2000, 10000], [10000, -2000, 10000], [10000, 0, 10000]]
    inst = {
        "type": "BuildingInstallation",
        "geometry": [{"type": "MultiSurface", "lod": "2", "boundaries": [[[8, 9, 10, 11]]]}],
    }
    objs = doc["CityObjects"]
    objs["inst"] = inst
    for k in range(3000):
        objs[f"b{k}"] = dict(objs["abc"], children=[f"i{k}"])
        objs[f"i{k}"] = inst
    meshes = {m.id: m for m in cms.read(_write(tmp_path, "kids.city.json", doc))}
    assert len(meshes) == 3001
    assert meshes["abc"].attributes["installations"] == ["inst"]
    assert all(meshes[f"b{k}"].attributes["installations"] == [f"i{k}"] for k in range(3000))
    assert all(len(m.polygons) == 7 for m in meshes.values())


# ============================================================== CityJSONSeq
def _poly_summary(meshes):
    return {
        m.id: (
            [p.id for p in m.polygons],
            [p.truth for p in m.polygons],
            [p.truth_surface for p in m.polygons],
            float(m.face_areas.sum()),
        )
        for m in meshes
    }


def test_jsonl_equals_the_same_buildings_as_cityjson(data_dir):
    """citygml4j wrote the same 100 buildings as CityJSON 2.0 and as CityJSONSeq."""
    seq = list(cms.read(_cj(data_dir) / C4J_SEQ))
    doc = list(cms.read(_cj(data_dir) / C4J_DOC))
    assert [m.id for m in seq] == [m.id for m in doc] and len(seq) == 100
    assert _poly_summary(seq) == _poly_summary(doc)
    for a, b in zip(seq, doc):
        np.testing.assert_allclose(np.sort(a.real_vertices, axis=0), np.sort(b.real_vertices, axis=0), atol=1e-9)
        assert a.attributes["feature"] == a.id and isinstance(a.attributes["line"], int)


def test_jsonl_equals_its_features_merged_into_one_document(data_dir, tmp_path):
    """3D BAG CityJSONSeq vs. the same features merged (vertex indices offset) into one CityJSON."""
    lines = (_cj(data_dir) / BAG).read_text().splitlines()
    header = json.loads(lines[0])
    merged = {k: header[k] for k in ("type", "version", "transform", "metadata")}
    merged["CityObjects"], merged["vertices"] = {}, []

    def shift(b, off):
        return [shift(x, off) for x in b] if isinstance(b, list) else b + off

    for line in lines[1:]:
        f = json.loads(line)
        off = len(merged["vertices"])
        for oid, o in f["CityObjects"].items():
            for g in o.get("geometry", []):
                g["boundaries"] = shift(g["boundaries"], off)
            merged["CityObjects"][oid] = o
        merged["vertices"] += f["vertices"]
    seq = list(cms.read(_cj(data_dir) / BAG))
    one = list(cms.read(_write(tmp_path, "merged.city.json", merged)))
    assert [m.id for m in seq] == [m.id for m in one] and len(seq) == 55
    assert _poly_summary(seq) == _poly_summary(one)
    for a, b in zip(seq, one):
        np.testing.assert_array_equal(a.origin, b.origin)
        np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-9)
        assert a.crs == b.crs == pyproj.CRS.from_epsg(7415)


def test_jsonl_streams_line_by_line(data_dir, tmp_path, caplog):
    """Buildings come out as the lines are read, in groups of at most ``GROUP_MESHES``
    objects (their meshes built together), long before the end of the file; a broken
    line is reported (warning naming the file and line, ``meta["failed_features"]``) and
    skipped."""
    from citymesh_seg.io.cityjson.objects import GROUP_MESHES

    lines = (_cj(data_dir) / C4J_SEQ).read_text().splitlines()
    path = _write(
        tmp_path, "broken.city.jsonl", "\n".join(lines[:4] + ['{"type": "CityJSONFeature", oops'] + lines[4:])
    )
    stream = cms.open_stream(path)
    with caplog.at_level(logging.WARNING, logger="citymesh_seg.io.cityjson"):
        got = [next(stream) for _ in range(3)]
        assert len(got) == 3 and 3 <= stream.meta["n_features"] <= GROUP_MESHES < 100
        got += list(stream)
    assert len(got) == 100 and stream.meta["n_features"] == 100  # all 100 features of the file
    ((line, msg),) = stream.meta["failed_features"]
    assert line == 5 and "line 5" in msg and "column" in msg, msg
    assert any(path in r.getMessage() and "line 5 skipped" in r.getMessage() for r in caplog.records)


# ============================================================== CRS
def test_geographic_crs_is_converted_to_metres(tmp_path):
    """A 10 m x 10 m x 5 m box given in EPSG:4979 (lon, lat, ellipsoidal height)."""
    lon0, lat0 = 8.5, 47.4
    dlat = 10 / 111_200.0
    dlon = 10 / (111_320.0 * np.cos(np.radians(lat0)))
    v = [
        [lon0, lat0, 500],
        [lon0 + dlon, lat0, 500],
        [lon0 + dlon, lat0 + dlat, 500],
        [lon0, lat0 + dlat, 500],
        [lon0, lat0, 505],
        [lon0 + dlon, lat0, 505],
        [lon0 + dlon, lat0 + dlat, 505],
        [lon0, lat0 + dlat, 505],
    ]
    doc = _cube(
        transform={"scale": [1e-9, 1e-9, 0.001], "translate": [0.0, 0.0, 0.0]},
        metadata={"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/4979"},
    )
    doc["vertices"] = [[round(x / 1e-9), round(y / 1e-9), round(z / 0.001)] for x, y, z in v]
    path = _write(tmp_path, "geo.city.json", doc)
    stream = cms.open_stream(path)
    (m,) = stream
    assert stream.meta["crs"].to_epsg() == 4979 and m.source_crs.to_epsg() == 4979
    assert m.crs.is_projected and "UTM zone 32N" in m.crs.name and stream.meta["metric_crs"] == m.crs
    assert m.face_areas.sum() == pytest.approx(2 * 100 + 4 * 50, rel=0.01)
    assert np.ptp(m.real_vertices[:, 2]) == pytest.approx(5, abs=1e-6)
    (m2,) = cms.read(path, target_crs="EPSG:32632")
    assert m2.crs.to_epsg() == 32632
    np.testing.assert_allclose(m2.face_areas.sum(), m.face_areas.sum(), rtol=1e-6)
    # written back in its source CRS (degrees, 1e-9 scale) and read again: same metres within 1 mm
    out = tmp_path / "geo_out.city.json"
    write_cityjson([m], out)
    w = json.loads(out.read_text())
    assert w["metadata"]["referenceSystem"].endswith("/4979") and w["transform"]["scale"][0] == 1e-9
    (m3,) = cms.read(out)
    np.testing.assert_allclose(m3.real_vertices, m.real_vertices, atol=1e-3)


def test_crs_option_assigns_or_overrides(tmp_path):
    doc = _cube()
    del doc["metadata"]
    path = _write(tmp_path, "nocrs.city.json", doc)
    (m,) = cms.read(path)
    assert m.crs is None and m.source_crs is None
    (m,) = cms.read(path, crs="EPSG:28992")
    assert m.crs.to_epsg() == 28992
    with pytest.raises(CRSError) as ei:
        list(cms.read(path, target_crs="EPSG:32631"))
    assert path in str(ei.value) and "crs=" in str(ei.value)
    bad = _write(tmp_path, "badcrs.city.json", _cube(metadata={"referenceSystem": "urn:ogc:def:crs:XYZ::1234"}))
    (m,) = cms.read(bad, crs=pyproj.CRS.from_epsg(7415))
    assert m.crs.to_epsg() == 7415


# ============================================================== writer
def test_writer_round_trip_zurich(zurich, tmp_path):
    out = tmp_path / "zurich_out.city.json"
    summary = cms.save(zurich, out)
    assert summary["buildings"] == 161 and summary["polygons"] == 2039
    doc = json.loads(out.read_text())
    # structure
    assert doc["type"] == "CityJSON" and doc["version"] == "2.0"
    assert doc["transform"]["scale"] == [0.001, 0.001, 0.001]
    assert doc["metadata"]["referenceSystem"] == "https://www.opengis.net/def/crs/EPSG/0/2056"
    v = doc["vertices"]
    assert all(isinstance(c, int) for p in v for c in p) and min(c for p in v for c in p) == 0
    assert len({tuple(p) for p in v}) == len(v) == 3670  # deduplicated: exactly the input's vertices
    parts = {k: o for k, o in doc["CityObjects"].items() if o["type"] == "BuildingPart"}
    parents = {k: o for k, o in doc["CityObjects"].items() if o["type"] == "Building"}
    assert len(parts) == 161 and len(parents) == 49
    for k, o in parts.items():
        (g,) = o["geometry"]
        assert g["type"] == "MultiSurface" and g["lod"] == "2"
        assert len(g["semantics"]["values"]) == len(g["boundaries"])
        assert all(0 <= i < len(g["semantics"]["surfaces"]) for i in g["semantics"]["values"])
        assert k in parents[o["parents"][0]]["children"]
    # read back: same polygons, classes, areas, CRS, coordinates within 1 mm
    back = list(cms.read(out))
    assert _n_polys(back) == 2039 and polygon_classes(back) == polygon_classes(zurich)
    a0 = sum(p.area for m in zurich for p in m.polygons)
    assert sum(p.area for m in back for p in m.polygons) == pytest.approx(a0, rel=1e-6)
    assert sum(m.face_areas.sum() for m in back) == pytest.approx(sum(m.face_areas.sum() for m in zurich), rel=1e-6)
    by_id = {m.id: m for m in back}
    worst = 0.0
    for m in zurich:
        b = by_id[m.id]
        assert b.crs == m.crs and b.attributes["parent"] == m.attributes["parent"]
        assert b.attributes["attributes"] == m.attributes["attributes"]
        assert [p.truth_surface for p in b.polygons] == [p.truth_surface for p in m.polygons]
        for p, q in zip(m.polygons, b.polygons):
            for r, s in zip(p.rings, q.rings):
                worst = max(worst, float(np.abs((r + m.origin) - (s + b.origin)).max()))
    assert worst <= 1e-3


def test_writer_solid_classes_and_flatten(rotterdam, data_dir, tmp_path):
    c4j = list(cms.read(_cj(data_dir) / C4J_DOC))[:5]
    out = tmp_path / "solid.json"
    write_cityjson(c4j, out, geometry="Solid", lod="2.2", parts="flatten")
    doc = json.loads(out.read_text())
    for o in doc["CityObjects"].values():
        (g,) = o["geometry"]
        assert g["type"] == "Solid" and g["lod"] == "2.2" and len(g["boundaries"]) == 1
        assert len(g["semantics"]["values"]) == 1 and len(g["semantics"]["values"][0]) == len(g["boundaries"][0])
    back = list(cms.read(out))
    assert _poly_summary(back).keys() == _poly_summary(c4j).keys()
    assert polygon_classes(back) == polygon_classes(c4j)
    assert "referenceSystem" in doc["metadata"] and doc["metadata"]["referenceSystem"].endswith("/3068")
    # classes from a callable (what the segmentation export passes): every polygon a "roof"
    out2 = tmp_path / "classes.city.json"
    write_cityjson(rotterdam, out2, classes=lambda m: ["roof"] * len(m.polygons))
    doc2 = json.loads(out2.read_text())
    for o in doc2["CityObjects"].values():
        assert o["geometry"][0]["semantics"]["surfaces"] == [{"type": "RoofSurface"}]
    assert polygon_classes(cms.read(out2)) == {"RoofSurface": 236}
    # a single mesh with one class per polygon, None = no semantics
    m = rotterdam[0]
    cls = ["WallSurface"] * (len(m.polygons) - 1) + [None]
    out3 = tmp_path / "one.city.json"
    write_cityjson(m, out3, classes=cls)
    (b,) = cms.read(out3)
    assert [p.truth for p in b.polygons] == cls
    with pytest.raises(ValueError, match="not a CityJSON building surface type"):
        write_cityjson(m, tmp_path / "bad.city.json", classes=["Roofy"] * len(m.polygons))
    with pytest.raises(ValueError, match="entries for its"):
        write_cityjson(m, tmp_path / "bad.city.json", classes=["roof"])
    assert not (tmp_path / "bad.city.json").exists()


def test_writer_refuses_to_overwrite_its_input(data_dir, tmp_path):
    src = tmp_path / "rotterdam_copy.city.json"  # a copy in tmp_path, so the shared file is never at risk
    shutil.copyfile(_cj(data_dir) / ROTTERDAM, src)
    before = hashlib.sha256(src.read_bytes()).hexdigest()
    meshes = list(cms.read(src))
    with pytest.raises(InputError) as ei:
        cms.save(meshes, src)
    assert str(src) in str(ei.value) and "overwrite" in str(ei.value)
    assert hashlib.sha256(src.read_bytes()).hexdigest() == before
    os.link(src, tmp_path / "hardlink.json")  # the same file under another name
    with pytest.raises(InputError):
        cms.save(meshes, tmp_path / "hardlink.json")


def test_writer_leaves_nothing_half_written(rotterdam, tmp_path):
    out = tmp_path / "out.city.json"
    out.write_text("old content")
    bad = rotterdam[0].replace(attributes={**rotterdam[0].attributes, "attributes": {"x": object()}})
    with pytest.raises(TypeError):
        write_cityjson([bad] + rotterdam[1:], out)
    assert out.read_text() == "old content"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.city.json"]  # no temporary file left
    # the same building twice: written twice under unique ids (results.unique_ids)
    write_cityjson([rotterdam[0], rotterdam[0]], out)
    doc = json.loads(out.read_text())
    assert set(doc["CityObjects"]) == {rotterdam[0].id, rotterdam[0].id + "_2"}


# ============================================================== bad input
def _broken_cases():
    good = json.dumps(_cube())
    idx = _cube()
    idx["CityObjects"]["abc"]["geometry"][0]["boundaries"][0][3][0] = [1, 2, 999, 5]
    nan = _cube()
    nan["vertices"][2] = [float("nan"), 0, 0]
    inf = _cube()
    inf["vertices"][5] = [0, float("inf"), 0]
    novert = _cube()
    del novert["vertices"]
    notype = _cube()
    del notype["type"]
    sem = _cube()
    sem["CityObjects"]["abc"]["geometry"][0]["semantics"]["values"] = [[0, 1, 2, 7, 2, 2]]
    tmpl = _cube()
    tmpl["CityObjects"]["abc"]["geometry"] = [
        {"type": "GeometryInstance", "template": 3, "boundaries": [0], "transformationMatrix": [1, 0, 0, 0] * 4}
    ]
    two = _cube()
    two["vertices"][1] = [1, 2]
    nest = _cube()
    nest["CityObjects"]["abc"]["geometry"][0]["type"] = "MultiSurface"
    crs = _cube(metadata={"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/999999"})
    return {
        # name: (file name, content, error type, strings the message must contain)
        "not json": (
            "a.city.json",
            good.replace('"Building"', "Building", 1),
            InputError,
            ["not valid JSON", "line 1 column"],
        ),
        "truncated": ("a.city.json", good[: len(good) // 2], InputError, ["ends early", "truncated"]),
        "empty": ("a.city.json", "", InputError, ["empty"]),
        "xml": ("a.json", '<?xml version="1.0"?><CityModel/>', InputError, ["XML", ".gml"]),
        "binary": ("a.json", b"\x89PNG\r\n\x1a\n\x00\x00", InputError, ["not UTF-8"]),
        "not cityjson": ("a.json", json.dumps(notype), InputError, ['"type": "CityJSON"']),
        "geojson": (
            "a.json",
            json.dumps({"type": "FeatureCollection", "features": []}),
            InputError,
            ["FeatureCollection", "not a CityJSON"],
        ),
        "feature alone": (
            "a.json",
            json.dumps({"type": "CityJSONFeature", "CityObjects": {}, "vertices": []}),
            InputError,
            ["CityJSONFeature", "header"],
        ),
        "missing vertices": ("a.json", json.dumps(novert), InputError, ['no "vertices"']),
        "index out of range": (
            "a.json",
            json.dumps(idx),
            GeometryError,
            [
                "CityObjects['abc'].geometry[0].boundaries[0][3][0]",
                "vertex index 999 out of range (the file has 8 vertices)",
            ],
        ),
        "nan": ("a.json", json.dumps(nan), GeometryError, ["vertices[2]", "not finite"]),
        "inf": ("a.json", json.dumps(inf), GeometryError, ["vertices[5]", "not finite"]),
        "vertex of 2 numbers": ("a.json", json.dumps(two), GeometryError, ["vertices[1]", "not 3 numbers"]),
        "unknown crs": ("a.json", json.dumps(crs), CRSError, ["metadata.referenceSystem", "999999", "crs="]),
        "semantics index": (
            "a.json",
            json.dumps(sem),
            InputError,
            ["CityObjects['abc'].geometry[0].semantics.values[0][3]", "7"],
        ),
        "template index": (
            "a.json",
            json.dumps(tmpl),
            InputError,
            ["template 3 does not exist", "no geometry-templates"],
        ),
        "wrong nesting": ("a.json", json.dumps(nest), InputError, ["MultiSurface", "[surface][ring][vertex index]"]),
    }


@pytest.mark.parametrize("case", sorted(_broken_cases()))
def test_bad_input_names_file_place_and_fix(tmp_path, case):
    name, content, etype, needles = _broken_cases()[case]
    path = _write(tmp_path, name, content)
    with pytest.raises(etype) as ei:
        list(cms.read(path))
    msg = str(ei.value)
    assert msg.startswith(path + ":"), msg
    assert ei.value.fix, msg  # every error says what to do
    for n in needles:
        assert n in msg, msg


def _seq_lines():
    doc = _cube()
    header = {
        "type": "CityJSON",
        "version": "2.0",
        "transform": doc["transform"],
        "metadata": doc["metadata"],
        "CityObjects": {},
        "vertices": [],
    }
    feat = {"type": "CityJSONFeature", "id": "abc", "CityObjects": doc["CityObjects"], "vertices": doc["vertices"]}
    return json.dumps(header), json.dumps(feat), feat


def test_bad_cityjsonseq_lines(tmp_path):
    header, feature, feat = _seq_lines()
    ok = _write(
        tmp_path, "ok.city.jsonl", "\n".join([header, feature, feature, feature.replace('"abc"', '"abd"')]) + "\n"
    )
    assert [m.id for m in cms.read(ok)] == ["abc", "abc", "abd"]  # (two features may repeat an id)

    def fails(name, text, *needles, etype=InputError):
        p = _write(tmp_path, name, text)
        with pytest.raises(etype) as ei:
            list(cms.read(p))
        msg = str(ei.value)
        assert msg.startswith(p + ":") and ei.value.fix, msg
        for n in needles:
            assert n in msg, msg

    def skips(name, text, line, *needles):
        """A broken feature line beside good ones: reported and skipped, the rest is read."""
        p = _write(tmp_path, name, text)
        s = cms.open_stream(p)
        assert [m.id for m in s] == ["abc"], name
        ((ln, msg),) = s.meta["failed_features"]
        assert ln == line and f"line {line}" in msg, msg
        for n in needles:
            assert n in msg, msg

    skips("trunc.jsonl", header + "\n" + feature + "\n" + feature[:200], 3, "truncated")
    skips("middle.jsonl", "\n".join([header, feature[:200], feature]), 2, "one complete JSON object")
    # nothing but broken features: the file fails with the first error
    fails(
        "allbad.jsonl",
        "\n".join([header, feature[:200], feature[:100]]),
        "line 2",
        "one complete JSON object",
        "1 more errors",
    )
    fails("first.jsonl", "\n".join([feature, feature]), "line 1", "CityJSONFeature", "header")
    fails("twoheaders.jsonl", "\n".join([header, header]), "line 2", "second CityJSON header")
    novert = dict(feat)
    del novert["vertices"]
    fails("novert.jsonl", "\n".join([header, json.dumps(novert)]), "line 2", '"vertices"')
    idx = json.loads(feature)
    idx["CityObjects"]["abc"]["geometry"][0]["boundaries"][0][1][0][2] = 42
    fails(
        "idx.jsonl",
        "\n".join([header, json.dumps(idx)]),
        "line 2: CityObjects['abc'].geometry[0].boundaries[0][1][0]",
        "42 out of range (the feature has 8 vertices)",
        etype=GeometryError,
    )
    fails("empty.jsonl", "\n\n", "empty")


def test_pretty_printed_cityjson_named_jsonl_and_seq_named_json(tmp_path):
    doc = _cube()
    (m,) = cms.read(_write(tmp_path, "pretty.jsonl", json.dumps(doc, indent=2)))
    header, feature, _ = _seq_lines()
    (m2,) = cms.read(_write(tmp_path, "seq.city.json", header + "\n" + feature + "\n"))
    assert m.id == m2.id == "abc"
    np.testing.assert_allclose(m.real_vertices, m2.real_vertices)
    assert m.face_areas.sum() == pytest.approx(600)


@pytest.mark.parametrize(
    "name, opts",
    [
        ("3dbag/5870_ext.jsonl", {}),
        ("citygml4j/lod2_buildings_v2.json", {}),
        ("citygml4j/lod2_buildings_as_CityJSON_features.jsonl", {}),
        (ZURICH, {}),
        (MULTILOD, {"lod": 1}),
        ("denhaag/DH_01_subs.city.json", {}),
    ],
)
def test_meshes_built_in_groups_equal_meshes_built_one_by_one(data_dir, monkeypatch, name, opts):
    """The reader builds the meshes of up to 32 objects (across CityJSONSeq lines too)
    in one pass (``BuildingMesh.from_polygons_many``): every mesh and the reader's
    meta equal those of a run that builds each object's mesh on its own."""
    from citymesh_seg.io.cityjson import objects

    path = data_dir / "cityjson" / name
    stream = cms.open_stream(path, **opts)
    grouped = list(stream)
    monkeypatch.setattr(objects, "GROUP_MESHES", 1)
    alone_stream = cms.open_stream(path, **opts)
    alone = list(alone_stream)
    assert len(grouped) == len(alone) >= 2
    assert stream.meta == alone_stream.meta
    for a, b in zip(grouped, alone):
        assert a.id == b.id and a.n_faces == b.n_faces > 0
        for f in ("vertices", "faces", "face_polygon", "origin"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        assert (a.truth is None and b.truth is None) or list(a.truth) == list(b.truth)
        assert [(p.id, p.truth, p.truth_surface, p.attributes) for p in a.polygons] == [
            (p.id, p.truth, p.truth_surface, p.attributes) for p in b.polygons
        ]
        assert all(
            np.array_equal(r, s) for p, q in zip(a.polygons, b.polygons) for r, s in zip(p.rings, q.rings, strict=True)
        )
        assert dict(a.attributes) == dict(b.attributes) and a.skipped == b.skipped and a.crs == b.crs
