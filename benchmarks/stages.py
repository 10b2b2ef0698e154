"""Where one job's time goes: each stage of a one-process run against a bare XML parse.

    .venv/bin/python benchmarks/stages.py [--mb 20] [--methods planar,kmeans++,default] [--repeat 3] [FILE]

For a CityGML file (default: a synthetic file of about ``--mb`` megabytes made of
the NRW tile's and the Berlin sample's buildings, ``synthetic.py``; ``--synthetic
nrw``: the NRW tile's alone), prints in one run, per method, the
best of ``--repeat`` times of each stage of what ``citymesh-seg segment FILE -o
OUT.gpkg --jobs 1`` does, and each stage's time divided by that of
``lxml.etree.parse`` of the same file (measured in the same run, best kept):

- read: the CityGML reader, meshes built (``io.open_stream``);
- prepare: orientation, face classes and planar regions per group of buildings
  (``batch._prepared_groups``, on meshes read again, untimed, so that no cache
  is carried over);
- segment: segment and classify every building (``pipeline.segment_item``);
- write: the GeoPackage layer at the default level, in batches of 32 buildings
  as a run hands them on (``io.open_writer``), features made and written.

The sum is the run without the chunk planning, the progress and the
interpreter's start; ``throughput.py`` times the whole run and the command. The
issue's target is a whole run within 8 times the parse: the last column tells
what each stage would have to shrink to. ``default`` is no ``--method``
(kmeans++, preset=building); a named method runs its paper preset.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

from lxml import etree

sys.path.insert(0, str(Path(__file__).resolve().parent))

from synthetic import CITIES, benchmark_city  # noqa: E402

from citymesh_seg import io as cio  # noqa: E402
from citymesh_seg.batch import _prepared_groups  # noqa: E402
from citymesh_seg.pipeline import segment_item  # noqa: E402

DATA = Path(os.environ.get("CITYMESH_SHARED", Path(__file__).resolve().parents[2] / "shared")) / "data"
NRW = DATA / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
#: buildings handed to the writer at a time (as ``batch.iter_buildings`` gives a chunk's)
WRITE_BATCH = 32


class _Meshes(list):
    """Meshes read, as the reader stream ``_prepared_groups`` takes (no bytes read)."""

    meta: dict = {}


def best(f, repeat: int):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return min(times), out


def stages(path: Path, method: str | None, repeat: int, tmp: Path) -> dict[str, float]:
    """Best seconds of each stage of a one-process run of ``path`` with ``method``."""
    t_read, _ = best(lambda: list(cio.open_stream(str(path))), repeat)

    def prepare():
        fresh = _Meshes(cio.open_stream(str(path)))  # untimed: read again, no cache carried over
        t0 = time.perf_counter()
        out = [m for m, _ in _prepared_groups(fresh)]
        return time.perf_counter() - t0, out

    runs = [prepare() for _ in range(repeat)]
    t_prep = min(t for t, _ in runs)
    prepared = runs[-1][1]
    t_seg, results = best(lambda: [segment_item(m, method) for m in prepared], repeat)
    n = [0]

    def write():
        n[0] += 1
        out = tmp / f"stages-{n[0]}.gpkg"
        with cio.open_writer(str(out)) as sink:
            for i in range(0, len(results), WRITE_BATCH):
                sink.write(results[i : i + WRITE_BATCH])
        os.remove(out)

    t_write, _ = best(write, repeat)
    return {"read": t_read, "prepare": t_prep, "segment": t_seg, "write": t_write}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", nargs="?", help="a CityGML file (default: the synthetic file of --mb)")
    ap.add_argument("--mb", type=float, default=20.0, help="size of the synthetic file")
    ap.add_argument("--methods", default="planar,kmeans++,default")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--synthetic", choices=sorted(CITIES), default="mix", help="what the synthetic file is made of")
    a = ap.parse_args()
    logging.disable(logging.WARNING)  # the NRW tile's height-system notice, once per read
    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if a.file:
            path = Path(a.file)
        else:
            path = tmp / "synthetic.gml"
            print(benchmark_city(a.synthetic, path, a.mb))
        with cio.open_writer(str(tmp / "warm-up.gpkg")) as sink:  # warm-up: the lazy imports, GDAL
            sink.write([segment_item(m, None) for m, _ in _prepared_groups(_Meshes(cio.open_stream(str(NRW))))])
        t_xml, _ = best(lambda: etree.parse(str(path)), a.repeat)
        print(f"{path.name}: {os.path.getsize(path) / 1e6:.1f} MB, lxml.etree.parse {t_xml:.3f} s (best of {a.repeat})")
        print(f"{'method':<9} " + " ".join(f"{s:>16}" for s in ("read", "prepare", "segment", "write", "sum")))
        rows = []  # printed at the end: every ratio with the best parse of the run
        for method in a.methods.split(","):
            named = None if method == "default" else method
            t = stages(path, named, a.repeat, tmp)
            t_xml = min(t_xml, best(lambda: etree.parse(str(path)), a.repeat)[0])  # it drifts too
            t["sum"] = sum(t.values())
            rows.append((method, t))
        for method, t in rows:
            cells = " ".join(f"{v:7.2f} s {v / t_xml:5.1f}x" for v in t.values())
            print(f"{method:<9} {cells}", flush=True)
        print(f"(x = the stage's time / lxml.etree.parse's, best {t_xml:.3f} s; target of a whole run: <= 8x)")


if __name__ == "__main__":
    main()
