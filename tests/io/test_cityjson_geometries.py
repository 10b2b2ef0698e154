"""One geometry per object and LoD in the CityJSON reader (contract rule).

Public city models give an object a MultiSurface *and* a Solid of the same surfaces
at LoD 2; reading every geometry at the chosen LoD read every polygon twice. The
fixtures are made here in ``tmp_path``: a 10 m cube whose six faces are given twice,
with variations of which copy has semantics, the order in the file, the start vertex
and orientation of the rings, and vertices repeated within 1 mm.
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.io.cityjson import DUPLICATE_TOL

CUBE_AREA = 600.0  # m²: six 10 m x 10 m faces
# vertex indices of the cube's faces, outward
V = [
    [0, 0, 0],
    [10000, 0, 0],
    [10000, 10000, 0],
    [0, 10000, 0],
    [0, 0, 10000],
    [10000, 0, 10000],
    [10000, 10000, 10000],
    [0, 10000, 10000],
]
FACES = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
CLASSES = ["GroundSurface", "RoofSurface", "WallSurface", "WallSurface", "WallSurface", "WallSurface"]
SEM = {
    "surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}],
    "values": [0, 1, 2, 2, 2, 2],
}


def _other_copy(faces, offset=0):
    """The same faces, each ring started at another vertex and reversed twice over (= same
    orientation) or once (reversed), indices shifted by ``offset`` (a second set of vertices)."""
    out = []
    for k, f in enumerate(faces):
        r = f[2:] + f[:2]
        if k % 2:
            r = r[::-1]
        out.append([[i + offset for i in r]])
    return out


def _doc(objects, vertices=None):
    return {
        "type": "CityJSON",
        "version": "2.0",
        "transform": {"scale": [0.001, 0.001, 0.001], "translate": [85000.0, 447000.0, 0.0]},
        "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"},
        "CityObjects": objects,
        "vertices": vertices if vertices is not None else V,
    }


def _ms(faces, sem=True, lod="2"):
    g = {"type": "MultiSurface", "lod": lod, "boundaries": faces}
    if sem:
        g["semantics"] = {"surfaces": SEM["surfaces"], "values": list(SEM["values"])}
    return g


def _solid(faces, sem=True, lod="2"):
    g = {"type": "Solid", "lod": lod, "boundaries": [faces]}
    if sem:
        g["semantics"] = {"surfaces": SEM["surfaces"], "values": [list(SEM["values"])]}
    return g


def _read(tmp_path, doc, name="dup.city.json", **opts):
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    stream = cms.open_stream(p, **opts)
    return {m.id: m for m in stream}, stream.meta


def _assert_cube_once(m, truth_geometry: int):
    """Six polygons, 600 m² of triangles and of polygons, classes from ``truth_geometry``."""
    assert len(m.polygons) == 6 and m.skipped == ()  # nothing left for the triangulation to drop
    assert [p.id for p in m.polygons] == [f"{m.id}/{truth_geometry}/{k}" for k in range(6)]
    assert m.face_areas.sum() == pytest.approx(CUBE_AREA)
    assert sum(p.area for p in m.polygons) == pytest.approx(CUBE_AREA)
    assert [p.truth for p in m.polygons] == CLASSES


def test_multisurface_with_semantics_and_solid_without_are_read_once(tmp_path):
    """The public-model case: MultiSurface with semantics, then a Solid of the same faces
    (other start vertices and orientations, its own copies of the vertices)."""
    verts = V + V  # the Solid references the second copy of every vertex
    doc = _doc(
        {"b": {"type": "Building", "geometry": [_ms([[f] for f in FACES]), _solid(_other_copy(FACES, 8), sem=False)]}},
        verts,
    )
    meshes, meta = _read(tmp_path, doc)
    m = meshes["b"]
    _assert_cube_once(m, truth_geometry=0)
    assert m.truth_polygon_counts() == {"GroundSurface": 1, "RoofSurface": 1, "WallSurface": 4}
    ((desc, reason),) = m.attributes["skipped_geometries"]
    assert "b/geometry[1] (Solid, 6 surfaces, without semantics)" in desc
    assert "b/geometry[0] (MultiSurface" in reason and "with semantics" in reason
    assert m.attributes["geometry_types"] == ["MultiSurface", "Solid"]  # the input was a closed shell
    assert meta["skipped_geometries"] == 1


def test_solid_with_semantics_wins_over_an_earlier_multisurface_without(tmp_path, caplog):
    doc = _doc(
        {"b": {"type": "Building", "geometry": [_ms(_other_copy(FACES), sem=False), _solid([[f] for f in FACES])]}}
    )
    with caplog.at_level(logging.WARNING, logger="citymesh_seg.io.cityjson"):
        meshes, meta = _read(tmp_path, doc)
    m = meshes["b"]
    _assert_cube_once(m, truth_geometry=1)
    assert m.attributes["geometry_types"] == ["Solid"]
    assert "b/geometry[0] (MultiSurface" in m.attributes["skipped_geometries"][0][0]
    # one warning per file that says what was left out and why
    assert "1 geometry left out as duplicates" in caplog.text and "b/geometry[0]" in caplog.text


def test_without_semantics_the_solid_is_taken(tmp_path):
    doc = _doc(
        {
            "b": {
                "type": "Building",
                "geometry": [_ms(_other_copy(FACES), sem=False), _solid([[f] for f in FACES], sem=False)],
            }
        }
    )
    m = _read(tmp_path, doc)[0]["b"]
    assert [p.id for p in m.polygons] == [f"b/1/{k}" for k in range(6)]
    assert m.truth is None and m.face_areas.sum() == pytest.approx(CUBE_AREA)
    assert m.attributes["geometry_types"] == ["Solid"] and len(m.attributes["skipped_geometries"]) == 1


def test_both_with_semantics_and_same_type_the_first_in_the_file(tmp_path):
    doc = _doc({"b": {"type": "Building", "geometry": [_ms([[f] for f in FACES]), _ms(_other_copy(FACES))]}})
    m = _read(tmp_path, doc)[0]["b"]
    _assert_cube_once(m, truth_geometry=0)
    assert m.attributes["geometry_types"] == ["MultiSurface"]


def test_vertices_within_1mm_are_the_same_beyond_not(tmp_path):
    """The second copy's vertices 0.4 mm east of the first: duplicates; 5 mm: other surfaces."""
    for shift_mm, duplicate in ((0.4, True), (5.0, False)):
        # a 0.1 mm transform, so that 0.4 mm is representable
        verts = [[c * 10 for c in v] for v in V] + [[x * 10 + round(shift_mm * 10), y * 10, z * 10] for x, y, z in V]
        doc = _doc(
            {
                "b": {
                    "type": "Building",
                    "geometry": [_ms([[f] for f in FACES]), _solid(_other_copy(FACES, 8), sem=False)],
                }
            },
            verts,
        )
        doc["transform"]["scale"] = [0.0001, 0.0001, 0.0001]
        m = _read(tmp_path, doc, name=f"shift{shift_mm}.city.json")[0]["b"]
        if duplicate:
            assert len(m.polygons) == 6 and len(m.attributes["skipped_geometries"]) == 1
            assert m.face_areas.sum() == pytest.approx(CUBE_AREA)
        else:  # two real shells 5 mm apart: both read, nothing recorded as a duplicate
            assert "skipped_geometries" not in m.attributes and len(m.polygons) == 12
            assert sum(p.area for p in m.polygons) == pytest.approx(2 * CUBE_AREA)
    assert DUPLICATE_TOL == 1e-3


def test_complementary_geometries_at_the_same_lod_are_both_read(tmp_path):
    """A Solid cube and a MultiSurface canopy (other surfaces) at LoD 2: nothing is lost."""
    verts = V + [[0, 0, 10000], [0, -2000, 10000], [10000, -2000, 10000], [10000, 0, 10000]]
    canopy = {
        "type": "MultiSurface",
        "lod": "2",
        "boundaries": [[[8, 9, 10, 11]]],
        "semantics": {"surfaces": [{"type": "OuterCeilingSurface"}], "values": [0]},
    }
    doc = _doc({"b": {"type": "Building", "geometry": [_solid([[f] for f in FACES]), canopy]}}, verts)
    m = _read(tmp_path, doc)[0]["b"]
    assert "skipped_geometries" not in m.attributes
    assert len(m.polygons) == 7 and m.face_areas.sum() == pytest.approx(CUBE_AREA + 20)
    assert m.attributes["geometry_types"] == ["Solid", "MultiSurface"]
    # which polygon came from which geometry, so that a writer can keep the Solid a Solid
    assert [p.attributes["geometry"] for p in m.polygons] == ["Solid"] * 6 + ["MultiSurface"]


def test_partly_duplicate_geometry_keeps_only_its_new_surfaces(tmp_path):
    """A MultiSurface that repeats the roof of the cube and adds a canopy: the roof once."""
    verts = V + [[0, 0, 10000], [0, -2000, 10000], [10000, -2000, 10000], [10000, 0, 10000]]
    extra = {
        "type": "MultiSurface",
        "lod": "2",
        "boundaries": [[[5, 6, 7, 4]], [[8, 9, 10, 11]]],
        "semantics": {"surfaces": [{"type": "RoofSurface"}, {"type": "OuterCeilingSurface"}], "values": [0, 1]},
    }
    doc = _doc({"b": {"type": "Building", "geometry": [_solid([[f] for f in FACES]), extra]}}, verts)
    m = _read(tmp_path, doc)[0]["b"]
    assert [p.id for p in m.polygons] == [f"b/0/{k}" for k in range(6)] + ["b/1/1"]
    assert m.face_areas.sum() == pytest.approx(CUBE_AREA + 20)
    ((desc, reason),) = m.attributes["skipped_geometries"]
    assert desc.startswith("1 of the 2 surfaces of b/geometry[1]") and "other surfaces are kept" in reason


def test_other_lods_and_single_geometries_are_untouched(tmp_path):
    """LoD 1 and LoD 2 of the same object are not duplicates of each other: lod= picks one."""
    doc = _doc(
        {
            "b": {
                "type": "Building",
                "geometry": [_solid([[f] for f in FACES], lod="1"), _ms(_other_copy(FACES), lod="2")],
            }
        }
    )
    for lod, gi in ((None, 1), (1, 0), ("2", 1)):
        m = _read(tmp_path, doc, lod=lod)[0]["b"]
        assert [p.id for p in m.polygons] == [f"b/{gi}/{k}" for k in range(6)]
        assert "skipped_geometries" not in m.attributes


def test_installation_geometries_follow_the_same_rule(tmp_path):
    """A BuildingInstallation (a 2 m x 10 m canopy) given as a MultiSurface and again as part
    of a second MultiSurface without semantics: read once, recorded on its building."""
    verts = V + [[0, 0, 10000], [0, -2000, 10000], [10000, -2000, 10000], [10000, 0, 10000]]
    sem = {"surfaces": [{"type": "OuterCeilingSurface"}], "values": [0]}
    doc = _doc(
        {
            "b": {"type": "Building", "children": ["inst"], "geometry": [_solid([[f] for f in FACES])]},
            "inst": {
                "type": "BuildingInstallation",
                "parents": ["b"],
                "geometry": [
                    {"type": "MultiSurface", "lod": "2", "boundaries": [[[11, 10, 9, 8]]]},
                    {"type": "MultiSurface", "lod": "2", "boundaries": [[[8, 9, 10, 11]]], "semantics": sem},
                ],
            },
        },
        verts,
    )
    m = _read(tmp_path, doc)[0]["b"]
    assert len(m.polygons) == 7 and m.polygons[-1].id == "inst/1/0"
    assert m.polygons[-1].truth == "OuterCeilingSurface" and m.polygons[-1].attributes["object"] == "inst"
    assert m.face_areas.sum() == pytest.approx(CUBE_AREA + 20)
    assert "inst/geometry[0] (MultiSurface" in m.attributes["skipped_geometries"][0][0]


def test_cityjsonseq_feature_with_two_geometries(tmp_path):
    doc = _doc(
        {"b": {"type": "Building", "geometry": [_ms([[f] for f in FACES]), _solid(_other_copy(FACES), sem=False)]}}
    )
    header = {k: doc[k] for k in ("type", "version", "transform", "metadata")}
    header.update({"CityObjects": {}, "vertices": []})
    feat = {"type": "CityJSONFeature", "id": "b", "CityObjects": doc["CityObjects"], "vertices": V}
    p = tmp_path / "dup.city.jsonl"
    p.write_text(json.dumps(header) + "\n" + json.dumps(feat) + "\n")
    (m,) = cms.read(p)
    _assert_cube_once(m, truth_geometry=0)
    assert len(m.attributes["skipped_geometries"]) == 1


def test_triangle_area_equals_distinct_polygon_area_on_every_shared_file(data_dir):
    """No shared CityJSON file has duplicate geometries: nothing is skipped, every polygon
    of a mesh is distinct, and the triangles cover the source polygons (within 1e-5 of
    the file's area: 3D BAG and Zurich have slightly non-planar polygons, whose Newell
    area differs from their triangles' by up to 5e-5 of a building's area)."""
    files = sorted(p for p in (data_dir / "cityjson").rglob("*") if p.name.endswith((".json", ".jsonl")))
    assert len(files) >= 9
    for path in files:
        meshes = list(cms.read(path))
        assert not any(m.attributes.get("skipped_geometries") for m in meshes), path
        for m in meshes:
            keys = {tuple(np.round(np.sort(np.concatenate(p.rings) + m.origin, axis=0), 3).ravel()) for p in m.polygons}
            assert len(keys) == len(m.polygons), (path, m.id)  # every polygon distinct
        if meshes:
            tri = sum(float(m.face_areas.sum()) for m in meshes)
            assert tri == pytest.approx(sum(p.area for m in meshes for p in m.polygons), rel=1e-5), path
