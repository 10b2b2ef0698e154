"""CityGMLStream: the CityGML written building by building is byte-identical to the
one-shot writer, schema-valid after several writes, leaves nothing behind when
aborted, keeps O(1) state per building, and applies the run's rules (CRS, version,
ids, parts) incrementally."""

from __future__ import annotations

import logging
import os
import tracemalloc

import pytest
from lxml import etree

import citymesh_seg as cms
from citymesh_seg import io as cio
from citymesh_seg.errors import CRSError, InputError
from citymesh_seg.io.citygml import CityGMLStream, write_citygml


@pytest.fixture(scope="module")
def sample():
    from pathlib import Path

    src = Path(__file__).resolve().parents[2] / "sample_data" / "neighbourhood.gml"
    segs, failures = cms.segment_files([src], "planar")
    assert not failures
    return segs


def _chunks(items, sizes):
    i = 0
    for n in sizes:
        yield items[i : i + n]
        i += n
    yield items[i:]


def _leftovers(folder, name):
    return [f for f in os.listdir(folder) if f.startswith(f".{name}.") or f == name]


@pytest.mark.parametrize("version", ["2.0", "3.0", None])
def test_stream_bytes_equal_one_shot(sample, tmp_path, version):
    one = tmp_path / "one.gml"
    write_citygml(sample, one, version=version)
    out = tmp_path / "stream.gml"
    with cio.open_writer(out, version=version) as sink:
        assert isinstance(sink, CityGMLStream)
        for chunk in _chunks(sample, [1, 0, 3, 2]):
            sink.write(chunk)
    assert out.read_bytes() == one.read_bytes()
    assert sorted(os.listdir(tmp_path)) == ["one.gml", "stream.gml"]


REAL = ["berlin/berlin_open_data_sample_data.citygml", "plateau/52397519_bldg_6697_op.gml"]


@pytest.mark.parametrize("name", REAL)
def test_stream_bytes_equal_one_shot_real_files(data_dir, tmp_path, name):
    meshes = list(cms.read(data_dir / "citygml" / name))
    for version in ("2.0", "3.0"):
        one, out = tmp_path / f"one{version}.gml", tmp_path / f"stream{version}.gml"
        write_citygml(meshes, one, version=version, decimals=6)
        with CityGMLStream(out, version=version, decimals=6) as sink:
            for chunk in _chunks(meshes, [5, 1, 17]):
                sink.write(chunk)
        assert out.read_bytes() == one.read_bytes(), version


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_valid_after_several_writes(sample, tmp_path, citygml_schemas, version):
    out = tmp_path / "v.gml"
    sink = CityGMLStream(out, version=version)
    for item in sample:
        sink.write([item])
    sink.write(sample[:2])  # the same buildings again: ids made unique
    assert sink.close() == str(out)
    doc = etree.parse(str(out))
    assert citygml_schemas[version].validate(doc), citygml_schemas[version].error_log
    env = doc.find(".//{*}Envelope")
    lo = [float(v) for v in env.find("{*}lowerCorner").text.split()]
    hi = [float(v) for v in env.find("{*}upperCorner").text.split()]
    back = list(cms.read(out))
    assert len(back) == len(sample) + 2
    pts = [(p + m.origin) for m in back for p in [m.vertices]]
    for axis in range(3):
        assert min(p[:, axis].min() for p in pts) == pytest.approx(lo[axis], abs=1e-3)
        assert max(p[:, axis].max() for p in pts) == pytest.approx(hi[axis], abs=1e-3)


def test_empty_stream_is_valid(tmp_path, citygml_schemas):
    out = tmp_path / "empty.gml"
    CityGMLStream(out).close()
    assert citygml_schemas["2.0"].validate(etree.parse(str(out)))
    assert os.listdir(tmp_path) == ["empty.gml"]


def test_abort_and_exception_leave_nothing(sample, tmp_path):
    out = tmp_path / "a.gml"
    sink = CityGMLStream(out)
    sink.write(sample[:3])
    assert len(_leftovers(tmp_path, "a.gml")) == 1  # the body file, next to the output
    sink.abort()
    assert _leftovers(tmp_path, "a.gml") == []
    with pytest.raises(KeyboardInterrupt):
        with cio.open_writer(out) as sink:
            sink.write(sample[:2])
            raise KeyboardInterrupt
    assert _leftovers(tmp_path, "a.gml") == []
    out.write_text("earlier run")
    with pytest.raises(RuntimeError):
        with CityGMLStream(out) as sink:
            sink.write(sample)
            raise RuntimeError("boom")
    assert out.read_text() == "earlier run" and _leftovers(tmp_path, "a.gml") == ["a.gml"]


def test_refuses_to_overwrite_an_input(tmp_path):
    src = tmp_path / "in.gml"
    src.write_bytes(
        (__import__("pathlib").Path(__file__).resolve().parents[2] / "sample_data" / "neighbourhood.gml").read_bytes()
    )
    meshes = list(cms.read(src))
    sink = CityGMLStream(src)
    with pytest.raises(InputError, match="overwrite the input"):
        sink.write(meshes[:1])
    assert sorted(os.listdir(tmp_path)) == ["in.gml"]


def test_crs_of_the_first_building_and_mixed_crs(sample, tmp_path, caplog):
    from pyproj import CRS

    first = sample[0].mesh
    other = CRS.from_epsg(25833)
    moved = first.replace(id="moved", crs=first.crs, source_crs=other)
    out = tmp_path / "crs.gml"
    with caplog.at_level(logging.WARNING, logger="citymesh_seg"):
        with CityGMLStream(out) as sink:
            sink.write(sample[:2])
            sink.write([moved, moved.replace(id="moved_again")])
    warned = [r.getMessage() for r in caplog.records if "reprojected" in r.getMessage()]
    assert len(warned) == 1 and "25833" in warned[0] and first.source_crs.to_string() in warned[0]
    assert etree.parse(str(out)).find(".//{*}Envelope").get("srsName") == cms.io.citygml.srs_name_of(first.source_crs)
    bare = first.replace(id="bare", crs=None, source_crs=None)
    with pytest.raises(CRSError, match="no CRS"):
        with CityGMLStream(tmp_path / "mixed.gml") as sink:
            sink.write([first, bare])
    assert os.listdir(tmp_path) == ["crs.gml"]


def test_version_is_decided_at_the_first_building(data_dir, tmp_path):
    from citymesh_seg.classify import classify

    lod1 = [classify(m) for m in list(cms.read(data_dir / "citygml/potsdam/Potsdam_LoD1.gml"))[:3]]
    with CityGMLStream(tmp_path / "v3.gml") as sink:
        sink.write(lod1)
    assert "citygml/3.0" in (tmp_path / "v3.gml").read_text()[:2000]
    lod2 = list(cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"))[:1]
    with CityGMLStream(tmp_path / "v2.gml") as sink:
        sink.write(lod2)
        sink.write(lod1)
    assert "citygml/2.0" in (tmp_path / "v2.gml").read_text()[:2000]


def test_parts_follow_their_parent_within_the_window(data_dir, tmp_path):
    src = list(cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"))
    parts = [m for m in src if m.attributes.get("type") == "BuildingPart"]
    assert parts
    # parts first, each in its own write: gathered into their parent as the one-shot writer does
    order = parts + [m for m in src if m not in parts]
    write_citygml(order, tmp_path / "one.gml")
    with CityGMLStream(tmp_path / "s.gml") as sink:
        for m in order:
            sink.write([m])
    assert (tmp_path / "s.gml").read_bytes() == (tmp_path / "one.gml").read_bytes()


def test_retained_state_is_small_per_building(sample, tmp_path):
    """2 000 copies of a building: what the writer keeps grows by its ids only (about
    a hundred bytes per id), its members go to disk, and the peak stays near the
    current size (no buffering): O(1) per building beyond ids."""
    item = max(sample, key=lambda s: len(s.mesh.polygons))
    out = tmp_path / "m.gml"
    tracemalloc.start()
    try:
        with CityGMLStream(out) as sink:
            sink.write([item] * 200)
            cur0, ids0 = tracemalloc.get_traced_memory()[0], len(sink._w.ids.used) + len(sink._ids.used)
            tracemalloc.reset_peak()
            for _ in range(1800):
                sink.write([item])
            cur1, peak = tracemalloc.get_traced_memory()
            ids1 = len(sink._w.ids.used) + len(sink._ids.used)
    finally:
        tracemalloc.stop()
    per_id = (cur1 - cur0) / (ids1 - ids0)
    assert ids1 - ids0 == 1800 * (ids0 // 200)
    assert per_id < 250, per_id
    assert peak - cur1 < 1_000_000
    assert cur1 - cur0 < out.stat().st_size / 2  # far less than what was written


def test_a_part_long_after_its_building_gets_a_building_of_its_own(data_dir, tmp_path, citygml_schemas, caplog):
    from citymesh_seg.io.citygml.stream import OPEN

    src = list(cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"))
    parts = [m for m in src if m.attributes.get("type") == "BuildingPart"]
    first = parts[0]
    later = next(m for m in parts[1:] if m.attributes["parent"] == first.attributes["parent"])
    fill = [m for m in src if m.attributes.get("type") != "BuildingPart"]
    fill = (fill * (OPEN // len(fill) + 2))[: OPEN + 1]  # repeats: ids made unique
    out = tmp_path / "late.gml"
    with caplog.at_level(logging.WARNING, logger="citymesh_seg"):
        with CityGMLStream(out) as sink:
            sink.write([first])
            sink.write(fill)
            sink.write([later])  # its Building (first's parent) is no longer open
    assert sum("came more than" in r.getMessage() for r in caplog.records) == 1
    doc = etree.parse(str(out))
    assert citygml_schemas["2.0"].validate(doc), citygml_schemas["2.0"].error_log
    assert len(doc.findall("{*}cityObjectMember")) == 1 + len(fill) + 1
