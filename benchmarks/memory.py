"""Peak resident memory of a city-sized run: parent and each worker, 250 MB vs 1 GB input.

    .venv/bin/python benchmarks/memory.py [--sizes 250,1000] [--jobs 2] [--method kmeans++]

For each size, a synthetic CityGML made of the NRW LoD2 tile's buildings repeated
and shifted (``synthetic.py``) is written to a temporary folder, segmented by
``citymesh-seg segment BIG.gml -o OUT.gpkg --jobs N`` in a child process, and
removed. The process tree is sampled every 0.2 s (psutil): printed are the peak
RSS of the parent and the largest peak of any worker, the buildings written and
the time. Targets (issue 13): below 400 MB each, and flat (within 20 %) between
the smallest and the largest input.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent))

from synthetic import make_city  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("CITYMESH_SHARED", ROOT.parent / "shared")) / "data"
NRW = DATA / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"


def measure(cmd) -> dict:
    """Run ``cmd``; peak RSS (MB) of the process and of its largest child, and the time."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ps = psutil.Process(proc.pid)
    parent = child = 0.0
    workers = set()
    while proc.poll() is None:
        try:
            parent = max(parent, ps.memory_info().rss / 2**20)
            for c in ps.children(recursive=True):
                try:
                    rss = c.memory_info().rss / 2**20
                except psutil.NoSuchProcess:
                    continue
                workers.add(c.pid)
                child = max(child, rss)
        except psutil.NoSuchProcess:
            break
        time.sleep(0.2)
    out, err = proc.communicate()
    return {
        "rc": proc.returncode,
        "parent": parent,
        "worker": child,
        "workers": len(workers),
        "seconds": time.perf_counter() - t0,
        "stdout": out,
        "stderr": err,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="250,1000", help="input sizes in MB")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--method", default="kmeans++")
    a = ap.parse_args()
    exe = [sys.executable, "-m", "citymesh_seg.cli"]
    print(f"{'input MB':>8} {'buildings':>9} {'jobs':>4} {'s':>7} {'parent MB':>9} {'worker MB':>9} {'procs':>5}")
    rows = []
    for mb in (float(x) for x in a.sizes.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            big, out = Path(tmp) / "big.gml", Path(tmp) / "out.gpkg"
            info = make_city(NRW, big, mb)
            r = measure(exe + ["segment", str(big), "-o", str(out), "--jobs", str(a.jobs), "--method", a.method])
            if r["rc"] not in (0, 1):
                sys.exit(f"run failed ({r['rc']}):\n{r['stderr'][-2000:]}")
            n = r["stdout"].split(" buildings segmented")[0].rsplit("\n", 1)[-1]
            rows.append(r)
            print(
                f"{info['bytes'] / 1e6:8.0f} {n:>9} {a.jobs:4d} {r['seconds']:7.0f} {r['parent']:9.0f} "
                f"{r['worker']:9.0f} {r['workers']:5d}",
                flush=True,
            )
    if len(rows) > 1:
        lo, hi = rows[0], rows[-1]
        print(
            f"growth smallest -> largest input: parent {hi['parent'] / lo['parent'] - 1:+.0%}, "
            f"worker {hi['worker'] / lo['worker'] - 1:+.0%}"
        )


if __name__ == "__main__":
    main()
