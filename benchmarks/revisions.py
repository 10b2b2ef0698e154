"""End-to-end time of this tree against another git revision, measured side by side.

    .venv/bin/python benchmarks/revisions.py REV [--mb 20] [--methods planar,kmeans++] [--jobs 1,2] [--repeat 3]

``--methods`` takes ``default`` too: the method a run without ``--method`` gets
(kmeans++ with preset=building).

This machine's speed drifts by a factor of two over hours, so figures measured in
different sessions cannot be compared. This script checks ``REV`` out into a
temporary git worktree and times, for the synthetic file of about ``--mb`` MB
(``synthetic.py``: the NRW tile's buildings repeated), the same run as
``throughput.py``'s end to end (read, normalize, segment, classify, write a
GeoPackage through ``batch.run``, as the command does: with two jobs the workers
write part GeoPackages that the output appends, where the tree has them) with each tree's package in a fresh process,
alternating the two trees ``--repeat`` times (best of each), after one untimed
run of each. It prints both times, their ratio, and the bare ``lxml`` parse of
the same file (best of three before each pair of runs, the best of all kept: the
parse drifts with the machine too) and this tree's ratio to it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lxml import etree

sys.path.insert(0, str(Path(__file__).resolve().parent))

from synthetic import make_city  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("CITYMESH_SHARED", ROOT.parent / "shared")) / "data"
NRW = DATA / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"

#: run in a child process with the tree's package first on sys.path: one untimed run
#: (imports, the forkserver), then the timed one; prints the seconds
CHILD = """
import sys, time
sys.path.insert(0, sys.argv[1])
import citymesh_seg as cms
from citymesh_seg import batch

try:  # as the command does: a pool's workers write part GeoPackages the output appends
    from citymesh_seg.batch_parts import Tally, written
    from citymesh_seg.io.atomic import temp_folder
    from citymesh_seg.io.vector_stream import part_options
except ImportError:  # a tree from before the parts
    written = None

def run(path, method, jobs, out):
    if written is None:
        job = batch.Job(method=method, layer_level="segment")
        with cms.open_writer(out) as sink:
            for item in batch.iter_buildings(batch.run([path], job, jobs=jobs)):
                if not isinstance(item, batch.Failure):
                    sink.write([item])
        return
    job = batch.Job(method=method, layer_level="segment", layer_part=part_options(out))
    with cms.open_writer(out) as sink, temp_folder(out) as parts:
        chunks = batch.run([path], job, jobs=jobs, parts_dir=parts if jobs > 1 else None)
        for item in written(chunks, sink, job):
            if not isinstance(item, (batch.Failure, Tally)):
                sink.write([item])

if __name__ == "__main__":
    path, method, jobs, out = sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5]
    method = None if method == "default" else method  # no --method: kmeans++ preset=building
    run(path, method, jobs, out + ".warm.gpkg")
    t = time.perf_counter()
    run(path, method, jobs, out)
    print(time.perf_counter() - t)
"""


def parse_time(path: Path, repeat: int = 3) -> float:
    """Best of ``repeat`` bare ``lxml.etree.parse`` of ``path`` (s), measured in this process."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        etree.parse(str(path))
        times.append(time.perf_counter() - t0)
    return min(times)


def timed(tree: Path, path: Path, method: str, jobs: int, tmp: Path) -> float:
    script = tmp / "child.py"
    script.write_text(CHILD)
    out = tmp / f"out-{os.getpid()}-{time.monotonic_ns()}.gpkg"
    # the tree on PYTHONPATH too: the pool's forkserver and workers are new interpreters,
    # where the package's editable install would otherwise win over a sys.path insert
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    res = subprocess.run(
        [sys.executable, str(script), str(tree), str(path), method, str(jobs), str(out)],
        check=True,
        capture_output=True,
        text=True,
        cwd=tmp,
        env=env,
    )
    return float(res.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the git revision to compare with (e.g. a session's first commit)")
    ap.add_argument("--mb", type=float, default=20.0)
    ap.add_argument("--methods", default="planar,kmeans++")
    ap.add_argument("--jobs", default="1,2")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        other = tmp / "worktree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(other), a.rev], check=True)
        try:
            synth = tmp / "synthetic.gml"
            info = make_city(NRW, synth, a.mb)
            print(f"synthetic ({info['copies']} x NRW), {synth.stat().st_size / 1e6:.1f} MB")
            head = f"{'method':<9} {'jobs':>4} {a.rev[:12]:>12} {'this tree':>10} {'speed-up':>8}"
            print(f"{head} {'lxml s':>7} {'ratio':>6}")
            for method in a.methods.split(","):
                for jobs in (int(j) for j in a.jobs.split(",")):
                    old, new, xml = [], [], []
                    for _ in range(a.repeat):  # alternated: both trees (and the parse) see the same drift
                        xml.append(parse_time(synth))
                        old.append(timed(other, synth, method, jobs, tmp))
                        new.append(timed(ROOT, synth, method, jobs, tmp))
                    print(
                        f"{method:<9} {jobs:4d} {min(old):12.2f} {min(new):10.2f} "
                        f"{min(old) / min(new):8.2f} {min(xml):7.3f} {min(new) / min(xml):6.1f}",
                        flush=True,
                    )
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(other)], check=False)


if __name__ == "__main__":
    main()
