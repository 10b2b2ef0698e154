"""The JSON side of the CityJSON writer: referenceSystem URL, JSON values, atomic write.

``epsg_url`` gives ``metadata.referenceSystem`` (one OGC CRS URL) for a CRS;
``_jsonable`` makes attribute values JSON (numpy values as Python ones, NaN and
Infinity as null, counted for one warning per file); ``_atomic_json`` writes the
document through ``io.atomic.atomic_output`` (a temporary file beside the target,
moved into place, never over an input file) with the standard library's float
encoding, whatever another library did to ``json.encoder``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os

import numpy as np

from ... import georef
from ..atomic import atomic_output

log = logging.getLogger(__package__)  # one logger for the format: citymesh_seg.io.cityjson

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
        log.warning(
            "compound CRS %r has no EPSG code of its own and CityJSON 2.0 has one CRS URL: "
            "referenceSystem names its horizontal CRS EPSG:%s; the vertical CRS %s%s is not recorded "
            "(heights are written as given)",
            crs.name,
            code,
            vert.name,
            f" (EPSG:{v})" if v else "",
        )
    else:
        log.info(
            "CRS %r has no EPSG code; referenceSystem names its horizontal CRS EPSG:%s (heights are written as given)",
            crs.name,
            code,
        )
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
