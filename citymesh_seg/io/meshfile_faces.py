"""Face checks of OFF and PLY bodies before Open3D reads them.

Open3D crashes the process (SIGSEGV) on a face of fewer than 3 corners or with a
vertex index far out of range, so ``_check_faces`` reads every face first: ASCII
OFF / PLY face lines "n i j k ..." and binary PLY face records (one numpy view
when every face has the first face's corner count, record by record otherwise).
A bad face is InputError naming the face index. Used by ``meshfile.read_meshfile``
after ``meshfile_header._header_counts``.
"""

from __future__ import annotations

import struct

import numpy as np

from ..errors import InputError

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
