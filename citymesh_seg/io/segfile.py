"""The ``.seg`` format of the Princeton mesh segmentation benchmark: one label per
face per line, in the input's face order.

Writing: the faces of every result, building after building (labels offset so
they stay distinct across buildings). For a generic mesh file (OBJ/PLY/OFF/STL)
there is one building whose faces are exactly the file's, degenerate ones
included, so the output has one line per face of the input file.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from ..result import Segmentation
from . import register_writer
from .atomic import atomic_output, check_output_path, input_paths


def read_seg(path) -> np.ndarray:
    """(m,) int64 labels of a .seg file."""
    try:
        return np.loadtxt(path, dtype=np.int64, ndmin=1)
    except ValueError as exc:
        raise InputError(path, f"not a .seg file ({exc})", fix="one integer label per line") from None


@register_writer("seg", ".seg")
def write_seg(results, path):
    """Write labels of Segmentation results, one per line."""
    path = os.fspath(path)
    results = [results] if isinstance(results, Segmentation) else list(results)
    check_output_path(path, input_paths(results))
    chunks, offset = [], 0
    for seg in results:
        chunks.append(seg.labels + offset)
        offset += seg.n_segments
    labels = np.concatenate(chunks) if chunks else np.zeros(0, np.int64)
    with atomic_output(path, input_paths(results)) as tmp:
        np.savetxt(tmp, labels, fmt="%d")
    return path
