"""The chunks of a run as tasks of an existing Dask distributed cluster (``--scheduler``).

Each task runs :func:`batch.run_chunk` with one BLAS thread, leaves its
ChunkResult in a part file of a folder the client and the workers share, and
returns a small summary; the client reads the parts in input order. With a
layer output (``Job.layer_part``), the task writes its chunk's features to a
part GeoPackage in that folder too (``batch_parts.finish_chunk``), its
ChunkResult keeps only their tally, and the client appends the part to the
output in SQLite (``batch_parts.written``).
"""

from __future__ import annotations

import os
from collections.abc import Iterator

from .batch import Chunk, ChunkResult, Job, _one_blas_thread, run_chunk
from .segment import report


def _part_path(parts_dir, chunk: Chunk) -> str:
    return os.path.join(os.fspath(parts_dir), f"part-{chunk.index:06d}.pickle")


def run_chunk_to_part(chunk: Chunk, job: Job, parts_dir) -> dict:
    """A cluster task: run one chunk with one BLAS thread, leave its ChunkResult in a part
    file of ``parts_dir`` (written to a temporary name, then renamed) and return only
    a small summary: ``{"index", "part", "buildings", "failures", "seconds"}``."""
    import pickle

    from .batch_parts import finish_chunk

    with _one_blas_thread():
        res = finish_chunk(run_chunk(chunk, job), job, parts_dir)
    path = _part_path(parts_dir, chunk)
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "wb") as f:
        pickle.dump(res, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)
    return {
        "index": chunk.index,
        "part": path,
        "buildings": res.tally.buildings if res.tally is not None else len(res.results),
        "failures": len(res.failures),
        "seconds": res.seconds,
    }


def run_dask(chunks, job: Job, scheduler: str, parts_dir, progress, total) -> Iterator[ChunkResult]:
    """The chunks as tasks of an existing Dask cluster (``dask.distributed.Client``).

    The Job goes to every worker once (``scatter(broadcast=True)``); each task
    writes its part file and returns a summary; the client reads the parts in
    input order (so the output equals a local run's), yields them and removes
    them. Cancel (progress returns False) cancels the tasks not yet done.
    """
    import pickle

    from .errors import require

    distributed = require("distributed", "dask", "a Dask run (--scheduler)")
    os.makedirs(parts_dir, exist_ok=True)
    client = distributed.Client(scheduler, set_as_default=False)
    futures = []
    try:
        job_f = client.scatter(job, broadcast=True)
        futures = [
            client.submit(
                run_chunk_to_part,
                c,
                job_f,
                os.fspath(parts_dir),
                pure=False,
                key=f"citymesh-chunk-{c.index}-{os.getpid()}-{id(chunks)}",
            )
            for c in chunks
        ]
        report(progress, 0.0, f"{len(chunks)} chunks on the Dask cluster at {scheduler}")
        done = 0
        for c, fut in zip(chunks, futures):
            summary = fut.result()
            with open(summary["part"], "rb") as f:
                res = pickle.load(f)
            os.remove(summary["part"])
            done += c.nbytes
            report(progress, done / total, f"{os.path.basename(c.path)}: {summary['buildings']} buildings")
            yield res
    except BaseException:
        client.cancel(futures)
        raise
    finally:
        client.close()
        with _suppress_oserror():
            os.rmdir(parts_dir)


def _suppress_oserror():
    import contextlib

    return contextlib.suppress(OSError)
