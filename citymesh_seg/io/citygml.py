"""CityGML 1.0 / 2.0 / 3.0 reader (streaming) and CityGML 2.0 writer.

Reading
-------
The file is parsed with ``lxml.etree.iterparse``; every top-level member of the
CityModel is processed when its end tag arrives and then cleared, so memory
follows the largest building, not the file. Every Building and BuildingPart
becomes one ``BuildingMesh`` (a part's ``attributes["parent"]`` names its
building); BuildingInstallations and openings (Window, Door) join their owner.

Geometry comes from the ``lodN...`` properties (``lodNSolid``, ``lodNMultiSurface``,
``lodNGeometry``, ``lod0FootPrint`` / ``lod0RoofEdge``) of the building and of its
thematic boundary surfaces. Surfaces: gml:Polygon (interior rings kept),
gml:Surface / PolygonPatch, Triangle / TriangulatedSurface, Rectangle, through
CompositeSurface, Shell, Solid, MultiSurface, OrientableSurface; coordinates in
``posList``, ``pos`` or ``coordinates`` (and GML 2 ``coord``). ``xlink:href`` is
resolved inside the top-level member; a polygon reached twice (from a Solid and
from a thematic surface) is counted once. The thematic surface that physically
contains a polygon gives its ``truth`` label. Interior objects (rooms,
furniture, interior installations) are left out: they are not the building's
outer shell.

LoD: per building, the highest LoD that has surfaces, or ``lod=N``.

CRS: ``srsName`` on the geometry, an ancestor, the building's or the file's
Envelope, or ``crs=`` given by the caller; local engineering CRSs defined in the
file (``#local-CRS-1`` with an ``anchorDefinition``) are resolved to their anchor
CRS by translation. Geographic CRSs are read in the axis order their name implies
and converted to the local UTM zone (or ``target_crs``); the file's CRS is kept as
``source_crs``.
"""
from __future__ import annotations

import logging
import os
import re
from xml.sax.saxutils import quoteattr

import numpy as np
import pyproj
from lxml import etree

from .. import georef
from ..errors import CRSError, GeometryError, InputError, NotACityModelError
from ..mesh import BuildingMesh
from ..polygons import SourcePolygon, open_ring
from . import register_reader, register_writer
from .results import as_meshes
from .xmlsafe import PARSER_OPTIONS, open_xml

log = logging.getLogger(__name__)

XLINK_HREF = "{http://www.w3.org/1999/xlink}href"
GML_IDS = ("{http://www.opengis.net/gml}id", "{http://www.opengis.net/gml/3.2}id")
_VERSION_NS = re.compile(r"http://www\.opengis\.net/citygml/(?:[a-z]+/)?(\d\.\d)")
_LOD_PROP = re.compile(r"^lod([0-4])(Solid|MultiSolid|MultiSurface|Geometry|FootPrint|RoofEdge|CompositeSurface)$")

OWNERS = {"Building", "BuildingPart"}
THEMATIC = {"RoofSurface", "WallSurface", "GroundSurface", "ClosureSurface", "OuterCeilingSurface",
            "OuterFloorSurface", "Window", "Door", "InteriorWallSurface", "CeilingSurface",
            "FloorSurface"}
INTERIOR = {"interiorRoom", "Room", "interiorFurniture", "BuildingFurniture", "IntBuildingInstallation",
            "interiorBuildingInstallation", "roomInstallation", "buildingRoom", "buildingFurniture",
            "BuildingRoom", "buildingSubdivision", "Storey", "BuildingUnit"}
SURFACES = {"Polygon", "PolygonPatch", "Triangle", "Rectangle"}


def _local(tag) -> str:
    return tag.rpartition("}")[2] if isinstance(tag, str) else ""


def _gml_id(el):
    for a in GML_IDS:
        v = el.get(a)
        if v is not None:
            return v
    return None


def _where(el) -> str:
    """'Polygon 'P1' (line 42)', or 'LinearRing in Polygon 'P1' (line 42)' for an element without id."""
    gid = _gml_id(el)
    name = _local(el.tag)
    if gid:
        return f"{name} '{gid}' (line {el.sourceline})"
    anc = el.getparent()
    while anc is not None and _gml_id(anc) is None:
        anc = anc.getparent()
    inside = f" in {_local(anc.tag)} '{_gml_id(anc)}'" if anc is not None else ""
    return f"{name}{inside} (line {el.sourceline})"


class _File:
    """What the reader knows about the file as a whole."""

    def __init__(self, path, options):
        self.path = path
        self.lod = options.get("lod")
        self.crs_override = options.get("crs")
        self.target_crs = options.get("target_crs")
        self.srs_name = None          # file Envelope's srsName
        self.srs_dim = None
        self.local_crs: dict[str, tuple[str, np.ndarray]] = {}  # id -> (anchor srsName, offset)
        self.metric_crs = None        # chosen once for geographic input
        self.version = None


@register_reader("CityGML", ".gml", ".citygml", ".xml", ".gml.gz", ".citygml.gz", ".xml.gz")
def read_citygml(path, meta: dict, lod=None, crs=None, target_crs=None, **_ignored):
    """Yield one BuildingMesh per Building / BuildingPart of a CityGML file.

    Parameters
    ----------
    path : str, .gml / .citygml / .xml, optionally gzip-compressed
    meta : dict filled with ``version`` and ``crs`` (the file's CRS)
    lod : int | None, the LoD to read (default: the highest one each building has)
    crs : str | pyproj.CRS | None, use this CRS instead of the file's srsName
    target_crs : metric CRS to convert coordinates to (default: the file's CRS,
        or the local UTM zone for a geographic CRS)
    """
    st = _File(path, {"lod": lod, "crs": crs, "target_crs": target_crs})
    if lod is not None and not (isinstance(lod, (int, np.integer)) and 0 <= int(lod) <= 4):
        raise InputError(path, f"lod={lod!r} is not a CityGML LoD", fix="use 0, 1, 2, 3 or 4")
    f = open_xml(path)
    try:
        ctx = etree.iterparse(f, events=("start", "end"), **PARSER_OPTIONS)
        depth = 0
        root = None
        try:
            for event, el in ctx:
                if event == "start":
                    depth += 1
                    if root is None:
                        root = el
                        _check_root(st, el)
                        meta["version"] = st.version
                    elif st.version is None:
                        m = _VERSION_NS.match(etree.QName(el).namespace or "")
                        if m:
                            st.version = meta["version"] = m.group(1)
                    continue
                depth -= 1
                if depth != 1:
                    continue
                name = _local(el.tag)
                if name == "boundedBy" and st.srs_name is None:
                    env = next(el.iterchildren(), None)
                    if env is not None:
                        st.srs_name = env.get("srsName")
                        st.srs_dim = env.get("srsDimension")
                        if st.srs_name and not st.srs_name.startswith("#") and meta.get("crs") is None:
                            meta["crs"] = _srs(st, st.srs_name, env).crs
                elif name in ("engineeringCRS", "EngineeringCRS", "metaDataProperty"):
                    _read_local_crs(st, el)
                else:
                    for b in _top_buildings(el):
                        for mesh in _read_building(st, b):
                            if meta.get("crs") is None:
                                meta["crs"] = mesh.source_crs
                            yield mesh
                el.clear()
                while el.getprevious() is not None:
                    del root[0]
        except etree.XMLSyntaxError as exc:
            line = exc.position[0] if exc.position else getattr(exc, "lineno", None)
            raise InputError(path, f"not well-formed XML: {exc.msg}", where=f"line {line}",
                             fix="the file may be truncated or not XML") from None
        if root is None:
            raise InputError(path, "empty document", fix="the file is not XML")
    finally:
        f.close()


def _check_root(st: _File, root):
    name = _local(root.tag)
    ns = etree.QName(root).namespace or ""
    if name not in {"CityModel", *OWNERS}:
        raise NotACityModelError(st.path, f"unknown root element <{root.tag}>",
                         where=f"line {root.sourceline}",
                         fix="a CityGML file has a core:CityModel root")
    m = _VERSION_NS.match(ns)
    st.version = m.group(1) if m else None
    if st.version is None:
        for uri in (root.nsmap or {}).values():
            m = _VERSION_NS.match(uri or "")
            if m:
                st.version = m.group(1)
                break


def _read_local_crs(st: _File, el):
    """Record local EngineeringCRS definitions: id -> (anchor CRS name, anchor offset)."""
    for crs_el in el.iter("{*}EngineeringCRS"):
        cid = _gml_id(crs_el)
        anchor = next(crs_el.iter("{*}anchorDefinition", "{*}anchorPoint"), None)
        if cid is None or anchor is None:
            continue
        try:
            off = np.array((anchor.text or "").split(), dtype=np.float64)
        except ValueError:
            raise GeometryError(st.path, f"anchor of local CRS {cid!r} is not numbers",
                                where=_where(anchor)) from None
        if len(off) < 2:
            continue
        off = np.r_[off, np.zeros(3 - len(off))][:3]
        st.local_crs[cid] = (anchor.get("codeSpace") or "", off)


def _top_buildings(member):
    if _local(member.tag) in OWNERS:
        yield member
        return
    for el in member.iter("{*}Building"):
        anc = el.getparent()
        nested = False
        while anc is not None and anc is not member:
            if _local(anc.tag) in OWNERS:
                nested = True
                break
            anc = anc.getparent()
        if not nested:
            yield el


def _srs(st: _File, name: str, el) -> georef.Srs:
    try:
        srs = georef.parse_srs(name)
    except CRSError as exc:
        raise CRSError(st.path, exc.what, where=_where(el),
                       fix="pass crs='EPSG:…' to read the file with a known CRS") from None
    georef.warn_dropped(st.path, name, srs)
    return srs


def _read_building(st: _File, bldg):
    """All meshes (the building's own and one per BuildingPart) of one Building element."""
    ids = {}
    for e in bldg.iter():
        gid = _gml_id(e) if isinstance(e.tag, str) else None
        if gid is not None:
            ids[gid] = e
    # polygon element -> [owner element, set of LoDs]
    found: dict = {}
    for prop in bldg.iter():
        m = _LOD_PROP.match(_local(prop.tag))
        if not m:
            continue
        owner = _owner_of(prop, bldg)
        if owner is None:
            continue
        lod = int(m.group(1))
        for poly in _surfaces(st, prop, ids):
            rec = found.get(poly)
            if rec is None:
                found[poly] = [owner, {lod}]
            else:
                rec[1].add(lod)
    by_owner: dict = {}
    for poly, (owner, lods) in found.items():
        by_owner.setdefault(owner, []).append((poly, lods))
    owners = [bldg] + [e for e in bldg.iter("{*}BuildingPart")]
    bid = _gml_id(bldg)
    for owner in owners:
        entries = by_owner.get(owner)
        if not entries:
            continue
        available = sorted(set().union(*(l for _, l in entries)))
        if st.lod is not None:
            if int(st.lod) not in available:
                log.info("%s: %s has no LoD %s (has %s); skipped", st.path, _where(owner), st.lod, available)
                continue
            lod = int(st.lod)
        else:
            lod = available[-1]
        polys = [p for p, l in entries if lod in l]
        yield _mesh(st, owner, bid, polys, lod, available)


def _owner_of(el, bldg):
    """Nearest Building/BuildingPart ancestor (None inside interior objects)."""
    anc = el.getparent()
    while anc is not None:
        name = _local(anc.tag)
        if name in INTERIOR:
            return None
        if name in OWNERS:
            return anc
        if anc is bldg:
            return bldg
        anc = anc.getparent()
    return bldg


def _surfaces(st: _File, prop, ids):
    """Polygon-like elements under a geometry property, following xlinks (no cycles)."""
    stack = [prop]
    seen = set()
    while stack:
        el = stack.pop()
        for e in el.iter():
            name = _local(e.tag)
            if name in SURFACES:
                yield e
                continue
            href = e.get(XLINK_HREF)
            if href is not None and len(e) == 0:
                target = ids.get(href.lstrip("#")) if href.startswith("#") else None
                if target is None:
                    raise InputError(st.path, f"xlink:href {href!r} does not resolve inside this building",
                                     where=_where(e), fix="the referenced element must be in the same city object")
                if target not in seen:
                    seen.add(target)
                    if _local(target.tag) in SURFACES:
                        yield target
                    else:
                        stack.append(target)


def _thematic_of(poly):
    anc = poly.getparent()
    while anc is not None:
        name = _local(anc.tag)
        if name in THEMATIC:
            return name, _gml_id(anc)
        if name in OWNERS:
            return None, None
        anc = anc.getparent()
    return None, None


def _srs_context(st: _File, el, owner):
    """(srsName, srsDimension, element that gave the name) for a geometry element."""
    name = dim = None
    src = el
    anc = el
    while anc is not None and (name is None or dim is None):
        if name is None and anc.get("srsName") is not None:
            name, src = anc.get("srsName"), anc
        if dim is None and anc.get("srsDimension") is not None:
            dim = anc.get("srsDimension")
        anc = anc.getparent()
    if name is None or dim is None:
        for o in (owner,):
            env = next(o.iterchildren("{*}boundedBy"), None)
            env = next(env.iterchildren(), None) if env is not None else None
            if env is not None:
                name = name or env.get("srsName")
                dim = dim or env.get("srsDimension")
    return name or st.srs_name, dim or st.srs_dim, src


def _numbers(st, text, el):
    try:
        a = np.array((text or "").split(), dtype=np.float64)
    except ValueError:
        raise GeometryError(st.path, "coordinates are not numbers", where=_where(el),
                            fix="check the posList / pos values") from None
    return a


def _ring_points(st: _File, ring, dim: int):
    """(k, dim) float64 of a LinearRing (posList | pos* | coordinates | coord*)."""
    pl = next(ring.iterchildren("{*}posList"), None)
    if pl is not None:
        d = int(pl.get("srsDimension") or pl.get("dimension") or dim)
        a = _numbers(st, pl.text, pl)
        if len(a) % d:
            raise GeometryError(st.path, f"posList has {len(a)} numbers, not a multiple of srsDimension={d}",
                                where=_where(ring), fix="check srsDimension and the coordinates")
        return a.reshape(-1, d)
    pos = list(ring.iterchildren("{*}pos", "{*}pointProperty", "{*}Point"))
    if pos:
        rows = []
        for p in pos:
            if _local(p.tag) != "pos":
                p = next(p.iter("{*}pos"), None)
                if p is None:
                    raise GeometryError(st.path, "point without gml:pos", where=_where(ring))
            a = _numbers(st, p.text, p)
            d = int(p.get("srsDimension") or dim)
            if len(a) != d:
                raise GeometryError(st.path, f"gml:pos has {len(a)} numbers, expected {d}", where=_where(p))
            rows.append(a)
        return np.array(rows)
    co = next(ring.iterchildren("{*}coordinates"), None)
    if co is not None:
        cs, ts, dec = co.get("cs", ","), co.get("ts", " "), co.get("decimal", ".")
        text = (co.text or "").strip()
        if dec != ".":
            text = text.replace(".", "").replace(dec, ".")
        tuples = [t for t in re.split(re.escape(ts) + "+" if ts.strip() else r"\s+", text) if t]
        try:
            rows = [[float(x) for x in t.split(cs)] for t in tuples]
        except ValueError:
            raise GeometryError(st.path, "gml:coordinates are not numbers", where=_where(co)) from None
        if len({len(r) for r in rows}) > 1:
            raise GeometryError(st.path, "gml:coordinates tuples differ in length", where=_where(co))
        return np.array(rows, dtype=np.float64).reshape(len(rows), -1)
    coords = list(ring.iterchildren("{*}coord"))
    if coords:
        rows = []
        for c in coords:
            rows.append([float(next(c.iterchildren(f"{{*}}{k}")).text) for k in ("X", "Y", "Z")
                         if next(c.iterchildren(f"{{*}}{k}"), None) is not None])
        return np.array(rows, dtype=np.float64)
    raise GeometryError(st.path, "ring has no coordinates (posList, pos or coordinates)", where=_where(ring),
                        fix="every LinearRing needs its points")


def _polygon_rings(st: _File, poly, dim: int):
    """Rings of a surface element: exterior first, then interiors; each (k, dim)."""
    rings = []
    for bname in ("exterior", "outerBoundaryIs", "interior", "innerBoundaryIs"):
        for b in poly.iterchildren(f"{{*}}{bname}"):
            ring = next(b.iterchildren(), None)
            if ring is None:
                raise GeometryError(st.path, f"empty gml:{bname}", where=_where(poly))
            if _local(ring.tag) not in ("LinearRing", "Ring"):
                raise GeometryError(st.path, f"unsupported ring type gml:{_local(ring.tag)}",
                                    where=_where(ring), fix="use gml:LinearRing")
            if _local(ring.tag) == "Ring":  # a Ring of curve members: take their points in order
                pts = [_ring_points(st, ls, dim) for ls in ring.iter("{*}LineString")]
                rings.append(np.concatenate(pts) if pts else np.zeros((0, dim)))
            else:
                rings.append(_ring_points(st, ring, dim))
    if not rings:
        raise GeometryError(st.path, "surface has no exterior ring", where=_where(poly))
    return rings


def _mesh(st: _File, owner, bid, polys, lod, available):
    """Build the BuildingMesh of one owner from its polygon elements."""
    oid = _gml_id(owner) or f"{os.path.basename(st.path)}/line{owner.sourceline}"
    raw = []  # (poly element, rings, srs name, srs element)
    srs_names = {}
    for poly in polys:
        name, dim, src = _srs_context(st, poly, owner)
        d = int(dim) if dim else 3
        rings = _polygon_rings(st, poly, d)
        rings = [r if r.shape[1] == 3 else np.c_[r[:, :2], np.zeros(len(r))] for r in rings]
        for r in rings:
            if not np.isfinite(r).all():
                raise GeometryError(st.path, "coordinates contain NaN or infinity", where=_where(poly),
                                    fix="fix or remove the polygon")
        raw.append((poly, rings, name))
        srs_names.setdefault(name, src)
    srs_name = next(iter(srs_names)) if srs_names else None
    if len(srs_names) > 1:
        names = [n for n in srs_names if n is not None]
        if len({georef.parse_srs(n).crs.to_wkt() if not n.startswith("#") else n for n in names}) > 1:
            raise CRSError(st.path, f"building mixes CRSs {sorted(names)}", where=_where(owner),
                           fix="give all geometries of a building one srsName")
        srs_name = names[0] if names else None
    offset = np.zeros(3)
    lat_first = False
    if st.crs_override is not None:
        file_crs = st.crs_override if isinstance(st.crs_override, pyproj.CRS) else \
            georef.parse_srs(str(st.crs_override)).crs
    elif srs_name is None:
        file_crs = None
    elif srs_name.startswith("#"):
        local = st.local_crs.get(srs_name[1:])
        if local is None:
            raise CRSError(st.path, f"srsName {srs_name!r} names no EngineeringCRS of this file",
                           where=_where(srs_names[srs_name]), fix="pass crs='EPSG:…'")
        anchor_name, offset = local
        srs = _srs(st, anchor_name, owner) if anchor_name else None
        file_crs = srs.crs if srs else None
    else:
        srs = _srs(st, srs_name, srs_names[srs_name])
        file_crs, lat_first = srs.crs, srs.lat_first
    sizes = [len(r) for _, rings, _ in raw for r in rings]
    pts = np.concatenate([r for _, rings, _ in raw for r in rings]) if raw else np.zeros((0, 3))
    if lat_first:
        pts = pts[:, [1, 0, 2]]
    pts = pts + offset
    metric_crs = file_crs
    if file_crs is not None and (georef.is_geographic(file_crs) or st.target_crs is not None):
        target = st.target_crs if st.target_crs is not None else st.metric_crs
        pts, metric_crs = georef.to_metric(pts, file_crs, target)
        if st.target_crs is None:
            st.metric_crs = metric_crs
    splits = np.cumsum(sizes)[:-1]
    flat = np.split(pts, splits) if len(sizes) else []
    out, k = [], 0
    for poly, rings, _ in raw:
        rr = tuple(open_ring(x) for x in flat[k:k + len(rings)])
        k += len(rings)
        truth, surface = _thematic_of(poly)
        out.append(SourcePolygon(_gml_id(poly), rr, truth, surface))
    attrs = {"format": "CityGML", "version": st.version, "lod": lod, "lods": available,
             "type": _local(owner.tag), "source_path": os.path.abspath(st.path)}
    if owner is not None and _local(owner.tag) == "BuildingPart":
        attrs["parent"] = bid
    if srs_name and srs_name.startswith("#"):
        attrs["local_crs"] = srs_name
    return BuildingMesh.from_polygons(oid, out, crs=metric_crs, source_crs=file_crs, attributes=attrs)


# ---------------------------------------------------------------------- writer
_XLINK_XSI = {"xlink": "http://www.w3.org/1999/xlink", "xsi": "http://www.w3.org/2001/XMLSchema-instance"}
#: per output version: namespaces, schema location, and how a building's boundary
#: surfaces and LoD geometry are spelled (2.0: bldg:boundedBy / bldg:lodN...; 3.0:
#: core:boundary with con:/core: surfaces / core:lodN...)
_DIALECTS = {
    "2.0": {
        "ns": {"core": "http://www.opengis.net/citygml/2.0", "bldg": "http://www.opengis.net/citygml/building/2.0",
               "gml": "http://www.opengis.net/gml", **_XLINK_XSI},
        "schema": "http://www.opengis.net/citygml/building/2.0 "
                  "http://schemas.opengis.net/citygml/building/2.0/building.xsd",
        "boundary": "bldg:boundedBy", "lod": "bldg", "surface": lambda c: f"bldg:{c}",
        # in 2.0 the building's lod2MultiSurface precedes boundedBy, lod3/4 follow it
        "loose_first": lambda lod: lod <= 2,
    },
    "3.0": {
        "ns": {"core": "http://www.opengis.net/citygml/3.0", "bldg": "http://www.opengis.net/citygml/building/3.0",
               "con": "http://www.opengis.net/citygml/construction/3.0", "gml": "http://www.opengis.net/gml/3.2",
               **_XLINK_XSI},
        "schema": "http://www.opengis.net/citygml/building/3.0 "
                  "http://schemas.opengis.net/citygml/building/3.0/building.xsd",
        "boundary": "core:boundary", "lod": "core",
        "surface": lambda c: f"core:{c}" if c == "ClosureSurface" else f"con:{c}",
        "loose_first": lambda lod: False,  # core:boundary precedes every lodN geometry
    },
}
_CLASSES_2 = ("RoofSurface", "WallSurface", "GroundSurface", "ClosureSurface",
              "OuterCeilingSurface", "OuterFloorSurface")


def srs_name_of(crs) -> str:
    """The srsName to write for a CRS: ``EPSG:code`` for projected, the OGC URL
    (latitude first) for geographic, the compound URN for compound CRSs."""
    lab = georef.epsg_label(crs)
    if lab is None or lab["epsg"] is None:
        raise CRSError(None, f"CRS {crs.name!r} has no EPSG code", fix="give an EPSG CRS with to_crs=")
    code = lab["epsg"]
    if "+" in code:
        return "urn:ogc:def:crs,crs:EPSG::" + ",crs:EPSG::".join(code.split("+"))
    if georef.is_geographic(crs):
        return f"http://www.opengis.net/def/crs/EPSG/0/{code}"
    return f"EPSG:{code}"


def _poslist(ring: np.ndarray, decimals: int) -> str:
    closed = np.vstack([ring, ring[:1]])
    return " ".join(np.char.mod(f"%.{decimals}f", closed.ravel()))


@register_writer("CityGML", ".gml", ".citygml", ".xml")
def write_citygml(meshes, path, to_crs=None, classes=None, surface_ids=None, lod=2, decimals=3,
                  version="2.0", **_ignored):
    """Write buildings as CityGML 2.0 (or 3.0) with semantic boundary surfaces.

    Parameters
    ----------
    meshes : BuildingMesh, Segmentation or an iterable of them (their source
        ``polygons`` are written, holes kept; a Segmentation's classes, see
        ``io/results.py``)
    path : output file; refused if it is one of the inputs
    to_crs : CRS of the output (default: each mesh's ``source_crs``)
    classes : ``{mesh.id: class per polygon}`` or a callable ``mesh -> sequence``
        (default: the segmentation's classes, else the polygons' ``truth``);
        polygons without class go to ``lod{lod}MultiSurface``
    surface_ids : same forms: the thematic surface of each polygon (default: the
        segment, else ``truth_surface``)
    lod : int, the LoD written
    decimals : int, decimals of the coordinates (3 = millimetres for metres)
    version : "2.0" (default) or "3.0"
    """
    if str(version) not in _DIALECTS:
        raise ValueError(f"version={version!r}: CityGML {', '.join(_DIALECTS)} can be written")
    dia = _DIALECTS[str(version)]
    bnd, lp = dia["boundary"], dia["lod"]
    path = os.fspath(path)
    tmp = path + ".part"
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    members = []
    srs = None
    meshes, classes, surface_ids = as_meshes(meshes, classes, surface_ids)
    for mesh in meshes:
        src = mesh.attributes.get("source_path")
        if src and os.path.abspath(src) == os.path.abspath(path):
            raise InputError(path, "refusing to overwrite the input file", fix="choose another output path")
        dst = to_crs if to_crs is not None else (mesh.source_crs or mesh.crs)
        if dst is not None and not isinstance(dst, pyproj.CRS):
            dst = pyproj.CRS.from_user_input(dst)
        name = srs_name_of(dst) if dst is not None else None
        srs = srs or name
        lat_first = dst is not None and georef.is_geographic(dst)
        cls = _per_polygon(classes, mesh, [p.truth for p in mesh.polygons])
        sids = _per_polygon(surface_ids, mesh, [p.truth_surface for p in mesh.polygons]
                            if classes is None else [None] * len(mesh.polygons))
        groups: dict = {}
        for i, (c, sid) in enumerate(zip(cls, sids)):
            key = (c if c in _CLASSES_2 else None, sid)
            groups.setdefault(key, []).append(i)
        rings_real = []
        for p in mesh.polygons:
            rr = [np.asarray(r) + mesh.origin for r in p.rings]
            if dst is not None and mesh.crs is not None and dst != mesh.crs:
                rr = [georef.transform(r, mesh.crs, dst) for r in rr]
            if lat_first:
                rr = [r[:, [1, 0, 2]] for r in rr]
            rings_real.append(rr)
            for r in rr:
                lo, hi = np.minimum(lo, r.min(axis=0)), np.maximum(hi, r.max(axis=0))
        dec = 9 if lat_first else decimals
        parts = [f'<core:cityObjectMember><bldg:Building gml:id={quoteattr(_xml_id(mesh.id))}>']
        loose = []
        for n, ((c, sid), idx) in enumerate(sorted(groups.items(), key=lambda kv: (kv[0][0] is None, str(kv[0])))):
            polys = "".join(_polygon_xml(mesh, i, rings_real[i], dec) for i in idx)
            if c is None:
                loose.append(polys)
                continue
            gid = _xml_id(sid or f"{mesh.id}_{c}_{n}")
            el = dia["surface"](c)
            parts.append(f"<{bnd}><{el} gml:id={quoteattr(gid)}><{lp}:lod{lod}MultiSurface>"
                         f"<gml:MultiSurface>{polys}</gml:MultiSurface></{lp}:lod{lod}MultiSurface>"
                         f"</{el}></{bnd}>")
        if loose:
            geom = (f"<{lp}:lod{lod}MultiSurface><gml:MultiSurface>{''.join(loose)}"
                    f"</gml:MultiSurface></{lp}:lod{lod}MultiSurface>")
            if dia["loose_first"](lod):
                parts.insert(1, geom)
            else:
                parts.append(geom)
        parts.append("</bldg:Building></core:cityObjectMember>\n")
        members.append("".join(parts))
    ns = " ".join(f'xmlns:{k}="{v}"' for k, v in dia["ns"].items())
    srs_attr = f' srsName={quoteattr(srs)}' if srs else ""
    with open(tmp, "w", encoding="utf-8") as out:
        out.write('<?xml version="1.0" encoding="UTF-8"?>\n')
        out.write(f'<core:CityModel {ns} xsi:schemaLocation="{dia["schema"]}">\n')
        if np.isfinite(lo).all():
            out.write(f'<gml:boundedBy><gml:Envelope{srs_attr} srsDimension="3">'
                      f'<gml:lowerCorner>{" ".join(map(repr, lo.tolist()))}</gml:lowerCorner>'
                      f'<gml:upperCorner>{" ".join(map(repr, hi.tolist()))}</gml:upperCorner>'
                      f'</gml:Envelope></gml:boundedBy>\n')
        out.writelines(members)
        out.write("</core:CityModel>\n")
    os.replace(tmp, path)
    return path


def _per_polygon(spec, mesh, default):
    if spec is None:
        return list(default)
    vals = spec(mesh) if callable(spec) else spec[mesh.id]
    vals = list(vals)
    if len(vals) != len(mesh.polygons):
        raise ValueError(f"{len(vals)} values for the {len(mesh.polygons)} polygons of building {mesh.id}")
    return vals


def _xml_id(s: str) -> str:
    """A valid xs:ID from any string (letters, digits, _ - .; not starting with a digit)."""
    t = re.sub(r"[^A-Za-z0-9_.\-]", "_", str(s))
    return t if re.match(r"[A-Za-z_]", t) else "id_" + t


def _polygon_xml(mesh, i, rings, decimals):
    p = mesh.polygons[i]
    gid = f" gml:id={quoteattr(_xml_id(p.id))}" if p.id else ""
    ext = f'<gml:exterior><gml:LinearRing><gml:posList srsDimension="3">{_poslist(rings[0], decimals)}' \
          f'</gml:posList></gml:LinearRing></gml:exterior>'
    ints = "".join(f'<gml:interior><gml:LinearRing><gml:posList srsDimension="3">{_poslist(r, decimals)}'
                   f'</gml:posList></gml:LinearRing></gml:interior>' for r in rings[1:])
    return f"<gml:surfaceMember><gml:Polygon{gid}>{ext}{ints}</gml:Polygon></gml:surfaceMember>"


__all__ = ["read_citygml", "write_citygml", "srs_name_of"]
