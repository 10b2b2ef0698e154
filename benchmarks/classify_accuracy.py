"""Area-weighted polygon-level class accuracy (roof / wall / ground) of the
classifier on every labeled CityGML / CityJSON file in ../shared/data, truth
stripped before classifying; plus face-level accuracy on the Collada sample
(10 % faces flipped). Prints a Markdown table.

    .venv/bin/python benchmarks/classify_accuracy.py [--method kmeans++ --per segment] [--param preset=building]

``--method`` segments first and classifies ``per="segment"`` (area-weighted vote
inside each segment): what a segmentation is worth for semantics.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

import citymesh_seg as cms
from citymesh_seg.classes import SurfaceClass
from citymesh_seg.classify import classify
from citymesh_seg.pipeline import segment_mesh

ROOT = Path(__file__).resolve().parents[1]
MAIN = (SurfaceClass.ROOF.value, SurfaceClass.WALL.value, SurfaceClass.GROUND.value)


def accuracy(path, method=None, per="face", params=None):
    tot = ok = 0.0
    n = 0
    for m in cms.read(path):
        if m.truth is None:
            continue
        bare = m.without_truth()
        if method is None:
            seg = classify(bare)
        else:
            seg = segment_mesh(bare, method, per=per, random_state=0, **(params or {}))
        pc, _ = seg.polygon_classes()
        for p, c in zip(m.polygons, pc):
            if p.truth in MAIN:
                tot += p.area
                ok += p.area * (c == p.truth)
                n += 1
    return (ok / tot if tot else None), n


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default=os.environ.get("CITYMESH_SHARED", str(ROOT.parent / "shared")))
    ap.add_argument("--method", default=None, help="segment first with this method (default: classify faces)")
    ap.add_argument("--per", default="segment", choices=["face", "segment"])
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE", help="a method parameter")
    args = ap.parse_args(argv)
    params = dict(p.split("=", 1) for p in args.param)
    data = Path(args.shared) / "data"
    files = sorted(p for p in (data / "citygml").rglob("*") if p.suffix in (".gml", ".citygml"))
    files += sorted(p for p in (data / "cityjson").rglob("*") if p.suffix in (".json", ".jsonl"))
    t0 = time.perf_counter()
    print("| file | polygons | area-weighted accuracy |\n|---|---|---|")
    accs = []
    for f in files:
        acc, n = accuracy(f, args.method, args.per, params)
        if acc is None:
            continue
        accs.append(acc)
        print(f"| {f.relative_to(data)} | {n} | {acc:.5f} |")
    tot = ok = 0.0
    n_faces = 0
    for m in cms.read(ROOT / "sample_data/neighbourhood.dae"):
        n_faces += m.n_faces
        seg = classify(m.without_truth())
        tot += m.face_areas.sum()
        ok += m.face_areas[seg.classes == m.truth].sum()
    print(f"| sample_data/neighbourhood.dae (face level, 10 % faces flipped) | {n_faces} faces | {ok / tot:.5f} |")
    print(
        f"\n{len(accs)} labeled files; median {np.median(accs):.5f}, mean {np.mean(accs):.5f}, min {min(accs):.5f}; "
        f"{time.perf_counter() - t0:.1f} s"
    )


if __name__ == "__main__":
    main()
