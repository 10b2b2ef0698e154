"""CityGML 1.0 / 2.0 / 3.0 reader (streaming) and CityGML 2.0 / 3.0 writer.

Reading
-------
The file is parsed with ``lxml.etree.iterparse``; every top-level member of the
CityModel is processed when its end tag arrives and then cleared, so memory
follows the largest building, not the file. Every Building and BuildingPart
becomes one ``BuildingMesh`` (a part's ``attributes["parent"]`` names its
building); BuildingInstallations and openings (Window, Door) join their owner.
A Building without geometry of its own (only parts) is no mesh; its parts carry
its type and attributes (``parent_type``, ``parent_attributes``).

XML errors: a file whose only errors are namespace errors (an ADE element such
as ``<uro:buildingDetails>`` whose prefix is never declared) is read with lxml's
recovering parser (entities, DTDs and network still off) and one warning names
the first such line and prefix; elements and attributes with an undeclared
prefix have no namespace and are ignored. Any other error (a truncated file,
mismatched tags, not XML) raises InputError "not well-formed XML" with its line
(see ``xmlsafe.XMLErrors``).

Geometry comes from the ``lodN...`` properties (``lodNSolid``, ``lodNMultiSurface``,
``lodNGeometry``, ``lod0FootPrint`` / ``lod0RoofEdge``) of the building and of its
thematic boundary surfaces. Surfaces: gml:Polygon (interior rings kept),
gml:Surface / PolygonPatch, Triangle / TriangulatedSurface, Rectangle, through
CompositeSurface, Shell, Solid, MultiSurface, OrientableSurface; coordinates in
``posList``, ``pos`` or ``coordinates`` (and GML 2 ``coord``). ``xlink:href`` is
resolved inside the top-level member; a polygon element reached twice (from a
Solid and from a thematic surface) is counted once. The thematic surface that
physically contains a polygon gives its ``truth`` label. Interior objects (rooms,
furniture, interior installations) are left out: they are not the building's
outer shell.

LoD: per building, the highest LoD that has surfaces, or ``lod=N``.

One geometry per object and LoD. An object may carry the same faces several
times at one LoD: an ``lod2Solid`` with its own polygon copies (other gml:ids)
beside ``boundedBy`` thematic surfaces or an ``lod2MultiSurface``. The
geometries of the object at the chosen LoD are ranked: the thematic (boundary)
surfaces first, taken together; then ``lodNSolid`` / ``lodNMultiSolid``; then the
others in file order. The first is taken. A further geometry is left out when
each of its polygons that is not already taken (as the same element, through
xlink) duplicates a taken one: same rings up to start vertex and orientation,
every point within 1 mm (in the metric CRS the mesh is built in); it is recorded
in ``attributes["skipped_geometries"]`` as ``(description, reason)``. Otherwise
it is kept whole (complementary geometries such as installations are not lost).
``attributes["geometry_types"]`` is ``["Solid"]`` (``"CompositeSolid"``,
``"MultiSolid"``) when one solid geometry of that LoD covers every polygon taken
(directly, through xlink, or because its copies duplicate them), else
``["MultiSurface"]``.

Attributes (``attributes["attributes"]``, JSON-able): ``name`` (gml:name; a list
when there are several), the building's simple properties ``class``,
``function``, ``usage`` (a list when repeated), ``yearOfConstruction``,
``yearOfDemolition`` (int), ``roofType``, ``measuredHeight`` (float, metres as
written; the unit is not kept), ``storeysAboveGround``, ``storeysBelowGround``
(int), ``storeyHeightsAboveGround``, ``storeyHeightsBelowGround`` (list of
float); CityGML 3.0: ``dateOfConstruction``, ``dateOfDemolition`` (text) and a
``con:height`` from ``lowestGroundPoint`` to ``highestRoofEdge`` as
``measuredHeight`` (other heights are not read); generic attributes (2.0
``gen:stringAttribute`` ..., 3.0 ``genericAttribute``; int / double / measure as
numbers, the others as text, sets as dicts; a name already used is not
overwritten); ``address``: a dict of its text fields with the xAL 2.0 names
(``CountryName``, ``LocalityName``, ``ThoroughfareName``, ``ThoroughfareNumber``,
``PostalCodeNumber``, ...; xAL 3 addresses are mapped onto the same names), a
list of dicts when the building has several. ADE properties are not read.

CRS: ``srsName`` on the geometry, an ancestor, the building's or the file's
Envelope, or ``crs=`` given by the caller; local engineering CRSs defined in the
file (``#local-CRS-1`` with an ``anchorDefinition``) are resolved to their anchor
CRS by translation. Geographic CRSs are read in the axis order their name implies
and converted to the local UTM zone (or ``target_crs``); the file's CRS is kept as
``source_crs``.

Writing
-------
``write_citygml`` writes CityGML 2.0 (default) or 3.0, valid against the official
schemas (building, generics and the xAL address schema):

- LoD: ``attributes["lod"]`` of each mesh (``int(float(lod))``), 2 when absent;
  an explicit ``lod=`` wins. CityGML 2.0 has no thematic surfaces below LoD 2:
  LoD 1 is written as ``lod1Solid`` / ``lod1MultiSurface`` and LoD 0 as
  ``lod0FootPrint`` without ``boundedBy`` (the classes are not written; one
  warning says how many buildings lost them). CityGML 3.0 carries thematic
  surfaces at every LoD (``core:boundary`` with ``lodNMultiSurface``); since its
  buildings have no ``lod1MultiSurface``, unlabeled LoD 1 polygons go into
  ``lod1Solid``. 3.0 has no LoD 4: it is written as LoD 3 (warned).
- Solid: a mesh whose ``geometry_types`` contains ``"Solid"`` gets an
  ``lodNSolid`` whose shell (2.0 ``gml:CompositeSurface``, 3.0 ``gml:Shell``)
  references the polygons of its thematic surfaces by ``xlink:href`` (a Solid's
  polygons without id get one, ``<building>_poly<i>``) and holds the unlabeled
  polygons itself; otherwise the unlabeled polygons form an ``lodNMultiSurface``.
- Attributes (``attributes=True``): gml:name, the building properties in the
  schema's order (3.0: ``dateOfConstruction`` / ``dateOfDemolition`` from the
  years when only those are known and the reverse for 2.0; ``measuredHeight`` as
  ``con:height``), every other key as a generic attribute (int -> int, float ->
  double, dict -> attribute set, str as is, bool as ``true`` / ``false``, other
  values as JSON text; a value that does not fit its property's type is written
  as a generic attribute of the same name), and the address (its fields
  CountryName, LocalityName, ThoroughfareNumber, ThoroughfareName,
  PostalCodeNumber; other fields are not written). The generics and xAL
  namespaces are declared only when used.
- BuildingParts (``type`` "BuildingPart" with a ``parent``) are written inside
  their parent Building (2.0 ``bldg:consistsOfBuildingPart``, 3.0
  ``bldg:buildingPart``), with the parent's own mesh when there is one, else
  without geometry from the parts' ``parent_attributes``. The parts of one
  parent are gathered wherever they come in the stream (CityJSON lists them in
  any order); this holds no more in memory than the writer does anyway, since
  the document's envelope precedes its members. The Building is placed where
  its parent or first part came.
- Every gml:id written is a valid, unique xs:ID (characters outside letters,
  digits, ``_ - .`` become ``_``, ``id_`` is put before an id that does not start
  with a letter, and a repeated id gets a suffix ``_2``, ``_3``, ...).
"""
from __future__ import annotations

import copy
import json
import logging
import math
import os
import re
from xml.sax.saxutils import escape, quoteattr

import numpy as np
import pyproj
from lxml import etree

from .. import georef
from ..errors import CRSError, GeometryError, InputError, NotACityModelError
from ..mesh import BuildingMesh
from ..polygons import SourcePolygon, open_ring
from . import register_reader, register_writer
from .atomic import atomic_output, check_output_path, input_paths
from .results import as_meshes
from .xmlsafe import (RECOVER_OPTIONS, XMLErrors, check_doctype, doctype_error, is_entity_error, not_well_formed,
                      open_xml)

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
SOLIDS = {"Solid", "CompositeSolid", "MultiSolid"}
#: two polygon copies are the same face when every point is within this distance (metres)
DUPLICATE_TOL = 1e-3


def _local(tag) -> str:
    return tag.rpartition("}")[2] if isinstance(tag, str) else ""


def _ns(el) -> str:
    """Namespace URI of an element ('' when it has none, e.g. an undeclared prefix)."""
    tag = el.tag
    return tag[1:tag.index("}")] if isinstance(tag, str) and tag.startswith("{") else ""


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
def read_citygml(path, meta: dict, lod=None, crs=None, target_crs=None, max_gzip_ratio=None, **_ignored):
    """Yield one BuildingMesh per Building / BuildingPart of a CityGML file.

    Parameters
    ----------
    path : str, .gml / .citygml / .xml, optionally gzip-compressed
    meta : dict filled with ``version`` and ``crs`` (the file's CRS)
    lod : int | None, the LoD to read (default: the highest one each building has)
    crs : str | pyproj.CRS | None, use this CRS instead of the file's srsName
    target_crs : metric CRS to convert coordinates to (default: the file's CRS,
        or the local UTM zone for a geographic CRS)
    max_gzip_ratio : a ``.gz`` file may expand this many times (``xmlsafe.GZIP_MAX_RATIO``)

    A building whose content cannot be read (a dangling xlink, coordinates that are
    not numbers, a CRS that does not resolve) is reported (a warning, and
    ``meta["failed_buildings"]``: ``(building id, message)``) and skipped; the other
    buildings are read. Broken XML still fails the file.
    """
    st = _File(path, {"lod": lod, "crs": crs, "target_crs": target_crs})
    if lod is not None and not (isinstance(lod, (int, np.integer)) and 0 <= int(lod) <= 4):
        raise InputError(path, f"lod={lod!r} is not a CityGML LoD", fix="use 0, 1, 2, 3 or 4")
    f = open_xml(path, max_gzip_ratio)
    meta.setdefault("failed_buildings", [])
    first_error, n_read = None, 0
    try:
        ctx = etree.iterparse(f, events=("start", "end"), **RECOVER_OPTIONS)
        errors = XMLErrors(path, ctx, log)
        depth = 0
        root = None
        try:
            for event, el in ctx:
                if event == "start":
                    depth += 1
                    if root is None:
                        root = el
                        errors.check()  # "<nope": broken XML, not an unknown root
                        check_doctype(el, path)
                        _check_root(st, el)
                        meta["version"] = st.version
                    elif st.version is None:
                        m = _VERSION_NS.match(_ns(el))
                        if m:
                            st.version = meta["version"] = m.group(1)
                    continue
                depth -= 1
                if depth != 1:
                    continue
                errors.check()  # before the member is used: a broken member is never read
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
                        try:
                            meshes = list(_read_building(st, b))
                        except InputError as exc:      # this building only: the others are read
                            _building_failed(meta, path, b, exc)
                            first_error = first_error or exc
                            continue
                        n_read += len(meshes)
                        for mesh in meshes:
                            if meta.get("crs") is None:
                                meta["crs"] = mesh.source_crs
                            yield mesh
                el.clear()
                while el.getprevious() is not None:
                    del root[0]
        except etree.XMLSyntaxError as exc:
            if is_entity_error(exc.msg):
                raise doctype_error(path) from None
            errors.check()
            line = exc.position[0] if exc.position else getattr(exc, "lineno", None)
            raise not_well_formed(path, exc.msg, line) from None
        errors.check()
        if root is None:
            raise InputError(path, "empty document", fix="the file is not XML")
        if first_error is not None and n_read == 0:
            # nothing could be read: the file's error, not an empty result
            n = len(meta["failed_buildings"])
            if n > 1:
                first_error.args = (f"{first_error.args[0]} (and {n - 1} more building(s) that failed)",)
            raise first_error
    finally:
        f.close()


def _building_failed(meta, path, bldg, exc) -> None:
    bid = _gml_id(bldg) or f"Building (line {bldg.sourceline})"
    meta["failed_buildings"].append((bid, str(exc)))
    n = len(meta["failed_buildings"])
    if n <= 3:
        log.warning("%s: building %s skipped: %s", path, bid, exc)
    elif n == 4:
        log.warning("%s: more buildings skipped (all in meta['failed_buildings'])", path)


def _check_root(st: _File, root):
    name = _local(root.tag)
    ns = _ns(root)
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



class _Geom:
    """One ``lodN...`` geometry property of an object at one LoD.

    polys : polygon elements it reaches (through xlinks too), each once, in reach order
    semantic : the property belongs to a thematic surface (or an opening in one)
    solid : "Solid" / "CompositeSolid" / "MultiSolid" for solid geometries, else None
    """

    __slots__ = ("prop", "lod", "polys", "semantic", "solid", "desc")

    def __init__(self, prop, lod, polys, semantic, solid, desc):
        self.prop, self.lod, self.polys = prop, lod, polys
        self.semantic, self.solid, self.desc = semantic, solid, desc


def _read_building(st: _File, bldg):
    """All meshes (the building's own and one per BuildingPart) of one Building element."""
    ids = {}
    for e in bldg.iter():
        gid = _gml_id(e) if isinstance(e.tag, str) else None
        if gid is not None:
            ids[gid] = e
    first_owner: dict = {}  # polygon element -> owner of the first geometry that reaches it
    order: dict = {}        # polygon element -> rank of its first reach (file order)
    geoms: dict = {}        # owner -> [_Geom]
    for prop in bldg.iter():
        m = _LOD_PROP.match(_local(prop.tag))
        if not m:
            continue
        owner = _owner_of(prop, bldg)
        if owner is None:
            continue
        polys = []
        for poly in _surfaces(st, prop, ids):
            if poly not in order:
                order[poly] = len(order)
                first_owner[poly] = owner
            if first_owner[poly] is owner:
                polys.append(poly)
        polys = list(dict.fromkeys(polys))
        if polys:
            geoms.setdefault(owner, []).append(_geom(prop, int(m.group(1)), m.group(2), polys, owner, ids))
    owners = [bldg] + [e for e in bldg.iter("{*}BuildingPart") if e is not bldg]
    bid = _gml_id(bldg)
    parent = None
    for owner in owners:
        gs = geoms.get(owner)
        if not gs:
            continue
        available = sorted({g.lod for g in gs})
        if st.lod is not None:
            if int(st.lod) not in available:
                log.info("%s: %s has no LoD %s (has %s); skipped", st.path, _where(owner), st.lod, available)
                continue
            lod = int(st.lod)
        else:
            lod = available[-1]
        if owner is not bldg and parent is None:
            parent = (bid, _local(bldg.tag), _object_attributes(st, bldg))
        yield _mesh(st, owner, _ranked([g for g in gs if g.lod == lod]), lod, available, order,
                    _object_attributes(st, owner),
                    (parent[0], parent[1], copy.deepcopy(parent[2])) if owner is not bldg else None)


def _geom(prop, lod, kind, polys, owner, ids) -> _Geom:
    """The _Geom of one ``lodN...`` property (``kind``: Solid, MultiSurface, ...)."""
    semantic = False
    anc = prop.getparent()
    while anc is not None and anc is not owner:
        if _local(anc.tag) in THEMATIC:
            semantic = True
            break
        anc = anc.getparent()
    child = next((c for c in prop if isinstance(c.tag, str)), None)
    geometry = child
    href = prop.get(XLINK_HREF)
    if geometry is None and href is not None and href.startswith("#"):
        geometry = ids.get(href[1:])  # <bldg:lod2Solid xlink:href="#solid"/>
    solid = None
    if kind in ("Solid", "MultiSolid", "Geometry") and geometry is not None and _local(geometry.tag) in SOLIDS:
        solid = _local(geometry.tag)
    desc = f"{_local(prop.tag)} {_where(child if child is not None else prop)}"
    return _Geom(prop, lod, polys, semantic, solid, desc)


def _ranked(gs):
    """The rule's order: the thematic surfaces (one candidate), then solids, then the rest."""
    sem = [g for g in gs if g.semantic]
    out = []
    if sem:
        polys = list(dict.fromkeys(p for g in sem for p in g.polys))
        out.append(_Geom(None, sem[0].lod, polys, True, None, "the thematic boundary surfaces"))
    out += [g for g in gs if not g.semantic and g.solid]
    out += [g for g in gs if not g.semantic and not g.solid]
    return out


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




def _mesh(st: _File, owner, cands, lod, available, order, attributes, parent):
    """Build the BuildingMesh of one owner from its ranked geometries at one LoD."""
    oid = _gml_id(owner) or f"{os.path.basename(st.path)}/line{owner.sourceline}"
    polys = list(dict.fromkeys(p for c in cands for p in c.polys))
    raw = []  # (poly element, rings, srs name)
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
    rings_of, k = {}, 0
    for poly, rings, _ in raw:
        rings_of[poly] = tuple(open_ring(x) for x in flat[k:k + len(rings)])
        k += len(rings)
    kept, geometry_types, skipped = _one_geometry(st, owner, cands, rings_of)
    out = []
    for poly in sorted(kept, key=order.__getitem__):
        truth, surface = _thematic_of(poly)
        out.append(SourcePolygon(_gml_id(poly), rings_of[poly], truth, surface))
    attrs = {"format": "CityGML", "version": st.version, "lod": lod, "lods": available,
             "type": _local(owner.tag), "source_path": os.path.abspath(st.path),
             "geometry_types": geometry_types, "skipped_geometries": skipped, "attributes": attributes}
    if parent is not None:
        attrs["parent"], attrs["parent_type"], attrs["parent_attributes"] = parent
    if srs_name and srs_name.startswith("#"):
        attrs["local_crs"] = srs_name
    return BuildingMesh.from_polygons(oid, out, crs=metric_crs, source_crs=file_crs, attributes=attrs)


def _one_geometry(st: _File, owner, cands, rings_of):
    """The rule of the module docstring: (polygon elements taken, geometry_types,
    skipped_geometries) of one object at one LoD; ``rings_of`` maps each polygon
    element to its rings (metric coordinates)."""
    first = cands[0]
    taken = dict.fromkeys(first.polys)
    index = _FaceIndex(DUPLICATE_TOL)
    index.add(first.polys, rings_of)
    skipped = []
    covers = [(first.solid, set(first.polys))] if first.solid else []
    for c in cands[1:]:
        new = [p for p in c.polys if p not in taken]
        cover = set(c.polys).difference(new)
        if new:
            same = [index.find(rings_of[p]) for p in new]
            if all(s is not None for s in same):
                skipped.append((c.desc, f"its {len(new)} polygon(s) duplicate those of {first.desc} "
                                        f"(same rings within {DUPLICATE_TOL * 1000:g} mm)"))
                cover.update(same)
            else:
                n_same = sum(s is not None for s in same)
                if n_same:
                    log.info("%s: %s: %s kept: %d of its %d new polygons duplicate taken ones", st.path,
                             _where(owner), c.desc, n_same, len(new))
                taken.update(dict.fromkeys(new))
                index.add(new, rings_of)
                cover.update(new)
        if c.solid:
            covers.append((c.solid, cover))
    whole = set(taken)
    geometry_types = next(([t] for t, cover in covers if cover >= whole), ["MultiSurface"])
    return list(taken), geometry_types, skipped


class _FaceIndex:
    """Polygons already taken, looked up by the mean of their exterior ring."""

    def __init__(self, tol: float):
        self.tol = tol
        self.keys: list = []
        self.rings: list = []
        self._centres: list = []
        self._array = None

    def add(self, polys, rings_of):
        for p in polys:
            rr = rings_of[p]
            self.keys.append(p)
            self.rings.append(rr)
            self._centres.append(rr[0].mean(axis=0) if len(rr[0]) else np.full(3, np.inf))
        self._array = None

    def find(self, rings):
        """The taken polygon with the same rings (within ``tol``), or None."""
        if not self.keys or not len(rings[0]):
            return None
        if self._array is None:
            self._array = np.asarray(self._centres)
        near = np.flatnonzero(np.abs(self._array - rings[0].mean(axis=0)).max(axis=1) <= self.tol)
        for i in near:
            if _same_polygon(rings, self.rings[i], self.tol):
                return self.keys[i]
        return None


def _same_ring(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """Open rings (k, 3) equal up to start vertex and orientation, every point within tol."""
    if a.shape != b.shape:
        return False
    for bb in (b, b[::-1]):
        for j in np.flatnonzero(np.abs(bb - a[0]).max(axis=1) <= tol):
            if np.abs(np.roll(bb, -j, axis=0) - a).max() <= tol:
                return True
    return False


def _same_polygon(a, b, tol: float) -> bool:
    if len(a) != len(b) or not _same_ring(a[0], b[0], tol):
        return False
    rest = list(b[1:])
    for r in a[1:]:
        i = next((i for i, s in enumerate(rest) if _same_ring(r, s, tol)), None)
        if i is None:
            return False
        rest.pop(i)
    return True


# ------------------------------------------------------------------ attributes
_PROPS = {  # simple building properties (bldg: / 3.0 con:) -> how the text is read
    "class": "text", "function": "text", "usage": "text", "roofType": "text",
    "yearOfConstruction": "year", "yearOfDemolition": "year", "measuredHeight": "number",
    "storeysAboveGround": "int", "storeysBelowGround": "int",
    "storeyHeightsAboveGround": "numbers", "storeyHeightsBelowGround": "numbers",
    "dateOfConstruction": "text", "dateOfDemolition": "text",
}
_REPEATED = {"function", "usage"}
_GENERIC_2 = {"stringAttribute": "text", "intAttribute": "int", "doubleAttribute": "number",
              "measureAttribute": "number", "dateAttribute": "text", "uriAttribute": "text"}
_GENERIC_3 = {"StringAttribute": "text", "IntAttribute": "int", "DoubleAttribute": "number",
              "MeasureAttribute": "number", "DateAttribute": "text", "UriAttribute": "text",
              "CodeAttribute": "text"}
#: xAL 3 (parent element, leaf) -> the xAL 2.0 field name used in ``address``
_XAL3 = {("Country", "NameElement"): "CountryName", ("AdministrativeArea", "NameElement"): "AdministrativeAreaName",
         ("SubAdministrativeArea", "NameElement"): "SubAdministrativeAreaName",
         ("Locality", "NameElement"): "LocalityName", ("SubLocality", "NameElement"): "DependentLocalityName",
         ("Thoroughfare", "NameElement"): "ThoroughfareName", ("Thoroughfare", "Number"): "ThoroughfareNumber",
         ("PostCode", "Identifier"): "PostalCodeNumber", ("Premises", "NameElement"): "PremiseName",
         ("Premises", "Number"): "PremiseNumber", ("FreeTextAddress", "AddressLine"): "AddressLine"}


def _ns_kind(el) -> str:
    """'gml', 'building', 'construction', 'generics', 'core' or '' for an element's namespace."""
    ns = _ns(el)
    if ns.startswith("http://www.opengis.net/gml"):
        return "gml"
    m = re.match(r"http://www\.opengis\.net/citygml/(?:([a-z]+)/)?\d\.\d$", ns)
    if not m:
        return ""
    return m.group(1) or "core"


def _typed(text: str, how: str):
    """A property's text as its value: numbers as numbers, text kept where it is not one."""
    t = (text or "").strip()
    try:
        if how == "int":
            return int(t)
        if how == "number":
            return float(t)
        if how == "year":
            m = re.match(r"-?\d{4,}", t)
            return int(m.group(0)) if m else t
        if how == "numbers":
            out = []
            for x in t.split():
                try:
                    out.append(float(x))
                except ValueError:
                    out.append(x)  # a nil reason (unknown, missing, ...)
            return out
    except ValueError:
        return t
    return t


def _child(el, name):
    return next((c for c in el if _local(c.tag) == name), None)


def _object_attributes(st: _File, obj) -> dict:
    """The attributes of one Building / BuildingPart element (module docstring)."""
    out: dict = {}
    names, addresses, generic = [], [], []
    for ch in obj:
        name = _local(ch.tag)
        if not name:
            continue
        kind = _ns_kind(ch)
        if kind == "gml" and name == "name":
            if (ch.text or "").strip():
                names.append(ch.text.strip())
        elif kind in ("building", "construction") and name in _PROPS:
            v = _typed(ch.text, _PROPS[name])
            if name in _REPEATED and name in out:
                out[name] = (out[name] if isinstance(out[name], list) else [out[name]]) + [v]
            else:
                out.setdefault(name, v)
        elif kind == "construction" and name == "height":
            h = _child(ch, "Height")
            if h is None:
                continue
            refs = [(_child(h, k).text or "").strip() if _child(h, k) is not None else None
                    for k in ("highReference", "lowReference")]
            val = _child(h, "value")
            if refs == ["highestRoofEdge", "lowestGroundPoint"] and val is not None:
                out.setdefault("measuredHeight", _typed(val.text, "number"))
        elif kind == "generics" and (name in _GENERIC_2 or name == "genericAttributeSet"):
            generic.append(_generic_2(ch))
        elif name == "genericAttribute":
            for g in ch:
                if _local(g.tag) in _GENERIC_3 or _local(g.tag) == "GenericAttributeSet":
                    generic.append(_generic_3(g))
        elif kind == "building" and name == "address":
            a = _address(ch)
            if a:
                addresses.append(a)
    res: dict = {}
    if names:
        res["name"] = names[0] if len(names) == 1 else names
    res.update(out)
    for key, value in generic:
        if key is None:
            continue
        if key in res:
            log.debug("%s: %s: generic attribute %r has the name of another attribute; not read",
                      st.path, _where(obj), key)
            continue
        res[key] = value
    if addresses:
        res["address"] = addresses[0] if len(addresses) == 1 else addresses
    return res


def _generic_2(el):
    """(name, value) of a CityGML 1.0 / 2.0 generic attribute (sets as dicts)."""
    name = _local(el.tag)
    if name == "genericAttributeSet":
        return el.get("name"), dict(_generic_2(c) for c in el if _local(c.tag) in _GENERIC_2
                                    or _local(c.tag) == "genericAttributeSet")
    v = _child(el, "value")
    return el.get("name"), _typed(v.text if v is not None else "", _GENERIC_2[name])


def _generic_3(el):
    """(name, value) of a CityGML 3.0 generic attribute (gen:StringAttribute, ...)."""
    n = _child(el, "name")
    key = (n.text or "").strip() if n is not None else None
    if _local(el.tag) == "GenericAttributeSet":
        inner = [g for prop in el if _local(prop.tag) == "genericAttribute" for g in prop
                 if _local(g.tag) in _GENERIC_3 or _local(g.tag) == "GenericAttributeSet"]
        return key, dict(_generic_3(g) for g in inner)
    v = _child(el, "value")
    return key, _typed(v.text if v is not None else "", _GENERIC_3[_local(el.tag)])


def _address(prop) -> dict:
    """Text fields of one bldg:address, by their xAL 2.0 names."""
    fields: dict = {}
    for e in prop.iter():
        if not isinstance(e.tag, str) or len(e) or not (e.text or "").strip():
            continue
        anc = e.getparent()
        if any(_local(a.tag) in ("multiPoint", "MultiPoint", "Point") for a in e.iterancestors()):
            continue
        key = _XAL3.get((_local(anc.tag), _local(e.tag)), _local(e.tag)) \
            if _ns(e).endswith(":xal:3") else _local(e.tag)
        fields.setdefault(key, e.text.strip())
    return fields


# ---------------------------------------------------------------------- writer
_XLINK_XSI = {"xlink": "http://www.w3.org/1999/xlink", "xsi": "http://www.w3.org/2001/XMLSchema-instance"}
#: per output version: namespaces, schema location, and how a building's boundary
#: surfaces, LoD geometry, solids and parts are spelled (2.0: bldg:boundedBy /
#: bldg:lodN... / gml:CompositeSurface shells; 3.0: core:boundary with con:/core:
#: surfaces / core:lodN... / gml:Shell)
_DIALECTS = {
    "2.0": {
        "ns": {"core": "http://www.opengis.net/citygml/2.0", "bldg": "http://www.opengis.net/citygml/building/2.0",
               "gen": "http://www.opengis.net/citygml/generics/2.0", "gml": "http://www.opengis.net/gml",
               "xAL": "urn:oasis:names:tc:ciq:xsdschema:xAL:2.0", **_XLINK_XSI},
        "schema": "http://www.opengis.net/citygml/building/2.0 "
                  "http://schemas.opengis.net/citygml/building/2.0/building.xsd",
        "gen_schema": "http://www.opengis.net/citygml/generics/2.0 "
                      "http://schemas.opengis.net/citygml/generics/2.0/generics.xsd",
        "boundary": "bldg:boundedBy", "lod": "bldg", "surface": lambda c: f"bldg:{c}",
        "shell": "gml:CompositeSurface", "part": "bldg:consistsOfBuildingPart",
    },
    "3.0": {
        "ns": {"core": "http://www.opengis.net/citygml/3.0", "bldg": "http://www.opengis.net/citygml/building/3.0",
               "con": "http://www.opengis.net/citygml/construction/3.0",
               "gen": "http://www.opengis.net/citygml/generics/3.0", "gml": "http://www.opengis.net/gml/3.2",
               "xAL": "urn:oasis:names:tc:ciq:xal:3", **_XLINK_XSI},
        "schema": "http://www.opengis.net/citygml/building/3.0 "
                  "http://schemas.opengis.net/citygml/building/3.0/building.xsd",
        "gen_schema": "http://www.opengis.net/citygml/generics/3.0 "
                      "http://schemas.opengis.net/citygml/generics/3.0/generics.xsd",
        "boundary": "core:boundary", "lod": "core",
        "surface": lambda c: f"core:{c}" if c == "ClosureSurface" else f"con:{c}",
        "shell": "gml:Shell", "part": "bldg:buildingPart",
    },
}
_CLASSES_2 = ("RoofSurface", "WallSurface", "GroundSurface", "ClosureSurface",
              "OuterCeilingSurface", "OuterFloorSurface")
#: simple properties in the schema's order (2.0 bldg:_AbstractBuilding; 3.0 con:AbstractConstruction
#: then bldg:AbstractBuilding)
_ORDER = {
    "2.0": ("class", "function", "usage", "yearOfConstruction", "yearOfDemolition", "roofType", "measuredHeight",
            "storeysAboveGround", "storeysBelowGround", "storeyHeightsAboveGround", "storeyHeightsBelowGround"),
    "3.0": ("dateOfConstruction", "dateOfDemolition", "measuredHeight", "class", "function", "usage", "roofType",
            "storeysAboveGround", "storeysBelowGround", "storeyHeightsAboveGround", "storeyHeightsBelowGround"),
}
_NIL = {"inapplicable", "missing", "template", "unknown", "withheld"}
_GYEAR = re.compile(r"-?\d{4,}(Z|[+-]\d\d:\d\d)?$")
_DATE = re.compile(r"-?\d{4,}-\d\d-\d\d(Z|[+-]\d\d:\d\d)?$")
_BAD_XML_CHARS = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")
#: address fields written, in xAL 2.0 spelling (what the reader gives)
_ADDRESS_FIELDS = ("CountryName", "LocalityName", "ThoroughfareNumber", "ThoroughfareName", "PostalCodeNumber")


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
def write_citygml(meshes, path, to_crs=None, classes=None, surface_ids=None, lod=None, decimals=3,
                  version=None, attributes=True, **_ignored):
    """Write buildings as CityGML 2.0 (or 3.0) with semantic boundary surfaces.

    What is written (LoD, solids, attributes, BuildingParts) is described in the
    module docstring.

    Parameters
    ----------
    meshes : BuildingMesh, Segmentation or an iterable of them (their source
        ``polygons`` are written, holes kept; a Segmentation's classes, see
        ``io/results.py``); BuildingPart meshes go into their parent
    path : output file; refused if it is one of the inputs
    to_crs : CRS of the output (default: each mesh's ``source_crs``)
    classes : ``{mesh.id: class per polygon}`` or a callable ``mesh -> sequence``
        (default: the segmentation's classes, else the polygons' ``truth``);
        polygons without class go to ``lod{lod}MultiSurface`` (or the Solid)
    surface_ids : same forms: the thematic surface of each polygon (default: the
        segment, else ``truth_surface``)
    lod : int | None, the LoD written; None (default): each mesh's
        ``attributes["lod"]``, 2 when it has none
    decimals : int, decimals of the coordinates (3 = millimetres for metres)
    version : "2.0", "3.0", or None (default): 2.0, unless a building written
        below LoD 2 carries classes, which CityGML 2.0 cannot hold (it has no
        LoD 0/1 thematic surfaces): then 3.0, with a warning
    attributes : bool, write the name, building properties, generic attributes
        and address of ``attributes["attributes"]`` (and ``parent_attributes``)
    """
    if version is not None and str(version) not in _DIALECTS:
        raise ValueError(f"version={version!r}: CityGML {', '.join(_DIALECTS)} can be written")
    if lod is not None and not (isinstance(lod, (int, np.integer)) and 0 <= int(lod) <= 4):
        raise ValueError(f"lod={lod!r}: CityGML LoDs are 0, 1, 2, 3 and 4")
    path = os.fspath(path)
    meshes, classes, surface_ids = as_meshes(meshes, classes, surface_ids)
    check_output_path(path, input_paths(meshes))
    if version is None:
        version = _auto_version(meshes, classes, lod, path)
    w = _Writer(str(version), path, to_crs, lod, decimals, attributes)
    w.inputs = input_paths(meshes)
    groups: list = []   # the Buildings of the output, in the order they first appear
    latest: dict = {}   # object id -> its latest group (an id can come twice)
    for mesh in meshes:
        src = mesh.attributes.get("source_path")
        if src and os.path.abspath(src) == os.path.abspath(path):
            raise InputError(path, "refusing to overwrite the input file", fix="choose another output path")
        parent = mesh.attributes.get("parent")
        if mesh.attributes.get("type") == "BuildingPart" and parent:
            group = latest.get(str(parent))
            if group is None:  # the parent has no mesh (yet): written from the part's parent_attributes
                group = latest[str(parent)] = _Group(str(parent), w.ids.take(parent),
                                                     mesh.attributes.get("parent_attributes"))
                groups.append(group)
            group.add_part(w, mesh, classes, surface_ids)
            continue
        group = latest.get(str(mesh.id))
        if group is not None and group.own is None:  # the parent after (some of) its parts
            group.attrs = mesh.attributes.get("attributes")
        else:
            group = latest[str(mesh.id)] = _Group(str(mesh.id), w.ids.take(mesh.id),
                                                  mesh.attributes.get("attributes"))
            groups.append(group)
        group.own = w.body(mesh, group.gid, classes, surface_ids)
    for group in groups:
        w.flush(group)
    w.finish()
    return path


class _Group:
    """One Building of the output: its own geometry (or None) and its parts."""

    def __init__(self, pid, gid, attrs):
        self.pid, self.gid, self.attrs = pid, gid, attrs
        self.own = None
        self.parts: list = []  # (gid, body, attributes) per part

    def add_part(self, w, mesh, classes, surface_ids):
        gid = w.ids.take(mesh.id)
        self.parts.append((gid, w.body(mesh, gid, classes, surface_ids), mesh.attributes.get("attributes")))


class _Ids:
    """Unique xs:IDs for one document (a repeated one gets a suffix ``_2``, ``_3``, ...)."""

    def __init__(self):
        self.used: set = set()

    def take(self, s) -> str:
        base = _xml_id(s)
        t, n = base, 1
        while t in self.used:
            n += 1
            t = f"{base}_{n}"
        self.used.add(t)
        return t


class _Writer:
    """State of one write_citygml call: the members so far, their envelope and ids."""

    def __init__(self, version, path, to_crs, lod, decimals, attributes):
        self.version, self.dia = version, _DIALECTS[version]
        self.path, self.to_crs, self.lod, self.decimals = path, to_crs, lod, decimals
        self.attributes = attributes
        self.ids = _Ids()
        self.members: list = []
        self.prefixes: set = set()  # optional namespace prefixes used so far
        self.lo = np.full(3, np.inf)
        self.hi = np.full(3, -np.inf)
        self.srs = None
        self.dropped_classes = 0
        self.lod4 = 0

    # -- one mesh: its geometry as XML pieces
    def body(self, mesh, gid, classes, surface_ids) -> dict:
        """XML pieces of one mesh's geometry (object id ``gid``): ``boundary`` (the
        thematic surfaces), ``early`` (3.0: the lodN geometry; 2.0: that of LoD 0-2,
        which precedes boundedBy) and ``late`` (2.0: LoD 3/4 geometry, after boundedBy)."""
        dia, v3 = self.dia, self.version == "3.0"
        dst = self.to_crs if self.to_crs is not None else (mesh.source_crs or mesh.crs)
        if dst is not None and not isinstance(dst, pyproj.CRS):
            dst = pyproj.CRS.from_user_input(dst)
        name = srs_name_of(dst) if dst is not None else None
        self.srs = self.srs or name
        lat_first = dst is not None and georef.is_geographic(dst)
        lod = self.lod if self.lod is not None else _mesh_lod(mesh)
        if v3 and lod == 4:
            lod = 3
            self.lod4 += 1
        solid = "Solid" in (mesh.attributes.get("geometry_types") or ())
        cls = _per_polygon(classes, mesh, [p.truth for p in mesh.polygons])
        sids = _per_polygon(surface_ids, mesh, [p.truth_surface for p in mesh.polygons]
                            if classes is None else [None] * len(mesh.polygons))
        rings_real = []
        for p in mesh.polygons:
            rr = [np.asarray(r) + mesh.origin for r in p.rings]
            if dst is not None and mesh.crs is not None and dst != mesh.crs:
                rr = [georef.transform(r, mesh.crs, dst) for r in rr]
            if lat_first:
                rr = [r[:, [1, 0, 2]] for r in rr]
            rings_real.append(rr)
            for r in rr:
                self.lo, self.hi = np.minimum(self.lo, r.min(axis=0)), np.maximum(self.hi, r.max(axis=0))
        dec = 9 if lat_first else self.decimals
        thematic = v3 or lod >= 2  # CityGML 2.0 has boundary surfaces from LoD 2 on
        if not thematic and any(c in _CLASSES_2 for c in cls):
            self.dropped_classes += 1
        groups: dict = {}
        for i, (c, sid) in enumerate(zip(cls, sids)):
            key = (c if thematic and c in _CLASSES_2 else None, sid if thematic else None)
            groups.setdefault(key, []).append(i)
        pids = [self.ids.take(p.id or f"{gid}_poly{i}") if (p.id or solid) else None
                for i, p in enumerate(mesh.polygons)]
        boundary, loose, refs = [], [], []
        lp, L = dia["lod"], lod
        for n, ((c, sid), idx) in enumerate(sorted(groups.items(), key=lambda kv: (kv[0][0] is None, str(kv[0])))):
            polys = "".join(_polygon_xml(pids[i], rings_real[i], dec) for i in idx)
            if c is None:
                loose.append(polys)
                continue
            refs.extend(pids[i] for i in idx)
            el = dia["surface"](c)
            sgid = self.ids.take(sid or f"{gid}_{c}_{n}")
            boundary.append(f"<{dia['boundary']}><{el} gml:id={quoteattr(sgid)}><{lp}:lod{L}MultiSurface>"
                            f"<gml:MultiSurface>{polys}</gml:MultiSurface></{lp}:lod{L}MultiSurface>"
                            f"</{el}></{dia['boundary']}>")
        loose_xml = "".join(loose)
        geometry = ""
        if L == 0 and not v3:
            if loose_xml:
                geometry = (f"<bldg:lod0FootPrint><gml:MultiSurface>{loose_xml}</gml:MultiSurface>"
                            f"</bldg:lod0FootPrint>")
        elif (solid and L >= 1 and (refs or loose_xml)) or (v3 and L == 1 and loose_xml):
            members = "".join(f'<gml:surfaceMember xlink:href="#{r}"/>' for r in refs) + loose_xml
            geometry = (f"<{lp}:lod{L}Solid><gml:Solid><gml:exterior><{dia['shell']}>{members}</{dia['shell']}>"
                        f"</gml:exterior></gml:Solid></{lp}:lod{L}Solid>")
        elif loose_xml:
            geometry = (f"<{lp}:lod{L}MultiSurface><gml:MultiSurface>{loose_xml}</gml:MultiSurface>"
                        f"</{lp}:lod{L}MultiSurface>")
        if v3:
            return {"boundary": "".join(boundary), "early": geometry, "late": ""}
        early = geometry if L <= 2 else ""
        return {"early": early, "boundary": "".join(boundary), "late": geometry if L > 2 else ""}

    # -- one Building (with its parts) into the document
    def flush(self, group):
        if group is None:
            return
        parts = "".join(f"<{self.dia['part']}>{self._object('bldg:BuildingPart', gid, body, attrs, '')}"
                        f"</{self.dia['part']}>" for gid, body, attrs in group.parts)
        empty = {"early": "", "boundary": "", "late": ""}
        member = ("<core:cityObjectMember>"
                  + self._object("bldg:Building", group.gid, group.own or empty, group.attrs, parts)
                  + "</core:cityObjectMember>\n")
        self.prefixes.update(k for k in ("gen", "xAL") if k not in self.prefixes and f"<{k}:" in member)
        self.members.append(member)

    def _object(self, tag, gid, body, attrs, parts) -> str:
        a = _attribute_xml(attrs or {}, self.version) if self.attributes else {}
        head = a.get("names", "") + a.get("generic", "")
        if self.version == "3.0":
            inner = (head + body["boundary"] + body["early"] + a.get("props", "") + a.get("address", "") + parts)
        else:
            inner = (head + a.get("props", "") + body["early"] + body["boundary"] + body["late"] + parts
                     + a.get("address", ""))
        return f"<{tag} gml:id={quoteattr(gid)}>{inner}</{tag}>"

    def finish(self):
        if self.dropped_classes:
            log.warning("%s: CityGML 2.0 has no thematic surfaces below LoD 2: the classes of %d LoD 0/1 "
                        "building(s) are not written (write version='3.0', or lod=2, to keep them)",
                        self.path, self.dropped_classes)
        if self.lod4:
            log.warning("%s: CityGML 3.0 has no LoD 4: %d building(s) written as LoD 3", self.path, self.lod4)
        # the generics and xAL namespaces (and the generics schema) only when used
        ns = " ".join(f'xmlns:{k}="{v}"' for k, v in self.dia["ns"].items()
                      if k not in ("gen", "xAL") or k in self.prefixes)
        schema = self.dia["schema"] + (" " + self.dia["gen_schema"] if "gen" in self.prefixes else "")
        srs_attr = f' srsName={quoteattr(self.srs)}' if self.srs else ""
        with atomic_output(self.path, self.inputs) as tmp, open(tmp, "w", encoding="utf-8") as out:
            out.write('<?xml version="1.0" encoding="UTF-8"?>\n')
            out.write(f'<core:CityModel {ns} xsi:schemaLocation="{schema}">\n')
            if np.isfinite(self.lo).all():
                out.write(f'<gml:boundedBy><gml:Envelope{srs_attr} srsDimension="3">'
                          f'<gml:lowerCorner>{" ".join(map(repr, self.lo.tolist()))}</gml:lowerCorner>'
                          f'<gml:upperCorner>{" ".join(map(repr, self.hi.tolist()))}</gml:upperCorner>'
                          f'</gml:Envelope></gml:boundedBy>\n')
            out.writelines(self.members)
            out.write("</core:CityModel>\n")


def _auto_version(meshes, classes, lod, path) -> str:
    """"3.0" when a building written below LoD 2 has classes (2.0 cannot hold them), else "2.0"."""
    n = 0
    for mesh in meshes:
        if (int(lod) if lod is not None else _mesh_lod(mesh)) >= 2:
            continue
        cls = _per_polygon(classes, mesh, [p.truth for p in mesh.polygons])
        n += any(c in _CLASSES_2 for c in cls)
    if n:
        log.warning("%s: written as CityGML 3.0: %d building(s) of LoD 0/1 carry roof/wall/ground "
                    "classes, which CityGML 2.0 has no place for (version='2.0' / --citygml-version 2.0 "
                    "writes 2.0 without them)", path, n)
        return "3.0"
    return "2.0"


def _mesh_lod(mesh) -> int:
    """The LoD a mesh was read at, as a CityGML LoD (``"2.2"`` -> 2); 2 when unknown."""
    v = mesh.attributes.get("lod")
    try:
        lod = int(float(v))
    except (TypeError, ValueError):
        return 2
    return lod if 0 <= lod <= 4 else 2


def _per_polygon(spec, mesh, default):
    if spec is None:
        return list(default)
    vals = spec(mesh) if callable(spec) else spec[mesh.id]
    vals = list(vals)
    if len(vals) != len(mesh.polygons):
        raise ValueError(f"{len(vals)} values for the {len(mesh.polygons)} polygons of building {mesh.id}")
    return vals


def _xml_id(s) -> str:
    """A valid xs:ID from any string (letters, digits, _ - .; not starting with a digit)."""
    t = re.sub(r"[^A-Za-z0-9_.\-]", "_", str(s))
    return t if re.match(r"[A-Za-z_]", t) else "id_" + t


def _polygon_xml(gid, rings, decimals):
    ident = f" gml:id={quoteattr(gid)}" if gid else ""
    ext = f'<gml:exterior><gml:LinearRing><gml:posList srsDimension="3">{_poslist(rings[0], decimals)}' \
          f'</gml:posList></gml:LinearRing></gml:exterior>'
    ints = "".join(f'<gml:interior><gml:LinearRing><gml:posList srsDimension="3">{_poslist(r, decimals)}'
                   f'</gml:posList></gml:LinearRing></gml:interior>' for r in rings[1:])
    return f"<gml:surfaceMember><gml:Polygon{ident}>{ext}{ints}</gml:Polygon></gml:surfaceMember>"


# ------------------------------------------------------------- attributes out
def _text(v) -> str:
    return escape(_BAD_XML_CHARS.sub("", str(v)))


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_number(v) -> bool:
    return (_is_int(v) or isinstance(v, (float, np.floating))) and math.isfinite(float(v))


def _double(v) -> str:
    f = float(v)
    return "NaN" if math.isnan(f) else ("INF" if f == math.inf else ("-INF" if f == -math.inf else repr(f)))


def _attribute_xml(attrs: dict, version: str) -> dict:
    """XML pieces of an object's attributes: names, generic, props (in the schema's
    order) and address; a value that does not fit its property goes to generic."""
    v3 = version == "3.0"
    a = dict(attrs)
    names = a.pop("name", None)
    address = a.get("address")
    if isinstance(address, dict) or (isinstance(address, list) and address
                                     and all(isinstance(x, dict) for x in address)):
        del a["address"]
    else:
        address = None  # not an address of fields: a generic attribute
    for what in ("Construction", "Demolition"):
        year, date = f"yearOf{what}", f"dateOf{what}"
        if v3 and year in a and date not in a and _is_int(a[year]) and a[year] >= 0:
            a[date] = f"{int(a.pop(year)):04d}-01-01"
        elif not v3 and date in a and year not in a and isinstance(a[date], str) and _DATE.match(a[date]):
            a[year] = int(re.match(r"-?\d+", a.pop(date)).group(0))
    props = []
    for key in _ORDER[version]:
        if key in a:
            xml = _property_xml(key, a[key], v3)
            if xml is not None:
                props.append(xml)
                del a[key]
    gml_names = names if isinstance(names, list) else ([] if names is None else [names])
    return {"names": "".join(f"<gml:name>{_text(n)}</gml:name>" for n in gml_names),
            "generic": "".join(_generic_xml(str(k), v, v3) for k, v in a.items()),
            "props": "".join(props),
            "address": _address_xml(address, v3)}


def _property_xml(key, value, v3):
    """The element(s) of one simple property, or None when the value does not fit its type."""
    ns = "con" if key in ("dateOfConstruction", "dateOfDemolition", "measuredHeight") and v3 else "bldg"
    if key in ("class", "roofType", "function", "usage"):
        vals = value if isinstance(value, list) and key in _REPEATED else [value]
        if not vals or not all(isinstance(v, str) or _is_int(v) for v in vals):
            return None
        return "".join(f"<{ns}:{key}>{_text(v)}</{ns}:{key}>" for v in vals)
    if key in ("yearOfConstruction", "yearOfDemolition"):
        if _is_int(value) and value >= 0:
            return f"<{ns}:{key}>{int(value):04d}</{ns}:{key}>"
        if isinstance(value, str) and _GYEAR.match(value):
            return f"<{ns}:{key}>{_text(value)}</{ns}:{key}>"
        return None
    if key in ("dateOfConstruction", "dateOfDemolition"):
        return f"<{ns}:{key}>{value}</{ns}:{key}>" if isinstance(value, str) and _DATE.match(value) else None
    if key == "measuredHeight":
        if not _is_number(value):
            return None
        if v3:
            return ("<con:height><con:Height><con:highReference>highestRoofEdge</con:highReference>"
                    "<con:lowReference>lowestGroundPoint</con:lowReference><con:status>measured</con:status>"
                    f'<con:value uom="m">{_double(value)}</con:value></con:Height></con:height>')
        return f'<bldg:measuredHeight uom="m">{_double(value)}</bldg:measuredHeight>'
    if key in ("storeysAboveGround", "storeysBelowGround"):
        return f"<{ns}:{key}>{int(value)}</{ns}:{key}>" if _is_int(value) and value >= 0 else None
    if key in ("storeyHeightsAboveGround", "storeyHeightsBelowGround"):
        vals = value if isinstance(value, list) else [value]
        if not vals or not all(_is_number(v) or (isinstance(v, str) and v in _NIL) for v in vals):
            return None
        text = " ".join(v if isinstance(v, str) else _double(v) for v in vals)
        return f'<{ns}:{key} uom="m">{text}</{ns}:{key}>'
    return None


def _generic_xml(key: str, value, v3: bool) -> str:
    """One generic attribute (2.0 gen:xxxAttribute, 3.0 core:genericAttribute); '' for None
    or an empty set."""
    if value is None:
        return ""
    if isinstance(value, dict):
        inner = "".join(_generic_xml(str(k), v, v3) for k, v in value.items())
        if not inner:
            return ""
        if v3:
            inner = inner.replace("<core:genericAttribute>", "<gen:genericAttribute>") \
                         .replace("</core:genericAttribute>", "</gen:genericAttribute>")
            return (f"<core:genericAttribute><gen:GenericAttributeSet><gen:name>{_text(key)}</gen:name>"
                    f"{inner}</gen:GenericAttributeSet></core:genericAttribute>")
        return f"<gen:genericAttributeSet name={quoteattr(_BAD_XML_CHARS.sub('', key))}>{inner}" \
               f"</gen:genericAttributeSet>"
    if isinstance(value, (bool, np.bool_)):
        typ, text = "string", "true" if value else "false"
    elif _is_int(value):
        typ, text = "int", str(int(value))
    elif isinstance(value, (float, np.floating)):
        typ, text = "double", _double(value)
    elif isinstance(value, str):
        typ, text = "string", value
    else:
        typ, text = "string", json.dumps(value, default=str, ensure_ascii=False)
    if v3:
        t = typ.capitalize()
        return (f"<core:genericAttribute><gen:{t}Attribute><gen:name>{_text(key)}</gen:name>"
                f"<gen:value>{_text(text)}</gen:value></gen:{t}Attribute></core:genericAttribute>")
    return (f"<gen:{typ}Attribute name={quoteattr(_BAD_XML_CHARS.sub('', key))}>"
            f"<gen:value>{_text(text)}</gen:value></gen:{typ}Attribute>")


def _address_xml(address, v3: bool) -> str:
    """bldg:address elements of an address dict (or a list of them); only the fields of
    ``_ADDRESS_FIELDS`` are written, '' when none of them is given."""
    if address is None:
        return ""
    out = []
    for a in (address if isinstance(address, list) else [address]):
        if not isinstance(a, dict):
            continue
        f = {k: _text(a[k]) for k in _ADDRESS_FIELDS if a.get(k) not in (None, "")}
        if not f:
            continue
        if v3:
            x = ""
            if "CountryName" in f:
                x += f"<xAL:Country><xAL:NameElement>{f['CountryName']}</xAL:NameElement></xAL:Country>"
            if "LocalityName" in f:
                x += f"<xAL:Locality><xAL:NameElement>{f['LocalityName']}</xAL:NameElement></xAL:Locality>"
            if "ThoroughfareName" in f or "ThoroughfareNumber" in f:
                x += "<xAL:Thoroughfare>"
                if "ThoroughfareName" in f:
                    x += f"<xAL:NameElement>{f['ThoroughfareName']}</xAL:NameElement>"
                if "ThoroughfareNumber" in f:
                    x += f"<xAL:Number>{f['ThoroughfareNumber']}</xAL:Number>"
                x += "</xAL:Thoroughfare>"
            if "PostalCodeNumber" in f:
                x += f"<xAL:PostCode><xAL:Identifier>{f['PostalCodeNumber']}</xAL:Identifier></xAL:PostCode>"
            out.append(f"<bldg:address><core:Address><core:xalAddress><xAL:Address>{x}</xAL:Address>"
                       f"</core:xalAddress></core:Address></bldg:address>")
            continue
        x = f"<xAL:CountryName>{f['CountryName']}</xAL:CountryName>" if "CountryName" in f else ""
        if set(f) - {"CountryName"}:
            x += '<xAL:Locality Type="Town">'
            if "LocalityName" in f:
                x += f"<xAL:LocalityName>{f['LocalityName']}</xAL:LocalityName>"
            if "ThoroughfareName" in f or "ThoroughfareNumber" in f:
                x += '<xAL:Thoroughfare Type="Street">'
                if "ThoroughfareNumber" in f:
                    x += f"<xAL:ThoroughfareNumber>{f['ThoroughfareNumber']}</xAL:ThoroughfareNumber>"
                if "ThoroughfareName" in f:
                    x += f"<xAL:ThoroughfareName>{f['ThoroughfareName']}</xAL:ThoroughfareName>"
                x += "</xAL:Thoroughfare>"
            if "PostalCodeNumber" in f:
                x += f"<xAL:PostalCode><xAL:PostalCodeNumber>{f['PostalCodeNumber']}</xAL:PostalCodeNumber>" \
                     f"</xAL:PostalCode>"
            x += "</xAL:Locality>"
        out.append(f"<bldg:address><core:Address><core:xalAddress><xAL:AddressDetails><xAL:Country>{x}"
                   f"</xAL:Country></xAL:AddressDetails></core:xalAddress></core:Address></bldg:address>")
    return "".join(out)


__all__ = ["read_citygml", "write_citygml", "srs_name_of"]
