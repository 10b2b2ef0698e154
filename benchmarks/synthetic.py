"""Synthetic CityGML cities made of real buildings, repeated and shifted (for scale benchmarks).

    .venv/bin/python benchmarks/synthetic.py SRC.gml OUT.gml --mb 250 [--also OTHER.gml ...]

Copies the top-level members of ``SRC`` (a real CityGML file) until ``OUT`` holds
about ``--mb`` megabytes: copy k is shifted east by k times the source's extent
plus 100 m (coordinates in ``gml:posList`` / ``gml:pos``, 3D), and its ``gml:id``
values and ``#id`` references get the suffix ``_k`` so that ids stay unique.
The header (root, namespaces, Envelope) and tail of ``SRC`` are kept; the
Envelope is not widened (readers do not use it for geometry).

``--also``: the copies take the members of ``SRC`` and of each other file in
turn (copy k those of file k mod n). The buildings of another file are moved
into ``SRC``'s frame: translated so that their south-west corner is that of
``SRC`` (then shifted east as every copy), and every ``srsName`` they carry set
to that of ``SRC``'s Envelope; their structure (per-polygon ``srsName``, xlinks,
attributes) is kept. Each file needs the namespace prefixes of ``SRC``'s header.
"""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

import numpy as np

_MEMBER = re.compile(rb"<(?:[A-Za-z_][\w.\-]*:)?cityObjectMember[\s/>]")
_ROOT_END = re.compile(rb"</(?:[A-Za-z_][\w.\-]*:)?CityModel\s*>")
_COORDS = re.compile(rb"(<gml:(?:posList|pos)\b[^>]*>)([^<]*)(<)")
_ID = re.compile(rb'(gml:id="|xlink:href="#)([^"]+)(")')


def _parts(data: bytes):
    starts = [m.start() for m in _MEMBER.finditer(data)]
    end = list(_ROOT_END.finditer(data))[-1].start()
    return data[: starts[0]], data[starts[0] : end], data[end:]


_SRS = re.compile(rb'srsName="[^"]*"')


def _bounds(body: bytes) -> tuple[float, float, float]:
    """(x min, y min, x max) of the coordinates in ``body``."""
    xy = np.concatenate(
        [np.array(m.group(2).split(), dtype=np.float64).reshape(-1, 3)[:, :2] for m in _COORDS.finditer(body)]
    )
    return float(xy[:, 0].min()), float(xy[:, 1].min()), float(xy[:, 0].max())


def _shifted(body: bytes, dx: float, k: int, dy: float = 0.0) -> bytes:
    def coords(m):
        v = np.array(m.group(2).split(), dtype=np.float64).reshape(-1, 3)
        v[:, 0] += dx
        v[:, 1] += dy
        return m.group(1) + " ".join(f"{c:.3f}" for c in v.ravel()).encode() + m.group(3)

    body = _COORDS.sub(coords, body)
    return _ID.sub(lambda m: m.group(1) + m.group(2) + f"_{k}".encode() + m.group(3), body)


def make_city(src, out, megabytes: float, also=()) -> dict:
    """Write ``out`` (about ``megabytes`` MB) from the buildings of ``src`` (and, in
    turn, of the files ``also``: see the module docstring); returns ``{"copies", "bytes"}``."""
    head, body, tail = _parts(open(src, "rb").read())
    x0, y0, x1 = _bounds(body)
    bodies = [(body, 0.0, 0.0)]  # (members, shift into src's frame)
    width = x1 - x0
    srs = _SRS.search(head)
    for other in also:
        _, b, _ = _parts(open(other, "rb").read())
        bx0, by0, bx1 = _bounds(b)
        if srs is not None:
            b = _SRS.sub(lambda m: srs.group(0), b)
        bodies.append((b, x0 - bx0, y0 - by0))
        width = max(width, bx1 - bx0)
    step = width + 100.0
    target = megabytes * 1e6
    k = 0
    with open(out, "wb") as f:
        f.write(head)
        n = len(head) + len(tail)
        while n < target or k < len(bodies):
            b, dx, dy = bodies[k % len(bodies)]
            chunk = b if k == 0 else _shifted(b, dx + k * step, k, dy)
            f.write(chunk)
            n += len(chunk)
            k += 1
        f.write(tail)
    return {"copies": k, "bytes": os.path.getsize(out)}


DATA = Path(os.environ.get("CITYMESH_SHARED", Path(__file__).resolve().parents[2] / "shared")) / "data"
NRW = DATA / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
BERLIN = DATA / "citygml/berlin/berlin_open_data_sample_data.citygml"
#: the benchmarks' synthetic files (``--synthetic``): "mix" is the issue's "synthetic file
#: made of" the NRW tile and the Berlin sample; "nrw" the NRW tile alone, as in the
#: figures of earlier sessions
CITIES = {"mix": (("NRW", NRW), ("Berlin", BERLIN)), "nrw": (("NRW", NRW),)}


def benchmark_city(kind: str, out, megabytes: float) -> str:
    """Write the synthetic file ``kind`` (``CITIES``) of about ``megabytes`` MB to
    ``out``; its label for the tables ("synthetic (8 x NRW + 7 x Berlin)")."""
    names, srcs = zip(*CITIES[kind])
    info = make_city(srcs[0], out, megabytes, srcs[1:])
    counts = [len(range(i, info["copies"], len(srcs))) for i in range(len(srcs))]
    return "synthetic (" + " + ".join(f"{c} x {n}" for c, n in zip(counts, names)) + ")"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src")
    ap.add_argument("out")
    ap.add_argument("--mb", type=float, default=20.0)
    ap.add_argument("--also", nargs="*", default=(), help="more files whose buildings alternate with SRC's")
    a = ap.parse_args()
    print(make_city(a.src, a.out, a.mb, a.also))


if __name__ == "__main__":
    main()
