"""Checks of single JSON values of a CityJSON file, and their short form in messages.

Shared by ``decode`` (JSON, version, type) and ``coords`` (transform, vertices):
``_is_int`` / ``_is_number`` (a bool is neither), ``_finite`` (a finite float64:
``1e400`` is Infinity as a JSON float and overflows as a 401-digit integer), and
``_brief``, a repr bounded in depth and length (no recursion on deep arrays).
"""

from __future__ import annotations

import math
import reprlib

import numpy as np


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _finite(x) -> bool:
    """A number that is a finite float64: not NaN / Infinity (``1e400`` as a JSON float
    is Infinity) and not an integer beyond float64 (``1e400`` written as 401 digits)."""
    if not _is_number(x):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxlong, _REPR.maxother = 3, 6, 4, 40, 24, 40


def _brief(x, n: int = 60) -> str:
    """A short repr of a JSON value for messages (bounded depth: no recursion on deep arrays)."""
    return _REPR.repr(x)[:n]
