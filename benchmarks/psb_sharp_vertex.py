"""Rand Index error of the sharp-vertex segmenter on the Princeton segmentation benchmark.

Run by hand and read the tables::

    .venv/bin/python benchmarks/psb_sharp_vertex.py [--data ../shared/data] [--tolerance-angle 20] [--param K=V]

Data: ``shared/data/psb`` holds one mesh per category (19 meshes,
``off/<id>.off``) with its human segmentations (``seg/<id>/<id>_<j>.seg``).
Score: :func:`citymesh_seg.evaluate.psb_rand_index`, the benchmark's own
face-count ``1 − RI``, averaged over the mesh's human segmentations (lower is
better; the human-vs-human baseline over these meshes is about 0.096).

For each mesh the segmenter runs with the paper's automatic number of
clusters (the G(h) rule) and with k given (k = the number of segments of
``<id>_0.seg``), in three configurations (:data:`CONFIGS`): the preset
(``assignment="nearest"``: eq. 4 to the nearest sharp vertex of each cluster,
curvature in units of its 95th percentile), the centroid reading
(``assignment="centroid", curvature_scale=None``: eq. 4 between a vertex and
each cluster's medoid, raw curvature; the preset of the first version) and
the option ``assignment="path"`` (eq. 4 summed along the path); and the preset with
``n_clusters_rule="knee"`` (k from the knee of G instead of its largest
jump; with k given it is the preset). One Markdown
table row per category, the mean over the 19 meshes at the bottom.

Then the paper's four animal-like models (Table 3: fish 15, bird 18, tiger 13,
human head 11 clusters; 11-18 overall): the benchmark has no tiger and no
separate head, so the meshes of its Fish (221-240), Bird (241-260), Fourleg
(381-400, for the tiger) and Human (1-20, for the head) categories that are in
the data are used, and Bust (301-320) as well since it is a human head and
shoulders. For each: vertices, sharp vertices per priority, the initial
number of clusters and the k chosen automatically, next to the paper's; and
the automatic k on a copy decimated (Open3D quadric decimation) to the
paper's vertex count, since the benchmark meshes are 4-20 times denser than
the paper's.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import citymesh_seg as cms  # noqa: E402
from citymesh_seg.evaluate import psb_category, psb_human_rand_index, psb_meshes, psb_rand_index  # noqa: E402
from citymesh_seg.io.segfile import read_seg  # noqa: E402
from citymesh_seg.segment.sharp_vertices import SharpVertexHierarchical, choose_n_clusters  # noqa: E402

SHARED = Path(os.environ.get("CITYMESH_SHARED", ROOT.parent / "shared"))

#: the paper's Table 3 (vertices, priority 1, 2, 3, clusters) and the benchmark category used
PAPER = {
    "fish": (221, "Fish", 1604, 51, 1, 55, 15),
    "bird": (241, "Bird", 567, 49, 0, 10, 18),
    "tiger": (381, "Fourleg", 956, 49, 0, 66, 13),
    "human head": (1, "Human", 428, 19, 12, 64, 11),
    "human head (bust)": (301, "Bust", 428, 19, 12, 64, 11),
}


#: name -> parameters of the configurations compared
CONFIGS = {
    "preset": {},
    "knee": {"n_clusters_rule": "knee"},
    "centroid": {"assignment": "centroid", "curvature_scale": None},
    "path": {"assignment": "path"},
}


def decimated(mesh, n_vertices: int):
    """Quadric decimation of a closed mesh to about ``n_vertices`` vertices (2n − 4 faces)."""
    import open3d as o3d

    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.array(mesh.vertices)),
        o3d.utility.Vector3iVector(np.array(mesh.faces, dtype=np.int32)),
    )
    d = m.simplify_quadric_decimation(2 * n_vertices - 4)
    d.remove_unreferenced_vertices()
    return cms.BuildingMesh(f"{mesh.id}-decimated", np.asarray(d.vertices), np.asarray(d.triangles))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(SHARED / "data"), help="shared data folder (holding psb/)")
    ap.add_argument("--tolerance-angle", type=float, default=20.0)
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE", help="a parameter of every config")
    args = ap.parse_args(argv)
    import json

    extra = {k: json.loads(v) for k, v in (p.split("=", 1) for p in args.param)}
    logging.basicConfig(level=logging.ERROR)
    rows, fitted = [], {}
    t0 = time.perf_counter()
    for mid, off, segs in psb_meshes(args.data):
        mesh = next(iter(cms.read(off)))
        k0 = len(np.unique(read_seg(segs[0])))
        r = dict(id=mid, cat=psb_category(mid), m=mesh.n_faces, k0=k0, human=psb_human_rand_index(segs))
        for name, params in CONFIGS.items():
            params = {**params, **extra}
            auto = SharpVertexHierarchical(tolerance_angle=args.tolerance_angle, **params).fit(mesh)
            r[f"{name}_auto"] = psb_rand_index(auto.labels_, segs)
            if name == "knee":  # the rule is not used when k is given: the preset's
                r["knee_k"] = r["preset_k"]
            else:
                given = SharpVertexHierarchical(tolerance_angle=args.tolerance_angle, n_segments=k0, **params).fit(mesh)
                r[f"{name}_k"] = psb_rand_index(given.labels_, segs)
            if name == "preset":
                r["kauto"] = auto.n_clusters_auto_
                fitted[mid] = (mesh, auto)
            elif name == "knee":
                r["kknee"] = auto.n_clusters_auto_
        rows.append(r)
        print(
            f"{mid:>4} {r['cat']:10s} faces={r['m']:6d} k0={k0:2d} auto k={r['kauto']:2d} (knee {r['kknee']:3d}) "
            + "  ".join(f"{name} auto={r[name + '_auto']:.3f} k={r[name + '_k']:.3f}" for name in CONFIGS),
            file=sys.stderr,
            flush=True,
        )
    print(f"\n{len(rows)} meshes in {time.perf_counter() - t0:.0f} s; tolerance_angle = {args.tolerance_angle}°\n")
    print("Rand Index error (1 − RI, face count, mean over the human segmentations; lower is better)\n")
    keys = [f"{name}_{kind}" for name in CONFIGS for kind in ("auto", "k")]
    print(
        "| category | mesh | faces | k of _0.seg | automatic k (jump / knee) | "
        + " | ".join(
            f"{name}, {'automatic k' if kind == 'auto' else 'k given'}" for name in CONFIGS for kind in ("auto", "k")
        )
        + " | human vs human |"
    )
    print("|---|---:|---:|---:|---:|" + "---:|" * len(keys) + "---:|")
    for r in rows:
        print(
            f"| {r['cat']} | {r['id']} | {r['m']} | {r['k0']} | {r['kauto']} / {r['kknee']} | "
            + " | ".join(f"{r[key]:.3f}" for key in keys)
            + f" | {r['human']:.3f} |"
        )
    mean = {key: float(np.mean([r[key] for r in rows])) for key in keys + ["human"]}
    print(
        f"| **mean** | {len(rows)} | | | | "
        + " | ".join(f"**{mean[key]:.3f}**" for key in keys)
        + f" | {mean['human']:.3f} |"
    )
    got = ", ".join(f"{name} {mean[name + '_k']:.3f}" for name in CONFIGS)
    print(f"\ntarget with k given (issue 15): preset <= 0.22, best option <= 0.20; {got}\n")

    print("The paper's animal-like models (Table 3) and the benchmark meshes used for them\n")
    print(
        "| paper model | benchmark mesh (category) | vertices (paper) | priority 1 / 2 / 3 (paper) "
        "| sharp % (paper) | initial clusters h (paper) | automatic k, jump / knee (paper) "
        "| automatic k, jump / knee, decimated to the paper's vertices |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for name, (mid, cat, nv, p1, p2, p3, kp) in PAPER.items():
        if str(mid) not in fitted:
            print(f"| {name} | {mid} ({cat}): not in the data | | | | | |")
            continue
        mesh, seg = fitted[str(mid)]
        pr = seg.priority_
        a, b, c = (int((pr == i).sum()) for i in (1, 2, 3))
        dec = decimated(mesh, nv)
        sd = SharpVertexHierarchical(tolerance_angle=args.tolerance_angle).fit(dec)
        kd = f"{sd.n_clusters_auto_} / {choose_n_clusters(sd.merge_curve_, 'knee')}"
        kk = f"{seg.n_clusters_auto_} / {choose_n_clusters(seg.merge_curve_, 'knee')}"
        print(
            f"| {name} | {mid} ({cat}) | {mesh.n_vertices} ({nv}) | {a} / {b} / {c} ({p1} / {p2} / {p3}) "
            f"| {100 * (a + b + c) / mesh.n_vertices:.1f} ({100 * (p1 + p2 + p3) / nv:.1f}) "
            f"| {a + b} ({p1 + p2}) | {kk} ({kp}) | {kd} ({dec.n_vertices} vertices) |"
        )


if __name__ == "__main__":
    main()
