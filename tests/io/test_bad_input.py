"""Bad CityGML input: our own error type, naming the file, the element or line, and the problem."""

from __future__ import annotations

import resource
import time

import pytest

import citymesh_seg as cms
from citymesh_seg.errors import CRSError, GeometryError, InputError, UnknownFormatError

HEAD = (
    '<?xml version="1.0" encoding="UTF-8"?>\n<core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0" '
    'xmlns:bldg="http://www.opengis.net/citygml/building/2.0" xmlns:gml="http://www.opengis.net/gml" '
    'xmlns:xlink="http://www.w3.org/1999/xlink">\n'
)


def building(poslist="0 0 0 10 0 0 10 10 0 0 0 0", srs="EPSG:25832", extra=""):
    return (
        HEAD + f'<core:cityObjectMember><bldg:Building gml:id="B1"><bldg:boundedBy><bldg:WallSurface gml:id="W1">'
        f'<bldg:lod2MultiSurface><gml:MultiSurface srsName="{srs}" srsDimension="3"><gml:surfaceMember>'
        f'<gml:Polygon gml:id="P1"><gml:exterior><gml:LinearRing><gml:posList>{poslist}</gml:posList>'
        f"</gml:LinearRing></gml:exterior></gml:Polygon></gml:surfaceMember>{extra}</gml:MultiSurface>"
        f"</bldg:lod2MultiSurface></bldg:WallSurface></bldg:boundedBy></bldg:Building></core:cityObjectMember>"
        "\n</core:CityModel>\n"
    )


def _err(tmp_path, text, exc=InputError, name="bad.gml"):
    p = tmp_path / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    with pytest.raises(exc) as info:
        list(cms.read(p))
    assert str(p) in str(info.value)
    return str(info.value)


def test_valid_reference_file_reads(tmp_path):
    p = tmp_path / "ok.gml"
    p.write_text(building())
    assert next(cms.read(p)).n_faces == 1


def test_not_xml(tmp_path):
    msg = _err(tmp_path, "this is not XML at all\n")
    assert "not well-formed XML" in msg and "line 1" in msg


def test_truncated(tmp_path):
    text = building()
    msg = _err(tmp_path, text[: len(text) // 2])
    assert "line" in msg and ("truncated" in msg or "not well-formed" in msg)


def test_unknown_root(tmp_path):
    msg = _err(tmp_path, '<?xml version="1.0"?><html><body/></html>')
    assert "unknown root element" in msg and "html" in msg


def test_odd_number_of_coordinates(tmp_path):
    msg = _err(tmp_path, building("0 0 0 10 0 0 10 10 0 0 0"), GeometryError)
    assert "posList has 11 numbers" in msg and "P1" in msg and "line" in msg


def test_missing_coordinates(tmp_path):
    msg = _err(tmp_path, building().replace("<gml:posList>0 0 0 10 0 0 10 10 0 0 0 0</gml:posList>", ""), GeometryError)
    assert "no coordinates" in msg and "LinearRing" in msg


def test_not_numbers(tmp_path):
    msg = _err(tmp_path, building("0 0 0 ten 0 0 10 10 0 0 0 0"), GeometryError)
    assert "not numbers" in msg


@pytest.mark.parametrize("bad", ["NaN", "inf", "-INF"])
def test_non_finite_coordinates(tmp_path, bad):
    msg = _err(tmp_path, building(f"0 0 0 10 0 {bad} 10 10 0 0 0 0"), GeometryError)
    assert "NaN or infinity" in msg and "P1" in msg


def test_unresolvable_xlink(tmp_path):
    extra = '<gml:surfaceMember xlink:href="#nowhere"/>'
    msg = _err(tmp_path, building(extra=extra))
    assert "#nowhere" in msg and "does not resolve" in msg


def test_unknown_crs(tmp_path):
    msg = _err(tmp_path, building(srs="EPSG:999999"), CRSError)
    assert "EPSG:999999" in msg and "crs=" in msg
    # the caller can give the CRS instead
    p = tmp_path / "bad.gml"
    m = next(cms.read(p, crs="EPSG:25832"))
    assert m.crs.to_epsg() == 25832


def test_unknown_suffix_and_missing_file(tmp_path):
    p = tmp_path / "model.abc"
    p.write_text("x")
    with pytest.raises(UnknownFormatError, match=r"model\.abc.*known suffixes.*\.gml"):
        list(cms.read(p))
    with pytest.raises(InputError, match="no such file"):
        list(cms.read(tmp_path / "missing.gml"))


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol1 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol2 "&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
 <!ENTITY lol5 "&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;">
 <!ENTITY lol6 "&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;">
 <!ENTITY lol7 "&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;">
 <!ENTITY lol8 "&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;">
 <!ENTITY lol9 "&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;">
]>
<core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0"><core:cityObjectMember>&lol9;</core:cityObjectMember></core:CityModel>
"""


def test_billion_laughs_refused_fast_without_memory(tmp_path):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    msg = _err(tmp_path, BILLION_LAUGHS)
    assert time.perf_counter() - t < 1.0
    assert "entities" in msg
    grown_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    assert grown_kb < 50_000


def test_external_entity_not_read(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOPSECRET")
    xxe = (
        f'<?xml version="1.0"?><!DOCTYPE x [<!ENTITY xxe SYSTEM "file://{secret}">]>'
        '<core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0">&xxe;</core:CityModel>'
    )
    msg = _err(tmp_path, xxe)
    assert "TOPSECRET" not in msg


def test_gzip_truncated(tmp_path):
    import gzip

    data = gzip.compress(building().encode())
    msg = _err(tmp_path, data[: len(data) // 2], name="bad.gml.gz")
    assert "line" in msg or "decompress" in msg
