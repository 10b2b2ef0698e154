"""Byte ranges of a CityGML file's top-level members, read as small documents.

A large CityGML file is cut into chunks for parallel work (``citymesh_seg.batch``)
without parsing it: a byte scan finds the ``cityObjectMember`` start tags (any
prefix, CityGML 1.0 to 3.0), and consecutive members are grouped into ranges of
about ``target_bytes``. A worker reads one range as a document of its own: the
file's header (XML declaration, root start tag with its namespaces, the
``boundedBy`` Envelope and anything else before the first member), the range,
and the file's tail (what follows the last member: the root's end tag). The
reader sees a well-formed CityModel holding only those members, so everything
it checks (root, version, srsName, the XML) is checked as for the whole file.

A rule of the format makes this safe: ``xlink:href`` is resolved inside one
top-level member (see ``reader``), so members never need each other.

Ranges are only made for uncompressed files; ``.gz`` files are one chunk.
"""

from __future__ import annotations

import io
import os
import re

#: a top-level member's start tag: <cityObjectMember>, <core:cityObjectMember ...>
_MEMBER = re.compile(rb"<(?:[A-Za-z_][\w.\-]*:)?cityObjectMember[\s/>]")
#: the root's end tag, searched for in the last bytes of the file
_ROOT_END = re.compile(rb"</(?:[A-Za-z_][\w.\-]*:)?CityModel\s*>")
_TAIL_BYTES = 1 << 16


def member_ranges(path, target_bytes: int) -> list[tuple[int, int]] | None:
    """``[(start, stop), ...]`` byte ranges covering every member of ``path`` in order,
    each about ``target_bytes`` long (at least one member); None when the file is
    not split: compressed, smaller than two targets, one member, or no root end tag
    (a file that is not a plain CityModel is read whole, with the reader's errors).

    The file is scanned in blocks of ``_SCAN_BLOCK`` bytes (read, not mapped, so the
    scan adds one block to the resident memory, whatever the file's size).
    """
    p = os.fspath(path)
    size = os.path.getsize(p)
    if size < 2 * target_bytes or p.lower().endswith(".gz"):
        return None
    with open(p, "rb") as f:
        if f.read(2) == b"\x1f\x8b":
            return None
        tail_start = _root_end(f, size)
        if tail_start is None:
            return None
        starts = _member_starts(f, 0, tail_start)
    if len(starts) < 2:
        return None
    bounds = [starts[0]]
    for s in starts[1:]:
        if s - bounds[-1] >= target_bytes:
            bounds.append(s)
    bounds.append(tail_start)
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:])]


#: bytes read at a time by the scan; a member start tag is far shorter than the overlap
_SCAN_BLOCK = 8 << 20
_OVERLAP = 256


def _member_starts(f, lo: int, hi: int, first_only: bool = False) -> list[int]:
    """Offsets of the member start tags in bytes ``[lo, hi)`` of the open file ``f``."""
    out: list[int] = []
    pos = lo
    while pos < hi:
        f.seek(pos)
        block = f.read(min(_SCAN_BLOCK + _OVERLAP, hi - pos))
        for m in _MEMBER.finditer(block):
            at = pos + m.start()
            if (not out or at > out[-1]) and m.start() < _SCAN_BLOCK:
                out.append(at)
                if first_only:
                    return out
        pos += _SCAN_BLOCK
    return out


def _root_end(f, size: int) -> int | None:
    lo = max(0, size - _TAIL_BYTES)
    f.seek(lo)
    last = None
    for m in _ROOT_END.finditer(f.read()):
        last = m
    return None if last is None else lo + last.start()


def open_member_range(path, start: int, stop: int):
    """Binary file object of ``path``'s header + bytes ``[start, stop)`` + tail, a
    CityModel document of those members (the caller closes it)."""
    p = os.fspath(path)
    size = os.path.getsize(p)
    with open(p, "rb") as f:
        first = _member_starts(f, 0, min(size, start + _OVERLAP), first_only=True)
        tail_start = _root_end(f, size)
        if not first or tail_start is None or not (first[0] <= start < stop <= tail_start):
            raise ValueError(
                f"{p}: bytes {start}..{stop} are not a range of its members (the file changed since it was planned?)"
            )
        f.seek(0)
        head = f.read(first[0])
        f.seek(start)
        body = f.read(stop - start)
        f.seek(tail_start)
        tail = f.read()
    return io.BufferedReader(_Concat((head, body, tail)))


class _Concat(io.RawIOBase):
    """A raw stream over several byte strings, one after the other."""

    def __init__(self, parts):
        self._parts = [memoryview(b) for b in parts if len(b)]
        self._i = self._pos = 0
        self._served = 0

    def readable(self):
        return True

    def consumed(self) -> int:
        """Bytes served so far (progress through the range, header included)."""
        return self._served

    def readinto(self, buf) -> int:
        while self._i < len(self._parts):
            part = self._parts[self._i]
            n = min(len(buf), len(part) - self._pos)
            if n > 0:
                buf[:n] = part[self._pos : self._pos + n]
                self._pos += n
                self._served += n
                return n
            self._i, self._pos = self._i + 1, 0
        return 0
