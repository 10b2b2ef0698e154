"""Coordinate reference systems: parsing srsName spellings, metric conversion,
topocentric (east-north-up) placement, cached vectorized transforms.

Conventions
-----------
* pyproj is always used with ``always_xy=True``: arrays are (x=easting|longitude,
  y=northing|latitude, z=height). Readers swap columns at read time when the file
  gives latitude first (``Srs.lat_first``).
* Geographic CRSs are converted to a metric CRS before any geometry is computed:
  the local UTM zone of the data (same datum), keeping the vertical CRS when the
  source is compound, or a user-given ``target_crs``.
"""

from __future__ import annotations

import logging
import os
import re
import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pyproj
from pyproj.aoi import AreaOfInterest
from pyproj.crs import CompoundCRS
from pyproj.database import query_utm_crs_info
from pyproj.transformer import TransformerGroup

from .errors import CRSError

log = logging.getLogger(__name__)

#: AdV (German surveying authorities) CRS names used in CityGML from Germany.
_ADV_HORIZONTAL = {
    "ETRS89_UTM32": 25832,
    "ETRS89_UTM33": 25833,
    "DE_DHDN_3GK2": 31466,
    "DE_DHDN_3GK3": 31467,
    "DE_DHDN_3GK4": 31468,
    "DE_DHDN_3GK5": 31469,
    "ETRS89_3GK3": 5677,
    "ETRS89_GK3": 5677,
}
_ADV_VERTICAL = {"DE_DHHN2016_NH": 7837, "DE_DHHN92_NH": 5783, "DE_DHHN12_NOH": 5784}

_EPSG_CODE = re.compile(r"EPSG(?::[\d.]*:|::|:|/[\d.]+/|/)(\d+)", re.IGNORECASE)


@dataclass(frozen=True)
class Srs:
    """A parsed srsName.

    crs : pyproj.CRS
    lat_first : bool   the file gives latitude before longitude (geographic CRS
                       named in URN/URL form, read in the authority's axis order)
    dropped : tuple[str, ...]  components of a compound name that were left out
                       because they do not resolve to a CRS (e.g. a vertical
                       *datum* code where a vertical CRS belongs); Z is kept as given
    """

    crs: pyproj.CRS
    lat_first: bool
    dropped: tuple = ()


def _compound(codes: list[int]) -> tuple[pyproj.CRS, tuple]:
    """CRS of EPSG codes (one, or horizontal + vertical), and the codes left out.

    The first code must resolve; a later one that does not (a datum code, a
    code the database lacks, a second horizontal CRS) is dropped and named.
    """
    first = pyproj.CRS.from_epsg(codes[0])
    crss, dropped = [first], []
    for c in codes[1:]:
        try:
            sub = pyproj.CRS.from_epsg(c)
        except pyproj.exceptions.CRSError:
            dropped.append(f"EPSG:{c} (does not name a CRS: a datum or an unknown code)")
            continue
        if not sub.is_vertical or len(crss) > 1:
            dropped.append(f"EPSG:{c} ({sub.name}: not a vertical CRS)")
            continue
        crss.append(sub)
    if len(crss) == 1:
        return first, tuple(dropped)
    try:
        return CompoundCRS(name=" + ".join(c.name for c in crss), components=crss), tuple(dropped)
    except pyproj.exceptions.CRSError as exc:
        return first, tuple(dropped) + (f"EPSG:{codes[1]} ({exc})",)


@lru_cache(maxsize=256)
def parse_srs(name: str) -> Srs:
    """Parse a CityGML / GML / CityJSON ``srsName``.

    Accepts ``EPSG:25833``, ``urn:ogc:def:crs:EPSG::25832``,
    ``urn:ogc:def:crs,crs:EPSG::25832,crs:EPSG::7837`` (compound),
    ``urn:ogc:def:crs,crs:EPSG:6.12:25833,crs:EPSG:6.12:5783``,
    ``http://www.opengis.net/def/crs/EPSG/0/6697``, ``urn:adv:crs:ETRS89_UTM32*DE_DHHN2016_NH``
    and WKT / PROJ strings pyproj understands.

    Raises
    ------
    CRSError naming the srsName and the fix.
    """
    s = name.strip()
    low = s.lower()
    codes = [int(c) for c in _EPSG_CODE.findall(s)]
    try:
        if low.startswith("urn:adv:crs:"):
            parts = s[len("urn:adv:crs:") :].split("*")
            h = _ADV_HORIZONTAL.get(parts[0])
            if h is None:
                raise CRSError(None, f"unknown AdV CRS {s!r}", fix="give the CRS with crs='EPSG:…'")
            vs = [_ADV_VERTICAL[p] for p in parts[1:] if p in _ADV_VERTICAL]
            unknown = tuple(f"{p} (unknown AdV height system)" for p in parts[1:] if p not in _ADV_VERTICAL)
            crs, dropped = _compound([h] + vs[:1])
            return Srs(crs, False, dropped + unknown)
        if codes and ("epsg" in low):
            crs, dropped = _compound(codes)
            long_form = low.startswith("urn:") or low.startswith("http")
            return Srs(crs, long_form and _lat_first(crs), dropped)
        crs = pyproj.CRS.from_user_input(s)
        return Srs(crs, False)
    except CRSError:
        raise
    except Exception as exc:  # pyproj raises several types
        raise CRSError(
            None, f"unknown CRS {s!r} ({exc})", fix="give the CRS explicitly, e.g. crs='EPSG:25832'"
        ) from None


def as_crs(value, path=None, name: str = "crs"):
    """The one coercion of a CRS given by a user or a file: None -> None, a
    ``pyproj.CRS`` as it is, anything else (``"EPSG:25832"``, an srsName, a URN,
    WKT, ``"25832+7837"`` strings pyproj reads) through :func:`parse_srs`, with one
    warning per name for a compound part that had to be dropped.

    Raises CRSError naming ``path`` and the parameter ``name``.
    """
    if value is None or isinstance(value, pyproj.CRS):
        return value
    try:
        srs = parse_srs(str(value))
    except CRSError as exc:
        raise CRSError(path, f"{name}={value!r}: {exc.what}", fix=exc.fix) from None
    warn_dropped(path, str(value), srs)
    return srs.crs


_WARNED: set = set()


def warn_dropped(path, name: str, srs: Srs) -> None:
    """Log once per (file, srsName) which components of a compound name were left out."""
    if not srs.dropped or (str(path), name) in _WARNED:
        return
    _WARNED.add((str(path), name))
    log.warning(
        "%s: srsName %r: %s left out; read in %s with Z as given", path, name, ", ".join(srs.dropped), srs.crs.name
    )


def _lat_first(crs: pyproj.CRS) -> bool:
    """True when the CRS's first axis (authority order) is latitude / north."""
    h = horizontal(crs)
    if not h.is_geographic:
        return False
    ax = h.axis_info
    return bool(ax) and ax[0].direction.lower() == "north"


def horizontal(crs: pyproj.CRS) -> pyproj.CRS:
    """The horizontal component of a (possibly compound) CRS."""
    if crs.is_compound:
        return crs.sub_crs_list[0]
    return crs


def vertical(crs: pyproj.CRS):
    """The vertical component of a compound CRS, or None."""
    if crs.is_compound and len(crs.sub_crs_list) > 1:
        return crs.sub_crs_list[1]
    return None


def is_geographic(crs) -> bool:
    """True for a geographic CRS (or a compound one with a geographic horizontal part);
    known by CRS definition text (``srs``) once asked: ``sub_crs_list`` builds new
    CRS objects on every call, and readers ask once per building."""
    if crs is None:
        return False
    got = _GEOGRAPHIC.get(crs.srs)
    if got is None:
        got = _GEOGRAPHIC[crs.srs] = bool(horizontal(crs).is_geographic)
    return got


_GEOGRAPHIC: dict = {}


def epsg_label(crs) -> dict | None:
    """``{"epsg": "25833" or "25833+5783", "name": ...}`` for reports, or None."""
    if crs is None:
        return None
    code = crs.to_epsg()
    if code is not None:
        code = str(code)
    elif crs.is_compound:
        codes = [c.to_epsg() for c in crs.sub_crs_list]
        code = "+".join(str(c) for c in codes) if all(codes) else None
    elif len(crs.axis_info) == 3:
        # a projected CRS made 3D (ellipsoidal heights) has no code of its own:
        # name it by its horizontal code, as CityGML files do with srsDimension 3
        code2 = crs.to_2d().to_epsg()
        code = None if code2 is None else str(code2)
    return {"epsg": code, "name": crs.name}


def same_crs(a, b) -> bool:
    """``a == b`` for two pyproj CRSs (or None), with the cheap answers first: the same
    object, or the same definition text (``srs``: a run's buildings carry equal CRS
    objects, one per chunk unpickled, whose comparison in PROJ takes tens of µs)."""
    if a is b:
        return True
    if a is None or b is None:
        return False
    if a.srs == b.srs:
        return True
    return a == b


def gis_crs(crs):
    """The CRS to write into a GIS layer (GeoPackage, GeoJSON, FlatGeobuf) for ``crs``.

    Layers carry heights as Z, so a CRS that GDAL cannot export (a projected CRS
    made 3D for ellipsoidal heights, as Collada / KML placement produces, has no
    WKT1 form and no EPSG code) is replaced by its horizontal part with an EPSG
    code; a CRS with an EPSG code, or a compound of EPSG codes, is kept. None
    stays None.
    """
    if crs is None:
        return None
    if crs.to_epsg() is not None:
        return crs
    if crs.is_compound and all(c.to_epsg() is not None for c in crs.sub_crs_list):
        return crs
    for cand in ([horizontal(crs)] if crs.is_compound else []) + [crs]:
        try:
            c2 = cand.to_2d()
        except Exception:  # pragma: no cover - CRS without a 2D form
            continue
        code = c2.to_epsg()
        if code is not None:
            return pyproj.CRS.from_epsg(code)
    return crs


#: PROJ data directories of the system (where Debian's proj-data and QGIS keep
#: their grids); added to pyproj's search path so that the command line finds
#: the same datum-shift grids as QGIS. ``CITYMESH_SYSTEM_PROJ_GRIDS=0`` turns it off.
SYSTEM_PROJ_DIRS = ("/usr/share/proj", "/usr/local/share/proj")
_grids_added = False
_WARNED_GRIDS: set = set()


def _add_system_grids() -> None:
    global _grids_added
    if _grids_added:
        return
    _grids_added = True
    if os.environ.get("CITYMESH_SYSTEM_PROJ_GRIDS", "1") == "0":
        return
    own = [os.path.realpath(d) for d in pyproj.datadir.get_data_dir().split(os.pathsep)]
    for d in SYSTEM_PROJ_DIRS:
        if os.path.isdir(d) and os.path.realpath(d) not in own:
            pyproj.datadir.append_data_dir(d)
            log.debug("PROJ grids are also looked up in %s", d)


def _missing_grid_note(group, src, dst) -> str | None:
    """What to tell the user when the best transformation's grids are not installed."""
    if group.best_available or not group.unavailable_operations:
        return None
    op = group.unavailable_operations[0]
    grids = [g.short_name for g in op.grids if not g.available]
    used = group.transformers[0].description if group.transformers else "none"
    acc = group.transformers[0].accuracy if group.transformers else -1
    return (
        f"{src.name} -> {dst.name}: the most accurate transformation needs the grid(s) "
        f"{', '.join(grids) or op.name}, which are not installed; using '{used}'"
        f"{f' (accuracy {acc} m)' if acc and acc > 0 else ''}. Get them with `pyproj sync --file "
        f"{grids[0] if grids else 'NAME'}` (or PROJ_NETWORK=ON, or the system PROJ data directory: "
        f"Debian's proj-data package in /usr/share/proj)"
    )


@lru_cache(maxsize=64)
def _transformer(src_wkt: str, dst_wkt: str) -> pyproj.Transformer:
    _add_system_grids()
    src, dst = pyproj.CRS(src_wkt), pyproj.CRS(dst_wkt)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # pyproj's own "best transformation" warning
        group = TransformerGroup(src, dst, always_xy=True)
    note = _missing_grid_note(group, src, dst)
    if note and note not in _WARNED_GRIDS:
        _WARNED_GRIDS.add(note)
        log.warning("%s", note)
    # from_crs, not the group's first: PROJ then picks per point among the
    # operations by their area of use (as QGIS does), e.g. a regional grid
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return pyproj.Transformer.from_crs(src, dst, always_xy=True)


def transformer(src: pyproj.CRS, dst: pyproj.CRS) -> pyproj.Transformer:
    """One cached Transformer per CRS pair, ``always_xy=True``."""
    return _transformer(src.to_wkt(), dst.to_wkt())


def transform(points: np.ndarray, src: pyproj.CRS, dst: pyproj.CRS) -> np.ndarray:
    """Transform (N, 3) points (x, y, z in always_xy order), vectorized; new array."""
    p = np.asarray(points, dtype=np.float64)
    if src == dst or len(p) == 0:
        return p.copy()
    x, y, z = transformer(src, dst).transform(p[:, 0], p[:, 1], p[:, 2])
    out = np.stack([np.asarray(x), np.asarray(y), np.asarray(z)], axis=1)
    if not np.isfinite(out).all():
        raise CRSError(
            None,
            f"transform from {src.name} to {dst.name} gave non-finite coordinates",
            fix="check the CRS and the axis order of the input",
        )
    return out


@lru_cache(maxsize=256)
def _utm_for(datum_src_wkt: str, lon: float, lat: float) -> pyproj.CRS:
    src = pyproj.CRS(datum_src_wkt)
    aoi = AreaOfInterest(lon, lat, lon, lat)
    # UTM CRSs are named "<geographic CRS name> / UTM zone NN": try the source's name
    for d in (src.name, "WGS 84"):
        try:
            info = query_utm_crs_info(datum_name=d, area_of_interest=aoi)
        except Exception:  # unknown datum name in the database
            info = []
        if info:
            return pyproj.CRS.from_authority(info[0].auth_name, info[0].code)
    zone = int((lon + 180) // 6) + 1
    return pyproj.CRS.from_epsg((32600 if lat >= 0 else 32700) + zone)


def metric_crs_for(crs: pyproj.CRS, lon: float, lat: float) -> pyproj.CRS:
    """The local UTM CRS (same datum where the database has one) for a geographic CRS.

    A compound source keeps its vertical CRS; a 3D geographic source (ellipsoidal
    heights) gives a 3D UTM CRS, so heights pass through unchanged.
    """
    h = horizontal(crs)
    utm = _utm_for(h.to_wkt(), round(float(lon), 1), round(float(lat), 1))
    v = vertical(crs)
    if v is not None:
        return CompoundCRS(name=f"{utm.name} + {v.name}", components=[utm, v])
    if len(h.axis_info) == 3:
        return utm.to_3d()
    return utm


def to_metric(points: np.ndarray, crs, target_crs=None):
    """Real coordinates in a metric CRS.

    Parameters
    ----------
    points : (N, 3) float64 in ``crs`` (always_xy order)
    crs : pyproj.CRS | None
    target_crs : pyproj.CRS | str | None, the CRS wanted (any metric CRS); default:
        ``crs`` itself when metric, the local UTM zone when geographic.

    Returns
    -------
    points : (N, 3) float64, crs : pyproj.CRS | None (the one the points are now in)
    """
    if crs is None:
        return np.asarray(points, dtype=np.float64), None
    if target_crs is not None:
        dst = as_crs(target_crs, name="target_crs")
        if horizontal(dst).is_geographic:
            raise CRSError(
                None,
                f"target_crs {dst.name} is geographic",
                fix="segmentation needs a metric CRS; give a projected one, e.g. a UTM zone",
            )
        return transform(points, crs, dst), dst
    if not is_geographic(crs):
        return np.asarray(points, dtype=np.float64), crs
    p = np.asarray(points, dtype=np.float64)
    lon, lat = np.nanmean(p[:, 0]), np.nanmean(p[:, 1])
    dst = metric_crs_for(crs, lon, lat)
    log.info("geographic %s converted to %s", crs.name, dst.name)
    return transform(p, crs, dst), dst


class MetricChoice:
    """The metric CRS the meshes of one file are built in, chosen once per file.

    ``target_crs`` when given; else a metric file CRS as it is; else (a
    geographic CRS) the local UTM zone of the first building converted, kept for
    every later building of the file so that one file is one metric frame.
    Used by the CityGML and CityJSON readers.
    """

    def __init__(self, target_crs=None):
        self.target = as_crs(target_crs, name="target_crs")
        self.chosen = None

    def convert(self, points: np.ndarray, crs):
        """``(points, metric_crs)``: (N, 3) float64 in the file's ``crs`` -> in the metric CRS."""
        if crs is None or (self.target is None and not is_geographic(crs)):
            return points, crs
        out, metric = to_metric(points, crs, self.target if self.target is not None else self.chosen)
        if self.target is None:
            self.chosen = metric
        return out, metric


def enu_frame(lon: float, lat: float) -> np.ndarray:
    """(3, 3) rows = east, north, up unit vectors in ECEF at (lon, lat) degrees."""
    lo, la = np.radians(lon), np.radians(lat)
    e = [-np.sin(lo), np.cos(lo), 0.0]
    n = [-np.sin(la) * np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la)]
    u = [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)]
    return np.array([e, n, u])


_WGS84_3D = pyproj.CRS.from_epsg(4979)
_ECEF = pyproj.CRS.from_epsg(4978)


def enu_to_crs(points_enu: np.ndarray, lon: float, lat: float, alt: float, dst=None):
    """Place local east-north-up points (metres) at a WGS84 point and express them in ``dst``.

    Parameters
    ----------
    points_enu : (N, 3) float64 metres east, north, up of the anchor
    lon, lat : degrees WGS84; alt : metres (ellipsoidal)
    dst : pyproj.CRS | None; default the local UTM zone (3D, WGS84)

    Returns (N, 3) float64 in ``dst`` and ``dst``.
    """
    if dst is None:
        dst = metric_crs_for(_WGS84_3D, lon, lat)
    ox, oy, oz = transformer(_WGS84_3D, _ECEF).transform(lon, lat, alt)
    ecef = np.asarray(points_enu, np.float64) @ enu_frame(lon, lat) + np.array([ox, oy, oz])
    return transform(ecef, _ECEF, dst), dst


def crs_to_enu(points: np.ndarray, crs, lon: float, lat: float, alt: float) -> np.ndarray:
    """Inverse of ``enu_to_crs``: (N, 3) points in ``crs`` to metres east, north, up.

    Parameters
    ----------
    points : (N, 3) float64 real coordinates in ``crs`` (always_xy order)
    crs : pyproj.CRS, metric or geographic; a 2D CRS is taken as 3D with
          ellipsoidal heights, and a compound CRS's heights are taken as
          ellipsoidal too (as the readers here label them), so that
          ``crs_to_enu(enu_to_crs(p, ...)) == p``
    lon, lat : degrees WGS84; alt : metres (ellipsoidal) of the anchor

    Returns (N, 3) float64 east, north, up of the anchor, metres.
    """
    src = horizontal(crs)
    if len(src.axis_info) < 3:
        src = src.to_3d()
    ecef = transform(np.asarray(points, np.float64), src, _ECEF)
    ox, oy, oz = transformer(_WGS84_3D, _ECEF).transform(lon, lat, alt)
    return (ecef - np.array([ox, oy, oz])) @ enu_frame(lon, lat).T
