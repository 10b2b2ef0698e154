"""CityJSON text to checked values: JSON, version and type, transform, vertices, CRS.

What the drivers (``read``) do with a document, a CityJSONSeq header or a feature
before its objects are read; every function raises the package's errors
(InputError and its subclasses, naming the file, the JSON path or line, and the fix).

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
* Vertices are decoded once per file or feature (``transform``: real = integer *
  scale + translate, vectorized) to (n, 3) float64 real coordinates.
* Limits (module constants, each a reader option): ``MAX_COORDINATE`` (1e12,
  ``max_coordinate=``): real coordinates beyond +-1e12 are refused, naming
  ``transform.scale`` / ``transform.translate`` when the transform makes them so
  (scale 1e308), the vertex otherwise, ``transformationMatrix`` for a
  GeometryInstance; a zero or subnormal scale (below 2.2e-308, e.g. 1e-320) is
  refused as an underflow. No numpy warning leaks. ``MAX_ATTRIBUTE_DEPTH`` (100,
  ``max_attribute_depth=``): a CityObject whose ``attributes`` / ``address`` nest
  deeper is skipped with an error (JSON writers recurse: such values cannot be
  written back).

CRS: ``metadata.referenceSystem`` (any spelling ``georef.parse_srs`` knows; the
CityJSON 0.x ``metadata.crs.epsg`` too) or ``crs=`` given by the caller, which
wins. CityJSON coordinates are always x, y, z (easting/longitude first).
Geographic CRSs are converted to a metric CRS at read time (the local UTM zone,
chosen once per file, or ``target_crs``); ``source_crs`` keeps the file's CRS.
"""

from __future__ import annotations

import json
import logging
import math
import re
import reprlib
import sys
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ... import georef
from ...errors import CRSError, GeometryError, InputError, NotACityModelError
from ...polygons import SourcePolygon

log = logging.getLogger(__package__)  # one logger for the format: citymesh_seg.io.cityjson

#: CityJSON versions the reader knows; a file of another is read as 2.0, with a warning.
VERSIONS = ("1.0", "1.1", "2.0")
#: Limit (reader option ``max_coordinate``): real coordinates (after the ``transform``)
#: beyond +-1e12 (a billion kilometres) are refused naming the transform or the vertex. No
#: CRS has such coordinates; geometry computed from them (areas, normals) overflows float64.
MAX_COORDINATE = 1e12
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


class _Transform(NamedTuple):
    """A decoded ``transform``: real = integer * scale + translate."""

    scale: np.ndarray  # (3,) float64, non-zero, normal (not subnormal)
    translate: np.ndarray  # (3,) float64
    where: str  # "transform" or "line 1: transform", for messages


_TINY = float(np.finfo(np.float64).tiny)  # smallest normal float64, 2.2e-308


def _decode_transform(tr, path, where="transform", max_coordinate: float = MAX_COORDINATE):
    """The ``_Transform`` of a ``transform`` member, or None.

    Refused (InputError naming ``transform.scale`` / ``transform.translate``): not 3
    finite numbers (a JSON ``1e400`` is Infinity, a 401-digit integer overflows), a zero
    or subnormal scale (below 2.2e-308: the coordinates would lose their precision or
    vanish), a translation beyond ``max_coordinate``.
    """
    if tr is None:
        return None
    if not isinstance(tr, dict):
        raise InputError(
            path,
            '"transform" is not an object',
            where=where,
            fix='"transform": {"scale": [sx, sy, sz], "translate": [tx, ty, tz]}',
        )
    out = []
    for key in ("scale", "translate"):
        v = tr.get(key)
        if not (isinstance(v, list) and len(v) == 3 and all(_finite(x) for x in v)):
            raise InputError(
                path,
                f"{key} is {_brief(v)}, not 3 finite numbers",
                where=f"{where}.{key}",
                fix="fix the transform of the file",
            )
        out.append(np.asarray(v, dtype=np.float64))
    scale, translate = out
    if (scale == 0).any():
        raise InputError(
            path, f"scale {scale.tolist()} has a zero", where=f"{where}.scale", fix="the scale factors must be non-zero"
        )
    if (np.abs(scale) < _TINY).any():
        raise InputError(
            path,
            f"scale {scale.tolist()} underflows: below the smallest normal float64 ({_TINY:.4g}), "
            "coordinates would lose their precision",
            where=f"{where}.scale",
            fix="CityJSON scales are like 0.001 (millimetres); fix the transform of the file",
        )
    if (np.abs(translate) > max_coordinate).any():
        raise InputError(
            path,
            f"translate {translate.tolist()} is beyond +-{max_coordinate:g}",
            where=f"{where}.translate",
            fix="fix the transform of the file, or raise the reader option max_coordinate",
        )
    return _Transform(scale, translate, where)


def _decode_vertices(
    raw, transform, path, where="vertices", what="the file", max_coordinate: float = MAX_COORDINATE
) -> np.ndarray:
    """(n, 3) float64 real coordinates of a ``vertices`` array (``transform`` applied).

    Refused: a vertex that is not 3 finite numbers (GeometryError naming it), and real
    coordinates beyond ``max_coordinate`` or overflowing float64 (InputError naming
    ``transform.scale`` / ``transform.translate`` when the transform makes them so, else
    GeometryError naming the vertex). No numpy warning leaks.
    """
    if raw is None:
        prefix = where[: -len("vertices")].rstrip(": ") if where.endswith("vertices") else where
        raise InputError(
            path,
            f'{what} has no "vertices" array',
            where=prefix or None,
            fix='every CityJSON object and CityJSONFeature needs a "vertices" array',
        )
    if not isinstance(raw, list):
        raise InputError(path, '"vertices" is not an array', where=where, fix="fix the exporter")
    if not raw:
        return np.zeros((0, 3))
    try:
        a = np.asarray(raw)
        ok = a.ndim == 2 and a.shape[1] == 3 and a.dtype.kind in "iuf"
    except (ValueError, TypeError, OverflowError, RecursionError):
        ok = False
    if not ok:
        for i, p in enumerate(raw):
            if not (isinstance(p, list) and len(p) == 3 and all(_is_number(c) for c in p)):
                raise GeometryError(
                    path,
                    f"vertex is {_brief(p)}, not 3 numbers",
                    where=f"{where}[{i}]",
                    fix="every vertex is [x, y, z]",
                )
            if not all(_finite(c) for c in p):
                raise GeometryError(
                    path,
                    f"vertex {_brief(p)} is not finite (a number overflows float64)",
                    where=f"{where}[{i}]",
                    fix="NaN / Infinity are not coordinates; fix or remove those vertices in the exporter",
                )
        a = np.asarray(raw, dtype=np.float64)
    v = a.astype(np.float64)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise GeometryError(
            path,
            f"vertex {_brief(raw[i])} is not finite ({int(bad.sum())} of {len(v)} vertices are not)",
            where=f"{where}[{i}]",
            fix="NaN / Infinity are not coordinates; fix or remove those vertices in the exporter",
        )
    if transform is None:
        _check_range(v, path, max_coordinate, where, "vertex", raw)
        return v
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        scaled = v * transform.scale
        _check_range(scaled, path, max_coordinate, f"{transform.where}.scale", "scale times vertex", raw, where)
        real = scaled + transform.translate
    _check_range(real, path, max_coordinate, f"{transform.where}.translate", "translate plus vertex", raw, where)
    return real


def _check_range(
    v: np.ndarray,
    path,
    limit: float,
    where: str,
    what: str,
    raw=None,
    vwhere: str | None = None,
    fix: str = "fix the transform of the file",
):
    """Refuse coordinates ``v`` (n, 3) that are not finite or beyond +-``limit``.

    ``where`` is the member to blame; ``raw`` (n, 3) the input vertices shown, found at
    ``vwhere`` (None: the vertices themselves are to blame, GeometryError).
    """
    with np.errstate(invalid="ignore"):
        bad = ~(np.abs(v) <= limit).all(axis=1)
    if not bad.any():
        return
    i = int(np.flatnonzero(bad)[0])
    r = raw[i] if raw is not None else v[i]
    shown = _brief(r.tolist() if isinstance(r, np.ndarray) else r)
    at = f" ({vwhere}[{i}] = {shown})" if vwhere else ""
    if vwhere is None:
        raise GeometryError(
            path,
            f"{what} {shown} is beyond +-{limit:g} ({int(bad.sum())} of {len(v)} vertices are)",
            where=f"{where}[{i}]",
            fix="no CRS has such coordinates; fix the exporter, or raise the reader option max_coordinate",
        )
    raise InputError(
        path,
        f"{what} gives {_brief(v[i].tolist())}{at}, beyond +-{limit:g} ({int(bad.sum())} of {len(v)} vertices)",
        where=where,
        fix=f"{fix}, or raise the reader option max_coordinate",
    )


def _file_crs(doc: dict, path, override, where_prefix=""):
    """The CRS of a CityJSON header: ``crs=`` wins, then metadata.referenceSystem."""
    md = doc.get("metadata")
    rs = None
    if isinstance(md, dict):
        rs = md.get("referenceSystem")
        if rs is None and isinstance(md.get("crs"), dict) and md["crs"].get("epsg") is not None:
            rs = f"EPSG:{md['crs']['epsg']}"  # CityJSON 0.x
            log.info("%s: CRS from the CityJSON 0.x member metadata.crs.epsg (%s)", path, rs)
    if override is not None:
        crs = georef.as_crs(override, path)
        if rs is not None:
            log.info("%s: crs=%s used instead of the file's referenceSystem %r", path, crs.name, rs)
        return crs
    if rs is None:
        return None
    if not isinstance(rs, str):
        raise CRSError(
            path,
            f"referenceSystem is {_brief(rs)}, not a string",
            where=f"{where_prefix}metadata.referenceSystem",
            fix="pass crs='EPSG:…' to read the file with the right CRS",
        )
    try:
        srs = georef.parse_srs(rs)
    except CRSError as exc:
        raise CRSError(
            path,
            f"referenceSystem {rs!r} is not a CRS pyproj knows ({exc.what})",
            where=f"{where_prefix}metadata.referenceSystem",
            fix="pass crs='EPSG:…' to read the file with the right CRS",
        ) from None
    georef.warn_dropped(path, rs, srs)
    return srs.crs


def _templates(doc: dict, path, where_prefix="", max_coordinate: float = MAX_COORDINATE):
    """(templates list, vertices-templates (t, 3) float64) of a ``geometry-templates`` member."""
    gt = doc.get("geometry-templates")
    if gt is None:
        return None
    w = f"{where_prefix}geometry-templates"
    if not isinstance(gt, dict) or not isinstance(gt.get("templates", []), list):
        raise InputError(
            path,
            '"geometry-templates" is not {"templates": [...], "vertices-templates": [...]}',
            where=w,
            fix="fix the geometry templates of the file",
        )
    tv = _decode_vertices(
        gt.get("vertices-templates", []),
        None,
        path,
        where=f"{w}.vertices-templates",
        what="geometry-templates",
        max_coordinate=max_coordinate,
    )
    return gt.get("templates", []), tv


class _Georef:
    """The file's CRS and the metric CRS the meshes are built in (chosen once)."""

    def __init__(self, path, file_crs, target_crs, meta):
        self.path = path
        self.src = file_crs
        self.dst = georef.as_crs(target_crs, path, "target_crs")
        if self.dst is not None and self.src is None:
            raise CRSError(
                path,
                "target_crs needs the file's CRS, and the file has no metadata.referenceSystem",
                fix="pass crs='EPSG:…' to say which CRS the coordinates are in",
            )
        self.needs = self.src is not None and (self.dst is not None or georef.is_geographic(self.src))
        self.choice = georef.MetricChoice(self.dst)
        self.metric = None if self.needs else self.src
        self.meta = meta
        meta["crs"] = self.src
        meta["metric_crs"] = self.metric

    def convert(self, polygons: list[SourcePolygon]) -> list[SourcePolygon]:
        """Polygons with rings in the metric CRS (one vectorized transform per object)."""
        if not self.needs:
            return polygons
        rings = [r for p in polygons for r in p.rings]
        if not rings:
            return polygons
        sizes = np.array([len(r) for r in rings])
        pts = np.concatenate(rings)
        try:
            out, crs = self.choice.convert(pts, self.src)
        except CRSError as exc:
            raise CRSError(self.path, exc.what, where=exc.where, fix=exc.fix) from None
        self.metric = self.meta["metric_crs"] = crs
        flat = np.split(out, np.cumsum(sizes)[:-1])
        res, k = [], 0
        for p in polygons:
            n = len(p.rings)
            res.append(SourcePolygon(p.id, tuple(flat[k : k + n]), p.truth, p.truth_surface, p.attributes))
            k += n
        return res


#: What reading one CityObject may raise on hostile input besides InputError; turned into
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
