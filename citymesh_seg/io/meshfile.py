"""Triangle mesh files: OBJ, PLY, OFF, STL (PLY, OFF, STL through Open3D).

One BuildingMesh per file: id = file stem, ``crs`` None (these formats carry no
CRS), faces in file order (the Princeton benchmark's ``.seg`` files give one
label per face in that order), every triangle its own source polygon
(``SourcePolygon(None, (triangle,))``, ``face_polygon = arange(m)``). Degenerate
triangles are kept (dropping them would break the face order); their normals
are zero. Polygons with more than three corners are fan-triangulated (by
Open3D for PLY / OFF, each triangle then its own polygon).
STL stores three vertices per triangle: coincident vertices are merged
(``merge_vertices``, default on for .stl) so that faces share edges.

OBJ is parsed here (numpy over regular-expression matches), not by Open3D: Open3D
0.20 reads OBJ through Assimp, which silently drops every face that is not a
triangle ("Skipping non-triangle primitive") and reorders the vertices. Each OBJ
face (``f`` line) is one source polygon, fan-triangulated in order; ``v/vt/vn``
and negative (relative) indices are understood; groups, materials, texture
coordinates and normals are ignored.

Open3D is imported inside the reader so that the package (and the QGIS plugin)
works without it. Open3D reports unreadable files with an empty mesh instead of
an error; the reader turns that, and OFF / PLY files with fewer faces than their
header announces (truncated files), into InputError.

Limits (memory follows the file's real content, not what its header claims):
Open3D reserves memory for every vertex an OFF / PLY header announces before it
reads one (a 44-byte header announcing 10^8 vertices made it allocate 2.5 GB,
2*10^9 gave ``MemoryError: std::bad_alloc``). So the header is read first
(streamed in 64 KiB pieces) and its counts are checked against the file size;
a file too small for them is refused (InputError naming the counts, the bytes
they need and the file size) before Open3D is called. The minimum sizes are
facts of the formats, not tunable limits: ASCII OFF one line per vertex
(``OFF_MIN_VERTEX_BYTES``: 6 bytes "0 0 0\\n", NOFF 12, COFF 14, CNOFF 20) and
per face (``OFF_MIN_FACE_BYTES``: 8 bytes "3 0 1 2\\n", a face has 3 corners);
binary PLY the exact bytes of each element's scalar properties
(``PLY_TYPE_BYTES``) plus, per list, its count and, for the faces' vertex index
list, 3 indices; ASCII PLY 2 bytes per number; binary STL 84 + 50 bytes per
triangle (ASCII STL, "solid ...", has no count). OBJ has no counts: it is read
whole and parsed with numpy, memory about 8 times the file size (a 77 MB OBJ of
10^6 vertices and 2*10^6 faces: 0.62 GB for the arrays).
"""

from __future__ import annotations

import logging
import os
import re
import struct

import numpy as np

from ..errors import InputError, require
from ..mesh import BuildingMesh
from ..polygons import SourcePolygon
from . import register_reader

log = logging.getLogger(__name__)

_SUFFIXES = (".obj", ".ply", ".off", ".stl")


#: Bytes a vertex line of an ASCII OFF file needs at least ("0 0 0\n"), per header keyword
#: (NOFF adds a normal, COFF a colour of 4 numbers); a face line needs ``OFF_MIN_FACE_BYTES``
#: ("3 0 1 2\n": a face has at least 3 corners). Facts of the format, not tunable limits.
OFF_MIN_VERTEX_BYTES = {"OFF": 6, "NOFF": 12, "COFF": 14, "CNOFF": 20}
OFF_MIN_FACE_BYTES = 8
#: Bytes of the PLY scalar types (binary formats).
PLY_TYPE_BYTES = {
    "char": 1,
    "int8": 1,
    "uchar": 1,
    "uint8": 1,
    "short": 2,
    "int16": 2,
    "ushort": 2,
    "uint16": 2,
    "int": 4,
    "int32": 4,
    "uint": 4,
    "uint32": 4,
    "float": 4,
    "float32": 4,
    "double": 8,
    "float64": 8,
}
_PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")
#: Header lines are read in pieces of this many bytes (memory stays flat on a file
#: without line breaks); a longer line is judged by its first piece.
_LINE_PIECE = 1 << 16


def _lines(f):
    """Yield (stripped line, offset after it) of a binary file; a line longer than
    ``_LINE_PIECE`` bytes is cut to its first piece (the rest is skipped, not kept)."""
    while True:
        raw = f.readline(_LINE_PIECE)
        if not raw:
            return
        if not raw.endswith(b"\n"):
            while True:
                more = f.readline(_LINE_PIECE)
                if not more or more.endswith(b"\n"):
                    break
        yield raw.strip(), f.tell()


def _count(tok: bytes, path, what: str, where: str) -> int:
    """A non-negative integer count of a mesh header."""
    try:
        n = int(tok)
    except ValueError:
        n = -1
    if n < 0:
        raise InputError(
            path,
            f"{what} {tok.decode('latin-1')[:40]!r} is not a count (a non-negative integer)",
            where=where,
            fix="the header is malformed",
        )
    return n


def _too_small(path, what: str, need: int, have: int, size: int):
    raise InputError(
        path,
        f"{what}, which need at least {need} bytes; the file has {size} bytes ({have} after its header)",
        fix="the file is truncated or its header announces more than it holds; nothing was allocated for it",
    )


def _off_header(path: str, size: int):
    """(n_vertices, n_faces) of an OFF header as Open3D reads it, checked against the file size.

    Open3D takes the first line that is neither empty nor a comment as the keyword
    (OFF, COFF, NOFF, CNOFF), the next as "vertices faces edges", one vertex and one
    face per line after it, and reserves memory for all the vertices at once.
    """
    with open(path, "rb") as f:
        found = []
        for line, end in _lines(f):
            if line and not line.startswith(b"#"):
                found.append((line, end))
                if len(found) == 2:
                    break
    if not found:
        raise InputError(path, "the file is empty (no OFF header)", fix="check that this is an OFF mesh")
    kw = found[0][0].decode("latin-1")
    if kw not in OFF_MIN_VERTEX_BYTES:
        raise InputError(
            path,
            f"header keyword {kw[:40]!r} is not one of {', '.join(OFF_MIN_VERTEX_BYTES)}",
            where="line 1",
            fix="check that this is an ASCII OFF mesh (binary OFF is not read)",
        )
    if len(found) < 2:
        raise InputError(
            path,
            "no counts line ('vertices faces edges') after the OFF keyword",
            fix="the file is truncated or malformed",
        )
    toks = found[1][0].split()
    if len(toks) < 3:
        raise InputError(
            path,
            f"counts line {found[1][0].decode('latin-1')[:60]!r} is not 'vertices faces edges'",
            fix="the OFF header is malformed",
        )
    nv = _count(toks[0], path, "vertex count", "OFF header")
    nf = _count(toks[1], path, "face count", "OFF header")
    body = size - found[1][1]
    need = nv * OFF_MIN_VERTEX_BYTES[kw] + nf * OFF_MIN_FACE_BYTES - 1
    if nv and nf and need > body:
        _too_small(path, f"the {kw} header announces {nv} vertices and {nf} faces", need, body, size)
    return nv, nf


def _ply_header(path: str, size: int):
    """(n_vertices, n_faces) of a PLY header, checked against the file size.

    Binary PLY: every element needs the bytes of its scalar properties plus, per list,
    its count and (for the faces' vertex index list) 3 indices. ASCII PLY: 2 bytes per
    number ("0 "). Open3D (rply) reserves memory for all the vertices at once.
    """
    elements = []  # [name, count, min bytes per element]
    fmt = None
    with open(path, "rb") as f:
        lines = _lines(f)
        first = next(lines, (b"", 0))[0]
        if first != b"ply":
            raise InputError(path, "does not start with 'ply'", where="line 1", fix="check that this is a PLY mesh")
        end = None
        for k, (line, after) in enumerate(lines, 2):
            p = line.split()
            if not p or p[0] in (b"comment", b"obj_info"):
                continue
            where = f"header line {k}"
            if p[0] == b"end_header":
                end = after
                break
            if p[0] == b"format":
                fmt = p[1].decode("latin-1") if len(p) > 1 else ""
                if fmt not in _PLY_FORMATS:
                    raise InputError(
                        path,
                        f"format {fmt[:40]!r} is not one of {', '.join(_PLY_FORMATS)}",
                        where=where,
                        fix="the PLY header is malformed",
                    )
            elif p[0] == b"element" and len(p) == 3:
                name = p[1].decode("latin-1")
                elements.append([name, _count(p[2], path, f"element {name!r} count", where), 0])
            elif p[0] == b"property" and elements and fmt is not None:
                el = elements[-1]
                binary = fmt != "ascii"
                ty = [t.decode("latin-1") for t in p[1:]]
                if ty[:1] == ["list"] and len(ty) == 4 and ty[1] in PLY_TYPE_BYTES and ty[2] in PLY_TYPE_BYTES:
                    items = 3 if el[0] == "face" and ty[3] in ("vertex_indices", "vertex_index") else 0
                    el[2] += (PLY_TYPE_BYTES[ty[1]] + items * PLY_TYPE_BYTES[ty[2]]) if binary else 2 + 2 * items
                elif len(ty) == 2 and ty[0] in PLY_TYPE_BYTES:
                    el[2] += PLY_TYPE_BYTES[ty[0]] if binary else 2
                else:
                    raise InputError(
                        path,
                        f"{line.decode('latin-1')[:60]!r} is not a PLY property",
                        where=where,
                        fix="the PLY header is malformed",
                    )
            else:
                raise InputError(
                    path,
                    f"{line.decode('latin-1')[:60]!r} is not a PLY header line",
                    where=where,
                    fix="the PLY header is malformed",
                )
    if end is None or fmt is None:
        raise InputError(
            path,
            "the PLY header has no " + ("format line" if fmt is None else "end_header"),
            fix="the file is truncated or malformed",
        )
    counts = {name: n for name, n, _ in elements}
    nv, nf = counts.get("vertex"), counts.get("face")
    body = size - end
    need = sum(n * b for _, n, b in elements) - (fmt == "ascii")
    if need > body:
        ann = ", ".join(f"element {name} {n}" for name, n, _ in elements)
        _too_small(path, f"the {fmt} PLY header announces {ann}", need, body, size)
    return (nv, nf) if nv is not None and nf is not None else None


def _stl_check(path: str, size: int):
    """A binary STL's triangle count (bytes 80..84) against the file size (84 + 50 per
    triangle); ASCII STL ("solid ...") has no count."""
    with open(path, "rb") as f:
        head = f.read(84)
    n = int.from_bytes(head[80:84], "little") if len(head) == 84 else None
    if n is not None and size == 84 + 50 * n:
        return
    if head.lstrip()[:5].lower() == b"solid":
        return  # ASCII STL
    if n is None:
        raise InputError(
            path,
            f"the file has {size} bytes: too small for a binary STL (84-byte header) "
            "and not an ASCII STL ('solid ...')",
            fix="check that this is an STL mesh",
        )
    if size < 84 + 50 * n:
        _too_small(
            path, f"the binary STL header announces {n} triangles (84 + 50 bytes each)", 84 + 50 * n, size - 84, size
        )


_STRUCT = {
    "char": "b",
    "int8": "b",
    "uchar": "B",
    "uint8": "B",
    "short": "h",
    "int16": "h",
    "ushort": "H",
    "uint16": "H",
    "int": "i",
    "int32": "i",
    "uint": "I",
    "uint32": "I",
    "float": "f",
    "float32": "f",
    "double": "d",
    "float64": "d",
}


def _bad_face(path, k, what):
    return InputError(
        path,
        f"face {k}: {what}",
        fix="the faces of the file are malformed (or it is truncated); "
        "every face needs 3 or more vertex indices within the vertex count",
    )


def _check_index_lists(path, counts, indices, nv: int) -> None:
    """Refuse faces with fewer than 3 corners or indices outside 0..nv-1 (Open3D crashes on them)."""
    counts = np.asarray(counts, dtype=np.int64)
    bad = np.flatnonzero(counts < 3)
    if len(bad):
        raise _bad_face(path, int(bad[0]), f"{int(counts[bad[0]])} corners")
    idx = np.asarray(indices, dtype=np.int64)
    out = np.flatnonzero((idx < 0) | (idx >= nv))
    if len(out):
        k = int(np.searchsorted(np.cumsum(counts), out[0], side="right"))
        raise _bad_face(path, k, f"vertex index {int(idx[out[0]])} is outside 0..{nv - 1}")


def _text_faces(path, lines, nv: int) -> None:
    """Face lines "n i j k ..." of an ASCII OFF / PLY body, checked (vectorized when every
    line has as many numbers; line by line, to name the bad one, otherwise)."""
    if lines:
        try:
            a = np.array(b" ".join(lines).split(), dtype=np.int64)
        except ValueError:
            a = None
        if a is not None and len(a) % len(lines) == 0:
            a = a.reshape(len(lines), -1)
            if (a[:, 0] == a.shape[1] - 1).all():
                _check_index_lists(path, a[:, 0], a[:, 1:].ravel(), nv)
                return
    counts, indices = [], []
    for k, line in enumerate(lines):
        tok = line.split()
        try:
            n = int(tok[0])
            if n < 3 or len(tok) < n + 1:
                raise _bad_face(path, k, f"{tok[0].decode('latin-1')!r} corners and {len(tok) - 1} indices")
            indices.extend(int(t) for t in tok[1 : n + 1])
        except (ValueError, IndexError):
            raise _bad_face(path, k, f"{line[:60].decode('latin-1')!r} is not 'n i j k ...'") from None
        counts.append(n)
    _check_index_lists(path, counts, indices, nv)


def _data_lines(body: bytes) -> list:
    return [ln for ln in (x.strip() for x in body.split(b"\n")) if ln and not ln.startswith(b"#")]


def _check_faces(path: str, suffix: str, counts) -> None:
    """Check every face before Open3D reads the file: it crashes the process (SIGSEGV)
    on a face of 0 corners or a polygon with an index far out of range."""
    if counts is None or suffix not in (".off", ".ply"):
        return
    nv, nf = counts
    with open(path, "rb") as fh:
        data = fh.read()
    if suffix == ".off":
        lines = _data_lines(data)
        _text_faces(path, lines[2 + nv : 2 + nv + nf], nv)  # keyword, counts, vertices, faces
        return
    end = data.find(b"end_header")
    end = data.find(b"\n", end) + 1
    header = data[:end].decode("latin-1").split("\n")
    fmt, elements = None, []
    for line in header:
        p = line.split()
        if p[:1] == ["format"]:
            fmt = p[1]
        elif p[:1] == ["element"]:
            elements.append((p[1], int(p[2]), []))
        elif p[:1] == ["property"] and elements:
            elements[-1][2].append(p[1:])
    names = [e[0] for e in elements]
    if "face" not in names or not elements[names.index("face")][2] or elements[names.index("face")][2][0][0] != "list":
        return
    if fmt == "ascii":
        lines = _data_lines(data[end:])
        start = sum(n for name, n, _ in elements[: names.index("face")])
        _text_faces(path, lines[start : start + nf], nv)
        return
    order = "<" if fmt == "binary_little_endian" else ">"
    off = end
    for _name, n, props in elements[: names.index("face")]:
        if any(q[0] == "list" for q in props):
            return  # lists before the faces: offsets unknown without parsing them
        off += n * struct.calcsize(order + "".join(_STRUCT[q[0]] for q in props))
    props = elements[names.index("face")][2]
    ct, it = _STRUCT[props[0][1]], _STRUCT[props[0][2]]
    rest = [q for q in props[1:]]
    if any(q[0] == "list" for q in rest):
        return
    rest_size = struct.calcsize(order + "".join(_STRUCT[q[0]] for q in rest))
    csz, isz = struct.calcsize(order + ct), struct.calcsize(order + it)
    if nf and off + csz <= len(data):
        # the usual case, every face with the first face's corner count: one numpy view
        (c0,) = struct.unpack_from(order + ct, data, off)
        rec = np.dtype([("c", order + ct), ("i", order + it, (max(int(c0), 1),)), ("r", f"V{rest_size}")])
        if c0 >= 3 and off + nf * rec.itemsize <= len(data):
            arr = np.frombuffer(data, rec, count=nf, offset=off)
            if (arr["c"] == c0).all():
                _check_index_lists(path, arr["c"], arr["i"].ravel(), nv)
                return
    counts_, indices = [], []
    counts_, indices = [], []
    for k in range(nf):
        if off + csz > len(data):
            raise _bad_face(path, k, "the file ends inside the faces")
        (c,) = struct.unpack_from(order + ct, data, off)
        off += csz
        if c < 3 or off + c * isz > len(data):
            raise _bad_face(path, k, f"{c} corners" if c < 3 else "the file ends inside the face")
        indices.extend(struct.unpack_from(f"{order}{c}{it}", data, off))
        off += c * isz + rest_size
        counts_.append(c)
    _check_index_lists(path, counts_, indices, nv)


def _header_counts(path: str, suffix: str):
    """(n_vertices, n_faces) an OFF or PLY header announces (None for STL or a PLY
    without vertex or face element), after checking that the file is large enough to
    hold what its header announces: Open3D reserves the memory a header asks for
    before it reads a vertex (a 44-byte header announcing 10^8 vertices made it
    allocate 2.5 GB). Raises InputError naming the counts and the size."""
    try:
        size = os.path.getsize(path)
    except OSError as exc:
        raise InputError(path, f"cannot be read ({exc.strerror})") from None
    if suffix == ".off":
        return _off_header(path, size)
    if suffix == ".ply":
        return _ply_header(path, size)
    if suffix == ".stl":
        _stl_check(path, size)
    return None


_OBJ_V = re.compile(rb"^[ \t]*v[ \t]+(\S+)[ \t]+(\S+)[ \t]+(\S+)", re.M)
_OBJ_F = re.compile(rb"^[ \t]*f[ \t]+([^\r\n#]*)", re.M)


def read_obj_arrays(path: str):
    """Parse an OBJ file.

    Returns
    -------
    vertices : (n, 3) float64
    triangles : (m, 3) int64, fan triangulation of the faces in file order
    triangle_face : (m,) int64, index of the ``f`` line each triangle comes from
    corners : (C,) int64 vertex index of every face corner, faces back to back
    counts : (F,) int64 number of corners of each face
    """
    with open(path, "rb") as f:
        data = f.read()
    try:
        v = np.array(_OBJ_V.findall(data), dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise InputError(path, "a vertex line ('v x y z') has coordinates that are not numbers") from None
    flines = _OBJ_F.findall(data)
    if not flines:
        raise InputError(path, "no faces ('f' lines)", fix="check that this is an OBJ mesh")
    tok = np.array(b" ; ".join(flines).split())
    sep = tok == b";"
    face_of = np.cumsum(sep)[~sep]
    try:
        idx = np.char.partition(tok[~sep], b"/")[:, 0].astype(np.int64)
    except ValueError:
        raise InputError(path, "a face line ('f ...') has vertex references that are not integers") from None
    counts = np.bincount(face_of, minlength=len(flines))
    if (counts < 3).any():
        k = int(np.flatnonzero(counts < 3)[0])
        raise InputError(path, f"face {k} (the {k + 1}th 'f' line) has {counts[k]} vertices; a face needs 3")
    if (idx == 0).any():
        raise InputError(path, "a face refers to vertex 0; OBJ indices start at 1")
    neg = idx < 0
    if neg.any():  # relative to the vertices defined before the face line
        vpos = np.array([m.start() for m in re.finditer(rb"^[ \t]*v[ \t]", data, re.M)], dtype=np.int64)
        fpos = np.array([m.start() for m in _OBJ_F.finditer(data)], dtype=np.int64)
        before = np.searchsorted(vpos, fpos)
        idx[neg] = before[face_of[neg]] + idx[neg]
    idx[~neg] -= 1
    if idx.min() < 0 or idx.max() >= len(v):
        raise InputError(path, f"a face refers to a vertex outside 1..{len(v)}")
    start = np.r_[0, np.cumsum(counts)[:-1]]
    ntri = counts - 2
    tri_face = np.repeat(np.arange(len(counts)), ntri)
    j = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
    s0 = start[tri_face]
    tris = np.stack([idx[s0], idx[s0 + j], idx[s0 + j + 1]], axis=1)
    return v, tris, tri_face, idx, counts


def triangle_polygons(local_vertices: np.ndarray, faces: np.ndarray) -> tuple:
    """One SourcePolygon per triangle; rings are read-only (3, 3) views, local coordinates."""
    tris = local_vertices[faces]
    tris.setflags(write=False)
    return tuple(SourcePolygon(None, (t,)) for t in tris)


@register_reader("Mesh", *_SUFFIXES)
def read_meshfile(path, meta: dict, *, merge_vertices: bool | None = None):
    """Yield the one BuildingMesh of an OBJ / PLY / OFF / STL file.

    Parameters
    ----------
    path : str | PathLike
    meta : filled with ``format`` ("Mesh"), ``version`` (None), ``crs`` (None), ``subformat``
    merge_vertices : merge exactly coincident vertices (default: only for .stl)

    Yields
    ------
    BuildingMesh: vertices (n, 3) float64 in the file's units, faces (m, 3) in file order.
    """
    path = str(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in _SUFFIXES:
        raise InputError(path, f"suffix {suffix!r} is not one of {', '.join(_SUFFIXES)}")
    meta.update(version=None, crs=None, subformat=suffix[1:].upper())
    if suffix == ".obj":
        yield _obj_mesh(path)
        return
    o3d = require("open3d", "pointcloud", f"reading {suffix} files")
    counts = _header_counts(path, suffix)  # before Open3D reserves what the header announces
    _check_faces(path, suffix, counts)  # before Open3D crashes on a malformed face
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        m = o3d.io.read_triangle_mesh(path, enable_post_processing=False, print_progress=False)
    v = np.asarray(m.vertices, dtype=np.float64)
    f = np.asarray(m.triangles, dtype=np.int64)
    if len(f) == 0:
        what = "no triangles could be read"
        if len(v) and counts:
            what = f"the header announces {counts[1]} faces but none could be read (truncated file?)"
        raise InputError(path, what, fix=f"check that this is a valid {suffix[1:].upper()} mesh")
    if counts is not None:
        nv, nf = counts
        if len(v) != nv or len(f) < nf:
            raise InputError(
                path,
                f"the header announces {nv} vertices and {nf} faces, {len(v)} and {len(f)} were read",
                fix="the file is truncated or malformed",
            )
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(path, f"a face refers to vertex {int(f.max())}, the file has {len(v)} vertices")
    if not np.isfinite(v).all():
        raise InputError(path, "vertex coordinates are not finite (nan / inf)")
    if merge_vertices if merge_vertices is not None else suffix == ".stl":
        v, inv = np.unique(v, axis=0, return_inverse=True)
        f = inv.ravel()[f]
    origin = np.floor(v.min(axis=0))
    local = v - origin
    stem = os.path.splitext(os.path.basename(path))[0]
    yield BuildingMesh(
        id=stem,
        vertices=local,
        faces=f,
        origin=origin,
        crs=None,
        face_polygon=np.arange(len(f)),
        polygons=triangle_polygons(local, f),
        attributes={
            "format": "Mesh",
            "subformat": suffix[1:].upper(),
            "source_path": os.path.abspath(path),
            "georef": "none",
        },
    )


def _obj_mesh(path: str) -> BuildingMesh:
    v, f, tri_face, corners, counts = read_obj_arrays(path)
    if not np.isfinite(v).all():
        raise InputError(path, "vertex coordinates are not finite (nan / inf)")
    origin = np.floor(v.min(axis=0))
    local = v - origin
    if (counts == 3).all():
        polys = triangle_polygons(local, f)
    else:
        pts = local[corners]
        pts.setflags(write=False)
        polys = tuple(SourcePolygon(None, (r,)) for r in np.split(pts, np.cumsum(counts)[:-1]))
    stem = os.path.splitext(os.path.basename(path))[0]
    return BuildingMesh(
        id=stem,
        vertices=local,
        faces=f,
        origin=origin,
        crs=None,
        face_polygon=tri_face,
        polygons=polys,
        attributes={"format": "Mesh", "subformat": "OBJ", "source_path": os.path.abspath(path), "georef": "none"},
    )
