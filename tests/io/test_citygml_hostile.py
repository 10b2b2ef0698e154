"""CityGML from a hostile or careless source: DTDs anywhere, bombs, huge polygons, dangling xlinks."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from citymesh_seg.api import segment_files
from citymesh_seg.errors import InputError
from citymesh_seg.io import open_stream, read

HEAD = (
    '<CityModel xmlns="http://www.opengis.net/citygml/2.0" xmlns:bldg="http://www.opengis.net/citygml/building/2.0" '
    'xmlns:gml="http://www.opengis.net/gml" xmlns:xlink="http://www.w3.org/1999/xlink">'
)


def building(bid, ring=None, extra=""):
    ring = ring or "0 0 0 10 0 0 10 10 0 0 10 0 0 0 0"
    return (
        f'<cityObjectMember><bldg:Building gml:id="{bid}"><bldg:lod2MultiSurface><gml:MultiSurface '
        f'srsName="EPSG:25832">{extra}<gml:surfaceMember><gml:Polygon gml:id="{bid}_p"><gml:exterior><gml:LinearRing>'
        f"<gml:posList>{ring}</gml:posList></gml:LinearRing></gml:exterior></gml:Polygon></gml:surfaceMember>"
        f"</gml:MultiSurface></bldg:lod2MultiSurface></bldg:Building></cityObjectMember>"
    )


@pytest.mark.parametrize(
    "prolog, encoding",
    [
        ('<!DOCTYPE CityModel [<!ENTITY x "500000">]>', "utf-8"),
        ("<!--" + "x" * (1 << 21) + '--><!DOCTYPE CityModel [<!ENTITY x "500000">]>', "utf-8"),  # past the first MiB
        ('<!DOCTYPE CityModel [<!ENTITY x "500000">]>', "utf-16"),  # not ASCII bytes
        ('<!DOCTYPE CityModel SYSTEM "http://example.invalid/city.dtd">', "utf-8"),
    ],
)
def test_any_doctype_is_refused(tmp_path, prolog, encoding):
    text = f'<?xml version="1.0" encoding="{encoding}"?>{prolog}{HEAD}{building("B1")}</CityModel>'
    p = tmp_path / "dtd.gml"
    p.write_bytes(text.encode(encoding))
    with pytest.raises(InputError, match="document type declaration"):
        list(read(p))


def test_gzip_bomb_stops_at_the_limit(tmp_path):
    p = tmp_path / "bomb.gml.gz"
    with gzip.open(p, "wb", compresslevel=9) as f:
        f.write(HEAD.encode())
        member = building("B1").encode()
        for _ in range(20000):  # 20 000 identical members: ~1000-fold compression
            f.write(member)
        f.write(b"</CityModel>")
    with pytest.raises(InputError, match="expands beyond"):
        list(read(p, max_gzip_ratio=50))
    assert len(list(read(p, max_gzip_ratio=10000))) == 20000


def test_a_huge_polygon_reads(tmp_path):
    """One posList of ~17 MB (past libxml2's 10 MB text limit) is read, not 'truncated',
    and triangulated (benchmarks/huge_polygon.py times 10^6 vertices)."""
    n = 400_000
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.c_[500000 + 50 * np.cos(t), 5700000 + 50 * np.sin(t), np.zeros(n)]
    ring = np.vstack([ring, ring[:1]])
    text = " ".join(np.char.mod("%.3f", ring.ravel()))
    assert len(text) > 10 << 20
    p = tmp_path / "big.gml"
    p.write_text(f'<?xml version="1.0"?>{HEAD}{building("B1", text)}</CityModel>')
    (m,) = read(p)
    assert len(m.polygons[0].rings[0]) == n and m.face_areas.sum() == pytest.approx(np.pi * 50**2, rel=1e-4)


def test_a_dangling_xlink_skips_that_building_only(tmp_path):
    bad = building("B2", extra='<gml:surfaceMember xlink:href="#nowhere"/>')
    p = tmp_path / "xl.gml"
    p.write_text(f'<?xml version="1.0"?>{HEAD}{building("B1")}{bad}{building("B3")}</CityModel>')
    s = open_stream(p)
    assert [m.id for m in s] == ["B1", "B3"]
    assert [b for b, _ in s.meta["failed_buildings"]] == ["B2"] and "nowhere" in s.meta["failed_buildings"][0][1]
    results, failures = segment_files([p], k=1)
    assert [r.mesh.id for r in results] == ["B1", "B3"]
    assert len(failures) == 1 and failures[0][0] == f"{p}: B2" and "does not resolve" in failures[0][1]


@pytest.mark.parametrize(
    "suffix, body",
    [
        (".dae", '<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1"><asset/></COLLADA>'),
        (".kml", '<kml xmlns="http://www.opengis.net/kml/2.2"><Document/></kml>'),
    ],
)
@pytest.mark.parametrize("pad", ["", "<!--" + "x" * (1 << 21) + "-->"])
def test_doctype_refused_by_every_xml_reader(tmp_path, suffix, body, pad):
    """Collada and KML: a DOCTYPE past the first MiB (after a long comment) is refused too."""
    p = tmp_path / f"dtd{suffix}"
    p.write_text(f'<?xml version="1.0"?>{pad}<!DOCTYPE x [<!ENTITY e "1">]>{body}')
    with pytest.raises(InputError, match="document type declaration"):
        list(read(p))


def test_tag_memos_stay_bounded_on_invented_tags(tmp_path):
    """A file whose polygons hold many children of invented tags (each its own
    namespace) is read, and the reader's per-tag memos stop growing at their bound."""
    from citymesh_seg.io.citygml import geometry

    n = geometry._boundary_rank.cache_info().maxsize + 500
    junk = "".join(f'<x{i}:a xmlns:x{i}="urn:x{i}"/>' for i in range(n))
    ring = "0 0 0 1 0 0 1 1 0 0 1 0 0 0 0"
    gml = f"""<?xml version="1.0"?>
<core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0" xmlns:bldg="http://www.opengis.net/citygml/building/2.0"
  xmlns:gml="http://www.opengis.net/gml"><core:cityObjectMember><bldg:Building gml:id="B1">
<bldg:lod2MultiSurface><gml:MultiSurface><gml:surfaceMember><gml:Polygon gml:id="P1">{junk}
<gml:exterior><gml:LinearRing><gml:posList>{ring}</gml:posList></gml:LinearRing></gml:exterior>
</gml:Polygon></gml:surfaceMember></gml:MultiSurface></bldg:lod2MultiSurface>
</bldg:Building></core:cityObjectMember></core:CityModel>"""
    path = tmp_path / "invented_tags.gml"
    path.write_text(gml)
    meshes = list(read(str(path), crs="EPSG:25832"))
    assert len(meshes) == 1 and meshes[0].n_faces == 2
    info = geometry._boundary_rank.cache_info()
    assert info.currsize <= info.maxsize
