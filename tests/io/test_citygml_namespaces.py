"""CityGML with undeclared namespace prefixes (real producers write them) reads with one
warning; XML that is broken in any other way still fails with the clear error."""

from __future__ import annotations

import logging
import re

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.errors import InputError

PLATEAU = "citygml/plateau/52397519_bldg_6697_op.gml"
ADE = "<urx:buildingDetails><urx:note>1</urx:note></urx:buildingDetails>"


def _with_undeclared_prefix(data_dir, tmp_path, n_buildings=1, name="plateau_urx.gml"):
    """The PLATEAU file with an ADE element of the undeclared prefix ``urx`` in the
    first ``n_buildings`` buildings (right after their start tag); (path, first line)."""
    text = (data_dir / PLATEAU).read_text(encoding="utf-8")
    assert "xmlns:urx" not in text
    starts = [m.end() for m in re.finditer(r"<bldg:Building gml:id=\"[^\"]*\">", text)]
    assert len(starts) >= n_buildings
    for pos in reversed(starts[:n_buildings]):
        text = text[:pos] + ADE + text[pos:]
    first_line = text[: starts[0]].count("\n") + 1
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p, first_line


def _summary(meshes):
    return [(m.id, len(m.polygons), round(float(m.face_areas.sum()), 6)) for m in meshes]


def test_undeclared_prefix_reads_like_the_original_with_one_warning(data_dir, tmp_path, caplog):
    path, line = _with_undeclared_prefix(data_dir, tmp_path)
    original = list(cms.read(data_dir / PLATEAU))
    with caplog.at_level(logging.WARNING, logger="citymesh_seg"):
        meshes = list(cms.read(path))
    assert _summary(meshes) == _summary(original)
    for a, b in zip(original, meshes):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        assert a.attributes["attributes"] == b.attributes["attributes"]  # the ADE element is not read
    warned = [r.getMessage() for r in caplog.records if "not declared" in r.getMessage()]
    assert len(warned) == 1
    assert f"line {line}" in warned[0] and "'urx'" in warned[0] and str(path) in warned[0]


def test_many_undeclared_elements_still_one_warning(data_dir, tmp_path, caplog):
    path, line = _with_undeclared_prefix(data_dir, tmp_path, n_buildings=12)
    with caplog.at_level(logging.WARNING, logger="citymesh_seg"):
        meshes = list(cms.read(path))
    assert len(meshes) == 14
    warned = [r.getMessage() for r in caplog.records if "not declared" in r.getMessage()]
    assert len(warned) == 1 and f"line {line}" in warned[0]


@pytest.mark.parametrize("fraction", [0.3, 0.75, 0.999])
def test_truncated_file_with_undeclared_prefix_still_fails(data_dir, tmp_path, fraction):
    """Truncated after the namespace error: the error names the truncation, not the prefix."""
    path, _ = _with_undeclared_prefix(data_dir, tmp_path, n_buildings=3)
    data = path.read_bytes()
    cut = tmp_path / "cut.gml"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(InputError) as info:
        list(cms.read(cut))
    msg = str(info.value)
    assert str(cut) in msg and "not well-formed XML" in msg and "line" in msg
    assert "Namespace prefix" not in msg


def test_mismatched_tag_after_more_than_100_namespace_errors_fails(tmp_path):
    """libxml2 keeps at most 100 errors, but still reports the fatal one after them."""
    member = (
        '<core:cityObjectMember><bldg:Building gml:id="B{i}"><urx:a/><bldg:boundedBy><bldg:RoofSurface>'
        '<bldg:lod2MultiSurface><gml:MultiSurface srsName="EPSG:25832"><gml:surfaceMember><gml:Polygon>'
        "<gml:exterior><gml:LinearRing><gml:posList>0 0 5 4 0 5 4 4 5 0 0 5</gml:posList></gml:LinearRing>"
        "</gml:exterior></gml:Polygon></gml:surfaceMember></gml:MultiSurface></bldg:lod2MultiSurface>"
        "</bldg:RoofSurface></bldg:boundedBy></bldg:Building></core:cityObjectMember>\n"
    )
    head = (
        '<?xml version="1.0" encoding="UTF-8"?>\n<core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0" '
        'xmlns:bldg="http://www.opengis.net/citygml/building/2.0" xmlns:gml="http://www.opengis.net/gml">\n'
    )
    members = [member.format(i=i) for i in range(150)]
    good = tmp_path / "good.gml"
    good.write_text(head + "".join(members) + "</core:CityModel>\n")
    assert len(list(cms.read(good))) == 150
    members[140] = members[140].replace("</bldg:Building>", "</bldg:Buildin>")
    bad = tmp_path / "bad.gml"
    bad.write_text(head + "".join(members) + "</core:CityModel>\n")
    with pytest.raises(InputError, match=r"not well-formed XML.*(mismatch|Opening and ending tag)") as info:
        list(cms.read(bad))
    assert "line 143" in str(info.value)


def test_broken_small_file_is_not_well_formed_rather_than_unknown_root(tmp_path):
    p = tmp_path / "small.gml"
    p.write_text("<html><body></html>")
    with pytest.raises(InputError, match="not well-formed XML") as info:
        list(cms.read(p))
    assert "line 1" in str(info.value)


NRW = "citygml/nrw/LoD2_32_280_5657_1_NW.gml"


@pytest.mark.parametrize(
    "envelope",
    [
        "gml:boundedBy",  # CityGML 1.0 / 2.0: GML 3.1.1
        'gml32:boundedBy xmlns:gml32="http://www.opengis.net/gml/3.2"',  # CityGML 3.0: GML 3.2
        "boundedBy",  # the file's default namespace (CityGML core): a producer's slip, read as before
    ],
)
def test_the_files_crs_comes_from_its_envelope_in_any_gml_namespace(data_dir, tmp_path, envelope):
    """The NRW tile names its CRS only on the CityModel's Envelope. The reader takes
    no parser events for boundedBy (the bldg:boundedBy of every thematic surface
    would be two each); it looks among the CityModel's children before a member is
    used, so it must find the Envelope whatever its namespace."""
    text = (data_dir / NRW).read_text(encoding="utf-8")
    assert text.count('srsName="') == 1 and text.count("<gml:boundedBy>") == 1
    name = envelope.split()[0]
    p = tmp_path / "envelope.gml"
    p.write_text(
        text.replace("<gml:boundedBy>", f"<{envelope}>").replace("</gml:boundedBy>", f"</{name}>"), encoding="utf-8"
    )
    original = list(cms.read(data_dir / NRW))
    stream = cms.io.open_stream(str(p))
    meshes = list(stream)
    assert _summary(meshes) == _summary(original)
    assert {m.source_crs for m in meshes} == {original[0].source_crs}
    assert "UTM zone 32N" in original[0].source_crs.name
    for a, b in zip(original, meshes):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    assert stream.meta["crs"] == original[0].source_crs


def test_a_city_model_with_only_an_envelope_gives_the_files_crs(data_dir, tmp_path):
    """No member follows the Envelope: the file's CRS is still read (``info`` shows it)."""
    text = (data_dir / NRW).read_text(encoding="utf-8")
    head, tail = text[: text.index("<core:cityObjectMember>")], text[text.rindex("</core:CityModel>") :]
    p = tmp_path / "empty.gml"
    p.write_text(head + tail, encoding="utf-8")
    stream = cms.io.open_stream(str(p))
    assert list(stream) == []
    assert "UTM zone 32N" in stream.meta["crs"].name
