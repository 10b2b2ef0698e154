"""CityJSON coordinates: ``transform``, ``vertices``, geometry templates, CRS.

What the drivers (``read``) do with the coordinates of a document, a CityJSONSeq
header or a feature; every function raises the package's errors (InputError and
its subclasses, naming the file, the JSON path or line, and the fix).

* Vertices are decoded once per file or feature (``transform``: real = integer *
  scale + translate, vectorized) to (n, 3) float64 real coordinates.
* Limit (module constant, a reader option): ``MAX_COORDINATE`` (1e12,
  ``max_coordinate=``): real coordinates beyond +-1e12 are refused, naming
  ``transform.scale`` / ``transform.translate`` when the transform makes them so
  (scale 1e308), the vertex otherwise, ``transformationMatrix`` for a
  GeometryInstance; a zero or subnormal scale (below 2.2e-308, e.g. 1e-320) is
  refused as an underflow. No numpy warning leaks.

CRS: ``metadata.referenceSystem`` (any spelling ``georef.parse_srs`` knows; the
CityJSON 0.x ``metadata.crs.epsg`` too) or ``crs=`` given by the caller, which
wins (``_file_crs``). CityJSON coordinates are always x, y, z (easting/longitude
first). Geographic CRSs are converted to a metric CRS at read time (``_Georef``:
the local UTM zone, chosen once per file, or ``target_crs``); ``source_crs``
keeps the file's CRS.
"""

from __future__ import annotations

import logging
from typing import NamedTuple

import numpy as np

from ... import georef
from ...errors import CRSError, GeometryError, InputError
from ...polygons import SourcePolygon, split_rings
from .values import _brief, _finite, _is_number

log = logging.getLogger(__package__)  # one logger for the format: citymesh_seg.io.cityjson

#: Limit (reader option ``max_coordinate``): real coordinates (after the ``transform``)
#: beyond +-1e12 (a billion kilometres) are refused naming the transform or the vertex. No
#: CRS has such coordinates; geometry computed from them (areas, normals) overflows float64.
MAX_COORDINATE = 1e12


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
        flat = split_rings(out, sizes)
        res, k = [], 0
        for p in polygons:
            n = len(p.rings)
            res.append(SourcePolygon(p.id, tuple(flat[k : k + n]), p.truth, p.truth_surface, p.attributes))
            k += n
        return res
