"""Speed of the spectral segmenter (issue 4).

1. One Fiedler vector of ``L v = λ D v`` on a mesh of about 160 000 faces:
   ARPACK shift-invert ``eigsh(L, k=2, M=D, sigma=-1e-3, which="LM")`` against
   the project's LOBPCG + pyamg smoothed-aggregation solver, in the same run,
   on the same matrix (the paper-preset affinity W of the mesh), each solve
   repeated and the best and median times printed, with the ratio (target >= 5x)
   and the NCC of both sweep cuts (target: within 1 %).
   Meshes: ``sphere`` = open3d ``create_sphere(resolution=200)`` (159 200
   faces, W = 1 everywhere); ``armadillo`` = the largest benchmark mesh
   (psb 281, 50 542 faces) split 1 → 4 by edge midpoints (202 168 faces,
   a real curvature/dihedral affinity).
   Both solvers run with BLAS limited to one thread, as the segmenter does
   (``single_threaded_blas``); ``--default-threads`` repeats the comparison with
   the BLAS library's own thread count.
2. Full segmentation of every benchmark mesh in shared/data/psb/off with k from
   its first human segmentation (``<id>_0.seg``): time per mesh, total, and
   per 10 000 faces.

    .venv/bin/python benchmarks/spectral_speed.py [--mesh sphere armadillo] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pyamg  # noqa: F401  imported before any timing (the solver imports it lazily)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SHARED = Path(os.environ.get("CITYMESH_SHARED", ROOT.parent / "shared"))

import citymesh_seg as cms  # noqa: E402
from citymesh_seg.evaluate import psb_meshes  # noqa: E402
from citymesh_seg.io.segfile import read_seg  # noqa: E402
from citymesh_seg.segment import spectral  # noqa: E402
from citymesh_seg.segment.spectral import SpectralNCC, fiedler_vector, ncc_sweep  # noqa: E402


def sphere_mesh():
    import open3d as o3d

    s = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=200)
    return cms.BuildingMesh("sphere200", np.asarray(s.vertices), np.asarray(s.triangles))


def subdivide(v, f):
    """1 → 4 midpoint subdivision (flat: the new vertices stay on the old faces)."""
    e = np.sort(np.r_[f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    k = len(f)
    inv = inv.ravel() + len(v)
    m01, m12, m20 = inv[:k], inv[k : 2 * k], inv[2 * k :]
    v2 = np.r_[v, v[uniq].mean(axis=1)]
    f2 = np.r_[np.c_[f[:, 0], m01, m20], np.c_[f[:, 1], m12, m01], np.c_[f[:, 2], m20, m12], np.c_[m01, m12, m20]]
    return v2, f2


def armadillo_mesh():
    m = next(cms.read(SHARED / "data/psb/off/281.off"))
    v, f = subdivide(m.vertices, m.faces)
    return cms.BuildingMesh("psb281x4", v, f)


def timed(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, times


def compare(mesh, repeat, label):
    W = SpectralNCC().affinity(mesh)
    n = W.shape[0]
    print(f"\n## {mesh.id}: {n} faces, {W.nnz // 2} dual edges, BLAS threads: {label}")
    (v_e, lam_e), t_e = timed(lambda: fiedler_vector(W, solver="eigsh", rng=0), repeat)
    (v_l, lam_l), t_l = timed(lambda: fiedler_vector(W, solver="lobpcg-amg", rng=0), repeat)
    ncc_e, side_e = ncc_sweep(W, v_e)
    ncc_l, side_l = ncc_sweep(W, v_l)
    differ = min((side_e == side_l).mean(), (side_e != side_l).mean())  # up to swapping sides
    print(
        f"eigsh shift-invert : best {min(t_e):7.2f} s  median {statistics.median(t_e):7.2f} s  "
        f"lambda2 {lam_e:.6e}  NCC {ncc_e:.6g}"
    )
    print(
        f"LOBPCG + AMG       : best {min(t_l):7.2f} s  median {statistics.median(t_l):7.2f} s  "
        f"lambda2 {lam_l:.6e}  NCC {ncc_l:.6g}"
    )
    print(
        f"ratio eigsh / LOBPCG: best {min(t_e) / min(t_l):.1f}x, median "
        f"{statistics.median(t_e) / statistics.median(t_l):.1f}x (target >= 5x)"
    )
    print(
        f"NCC difference: {100 * abs(ncc_l - ncc_e) / ncc_e:.3f} % (target <= 1 %); "
        f"faces on different sides of the two cuts: {100 * differ:.2f} %"
        + (" (a sphere's λ2 is multiple: equal cuts in different directions)" if mesh.id.startswith("sphere") else "")
    )
    return min(t_e) / min(t_l), abs(ncc_l - ncc_e) / ncc_e


def full_psb():
    print("\n## Full segmentation of the benchmark meshes, k from <id>_0.seg (paper preset, lobpcg-amg)\n")
    print("| mesh | faces | k | time (s) | s per 10k faces | time without warm start (s) |")
    print("|---|---:|---:|---:|---:|---:|")
    tot_t = tot_c = tot_f = 0.0
    for mid, off, segs in psb_meshes(SHARED / "data"):
        m = next(cms.read(off))
        k = len(np.unique(read_seg(segs[0])))
        _ = m.face_adjacency  # reading, not segmenting
        t = time.perf_counter()
        SpectralNCC(n_segments=k, random_state=0).fit(m)
        dt = time.perf_counter() - t
        t = time.perf_counter()
        SpectralNCC(n_segments=k, random_state=0, warm_start=False).fit(m)
        dc = time.perf_counter() - t
        tot_t += dt
        tot_c += dc
        tot_f += m.n_faces
        print(f"| {mid} | {m.n_faces} | {k} | {dt:.2f} | {1e4 * dt / m.n_faces:.2f} | {dc:.2f} |", flush=True)
    print(f"| **all 19** | {int(tot_f)} | | **{tot_t:.1f}** | **{1e4 * tot_t / tot_f:.2f}** | {tot_c:.1f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mesh", nargs="+", default=["sphere", "armadillo"], choices=["sphere", "armadillo"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--default-threads", action="store_true", help="also compare with BLAS's own threads")
    ap.add_argument("--skip-psb", action="store_true")
    args = ap.parse_args(argv)
    print(
        f"cores: {os.cpu_count()}, load average {os.getloadavg()[0]:.2f} "
        f"(machine shared: compare the two solvers within this run only)"
    )
    meshes = {"sphere": sphere_mesh, "armadillo": armadillo_mesh}
    for name in args.mesh:
        mesh = meshes[name]()
        with spectral.single_threaded_blas():
            compare(mesh, args.repeat, "1")
        if args.default_threads:
            compare(mesh, args.repeat, "default")
    if not args.skip_psb:
        with spectral.single_threaded_blas():
            full_psb()


if __name__ == "__main__":
    main()
