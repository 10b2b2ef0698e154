"""The CityJSON reader: ``read_cityjson``, a document read whole, CityJSONSeq line by line.

A ``.json`` / ``.city.json`` file is one JSON object: it is parsed whole, its
vertices are decoded once (``decode``) and then its CityObjects become meshes
(``objects``). A ``.jsonl`` / ``.city.jsonl`` file is CityJSONSeq: the first line
is the CityJSON header (transform, metadata, geometry-templates), every other line
a CityJSONFeature with its own vertices; it is read line by line, so memory follows
one feature (and the polygons of the group of objects whose meshes are built
together, up to ``objects.GROUP_MESHES``). A file of one JSON object per line named ``.json`` is read as
CityJSONSeq, a pretty-printed CityJSON named ``.jsonl`` as CityJSON, each with a
warning.

Broken parts: only the package's errors come out of the reader (InputError and its
subclasses, naming the file, the JSON path or line, and the fix; see ``decode``).
One bad part does not lose the rest: a CityObject that cannot be read is skipped
(see ``objects``); a CityJSONSeq line that cannot be read (not JSON, truncated, a
bad vertex) is skipped with a warning naming the file and the line, and listed in
``meta["failed_features"]`` as (line number, message). The first ``WARN_FIRST`` (5)
errors of a file are warnings, then one summary. A broken header (line 1 of a
CityJSONSeq), ``transform``, ``vertices`` array or JSON text fails the whole file,
and so does a file where nothing could be read because of such errors (the first
error is raised, with the count of the others).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterator

from ...errors import InputError
from ...mesh import BuildingMesh
from .. import register_reader
from .decode import (
    _MALFORMED,
    MAX_ATTRIBUTE_DEPTH,
    MAX_COORDINATE,
    WARN_FIRST,
    _as_input_error,
    _check_type,
    _decode_transform,
    _decode_vertices,
    _file_crs,
    _Georef,
    _kept,
    _loads,
    _lod_matcher,
    _message,
    _parse_json,
    _templates,
    _version,
)
from .geometry import _Ctx
from .objects import BUILDING_TYPES, _objects, built

log = logging.getLogger(__package__)  # one logger for the format: citymesh_seg.io.cityjson


def _limit(path, options: dict, name: str, default, kind):
    v = options.get(name)
    if v is None:
        return default
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 or (kind is int and v != int(v)):
        raise InputError(
            path,
            f"{name}={v!r} is not a positive {'integer' if kind is int else 'number'}",
            fix=f"leave it out for the default {default:g}",
        )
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
    return {
        "lod": lod,
        "lod_matcher": matcher,
        "types": types,
        "crs": options.get("crs"),
        "target_crs": options.get("target_crs"),
        "max_coordinate": _limit(path, options, "max_coordinate", MAX_COORDINATE, float),
        "max_attribute_depth": _limit(path, options, "max_attribute_depth", MAX_ATTRIBUTE_DEPTH, int),
        "_errors": [],
    }


def _init_meta(meta: dict):
    meta.update(
        {
            "format": "CityJSON",
            "n_objects": 0,
            "n_buildings": 0,
            "skipped_objects": [],
            "failed_buildings": [],
            "object_errors": 0,
            "ignored_types": {},
            "lods": [],
            "skipped_geometries": 0,
            "skipped_geometry_example": None,
        }
    )


@register_reader(
    "CityJSON",
    ".json",
    ".city.json",
    ".jsonl",
    ".city.jsonl",
    options=("lod", "target_crs", "crs", "types", "max_coordinate", "max_attribute_depth"),
)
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
        raise InputError(
            path,
            f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})",
            fix="a CityJSON file is UTF-8 JSON text; this looks like a binary file",
        ) from None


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
        log.warning('%s: CityJSON %s without "transform"; vertices read as real coordinates', path, version)
    crs = _file_crs(doc, path, opts["crs"])
    geo = _Georef(path, crs, opts["target_crs"], meta)
    verts = _decode_vertices(doc.get("vertices"), tr, path, max_coordinate=lim)
    meta["n_vertices"] = len(verts)
    ctx = _Ctx(path, version, verts, _templates(doc, path, max_coordinate=lim), "", "the file", {}, opts)
    yield from built(_objects(ctx, doc.get("CityObjects"), opts, geo, meta), meta)
    _finish(path, meta, opts)


def _finish(path, meta, opts):
    """Closing warnings; the first error when nothing could be read because of errors."""
    errors = opts["_errors"]
    if errors and meta["n_buildings"] == 0:
        first = errors[0]
        if len(errors) == 1:
            raise first
        raise type(first)(
            first.path,
            f"{first.what} (and {len(errors) - 1} more errors: no building could be read)",
            where=first.where,
            fix=first.fix,
        )
    if errors:
        nf = len(meta.get("failed_features", ()))
        parts = [
            f"{meta['object_errors']} CityObject(s)" if meta["object_errors"] else "",
            f"{nf} line(s)" if nf else "",
        ]
        log.warning(
            "%s: %s could not be read and were skipped (listed in meta %s); %d buildings read",
            path,
            " and ".join(p for p in parts if p),
            " and ".join(k for k, n in (("skipped_objects", meta["object_errors"]), ("failed_features", nf)) if n),
            meta["n_buildings"],
        )
    if meta["skipped_geometries"]:
        n = meta["skipped_geometries"]
        log.warning(
            "%s: %d geometr%s left out as duplicates of another geometry of the same object and LoD "
            "(one geometry per object and LoD), e.g. %s: %s",
            path,
            n,
            "y" if n == 1 else "ies",
            *meta["skipped_geometry_example"],
        )
    if meta["n_buildings"] == 0:
        if meta["skipped_objects"]:
            log.warning(
                "%s: no building read; %d left out, e.g. %s: %s",
                path,
                len(meta["skipped_objects"]),
                *meta["skipped_objects"][0],
            )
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
    verts = _decode_vertices(
        obj.get("vertices"),
        tr,
        path,
        where=f"{where}: vertices",
        what=f"the CityJSONFeature on {where}",
        max_coordinate=lim,
    )
    fid = obj.get("id")
    ctx = _Ctx(
        path,
        meta["version"],
        verts,
        feat_templates,
        f"{where}: ",
        "the feature",
        {"feature": fid if isinstance(fid, str) else None, "line": lineno},
        opts,
    )
    return ctx, obj.get("CityObjects")


def _read_seq(path, meta, opts):
    """CityJSONSeq: header line, then one CityJSONFeature per line; one feature in memory
    (and the objects of a group of features, whose meshes are built together: ``built``).

    A broken header (line 1) fails the file; a broken feature line is reported
    (``meta["failed_features"]``, a warning) and skipped, the others are read.
    """
    header = yield from built(_seq_objects(path, meta, opts), meta)
    if header == "document":  # read as CityJSON, which finished it
        return
    if header is None:
        raise InputError(path, "the file is empty", fix="a CityJSONSeq file starts with a CityJSON header line")
    _finish(path, meta, opts)


def _seq_objects(path, meta, opts):
    """``_Spec`` of the building objects of a CityJSONSeq file (the meshes of a CityJSON
    file misnamed .jsonl); returns its header, None if it has none, or "document"."""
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
                err = InputError(
                    path,
                    f"not UTF-8 text (byte 0x{line[exc.start]:02x})",
                    where=where,
                    fix="a CityJSONSeq file is UTF-8 JSON text, one object per line",
                )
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
                        log.warning("%s: a CityJSON object over several lines, not CityJSONSeq; read as CityJSON", path)
                        yield from _read_document(path, meta, opts, text=whole)
                        return "document"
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
                    verts = _decode_vertices(
                        obj.get("vertices"), tr, path, where=f"{where}: vertices", max_coordinate=lim
                    )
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
    return header
