"""Resumable runs: each finished chunk kept on disk with a checksum of its input.

``citymesh-seg segment ... --resume`` keeps the result of every finished chunk
in ``OUT.parts/`` (``chunk-<index>.pickle``, then ``chunk-<index>.key``, both
written to temporary names and renamed, the key last). Run again with the same
command after an interruption, it loads the chunks whose key still matches
instead of segmenting them again, then writes the output as usual (the output
itself is never half-written: see ``io.atomic``), and removes the folder.

A chunk that a pool's worker wrote as a part GeoPackage (``batch_parts``) keeps
its part in the same folder (``part-<index>.gpkg``), its pickle only the tally.

A chunk's key is the SHA-256 of its input bytes (the file, or its byte range),
of the Job (method, parameters, reader options) and of the package version: a
changed file, option or version recomputes the chunk.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import os
import pickle
import shutil

_BLOCK = 1 << 22


def chunk_key(chunk, job) -> str:
    """Hex SHA-256 of the chunk's input bytes, the Job and the package version."""
    from . import __version__

    h = hashlib.sha256(repr((job, __version__, chunk.byte_range)).encode())
    start, stop = chunk.byte_range or (0, None)
    with open(chunk.path, "rb") as f:
        f.seek(start)
        left = None if stop is None else stop - start
        while left is None or left > 0:
            block = f.read(_BLOCK if left is None else min(_BLOCK, left))
            if not block:
                break
            h.update(block)
            if left is not None:
                left -= len(block)
    return h.hexdigest()


class Parts:
    """The finished chunks of one output (``folder``: ``OUT.parts``)."""

    def __init__(self, folder, job):
        self.folder, self.job = os.fspath(folder), job
        os.makedirs(self.folder, exist_ok=True)
        self._keys: dict = {}

    def _paths(self, chunk):
        base = os.path.join(self.folder, f"chunk-{chunk.index:06d}")
        return base + ".pickle", base + ".key"

    def key(self, chunk) -> str:
        if chunk.index not in self._keys:
            self._keys[chunk.index] = chunk_key(chunk, self.job)
        return self._keys[chunk.index]

    def load(self, chunk):
        """The ChunkResult kept for ``chunk``, or None (absent, or its input changed)."""
        data, key = self._paths(chunk)
        try:
            with open(key, encoding="ascii") as f:
                if f.read().strip() != self.key(chunk):
                    return None
            with open(data, "rb") as f:
                res = pickle.load(f)
        except (OSError, EOFError, pickle.UnpicklingError, ValueError):
            return None
        if res.chunk.path != chunk.path or res.chunk.byte_range != chunk.byte_range:
            return None
        part = getattr(res, "part", None)  # the chunk's features, written by a worker (batch_parts)
        return res if part is None or os.path.isfile(part.path) else None

    def save(self, res) -> None:
        data, key = self._paths(res.chunk)
        for path, write in (
            (data, lambda f: pickle.dump(res, f, protocol=pickle.HIGHEST_PROTOCOL)),
            (key, lambda f: f.write(self.key(res.chunk).encode("ascii"))),
        ):
            tmp = f"{path}.{os.getpid()}.tmp"
            with open(tmp, "wb") as f:
                write(f)
            os.replace(tmp, path)

    def clear(self) -> None:
        """Remove the folder (after the output was written)."""
        shutil.rmtree(self.folder, ignore_errors=True)

    def stale_temporaries(self) -> list[str]:
        return glob.glob(os.path.join(self.folder, "*.tmp"))

    def remove_temporaries(self) -> None:
        for p in self.stale_temporaries():
            with contextlib.suppress(OSError):
                os.remove(p)
