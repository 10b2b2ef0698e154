"""The pool's forkserver: what its workers import once, and starting it early.

The pool of ``batch.run`` forks its workers from a forkserver that imports
:func:`worker_modules` once (``_mp_context``; inside QGIS with a Python
interpreter as its executable). The CLI starts it first of all
(:func:`start_workers`), before its own imports, when a pool is likely: on two
cores the workers' imports then overlap the parent's. Light on purpose: nothing
here imports numpy, a reader or a GIS library (``tests/test_imports.py``).
"""

from __future__ import annotations

import multiprocessing
import os
from typing import TYPE_CHECKING

from .suffixes import FOLDER_SUFFIXES  # imports nothing: the early start imports no reader

if TYPE_CHECKING:
    from .batch import Job

#: what every worker imports, whatever its chunk: imported once by the forkserver, which
#: then forks warm workers (each used to pay about 0.7 s of imports on its first chunk)
WORKER_MODULES = (
    "citymesh_seg.batch",
    "citymesh_seg.batch_parts",
    "citymesh_seg.api",
    "citymesh_seg.pipeline",
    "citymesh_seg.io.citygml",
    "citymesh_seg.segment.planar",
    "citymesh_seg.classify",
    "citymesh_seg.orient",
    "citymesh_seg.roof_type",
    "citymesh_seg.cloud",
    "citymesh_seg.io.preload",  # the format modules, the GIS part writer (vector_stream) too
    "citymesh_seg.io.vector_columns",
    "citymesh_seg.io.vector_geometry",
    "citymesh_seg.io.gpkg_append",
    "sqlite3",
    "geopandas",
    "pyogrio",
    "scipy.sparse.csgraph",  # not scipy.spatial (0.15 s): the methods that need it preload it
    "shapely",
    "pyproj",
    "threadpoolctl",
)


def worker_modules(job: Job) -> list[str]:
    """:data:`WORKER_MODULES`, every format module and the GIS part writer
    (``io.preload``: whatever the output, so that the list needs no Job field but
    the methods) and the modules of ``job``'s methods that are the package's (the
    forkserver stops at an import that raises anything but ImportError, so a user's
    module is left to the worker); nothing is imported here but the method registry."""
    from .segment.registry import SEGMENTERS

    out = list(WORKER_MODULES)
    for _, method, _, _ in job.runs(None):
        entry = SEGMENTERS.loaded(method)
        module = entry.partition(":")[0] if isinstance(entry, str) else getattr(entry, "__module__", "")
        out += [module] if module.startswith("citymesh_seg.") and module not in out else []
    return out


def start_workers(paths, job: Job, jobs: int | None) -> bool:
    """Start the forkserver now if a run over ``paths`` with ``jobs`` will likely use a
    pool (several files, named or in the folders named (those a reader takes: a
    folder's sidecar files start no pool), or one of more bytes than two of the
    smallest chunks), so that it imports :func:`worker_modules` while this
    process goes on: the CLI calls it first, before its own imports (numpy, pyproj,
    the writers), and on two cores the workers' imports then overlap the parent's. The pool forks its
    workers from it. Returns whether it was started; does nothing if the forkserver
    already runs (its preloaded modules stay as they were). Cheap: it lists the files
    and their sizes, reading nothing and importing nothing heavy."""
    from multiprocessing import forkserver

    from .batch import MIN_CHUNK_BYTES, default_jobs

    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 2:
        return False
    files = []  # every file named, and a folder's files that a reader takes
    for p in map(os.fspath, paths):
        if os.path.isdir(p):
            files += [
                os.path.join(root, f)
                for root, _, names in os.walk(p)
                for f in names
                if f.lower().endswith(FOLDER_SUFFIXES)
            ]
        elif os.path.isfile(p):
            files.append(p)
    if len(files) < 2 and sum(map(os.path.getsize, files)) <= 2 * MIN_CHUNK_BYTES:
        return False
    _mp_context(job)
    forkserver.ensure_running()
    return True


def _mp_context(job: Job | None = None):
    """The forkserver context, with a Python interpreter as its executable (inside QGIS
    ``sys.executable`` is the QGIS program, which cannot run the forkserver) and
    :func:`worker_modules` preloaded when it starts."""
    import sys

    ctx = multiprocessing.get_context("forkserver")
    if job is not None:
        ctx.set_forkserver_preload(worker_modules(job))
    name = os.path.basename(sys.executable or "")
    if not name.startswith("python"):
        ver = f"{sys.version_info.major}.{sys.version_info.minor}"
        for cand in (
            os.path.join(sys.exec_prefix, "bin", f"python{ver}"),
            os.path.join(sys.exec_prefix, "bin", "python3"),
            f"/usr/bin/python{ver}",
        ):
            if os.access(cand, os.X_OK):
                ctx.set_executable(cand)
                break
    return ctx
