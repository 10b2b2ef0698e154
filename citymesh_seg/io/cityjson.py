"""CityJSON 1.0 / 1.1 / 2.0 and CityJSONSeq reader, CityJSON 2.0 writer.

Reading
-------
A ``.json`` / ``.city.json`` file is one JSON object: it is parsed whole, its
vertices are decoded once (``transform``: real = integer * scale + translate,
vectorized) and then every CityObject of type Building or BuildingPart with
surface geometry becomes one ``BuildingMesh`` (id = the CityObject key). A
BuildingInstallation joins the mesh of its parent. A ``.jsonl`` / ``.city.jsonl``
file is CityJSONSeq: the first line is the CityJSON header (transform,
metadata, geometry-templates), every other line a CityJSONFeature with its own
vertices; it is read line by line, so memory follows one feature.

Geometry: MultiSurface / CompositeSurface ``[surface][ring][vertex]``, Solid
``[shell][surface][ring][vertex]``, MultiSolid / CompositeSolid
``[solid][shell][surface][ring][vertex]``, and GeometryInstance (a template of
``geometry-templates``; template vertices are real coordinates relative to the
reference point, not compressed by ``transform``; real = M[:3, :3] @ v + M[:3, 3]
+ reference point with M the row-major 4x4 ``transformationMatrix``). Rings: the
first is the exterior, the others holes. MultiPoint / MultiLineString carry no
surfaces and are ignored.

Semantics: ``semantics.surfaces[i].type`` gives ``truth`` and ``semantics.values``
(the nesting of ``boundaries`` without the ring level; null = none) says which
surface each polygon belongs to; ``truth_surface`` is the surface's ``id``
member when it has one, else ``"<object id>/surface<i>"``. Polygon ids are
``"<object id>/<geometry index>/<flat surface index>"``.

LoD: per object the highest LoD that has surfaces, ``lod="2.2"`` exactly that
one, ``lod=2`` the highest 2.x present. Objects without the LoD asked for are left
out and listed in ``meta["skipped_objects"]``. By default (no ``lod``) a
Building whose own geometry is coarser than its BuildingParts' (3D BAG: an LoD 0
footprint over parts of LoD 2.2) is left out the same way: its parts are the
building (they carry its type and attributes as ``parent_type`` /
``parent_attributes``, so writers still write it).

One geometry per object and LoD: an object may carry several geometries at the
chosen LoD, and public models give the same surfaces twice (a MultiSurface *and* a
Solid at LoD 2); reading both would double every polygon and area. The rule (the
same in the CityGML reader): rank the object's geometries at that LoD -- the one
with semantics first, else a Solid (CompositeSolid / MultiSolid too), else the
first in the file (ties: file order) -- and take the best-ranked. A further
geometry is left out when its surfaces duplicate those already taken: the same
rings up to start vertex, orientation and ``DUPLICATE_TOL`` (1 mm, vertices snapped
in the metric CRS); one that duplicates only some of them keeps its other
surfaces; one with other surfaces (complementary, e.g. a canopy beside the shell)
is kept whole. What was left out is recorded in ``attributes["skipped_geometries"]``
as (description, reason) pairs and counted in ``meta["skipped_geometries"]``, with
one warning per file. The installations joined to a building follow the same rule.

Mesh attributes (the keys every reader fills and the writers use):
``format``, ``version``, ``source_path``; ``type`` (Building / BuildingPart);
``lod`` (the string of the file: "2", "2.2"); ``lods`` (all LoDs of the object);
``geometry_types`` (types of the geometries taken, in file order, plus "Solid"
when a Solid was left out as a duplicate: the input was a closed shell);
``attributes`` (the object's ``attributes`` member as is); ``parent`` (first of
``parents``), ``parent_type`` and ``parent_attributes`` (of the parent object, so
that a writer can write a parent without geometry); ``children``; ``address``
(the object's ``address`` member, when it has one); ``installations``;
``skipped_geometries``; for CityJSONSeq ``feature`` and ``line``. When more than
one geometry is taken, each polygon's ``attributes["geometry"]`` names the type of
the geometry it came from.

CRS: ``metadata.referenceSystem`` (any spelling ``georef.parse_srs`` knows; the
CityJSON 0.x ``metadata.crs.epsg`` too) or ``crs=`` given by the caller, which
wins. CityJSON coordinates are always x, y, z (easting/longitude first).
Geographic CRSs are converted to a metric CRS at read time (the local UTM zone,
chosen once per file, or ``target_crs``); ``source_crs`` keeps the file's CRS.

Broken parts and hostile input
------------------------------
Only the package's errors come out of the reader (InputError and its subclasses,
naming the file, the JSON path or line, and the fix); OverflowError,
RecursionError, TypeError ... on malformed content become InputError.

* One bad part does not lose the rest. A CityObject that cannot be read (a vertex
  index out of range, bad semantics, a broken template, a member of the wrong type)
  is skipped with a warning and listed in ``meta["skipped_objects"]`` and
  ``meta["failed_buildings"]`` as (id, message); a broken BuildingInstallation
  leaves its building without it. A CityJSONSeq line that cannot be read (not JSON,
  truncated, a bad vertex) is skipped with a warning naming the file and the line,
  and listed in ``meta["failed_features"]`` as (line number, message). The first
  ``WARN_FIRST`` (5) errors of a file are warnings, then one summary. A broken
  header (line 1 of a CityJSONSeq), ``transform``, ``vertices`` array or JSON
  text fails the whole file, and so does a file where nothing could be read
  because of such errors (the first error is raised, with the count of the others).
* JSON: nesting deeper than Python's recursion limit (about 1000 levels) is "JSON
  nested too deeply"; an integer longer than ``sys.get_int_max_str_digits()`` (4300)
  is refused. Numbers that overflow float64 (``1e400`` is Infinity, a 401-digit
  integer) are refused where a number is needed (vertices, transform,
  transformationMatrix, indices).
* Limits (module constants, each a reader option): ``MAX_COORDINATE`` (1e12,
  ``max_coordinate=``): real coordinates beyond +-1e12 are refused, naming
  ``transform.scale`` / ``transform.translate`` when the transform makes them so
  (scale 1e308), the vertex otherwise, ``transformationMatrix`` for a
  GeometryInstance; a zero or subnormal scale (below 2.2e-308, e.g. 1e-320) is
  refused as an underflow. No numpy warning leaks. ``MAX_ATTRIBUTE_DEPTH`` (100,
  ``max_attribute_depth=``): a CityObject whose ``attributes`` / ``address`` nest
  deeper is skipped with an error (JSON writers recurse: such values cannot be
  written back).

Writing
-------
``write_cityjson`` writes CityJSON 2.0 from the mesh attributes above, whichever
reader made the mesh (CityGML, CityJSON, or none):

* objects: one per mesh, of its ``type`` (a BuildingPart with a parent stays a
  BuildingPart unless ``parts="flatten"``; anything else is a Building), with its
  ``attributes`` (and ``address``), ``parents`` and ``children`` (the input's
  children that were written and name it as parent, and its written parts and
  installations; the order of children carries no meaning in CityJSON). A parent
  that is no mesh (no geometry of its own, or none at the LoD read: the 3D BAG,
  Zurich and Den Haag Buildings) is written once, without geometry, from
  ``parent_type`` and ``parent_attributes``; a parent type that CityJSON 2.0 does not
  allow for a BuildingPart is written as Building with a warning. Polygons of a joined
  BuildingInstallation become that installation again (a MultiSurface, parent = the
  building);
* geometry: at the LoD the mesh was read with (``attributes["lod"]`` as is, "2.2"
  stays "2.2"; "2" for a mesh without one; ``lod=`` wins), a ``Solid`` with semantics
  (``boundaries [shell][surface][ring]``, ``semantics.values [shell][surface]``) when
  ``geometry_types`` contains "Solid" (polygons of a complementary geometry of another
  type beside it are written as a second, MultiSurface geometry), else a MultiSurface;
  ``geometry=`` forces one type for all. Holes are kept; ``semantics`` has one surface
  per thematic surface; integer vertices with a ``transform``, deduplicated;
* ``metadata.referenceSystem``: an OGC CRS URL for every CRS with an EPSG code in its
  horizontal part (see ``epsg_url``: registered compounds by their own code, other
  compounds and 3D projected CRSs without code by the horizontal code), and
  ``geographicalExtent``.

Attribute values that are NaN or Infinity (a JSON ``1e400`` is read as Infinity)
cannot be JSON: they are written as null, with one warning per file.

The file is written to a temporary file beside the target and moved into place, so
an error leaves nothing half-written; an input file of the meshes is never
overwritten.
"""
from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import reprlib
import sys
from typing import Callable, Iterator, NamedTuple

import numpy as np
import pyproj

from .. import georef
from ..errors import CRSError, GeometryError, InputError, NotACityModelError
from ..mesh import SURFACE_CLASSES, BuildingMesh
from ..polygons import SourcePolygon
from .atomic import atomic_output, input_paths
from .results import as_meshes
from . import register_reader, register_writer

log = logging.getLogger(__name__)

#: CityObject types that become one BuildingMesh each (default of ``types=``).
BUILDING_TYPES = ("Building", "BuildingPart")
#: CityObject types whose geometry joins the mesh of their parent.
JOIN_PARENT_TYPES = ("BuildingInstallation",)
#: Levels of arrays above a surface in ``boundaries``, per geometry type.
SURFACE_NESTING = {"MultiSurface": 1, "CompositeSurface": 1, "Solid": 2, "MultiSolid": 3, "CompositeSolid": 3}
VERSIONS = ("1.0", "1.1", "2.0")
#: Geometry types that bound a volume: ranked after a geometry with semantics, before the others.
SOLID_TYPES = ("Solid", "CompositeSolid", "MultiSolid")
#: Metres: vertices closer than this are the same when two geometries' surfaces are compared.
DUPLICATE_TOL = 1e-3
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
_LOD_RE = re.compile(r"^\d(\.\d)?$")


# ======================================================================= helpers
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
        raise InputError(path, f"JSON nested too deeply (more than about {sys.getrecursionlimit()} levels of "
                         f"arrays / objects)", where=where,
                         fix="CityJSON nests about 10 levels; the file is not CityJSON or is corrupt") from None
    except ValueError:  # "Exceeds the limit (4300 digits) for integer string conversion"
        raise InputError(path, f"an integer has more than {sys.get_int_max_str_digits()} digits", where=where,
                         fix="no CityJSON number is that long; the file is corrupt") from None


def _parse_json(text: str, path, where: str | None = None, complete: bool = True):
    """``json.loads`` with errors that name the line and column and say what to do.

    ``complete`` is False for the last line of a CityJSONSeq file that has no
    final newline (a truncated download ends like that).
    """
    try:
        return _loads(text, path, where)
    except json.JSONDecodeError as e:
        stripped = len(text.rstrip())
        at_end = e.pos >= stripped or (e.msg.startswith("Unterminated string") and '"' not in text[e.pos + 1:])
        pos = f"line {e.lineno} column {e.colno}" if where is None else f"column {e.colno}"
        if not text.strip():
            raise InputError(path, "the file is empty" if where is None else "empty JSON text", where=where,
                             fix="a CityJSON file is one JSON object") from None
        if text.lstrip().startswith("<"):
            raise InputError(path, "this is XML, not JSON", where=where,
                             fix="a CityGML file needs the suffix .gml to be read as CityGML") from None
        if at_end and (where is None or not complete):
            raise InputError(path, f"the JSON ends early at {pos} ({e.msg})", where=where,
                             fix="the file is truncated; download or export it again") from None
        if at_end:
            raise InputError(path, f"the JSON text ends early at {pos} ({e.msg})", where=where,
                             fix="each line of a CityJSONSeq file must be one complete JSON object; "
                                 "a pretty-printed CityJSON file needs the suffix .json") from None
        raise InputError(path, f"not valid JSON: {e.msg} at {pos}", where=where,
                         fix="check that this is a CityJSON file and that it was not edited by hand") from None


def _version(doc: dict, path, where=None) -> str | None:
    v = doc.get("version")
    if v is None:
        log.warning("%s: no \"version\"; read as CityJSON 2.0", path)
        return None
    s = (v if isinstance(v, str) else _brief(v)).strip()
    m = re.match(r"^(\d+)\.(\d+)", s)
    norm = f"{m.group(1)}.{m.group(2)}" if m else s
    if norm not in VERSIONS:
        log.warning("%s: CityJSON version %r is not one of %s; read as 2.0", path, s, ", ".join(VERSIONS))
    return norm


def _check_type(doc, path, where=None, expected="CityJSON"):
    if not isinstance(doc, dict):
        raise NotACityModelError(path, f"the JSON is a {type(doc).__name__}, not a CityJSON object", where=where,
                         fix='a CityJSON file is one object with "type": "CityJSON"')
    t = doc.get("type")
    if t == expected:
        return
    if expected == "CityJSONFeature" and t == "CityJSON":
        raise InputError(path, "a second CityJSON header", where=where,
                         fix="only the first line of a CityJSONSeq file is the CityJSON header; "
                             "the others are CityJSONFeature objects")
    if expected == "CityJSON" and t == "CityJSONFeature":
        raise InputError(path, "this is a CityJSONFeature, not a CityJSON object", where=where,
                         fix="a CityJSONSeq file (.jsonl) starts with its CityJSON header line; "
                             "read the whole .jsonl file")
    # a JSON document that is no CityJSON at all (metadata, a codelist, GeoJSON):
    # the package's "not a city model" error, which folder runs skip with a notice
    err = NotACityModelError if where is None and "CityObjects" not in doc else InputError
    if t is None:
        raise err(path, f'not a CityJSON file: no "type": "{expected}"', where=where,
                  fix="this JSON is something else (GeoJSON, 3D Tiles, ...); convert it to CityJSON")
    raise err(path, f'not a CityJSON file: "type" is {_brief(t)}, not "{expected}"', where=where,
              fix="convert the file to CityJSON")


class _Transform(NamedTuple):
    """A decoded ``transform``: real = integer * scale + translate."""

    scale: np.ndarray      # (3,) float64, non-zero, normal (not subnormal)
    translate: np.ndarray  # (3,) float64
    where: str             # "transform" or "line 1: transform", for messages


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
        raise InputError(path, '"transform" is not an object', where=where,
                         fix='"transform": {"scale": [sx, sy, sz], "translate": [tx, ty, tz]}')
    out = []
    for key in ("scale", "translate"):
        v = tr.get(key)
        if not (isinstance(v, list) and len(v) == 3 and all(_finite(x) for x in v)):
            raise InputError(path, f"{key} is {_brief(v)}, not 3 finite numbers", where=f"{where}.{key}",
                             fix="fix the transform of the file")
        out.append(np.asarray(v, dtype=np.float64))
    scale, translate = out
    if (scale == 0).any():
        raise InputError(path, f"scale {scale.tolist()} has a zero", where=f"{where}.scale",
                         fix="the scale factors must be non-zero")
    if (np.abs(scale) < _TINY).any():
        raise InputError(path, f"scale {scale.tolist()} underflows: below the smallest normal float64 ({_TINY:.4g}), "
                         "coordinates would lose their precision", where=f"{where}.scale",
                         fix="CityJSON scales are like 0.001 (millimetres); fix the transform of the file")
    if (np.abs(translate) > max_coordinate).any():
        raise InputError(path, f"translate {translate.tolist()} is beyond +-{max_coordinate:g}",
                         where=f"{where}.translate",
                         fix="fix the transform of the file, or raise the reader option max_coordinate")
    return _Transform(scale, translate, where)


def _decode_vertices(raw, transform, path, where="vertices", what="the file",
                     max_coordinate: float = MAX_COORDINATE) -> np.ndarray:
    """(n, 3) float64 real coordinates of a ``vertices`` array (``transform`` applied).

    Refused: a vertex that is not 3 finite numbers (GeometryError naming it), and real
    coordinates beyond ``max_coordinate`` or overflowing float64 (InputError naming
    ``transform.scale`` / ``transform.translate`` when the transform makes them so, else
    GeometryError naming the vertex). No numpy warning leaks.
    """
    if raw is None:
        prefix = where[:-len("vertices")].rstrip(": ") if where.endswith("vertices") else where
        raise InputError(path, f'{what} has no "vertices" array', where=prefix or None,
                         fix='every CityJSON object and CityJSONFeature needs a "vertices" array')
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
                raise GeometryError(path, f"vertex is {_brief(p)}, not 3 numbers", where=f"{where}[{i}]",
                                    fix="every vertex is [x, y, z]")
            if not all(_finite(c) for c in p):
                raise GeometryError(path, f"vertex {_brief(p)} is not finite (a number overflows float64)",
                                    where=f"{where}[{i}]",
                                    fix="NaN / Infinity are not coordinates; fix or remove those vertices in the "
                                        "exporter")
        a = np.asarray(raw, dtype=np.float64)
    v = a.astype(np.float64)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise GeometryError(path, f"vertex {_brief(raw[i])} is not finite ({int(bad.sum())} of {len(v)} vertices "
                            f"are not)", where=f"{where}[{i}]",
                            fix="NaN / Infinity are not coordinates; fix or remove those vertices in the exporter")
    if transform is None:
        _check_range(v, path, max_coordinate, where, "vertex", raw)
        return v
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        scaled = v * transform.scale
        _check_range(scaled, path, max_coordinate, f"{transform.where}.scale", "scale times vertex", raw, where)
        real = scaled + transform.translate
    _check_range(real, path, max_coordinate, f"{transform.where}.translate", "translate plus vertex", raw, where)
    return real


def _check_range(v: np.ndarray, path, limit: float, where: str, what: str, raw=None, vwhere: str | None = None,
                 fix: str = "fix the transform of the file"):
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
        raise GeometryError(path, f"{what} {shown} is beyond +-{limit:g} ({int(bad.sum())} of {len(v)} vertices are)",
                            where=f"{where}[{i}]",
                            fix="no CRS has such coordinates; fix the exporter, or raise the reader option "
                                "max_coordinate")
    raise InputError(path, f"{what} gives {_brief(v[i].tolist())}{at}, beyond +-{limit:g} "
                     f"({int(bad.sum())} of {len(v)} vertices)", where=where,
                     fix=f"{fix}, or raise the reader option max_coordinate")


def _to_crs(value, path, name="crs"):
    if value is None or isinstance(value, pyproj.CRS):
        return value
    try:
        srs = georef.parse_srs(str(value))
    except CRSError as exc:
        raise CRSError(path, f"{name}={value!r}: {exc.what}", fix=exc.fix) from None
    georef.warn_dropped(path, str(value), srs)
    return srs.crs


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
        crs = _to_crs(override, path)
        if rs is not None:
            log.info("%s: crs=%s used instead of the file's referenceSystem %r", path, crs.name, rs)
        return crs
    if rs is None:
        return None
    if not isinstance(rs, str):
        raise CRSError(path, f"referenceSystem is {_brief(rs)}, not a string",
                       where=f"{where_prefix}metadata.referenceSystem",
                       fix="pass crs='EPSG:…' to read the file with the right CRS")
    try:
        srs = georef.parse_srs(rs)
    except CRSError as exc:
        raise CRSError(path, f"referenceSystem {rs!r} is not a CRS pyproj knows ({exc.what})",
                       where=f"{where_prefix}metadata.referenceSystem",
                       fix="pass crs='EPSG:…' to read the file with the right CRS") from None
    georef.warn_dropped(path, rs, srs)
    return srs.crs


def _templates(doc: dict, path, where_prefix="", max_coordinate: float = MAX_COORDINATE):
    """(templates list, vertices-templates (t, 3) float64) of a ``geometry-templates`` member."""
    gt = doc.get("geometry-templates")
    if gt is None:
        return None
    w = f"{where_prefix}geometry-templates"
    if not isinstance(gt, dict) or not isinstance(gt.get("templates", []), list):
        raise InputError(path, '"geometry-templates" is not {"templates": [...], "vertices-templates": [...]}',
                         where=w, fix="fix the geometry templates of the file")
    tv = _decode_vertices(gt.get("vertices-templates", []), None, path, where=f"{w}.vertices-templates",
                          what="geometry-templates", max_coordinate=max_coordinate)
    return gt.get("templates", []), tv


# ======================================================================= reader
class _Georef:
    """The file's CRS and the metric CRS the meshes are built in (chosen once)."""

    def __init__(self, path, file_crs, target_crs, meta):
        self.path = path
        self.src = file_crs
        self.dst = _to_crs(target_crs, path, "target_crs")
        if self.dst is not None and self.src is None:
            raise CRSError(path, "target_crs needs the file's CRS, and the file has no metadata.referenceSystem",
                           fix="pass crs='EPSG:…' to say which CRS the coordinates are in")
        self.needs = self.src is not None and (self.dst is not None or georef.is_geographic(self.src))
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
            out, crs = georef.to_metric(pts, self.src, self.dst)
        except CRSError as exc:
            raise CRSError(self.path, exc.what, where=exc.where, fix=exc.fix) from None
        if self.dst is None:
            self.dst = crs
        self.metric = self.meta["metric_crs"] = crs
        flat = np.split(out, np.cumsum(sizes)[:-1])
        res, k = [], 0
        for p in polygons:
            n = len(p.rings)
            res.append(SourcePolygon(p.id, tuple(flat[k:k + n]), p.truth, p.truth_surface, p.attributes))
            k += n
        return res


class _Ctx:
    """What is known while reading one CityJSON object or one CityJSONFeature.

    vertices : (n, 3) float64 real coordinates in the file's CRS
    templates, template_vertices : geometry templates and their (t, 3) float64 vertices
    where : prefix of error locations ("" or "line 12: ")
    max_coordinate, max_attribute_depth : the reader's limits
    """

    def __init__(self, path, version, vertices, templates, where, nverts_text, extra_attrs, opts):
        self.path = path
        self.max_coordinate = opts["max_coordinate"]
        self.max_attribute_depth = opts["max_attribute_depth"]
        self.version = version
        self.vertices = vertices
        self.templates = templates
        self.where = where
        self.nverts_text = nverts_text
        self.extra_attrs = extra_attrs
        self.warned_legacy_semantics = False


def _resolve_template(ctx: _Ctx, geom: dict, where: str):
    """(template index, template geometry) of a GeometryInstance."""
    t = geom.get("template")
    n = len(ctx.templates[0]) if ctx.templates else 0
    if not _is_int(t) or not 0 <= t < n:
        have = f"the file has {n} geometry-templates" if n else "the file has no geometry-templates"
        raise InputError(ctx.path, f"template {_brief(t)} does not exist ({have})",
                         where=f"{where}.template",
                         fix="the file's geometry-templates must hold the template the instance names")
    tg = ctx.templates[0][t]
    if not isinstance(tg, dict) or tg.get("type") == "GeometryInstance":
        raise InputError(ctx.path, f"geometry-templates.templates[{t}] is not a geometry", where=f"{where}.template",
                         fix="a template is a MultiSurface, Solid, ... geometry object")
    return t, tg


def _geometry_info(ctx: _Ctx, geom, where: str):
    """(surface type or None, lod string or None, has surfaces) of a geometry object."""
    if not isinstance(geom, dict):
        raise InputError(ctx.path, "a geometry is not an object", where=where, fix="fix the exporter")
    g = geom
    if geom.get("type") == "GeometryInstance":
        _, g = _resolve_template(ctx, geom, where)
    gtype = g.get("type")
    lod = _norm_lod(g.get("lod", geom.get("lod")))
    b = g.get("boundaries")
    return gtype, lod, gtype in SURFACE_NESTING and isinstance(b, list) and len(b) > 0


def _finer_children_lod(ctx: _Ctx, objs: dict, obj: dict, types, lod: str | None) -> str | None:
    """The highest LoD of ``obj``'s children of ``types`` with surfaces, when it is finer
    than ``lod`` (the object's own); else None."""
    best = None
    kids = obj.get("children")
    for cid in kids if isinstance(kids, list) else ():
        child = objs.get(cid) if isinstance(cid, str) else None
        if not isinstance(child, dict) or child.get("type") not in types:
            continue
        geoms = child.get("geometry")
        for g in geoms if isinstance(geoms, list) else ():
            if not isinstance(g, dict):
                continue
            try:
                _, glod, has = _geometry_info(ctx, g, "")
            except InputError:  # reported when the child itself is read
                continue
            if has and glod is not None and (best is None or _lod_key(glod) > _lod_key(best)):
                best = glod
    return best if best is not None and _lod_key(best) > _lod_key(lod) else None


def _select(ctx: _Ctx, oid: str, obj: dict, matcher, prefer: float | None = None):
    """[(geometry index, geometry, lod string)] of an object's geometries at the LoD chosen."""
    geoms = obj.get("geometry") or []
    base = f"{ctx.where}CityObjects[{oid!r}].geometry"
    if not isinstance(geoms, list):
        raise InputError(ctx.path, '"geometry" is not an array', where=base, fix="fix the exporter")
    cand = []
    for gi, g in enumerate(geoms):
        gtype, lod, has = _geometry_info(ctx, g, f"{base}[{gi}]")
        if has:
            cand.append((gi, g, lod))
    if matcher is not None:
        cand = [c for c in cand if matcher(c[2])]
    if not cand:
        return []
    keys = [_lod_key(c[2]) for c in cand]
    best = prefer if prefer is not None and prefer in keys else max(keys)
    return [c for c, k in zip(cand, keys) if k == best]


def _walk(ctx: _Ctx, b, depth: int, where: str, gtype: str, path=()):
    """Yield (path, surface) for the surfaces of a boundaries array ``depth`` levels deep."""
    if depth == 0:
        if not isinstance(b, list):
            raise InputError(ctx.path, f"a surface is {_brief(b, 40)}, not an array of rings",
                             where=f"{where}.boundaries{_fmt_path(path)}",
                             fix=f"a {gtype} nests its boundaries {_nesting_text(gtype)}")
        yield path, b
        return
    if not isinstance(b, list):
        raise InputError(ctx.path, f"is {_brief(b, 40)}, not an array", where=f"{where}.boundaries{_fmt_path(path)}",
                         fix=f"a {gtype} nests its boundaries {_nesting_text(gtype)}")
    for i, x in enumerate(b):
        yield from _walk(ctx, x, depth - 1, where, gtype, path + (i,))


def _nesting_text(gtype: str) -> str:
    d = SURFACE_NESTING.get(gtype, 1)
    return "".join(["[solid]", "[shell]", "[surface]"][3 - d:]) + "[ring][vertex index]"


def _ring_indices(ctx: _Ctx, ring, n: int, where: str, gtype: str, ntext: str) -> np.ndarray:
    """(k,) int64 vertex indices of a ring, checked against ``n`` vertices, closing repeat dropped."""
    a = None
    if isinstance(ring, list):
        try:
            a = np.asarray(ring)
        except (ValueError, TypeError, OverflowError, RecursionError):
            a = None
    if a is None or a.ndim != 1 or (a.size and a.dtype.kind not in "iu"):
        raise InputError(ctx.path, f"a ring is {_brief(ring, 40)}, not an array of vertex indices", where=where,
                         fix=f"a {gtype} nests its boundaries {_nesting_text(gtype)}")
    if a.size == 0:
        return np.zeros(0, dtype=np.int64)
    bad = (a >= n) if a.dtype.kind == "u" else (a < 0) | (a >= n)  # uint64: indices beyond int64
    if bad.any():
        raise GeometryError(ctx.path, f"vertex index {int(a[bad][0])} out of range ({ntext} has {n} vertices)",
                            where=where, fix="the file is corrupt or was cut apart; export it again")
    a = a.astype(np.int64)
    if len(a) > 1 and a[0] == a[-1]:
        a = a[:-1]
    return a


def _semantics(ctx: _Ctx, oid: str, geom: dict, where: str, surf_prefix: str):
    """(types, surface ids, values) of a geometry's semantics, or None."""
    sem = geom.get("semantics")
    if sem is None:
        return None
    if isinstance(sem, list):  # CityJSON 0.x: one name per surface, no surfaces/values
        if not ctx.warned_legacy_semantics:
            log.warning("%s: %s.semantics is a CityJSON 0.x list of names, not {surfaces, values}; "
                        "the polygons are read without truth", ctx.path, where)
            ctx.warned_legacy_semantics = True
        return None
    if not isinstance(sem, dict):
        raise InputError(ctx.path, '"semantics" is not an object', where=f"{where}.semantics",
                         fix='"semantics": {"surfaces": [...], "values": [...]}')
    surfaces = sem.get("surfaces", [])
    if not isinstance(surfaces, list):
        raise InputError(ctx.path, '"surfaces" is not an array', where=f"{where}.semantics.surfaces",
                         fix="fix the exporter")
    types, ids = [], []
    for i, s in enumerate(surfaces):
        if not (isinstance(s, dict) and isinstance(s.get("type"), str)):
            raise InputError(ctx.path, f"semantic surface {_brief(s)} has no type",
                             where=f"{where}.semantics.surfaces[{i}]",
                             fix='every semantic surface is {"type": "RoofSurface", ...}')
        types.append(s["type"])
        sid = s.get("id")
        ids.append(sid if isinstance(sid, str) and sid else f"{surf_prefix}/surface{i}")
    return types, ids, sem.get("values")


def _semantic_value(ctx: _Ctx, sem, path, where: str):
    """Index into ``sem`` types of the surface at ``path``, or None."""
    types, _, v = sem
    for d, p in enumerate(path):
        if v is None:
            return None
        if not isinstance(v, list) or p >= len(v):
            raise InputError(ctx.path, f"has no entry for boundaries{_fmt_path(path)}",
                             where=f"{where}.semantics.values{_fmt_path(path[:d])}",
                             fix="semantics.values has the nesting of boundaries without the ring level")
        v = v[p]
    if v is None:
        return None
    if not _is_int(v) or not 0 <= v < len(types):
        raise InputError(ctx.path, f"value {_brief(v)} is not a surface index (there are {len(types)} surfaces)",
                         where=f"{where}.semantics.values{_fmt_path(path)}",
                         fix="values are indices into semantics.surfaces, or null")
    return v


def _geometry_polygons(ctx: _Ctx, oid: str, gi: int, geom: dict, surf_prefix: str) -> list[SourcePolygon]:
    """Source polygons (rings in real coordinates of the file's CRS) of one geometry object."""
    where = f"{ctx.where}CityObjects[{oid!r}].geometry[{gi}]"
    coords, ntext, g = ctx.vertices, ctx.nverts_text, geom
    if geom.get("type") == "GeometryInstance":
        t, g = _resolve_template(ctx, geom, where)
        ref = geom.get("boundaries")
        if not (isinstance(ref, list) and len(ref) == 1 and _is_int(ref[0])):
            raise InputError(ctx.path, f"boundaries {_brief(ref, 40)} is not [reference point index]",
                             where=f"{where}.boundaries", fix="a GeometryInstance has boundaries [vertex index]")
        if not 0 <= ref[0] < len(ctx.vertices):
            raise GeometryError(ctx.path, f"vertex index {ref[0]} out of range ({ntext} has "
                                f"{len(ctx.vertices)} vertices)", where=f"{where}.boundaries[0]",
                                fix="the file is corrupt or was cut apart; export it again")
        m = geom.get("transformationMatrix", [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1])
        if not (isinstance(m, list) and len(m) == 16 and all(_finite(x) for x in m)):
            raise InputError(ctx.path, "transformationMatrix is not 16 finite numbers",
                             where=f"{where}.transformationMatrix", fix="a 4x4 matrix, row by row")
        M = np.asarray(m, dtype=np.float64).reshape(4, 4)
        with np.errstate(over="ignore", invalid="ignore", under="ignore"):
            coords = ctx.templates[1] @ M[:3, :3].T + M[:3, 3] + ctx.vertices[ref[0]]
        _check_range(coords, ctx.path, ctx.max_coordinate, f"{where}.transformationMatrix",
                     "transformationMatrix times template vertex", ctx.templates[1],
                     "geometry-templates.vertices-templates", fix="fix the transformationMatrix")
        ntext = "geometry-templates"
        where = f"{where} (template {t})"
    gtype = g.get("type")
    depth = SURFACE_NESTING.get(gtype)
    if depth is None:
        return []
    sem = _semantics(ctx, oid, g, where, surf_prefix)
    out = []
    n = len(coords)
    for k, (path, surface) in enumerate(_walk(ctx, g.get("boundaries"), depth, where, gtype)):
        rings = []
        for r, ring in enumerate(surface):
            idx = _ring_indices(ctx, ring, n, f"{where}.boundaries{_fmt_path(path + (r,))}", gtype, ntext)
            rings.append(coords[idx])
        truth = ts = None
        if sem is not None:
            v = _semantic_value(ctx, sem, path, where)
            if v is not None:
                truth, ts = sem[0][v], sem[1][v]
        out.append(SourcePolygon(f"{oid}/{gi}/{k}", tuple(rings), truth, ts))
    return out


class _Geom:
    """One geometry object of a CityObject at the chosen LoD and its source polygons.

    oid, gi : object id and index in its ``geometry`` array
    gtype : the surface geometry type (a GeometryInstance's template type)
    outer_type : the type as written in the object ("GeometryInstance" for an instance)
    polys : list of SourcePolygon, one per surface of the file (degenerate ones included)
    """

    __slots__ = ("oid", "gi", "gtype", "outer_type", "polys")

    def __init__(self, oid, gi, gtype, outer_type, polys):
        self.oid, self.gi, self.gtype, self.outer_type, self.polys = oid, gi, gtype, outer_type, polys

    @property
    def semantic(self) -> bool:
        return any(p.truth for p in self.polys)

    @property
    def name(self) -> str:
        sem = "with semantics" if self.semantic else "without semantics"
        return f"{self.oid}/geometry[{self.gi}] ({self.gtype}, {len(self.polys)} surfaces, {sem})"


def _snap_labels(points: np.ndarray, tol: float) -> np.ndarray:
    """(n,) int64: one label per point, equal for points closer than ``tol`` (chained)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1].astype(np.int64)


def _ring_key(labels: np.ndarray) -> tuple:
    """A ring's vertex labels up to start vertex and orientation (repeats collapsed)."""
    if len(labels) > 1:
        keep = labels != np.roll(labels, 1)
        labels = labels[keep] if keep.any() else labels[:1]
    best = None
    for seq in (labels, labels[::-1]):
        for k in np.flatnonzero(seq == seq.min()):
            cand = tuple(np.roll(seq, -int(k)).tolist())
            best = cand if best is None or cand < best else best
    return best or ()


def _surface_keys(geoms: list, tol: float = DUPLICATE_TOL) -> list[list[tuple]]:
    """Per geometry, per polygon: (exterior key, sorted hole keys) after snapping the
    vertices of all the geometries together at ``tol`` (metres)."""
    rings = [r for g in geoms for p in g.polys for r in p.rings]
    if not rings:
        return [[] for _ in geoms]
    labels = _snap_labels(np.concatenate(rings), tol)
    bounds = np.cumsum([0] + [len(r) for r in rings])
    out, k = [], 0
    for g in geoms:
        keys = []
        for p in g.polys:
            rk = [_ring_key(labels[bounds[k + i]:bounds[k + i + 1]]) for i in range(len(p.rings))]
            k += len(p.rings)
            keys.append((rk[0] if rk else (), tuple(sorted(rk[1:]))))
        out.append(keys)
    return out


def _one_geometry(geoms: list) -> tuple[list, list, list]:
    """Apply the one-geometry rule to the geometries of one object at one LoD.

    Returns (kept geometries in file order, skipped [(description, reason)], types
    of the volumetric geometries left out as duplicates).
    """
    if len(geoms) < 2:
        return geoms, [], []
    keys = _surface_keys(geoms)
    order = sorted(range(len(geoms)),
                   key=lambda i: (not geoms[i].semantic, geoms[i].gtype not in SOLID_TYPES, i))
    taken: dict = {}
    kept: dict = {}
    skipped, extra = [], []
    for rank, i in enumerate(order):
        g, ks = geoms[i], keys[i]
        dup = np.array([k in taken for k in ks], dtype=bool)
        if rank and dup.any():
            by = ", ".join(geoms[j].name for j in sorted({taken[k] for k, d in zip(ks, dup) if d}))
            if dup.all():
                skipped.append((g.name, f"its surfaces are those of {by}, taken first "
                                        f"(rule: semantics, then Solid, then file order)"))
                if g.gtype in SOLID_TYPES and g.gtype not in extra:
                    extra.append(g.gtype)
                continue
            skipped.append((f"{int(dup.sum())} of the {len(ks)} surfaces of {g.name}",
                            f"duplicates of surfaces of {by}, taken first; its other surfaces are kept"))
            g = _Geom(g.oid, g.gi, g.gtype, g.outer_type, [p for p, d in zip(g.polys, dup) if not d])
        for k in ks:
            taken.setdefault(k, i)
        kept[i] = g
    return [kept[i] for i in sorted(kept)], skipped, extra


def _surface_type(ctx: _Ctx, geom: dict, where: str) -> str | None:
    """The geometry type of a geometry object, a GeometryInstance's template type."""
    if geom.get("type") == "GeometryInstance":
        return _resolve_template(ctx, geom, where)[1].get("type")
    return geom.get("type")


def _object_geoms(ctx: _Ctx, oid: str, sel: list, attributes=None) -> list:
    """_Geom objects (polygons in the file's CRS) of the geometries ``sel`` of one object."""
    multi = len(sel) > 1
    out = []
    for gi, g, _ in sel:
        polys = _geometry_polygons(ctx, oid, gi, g, f"{oid}/{gi}" if multi else oid)
        if attributes:
            polys = [SourcePolygon(p.id, p.rings, p.truth, p.truth_surface, dict(attributes)) for p in polys]
        gt = _surface_type(ctx, g, f"{ctx.where}CityObjects[{oid!r}].geometry[{gi}]")
        out.append(_Geom(oid, gi, gt, g.get("type"), polys))
    return out


def _str_list(x) -> list:
    """The strings of a JSON array (``parents``, ``children``); anything else is ignored."""
    return [v for v in x if isinstance(v, str)] if isinstance(x, list) else []


#: What reading one CityObject may raise on hostile input besides InputError; turned into
#: InputError for that object ("malformed CityObject"), never out of the reader.
_MALFORMED = (TypeError, AttributeError, KeyError, IndexError, ValueError, OverflowError, RecursionError)


def _as_input_error(path, exc: BaseException, what: str, where: str | None) -> InputError:
    if isinstance(exc, InputError):
        return exc
    log.debug("%s: %s", path, what, exc_info=exc)
    if isinstance(exc, RecursionError):
        return InputError(path, "JSON nested too deeply", where=where,
                          fix="CityJSON nests about 10 levels; the file is not CityJSON or is corrupt")
    return InputError(path, f"malformed {what} ({type(exc).__name__}: {_brief(str(exc), 120)})", where=where,
                      fix="check it against the CityJSON specification; the exporter wrote something else")


def _kept(exc: InputError) -> InputError:
    """``exc`` without traceback and context, so that keeping it keeps no parsed JSON alive."""
    exc.__context__ = None
    return exc.with_traceback(None)


def _message(exc: InputError) -> str:
    """The error's message without the leading file name (``meta`` lists are per file)."""
    s = str(exc)
    pre = f"{exc.path}: " if exc.path else ""
    return s[len(pre):] if pre and s.startswith(pre) else s


def _object_failed(ctx: _Ctx, opts: dict, meta: dict, oid, exc: InputError):
    """Report a CityObject that cannot be read; it is skipped, the others are read."""
    msg = _message(exc)
    meta["skipped_objects"].append((oid, msg))
    meta["failed_buildings"].append((oid, msg))
    meta["object_errors"] += 1
    opts["_errors"].append(_kept(exc))
    if len(opts["_errors"]) <= WARN_FIRST:
        log.warning("%s: CityObject %r skipped (the others are read): %s", ctx.path, oid, msg)
    else:
        log.debug("%s: CityObject %r skipped: %s", ctx.path, oid, msg)


def _objects(ctx: _Ctx, objs, opts: dict, geo: _Georef, meta: dict) -> Iterator[BuildingMesh]:
    """The meshes of one CityObjects dictionary (a file or one feature).

    Not a generator itself: a "CityObjects" that is no object raises InputError at the
    call (an error of the whole file or feature). A CityObject that cannot be read is
    reported (``meta["skipped_objects"]``, a warning) and skipped; the others are read.
    """
    if not isinstance(objs, dict):
        raise InputError(ctx.path, '"CityObjects" is missing or not an object', where=f"{ctx.where}CityObjects",
                         fix='"CityObjects": {"id": {"type": "Building", ...}, ...}')
    types = opts["types"]
    joins: dict[str, list[str]] = {}
    failed = set()
    for oid, o in objs.items():
        where = f"{ctx.where}CityObjects[{oid!r}]"
        if not isinstance(o, dict):
            _object_failed(ctx, opts, meta, oid, InputError(ctx.path, "a CityObject is not an object", where=where,
                                                            fix="fix the exporter"))
            failed.add(oid)
            continue
        if not isinstance(o.get("type"), str):
            _object_failed(ctx, opts, meta, oid, InputError(
                ctx.path, f'"type" is {_brief(o.get("type"))}, not a string', where=f"{where}.type",
                fix='every CityObject has a "type" such as "Building"'))
            failed.add(oid)
            continue
        if o["type"] in JOIN_PARENT_TYPES:
            parents = [p for p in _str_list(o.get("parents")) if p in objs]
            if not parents:
                parents = [pid for pid, po in objs.items()
                           if isinstance(po, dict) and oid in _str_list(po.get("children"))]
            parent = parents[0] if parents else None
            if parent is None or not isinstance(objs[parent], dict) or objs[parent].get("type") not in types:
                if o.get("geometry"):
                    log.warning("%s: %s %r has no Building parent in the file; left out",
                                ctx.path, o.get("type"), oid)
                    meta["skipped_objects"].append((oid, f"{o.get('type')} without a building parent"))
                continue
            joins.setdefault(parent, []).append(oid)
    return _object_meshes(ctx, objs, opts, geo, meta, joins, failed)


def _object_meshes(ctx: _Ctx, objs: dict, opts: dict, geo: _Georef, meta: dict, joins: dict, failed: set):
    for oid, o in objs.items():
        meta["n_objects"] += 1
        if oid in failed:
            continue
        try:
            mesh = _object_mesh(ctx, objs, oid, o, opts, geo, meta, joins)
        except (InputError,) + _MALFORMED as exc:
            _object_failed(ctx, opts, meta, oid,
                           _as_input_error(ctx.path, exc, "CityObject", f"{ctx.where}CityObjects[{oid!r}]"))
            continue
        if mesh is not None:
            yield mesh


def _check_depth(ctx: _Ctx, oid, key: str, value):
    if _depth_exceeds(value, ctx.max_attribute_depth):
        raise InputError(ctx.path, f'"{key}" nests arrays / objects more than {ctx.max_attribute_depth} levels deep',
                         where=f"{ctx.where}CityObjects[{oid!r}].{key}",
                         fix="such values cannot be written back; flatten them, or raise the reader option "
                             "max_attribute_depth")


def _object_mesh(ctx: _Ctx, objs: dict, oid, o: dict, opts: dict, geo: _Georef, meta: dict,
                 joins: dict) -> BuildingMesh | None:
    """The BuildingMesh of one CityObject, or None (not a building type, nothing at the LoD)."""
    types, matcher = opts["types"], opts["lod_matcher"]
    t = o.get("type")
    if t not in types:
        if t not in JOIN_PARENT_TYPES:
            meta["ignored_types"][t] = meta["ignored_types"].get(t, 0) + 1
        return None
    own_attrs = o.get("attributes")
    _check_depth(ctx, oid, "attributes", own_attrs)
    _check_depth(ctx, oid, "address", o.get("address"))
    sel = _select(ctx, oid, o, matcher)
    geoms = o.get("geometry")
    lods = sorted({l for l in (_geometry_info(ctx, g, "")[1] for g in (geoms if isinstance(geoms, list) else ()))
                   if l}, key=_lod_key)
    chosen = sel[0][2] if sel else None
    finer = _finer_children_lod(ctx, objs, o, types, chosen) if matcher is None and sel else None
    if finer is not None:
        # a Building whose own geometry is coarser than its parts' (3D BAG: an LoD 0
        # footprint over parts of LoD 1.2 / 1.3 / 2.2): its parts are the building;
        # reading it too would count the footprint as one more (up-facing) surface.
        # Writers still write it, from the parts' parent_type / parent_attributes.
        reason = f"its geometry is LoD {chosen}, its parts have LoD {finer}: the parts are read"
        meta["skipped_objects"].append((oid, reason))
        log.info("%s: %s %r: %s", ctx.path, t, oid, reason)
        return None
    own = _object_geoms(ctx, oid, sel)
    inst_ids, inst_geoms = [], []
    for iid in joins.get(oid, []):
        io = objs[iid]
        try:  # a broken installation is skipped; the building is read without it
            isel = _select(ctx, iid, io, matcher, prefer=_lod_key(chosen) if sel else None)
            ig = _object_geoms(ctx, iid, isel, {"object": iid, "object_type": io.get("type")}) if isel else None
        except (InputError,) + _MALFORMED as exc:
            _object_failed(ctx, opts, meta, iid,
                           _as_input_error(ctx.path, exc, "CityObject", f"{ctx.where}CityObjects[{iid!r}]"))
            continue
        if isel:
            inst_geoms.append(ig)
            inst_ids.append(iid)
            chosen = chosen or isel[0][2]
    if not sel and not inst_ids:
        if o.get("geometry") or joins.get(oid):
            reason = (f"no surface geometry at LoD {opts['lod']} (has {', '.join(lods) or 'none'})"
                      if matcher is not None else "no surface geometry")
            meta["skipped_objects"].append((oid, reason))
            log.info("%s: %s %r: %s; left out", ctx.path, t, oid, reason)
        return None
    # one vectorized CRS conversion for every polygon of the object, then the rule in metres
    groups = [own] + inst_geoms
    flat = geo.convert([p for gl in groups for g in gl for p in g.polys])
    k = 0
    for gl in groups:
        for g in gl:
            g.polys, k = flat[k:k + len(g.polys)], k + len(g.polys)
    kept, skipped, extra = _one_geometry(own)
    polys: list[SourcePolygon] = []
    for g in kept:
        if len(kept) > 1:  # complementary geometries: say which polygon came from which type
            polys += [SourcePolygon(p.id, p.rings, p.truth, p.truth_surface, {**p.attributes, "geometry": g.gtype})
                      for p in g.polys]
        else:
            polys += g.polys
    for gl in inst_geoms:
        ikept, iskipped, _ = _one_geometry(gl)
        polys += [p for g in ikept for p in g.polys]
        skipped += iskipped
    gtypes = [g.outer_type for g in kept]
    gtypes += [x for x in extra if x not in gtypes]
    attrs = {"format": "CityJSON", "version": ctx.version, "type": t, "lod": chosen, "lods": lods,
             "geometry_types": gtypes, "attributes": own_attrs if isinstance(own_attrs, dict) else {},
             "source_path": os.path.abspath(ctx.path)}
    if skipped:
        attrs["skipped_geometries"] = skipped
    parents = _str_list(o.get("parents"))
    if t == "BuildingPart" or parents:
        pid = parents[0] if parents else None
        attrs["parent"] = pid
        po = objs.get(pid) if isinstance(pid, str) else None
        if isinstance(po, dict):
            attrs["parent_type"] = po.get("type") if isinstance(po.get("type"), str) else None
            pa = po.get("attributes")
            # too deep: the parent itself is reported when it is read
            ok = isinstance(pa, dict) and not _depth_exceeds(pa, ctx.max_attribute_depth)
            attrs["parent_attributes"] = pa if ok else {}
    children = _str_list(o.get("children"))
    if children:
        attrs["children"] = children
    if isinstance(o.get("address"), (list, dict)) and o["address"]:
        attrs["address"] = o["address"]
    if inst_ids:
        attrs["installations"] = inst_ids
    attrs.update(ctx.extra_attrs)
    mesh = BuildingMesh.from_polygons(oid, polys, crs=geo.metric, source_crs=geo.src, attributes=attrs)
    meta["n_buildings"] += 1
    if skipped:
        meta["skipped_geometries"] += len(skipped)
        if meta["skipped_geometry_example"] is None:
            meta["skipped_geometry_example"] = skipped[0]
    if chosen is not None and chosen not in meta["lods"]:
        meta["lods"].append(chosen)
    return mesh


def _limit(path, options: dict, name: str, default, kind):
    v = options.get(name)
    if v is None:
        return default
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 or (kind is int and v != int(v)):
        raise InputError(path, f"{name}={v!r} is not a positive {'integer' if kind is int else 'number'}",
                         fix=f"leave it out for the default {default:g}")
    return kind(v)


def _options(path, options: dict) -> dict:
    known = {"lod", "target_crs", "crs", "types", "max_coordinate", "max_attribute_depth"}
    extra = set(options) - known
    if extra:
        log.debug("%s: options %s are not CityJSON reader options; ignored", path, sorted(extra))
    lod = options.get("lod")
    try:
        matcher = _lod_matcher(lod)
    except ValueError as exc:
        raise InputError(path, str(exc), fix="lod=2 (highest 2.x), lod='2.2' (exactly), or None") from None
    types = options.get("types") or BUILDING_TYPES
    types = (types,) if isinstance(types, str) else tuple(types)
    return {"lod": lod, "lod_matcher": matcher, "types": types, "crs": options.get("crs"),
            "target_crs": options.get("target_crs"),
            "max_coordinate": _limit(path, options, "max_coordinate", MAX_COORDINATE, float),
            "max_attribute_depth": _limit(path, options, "max_attribute_depth", MAX_ATTRIBUTE_DEPTH, int),
            "_errors": []}


def _init_meta(meta: dict):
    meta.update({"format": "CityJSON", "n_objects": 0, "n_buildings": 0, "skipped_objects": [],
                 "failed_buildings": [], "object_errors": 0, "ignored_types": {}, "lods": [], "skipped_geometries": 0,
                 "skipped_geometry_example": None})


@register_reader("CityJSON", ".json", ".city.json", ".jsonl", ".city.jsonl",
                 options=("lod", "target_crs", "crs", "types", "max_coordinate", "max_attribute_depth"))
def read_cityjson(path, meta: dict, **options) -> Iterator[BuildingMesh]:
    """Yield one BuildingMesh per Building / BuildingPart of a CityJSON or CityJSONSeq file.

    Parameters
    ----------
    path : str, ``.json`` / ``.city.json`` (CityJSON 1.0, 1.1, 2.0) or ``.jsonl`` /
        ``.city.jsonl`` (CityJSONSeq, read line by line)
    meta : dict filled with ``version`` ("1.0", "1.1", "2.0"), ``crs`` (pyproj.CRS of
        the file or None), ``metric_crs`` (the CRS of the meshes), ``transform``
        ((scale, translate) or None), ``n_objects``, ``n_buildings``, ``lods``,
        ``skipped_objects`` [(id, reason)] (objects left out: LoD, parts, and those that
        cannot be read, with the error message), ``failed_buildings`` [(id, message)]
        (only those that could not be read; the key the CityGML reader fills too),
        ``object_errors`` (their number), ``ignored_types`` {type: count}, ``skipped_geometries``
        (count of geometries left out by the one-geometry rule;
        ``skipped_geometry_example`` the first (description, reason)), and for
        CityJSONSeq ``n_features`` and ``failed_features`` [(line number, message)]
    lod : None | int | str | float
        None: per object the highest LoD with surfaces; ``2`` the highest 2.x;
        ``"2.2"`` exactly LoD 2.2
    target_crs : metric CRS to convert the coordinates to (default: the file's CRS,
        or the local UTM zone for a geographic CRS)
    crs : str | pyproj.CRS, the CRS of the coordinates when the file has none or
        one pyproj does not know (it wins over the file's)
    types : CityObject types that become meshes (default Building, BuildingPart)
    max_coordinate : float, real coordinates beyond +- this are refused (default
        ``MAX_COORDINATE`` = 1e12)
    max_attribute_depth : int, a CityObject whose attributes nest deeper is skipped
        with an error (default ``MAX_ATTRIBUTE_DEPTH`` = 100)

    Raises
    ------
    InputError (GeometryError, CRSError) naming the file, the JSON path and the fix,
    for the whole file: unreadable JSON (nested too deeply, numbers too long), a broken
    header, transform or vertices array, or no building read while some objects /
    lines could not be read (then the first error). Never another exception type on
    hostile content (OverflowError, RecursionError, TypeError ... become InputError).
    """
    path = os.fspath(path)
    opts = _options(path, options)
    _init_meta(meta)
    try:
        if path.lower().endswith(".jsonl"):
            yield from _read_seq(path, meta, opts)
        else:
            yield from _read_document(path, meta, opts)
    except InputError:
        raise
    except _MALFORMED as exc:  # hostile content the checks above do not name
        raise _as_input_error(path, exc, "CityJSON", None) from None


def _read_text(path) -> str:
    try:
        with open(path, encoding="utf-8-sig") as f:
            return f.read()
    except UnicodeDecodeError as exc:
        raise InputError(path, f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})",
                         fix="a CityJSON file is UTF-8 JSON text; this looks like a binary file") from None


def _read_document(path, meta, opts, text: str | None = None):
    text = _read_text(path) if text is None else text
    try:
        doc = _loads(text, path)
    except json.JSONDecodeError as e:
        if e.msg == "Extra data":
            first = text.lstrip().split("\n", 1)[0]
            try:
                head = _loads(first, path, "line 1")
            except json.JSONDecodeError:
                head = None
            if isinstance(head, dict) and head.get("type") == "CityJSON":
                log.warning("%s: one JSON object per line: read as CityJSONSeq", path)
                meta["sequence"] = True
                yield from _read_seq(path, meta, opts)
                return
        _parse_json(text, path)  # raises the explained error
        raise
    del text
    _check_type(doc, path)
    version = meta["version"] = _version(doc, path)
    lim = opts["max_coordinate"]
    tr = _decode_transform(doc.get("transform"), path, max_coordinate=lim)
    meta["transform"] = None if tr is None else (tr.scale.tolist(), tr.translate.tolist())
    if tr is None and version in ("1.1", "2.0"):
        log.warning("%s: CityJSON %s without \"transform\"; vertices read as real coordinates", path, version)
    crs = _file_crs(doc, path, opts["crs"])
    geo = _Georef(path, crs, opts["target_crs"], meta)
    verts = _decode_vertices(doc.get("vertices"), tr, path, max_coordinate=lim)
    meta["n_vertices"] = len(verts)
    ctx = _Ctx(path, version, verts, _templates(doc, path, max_coordinate=lim), "", "the file", {}, opts)
    yield from _objects(ctx, doc.get("CityObjects"), opts, geo, meta)
    _finish(path, meta, opts)


def _finish(path, meta, opts):
    """Closing warnings; the first error when nothing could be read because of errors."""
    errors = opts["_errors"]
    if errors and meta["n_buildings"] == 0:
        first = errors[0]
        if len(errors) == 1:
            raise first
        raise type(first)(first.path, f"{first.what} (and {len(errors) - 1} more errors: no building could be read)",
                          where=first.where, fix=first.fix)
    if errors:
        nf = len(meta.get("failed_features", ()))
        parts = [f"{meta['object_errors']} CityObject(s)" if meta["object_errors"] else "",
                 f"{nf} line(s)" if nf else ""]
        log.warning("%s: %s could not be read and were skipped (listed in meta %s); %d buildings read", path,
                    " and ".join(p for p in parts if p),
                    " and ".join(k for k, n in (("skipped_objects", meta["object_errors"]), ("failed_features", nf))
                                 if n), meta["n_buildings"])
    if meta["skipped_geometries"]:
        n = meta["skipped_geometries"]
        log.warning("%s: %d geometr%s left out as duplicates of another geometry of the same object and LoD "
                    "(one geometry per object and LoD), e.g. %s: %s", path, n, "y" if n == 1 else "ies",
                    *meta["skipped_geometry_example"])
    if meta["n_buildings"] == 0:
        if meta["skipped_objects"]:
            log.warning("%s: no building read; %d left out, e.g. %s: %s", path, len(meta["skipped_objects"]),
                        *meta["skipped_objects"][0])
        else:
            kinds = ", ".join(f"{k} {v}" for k, v in meta["ignored_types"].items()) or "none"
            log.warning("%s: no Building / BuildingPart with surfaces (other object types: %s)", path, kinds)


def _feature_failed(path, opts: dict, meta: dict, lineno: int, exc: InputError):
    """Report a CityJSONSeq line that cannot be read; it is skipped, the others are read."""
    msg = _message(exc)
    meta["failed_features"].append((lineno, msg))
    opts["_errors"].append(_kept(exc))
    if len(opts["_errors"]) <= WARN_FIRST:
        log.warning("%s: line %d skipped (the other lines are read): %s", path, lineno, msg)
    else:
        log.debug("%s: line %d skipped: %s", path, lineno, msg)


def _feature(path, text: str, complete: bool, lineno: int, meta: dict, opts: dict, tr, templates):
    """(_Ctx, CityObjects) of one CityJSONFeature line; InputError when the line is broken."""
    where = f"line {lineno}"
    obj = _parse_json(text, path, where=where, complete=complete)
    _check_type(obj, path, where=where, expected="CityJSONFeature")
    lim = opts["max_coordinate"]
    feat_templates = _templates(obj, path, where_prefix=f"{where}: ", max_coordinate=lim) or templates
    verts = _decode_vertices(obj.get("vertices"), tr, path, where=f"{where}: vertices",
                             what=f"the CityJSONFeature on {where}", max_coordinate=lim)
    fid = obj.get("id")
    ctx = _Ctx(path, meta["version"], verts, feat_templates, f"{where}: ", "the feature",
               {"feature": fid if isinstance(fid, str) else None, "line": lineno}, opts)
    return ctx, obj.get("CityObjects")


def _read_seq(path, meta, opts):
    """CityJSONSeq: header line, then one CityJSONFeature per line; one feature in memory.

    A broken header (line 1) fails the file; a broken feature line is reported
    (``meta["failed_features"]``, a warning) and skipped, the others are read.
    """
    meta["n_features"] = 0
    meta["failed_features"] = []
    header = None
    geo = tr = templates = None
    lim = opts["max_coordinate"]
    with open(path, "rb") as f:
        for lineno, raw in enumerate(f, 1):
            line = raw.strip().lstrip(b"\x1e").strip()  # RFC 7464 record separators allowed
            if lineno == 1 and line.startswith(b"\xef\xbb\xbf"):
                line = line[3:]
            if not line:
                continue
            where = f"line {lineno}"
            try:
                text = line.decode("utf-8")
            except UnicodeDecodeError as exc:
                err = InputError(path, f"not UTF-8 text (byte 0x{line[exc.start]:02x})", where=where,
                                 fix="a CityJSONSeq file is UTF-8 JSON text, one object per line")
                if header is None:
                    raise err from None
                _feature_failed(path, opts, meta, lineno, err)
                continue
            if header is None:
                try:
                    obj = _loads(text, path, where)
                except json.JSONDecodeError:
                    obj = None
                if obj is None:  # a pretty-printed CityJSON file with the suffix .jsonl?
                    f.seek(0)
                    whole = f.read().decode("utf-8", errors="replace").lstrip("\ufeff")
                    try:
                        doc = _loads(whole, path)
                    except json.JSONDecodeError:
                        doc = None
                    if isinstance(doc, dict) and doc.get("type") == "CityJSON":
                        log.warning("%s: a CityJSON object over several lines, not CityJSONSeq; read as CityJSON",
                                    path)
                        yield from _read_document(path, meta, opts, text=whole)
                        return
                    _parse_json(text, path, where=where, complete=raw.endswith(b"\n"))
                _check_type(obj, path, where=where)
                header = obj
                version = meta["version"] = _version(obj, path)
                tr = _decode_transform(obj.get("transform"), path, where=f"{where}: transform", max_coordinate=lim)
                meta["transform"] = None if tr is None else (tr.scale.tolist(), tr.translate.tolist())
                crs = _file_crs(obj, path, opts["crs"], where_prefix=f"{where}: ")
                geo = _Georef(path, crs, opts["target_crs"], meta)
                templates = _templates(obj, path, where_prefix=f"{where}: ", max_coordinate=lim)
                if obj.get("CityObjects"):  # a whole CityJSON object on the first line
                    verts = _decode_vertices(obj.get("vertices"), tr, path, where=f"{where}: vertices",
                                             max_coordinate=lim)
                    ctx = _Ctx(path, version, verts, templates, f"{where}: ", "the header", {"line": lineno}, opts)
                    yield from _objects(ctx, obj["CityObjects"], opts, geo, meta)
                continue
            try:
                ctx, objs = _feature(path, text, raw.endswith(b"\n"), lineno, meta, opts, tr, templates)
                meshes = _objects(ctx, objs, opts, geo, meta)
            except (InputError,) + _MALFORMED as exc:
                _feature_failed(path, opts, meta, lineno, _as_input_error(path, exc, "CityJSONFeature", where))
                continue
            meta["n_features"] += 1
            yield from meshes
            del ctx, objs, meshes
    if header is None:
        raise InputError(path, "the file is empty", fix="a CityJSONSeq file starts with a CityJSON header line")
    _finish(path, meta, opts)


# ======================================================================= writer
_CLASS_ALIASES = {
    "roof": "RoofSurface", "wall": "WallSurface", "ground": "GroundSurface", "closure": "ClosureSurface",
    "outer_ceiling": "OuterCeilingSurface", "outerceiling": "OuterCeilingSurface",
    "outer_floor": "OuterFloorSurface", "outerfloor": "OuterFloorSurface", "window": "Window", "door": "Door",
}
_WRITE_GEOMETRIES = ("MultiSurface", "CompositeSurface", "Solid")


def _class_name(c) -> str | None:
    """A CityJSON semantic surface type for a class label, or None for no class."""
    if c is None:
        return None
    s = str(c)
    if not s or s.lower() in ("none", "unknown", "unclassified", "nan"):
        return None
    if s in SURFACE_CLASSES or s.startswith("+"):
        return s
    alias = _CLASS_ALIASES.get(s.lower())
    if alias is not None:
        return alias
    raise ValueError(f"class {s!r} is not a CityJSON building surface type; use one of "
                     f"{', '.join(SURFACE_CLASSES)} (or roof / wall / ground / closure / outer_ceiling / "
                     f"outer_floor), or an extension type starting with '+'")


def _per_polygon(arg, mesh, k: int, n_meshes: int, name: str):
    """The ``name`` values (one per polygon) of the k-th mesh from a callable, dict or sequence."""
    if arg is None:
        return None
    if callable(arg):
        vals = arg(mesh)
    elif isinstance(arg, dict):
        if mesh.id not in arg:
            raise ValueError(f"{name} has no entry for building {mesh.id!r}")
        vals = arg[mesh.id]
    elif n_meshes == 1 and len(arg) == len(mesh.polygons) and (
            len(arg) == 0 or isinstance(arg[0], (str, type(None), np.str_))):
        vals = arg
    else:
        if len(arg) != n_meshes:
            raise ValueError(f"{name} has {len(arg)} entries for {n_meshes} buildings; give one array per "
                             f"building, a dict {{id: array}} or a callable mesh -> array")
        vals = arg[k]
    vals = list(vals)
    if len(vals) != len(mesh.polygons):
        raise ValueError(f"{name} for building {mesh.id!r} has {len(vals)} entries for its "
                         f"{len(mesh.polygons)} polygons")
    return vals


_OGC_EPSG = "https://www.opengis.net/def/crs/EPSG/0/"


def _horizontal_epsg(crs) -> int | None:
    """EPSG code of the horizontal part of a CRS (of its 2D form for a 3D projected CRS), or None."""
    h = georef.horizontal(crs)
    code = h.to_epsg()
    if code is None:
        gis = georef.gis_crs(h)
        code = gis.to_epsg() if gis is not None else None
    return code


def epsg_url(crs) -> str | None:
    """The ``metadata.referenceSystem`` URL of a CRS, or None.

    CityJSON 2.0 takes one OGC CRS URL ``https://www.opengis.net/def/crs/{authority}/
    {version}/{code}`` (its schema's pattern is ``^(http|https)://www.opengis.net/def/crs/``);
    it has no form for an ad-hoc compound of two codes (cityjson/specs issue 181 and
    pull request 193: proposed for a next major version). So:

    * a CRS with an EPSG code, a registered compound included (EPSG:28992 + EPSG:5709
      is EPSG:7415, EPSG:25832 + EPSG:5783 is EPSG:5555): that code;
    * a compound without a code of its own (EPSG:25832 + EPSG:7837): its horizontal
      code, with a warning naming the vertical CRS that the file cannot record;
    * a CRS without an EPSG code whose horizontal part has one (a projected CRS made
      3D for ellipsoidal heights, as Collada / KML placement makes): that horizontal
      code (as ``georef.gis_crs`` gives it), heights written as given;
    * a CRS without any EPSG code: None, with a warning.
    """
    if crs is None:
        return None
    code = crs.to_epsg()
    if code is not None:
        return f"{_OGC_EPSG}{code}"
    code = _horizontal_epsg(crs)
    if code is None:
        log.warning("CRS %r has no EPSG code; no referenceSystem written", crs.name)
        return None
    vert = georef.vertical(crs)
    if vert is not None:
        v = vert.to_epsg()
        log.warning("compound CRS %r has no EPSG code of its own and CityJSON 2.0 has one CRS URL: "
                    "referenceSystem names its horizontal CRS EPSG:%s; the vertical CRS %s%s is not recorded "
                    "(heights are written as given)", crs.name, code, vert.name, f" (EPSG:{v})" if v else "")
    else:
        log.info("CRS %r has no EPSG code; referenceSystem names its horizontal CRS EPSG:%s "
                 "(heights are written as given)", crs.name, code)
    return f"{_OGC_EPSG}{code}"


def _jsonable(x, nonfinite: list | None = None):
    """JSON-ready copy of attribute values (numpy scalars / arrays, tuples).

    NaN and Infinity (a JSON ``1e400`` is read as Infinity) are not JSON: written as
    null, and counted in ``nonfinite`` when given.
    """
    if isinstance(x, dict):
        return {str(k): _jsonable(v, nonfinite) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v, nonfinite) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist(), nonfinite)
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        if nonfinite is not None:
            nonfinite.append(x)
        return None
    return x


def _same_file(a, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


#: Parent types a BuildingPart may have in CityJSON 2.0 (besides extension types "+...").
_PART_PARENTS = ("Building", "BuildingPart")
#: LoD written for a mesh that carries none (Collada, meshes, sample data).
DEFAULT_LOD = "2"


def _mesh_lod(m, lod_s: str | None) -> str:
    """The LoD string to write for mesh ``m``: ``lod=`` when given, else the LoD it was read with."""
    if lod_s is not None:
        return lod_s
    v = m.attributes.get("lod")
    s = _norm_lod(v)
    if s is not None and _LOD_RE.match(s):
        return s
    if v is not None:
        log.info("building %r: LoD %r is not a CityJSON LoD; written as LoD %s", m.id, v, DEFAULT_LOD)
    return DEFAULT_LOD


def _mesh_geometry(m, geometry: str | None) -> str:
    """The geometry type to write: ``geometry=`` when given, else Solid for a closed input shell."""
    if geometry is not None:
        return geometry
    return "Solid" if "Solid" in (m.attributes.get("geometry_types") or ()) else "MultiSurface"


def _geometry_object(gtype: str, lod_s: str, boundaries: list, values: list, surfaces: list) -> dict:
    """A CityJSON geometry object; a Solid gets one shell: [shell][surface][ring], values [shell][surface]."""
    solid = gtype == "Solid"
    geom = {"type": gtype, "lod": lod_s, "boundaries": [boundaries] if solid else boundaries}
    if surfaces:
        geom["semantics"] = {"surfaces": surfaces, "values": [values] if solid else values}
    return geom


@register_writer("CityJSON", ".json", ".city.json")
def write_cityjson(meshes, path, *, lod=None, geometry=None, classes=None, surface_ids=None,
                   to_crs=None, scale=None, parts="keep", attributes=True, metadata=None, indent=None,
                   **_ignored) -> dict:
    """Write buildings as CityJSON 2.0 with semantic surfaces.

    Parameters
    ----------
    meshes : BuildingMesh, Segmentation or an iterable of them; their source
        ``polygons`` (local rings + ``origin``, holes kept) are written, with the
        classes of the segmentation when given (see ``io/results.py``). Meshes of any
        reader: only ``mesh.attributes`` keys are used (see the module docstring)
    path : output ``.json`` / ``.city.json``; refused (InputError) when it is the file
        a mesh was read from (``mesh.attributes["source_path"]``)
    lod : None (default: each mesh's ``attributes["lod"]`` as read, "2.2" stays "2.2";
        "2" for a mesh without one) or str | int, the LoD of every geometry
    geometry : None (default: "Solid" for a mesh whose ``geometry_types`` contains
        "Solid", else "MultiSurface"), or "MultiSurface", "CompositeSurface", "Solid"
        for every mesh (say Solid only when the polygons close a volume)
    classes : per polygon the class to write (RoofSurface, ... or roof / wall /
        ground ...; None / "" = no semantics): a callable ``mesh -> sequence``, a dict
        ``{mesh.id: sequence}``, one sequence per mesh, or, for a single mesh, one
        sequence. Default: the polygons' ``truth``
    surface_ids : same forms, the thematic surface each polygon belongs to; default:
        the polygons' ``truth_surface`` when ``classes`` is None, else one surface per
        class and building
    to_crs : CRS of the output (default: each mesh's ``source_crs``, else ``crs``);
        all meshes must then share one
    scale : float or 3 floats, the transform's scale (default 0.001 = 1 mm in a
        metric CRS, 1e-9 degrees horizontally in a geographic one)
    parts : "keep" (the hierarchy of the input: a mesh of a BuildingPart is written as
        BuildingPart of its parent, and a parent that is not among the meshes is written
        once, without geometry, with its type and attributes) or "flatten" (every mesh
        a Building, no parents / children)
    attributes : bool, write the CityObject attributes (and parent attributes) the
        meshes were read with
    metadata : dict merged into ``metadata`` (title, identifier, ...)
    indent : None (compact) or int, JSON indentation

    Returns
    -------
    dict with ``path``, ``buildings`` (meshes), ``objects`` (CityObjects written),
    ``polygons``, ``vertices``, ``referenceSystem``
    """
    path = os.fspath(path)
    if geometry is not None and geometry not in _WRITE_GEOMETRIES:
        raise ValueError(f"geometry={geometry!r}; use None (as read) or one of {', '.join(_WRITE_GEOMETRIES)}")
    lod_s = None
    if lod is not None:
        lod_s = _norm_lod(lod)
        if lod_s is None or not _LOD_RE.match(lod_s):
            raise ValueError(f"lod={lod!r} is not a CityJSON LoD; use e.g. '2' or '2.2', or None for the LoD read")
    if parts not in ("keep", "flatten"):
        raise ValueError(f"parts={parts!r}; use 'keep' or 'flatten'")
    meshes, classes, surface_ids = as_meshes(meshes, classes, surface_ids)
    seen = {m.id for m in meshes}   # unique: as_meshes renamed repeated ones (results.unique_ids)
    for m in meshes:
        src = m.attributes.get("source_path")
        if src and os.path.exists(path) and _same_file(src, path):
            raise InputError(path, f"is the input file of building {m.id!r}; refusing to overwrite it",
                             fix="write to another path")
    out_dir = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(out_dir):
        raise InputError(path, "the output folder does not exist", fix="create it first")

    # output CRS
    dst = _to_crs(to_crs, path, "to_crs")
    if dst is None:
        crss = [m.source_crs or m.crs for m in meshes]
        known = [c for c in crss if c is not None]
        if known and any(c != known[0] for c in known):
            raise ValueError("the buildings are in different CRSs; pass to_crs= to write them in one")
        dst = known[0] if known else None
    geographic = dst is not None and georef.is_geographic(dst)
    if scale is None:
        sc = np.array([1e-9, 1e-9, 1e-3]) if geographic else np.full(3, 1e-3)
    else:
        sc = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)).copy()
        if not (np.isfinite(sc).all() and (sc > 0).all()):
            raise ValueError(f"scale={scale!r} must be positive numbers")

    # real coordinates of every ring, and per polygon its class and surface
    ring_pts: list[np.ndarray] = []
    per_mesh = []  # (mesh, [(n rings) per polygon], classes, surface ids)
    n_meshes = len(meshes)
    for k, m in enumerate(meshes):
        cls = _per_polygon(classes, m, k, n_meshes, "classes")
        sids = _per_polygon(surface_ids, m, k, n_meshes, "surface_ids")
        if cls is None:
            cls = [p.truth for p in m.polygons]
            if sids is None:
                sids = [p.truth_surface for p in m.polygons]
        cls = [_class_name(c) for c in cls]
        if sids is None:
            sids = [None] * len(cls)
        rr = [np.asarray(r, dtype=np.float64) + m.origin for p in m.polygons for r in p.rings]
        if rr and dst is not None and m.crs is None:
            raise ValueError(f"building {m.id!r} has no CRS, so it cannot be written in {dst.name}; "
                             f"leave to_crs=None or give the mesh a crs")
        if rr and dst is not None and dst != m.crs:
            sizes = [len(r) for r in rr]
            pts = georef.transform(np.concatenate(rr), m.crs, dst)
            rr = np.split(pts, np.cumsum(sizes)[:-1])
        ring_pts += rr
        per_mesh.append((m, [len(p.rings) for p in m.polygons], cls, sids))
    allpts = np.concatenate(ring_pts) if ring_pts else np.zeros((0, 3))
    translate = allpts.min(axis=0) if len(allpts) else np.zeros(3)
    q = np.rint((allpts - translate) / sc).astype(np.int64)
    uniq, inv = np.unique(q, axis=0, return_inverse=True) if len(q) else (np.zeros((0, 3), np.int64),
                                                                            np.zeros(0, np.int64))
    inv = inv.ravel()
    sizes = np.array([len(r) for r in ring_pts], dtype=np.int64)
    starts = np.r_[0, np.cumsum(sizes)[:-1]] if len(sizes) else sizes

    ring_k = 0
    degenerate = 0
    nonfinite: list = []  # NaN / Infinity attribute values, written as null
    objects: dict = {}
    wanted_children: dict = {}   # object id -> children named by the input, in order
    n_polys = 0
    for m, nrings, cls, sids in per_mesh:
        # vertex indices of the rings of every polygon
        rings_of = []
        for nr in nrings:
            poly = []
            for _ in range(nr):
                a = inv[starts[ring_k]:starts[ring_k] + sizes[ring_k]]
                ring_k += 1
                if len(a):
                    a = a[np.r_[True, a[1:] != a[:-1]]]
                    if len(a) > 1 and a[-1] == a[0]:
                        a = a[:-1]
                degenerate += len(a) < 3
                poly.append(a.tolist())
            rings_of.append(poly)
        n_polys += len(rings_of)
        lod_m = _mesh_lod(m, lod_s)
        gtype = _mesh_geometry(m, geometry)
        # which object and which geometry each polygon goes to: installations (joined to
        # the mesh by the reader) become their own objects again; beside a Solid read
        # from the file, a complementary geometry of another type stays its own geometry
        groups: dict = {}
        for j, p in enumerate(m.polygons):
            obj = p.attributes.get("object")
            if obj is not None and obj != m.id:
                key = (str(obj), p.attributes.get("object_type") or "BuildingInstallation", "MultiSurface")
            elif geometry is None and gtype == "Solid" and p.attributes.get("geometry") not in (None, "Solid"):
                key = (m.id, None, "MultiSurface")
            else:
                key = (m.id, None, gtype)
            groups.setdefault(key, []).append(j)
        geoms_of: dict = {}
        for (oid, otype, gt), idx in groups.items():
            boundaries, values, surfaces, surface_index = [], [], [], {}
            for j in idx:
                boundaries.append(rings_of[j])
                c = cls[j]
                if c is None:
                    values.append(None)
                    continue
                key = (str(sids[j]) if sids[j] else None, c)
                if key not in surface_index:
                    surface_index[key] = len(surfaces)
                    s = {"type": c}
                    if key[0]:
                        s["id"] = str(key[0])
                    surfaces.append(s)
                values.append(surface_index[key])
            geoms_of.setdefault((oid, otype), []).append(_geometry_object(gt, lod_m, boundaries, values, surfaces))
        own_geoms = geoms_of.pop((m.id, None), [])
        own_geoms.sort(key=lambda g: g["type"] != gtype)  # the mesh's geometry first
        a = m.attributes
        otype, parent = a.get("type"), a.get("parent")
        is_part = parts == "keep" and otype == "BuildingPart" and parent
        if otype not in (None, "Building") and not is_part:
            log.info("%s: %s %r written as a Building%s", path, otype, m.id,
                     " (parts='flatten')" if parts == "flatten" else
                     " (a BuildingPart without parent)" if otype == "BuildingPart" else "")
        obj = {"type": "BuildingPart" if is_part else "Building"}
        if attributes and a.get("attributes"):
            obj["attributes"] = _jsonable(dict(a["attributes"]), nonfinite)
        if attributes and isinstance(a.get("address"), (list, dict)) and a["address"]:
            addr = _jsonable(a["address"], nonfinite)
            obj["address"] = addr if isinstance(addr, list) else [addr]
        obj["geometry"] = own_geoms
        if is_part:
            obj["parents"] = [str(parent)]
        if m.id in objects:
            raise ValueError(f"building {m.id!r} has the id of an installation written before; "
                             f"CityJSON ids are unique")
        objects[m.id] = obj
        wanted_children[m.id] = [str(c) for c in (a.get("children") or [])] if parts == "keep" else []
        for (iid, itype), gl in geoms_of.items():
            if iid in objects or iid in seen:
                raise ValueError(f"installation {iid!r} of building {m.id!r} has the id of another object; "
                                 f"CityJSON ids are unique")
            objects[iid] = {"type": itype, "geometry": gl, "parents": [m.id]}
            if iid not in wanted_children[m.id]:
                wanted_children[m.id].append(iid)
        if is_part and str(parent) not in seen and str(parent) not in objects:
            # the parent has no geometry of its own (or none at this LoD): written once, from what
            # the part carries of it
            ptype = a.get("parent_type") or "Building"
            if ptype not in _PART_PARENTS and not str(ptype).startswith("+"):
                log.warning("%s: parent %r of %r has the type %r, not a CityJSON 2.0 parent of a BuildingPart; "
                            "written as a Building", path, parent, m.id, ptype)
                ptype = "Building"
            par = {"type": ptype}
            if attributes and a.get("parent_attributes"):
                par["attributes"] = _jsonable(dict(a["parent_attributes"]), nonfinite)
            objects[str(parent)] = par
            wanted_children[str(parent)] = []
    # children: those the input named that were written and name this object as parent, then
    # the written parts / installations of the object that the input did not list
    if parts == "keep" or any(o.get("parents") for o in objects.values()):
        for oid, o in objects.items():
            for pid in o.get("parents", ()):
                wanted_children.setdefault(pid, [])
                if oid not in wanted_children[pid]:
                    wanted_children[pid].append(oid)
        for oid, kids in wanted_children.items():
            kids = [c for c in kids if oid in objects.get(c, {}).get("parents", ())]
            if kids and oid in objects:
                objects[oid]["children"] = kids
    if degenerate:
        log.warning("%s: %d ring(s) have fewer than 3 distinct vertices at scale %s", path, degenerate, sc.tolist())

    md = {}
    url = epsg_url(dst)
    if url:
        md["referenceSystem"] = url
    if len(allpts):
        md["geographicalExtent"] = np.r_[allpts.min(axis=0), allpts.max(axis=0)].tolist()
    if metadata:
        md.update(_jsonable(dict(metadata), nonfinite))
    if nonfinite:
        log.warning("%s: %d attribute value(s) are NaN or Infinity, which JSON cannot hold: written as null",
                    path, len(nonfinite))
    doc = {"type": "CityJSON", "version": "2.0",
           "transform": {"scale": sc.tolist(), "translate": translate.tolist()},
           "metadata": md, "CityObjects": objects, "vertices": uniq.tolist()}
    _atomic_json(doc, path, indent, input_paths(meshes))
    log.info("%s: wrote %d buildings (%d objects), %d polygons, %d vertices", path, len(meshes), len(objects),
             n_polys, len(uniq))
    return {"path": path, "buildings": len(meshes), "objects": len(objects), "polygons": n_polys,
            "vertices": len(uniq), "referenceSystem": url}


try:
    from _json import make_encoder as _C_MAKE_ENCODER
except ImportError:  # pragma: no cover - a Python without the C accelerator
    _C_MAKE_ENCODER = None


@contextlib.contextmanager
def _standard_json():
    """The standard library's JSON float encoding while writing.

    Another library can replace it process-wide on import: cjio sets
    ``json.encoder.float`` to a float whose repr has 6 decimals (and drops the C
    encoder), which would write the geographic scale 1e-9 as 0.000000. Restored for
    the duration of one write, then put back as it was.
    """
    enc = json.encoder
    shadow = enc.__dict__.get("float")  # normally absent: the builtin float
    c_encoder = enc.c_make_encoder
    if shadow is None and c_encoder is _C_MAKE_ENCODER:
        yield
        return
    log.debug("json.encoder was changed by another library; writing with the standard float encoding")
    enc.__dict__.pop("float", None)
    enc.c_make_encoder = _C_MAKE_ENCODER
    try:
        yield
    finally:
        if shadow is not None:
            enc.float = shadow
        enc.c_make_encoder = c_encoder


def _atomic_json(doc, path, indent=None, inputs=()):
    """Write JSON through ``io.atomic.atomic_output``: a temporary name unique to the
    process beside ``path``, moved into place (file mode kept), removed on any failure."""
    with atomic_output(path, inputs) as tmp, open(tmp, "w", encoding="utf-8") as f, _standard_json():
        json.dump(doc, f, indent=indent, separators=None if indent else (",", ":"), allow_nan=False)
        f.flush()
        os.fsync(f.fileno())


__all__ = ["read_cityjson", "write_cityjson", "epsg_url", "BUILDING_TYPES", "SURFACE_NESTING", "SOLID_TYPES",
           "DUPLICATE_TOL", "MAX_COORDINATE", "MAX_ATTRIBUTE_DEPTH"]
