"""OBJ / PLY / OFF / STL reader: Princeton benchmark meshes and generated files."""

from __future__ import annotations

import time

import numpy as np
import pytest

from citymesh_seg import SourcePolygon
from citymesh_seg.errors import InputError
from citymesh_seg.io import open_stream, read


def _psb():
    from tests.conftest import DATA

    return sorted((DATA / "psb/off").glob("*.off"), key=lambda p: int(p.stem))


def off_arrays(path):
    """(vertices, faces) of a triangle OFF file, parsed independently of the reader."""
    lines = path.read_text().split("\n")
    nv, nf = map(int, lines[1].split()[:2])
    v = np.loadtxt(lines[2 : 2 + nv], dtype=np.float64).reshape(-1, 3)
    f = np.loadtxt(lines[2 + nv : 2 + nv + nf], dtype=np.int64).reshape(nf, -1)
    assert (f[:, 0] == 3).all()
    return v, f[:, 1:4]


def test_all_19_psb_meshes_match_their_seg_files(data_dir):
    paths = _psb()
    assert len(paths) == 19
    for path in paths:
        s = open_stream(path)
        (m,) = list(s)
        seg = data_dir / f"psb/seg/{path.stem}/{path.stem}_0.seg"
        n_labels = sum(1 for _ in seg.open())
        assert m.n_faces == n_labels, path.name
        assert m.id == path.stem and m.crs is None and s.meta["crs"] is None
        assert s.meta["format"] == "Mesh" and s.meta["subformat"] == "OFF"


@pytest.mark.parametrize("path", _psb()[::6], ids=lambda p: p.name)
def test_psb_faces_in_file_order(path):
    v, f = off_arrays(path)
    (m,) = list(read(path))
    np.testing.assert_array_equal(m.faces, f)
    np.testing.assert_allclose(m.real_vertices, v, atol=1e-12)
    np.testing.assert_array_equal(m.face_polygon, np.arange(len(f)))
    assert len(m.polygons) == len(f) and all(isinstance(p, SourcePolygon) and p.id is None for p in m.polygons[:10])
    k = len(f) // 2
    np.testing.assert_allclose(m.polygons[k].rings[0], m.vertices[f[k]])


def test_largest_psb_mesh_is_fast(data_dir):
    path = max(_psb(), key=lambda p: p.stat().st_size)
    assert path.name == "281.off"
    list(read(data_dir / "psb/off/341.off"))  # warm up (imports open3d)
    t = time.perf_counter()
    (m,) = list(read(path))
    dt = time.perf_counter() - t
    assert m.n_faces == 50542
    assert dt < 2.0, f"{path.name} took {dt:.2f} s"


def test_obj_polygons_negative_indices_and_order(tmp_path):
    p = tmp_path / "house.obj"
    p.write_text(
        "# a box with a quad floor\n"
        "o house\n"
        "v 500000.25 5700000.5 10\nv 500004.25 5700000.5 10\nv 500004.25 5700003.5 10\n"
        "v 500000.25 5700003.5 10\n"
        "vt 0 0\nvn 0 0 -1\n"
        "f 1/1/1 4/1/1 3/1/1 2/1/1\n"
        "v 500002.25 5700002 13.5\n"
        "f -5 -4 -1\n"  # 1 2 5
        "f 2//1 3//1 5//1\n"
    )
    s = open_stream(p)
    (m,) = list(s)
    assert s.meta["subformat"] == "OBJ"
    np.testing.assert_array_equal(m.faces, [[0, 3, 2], [0, 2, 1], [0, 1, 4], [1, 2, 4]])
    np.testing.assert_array_equal(m.face_polygon, [0, 0, 1, 2])
    assert [len(q.rings[0]) for q in m.polygons] == [4, 3, 3]
    # precision is kept for 7-digit coordinates (float64 parse)
    assert m.real_vertices[0].tolist() == [500000.25, 5700000.5, 10.0]
    assert (m.face_normals[:2, 2] < -0.99).all()


def test_ply_and_stl_through_open3d(tmp_path):
    o3d = pytest.importorskip("open3d")
    box = o3d.geometry.TriangleMesh.create_box(2.0, 3.0, 4.0)
    box.compute_triangle_normals()
    o3d.io.write_triangle_mesh(str(tmp_path / "box.ply"), box)
    o3d.io.write_triangle_mesh(str(tmp_path / "box.stl"), box)
    (ply,) = list(read(tmp_path / "box.ply"))
    np.testing.assert_array_equal(ply.faces, np.asarray(box.triangles))
    (stl,) = list(read(tmp_path / "box.stl"))
    assert stl.n_faces == 12 and stl.n_vertices == 8  # STL's per-triangle corners merged
    np.testing.assert_allclose(np.ptp(stl.real_vertices, axis=0), [2, 3, 4])
    v = stl.vertices[stl.faces]
    vol = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6
    assert vol == pytest.approx(24.0)


# -------------------------------------------------------------- bad input
def test_bad_truncated_off(tmp_path, data_dir):
    p = tmp_path / "cut.off"
    p.write_bytes((data_dir / "psb/off/1.off").read_bytes()[:150000])
    with pytest.raises(InputError, match="cut.off.*(announces|truncated)"):
        list(read(p))


def test_bad_empty_and_junk(tmp_path):
    for name, data in [
        ("empty.off", b""),
        ("junk.ply", b"hello"),
        ("junk.stl", b"\x00" * 10),
        ("junk.obj", b"nothing here\n"),
    ]:
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(InputError, match=name):
            list(read(p))


def test_bad_face_index(tmp_path):
    p = tmp_path / "idx.off"
    p.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
    with pytest.raises(InputError, match="idx.off.*vertex index 7"):
        list(read(p))
    q = tmp_path / "idx.obj"
    q.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(InputError, match="idx.obj.*outside"):
        list(read(q))


def test_bad_obj_lines(tmp_path):
    cases = {
        "two.obj": ("v 0 0 0\nv 1 0 0\nf 1 2\n", "2 vertices"),
        "zero.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "start at 1"),
        "word.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf a b c\n", "not integers"),
        "nan.obj": ("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "not finite"),
    }
    for name, (text, msg) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(InputError, match=f"{name}.*{msg}"):
            list(read(p))
