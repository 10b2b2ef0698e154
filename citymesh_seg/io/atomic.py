"""Output files that are never half-written, never stale, never another run's.

Every writer of the package writes through :func:`atomic_output`::

    with atomic_output(path, inputs=[...]) as tmp:
        write(tmp)                     # the writer's own work, on a temporary file

* The output path is checked first (:func:`check_output_path`): its folder must
  exist and be writable, the path must not be a folder or one of the inputs.
* The temporary file is ``.<name>.citymesh-<pid>-<random>.part<suffix>`` in the
  output's folder: unique per process and call, so concurrent runs writing the
  same output never touch each other's files, and the final ``os.replace`` is the
  only step that touches the output path (atomic on one file system).
* An existing output keeps its file mode; ``keep_existing=True`` starts the
  temporary file as a copy of it (a GeoPackage keeps its other layers).
* Any exception, Ctrl-C or SIGTERM (the CLI turns it into ``SystemExit``)
  removes the temporary file and its SQLite side files; temporary files of this
  naming left by runs that were killed (their process is gone) are removed by
  the next write to the same output (so are the folders of :func:`temp_folder`,
  where a pool's workers leave the parts of an output).
"""

from __future__ import annotations

import contextlib
import errno
import glob
import logging
import os
import re
import secrets
import shutil
import stat

from ..errors import InputError

log = logging.getLogger(__name__)

_TAG = "citymesh"
_SIDE_FILES = ("", "-wal", "-shm", "-journal")


def _suffix(path: str) -> str:
    name = os.path.basename(path).lower()
    for s in (".city.json", ".city.jsonl", ".gml.gz"):
        if name.endswith(s):
            return s
    return os.path.splitext(name)[1]


def temp_path(path) -> str:
    """A temporary name for ``path``, unique per process and call, in its folder."""
    path = os.path.abspath(os.fspath(path))
    d, base = os.path.split(path)
    return os.path.join(d, f".{base}.{_TAG}-{os.getpid()}-{secrets.token_hex(4)}.part{_suffix(path)}")


def check_output_path(path, inputs=()) -> str:
    """Raise InputError unless ``path`` can be written as an output; returns it absolute.

    Checked before any work: the folder exists and is writable, ``path`` is not a
    folder, and it is none of ``inputs`` (paths compared after resolving links).
    """
    p = os.path.abspath(os.fspath(path))
    d = os.path.dirname(p)
    if os.path.isdir(p):
        raise InputError(p, "is a folder, not an output file", fix="give a file name, e.g. out.gpkg")
    if not os.path.isdir(d):
        raise InputError(p, f"the output folder {d} does not exist", fix="create it first (mkdir -p)")
    if not os.access(d, os.W_OK | os.X_OK):
        raise InputError(p, f"the output folder {d} is not writable", fix="choose a folder you can write to")
    if os.path.exists(p) and not os.access(p, os.W_OK):
        raise InputError(p, "the output file exists and is read-only", fix="remove it or choose another name")
    real = os.path.realpath(p)
    for src in inputs:
        if src and os.path.realpath(os.fspath(src)) == real:
            raise InputError(p, "refusing to overwrite the input file", fix="choose another output path")
    return p


def _remove(tmp: str) -> None:
    for side in _SIDE_FILES:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp + side)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError as exc:
        return exc.errno == errno.EPERM
    return True


def remove_stale(path) -> int:
    """Remove temporary files of this naming for ``path`` whose process is gone; their count."""
    path = os.path.abspath(os.fspath(path))
    d, base = os.path.split(path)
    pat = re.compile(re.escape(f".{base}.{_TAG}-") + r"(\d+)-[0-9a-f]+\.part")
    n = 0
    for f in glob.glob(os.path.join(glob.escape(d), f".{glob.escape(base)}.{_TAG}-*.part*")):
        m = pat.match(os.path.basename(f))
        if m and int(m.group(1)) != os.getpid() and not _pid_alive(int(m.group(1))):
            with contextlib.suppress(FileNotFoundError):
                if os.path.isdir(f):  # a folder of a pool's part files (``temp_folder``)
                    shutil.rmtree(f)
                else:
                    os.remove(f)
                n += 1
    if n:
        log.info("%s: removed %d temporary file(s) of runs that were interrupted", path, n)
    return n


@contextlib.contextmanager
def temp_folder(path):
    """Yield a new temporary folder beside the output ``path`` (named like its temporary
    files, so a killed run's folder is removed by the next write, see
    :func:`remove_stale`); removed with what it holds on exit."""
    d = temp_path(path) + ".d"
    os.makedirs(d)
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


@contextlib.contextmanager
def atomic_output(path, inputs=(), keep_existing: bool = False):
    """Yield a temporary path; on success it replaces ``path``, on any failure it is removed.

    Parameters
    ----------
    path : the output file
    inputs : paths of the inputs (the output may not be one of them)
    keep_existing : start from a copy of an existing ``path`` (GeoPackage layers)
    """
    p = check_output_path(path, inputs)
    remove_stale(p)
    tmp = temp_path(p)
    try:
        if keep_existing and os.path.isfile(p):
            shutil.copyfile(p, tmp)
        yield tmp
        if os.path.exists(p):
            with contextlib.suppress(OSError):
                os.chmod(tmp, stat.S_IMODE(os.stat(p).st_mode))
        os.replace(tmp, p)
    except BaseException:
        _remove(tmp)
        raise
    finally:
        for side in _SIDE_FILES[1:]:
            with contextlib.suppress(FileNotFoundError):
                os.remove(tmp + side)


def input_paths(items) -> list[str]:
    """The source files of meshes / clouds / their segmentations (``attributes["source_path"]``,
    which every reader sets to the absolute path of the file it read)."""
    out = []
    for it in items:
        src = getattr(it, "mesh", None) or getattr(it, "points", it)  # a mesh's or a cloud's result
        attrs = getattr(src, "attributes", {}) or {}
        if attrs.get("source_path"):
            out.append(attrs["source_path"])
    return out
