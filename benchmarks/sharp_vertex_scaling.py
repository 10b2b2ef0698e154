"""Time and memory of the sharp-vertex segmenter as a function of the number of faces.

Not a timed test: run it by hand and read the numbers::

    .venv/bin/python benchmarks/sharp_vertex_scaling.py [--repeats 3] [--levels 4]

Meshes: the Princeton benchmark's human (``psb/off/1.off``, 9408 faces),
decimated by Open3D's quadric decimation to ``--base`` faces (1500), then
refined ``--levels − 1`` times by one of two subdivisions, each multiplying
the faces by 4 (1.5 k, 6 k, 24 k, 96 k faces):

* midpoint: every triangle split into 4 at its edge midpoints. The surface is
  the same polyhedron at every level: new vertices lie on the old faces, so
  the ACPs, the convex hulls and the sharp vertices are those of the base
  mesh. This isolates the cost of the mesh size for a given shape.
* loop: Loop's smoothing subdivision. The surface gets smoother and denser,
  more vertices become extreme points of their patch's hull, and the number
  of sharp vertices grows with the mesh: the Dijkstra runs (one per
  priority-1/2 vertex, O(s12 · n log n)) and the (s12 × s) distance block
  then grow faster than the faces.

For each mesh: wall time of ``fit`` (median of ``--repeats`` runs, automatic
k), the sharp vertices s (priorities 1-3) and s12 (priorities 1-2, the
Dijkstra sources), the time per Dijkstra source and vertex, the log-log
slope of time against faces (least squares over the levels, and between
consecutive levels), and memory: the tracemalloc peak of one ``fit`` (numpy
allocations are traced) and the largest dense array by construction —
max(s12 · s, min(chunk, s12) · n, k · n) float64 values, where chunk·n ≤ 4·10⁶
is a Dijkstra block — next to the (sharp × vertices) bound s · n.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from citymesh_seg import BuildingMesh  # noqa: E402
from citymesh_seg.segment import sharp_vertices as sv  # noqa: E402

SHARED = Path(os.environ.get("CITYMESH_SHARED", ROOT.parent / "shared"))
HUMAN = SHARED / "data/psb/off/1.off"


def meshes(base: int, levels: int):
    import open3d as o3d

    m = o3d.io.read_triangle_mesh(str(HUMAN))
    m = m.simplify_quadric_decimation(base)
    m.remove_unreferenced_vertices()
    for kind in ("midpoint", "loop"):
        for lev in range(levels):
            if lev == 0:
                mm = m
            elif kind == "midpoint":
                mm = m.subdivide_midpoint(lev)
            else:
                mm = m.subdivide_loop(lev)
            yield kind, BuildingMesh(f"{kind}{lev}", np.asarray(mm.vertices), np.asarray(mm.triangles))


def slope(x, y) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", type=int, default=1500, help="faces of the decimated base mesh")
    ap.add_argument("--levels", type=int, default=4, help="subdivision levels (x4 faces each)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    rows = []
    for kind, mesh in meshes(args.base, args.levels):
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            seg = sv.SharpVertexHierarchical().fit(mesh)
            times.append(time.perf_counter() - t)
        tracemalloc.start()
        seg = sv.SharpVertexHierarchical().fit(mesh)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        n, m = mesh.n_vertices, mesh.n_faces
        s = int((seg.priority_ > 0).sum())
        k = len(seg.centroids_)
        chunk = max(1, sv._CHUNK_ELEMENTS // n)
        s12 = len(seg.sharp_)
        largest = max(s12 * s, min(chunk, s12) * n, k * n)
        rows.append(
            dict(
                kind=kind,
                m=m,
                n=n,
                s=s,
                s12=s12,
                k=k,
                t=statistics.median(times),
                peak=peak / 2**20,
                largest=largest * 8 / 2**20,
                bound=s * n * 8 / 2**20,
            )
        )
        r = rows[-1]
        print(
            f"{kind:8s} faces={m:7d} vertices={n:6d} sharp={s:5d} (p1-2 {r['s12']:4d}) k={k:3d} "
            f"time={r['t']:7.2f} s ({1e9 * r['t'] / (max(s12, 1) * n):5.0f} ns per source·vertex)  "
            f"peak={r['peak']:7.1f} MB  largest dense={r['largest']:7.1f} MB  "
            f"sharp x vertices={r['bound']:8.1f} MB",
            flush=True,
        )
    print()
    print(
        "| subdivision | faces | vertices | sharp s (p1-2 s12) | time (s) | slope to previous "
        "| ns / (s12·n) | tracemalloc peak (MB) | largest dense array (MB) | s × n (MB) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for kind in ("midpoint", "loop"):
        rr = [r for r in rows if r["kind"] == kind]
        for i, r in enumerate(rr):
            sl = "" if i == 0 else f"{slope([rr[i - 1]['m'], r['m']], [rr[i - 1]['t'], r['t']]):.2f}"
            print(
                f"| {kind} | {r['m']} | {r['n']} | {r['s']} ({r['s12']}) | {r['t']:.2f} | {sl} "
                f"| {1e9 * r['t'] / (max(r['s12'], 1) * r['n']):.0f} | {r['peak']:.1f} "
                f"| {r['largest']:.1f} | {r['bound']:.1f} |"
            )
    print()
    for kind in ("midpoint", "loop"):
        rr = [r for r in rows if r["kind"] == kind]
        print(
            f"{kind}: log-log slope of time vs faces = {slope([r['m'] for r in rr], [r['t'] for r in rr]):.2f} "
            f"(target <= 1.3); sharp vertices {rr[0]['s']} -> {rr[-1]['s']}; "
            f"largest dense array <= s x n: {all(r['largest'] <= r['bound'] + 1e-9 for r in rr)}"
        )


if __name__ == "__main__":
    main()
