"""Time to read and triangulate one CityGML polygon of 10^4 .. 10^6 vertices (one posList).

    .venv/bin/python benchmarks/huge_polygon.py [--max 1000000]

Prints, per size: the posList's megabytes, read time (parse + triangulation, through
the CityGML reader) and the triangulation alone, with and without a hole, and the
area error against the exact polygon. Rings above ``polygons.LARGE_RING`` vertices
go to GEOS's constrained Delaunay triangulation; below, earcut.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from citymesh_seg.io import read
from citymesh_seg.mesh import BuildingMesh
from citymesh_seg.polygons import LARGE_RING, SourcePolygon

HEAD = (
    '<?xml version="1.0"?><CityModel xmlns="http://www.opengis.net/citygml/2.0" '
    'xmlns:bldg="http://www.opengis.net/citygml/building/2.0" xmlns:gml="http://www.opengis.net/gml">'
    '<cityObjectMember><bldg:Building gml:id="B"><bldg:lod2MultiSurface><gml:MultiSurface srsName="EPSG:25832">'
    "<gml:surfaceMember><gml:Polygon><gml:exterior><gml:LinearRing><gml:posList>"
)
TAIL = (
    "</gml:posList></gml:LinearRing></gml:exterior></gml:Polygon></gml:surfaceMember></gml:MultiSurface>"
    "</bldg:lod2MultiSurface></bldg:Building></cityObjectMember></CityModel>"
)


def circle(n, r, cx=500000.0, cy=5700000.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[cx + r * np.cos(t), cy + r * np.sin(t), np.zeros(n)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--max", type=int, default=1_000_000)
    args = ap.parse_args()
    print(f"rings above {LARGE_RING} vertices: GEOS constrained Delaunay; below: earcut")
    print("| vertices | posList MB | read + triangulate s | triangulate s | with a hole (1 %) s | area rel. error |")
    print("|---:|---:|---:|---:|---:|---:|")
    n = 10_000
    with tempfile.TemporaryDirectory() as d:
        while n <= args.max:
            ring = circle(n, 50.0)
            text = " ".join(np.char.mod("%.3f", np.vstack([ring, ring[:1]]).ravel()))
            p = Path(d) / "big.gml"
            p.write_text(HEAD + text + TAIL)
            t0 = time.perf_counter()
            (m,) = read(p)
            t_read = time.perf_counter() - t0
            t0 = time.perf_counter()
            BuildingMesh.from_polygons("b", [SourcePolygon("p", (ring,))])
            t_tri = time.perf_counter() - t0
            hole = circle(max(n // 100, 3), 10.0)[::-1]
            t0 = time.perf_counter()
            mh = BuildingMesh.from_polygons("b", [SourcePolygon("p", (ring, hole))])
            t_hole = time.perf_counter() - t0
            exact = 0.5 * n * 50.0**2 * np.sin(2 * np.pi / n)
            err = abs(m.face_areas.sum() - exact) / exact
            print(
                f"| {n} | {len(text) / 2**20:.1f} | {t_read:.2f} | {t_tri:.2f} | {t_hole:.2f} | {err:.1e} |", flush=True
            )
            assert mh.n_faces > 0
            n *= 10


if __name__ == "__main__":
    main()
