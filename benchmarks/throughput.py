"""End-to-end throughput against a bare XML parse, with 1 and 2 worker processes.

    .venv/bin/python benchmarks/throughput.py [--mb 20] [--methods planar,kmeans++,default] [--repeat 1]

For the NRW LoD2 tile, the Berlin sample and a synthetic file of about ``--mb``
megabytes made of them (``synthetic.py``; ``--synthetic nrw``: of the NRW
buildings alone, as the figures of earlier sessions), prints per method and
jobs: buildings per second end to end (read, normalize, segment, classify,
write a GeoPackage, exactly what ``citymesh-seg segment`` does), the time of
``lxml.etree.parse`` alone on the same file measured in the same run (before
each run, the best so far kept: the parse drifts with the machine too), their
ratio, and the speed-up of ``--jobs 2`` over ``--jobs 1``. A file's rows are
printed when all its runs are done, every ratio with the best parse of all of them. Targets (issue 13):
ratio <= 8 with one job on files over 10 MB; speed-up >= 1.7 with two jobs. First it
prints what two processes get from the machine at that moment (a pure-Python loop
alone and two at once), and the same for this very work (two chunks of the
synthetic file read and segmented alone and at once, which also share the VM's
memory bus and caches): the ceilings of any two-job speed-up measured in that run.
Times are the best of ``--repeat`` runs, after one untimed run per method in this
process (the package imports its libraries on first use; the pool's workers do
pay their imports, as in a real run). The last three columns time the
``citymesh-seg segment`` command itself in a new process (interpreter start and
imports included, in the parent and in the workers, with compiled modules kept as
an installed package has them): what a user waits for.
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

from synthetic import CITIES, benchmark_city  # noqa: E402

import citymesh_seg as cms  # noqa: E402
from citymesh_seg import batch  # noqa: E402
from citymesh_seg.batch_parts import Tally, finish_chunk, written  # noqa: E402
from citymesh_seg.io.atomic import temp_folder  # noqa: E402
from citymesh_seg.io.vector_stream import part_options  # noqa: E402

DATA = Path(os.environ.get("CITYMESH_SHARED", Path(__file__).resolve().parents[2] / "shared")) / "data"
NRW = DATA / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
BERLIN = DATA / "citygml/berlin/berlin_open_data_sample_data.citygml"


def _named(method: str) -> str | None:
    """The Job's method of a ``--methods`` entry: ``default`` is none named (what a run
    without ``--method`` gets: kmeans++ with preset=building); a named method runs its
    paper preset (``--method kmeans++``)."""
    return None if method == "default" else method


def best(f, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return min(times), out


def _spin(n: int = 6_000_000) -> float:
    t = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t


def parallel_ceiling() -> float:
    """What two processes get from this machine: 2 x (time of a pure-Python loop
    alone) / (wall time of two of them at once). 2.0 on two free cores; less when the
    VM's second core is shared (the ceiling of any ``--jobs 2`` speed-up measured now)."""
    import multiprocessing

    alone, both = [], []
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_spin, [100_000, 100_000])  # the workers started
        for _ in range(3):  # alternated, best of each: the VM's speed drifts
            alone.append(_spin())
            t = time.perf_counter()
            pool.map(_spin, [6_000_000, 6_000_000])
            both.append(time.perf_counter() - t)
    return 2 * min(alone) / min(both)


def _chunk_seconds(args) -> float:
    """Seconds of what a pool's worker does with chunk ``i`` of ``path``: ``run_chunk``,
    then its features written to a part GeoPackage (``batch_parts.finish_chunk``)."""
    path, method, i = args
    with tempfile.TemporaryDirectory() as parts:
        job = batch.Job(method=_named(method), layer_level="segment", layer_part=part_options(Path(parts) / "out.gpkg"))
        chunk = batch.plan_chunks([str(path)], 2)[i]
        t = time.perf_counter()
        finish_chunk(batch.run_chunk(chunk, job), job, parts)
        return time.perf_counter() - t


def workload_ceiling(path, method) -> float:
    """What two processes get on this very work: 2 x (a chunk of ``path`` read and
    segmented alone in a worker) / (two such chunks at once, wall time), best of three
    alternations. Unlike ``parallel_ceiling``'s loop, this work also shares the
    memory bus and caches of the VM's cores: the ceiling of ``--jobs 2`` on it."""

    alone, both = [], []
    with batch._mp_context().Pool(2) as pool:  # the run's forkserver (``_start_forkserver``)
        pool.map(_chunk_seconds, [(path, method, 0), (path, method, 1)])  # warm workers
        for k in range(3):
            alone.append(pool.apply(_chunk_seconds, ((path, method, 2 + k % 2),)))
            t = time.perf_counter()
            pool.map(_chunk_seconds, [(path, method, 2), (path, method, 3)], chunksize=1)
            both.append(time.perf_counter() - t)
    return 2 * min(alone) / min(both)


def end_to_end(path, method, jobs, out) -> int:
    """What the CLI does: chunks through batch.run (a pool's workers write the
    features of their chunks to part GeoPackages, ``Job.layer_part``, which the
    output appends; in one process the buildings are streamed to the writer)."""
    tally = Tally()
    job = batch.Job(method=_named(method), layer_level="segment", layer_part=part_options(out))
    with cms.open_writer(out) as sink, temp_folder(out) as parts:
        chunks = batch.run([str(path)], job, jobs=jobs, parts_dir=parts if jobs > 1 else None)
        for item in written(chunks, sink, job):
            if isinstance(item, Tally):
                tally.update(item)
            elif not isinstance(item, batch.Failure):
                sink.write([item])
                tally.add(item)
    return tally.buildings


def command(path, method, jobs, out) -> None:
    """The ``citymesh-seg segment`` command itself, in a new process: wall time includes
    the interpreter's start and the imports, in the parent and in the pool's workers.
    Compiled modules are kept (in a folder beside ``out``, ``PYTHONPYCACHEPREFIX``) even
    where ``PYTHONDONTWRITEBYTECODE`` is set, as an installed package has them: else
    every run, and the forkserver of every two-job run, compiles the package again."""
    cli = Path(sys.executable).with_name("citymesh-seg")
    run = [str(cli)] if cli.exists() else [sys.executable, "-m", "citymesh_seg.cli"]
    args = ["segment", str(path), "-o", str(out), "--jobs", str(jobs)]
    args += [] if _named(method) is None else ["--method", method]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = str(Path(out).parent / "pycache")
    subprocess.run(run + args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)


def _start_forkserver(methods, out) -> None:
    """Start this process's forkserver with the modules the workers of ``methods``
    import (``batch.worker_modules``): a forkserver started by a plain pool (the
    ceilings) would keep no preload, and each worker would import on its first chunk."""
    from multiprocessing import forkserver

    mods = []
    for m in methods:
        job = batch.Job(method=_named(m), layer_level="segment", layer_part=part_options(out))
        mods += [x for x in batch.worker_modules(job) if x not in mods]
    ctx = batch._mp_context()
    ctx.set_forkserver_preload(mods)
    forkserver.ensure_running()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=20.0, help="size of the synthetic file")
    ap.add_argument(
        "--methods", default="planar,kmeans++,default", help="default: no --method (kmeans++, preset=building)"
    )
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--synthetic", choices=sorted(CITIES), default="mix", help="what the synthetic file is made of")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        # the forkserver that every pool of this process uses, started once as the command
        # starts it (``batch.start_workers``), with what the workers of every method import
        _start_forkserver(a.methods.split(","), Path(tmp) / "o.gpkg")
        synth = Path(tmp) / "synthetic.gml"
        label = benchmark_city(a.synthetic, synth, a.mb)
        files = [(NRW, "NRW tile"), (BERLIN, "Berlin sample"), (synth, label)]
        for method in a.methods.split(","):  # warm-up: the package imports its libraries lazily
            end_to_end(BERLIN, method, 1, Path(tmp) / "warm-up.gpkg")
        print(f"this machine's two-process ceiling now: {parallel_ceiling():.2f} (2.00 = two free cores)")
        for method in a.methods.split(","):
            print(
                f"... on this work ({method}: chunks of the synthetic file, alone and two at once): "
                f"{workload_ceiling(synth, method):.2f}"
            )
        width = max(len(label) for _, label in files)
        print(
            f"{'file':<{width}} {'MB':>6} {'bldgs':>6} {'method':<9} {'jobs':>4} {'s':>7} {'bldg/s':>7} "
            f"{'lxml s':>7} {'ratio':>6} {'speed-up':>8} {'CLI s':>7} {'ratio':>6} {'speed-up':>8}"
        )
        for path, label in files:
            t_xml, _ = best(lambda p=path: etree.parse(str(p)), a.repeat)
            mb = os.path.getsize(path) / 1e6
            rows = []  # printed when the file is done: every ratio with the best parse of its runs
            for method in a.methods.split(","):
                t1 = c1 = None
                for jobs in (1, 2):
                    out = Path(tmp) / f"o{jobs}.gpkg"
                    # the parse again before each run: it drifts with the machine too (the best is kept)
                    t_xml = min(t_xml, best(lambda p=path: etree.parse(str(p)), a.repeat)[0])
                    t, n = best(lambda p=path, m=method, j=jobs, o=out: end_to_end(p, m, j, o), a.repeat)
                    c, _ = best(lambda p=path, m=method, j=jobs, o=out: command(p, m, j, o), a.repeat)
                    t1, c1 = (t, c) if jobs == 1 else (t1, c1)
                    rows.append((method, jobs, t, n, c, t1 / t if jobs == 2 else None, c1 / c if jobs == 2 else None))
            t_xml = min(t_xml, best(lambda p=path: etree.parse(str(p)), a.repeat)[0])
            for method, jobs, t, n, c, up, cup in rows:
                up = f"{up:8.2f}" if up else f"{'':>8}"
                cup = f"{cup:8.2f}" if cup else f"{'':>8}"
                print(
                    f"{label:<{width}} {mb:6.1f} {n:6d} {method:<9} {jobs:4d} {t:7.2f} {n / t:7.1f} "
                    f"{t_xml:7.3f} {t / t_xml:6.1f} {up} {c:7.2f} {c / t_xml:6.1f} {cup}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
