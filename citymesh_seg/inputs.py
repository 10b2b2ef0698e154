"""The input files of a run: folders expanded to their readable files, and the notice
for a folder's file that turns out not to be a city model.

Light on purpose (the format registry's suffixes, no reader, no GIS library):
``citymesh-seg info`` lists its files with it before it reads anything.
"""

from __future__ import annotations

import os
from collections.abc import Iterable

from .errors import NotACityModelError
from .io import readable_suffixes

__all__ = ["expand_paths_found", "skip_notice"]


def expand_paths_found(paths: Iterable) -> list[tuple[str, bool]]:
    """``(absolute path, found_in_folder)`` for the files of ``paths``.

    ``found_in_folder`` is True for files a folder gave (not named by the user):
    such a file that turns out not to be a city model (an ``.xml`` / ``.json``
    of metadata, codelists or schema catalogues in a delivery) is skipped with a
    notice instead of being reported as a failure (:func:`skip_notice`).
    """
    suffixes = readable_suffixes(in_folders=True)
    out = []
    for p in paths:
        p = os.fspath(p)
        if os.path.isdir(p):
            for root, dirs, files in os.walk(p):
                dirs.sort()
                out.extend((os.path.join(root, f), True) for f in sorted(files) if f.lower().endswith(suffixes))
        else:
            out.append((p, False))
    return [(os.path.abspath(p), found) for p, found in out]


def skip_notice(path, exc) -> str | None:
    """The one-line notice for a folder's file that is not a city model, or None
    when ``exc`` is a real failure to report."""
    if isinstance(exc, NotACityModelError):
        return f"skipped {path}: not a city model ({exc.what})"
    return None
