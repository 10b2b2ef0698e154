"""The output file from the temporary CityJSONSeq of ``CityJSONStream``, piece by piece.

The stream appends one CityJSONFeature per building (its CityObjects, its own
vertex list, indices into it) to a temporary file, one line each. On close,
``write_document`` turns it into one CityJSON 2.0 document in one pass over the
lines: the header members, then ``CityObjects`` as read (``children`` set to their
final value, boundary indices renumbered: a vertex another building near it in the
run wrote already is not written again, see ``VertexWindow``), then ``vertices``
(shifted by whole scale steps so that their minimum is 0, the translate moved by
as much), which were copied to a second temporary file during
the pass. ``write_seq`` writes the header line and copies the feature lines
(re-encoded only where ``children`` changed). Memory: one feature at a time.

The JSON text is the standard library's (``json.dumps`` of one feature's members
at a time, indented to their depth), so that it is the text ``json.dump`` of the
whole document would give with the same ``indent``.
"""

from __future__ import annotations

import json
import os
import shutil

import numpy as np


class JsonText:
    """``json.dump(doc, indent=indent)``'s text, one member or array item at a time."""

    def __init__(self, indent=None):
        self.indent = indent
        self.pad = None if indent is None else (" " * indent if isinstance(indent, int) else str(indent))
        self.key_sep = ": " if indent else ":"

    def dumps(self, value, depth: int = 0) -> str:
        """``value`` as it appears nested ``depth`` levels deep."""
        s = json.dumps(value, indent=self.indent, separators=None if self.indent else (",", ":"), allow_nan=False)
        return s if self.pad is None or not depth else s.replace("\n", "\n" + self.pad * depth)

    def nl(self, depth: int) -> str:
        return "" if self.pad is None else "\n" + self.pad * depth

    def inner(self, value, depth: int) -> str:
        """The members / items of a dict or list nested ``depth`` levels deep, without its
        brackets (``""`` for an empty one): chunks of one container join with ``","``."""
        if not value:
            return ""
        s = self.dumps(value, depth)
        return s[1 : len(s) - 1 - len(self.nl(depth))]


def _remap(b, index: list):
    """Nested boundary lists with every vertex index i replaced by ``index[i]``."""
    if b and isinstance(b[0], list):
        return [_remap(x, index) for x in b]
    return [index[i] for i in b]


#: vertices remembered for deduplication across buildings (bytes keys: ~60 bytes each)
WINDOW = 1 << 18


class VertexWindow:
    """Global vertex numbers for the features' vertices, a vertex written once when it
    was also written among the last ~``limit`` to ``2 * limit`` new vertices (buildings
    that touch are near each other in a file): bounded memory, and exactly the one-shot
    deduplication for outputs of up to ``limit`` vertices."""

    def __init__(self, limit: int = WINDOW):
        self.limit, self.n, self.cur, self.old = limit, 0, {}, {}

    def take(self, verts: np.ndarray) -> tuple[list, np.ndarray]:
        """(global number of each row of ``verts`` (V, 3) int64, the rows that are new)."""
        index, new = [], []
        cur, old = self.cur, self.old
        for row, key in enumerate(map(bytes, verts)):
            g = cur.get(key)
            if g is None:
                g = old.get(key)
                if g is None:
                    g = cur[key] = self.n
                    self.n += 1
                    new.append(row)
            index.append(g)
        if len(cur) > self.limit:
            self.old, self.cur = cur, {}
        return index, verts[new]


def _features(seq_path):
    with open(seq_path, "rb") as f:
        yield from enumerate(f)


def _fix_children(objs: dict, children: dict) -> None:
    """Set the final ``children`` of the objects of one feature (``children``: {id: list},
    an empty list removes the member)."""
    for oid, o in objs.items():
        if oid in children:
            o.pop("children", None)
            if children[oid]:
                o["children"] = children[oid]


def write_document(out, seq_path, header: dict, children: dict, indent=None, shift=None) -> int:
    """Write CityJSON to ``out`` (a path) from the feature lines of ``seq_path``; the
    number of vertices. ``header``: the members before ``CityObjects``; ``shift``: (3,)
    integers subtracted from every vertex (the header's translate says so). Vertices
    repeated across buildings are written once (``VertexWindow``)."""
    jt = JsonText(indent)
    side = out + ".vertices"
    n_vertices = 0
    window = VertexWindow()
    try:
        with open(out, "w", encoding="utf-8") as f, open(side, "w", encoding="utf-8") as vf:
            f.write("{" + jt.inner(header, 0) + "," + jt.nl(1) + json.dumps("CityObjects") + jt.key_sep + "{")
            first_obj = first_vertex = True
            for _, raw in _features(seq_path):
                feat = json.loads(raw)
                objs = feat["CityObjects"]
                _fix_children(objs, children)
                verts = np.asarray(feat["vertices"], dtype=np.int64).reshape(-1, 3)
                if shift is not None:
                    verts = verts - shift
                index, verts = window.take(verts)
                if index != list(range(len(index))):
                    for o in objs.values():
                        for g in o.get("geometry", ()):
                            g["boundaries"] = _remap(g["boundaries"], index)
                if objs:
                    f.write(("" if first_obj else ",") + jt.inner(objs, 1))
                    first_obj = False
                if len(verts):
                    vf.write(("" if first_vertex else ",") + jt.inner(verts.tolist(), 1))
                    first_vertex = False
                n_vertices = window.n
            f.write((jt.nl(1) if not first_obj else "") + "}," + jt.nl(1) + json.dumps("vertices") + jt.key_sep + "[")
            vf.flush()
            with open(side, encoding="utf-8") as vr:
                shutil.copyfileobj(vr, f, 1 << 20)
            f.write((jt.nl(1) if not first_vertex else "") + "]" + jt.nl(0) + "}")
            f.flush()
            os.fsync(f.fileno())
    finally:
        if os.path.exists(side):
            os.remove(side)
    return n_vertices


def write_seq(out, seq_path, header: dict, children: dict, fix_lines: set) -> None:
    """Write CityJSONSeq to ``out``: the header line, then the feature lines of
    ``seq_path`` (those in ``fix_lines`` with their final ``children``)."""
    jt = JsonText(None)
    with open(out, "w", encoding="utf-8") as f:
        f.write(jt.dumps(header) + "\n")
        for lineno, raw in _features(seq_path):
            if lineno in fix_lines:
                feat = json.loads(raw)
                _fix_children(feat["CityObjects"], children)
                f.write(jt.dumps(feat) + "\n")
            else:
                f.write(raw.decode("utf-8"))
        f.flush()
        os.fsync(f.fileno())
