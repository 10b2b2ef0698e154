"""The fuzz tests' worker process: reads files with the package's readers under a
memory limit and says how each read ended.

``python tests/fuzz/run_case.py --serve`` (what ``tests/fuzz/worker.py`` starts):
imports the package (every reader, Open3D, the segmentation methods), then limits
its address space (``resource.RLIMIT_AS``) to what the imports took plus
``--mem-mb`` MiB, prints one JSON line ``{"ready": true, ...}`` and answers every
case it reads on stdin (one JSON object a line: ``path``, ``options``,
``segment``, ``method``, ``k``) with one JSON line::

    {"outcome": "ok" | "error" | "bug", "type": "InputError", "message": ...,
     "traceback": ... (bugs only), "buildings": n, "seconds": t, "warnings": [...]}

``ok``: read (and, with ``segment``, segmented by ``citymesh_seg.api.segment_files``);
``error``: ended with one of the package's errors (``CityMeshError`` subclasses);
``bug``: anything else, including ``MemoryError`` at the limit, ``RecursionError``,
and a mesh whose real coordinates (``vertices + origin``) are not finite. After a
``MemoryError`` the worker answers and exits (the caller starts a new one). The
protocol uses copies of the original stdin / stdout: file descriptor 0 becomes
/dev/null and 1 becomes stderr, so nothing a library prints, and no reader that
opens ``/dev/stdin``, can disturb it.

``python tests/fuzz/run_case.py FILE [--segment] [--option key=json]`` runs one
file the same way (same limit) and prints its outcome: how a finding is replayed.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import json
import logging
import os
import resource
import sys
import time
import traceback
import warnings

#: MiB of address space a case may use beyond what the imports took
DEFAULT_MEM_MB = 1536


def _vm_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmSize in /proc/self/status")


def _prepare(mem_mb: int) -> dict:
    """Import everything a case can need, then cap the address space."""
    logging.basicConfig(level=os.environ.get("CITYMESH_FUZZ_LOGLEVEL", "ERROR"), stream=sys.stderr)
    for name in ("numpy", "open3d", "citymesh_seg.api", "citymesh_seg.pipeline"):
        importlib.import_module(name)
    importlib.import_module("citymesh_seg.io")._load_modules()
    gc.freeze()  # the imports' objects: never scanned again, so a collection per case is cheap
    base = _vm_bytes()
    limit = base + mem_mb * (1 << 20)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    return {"ready": True, "pid": os.getpid(), "vm_mb": base >> 20, "limit_mb": limit >> 20}


def _check_mesh(mesh) -> str | None:
    import numpy as np

    real = np.asarray(mesh.vertices, dtype=float) + np.asarray(mesh.origin, dtype=float)
    if not np.isfinite(mesh.origin).all():
        return f"building {mesh.id!r}: origin {mesh.origin} is not finite"
    if not np.isfinite(real).all():
        return f"building {mesh.id!r}: real coordinates (vertices + origin) are not finite"
    return None


class BadMesh(Exception):
    """A reader produced a mesh that is not usable (not an exception of the reader)."""


def run_case(case: dict) -> dict:
    """Read ``case["path"]`` (and segment it when ``case["segment"]``); say how it ended."""
    from citymesh_seg import io
    from citymesh_seg.errors import CityMeshError

    path, options = case["path"], case.get("options") or {}
    res: dict = {"id": case.get("id")}
    t0 = time.monotonic()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            n = 0
            for mesh in io.read(path, **options):
                bad = _check_mesh(mesh)
                if bad:
                    raise BadMesh(bad)
                n += 1
            res["buildings"] = n
            if case.get("segment"):
                from citymesh_seg.api import segment_files

                results, failures = segment_files(
                    [path], method=case.get("method", "kmeans++"), k=case.get("k"), reader_options=options
                )
                res["segmented"], res["failures"] = len(results), len(failures)
            res["outcome"] = "ok"
        except CityMeshError as exc:
            res.update(outcome="error", type=type(exc).__name__, message=str(exc)[:500])
        except BaseException as exc:  # noqa: B902 - every other exception is the finding
            res.update(
                outcome="bug",
                type=f"{type(exc).__module__}.{type(exc).__qualname__}",
                message=str(exc)[:2000],
                traceback=traceback.format_exc()[-8000:],
            )
    res["seconds"] = round(time.monotonic() - t0, 3)
    res["maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss >> 10
    res["warnings"] = sorted({f"{w.category.__name__}: {str(w.message)[:120]}" for w in caught})[:10]
    return res


def serve(mem_mb: int) -> int:
    proto_in = os.fdopen(os.dup(0), "r", encoding="utf-8")
    proto_out = os.fdopen(os.dup(1), "w", encoding="utf-8", buffering=1)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    os.dup2(2, 1)
    proto_out.write(json.dumps(_prepare(mem_mb)) + "\n")
    for line in proto_in:
        if not line.strip():
            continue
        res = run_case(json.loads(line))
        proto_out.write(json.dumps(res) + "\n")
        if res.get("type") == "builtins.MemoryError":
            return 0
        gc.collect()
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file", nargs="?")
    ap.add_argument("--serve", action="store_true")
    ap.add_argument("--mem-mb", type=int, default=DEFAULT_MEM_MB)
    ap.add_argument("--segment", action="store_true")
    ap.add_argument("--method", default="kmeans++")
    ap.add_argument("--k", type=int)
    ap.add_argument("--option", action="append", default=[], metavar="KEY=JSON")
    a = ap.parse_args(argv)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
        os.environ.setdefault(var, "1")  # before numpy is imported: one thread, a predictable address space
    if a.serve:
        return serve(a.mem_mb)
    if not a.file:
        ap.error("give a FILE or --serve")
    print(json.dumps(_prepare(a.mem_mb)), file=sys.stderr)
    options = {k: json.loads(v) for k, v in (o.split("=", 1) for o in a.option)}
    res = run_case({"path": a.file, "options": options, "segment": a.segment, "method": a.method, "k": a.k})
    if res.get("traceback"):
        print(res.pop("traceback"), file=sys.stderr)
    print(json.dumps(res, indent=1))
    return 0 if res["outcome"] != "bug" else 1


if __name__ == "__main__":
    sys.exit(main())
