"""CityJSONStream: CityJSON / CityJSONSeq written building by building (issue 13)."""

from __future__ import annotations

import json
import logging
import os
import tracemalloc

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg import io as cio
from citymesh_seg.errors import CRSError, InputError
from citymesh_seg.io.cityjson import write_cityjson
from citymesh_seg.io.cityjson.stream import CityJSONStream
from tests.io.test_cityjson_write import _cj, _cube_mesh, check_cityjson, validate_officially

ZURICH = "zurich/zurich_subset_lod2.json"
BAG = "3dbag/5870_ext.jsonl"


def _chunks(items, n):
    return [items[i : i + n] for i in range(0, len(items), n)]


def _leftovers(folder) -> list:
    return sorted(p for p in os.listdir(folder) if ".citymesh-" in p)


@pytest.mark.parametrize("name", [ZURICH, BAG])
def test_several_writes_give_the_one_shot_document(data_dir, tmp_path, name):
    meshes = list(cms.read(_cj(data_dir, name)))
    one, many = tmp_path / "one.city.json", tmp_path / "many.city.json"
    write_cityjson(meshes, one)
    with cio.open_writer(many) as s:
        assert isinstance(s, CityJSONStream)
        for part in _chunks(meshes, 7):
            s.write(part)
    assert many.read_bytes() == one.read_bytes()
    doc = json.loads(many.read_text())
    check_cityjson(doc)
    assert min(min(v) for v in zip(*doc["vertices"])) == 0
    assert _leftovers(tmp_path) == []


def test_stream_output_validates(data_dir, tmp_path):
    meshes = list(cms.read(_cj(data_dir, BAG)))
    out = tmp_path / "bag.city.json"
    with cio.open_writer(out) as s:
        for m in meshes:
            s.write([m])
    validate_officially(json.loads(out.read_text()), tmp_path)


def test_indented_text_is_json_dump_of_the_document(data_dir, tmp_path):
    meshes = list(cms.read(_cj(data_dir, ZURICH)))[:20]
    for indent in (0, 2):
        a, b = tmp_path / f"i{indent}.city.json", tmp_path / "c.city.json"
        write_cityjson(meshes, a, indent=indent)
        write_cityjson(meshes, b)
        doc = json.loads(b.read_text())
        assert a.read_text() == json.dumps(doc, indent=indent, separators=None if indent else (",", ":"))


def test_one_building_keeps_the_transform_of_its_minimum(tmp_path):
    m = _cube_mesh()
    out = tmp_path / "one.city.json"
    write_cityjson(m, out)
    doc = json.loads(out.read_text())
    assert doc["transform"]["translate"] == [500000.0, 5700000.0, 40.0]
    assert len(doc["vertices"]) == 8 and min(min(v) for v in doc["vertices"]) == 0


def test_jsonl_reads_back_to_the_same_buildings(data_dir, tmp_path):
    meshes = list(cms.read(_cj(data_dir, ZURICH)))
    seq, doc = tmp_path / "z.city.jsonl", tmp_path / "z.city.json"
    with cio.open_writer(seq) as s:
        for part in _chunks(meshes, 10):
            s.write(part)
    write_cityjson(meshes, doc)
    lines = seq.read_text().splitlines()
    header = json.loads(lines[0])
    assert header["type"] == "CityJSON" and header["CityObjects"] == {} and header["vertices"] == []
    assert "geographicalExtent" in header["metadata"] and len(lines) == len(meshes) + 1
    assert all(json.loads(x)["type"] == "CityJSONFeature" for x in lines[1:])
    a, b = list(cms.read(seq)), list(cms.read(doc))
    assert [x.id for x in a] == [x.id for x in b] == [m.id for m in meshes]
    for x, y, m in zip(a, b, meshes):
        assert [p.truth for p in x.polygons] == [p.truth for p in m.polygons]
        assert x.attributes.get("parent") == m.attributes.get("parent")
        assert x.attributes.get("attributes") == m.attributes.get("attributes")
        np.testing.assert_allclose(x.real_vertices, y.real_vertices, atol=1e-6)
        np.testing.assert_allclose(x.real_vertices, m.real_vertices, atol=5e-4 + 1e-6)
    # every child named exists and names its parent
    objs = {}
    for x in lines[1:]:
        objs.update(json.loads(x)["CityObjects"])
    for oid, o in objs.items():
        for c in o.get("children", ()):
            assert objs[c]["parents"] == [oid]


def test_ids_are_unique_across_writes_and_parts_follow_their_parent(data_dir, tmp_path, caplog):
    meshes = list(cms.read(_cj(data_dir, ZURICH)))[:12]
    out = tmp_path / "twice.city.json"
    with caplog.at_level(logging.WARNING), cio.open_writer(out) as s:
        s.write(meshes)
        s.write(meshes)  # the same file twice
    doc = json.loads(out.read_text())
    check_cityjson(doc)
    objs = doc["CityObjects"]
    assert len([r for r in caplog.records if "occur more than once" in r.getMessage()]) == 1
    for m in meshes:
        assert m.id in objs and f"{m.id}_2" in objs
        p = m.attributes.get("parent")
        if p:
            assert objs[f"{m.id}_2"]["parents"] == [f"{p}_2"] and objs[m.id]["parents"] == [p]


def test_crs_of_the_first_building_wins_and_others_are_reprojected(tmp_path, caplog):
    a = _cube_mesh("a", crs="EPSG:25832")
    b = _cube_mesh("b", crs="EPSG:25833", origin=(300000.0, 5700000.0, 40.0))
    out = tmp_path / "mixed.city.json"
    with caplog.at_level(logging.WARNING), cio.open_writer(out) as s:
        s.write([a])
        s.write([b])
    warn = [r for r in caplog.records if "different CRSs" in r.getMessage()]
    assert len(warn) == 1
    doc = json.loads(out.read_text())
    assert doc["metadata"]["referenceSystem"].endswith("/25832")
    back = {m.id: m for m in cms.read(out)}
    from citymesh_seg import georef

    expect = georef.transform(b.real_vertices, b.crs, a.crs)
    got = back["b"].real_vertices
    np.testing.assert_allclose(got[np.lexsort(got.T)], expect[np.lexsort(expect.T)], atol=1e-3)
    with pytest.raises(CRSError, match="has no CRS"), cio.open_writer(tmp_path / "bad.city.json") as s:
        s.write([a])
        s.write([_cube_mesh("c", crs=None)])
    assert not (tmp_path / "bad.city.json").exists() and _leftovers(tmp_path) == []


def test_abort_and_exceptions_leave_no_file(tmp_path):
    out = tmp_path / "x.city.json"
    s = cio.open_writer(out)
    s.write([_cube_mesh()])
    s.abort()
    assert os.listdir(tmp_path) == []
    with pytest.raises(RuntimeError), cio.open_writer(out) as s:
        s.write([_cube_mesh()])
        raise RuntimeError("interrupted")
    assert os.listdir(tmp_path) == []
    with pytest.raises(ValueError):  # a class that is not CityJSON, in the second write
        with cio.open_writer(tmp_path / "y.city.jsonl", classes=lambda m: ["Nope"] * len(m.polygons)) as s:
            s.write([])
            s.write([_cube_mesh()])
    assert os.listdir(tmp_path) == []
    with cio.open_writer(tmp_path / "empty.city.json") as s:
        pass
    doc = json.loads((tmp_path / "empty.city.json").read_text())
    assert doc["CityObjects"] == {} and doc["vertices"] == []


def test_the_input_file_is_never_overwritten(data_dir, tmp_path):
    src = tmp_path / "in.city.json"
    write_cityjson([_cube_mesh()], src)
    before = src.read_bytes()
    (m,) = cms.read(src)
    with pytest.raises(InputError, match="input file"), cio.open_writer(src) as s:
        s.write([m])
    assert src.read_bytes() == before and _leftovers(tmp_path) == []


def test_memory_stays_flat_over_2000_buildings(data_dir, tmp_path):
    """2 000 copies of a real building: what the writer keeps grows by ids only."""
    base = list(cms.read(_cj(data_dir, ZURICH)))[0].replace(attributes={})
    out = tmp_path / "many.city.json"

    def copies(n0, n):
        for k in range(n0, n):
            yield base.replace(id=f"b{k}", origin=base.origin + [k * 30.0, 0.0, 0.0])

    s = CityJSONStream(out)
    tracemalloc.start()
    try:
        for m in copies(0, 200):
            s.write([m])
        mid = tracemalloc.get_traced_memory()[0]
        for m in copies(200, 2000):
            s.write([m])
        end = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    seq_bytes = os.path.getsize(s._tmp)
    s.close()
    per_building = (end - mid) / 1800
    # ids, parents, line numbers (about 500 bytes a building), never the geometry: a fraction
    # of what was written (2.6 kB of feature text a building here), whatever its size
    assert per_building < 1000, per_building
    assert end - mid < 0.25 * seq_bytes * 0.9, (end - mid, seq_bytes)
    back = list(cms.read(out))
    assert len(back) == 2000
