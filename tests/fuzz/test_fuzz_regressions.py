"""Findings of the reader fuzzer (``test_fuzz_readers.py``), each as its smallest input.

Every test reads its input in the fuzz worker process (``run_case.py``: the same
memory limit, a timeout, a crash of the reader does not take pytest down) and
asserts that the read ends with the package's own error. The ones marked
``xfail(strict=True)`` fail today; the fix of the reader makes them pass, and then
``strict`` makes the suite say to remove the mark.
"""

from __future__ import annotations

import gzip
import struct

import pytest

from .worker import explain

_GML = """<?xml version="1.0" encoding="UTF-8"?>
<core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0" xmlns:bldg="http://www.opengis.net/citygml/building/2.0"
    xmlns:gml="http://www.opengis.net/gml"{model_attr}>
  <core:cityObjectMember>
    <bldg:Building gml:id="B1">
      <bldg:lod2MultiSurface>
        <gml:MultiSurface>
          <gml:surfaceMember>
            <gml:Polygon gml:id="P1">
              <gml:exterior><gml:LinearRing>
                <gml:posList{pos_attr}>0 0 0 1 0 0 1 1 0 0 0 0</gml:posList>
              </gml:LinearRing></gml:exterior>
            </gml:Polygon>
          </gml:surfaceMember>
        </gml:MultiSurface>
      </bldg:lod2MultiSurface>
    </bldg:Building>
  </core:cityObjectMember>
</core:CityModel>
"""
_PLY_HEAD = (
    "ply\nformat {fmt} 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
)
_TRIANGLE = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))


def gml(model_attr: str = "", pos_attr: str = "") -> bytes:
    """One CityGML 2.0 building of one triangle; attributes added to the CityModel / posList."""
    return _GML.format(model_attr=model_attr, pos_attr=pos_attr).encode()


def _read(worker, tmp_path, name: str, data: bytes) -> dict:
    path = tmp_path / name
    path.write_bytes(data)
    return worker.run({"path": str(path), "options": {}, "segment": False})


def test_the_minimal_inputs_read(fuzz_worker, tmp_path):
    """The inputs below, before their one defect, are read: the defect is what fails."""
    ply = _PLY_HEAD.format(fmt="ascii") + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    for name, data in (
        ("b.gml", gml()),
        ("b.gml.gz", gzip.compress(gml(), mtime=0)),
        ("m.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
        ("m.ply", ply.encode()),
    ):
        res = _read(fuzz_worker, tmp_path, name, data)
        assert res["outcome"] == "ok" and res["buildings"] == 1, (name, explain(res))


# -- CityGML: srsDimension that is not a positive integer ------------------------------------------
# found as: citygml1 ... xml: <core:CityModel> attribute srsDimension= '#UUID_...'  -> ValueError
#           citygml2 ... number: '3' (srsDimension) -> '0.5'                      -> ValueError
# citymesh_seg/io/citygml/geometry.py (was io/citygml.py), _mesh: ``d = int(dim) if dim else 3``;
# 0 then divides by zero in _ring_points, negative values reach numpy's reshape there, 1 a
# broadcast of (n, 1) against (3,) in _mesh.
# fixed: io/citygml/geometry._dimension refuses anything but 2 or 3, naming srsDimension
@pytest.mark.parametrize("where", ["CityModel", "posList"])
@pytest.mark.parametrize("value", ["x", "0.5", "0", "-3", "1"])
def test_citygml_srs_dimension_not_a_positive_integer(fuzz_worker, tmp_path, where, value):
    attr = f' srsDimension="{value}"'
    data = gml(model_attr=attr) if where == "CityModel" else gml(pos_attr=attr)
    res = _read(fuzz_worker, tmp_path, "b.gml", data)
    assert res["outcome"] == "error", explain(res)
    assert "srsDimension" in res["message"], res["message"]


# -- gzip: a corrupt deflate stream --------------------------------------------------------------
# found as: citygml_gz ... bytes: flip bits (offset:bit) 14:6 of 2117 -> zlib.error
# citymesh_seg/io/xmlsafe.py peek_head (and the streaming read below it, the same ``except``)
# catch OSError / EOFError (truncated files, bad CRC) but not zlib.error, which a damaged
# compressed block raises.
# fixed: xmlsafe turns zlib.error into its 'cannot decompress' InputError
def test_gzip_corrupt_deflate_block(fuzz_worker, tmp_path):
    gz = bytearray(gzip.compress(gml(), compresslevel=6, mtime=0))
    gz[12] ^= 0xFF  # the first bytes of the deflate stream (the header is 10 bytes)
    try:
        gzip.decompress(bytes(gz))
    except Exception as exc:  # noqa: BLE001 - the damage this test is about
        assert type(exc).__name__ == "error" and type(exc).__module__ == "zlib"
    res = _read(fuzz_worker, tmp_path, "b.gml.gz", bytes(gz))
    assert res["outcome"] == "error", explain(res)
    assert res["type"] == "InputError" and "decompress" in res["message"], res["message"]


# -- OFF / PLY: faces that make Open3D crash the process ---------------------------------------
# open3d.io.read_triangle_mesh segfaults (the whole run, or QGIS, dies) on
# (a) a face whose corner count reads as 0 (also "0.5" or a vertex line "-0.1 0.2 0.3" shifted
#     into the faces, which Open3D reads as 0: "0.5 0 1 2" crashes the same way);
# (b) a polygon of 4 or more corners with a vertex index far outside the vertices (1000000,
#     -5, -7 crash in OFF, ASCII and binary PLY alike; Open3D
#     triangulates polygons with the coordinates before meshfile.py can check the indices;
#     triangles with such indices are refused by meshfile.py today).
# The header size check of meshfile.py passes: the files are big enough for their counts.
# found as: off ... lines: line 2 of 4988 twice (the count line read as a vertex shifts a
#           vertex line into the faces) -> SIGSEGV; header: count '1663' -> 1 -> SIGSEGV
#           ply ... bytes: insert b'\x00' at 204 (first byte after end_header: the first face's
#           uchar count becomes 0) -> SIGSEGV; ply: 'property float z' -> 'ushort' -> SIGSEGV;
#           bytes: copy 640 bytes from 1 to 1068 (a face of 133 corners, indices garbage) -> SIGSEGV
#           ply_ascii ... ply: format ascii -> 'binary_big_endian' -> SIGSEGV
def _ply_binary(*faces) -> bytes:
    head = _PLY_HEAD.format(fmt="binary_little_endian").encode()
    vertices = struct.pack("<9f", *(c for p in _TRIANGLE for c in p))
    return head + vertices + b"".join(struct.pack(f"<B{len(f)}i", len(f), *f) for f in faces)


_OFF = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n"
_PLY_ASCII = _PLY_HEAD.format(fmt="ascii") + "0 0 0\n1 0 0\n0 1 0\n"
CRASHES = {
    "off-face-0-corners": ("m.off", (_OFF + "0        \n").encode()),
    "off-vertex-line-read-as-face": ("m.off", (_OFF + "-0.105517 0.2 0.3\n").encode()),
    "off-quad-index-1000000": ("m.off", (_OFF + "4 0 1 2 1000000\n").encode()),
    "ply-ascii-face-0-corners": ("m.ply", (_PLY_ASCII + "0 0 1 2\n").encode()),
    "ply-binary-face-0-corners": ("m.ply", _ply_binary(()) + struct.pack("<3i", 0, 1, 2)),
    "ply-binary-byte-inserted-after-header": (
        "m.ply",
        _ply_binary((0, 1, 2)).replace(b"end_header\n", b"end_header\n\x00"),
    ),
    "ply-binary-quad-index-minus-5": ("m.ply", _ply_binary((0, 1, 2, -5))),
}


# fixed: meshfile._check_faces refuses such faces before Open3D reads the file
@pytest.mark.parametrize("case", sorted(CRASHES))
def test_mesh_face_that_crashes_open3d(fuzz_worker, tmp_path, case):
    name, data = CRASHES[case]
    res = _read(fuzz_worker, tmp_path, name, data)
    assert res["outcome"] == "error", explain(res)
    assert res["type"] == "InputError", res


def test_mesh_faces_meshfile_refuses_today(fuzz_worker, tmp_path):
    """What meshfile.py already refuses, the neighbours of the crashes above: a triangle with
    an index out of range, a polygon with the first index past the end, a negative count."""
    for name, data in (
        ("m.off", (_OFF + "3 0 1 7\n").encode()),
        ("m.off", (_OFF + "4 0 1 2 3\n").encode()),
        ("m.off", (_OFF + "-3 0 1 2\n").encode()),
        ("m.ply", _ply_binary((0, 1, 7))),
    ):
        res = _read(fuzz_worker, tmp_path, name, data)
        assert res["outcome"] == "error" and res["type"] == "InputError", (data, explain(res))
