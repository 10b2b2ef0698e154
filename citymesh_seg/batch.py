"""Runs over many files: buildings streamed chunk by chunk, in-process or in a process pool.

A run is cut into **chunks**: a file, or for a large uncompressed CityGML file
a byte range of its members (``io.citygml.members``), about ``chunk_bytes``
each. Every chunk is read, segmented and classified by one call of
:func:`run_chunk`, which returns a :class:`ChunkResult` (the Segmentations and
the recorded :class:`Failure` of its buildings). Nothing needs the whole run in
memory: :func:`run` yields the chunks' results in input order, and a caller
writes them as they come.

``jobs=1`` runs every chunk in this process (with one BLAS thread too, as a
worker has). ``jobs=N`` runs them in a pool of N
worker processes (``multiprocessing``, started with *forkserver* so that a
threaded parent, QGIS or Dask, is never forked). What every chunk does (the
:class:`Job`: method, parameters, reader options) is sent once per worker by
the pool's initializer, never per task, and each worker limits BLAS / OpenMP
threads to one (``threadpoolctl``), so N workers use N cores. At most
``jobs + 1`` chunks are in flight; results come back in input order, so the
output of ``jobs=N`` equals that of ``jobs=1``.

Progress is measured in bytes of input (a chunk's share of the run's bytes);
``progress(fraction, message)`` returning False cancels: the pool's workers are
terminated and :class:`Cancelled` is raised.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from .errors import CityMeshError

# the pool's forkserver (``workers``), named here too: ``batch.start_workers`` is what the CLI calls
from .workers import FOLDER_SUFFIXES, WORKER_MODULES, _mp_context, start_workers, worker_modules  # noqa: F401

if TYPE_CHECKING:
    from .segment import Progress

log = logging.getLogger(__name__)

#: largest chunk: a file larger than twice the chunk size is cut into member ranges.
#: A chunk's Segmentations take about 10-20 times its bytes in the parent while they
#: wait to be written, and ``jobs + 1`` chunks can be waiting: this bounds the parent.
CHUNK_BYTES = 4 << 20
#: smallest chunk when a run is cut finer to keep every worker busy
MIN_CHUNK_BYTES = 1 << 20


@dataclass(frozen=True)
class Chunk:
    """One task: a file, or the members in ``byte_range`` of a file.

    path : absolute path; byte_range : (start, stop) or None (the whole file)
    nbytes : input bytes the chunk covers (progress weight)
    in_folder : the file came from a folder (a non-city-model is skipped, not failed)
    index : position of the chunk in the run (results are yielded in this order)
    """

    path: str
    byte_range: tuple[int, int] | None
    nbytes: int
    in_folder: bool = False
    index: int = 0


@dataclass(frozen=True)
class Failure:
    """A building or a file that could not be processed.

    file : input path; building_id : None when the whole file failed
    stage : "read" | "segment"; message : the package's message (names the fix)
    """

    file: str
    building_id: str | None
    stage: str
    message: str

    def as_pair(self) -> tuple[str, str]:
        """``(what, message)`` as ``api.segment_files`` reports failures."""
        if self.building_id is None:
            return self.file, self.message
        if self.stage == "read":
            return f"{self.file}: {self.building_id}", self.message
        return self.building_id, self.message


@dataclass(frozen=True)
class Job:
    """What every chunk of a run does: read with ``reader_options``, segment with
    ``method`` (``k``, ``random_state``, ``params``), classify ``per`` face or segment."""

    method: str | None = None  # None: segment.DEFAULT_METHOD with DEFAULT_PARAMS (set on creation)
    k: int | None = None
    per: str = "face"
    random_state: int | None = 0
    params: dict = field(default_factory=dict)
    reader_options: dict = field(default_factory=dict)
    #: a GIS layer level ("segment", "polygon", "face"): a pool's workers make the
    #: features of their buildings at it (``vector_columns.prepare_layer``), so that
    #: the parent, which writes, only transforms and appends them; None: not done
    layer_level: str | None = None
    #: ``vector_stream.part_options`` of the output: with a ``parts_dir``, a pool's
    #: workers (Dask tasks) write their chunk's features to a part (``batch_parts``)
    layer_part: dict | None = None
    #: ``citymesh-seg compare``: ``(label, method, params, k from k_by_file)`` runs of
    #: every building read (read once, every variant segmented); each result carries
    #: its label (``derived(("variant",))``). Empty: the one run of method / k / params
    variants: tuple = ()
    #: a K per input file (path as given -> K), for the variants that take it
    k_by_file: dict = field(default_factory=dict)

    def runs(self, path) -> list[tuple]:
        """``(label or None, method, k, params)`` of every run on a building of ``path``."""
        if not self.variants:
            return [(None, self.method, self.k, self.params)]
        return [(lab, m, self.k_by_file.get(path) if per_file else self.k, p) for lab, m, p, per_file in self.variants]

    def __post_init__(self):
        from .segment.registry import resolve_method

        method, params = resolve_method(self.method, self.params)
        object.__setattr__(self, "method", method)  # frozen: set once, on creation
        object.__setattr__(self, "params", params)

    def check(self) -> None:
        """ValueError for an unknown method / parameter / reader option, before reading."""
        from .io import check_reader_options
        from .pipeline import make_segmenter

        for _, method, _, params in self.runs(None):
            make_segmenter(method, k=self.k, random_state=self.random_state, **params)
        check_reader_options(self.reader_options)
        if self.layer_level not in (None, "segment", "polygon", "face", "point"):
            raise ValueError(f"layer_level={self.layer_level!r}: use segment, polygon, face, point or None")


@dataclass
class ChunkResult:
    """What one chunk gave: Segmentations in file order, failures, skip notices
    (folder files that are not city models), the reader's ``meta`` and the time."""

    chunk: Chunk
    results: list = field(default_factory=list)
    failures: list = field(default_factory=list)
    notices: list = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    seconds: float = 0.0
    n_buildings: int = 0  # meshes read (segmented or failed in segmenting)
    part: object = None  # the chunk's features in a part file, no results (``batch_parts``)
    tally: object = None  # batch_parts.Tally of the buildings of ``part``


def plan_chunks(paths, jobs: int = 1, chunk_bytes: int | None = None) -> list[Chunk]:
    """The chunks of a run over ``paths`` (files or folders, see ``api.expand_paths_found``).

    ``chunk_bytes`` (default: the run's bytes / (4 * jobs), between
    ``MIN_CHUNK_BYTES`` and ``CHUNK_BYTES``): a CityGML file larger than twice
    this is cut into member ranges of about this size; every other file is one chunk.
    """
    from .api import expand_paths_found
    from .io.citygml.members import member_ranges

    found = expand_paths_found(paths)
    sizes = [os.path.getsize(p) if os.path.isfile(p) else 0 for p, _ in found]
    if chunk_bytes is None:
        chunk_bytes = min(max(sum(sizes) // (4 * max(jobs, 1)), MIN_CHUNK_BYTES), CHUNK_BYTES)
    chunks: list[Chunk] = []
    for (path, in_folder), size in zip(found, sizes):
        ranges = member_ranges(path, chunk_bytes) if size and _is_citygml(path) else None
        if ranges is None:
            chunks.append(Chunk(path, None, size, in_folder, len(chunks)))
            continue
        for a, b in ranges:
            chunks.append(Chunk(path, (a, b), b - a, in_folder, len(chunks)))
    return chunks


def _is_citygml(path) -> bool:
    from .io import reader_for

    try:
        return reader_for(path).format == "CityGML"
    except CityMeshError:
        return False


def run_chunk(chunk: Chunk, job: Job, progress: Progress | None = None, first: int = 0) -> ChunkResult:
    """Read, segment and classify the buildings of one chunk.

    A file that cannot be read is one Failure (stage "read", no building id); a
    building the reader skipped or that cannot be segmented is a Failure of its
    own and the others go on. ``progress`` (fractions in [0, 1] of this chunk, by
    bytes read where the reader tells them, CityGML) may cancel (Cancelled); its
    messages number the buildings from ``first + 1`` (the buildings of the chunks
    before, when one process runs them all).
    """
    (res,) = iter_chunk(chunk, job, progress, first)
    return res


#: an in-process run hands a chunk's results on in parts of about this many faces
#: or points (``iter_chunk``): a point cloud file is one chunk of millions of points
PART_ELEMENTS = 500_000


def iter_chunk(chunk: Chunk, job: Job, progress: Progress | None = None, first: int = 0, part=None):
    """:func:`run_chunk` as parts: ChunkResults of the same chunk, each holding the
    results of the buildings read since the last, yielded once they hold ``part``
    faces / points (None: one ChunkResult at the end); the last holds the chunk's
    read failures, notices, meta and time, and ``n_buildings`` counts each part's."""
    from .api import PART_FAILURE_KEYS, skip_notice
    from .io import open_stream
    from .pipeline import segment_item
    from .segment.base import Cancelled, report

    t0 = time.perf_counter()
    out, held = ChunkResult(chunk), 0
    opts = dict(job.reader_options)
    if chunk.byte_range is not None:
        opts["byte_range"] = chunk.byte_range
    name = os.path.basename(chunk.path)
    runs = job.runs(chunk.path)
    try:
        stream = open_stream(chunk.path, **opts)
        for i, (mesh, done) in enumerate(_prepared_groups(stream)):
            out.n_buildings += 1
            frac = min(done / max(chunk.nbytes, 1), 1.0)
            report(progress, frac, f"building {first + i + 1}: {mesh.id} ({name})")
            for label, method, k, params in runs:
                try:
                    t_b = time.perf_counter()
                    res = segment_item(
                        mesh,
                        method,
                        k=k,
                        per=job.per,
                        random_state=job.random_state,
                        progress=_sub(progress, frac, mesh.id),
                        **params,
                    )
                    if hasattr(res, "derive"):  # the building's segment + classify time, for compare
                        res.derive(("seconds",), time.perf_counter() - t_b)
                        res.derive(("variant",), label)
                    out.results.append(res)
                except Cancelled:
                    raise
                except (CityMeshError, ValueError) as exc:
                    why = f"{label}: {exc}" if label else str(exc)
                    out.failures.append(Failure(chunk.path, mesh.id, "segment", why))
            held += getattr(mesh, "n_faces", 0) or getattr(mesh, "n_points", 0)
            if part is not None and held >= part:
                yield out
                out, held = ChunkResult(chunk), 0
        out.meta = {k: v for k, v in stream.meta.items() if k in ("format", "version", "crs")}
        out.failures.extend(
            Failure(chunk.path, str(what), "read", str(why))
            for key in PART_FAILURE_KEYS
            for what, why in stream.meta.get(key) or ()
        )
    except Cancelled:
        raise
    except CityMeshError as exc:
        notice = skip_notice(chunk.path, exc) if chunk.in_folder else None
        if notice:
            out.notices.append(notice)
        else:
            out.failures.append(Failure(chunk.path, None, "read", str(exc)))
        out.results = []  # a file that fails as a whole gives no building (of this part)
    out.seconds = time.perf_counter() - t0
    yield out


#: buildings prepared together (``_prepared_groups``): up to this many, or this many faces
GROUP_MESHES, GROUP_FACES = 32, 50_000


def _prepared_groups(stream):
    """``(mesh, bytes read when it was read)`` for the meshes of a reader stream, in
    order, with ``face_flip``, the adjacency, the face classes and the planar regions
    cached by one ``orient_meshes``, ``cache_face_classes`` and ``cache_planar_regions``
    call per group of buildings
    (most buildings have a few hundred faces, where a call per building is nearly
    all overhead). The bytes (``meta["bytes_read"]``, 0 when the reader does not
    tell) are the building's own, not the read-ahead's."""
    from .classify import cache_face_classes
    from .mesh import BuildingMesh
    from .orient import orient_meshes
    from .segment.planar import cache_planar_regions

    def prepared(group):
        meshes = [m for m, _ in group if isinstance(m, BuildingMesh)]  # a cloud has its own caches
        orient_meshes(meshes)
        cache_face_classes(meshes)
        cache_planar_regions(meshes)  # the default method, planar and the layers' roof types use them
        return group

    group, faces = [], 0
    for mesh in stream:
        group.append((mesh, stream.meta.get("bytes_read", 0)))
        faces += getattr(mesh, "n_faces", 0)
        if len(group) >= GROUP_MESHES or faces >= GROUP_FACES:
            yield from prepared(group)
            group, faces = [], 0
    yield from prepared(group)


def _sub(progress, at: float, building_id):
    """A segmenter's progress: its messages under the building's id, at the chunk's
    fraction ``at`` (a building is a small step of a chunk)."""
    if progress is None:
        return None

    def sub(fraction, message):
        return progress(at, f"{building_id}: {message}")

    return sub


# -- the pool ---------------------------------------------------------------------------

_WORKER_JOB: Job | None = None
_WORKER_PARTS: str | None = None


def _init_worker(job: Job, log_level: int, parts_dir=None) -> None:
    """Pool initializer: the run's Job and parts folder once per worker, one BLAS
    thread, the log level."""
    global _WORKER_JOB, _WORKER_PARTS
    _WORKER_JOB, _WORKER_PARTS = job, parts_dir
    logging.basicConfig(level=log_level, format="%(levelname)s %(name)s: %(message)s")
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


def _worker_chunk(chunk: Chunk) -> ChunkResult:
    from .batch_parts import finish_chunk

    return finish_chunk(run_chunk(chunk, _WORKER_JOB), _WORKER_JOB, _WORKER_PARTS)


def default_jobs() -> int:
    """Cores this process may use (``os.sched_getaffinity``), at least 1."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # pragma: no cover - not Linux
        return max(os.cpu_count() or 1, 1)


def run(
    paths,
    job: Job,
    *,
    jobs: int | None = 1,
    progress: Progress | None = None,
    chunk_bytes: int | None = None,
    scheduler: str | None = None,
    parts_dir=None,
    resume=None,
) -> Iterator[ChunkResult]:
    """Yield the ChunkResult of every chunk of ``paths``, in input order (in this
    process without ``resume``, a chunk of more than ``PART_ELEMENTS`` faces or
    points comes as several ChunkResults of that chunk, so that a point cloud
    file of millions of points is not held whole; a file that fails as a whole
    after some of its parts were yielded leaves those).

    jobs : worker processes (None: :func:`default_jobs`); 1 runs in this process
    progress : ``progress(fraction, message) -> bool`` over the run's input bytes
    scheduler : address of a Dask distributed scheduler (``tcp://host:8786``): the
        chunks run as tasks of that cluster instead (see ``batch_dask.run_dask``); ``jobs``
        then only sets the chunk size
    parts_dir : folder where each task leaves its part file: shared by the client
        and the cluster's workers (required with ``scheduler``); with a pool and
        ``job.layer_part``, the workers' part GeoPackages (``batch_parts``)
    resume : a ``resume.Parts``: chunks it holds (same input bytes, same Job) are
        loaded instead of run, and every chunk run is saved there as it finishes

    Raises ValueError for a bad Job (before anything is read) and Cancelled
    when ``progress`` returns False (the workers are terminated first).
    """
    job.check()
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    chunks = plan_chunks(paths, jobs, chunk_bytes)
    if resume is None:
        yield from _dispatch(chunks, job, jobs, progress, scheduler, parts_dir, PART_ELEMENTS)
        return
    resume.remove_temporaries()
    kept = {c.index: r for c in chunks if (r := resume.load(c)) is not None}
    if kept:
        log.info("resuming: %d of %d chunks already done", len(kept), len(chunks))
    # a chunk is saved whole for --resume: no parts
    todo = _dispatch([c for c in chunks if c.index not in kept], job, jobs, progress, scheduler, parts_dir, None)
    for c in chunks:
        if c.index in kept:
            yield kept.pop(c.index)
            continue
        res = next(todo)
        resume.save(res)
        yield res


def _dispatch(chunks, job, jobs, progress, scheduler, parts_dir, part) -> Iterator[ChunkResult]:
    """Run ``chunks`` in this process (a chunk's results in parts of ``part`` faces /
    points, see ``iter_chunk``), a pool or on Dask; results in order."""
    from .segment.base import report

    total = float(sum(c.nbytes for c in chunks)) or 1.0
    done = 0
    if scheduler is not None:
        if parts_dir is None:
            raise ValueError("a Dask run needs parts_dir: a folder the scheduler's workers can write")
        from .batch_dask import run_dask

        yield from run_dask(chunks, job, scheduler, parts_dir, progress, total)
        return
    if jobs == 1 or len(chunks) <= 1:
        n = 0
        for c in chunks:
            lo, span = done / total, c.nbytes / total

            def sub(fraction, message, _lo=lo, _span=span):
                return progress is None or progress(min(_lo + _span * float(fraction), 1.0), message)

            report(progress, lo, f"reading {os.path.basename(c.path)}")
            with _one_blas_thread():  # as in a worker: results do not depend on --jobs
                cb = sub if progress is not None else None
                parts = iter_chunk(c, job, cb, first=n, part=part) if part else [run_chunk(c, job, cb, first=n)]
                for res in parts:
                    n += res.n_buildings
                    yield res
            done += c.nbytes
        return
    ctx = _mp_context(job)
    pool = ctx.Pool(
        min(jobs, len(chunks)),
        initializer=_init_worker,
        initargs=(job, logging.getLogger("citymesh_seg").getEffectiveLevel(), parts_dir),
    )
    try:
        report(progress, 0.0, f"{len(chunks)} chunks on {min(jobs, len(chunks))} workers")
        for res in _ordered(pool, chunks, jobs + 1):
            done += res.chunk.nbytes
            report(progress, done / total, f"{os.path.basename(res.chunk.path)}: {res.n_buildings} buildings")
            yield res
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()


def _one_blas_thread():
    """BLAS / OpenMP limited to one thread for a chunk run in this process, as in the
    pool's workers and the Dask tasks: the same libraries with the same thread count
    give the same floating-point results, whatever ``--jobs`` is."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1)


def _ordered(pool, chunks, ahead: int) -> Iterator[ChunkResult]:
    """Results of ``chunks`` in order, with at most ``ahead`` of them submitted and
    not yet yielded (bounded memory however slow the consumer)."""
    pending = []
    it = iter(chunks)
    for c in it:
        pending.append(pool.apply_async(_worker_chunk, (c,)))
        if len(pending) >= ahead:
            break
    while pending:
        res = pending.pop(0).get()
        nxt = next(it, None)
        if nxt is not None:
            pending.append(pool.apply_async(_worker_chunk, (nxt,)))
        yield res


def iter_buildings(results: Iterator[ChunkResult]):
    """Flatten chunk results: yield each Segmentation or Failure in input order
    (a chunk's failures after its buildings), and log skip notices. The
    ChunkResults' ``results`` lists are emptied as they are handed on."""
    for res in results:
        for n in res.notices:
            log.warning("%s", n)
        # each result leaves the ChunkResult as it is handed on: a part of a chunk is
        # not held twice while the next is made (the results list is emptied)
        items, res.results = res.results, []
        items.reverse()
        while items:
            yield items.pop()
        yield from res.failures
