"""Hostile CityJSON: numbers that overflow float, deep nesting, transforms that overflow
or underflow, and broken parts beside good ones (issue 11).

Only the package's own errors come out of the reader, naming the file and the place;
one broken CityObject or CityJSONSeq line is reported and skipped, the rest is read.
"""

from __future__ import annotations

import copy
import json
import logging
import warnings

import pytest

import citymesh_seg as cms
from citymesh_seg.api import segment_files
from citymesh_seg.errors import GeometryError, InputError
from tests.io.test_cityjson import _cube, _write

BIG = "1" + "0" * 400  # 1e400 written as an integer: overflows float64
BAG = "cityjson/3dbag/5870_ext.jsonl"
ZURICH = "cityjson/zurich/zurich_subset_lod2.json"


def _read_strict(path, **options):
    """Read every mesh with every warning an error (numpy RuntimeWarnings must not leak)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return list(cms.read(path, **options))


def _fails(path, etype=InputError, **options) -> InputError:
    with pytest.raises(etype) as ei:
        _read_strict(path, **options)
    assert type(ei.value).__module__ == "citymesh_seg.errors"
    assert str(ei.value).startswith(str(path) + ":"), str(ei.value)
    return ei.value


def _seq(doc: dict) -> tuple[str, str]:
    """(header line, feature line) of a CityJSON document of one object."""
    header = {k: v for k, v in doc.items() if k not in ("CityObjects", "vertices")}
    header.update(CityObjects={}, vertices=[])
    feat = {"type": "CityJSONFeature", "id": "abc", "CityObjects": doc["CityObjects"], "vertices": doc["vertices"]}
    return json.dumps(header), json.dumps(feat)


# ============================================================== numbers that overflow float
def _overflow_cases() -> dict:
    """name -> (document text, error type, where, words of the message)."""
    good = json.dumps(_cube())
    inst = _cube()
    inst["CityObjects"]["abc"]["geometry"] = [
        {
            "type": "GeometryInstance",
            "template": 0,
            "boundaries": [0],
            "transformationMatrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
        }
    ]
    inst["geometry-templates"] = {
        "templates": [{"type": "MultiSurface", "lod": "2", "boundaries": [[[0, 1, 2]]]}],
        "vertices-templates": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
    }
    inst_text = json.dumps(inst).replace('"transformationMatrix": [1,', f'"transformationMatrix": [{BIG},', 1)
    return {
        "integer vertex": (
            good.replace("[10000, 0, 0]", f"[{BIG}, 0, 0]", 1),
            GeometryError,
            "vertices[1]",
            ["overflows float64"],
        ),
        "float vertex": (
            good.replace("[10000, 0, 0]", "[1e400, 0, 0]", 1),
            GeometryError,
            "vertices[1]",
            ["not finite"],
        ),
        "integer scale": (
            good.replace('"scale": [0.001', f'"scale": [{BIG}', 1),
            InputError,
            "transform.scale",
            ["not 3 finite numbers"],
        ),
        "float scale": (
            good.replace('"scale": [0.001', '"scale": [1e400', 1),
            InputError,
            "transform.scale",
            ["not 3 finite numbers"],
        ),
        "integer translate": (
            good.replace('"translate": [100000.0', f'"translate": [{BIG}', 1),
            InputError,
            "transform.translate",
            ["not 3 finite numbers"],
        ),
        "integer matrix": (
            inst_text,
            InputError,
            "CityObjects['abc'].geometry[0].transformationMatrix",
            ["not 16 finite numbers"],
        ),
        "integer index": (
            good.replace("[[0, 3, 2, 1]]", f"[[0, 3, 2, {BIG}]]", 1),
            InputError,
            "CityObjects['abc'].geometry[0].boundaries[0][0][0]",
            ["not an array of vertex indices"],
        ),
        "integer semantics": (
            good.replace('"values": [[0, 1', f'"values": [[{BIG}, 1', 1),
            InputError,
            "CityObjects['abc'].geometry[0].semantics.values[0][0]",
            ["not a surface index"],
        ),
        "5000 digits": (
            good.replace('"name": "cube"', '"name": 1' + "0" * 5000, 1),
            InputError,
            None,
            ["more than 4300 digits"],
        ),
    }


@pytest.mark.parametrize("case", sorted(_overflow_cases()))
def test_numbers_that_overflow_float_are_input_errors(tmp_path, case):
    text, etype, where, words = _overflow_cases()[case]
    err = _fails(_write(tmp_path, "big.city.json", text), etype)
    assert err.where == where and err.fix, str(err)
    for w in words:
        assert w in str(err), str(err)
    assert len(str(err)) < 600  # the 401-digit number is shown cut


def test_overflow_in_a_cityjsonseq(tmp_path):
    """In the header line the file fails; in a feature line that line is skipped."""
    header, feature = _seq(_cube())
    p = _write(tmp_path, "h.city.jsonl", header.replace('"scale": [0.001', f'"scale": [{BIG}', 1) + "\n" + feature)
    assert _fails(p).where == "line 1: transform.scale"
    bad = feature.replace("[10000, 0, 0]", f"[{BIG}, 0, 0]", 1)
    s = cms.open_stream(_write(tmp_path, "f.city.jsonl", "\n".join([header, bad, feature]) + "\n"))
    assert [m.id for m in s] == ["abc"]
    ((line, msg),) = s.meta["failed_features"]
    assert line == 2 and "line 2: vertices[1]" in msg and "overflows float64" in msg, msg


@pytest.mark.parametrize("kind", ["integer 1e400", "100000 nested arrays", "1e400 float scale"])
def test_folder_run_segments_the_good_file_and_reports_the_bad_one(tmp_path, kind):
    folder = tmp_path / "tiles"
    folder.mkdir()
    good = json.dumps(_cube())
    bad = {
        "integer 1e400": good.replace("[10000, 0, 0]", f"[{BIG}, 0, 0]", 1),
        "100000 nested arrays": good.replace('"name": "cube"', '"name": ' + "[" * 100_000 + "]" * 100_000, 1),
        "1e400 float scale": good.replace('"scale": [0.001', '"scale": [1e400', 1),
    }[kind]
    (folder / "a_bad.city.json").write_text(bad)
    (folder / "b_good.city.json").write_text(good)
    results, failures = segment_files(folder, k=2)
    assert [r.mesh.id for r in results] == ["abc"]
    assert results[0].mesh.attributes["source_path"] == str(folder / "b_good.city.json")
    assert len(results[0].labels) == 12  # the cube's 6 squares as 12 triangles
    ((where, msg),) = failures
    assert where == str(folder / "a_bad.city.json") and msg.startswith(str(folder / "a_bad.city.json") + ":"), msg


def test_folder_run_of_the_command_writes_the_good_file(tmp_path):
    """``citymesh-seg segment FOLDER``: an OverflowError ended the run and nothing was written."""
    from citymesh_seg.cli import main

    folder = tmp_path / "tiles"
    folder.mkdir()
    good = json.dumps(_cube())
    (folder / "a_bad.city.json").write_text(good.replace("[10000, 0, 0]", f"[{BIG}, 0, 0]", 1))
    (folder / "b_good.city.json").write_text(good)
    out = tmp_path / "out.geojson"
    assert main(["segment", str(folder), "-o", str(out), "--k", "2"]) == 1  # 1: a file failed, the rest written
    feats = json.loads(out.read_text())["features"]
    assert feats and {f["properties"]["building_id"] for f in feats} == {"abc"}


# ============================================================== deep nesting
def test_100000_nested_arrays(tmp_path):
    deep = "[" * 100_000 + "]" * 100_000
    for name, text in [
        ("whole.json", deep),
        ("attr.city.json", json.dumps(_cube()).replace('"name": "cube"', f'"name": {deep}', 1)),
    ]:
        err = _fails(_write(tmp_path, name, text))
        assert "JSON nested too deeply" in str(err) and err.fix
    header, feature = _seq(_cube())
    err = _fails(_write(tmp_path, "h.jsonl", deep + "\n" + feature))
    assert err.where == "line 1" and "JSON nested too deeply" in str(err)
    s = cms.open_stream(_write(tmp_path, "f.jsonl", "\n".join([header, feature, deep, feature]) + "\n"))
    assert [m.id for m in s] == ["abc", "abc"]
    ((line, msg),) = s.meta["failed_features"]
    assert line == 3 and "JSON nested too deeply" in msg


def test_deep_attributes_skip_their_object_only(tmp_path, caplog):
    """900 levels parse (under the recursion limit) but cannot be written back: that
    object is skipped naming the limit, the other is read and can be written."""
    doc = _cube()
    doc["CityObjects"]["deep"] = copy.deepcopy(doc["CityObjects"]["abc"])
    doc["CityObjects"]["deep"]["attributes"] = {"x": json.loads("[" * 900 + "]" * 900)}
    p = _write(tmp_path, "deep.city.json", doc)
    s = cms.open_stream(p)
    with caplog.at_level(logging.WARNING, logger="citymesh_seg.io.cityjson"):
        meshes = list(s)
    assert [m.id for m in meshes] == ["abc"] and s.meta["object_errors"] == 1
    ((oid, msg),) = s.meta["skipped_objects"]
    assert oid == "deep" and "CityObjects['deep'].attributes" in msg and "more than 100 levels" in msg
    assert "max_attribute_depth" in msg
    assert any(p in r.getMessage() and "'deep' skipped" in r.getMessage() for r in caplog.records)
    out = tmp_path / "out.city.json"
    cms.save(meshes, out)
    assert list(json.loads(out.read_text())["CityObjects"]) == ["abc"]
    # the limit is an option
    assert {m.id for m in cms.read(p, max_attribute_depth=1000)} == {"abc", "deep"}


@pytest.mark.parametrize("depth", [5, 60, 400, 900, 995, 3000, 100_000])
def test_no_recursion_error_at_any_depth_anywhere(tmp_path, depth):
    """A deep array in every member the reader walks: only the package's errors (or a read)."""
    deep = "[" * depth + "0" + "]" * depth
    places = {  # name: (text to replace, its deep replacement), in the document and in a CityJSONSeq
        "boundaries": ("[[0, 3, 2, 1]]", deep),
        "ring": ("[0, 3, 2, 1]", deep),
        "vertex": ("[10000, 0, 0]", deep),
        "vertices": ('"vertices": [[', f'"vertices": [{deep}, ['),
        "semantics": ('"values": [[0, 1, 2, 2, 2, 2]]', f'"values": {deep}'),
        "surfaces": ('"surfaces": [', f'"surfaces": [{deep}, '),
        "scale": ('"scale": [0.001, 0.001, 0.001]', f'"scale": {deep}'),
        "geometry": ('"geometry": [', f'"geometry": [{deep}, '),
        "lod": ('"lod": "2"', f'"lod": {deep}'),
        "type": ('"type": "Building"', f'"type": {deep}'),
        "parents": ('"attributes"', f'"parents": {deep}, "children": {deep}, "attributes"'),
        "address": ('"attributes"', f'"address": {deep}, "attributes"'),
        "metadata": ('"referenceSystem": ', f'"x": {deep}, "referenceSystem": '),
        "templates": ('"version": "2.0"', f'"version": "2.0", "geometry-templates": {deep}'),
        "feature id": ('"id": "abc"', f'"id": {deep}'),
        "version": ('"version": "2.0"', f'"version": {deep}'),
        "referenceSystem": (
            '"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"',
            f'"referenceSystem": {deep}',
        ),
        "document type": ('"type": "CityJSON"', f'"type": {deep}'),
    }
    good = json.dumps(_cube())
    header, feature = _seq(_cube())
    for name, (old, new) in places.items():
        assert old in good + header + feature, name
        seq = header.replace(old, new, 1) + "\n" + feature.replace(old, new, 1) + "\n" + feature + "\n"
        for suffix, content in [(".city.json", good.replace(old, new, 1)), (".city.jsonl", seq)]:
            path = _write(tmp_path, f"{name}{suffix}", content)
            try:
                _read_strict(path)
            except InputError as exc:
                assert str(exc).startswith(path + ":") and len(str(exc)) < 1000, (name, str(exc)[:300])


# ============================================================== transforms that overflow / underflow
@pytest.mark.parametrize(
    "scale,where,word",
    [
        (1e308, "transform.scale", "beyond +-1e+12"),  # 10000 * 1e308 = inf
        (1e300, "transform.scale", "beyond +-1e+12"),  # finite, but areas would overflow
        (1e-320, "transform.scale", "underflows"),  # subnormal
        (5e-324, "transform.scale", "underflows"),  # the smallest subnormal
    ],
)
def test_transform_scale_out_of_range_is_refused_without_numpy_warnings(tmp_path, scale, where, word):
    doc = _cube()
    doc["transform"]["scale"] = [scale, 0.001, 0.001]
    err = _fails(_write(tmp_path, "t.city.json", doc))
    assert err.where == where and word in err.what and err.fix, str(err)
    header, feature = _seq(doc)
    err = _fails(_write(tmp_path, "t.city.jsonl", header + "\n" + feature + "\n"))
    assert err.where == f"line 1: {where}", str(err)


def test_transform_translate_and_matrix_out_of_range(tmp_path):
    doc = _cube()
    doc["transform"]["translate"] = [1.7e308, 0.0, 0.0]
    err = _fails(_write(tmp_path, "t.city.json", doc))
    assert err.where == "transform.translate" and "beyond" in err.what
    doc = _cube()
    doc["CityObjects"]["abc"]["geometry"] = [
        {
            "type": "GeometryInstance",
            "template": 0,
            "boundaries": [0],
            "transformationMatrix": [1e308, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1],
        }
    ]
    doc["geometry-templates"] = {
        "templates": [{"type": "MultiSurface", "lod": "2", "boundaries": [[[0, 1, 2]]]}],
        "vertices-templates": [[0, 0, 0], [10, 0, 0], [0, 10, 0]],
    }
    err = _fails(_write(tmp_path, "m.city.json", doc))
    assert err.where == "CityObjects['abc'].geometry[0].transformationMatrix", str(err)
    assert "vertices-templates[1] = [10.0, 0.0, 0.0]" in err.what and "transformationMatrix" in err.fix


def test_max_coordinate_option(tmp_path):
    doc = _cube()
    doc["transform"]["translate"] = [2e12, 0.0, 0.0]
    p = _write(tmp_path, "far.city.json", doc)
    assert _fails(p).where == "transform.translate"
    (m,) = _read_strict(p, max_coordinate=1e13)
    assert m.real_vertices[:, 0].min() == 2e12
    for bad in (-1, 0, "a", True):
        with pytest.raises(InputError, match="max_coordinate"):
            list(cms.read(p, max_coordinate=bad))
    # vertices without a transform are checked too
    doc = _cube()
    del doc["transform"]
    doc["vertices"][3] = [0, 1e300, 0]
    err = _fails(_write(tmp_path, "raw.city.json", doc), GeometryError)
    assert err.where == "vertices[3]" and "beyond +-1e+12" in err.what


# ============================================================== one bad part does not lose the rest
def test_one_broken_line_of_the_3dbag_tile_loses_only_that_line(data_dir, tmp_path, caplog):
    src = data_dir / BAG
    lines = src.read_text().splitlines()
    whole = list(cms.read(src))
    assert len(whole) == 55
    lines[10] = lines[10][: len(lines[10]) // 2]  # line 11 cut in the middle
    p = _write(tmp_path, "5870_broken.jsonl", "\n".join(lines) + "\n")
    s = cms.open_stream(p)
    with caplog.at_level(logging.WARNING, logger="citymesh_seg.io.cityjson"):
        got = list(s)
    assert [m.id for m in got] == [m.id for m in whole if m.attributes["line"] != 11]
    assert len(got) == 54 and s.meta["n_features"] == 54
    ((line, msg),) = s.meta["failed_features"]
    assert line == 11 and "line 11" in msg and "ends early" in msg
    assert any(p in r.getMessage() and "line 11 skipped" in r.getMessage() for r in caplog.records)
    # a broken header still fails the file
    lines = src.read_text().splitlines()
    lines[0] = lines[0][:300]
    err = _fails(_write(tmp_path, "5870_header.jsonl", "\n".join(lines) + "\n"))
    assert err.where == "line 1"


def test_info_shows_the_skipped_line(data_dir, tmp_path, caplog, capsys):
    from citymesh_seg.cli import main

    lines = (data_dir / BAG).read_text().splitlines()
    lines[10] = lines[10][:100]
    p = _write(tmp_path, "5870_broken.jsonl", "\n".join(lines) + "\n")
    with caplog.at_level(logging.WARNING):
        assert main(["info", p]) == 0
    assert "buildings  54" in capsys.readouterr().out
    assert any(p in r.getMessage() and "line 11 skipped" in r.getMessage() for r in caplog.records)


def test_broken_objects_of_a_document_are_skipped(data_dir, tmp_path, caplog):
    doc = json.loads((data_dir / ZURICH).read_text())
    whole = [m.id for m in cms.read(data_dir / ZURICH)]
    assert len(whole) == 161
    a, b, c = whole[3], whole[50], whole[100]
    ga = doc["CityObjects"][a]["geometry"][0]  # MultiSurface [surface][ring][vertex]
    ga["boundaries"][0][0][0] = 10**9  # bad vertex index
    gb = doc["CityObjects"][b]["geometry"][0]
    gb["semantics"]["values"] = [99]  # bad semantics
    doc["CityObjects"][c]["geometry"] = {"not": "an array"}
    doc["CityObjects"]["junk"] = ["not", "an", "object"]
    doc["CityObjects"]["typeless"] = {"type": ["Building"]}
    p = _write(tmp_path, "zurich_broken.city.json", doc)
    s = cms.open_stream(p)
    with caplog.at_level(logging.WARNING, logger="citymesh_seg.io.cityjson"):
        got = [m.id for m in s]
    assert got == [i for i in whole if i not in (a, b, c)]
    errors = {oid: msg for oid, msg in s.meta["skipped_objects"] if oid in (a, b, c, "junk", "typeless")}
    assert set(errors) == {a, b, c, "junk", "typeless"} and s.meta["object_errors"] == 5
    assert dict(s.meta["failed_buildings"]) == errors  # only the errors, not the LoD skips
    assert "out of range" in errors[a] and f"CityObjects['{a}']" in errors[a]
    assert "semantics.values" in errors[b] and '"geometry" is not an array' in errors[c]
    assert "not an object" in errors["junk"] and '"type"' in errors["typeless"]
    warned = [r.getMessage() for r in caplog.records if "skipped (the others are read)" in r.getMessage()]
    assert len(warned) == 5 and all(w.startswith(p + ":") for w in warned)
    assert any(
        "5 CityObject(s) could not be read" in r.getMessage() and "158 buildings read" in r.getMessage()
        for r in caplog.records
    )


def test_broken_installation_leaves_its_building(tmp_path):
    doc = _cube(extra_obj={"children": ["inst"]})
    doc["CityObjects"]["inst"] = {
        "type": "BuildingInstallation",
        "parents": ["abc"],
        "geometry": [{"type": "MultiSurface", "lod": "2", "boundaries": [[[0, 1, 77]]]}],
    }
    s = cms.open_stream(_write(tmp_path, "inst.city.json", doc))
    (m,) = list(s)
    assert m.id == "abc" and len(m.polygons) == 6 and "installations" not in m.attributes
    ((oid, msg),) = s.meta["skipped_objects"]
    assert oid == "inst" and "vertex index 77 out of range" in msg


def test_every_object_broken_fails_the_file_with_the_first_error(tmp_path):
    doc = _cube()
    doc["CityObjects"]["abc"]["geometry"][0]["boundaries"][0][0][0][0] = 99
    doc["CityObjects"]["abd"] = copy.deepcopy(doc["CityObjects"]["abc"])
    err = _fails(_write(tmp_path, "all.city.json", doc), GeometryError)
    assert err.where == "CityObjects['abc'].geometry[0].boundaries[0][0][0]"
    assert "vertex index 99 out of range" in err.what and "and 1 more errors: no building could be read" in err.what


def test_infinite_attribute_is_written_as_null(tmp_path, caplog):
    """``1e400`` in attributes is read as Infinity, which JSON cannot hold: written as null
    with one warning (it made the writer fail with ValueError)."""
    text = json.dumps(_cube()).replace('"name": "cube"', '"name": 1e400, "h": [1e400, -1e400, 3.5]', 1)
    (m,) = cms.read(_write(tmp_path, "inf.city.json", text))
    assert m.attributes["attributes"]["name"] == float("inf")
    out = tmp_path / "out.city.json"
    with caplog.at_level(logging.WARNING, logger="citymesh_seg.io.cityjson"):
        cms.save([m], out)
    assert json.loads(out.read_text())["CityObjects"]["abc"]["attributes"] == {"name": None, "h": [None, None, 3.5]}
    assert any("3 attribute value(s) are NaN or Infinity" in r.getMessage() for r in caplog.records)
