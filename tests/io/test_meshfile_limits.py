"""OFF / PLY / STL headers that announce more than the file holds are refused before
anything is allocated (Open3D reserves the memory a header asks for: a 44-byte OFF
header announcing 10^8 vertices made it allocate 2.5 GB, 2*10^9 gave
``MemoryError: std::bad_alloc``)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from citymesh_seg.errors import InputError
from citymesh_seg.io import read

from ..support import read_limited

TRI = "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
PLY_HEAD = (
    "ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
    "element face {nf}\nproperty list uchar int vertex_indices\nend_header\n"
)


def _bombs(tmp_path) -> dict:
    """name -> (path, announced count that must appear in the message)."""
    out = {}

    def put(name, data, count):
        p = tmp_path / name
        p.write_bytes(data if isinstance(data, bytes) else data.encode())
        out[name] = (p, count)

    put("v1e8.off", f"OFF\n{10**8} 1 0\n" + TRI, 10**8)  # the 44-byte header of the issue
    put("v2e9.off", f"OFF\n{2 * 10**9} 1 0\n" + TRI, 2 * 10**9)  # std::bad_alloc today
    put("f1e8.off", f"# comment\nOFF\n3 {10**8} 0\n" + TRI, 10**8)
    put("v1e8.ply", PLY_HEAD.format(fmt="ascii", nv=10**8, nf=1) + TRI, 10**8)
    put("v2e9.ply", PLY_HEAD.format(fmt="ascii", nv=2 * 10**9, nf=1) + TRI, 2 * 10**9)
    body = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + struct.pack("<B3i", 3, 0, 1, 2)
    put("v1e8_bin.ply", PLY_HEAD.format(fmt="binary_little_endian", nv=10**8, nf=1).encode() + body, 10**8)
    put("t4e9.stl", b"\0" * 80 + struct.pack("<I", 2**32 - 1) + b"\0" * 50, 2**32 - 1)
    return out


def _run_limited(path, extra_bytes=1 << 30) -> dict:
    """Read ``path`` in a child process whose address space may grow by ``extra_bytes`` (1 GiB)."""
    return read_limited(path, extra_bytes)


@pytest.mark.parametrize("name", ["v1e8.off", "v2e9.off", "v1e8.ply", "v1e8_bin.ply", "t4e9.stl"])
def test_header_bomb_ends_with_package_error_under_1gb_address_space(tmp_path, name):
    path, count = _bombs(tmp_path)[name]
    out = _run_limited(path)
    assert out["result"] == "package error", out
    assert out["type"] == "InputError"
    msg = out["message"]
    assert msg.startswith(str(path) + ":") and str(count) in msg, msg
    assert f"the file has {path.stat().st_size} bytes" in msg, msg
    assert out["maxrss_mb"] < 600, out  # open3d + the package are ~240 MB; nothing was reserved


@pytest.mark.parametrize(
    "name", ["v1e8.off", "v2e9.off", "f1e8.off", "v1e8.ply", "v2e9.ply", "v1e8_bin.ply", "t4e9.stl"]
)
def test_header_counts_checked_against_size(tmp_path, name):
    path, count = _bombs(tmp_path)[name]
    with pytest.raises(InputError) as ei:
        list(read(path))
    msg = str(ei.value)
    assert str(path) in msg and str(count) in msg and "need at least" in msg, msg
    assert f"the file has {path.stat().st_size} bytes" in msg, msg


def test_exact_sizes_are_accepted(tmp_path):
    """The smallest files the rules allow are read: a one-line-per-vertex OFF without a
    final newline, a binary PLY of exactly its element sizes, a binary STL of 84 + 50 n bytes."""
    off = tmp_path / "min.off"
    off.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2")  # 6 + 6 + 6 + 7 bytes after the header
    (m,) = list(read(off))
    assert m.n_faces == 1 and m.n_vertices == 3
    ply = tmp_path / "min.ply"
    body = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + struct.pack("<B3i", 3, 0, 1, 2)
    ply.write_bytes(PLY_HEAD.format(fmt="binary_little_endian", nv=3, nf=1).encode() + body)
    (m,) = list(read(ply))
    np.testing.assert_array_equal(m.faces, [[0, 1, 2]])
    stl = tmp_path / "min.stl"
    tri = struct.pack("<12f", 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0) + b"\0\0"
    stl.write_bytes(b"\0" * 80 + struct.pack("<I", 1) + tri)
    (m,) = list(read(stl))
    assert m.n_faces == 1 and m.n_vertices == 3
    # one byte less than the binary PLY needs: refused before reading
    ply.write_bytes(PLY_HEAD.format(fmt="binary_little_endian", nv=3, nf=1).encode() + body[:-1])
    with pytest.raises(InputError, match=r"min\.ply.*element vertex 3, element face 1.*need at least 49 bytes"):
        list(read(ply))
    stl.write_bytes(b"\0" * 80 + struct.pack("<I", 2) + tri)
    with pytest.raises(InputError, match=r"min\.stl.*announces 2 triangles.*need at least 184 bytes"):
        list(read(stl))


def test_malformed_headers_name_the_line(tmp_path):
    cases = {
        "neg.off": ("OFF\n-1 1 0\n" + TRI, "vertex count '-1' is not a count"),
        "kw.off": ("OFFX\n3 1 0\n" + TRI, "header keyword 'OFFX'"),
        "nocount.off": ("OFF\n", "no counts line"),
        "two.off": ("OFF\n3 1\n" + TRI, "is not 'vertices faces edges'"),
        "neg.ply": (PLY_HEAD.format(fmt="ascii", nv=-3, nf=1) + TRI, "element 'vertex' count '-3'"),
        "fmt.ply": (PLY_HEAD.format(fmt="binary_middle_endian", nv=3, nf=1) + TRI, "format 'binary_middle_endian'"),
        "noend.ply": (PLY_HEAD.format(fmt="ascii", nv=3, nf=1).replace("end_header\n", ""), "no end_header"),
        "junk.ply": ("ply\nformat ascii 1.0\nhello world\n", "header line 3: 'hello world'"),
    }
    for name, (text, needle) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(InputError) as ei:
            list(read(p))
        assert str(p) in str(ei.value) and needle in str(ei.value), (name, str(ei.value))


def test_long_comment_lines_before_the_off_header(tmp_path):
    """Header lines are read in 64 KiB pieces: a 1 MiB comment line is skipped, not kept."""
    p = tmp_path / "comment.off"
    p.write_text("#" + "x" * (1 << 20) + "\nOFF\n" + "#" + "y" * 70000 + "\n3 1 0\n" + TRI)
    (m,) = list(read(p))
    assert m.n_faces == 1
