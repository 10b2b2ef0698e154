"""Synthetic CityGML cities made of real buildings, repeated and shifted (for scale benchmarks).

    .venv/bin/python benchmarks/synthetic.py SRC.gml OUT.gml --mb 250

Copies the top-level members of ``SRC`` (a real CityGML file) until ``OUT`` holds
about ``--mb`` megabytes: copy k is shifted east by k times the source's extent
plus 100 m (coordinates in ``gml:posList`` / ``gml:pos``, 3D), and its ``gml:id``
values and ``#id`` references get the suffix ``_k`` so that ids stay unique.
The header (root, namespaces, Envelope) and tail of ``SRC`` are kept; the
Envelope is not widened (readers do not use it for geometry).
"""

from __future__ import annotations

import argparse
import os
import re

import numpy as np

_MEMBER = re.compile(rb"<(?:[A-Za-z_][\w.\-]*:)?cityObjectMember[\s/>]")
_ROOT_END = re.compile(rb"</(?:[A-Za-z_][\w.\-]*:)?CityModel\s*>")
_COORDS = re.compile(rb"(<gml:(?:posList|pos)\b[^>]*>)([^<]*)(<)")
_ID = re.compile(rb'(gml:id="|xlink:href="#)([^"]+)(")')


def _parts(data: bytes):
    starts = [m.start() for m in _MEMBER.finditer(data)]
    end = list(_ROOT_END.finditer(data))[-1].start()
    return data[: starts[0]], data[starts[0] : end], data[end:]


def _extent(body: bytes) -> float:
    xs = [np.array(m.group(2).split(), dtype=np.float64)[0::3] for m in _COORDS.finditer(body)]
    x = np.concatenate(xs)
    return float(x.max() - x.min())


def _shifted(body: bytes, dx: float, k: int) -> bytes:
    def coords(m):
        v = np.array(m.group(2).split(), dtype=np.float64).reshape(-1, 3)
        v[:, 0] += dx
        return m.group(1) + " ".join(f"{c:.3f}" for c in v.ravel()).encode() + m.group(3)

    body = _COORDS.sub(coords, body)
    return _ID.sub(lambda m: m.group(1) + m.group(2) + f"_{k}".encode() + m.group(3), body)


def make_city(src, out, megabytes: float) -> dict:
    """Write ``out`` (about ``megabytes`` MB) from the buildings of ``src``; returns
    ``{"copies", "bytes"}``."""
    data = open(src, "rb").read()
    head, body, tail = _parts(data)
    step = _extent(body) + 100.0
    target = megabytes * 1e6
    k = 0
    with open(out, "wb") as f:
        f.write(head)
        n = len(head) + len(tail)
        while n < target or k == 0:
            chunk = body if k == 0 else _shifted(body, k * step, k)
            f.write(chunk)
            n += len(chunk)
            k += 1
        f.write(tail)
    return {"copies": k, "bytes": os.path.getsize(out)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src")
    ap.add_argument("out")
    ap.add_argument("--mb", type=float, default=20.0)
    a = ap.parse_args()
    print(make_city(a.src, a.out, a.mb))


if __name__ == "__main__":
    main()
