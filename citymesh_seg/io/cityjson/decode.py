"""CityJSON text to checked values: JSON, version and type; errors of broken objects.

What the drivers (``read``) do with a document, a CityJSONSeq header or a feature
before its objects are read; every function raises the package's errors
(InputError and its subclasses, naming the file, the JSON path or line, and the fix).
The coordinates (transform, vertices, templates, CRS) are checked in ``coords``,
single values in ``values``; their names stay importable from here.

* JSON: ``_parse_json`` explains a parse error (line and column, an empty file, XML,
  a truncated file or line, a pretty-printed CityJSON named ``.jsonl``). Nesting
  deeper than Python's recursion limit (about 1000 levels) is "JSON nested too
  deeply"; an integer longer than ``sys.get_int_max_str_digits()`` (4300) is refused.
  Numbers that overflow float64 (``1e400`` is Infinity, a 401-digit integer) are
  refused where a number is needed (vertices, transform, transformationMatrix,
  indices). ``_as_input_error`` turns OverflowError, RecursionError, TypeError ... on
  malformed content into InputError.
* ``version`` ("1.0", "1.1", "2.0"; another is read as 2.0 with a warning) and
  ``type`` (a JSON document that is no CityJSON at all is NotACityModelError).
* Limit (module constant, a reader option): ``MAX_ATTRIBUTE_DEPTH`` (100,
  ``max_attribute_depth=``): a CityObject whose ``attributes`` / ``address`` nest
  deeper is skipped with an error (JSON writers recurse: such values cannot be
  written back). ``MAX_COORDINATE`` is ``coords``'.
"""

from __future__ import annotations

import json
import logging
import math
import re
import sys
from collections.abc import Callable

import numpy as np

from ...errors import InputError, NotACityModelError
from .coords import (  # noqa: F401
    _TINY,
    MAX_COORDINATE,
    _check_range,
    _decode_transform,
    _decode_vertices,
    _file_crs,
    _Georef,
    _templates,
    _Transform,
)
from .values import _REPR, _brief, _finite, _is_int, _is_number  # noqa: F401

log = logging.getLogger(__package__)  # one logger for the format: citymesh_seg.io.cityjson

#: CityJSON versions the reader knows; a file of another is read as 2.0, with a warning.
VERSIONS = ("1.0", "1.1", "2.0")
#: Limit (reader option ``max_attribute_depth``): a CityObject whose ``attributes`` /
#: ``address`` nest arrays and objects deeper than this is skipped with an error (such
#: values cannot be written back: JSON encoders recurse). Real attributes nest 1-3 levels.
MAX_ATTRIBUTE_DEPTH = 100
#: Errors of broken CityObjects / CityJSONSeq lines logged as warnings per file; the
#: others are counted in one closing warning (all are in ``meta``).
WARN_FIRST = 5
#: A LoD as CityJSON writes it: "2", "2.2".
_LOD_RE = re.compile(r"^\d(\.\d)?$")


def _fmt_path(path) -> str:
    return "".join(f"[{i}]" for i in path)


def _norm_lod(value) -> str | None:
    """A geometry's ``lod`` as a string: ``2`` -> "2", ``2.2`` / "2.2" -> "2.2"."""
    if value is None or isinstance(value, bool):
        return None
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return str(int(v)) if v.is_integer() else format(v, "g")
    s = str(value).strip()
    return s or None


def _lod_key(lod: str | None) -> float:
    if lod is None:
        return -math.inf
    try:
        return float(lod)
    except ValueError:
        return -math.inf


def _lod_matcher(lod) -> Callable[[str | None], bool] | None:
    """``None`` (highest), a family (``2`` / "2": "2", "2.0", "2.1", ...) or exact ("2.2", 2.2)."""
    if lod is None:
        return None
    if isinstance(lod, bool):
        raise ValueError(f"lod={lod!r} is not a LoD; use e.g. 2 or '2.2'")
    if isinstance(lod, (int, np.integer)) or (isinstance(lod, str) and "." not in lod.strip()):
        fam = str(int(lod)) if not isinstance(lod, str) else lod.strip()
        if not fam.isdigit():
            raise ValueError(f"lod={lod!r} is not a LoD; use e.g. 2 or '2.2'")
        return lambda s: s is not None and (s == fam or s.startswith(fam + "."))
    exact = _norm_lod(lod)
    return lambda s: s is not None and (s == exact or _lod_key(s) == _lod_key(exact))


def _depth_exceeds(x, limit: int) -> bool:
    """Whether arrays / objects in ``x`` nest deeper than ``limit`` levels (iterative)."""
    stack = [(x, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, (list, dict)):
            if d > limit:
                return True
            stack.extend((c, d + 1) for c in (v.values() if isinstance(v, dict) else v))
    return False


def _loads(text: str, path, where: str | None = None):
    """``json.loads``; a nesting deeper than Python's recursion limit and an integer of more
    digits than ``sys.get_int_max_str_digits()`` become InputError (JSONDecodeError passes)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        raise
    except RecursionError:
        raise InputError(
            path,
            f"JSON nested too deeply (more than about {sys.getrecursionlimit()} levels of arrays / objects)",
            where=where,
            fix="CityJSON nests about 10 levels; the file is not CityJSON or is corrupt",
        ) from None
    except ValueError:  # "Exceeds the limit (4300 digits) for integer string conversion"
        raise InputError(
            path,
            f"an integer has more than {sys.get_int_max_str_digits()} digits",
            where=where,
            fix="no CityJSON number is that long; the file is corrupt",
        ) from None


def _parse_json(text: str, path, where: str | None = None, complete: bool = True):
    """``json.loads`` with errors that name the line and column and say what to do.

    ``complete`` is False for the last line of a CityJSONSeq file that has no
    final newline (a truncated download ends like that).
    """
    try:
        return _loads(text, path, where)
    except json.JSONDecodeError as e:
        stripped = len(text.rstrip())
        at_end = e.pos >= stripped or (e.msg.startswith("Unterminated string") and '"' not in text[e.pos + 1 :])
        pos = f"line {e.lineno} column {e.colno}" if where is None else f"column {e.colno}"
        if not text.strip():
            raise InputError(
                path,
                "the file is empty" if where is None else "empty JSON text",
                where=where,
                fix="a CityJSON file is one JSON object",
            ) from None
        if text.lstrip().startswith("<"):
            raise InputError(
                path,
                "this is XML, not JSON",
                where=where,
                fix="a CityGML file needs the suffix .gml to be read as CityGML",
            ) from None
        if at_end and (where is None or not complete):
            raise InputError(
                path,
                f"the JSON ends early at {pos} ({e.msg})",
                where=where,
                fix="the file is truncated; download or export it again",
            ) from None
        if at_end:
            raise InputError(
                path,
                f"the JSON text ends early at {pos} ({e.msg})",
                where=where,
                fix="each line of a CityJSONSeq file must be one complete JSON object; "
                "a pretty-printed CityJSON file needs the suffix .json",
            ) from None
        raise InputError(
            path,
            f"not valid JSON: {e.msg} at {pos}",
            where=where,
            fix="check that this is a CityJSON file and that it was not edited by hand",
        ) from None


def _version(doc: dict, path, where=None) -> str | None:
    v = doc.get("version")
    if v is None:
        log.warning('%s: no "version"; read as CityJSON 2.0', path)
        return None
    s = (v if isinstance(v, str) else _brief(v)).strip()
    m = re.match(r"^(\d+)\.(\d+)", s)
    norm = f"{m.group(1)}.{m.group(2)}" if m else s
    if norm not in VERSIONS:
        log.warning("%s: CityJSON version %r is not one of %s; read as 2.0", path, s, ", ".join(VERSIONS))
    return norm


def _check_type(doc, path, where=None, expected="CityJSON"):
    if not isinstance(doc, dict):
        raise NotACityModelError(
            path,
            f"the JSON is a {type(doc).__name__}, not a CityJSON object",
            where=where,
            fix='a CityJSON file is one object with "type": "CityJSON"',
        )
    t = doc.get("type")
    if t == expected:
        return
    if expected == "CityJSONFeature" and t == "CityJSON":
        raise InputError(
            path,
            "a second CityJSON header",
            where=where,
            fix="only the first line of a CityJSONSeq file is the CityJSON header; "
            "the others are CityJSONFeature objects",
        )
    if expected == "CityJSON" and t == "CityJSONFeature":
        raise InputError(
            path,
            "this is a CityJSONFeature, not a CityJSON object",
            where=where,
            fix="a CityJSONSeq file (.jsonl) starts with its CityJSON header line; read the whole .jsonl file",
        )
    # a JSON document that is no CityJSON at all (metadata, a codelist, GeoJSON):
    # the package's "not a city model" error, which folder runs skip with a notice
    err = NotACityModelError if where is None and "CityObjects" not in doc else InputError
    if t is None:
        raise err(
            path,
            f'not a CityJSON file: no "type": "{expected}"',
            where=where,
            fix="this JSON is something else (GeoJSON, 3D Tiles, ...); convert it to CityJSON",
        )
    raise err(
        path,
        f'not a CityJSON file: "type" is {_brief(t)}, not "{expected}"',
        where=where,
        fix="convert the file to CityJSON",
    )


#: InputError for that object ("malformed CityObject"), never out of the reader.
_MALFORMED = (TypeError, AttributeError, KeyError, IndexError, ValueError, OverflowError, RecursionError)


def _as_input_error(path, exc: BaseException, what: str, where: str | None) -> InputError:
    if isinstance(exc, InputError):
        return exc
    log.debug("%s: %s", path, what, exc_info=exc)
    if isinstance(exc, RecursionError):
        return InputError(
            path,
            "JSON nested too deeply",
            where=where,
            fix="CityJSON nests about 10 levels; the file is not CityJSON or is corrupt",
        )
    return InputError(
        path,
        f"malformed {what} ({type(exc).__name__}: {_brief(str(exc), 120)})",
        where=where,
        fix="check it against the CityJSON specification; the exporter wrote something else",
    )


def _kept(exc: InputError) -> InputError:
    """``exc`` without traceback and context, so that keeping it keeps no parsed JSON alive."""
    exc.__context__ = None
    return exc.with_traceback(None)


def _message(exc: InputError) -> str:
    """The error's message without the leading file name (``meta`` lists are per file)."""
    s = str(exc)
    pre = f"{exc.path}: " if exc.path else ""
    return s[len(pre) :] if pre and s.startswith(pre) else s
