"""KML / KMZ reader: COLLADA models placed on the globe by ``<Placemark><Model>``.

Every ``<Model>`` (in a ``<Placemark>``, also inside ``<MultiGeometry>``) is one
building: its ``<Link><href>`` .dae (relative to the KML file, or a member of the
KMZ archive; see ``kml_files``) is read whole with the COLLADA reader's
internals (``collada.model.load_model``: node transforms, ``<unit meter>`` and
``<up_axis>`` applied, giving metres, Z up), then

1. ``<Scale>`` x, y, z multiplies the model's axes;
2. ``<Orientation>`` rotates it. The KML reference defines heading as a rotation
   about z (the local vertical), 0 = north, positive clockwise seen from above,
   i.e. from north toward east; tilt about x and roll about y, "positive
   clockwise" too, read here the same way (clockwise seen from the positive end
   of the axis). They are applied in the order roll (y), tilt (x), heading (z):
   ``p' = Rz(-heading) @ Rx(-tilt) @ Ry(-roll) @ (scale * p)`` with ``R(a)`` the
   counter-clockwise rotation by ``a``. Only heading occurs in the data this was
   checked against; the signs of tilt and roll follow the reference's wording;
3. ``<Location>`` (longitude, latitude, altitude) places the model's origin with a
   topocentric east-north-up frame (``georef.enu_to_crs``) in the local UTM zone.

Heights: ``<altitudeMode>absolute</altitudeMode>`` altitudes are above sea level;
the output CRS is then the UTM zone + EGM96 height (EPSG:5773) and z is
``altitude + up`` (the ENU frame is anchored at that height taken as ellipsoidal:
the error this makes in the horizontal is ~1e-5 relative, far below a
millimetre for a building). ``relativeToGround`` / ``clampToGround`` altitudes
are above the terrain, which is not known here: z is ``altitude + up`` in the 3D
UTM CRS (ellipsoidal heights) and ``attributes["height_reference"]`` says it is
relative to the ground. One CRS serves the whole file (the first model's zone
and height kind); every building records its own ``altitude_mode``.

``<NetworkLink>`` to local .kml / .kmz files (relative paths, Windows
backslashes accepted) are followed, depth first, each file once (3DCityDB tiled
exports: ``Railway_Scene_LoD3.kml`` -> ``Tiles/0/0/..._collada.kml``);
``follow_network_links=False`` leaves them all alone.

Linked files are read only from inside the input's folder or its KMZ archive,
never from the network, and KMZ members only up to a size: the rules and the
limits (``KMZ_MAX_MEMBER_MB``, ``KMZ_MAX_EXPANSION_RATIO``) are in ``kml_files``.
Chains of ``<NetworkLink>`` are walked without recursion, so their depth is not
limited.

Models whose .dae is inside but missing: ``missing="raise"`` (default) raises
InputError before any building is produced, naming the first missing href and
how many are missing; ``missing="skip"`` logs them, lists them in
``meta["missing"]`` and reads the others.

Building id: the Placemark's ``id``, else its ``<name>``, else ``<kml stem>/<index>``
(made unique with a ``/<k>`` suffix).
"""

from __future__ import annotations

import logging
import os
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import pyproj
from lxml import etree
from pyproj.crs import CompoundCRS

from .. import georef
from ..errors import InputError
from . import register_reader
from .collada.model import load_model
from .collada.reader import _unique_ids, build_mesh
from .kml_files import (
    _MB,  # noqa: F401
    KMZ_MAX_EXPANSION_RATIO,
    KMZ_MAX_MEMBER_MB,
    _Files,
    _Loc,
    _root_kml,
)
from .xmlsafe import PARSER_OPTIONS, _local, _ns, check_doctype, check_prolog, doctype_error, is_entity_error

log = logging.getLogger(__name__)

_WGS84_3D = pyproj.CRS.from_epsg(4979)
_EGM96_HEIGHT = 5773
_KML_VERSIONS = {
    "http://www.opengis.net/kml/2.2": "2.2",
    "http://earth.google.com/kml/2.2": "2.2",
    "http://earth.google.com/kml/2.1": "2.1",
    "http://earth.google.com/kml/2.0": "2.0",
}


# ----------------------------------------------------------------- parsing
def _parse_kml(data: bytes, label):
    if not data or data.isspace():
        raise InputError(label, "the file is empty")
    check_prolog(data[: 1 << 20], label)
    try:
        root = etree.fromstring(data, etree.XMLParser(**PARSER_OPTIONS))
    except etree.XMLSyntaxError as exc:
        if is_entity_error(str(exc)):
            raise doctype_error(label) from None
        raise InputError(
            label,
            f"not well-formed XML ({exc})",
            where=f"line {exc.lineno}" if exc.lineno else None,
            fix="the file may be truncated; check that it is KML",
        ) from None
    check_doctype(root, label)
    if _local(root.tag) != "kml":
        raise InputError(
            label, f"the root element is <{_local(root.tag)}>, not <kml>", fix="this is not a KML document"
        )
    return root


def _child(el, name):
    for ch in el:
        if _local(ch.tag) == name:
            return ch
    return None


def _num(el, name, default, label, where):
    ch = _child(el, name) if el is not None else None
    if ch is None or ch.text is None or not ch.text.strip():
        return default
    try:
        v = float(ch.text)
    except ValueError:
        raise InputError(label, f"<{name}>{ch.text.strip()}</{name}> is not a number", where=where) from None
    if not np.isfinite(v):
        raise InputError(label, f"<{name}> is not finite", where=where)
    return v


@dataclass
class _Placement:
    """One ``<Model>``: where its .dae is and how it is placed."""

    id: str | None
    href: str
    loc: _Loc
    kml: str
    where: str
    lon: float
    lat: float
    alt: float
    altitude_mode: str
    heading: float
    tilt: float
    roll: float
    scale: np.ndarray


def _href(el):
    for name in ("Link", "Url"):
        link = _child(el, name)
        if link is not None:
            h = _child(link, "href")
            if h is not None and h.text and h.text.strip():
                return h.text.strip()
    return None


def _collect(files: _Files, start: _Loc, follow: bool) -> tuple:
    """The _Placements of a KML file and of the local KML files it links, in document order.

    Depth first without recursion (a chain of links cannot exhaust the stack);
    every file is read once. Returns (placements, KML version of ``start``).
    """
    out: list = []
    visited = {start}
    root = _parse_kml(files.read(start), start.label)
    ns = _ns(root)
    version = _KML_VERSIONS.get(ns, "2.2" if not ns else None)
    stack = [(start, root.iter(etree.Element))]
    while stack:
        loc, elements = stack[-1]
        el = next(elements, None)
        if el is None:
            stack.pop()
            continue
        name = _local(el.tag)
        if name == "Model":
            out.append(_placement(files, loc, el))
        elif name == "NetworkLink" and follow:
            href = _href(el)
            if not href:
                continue
            where = f"line {el.sourceline}"
            target = files.resolve(loc, href, "<NetworkLink>", where)
            if not files.exists(target):
                raise InputError(
                    loc.label,
                    f"<NetworkLink> href {href!r} names a file that does not exist ({target.label})",
                    where=where,
                )
            if target.path.lower().endswith(".kmz") and not target.zip:
                target = _root_kml(files, target.path)
            if target in visited:
                continue
            visited.add(target)
            stack.append((target, _parse_kml(files.read(target), target.label).iter(etree.Element)))
    return out, version


def _placement(files: _Files, loc: _Loc, model) -> _Placement:
    pm = model.getparent()
    while pm is not None and _local(pm.tag) != "Placemark":
        pm = pm.getparent()
    pid = pname = None
    if pm is not None:
        pid = pm.get("id")
        n = _child(pm, "name")
        pname = n.text.strip() if n is not None and n.text and n.text.strip() else None
    where = f"<Model> of Placemark {pid or pname or '?'} (line {model.sourceline})"
    label = loc.label
    href = _href(model)
    if href is None:
        raise InputError(label, "<Model> has no <Link><href> to a .dae", where=where)
    target = files.resolve(loc, href, "<Model>", where)
    location = _child(model, "Location")
    if location is None:
        raise InputError(
            label, "<Model> has no <Location>", where=where, fix="a KML model needs <Location><longitude>/<latitude>"
        )
    lon = _num(location, "longitude", None, label, where)
    lat = _num(location, "latitude", None, label, where)
    if lon is None or lat is None:
        raise InputError(label, "<Location> lacks <longitude> or <latitude>", where=where)
    if not (-180 <= lon <= 180 and -90 <= lat <= 90):
        raise InputError(label, f"<Location> longitude {lon} / latitude {lat} out of range", where=where)
    alt = _num(location, "altitude", 0.0, label, where)
    mode_el = _child(model, "altitudeMode")  # kml: or gx: (same local name)
    mode = mode_el.text.strip() if mode_el is not None and mode_el.text else "clampToGround"
    orient = _child(model, "Orientation")
    scale_el = _child(model, "Scale")
    scale = np.array([_num(scale_el, k, 1.0, label, where) for k in ("x", "y", "z")])
    return _Placement(
        id=pid or pname,
        href=href,
        loc=target,
        kml=label,
        where=where,
        lon=lon,
        lat=lat,
        alt=alt,
        altitude_mode=mode,
        heading=_num(orient, "heading", 0.0, label, where),
        tilt=_num(orient, "tilt", 0.0, label, where),
        roll=_num(orient, "roll", 0.0, label, where),
        scale=scale,
    )


# --------------------------------------------------------------- placement
def _rot(axis: int, deg: float) -> np.ndarray:
    """(3, 3) counter-clockwise rotation by ``deg`` about axis 0 (x), 1 (y) or 2 (z)."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def orientation_matrix(heading: float, tilt: float, roll: float) -> np.ndarray:
    """(3, 3) rotation of a KML ``<Orientation>`` (degrees): ``Rz(-h) @ Rx(-t) @ Ry(-r)``."""
    return _rot(2, -heading) @ _rot(0, -tilt) @ _rot(1, -roll)


def model_to_enu(points: np.ndarray, scale, heading: float, tilt: float, roll: float) -> np.ndarray:
    """(N, 3) model-frame metres (Z up) to east-north-up metres about the Location."""
    return (np.asarray(points, np.float64) * np.asarray(scale, np.float64)) @ orientation_matrix(heading, tilt, roll).T


def _file_crs(p: _Placement):
    utm3d = georef.metric_crs_for(_WGS84_3D, p.lon, p.lat)
    if p.altitude_mode == "absolute":
        h = georef.horizontal(utm3d)
        utm2d = pyproj.CRS.from_epsg(h.to_epsg()) if h.to_epsg() else h.to_2d()
        vert = pyproj.CRS.from_epsg(_EGM96_HEIGHT)
        return utm3d, CompoundCRS(name=f"{utm2d.name} + {vert.name}", components=[utm2d, vert])
    return utm3d, utm3d


@register_reader("KML", ".kml", ".kmz")
def read_kml(
    path,
    meta: dict,
    *,
    missing: str = "raise",
    follow_network_links: bool = True,
    truth_from_material: bool = True,
    link_root=None,
    max_member_mb: float = KMZ_MAX_MEMBER_MB,
    max_expansion_ratio: float = KMZ_MAX_EXPANSION_RATIO,
):
    """Yield one BuildingMesh per KML ``<Model>`` (see the module docstring).

    Parameters
    ----------
    path : .kml or .kmz
    meta : filled with ``format``, ``version`` ("2.2"), ``crs``, ``n_models``, ``missing``
    missing : "raise" | "skip", what to do about models whose .dae does not exist
        (inside the folder; links that leave it are always refused)
    follow_network_links : read the local KML files ``<NetworkLink>`` points at
    link_root : folder that every linked file must be in (default: the input's folder)
    max_member_mb : MB (2**20 bytes) a KMZ member may expand to (default ``KMZ_MAX_MEMBER_MB``)
    max_expansion_ratio : times its compressed size a KMZ member may expand to
        (default ``KMZ_MAX_EXPANSION_RATIO``; not checked up to ``KMZ_RATIO_FREE_MB``)

    Yields
    ------
    BuildingMesh in the local UTM zone (metres), ``crs`` set.
    """
    if missing not in ("raise", "skip"):
        raise ValueError(f"missing={missing!r}: choose 'raise' or 'skip'")
    for name, v in (("max_member_mb", max_member_mb), ("max_expansion_ratio", max_expansion_ratio)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            raise ValueError(f"{name}={v!r}: give a positive number")
    path = os.path.abspath(str(path))
    root = os.path.dirname(path) if link_root is None else os.path.abspath(os.fspath(link_root))
    if link_root is not None and not os.path.isdir(root):
        raise ValueError(f"link_root={str(link_root)!r} is not a folder")
    files = _Files(root, max_member=int(max_member_mb * _MB), max_ratio=float(max_expansion_ratio))
    try:
        start = _root_kml(files, path)
        placements, version = _collect(files, start, follow_network_links)
        meta["version"] = version
        meta["n_models"] = len(placements)
        absent = [p for p in placements if not files.exists(p.loc)]
        meta["missing"] = [p.href for p in absent]
        if absent:
            first = absent[0]
            msg = (
                f"{len(absent)} of {len(placements)} models link to a .dae that is missing; "
                f"the first: href {first.href!r} ({first.loc.label})"
            )
            if missing == "raise":
                raise InputError(
                    first.kml,
                    msg,
                    where=first.where,
                    fix="put the .dae files where the hrefs point, or read with missing='skip' (--skip-missing)",
                )
            log.warning("%s: %s; those are skipped", path, msg)
        gone = {id(p) for p in absent}
        todo = [p for p in placements if id(p) not in gone]
        if not placements:
            log.warning("%s: no <Model> placemarks; nothing to read", path)
            meta["crs"] = None
            return
        if not todo:
            meta["crs"] = None
            return
        place_crs, crs = _file_crs(todo[0])
        meta["crs"] = crs
        stem = os.path.splitext(os.path.basename(path))[0]
        index = {id(p): i for i, p in enumerate(placements)}
        ids = _unique_ids([p.id or f"{stem}/{index[id(p)]}" for p in todo])
        cache: OrderedDict = OrderedDict()
        for p, bid in zip(todo, ids):
            if p.loc not in cache:
                cache[p.loc] = load_model(files.read(p.loc), p.loc.label)
                if len(cache) > 4:
                    cache.popitem(last=False)
            model = cache[p.loc]
            if model.geographic_location is not None:
                log.info(
                    "%s: the <geographic_location> of %s is ignored; the KML <Location> places it", path, p.loc.label
                )
            part = model.merged(bid)
            if part.n_polygons == 0:
                log.warning("%s: model %s (%s) has no polygons; skipped", path, bid, p.href)
                continue
            enu = model_to_enu(part.points, p.scale, p.heading, p.tilt, p.roll)
            pts, _ = georef.enu_to_crs(enu, p.lon, p.lat, p.alt, dst=place_crs)
            attrs = {
                "format": "KML",
                "version": meta["version"],
                "source_path": os.path.abspath(path),
                "kml": p.kml,
                "href": p.href,
                "dae": p.loc.label,
                "collada_version": model.version,
                "unit_meter": model.unit_meter,
                "up_axis": model.up_axis,
                "georef": "kml_location",
                "location": (p.lon, p.lat, p.alt),
                "altitude_mode": p.altitude_mode,
                "orientation": (p.heading, p.tilt, p.roll),
                "scale": tuple(p.scale.tolist()),
                "height_reference": (
                    "sea level (EGM96)"
                    if p.altitude_mode == "absolute"
                    else f"{p.altitude_mode}: relative to the terrain, not applied"
                ),
            }
            yield build_mesh(part, pts, crs=crs, attributes=attrs, truth_from_material=truth_from_material)
    finally:
        files.close()
