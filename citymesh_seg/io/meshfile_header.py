"""Size checks of mesh file headers (OFF, PLY, binary STL) before Open3D reads them.

Open3D reserves memory for every vertex an OFF / PLY header announces before it
reads one, so ``_header_counts`` reads the header first (streamed in
``_LINE_PIECE`` pieces: memory stays flat on a file without line breaks) and
refuses a file too small for its counts (InputError naming the counts, the bytes
they need and the file size). The minimum sizes are facts of the formats
(``OFF_MIN_VERTEX_BYTES``, ``OFF_MIN_FACE_BYTES``, ``PLY_TYPE_BYTES``; binary STL
84 + 50 bytes per triangle), not tunable limits. Used by ``meshfile.read_meshfile``.
"""

from __future__ import annotations

import os

from ..errors import InputError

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
