"""CityGML 1.0 / 2.0 / 3.0 reader (streaming): the file, its buildings and their geometry properties.

The file is parsed with ``lxml.etree.iterparse``, which reports only the
elements the reader acts on (``_EVENT_TAGS``: the root, buildings, the
CityModel's members and its CRS): every Building that no other building holds
is read when its end tag arrives, and every member is cleared when it ends, so
memory follows the largest building, not the file. A root Building (a single
feature, as a WFS returns it) is read whole, its Envelope taken as the file's.
Every Building and BuildingPart becomes one ``BuildingMesh`` (a part's
``attributes["parent"]`` names its building); BuildingInstallations and
openings (Window, Door) join their owner.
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

How a mesh is built from the chosen geometries (coordinates, the one-geometry
rule, CRS) is in ``geometry``; the attributes read are listed in
``attributes``.
"""

from __future__ import annotations

import copy
import functools
import logging
import re

import numpy as np
from lxml import etree

from ...errors import GeometryError, InputError, NotACityModelError
from ...mesh import BuildingMesh
from .. import register_reader
from ..xmlsafe import (
    RECOVER_OPTIONS,
    XMLErrors,
    check_doctype,
    doctype_error,
    is_entity_error,
    not_well_formed,
    open_xml,
)
from .attributes import _object_attributes
from .elements import (
    OWNERS,
    SOLIDS,
    XLINK_HREF,
    _File,
    _gml_id,
    _local,
    _ns,
    _srs,
    _where,
)
from .geometry import _mesh_spec
from .members import open_member_range
from .walk import _SURFACE_TAGS, _context, _Ids, _linked, _scan, _surfaces

#: one logger for the format (reader and writer), named as before the split
log = logging.getLogger("citymesh_seg.io.citygml")

_VERSION_NS = re.compile(r"http://www\.opengis\.net/citygml/(?:[a-z]+/)?(\d\.\d)")
_LOD_PROP = re.compile(r"^lod([0-4])(Solid|MultiSolid|MultiSurface|Geometry|FootPrint|RoofEdge|CompositeSurface)$")


#: the ``lodN...`` geometry properties (the names ``_LOD_PROP`` matches), for ``iter``
_LOD_TAGS = tuple(
    f"{{*}}lod{n}{kind}"
    for n in range(5)
    for kind in ("Solid", "MultiSolid", "MultiSurface", "Geometry", "FootPrint", "RoofEdge", "CompositeSurface")
)


@functools.lru_cache(maxsize=1024)  # per tag, as ``attributes._tag_kind``
def _lod_of(tag: str) -> tuple:
    """(LoD, kind) of a ``lodN...`` property's tag (``_LOD_PROP``)."""
    m = _LOD_PROP.match(_local(tag))
    return int(m.group(1)), m.group(2)


@register_reader("CityGML", ".gml", ".citygml", ".xml", ".gml.gz", ".citygml.gz", ".xml.gz")
def read_citygml(path, meta: dict, lod=None, crs=None, target_crs=None, max_gzip_ratio=None, byte_range=None):
    """Yield one BuildingMesh per Building / BuildingPart of a CityGML file.

    Parameters
    ----------
    path : str, .gml / .citygml / .xml, optionally gzip-compressed
    meta : dict filled with ``version`` and ``crs`` (the file's CRS), and before each
        building's meshes with ``bytes_read`` (the input's bytes read so far, for progress)
    lod : int | None, the LoD to read (default: the highest one each building has)
    crs : str | pyproj.CRS | None, use this CRS instead of the file's srsName
    target_crs : metric CRS to convert coordinates to (default: the file's CRS,
        or the local UTM zone for a geographic CRS)
    max_gzip_ratio : a ``.gz`` file may expand this many times (``xmlsafe.GZIP_MAX_RATIO``)
    byte_range : (start, stop) from ``members.member_ranges``: read only the members
        in these bytes of the file (a chunk of a parallel run); None = the whole file

    A building whose content cannot be read (a dangling xlink, coordinates that are
    not numbers, a CRS that does not resolve) is reported (a warning, and
    ``meta["failed_buildings"]``: ``(building id, message)``) and skipped; the other
    buildings are read. Broken XML still fails the file.
    """
    st = _File(path, {"lod": lod, "crs": crs, "target_crs": target_crs})
    if lod is not None and not (isinstance(lod, (int, np.integer)) and 0 <= int(lod) <= 4):
        raise InputError(path, f"lod={lod!r} is not a CityGML LoD", fix="use 0, 1, 2, 3 or 4")
    f = open_xml(path, max_gzip_ratio) if byte_range is None else open_member_range(path, *byte_range)
    meta.setdefault("failed_buildings", [])
    first_error, n_read = None, 0
    pending, n_polygons = [], 0  # mesh specs read and not yet built: (spec, building id, line, bytes read)
    try:
        # events only for the elements the reader acts on (most of a file is geometry
        # it reads through the tree): the root, buildings, and the members of a CityModel
        ctx = etree.iterparse(f, events=("start", "end"), tag=_EVENT_TAGS, **RECOVER_OPTIONS)
        errors = XMLErrors(path, ctx, log)
        root = None
        owner_root = False  # a root Building (a single feature, as from a WFS): read whole when it ends
        try:
            for event, el in ctx:
                if root is None:
                    root = _root_of(el)
                    errors.check()  # "<nope": broken XML, not an unknown root
                    check_doctype(root, path)
                    _check_root(st, root)
                    owner_root = _local(root.tag) in OWNERS
                    meta["version"] = st.version
                if event == "start":
                    if st.version is None:
                        m = _VERSION_NS.match(_ns(el))
                        if m:
                            st.version = meta["version"] = m.group(1)
                    continue
                if owner_root and el is not root:
                    continue  # a root Building's own content: read with it
                parent = el.getparent()
                top = parent is root  # a member of the CityModel
                name = _local(el.tag)
                read = el if owner_root else _top_building(el, name, root, top)
                if read is None and not top:
                    continue
                errors.check()  # before the member is used: a broken member is never read
                if st.srs_name is None:
                    if owner_root:  # a root Building's Envelope is the file's
                        _file_envelope(st, meta, next(el.iterchildren("{*}boundedBy"), None))
                    else:
                        _root_envelope(st, meta, root)
                if read is not None:
                    try:
                        specs = list(_read_building(st, read))
                    except InputError as exc:  # this building only: the others are read
                        _building_failed(meta, path, read, exc)
                        first_error = first_error or exc
                        specs = []
                    if specs:
                        n_read += len(specs)
                        at = _consumed(f)  # the building's own bytes, for progress as its mesh is yielded
                        pending += [(s, _gml_id(read), read.sourceline, at) for s in specs]
                        n_polygons += sum(len(s["polygons"]) for s in specs)
                    if len(pending) >= GROUP_MESHES or n_polygons >= GROUP_POLYGONS:
                        yield from _built(meta, path, pending)
                        pending, n_polygons = [], 0
                    if not top:  # read: cleared, and what ended before it in its member (a
                        el.clear()  # gml:featureMembers of every building) goes too
                        while el.getprevious() is not None:
                            del parent[0]
                        continue
                elif name in ("engineeringCRS", "EngineeringCRS", "metaDataProperty"):
                    _read_local_crs(st, el)
                el.clear()
                while el.getprevious() is not None:
                    del root[0]
        except etree.XMLSyntaxError as exc:
            done, pending = pending, []
            yield from _built(meta, path, done)  # read before the break, as they came
            if is_entity_error(exc.msg):
                raise doctype_error(path) from None
            errors.check()
            line = exc.position[0] if exc.position else getattr(exc, "lineno", None)
            raise not_well_formed(path, exc.msg, line) from None
        errors.check()
        if root is not None and st.srs_name is None and not owner_root:
            _root_envelope(st, meta, root)  # a CityModel with no member after its Envelope
        if root is None:
            if ctx.root is None:
                raise InputError(path, "empty document", fix="the file is not XML")
            check_doctype(ctx.root, path)
            _check_root(st, ctx.root)  # a root the reader has no event for: not a CityModel
            meta["version"] = st.version
        done, pending = pending, []
        yield from _built(meta, path, done)
        if first_error is not None and n_read == 0:
            # nothing could be read: the file's error, not an empty result
            n = len(meta["failed_buildings"])
            if n > 1:
                first_error.args = (f"{first_error.args[0]} (and {n - 1} more building(s) that failed)",)
            raise first_error
    except InputError:
        # the file fails here (broken XML after some members): the buildings read
        # before it still come first, as they did when each was yielded at once
        done, pending = pending, []
        yield from _built(meta, path, done)
        raise
    finally:
        f.close()


#: meshes are built in groups (``BuildingMesh.from_polygons_many``) of up to this
#: many meshes or polygons: most buildings have a few dozen polygons, where
#: triangulating each alone is nearly all per-call overhead
GROUP_MESHES, GROUP_POLYGONS = 32, 20_000


def _built(meta, path, pending):
    """Yield the meshes of ``pending`` specs, built in one pass, each with
    ``meta["bytes_read"]`` where its building ended; a mesh that cannot be built
    fails its building alone (the group is then built mesh by mesh)."""
    if not pending:
        return
    try:
        meshes = BuildingMesh.from_polygons_many([p[0] for p in pending])
    except (InputError, ValueError):
        meshes = None
    for i, (spec, bid, line, at) in enumerate(pending):
        meta["bytes_read"] = at
        mesh = meshes[i] if meshes is not None else None
        if mesh is None:
            try:
                mesh = BuildingMesh.from_polygons(**spec)
            except InputError as exc:
                _building_failed_id(meta, path, bid or f"Building (line {line})", exc)
                continue
        if meta.get("crs") is None:
            meta["crs"] = mesh.source_crs
        yield mesh


def _consumed(f) -> int:
    """Bytes of the input read so far (on disk: compressed bytes for ``.gz``), for
    progress by bytes (``meta["bytes_read"]``); the parser reads ahead in blocks."""
    c = getattr(f, "consumed", None) or getattr(getattr(f, "raw", None), "consumed", None)
    return int(c() if c is not None else f.tell())


def _building_failed(meta, path, bldg, exc) -> None:
    _building_failed_id(meta, path, _gml_id(bldg) or f"Building (line {bldg.sourceline})", exc)


def _building_failed_id(meta, path, bid, exc) -> None:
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
        raise NotACityModelError(
            st.path,
            f"unknown root element <{root.tag}>",
            where=f"line {root.sourceline}",
            fix="a CityGML file has a core:CityModel root",
        )
    m = _VERSION_NS.match(ns)
    st.version = m.group(1) if m else None
    if st.version is None:
        for uri in (root.nsmap or {}).values():
            m = _VERSION_NS.match(uri or "")
            if m:
                st.version = m.group(1)
                break


def _file_envelope(st: _File, meta, bounded_by) -> None:
    """The file's srsName / srsDimension (and ``meta["crs"]``) from its gml:boundedBy."""
    env = next(bounded_by.iterchildren(), None) if bounded_by is not None else None
    if env is not None:
        st.srs_name = env.get("srsName")
        st.srs_dim = env.get("srsDimension")
        if st.srs_name and not st.srs_name.startswith("#") and meta.get("crs") is None:
            meta["crs"] = _srs(st, st.srs_name, env).crs


def _root_envelope(st: _File, meta, root) -> None:
    """``_file_envelope`` of each ``boundedBy`` child of the CityModel parsed so far (in
    any namespace; the members before the current one are already cleared), until
    one gives the srsName: before a member is used, so its buildings have the file's
    CRS when it is the only one they name."""
    for bounded_by in root.iterchildren("{*}boundedBy"):
        _file_envelope(st, meta, bounded_by)
        if st.srs_name is not None:
            return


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
            raise GeometryError(st.path, f"anchor of local CRS {cid!r} is not numbers", where=_where(anchor)) from None
        if len(off) < 2:
            continue
        off = np.r_[off, np.zeros(3 - len(off))][:3]
        st.local_crs[cid] = (anchor.get("codeSpace") or "", off)


#: the elements whose events the reader takes (``iterparse(tag=...)``): the roots it
#: reads, buildings, the CityModel members it reads or clears, and the file's local
#: CRSs. Not ``boundedBy``: the thematic surfaces of every building are in a
#: ``bldg:boundedBy`` (two events each that the reader would not act on, a tenth of
#: the reading time of an LoD2 file); the file's Envelope is looked up among the
#: CityModel's children instead (``_root_envelope``).
_EVENT_TAGS = tuple(
    f"{{*}}{n}"
    for n in (
        "CityModel",
        *sorted(OWNERS),
        "cityObjectMember",
        "featureMember",
        "featureMembers",
        "appearanceMember",
        "engineeringCRS",
        "EngineeringCRS",
        "metaDataProperty",
    )
)


def _root_of(el):
    while True:
        up = el.getparent()
        if up is None:
            return el
        el = up


def _top_building(el, name, root, top):
    """``el`` when it is a building the reader reads at its end: a Building inside no
    other Building / BuildingPart, or a BuildingPart that is itself a CityModel
    member; else None."""
    if name == "BuildingPart":
        return el if top else None
    if name != "Building":
        return None
    anc = el.getparent()
    while anc is not None and anc is not root:
        if _local(anc.tag) in OWNERS:
            return None  # nested: read with the building that holds it
        anc = anc.getparent()
    return el


class _Geom:
    """One ``lodN...`` geometry property of an object at one LoD.

    polys : polygon elements it reaches (through xlinks too), each once, in reach order
    semantic : the property belongs to a thematic surface (or an opening in one)
    solid : "Solid" / "CompositeSolid" / "MultiSolid" for solid geometries, else None
    """

    __slots__ = ("prop", "lod", "polys", "semantic", "solid", "_desc")

    def __init__(self, prop, lod, polys, semantic, solid, desc):
        self.prop, self.lod, self.polys = prop, lod, polys
        self.semantic, self.solid, self._desc = semantic, solid, desc

    @property
    def desc(self) -> str:
        """'lod2Solid Solid 'S1' (line 42)' for messages; made when a message needs it
        (``desc`` given as (property, element named)), while the building is read."""
        if not isinstance(self._desc, str):
            prop, el = self._desc
            self._desc = f"{_local(prop.tag)} {_where(el)}"
        return self._desc


def _read_building(st: _File, bldg):
    """The mesh specs (``_mesh_spec``: the building's own and one per BuildingPart) of
    one Building element."""
    with_id, links, srs_inside = _scan(bldg)
    ids = _Ids(with_id)
    thematic: dict = {}  # polygon element -> its thematic surface (name, id), where a geometry holds it
    first_owner: dict = {}  # polygon element -> owner of the first geometry that reaches it
    order: dict = {}  # polygon element -> rank of its first reach (file order)
    geoms: dict = {}  # owner -> [_Geom]
    linked = _linked(bldg, links)
    for prop in bldg.iter(*_LOD_TAGS):
        lod_kind = _lod_of(prop.tag)
        owner, them = _context(prop, bldg)
        if owner is None:
            continue
        polys = []
        if prop in linked:
            for poly, inside in _surfaces(st, prop, ids):
                if poly not in order:
                    order[poly] = len(order)
                    first_owner[poly] = owner
                if inside:  # no thematic surface lies between a property and its own geometry
                    thematic[poly] = them
                if first_owner[poly] is owner:
                    polys.append(poly)
            polys = list(dict.fromkeys(polys))
        else:  # its own surface elements, each once: all inside it
            for poly in prop.iter(*_SURFACE_TAGS):
                if poly not in order:
                    order[poly] = len(order)
                    first_owner[poly] = owner
                thematic[poly] = them
                if first_owner[poly] is owner:
                    polys.append(poly)
        if polys:
            g = _geom(prop, *lod_kind, polys, them[0] is not None, ids)
            geoms.setdefault(owner, []).append(g)
    owners = [bldg] + [e for e in bldg.iter("{*}BuildingPart") if e is not bldg]
    bid = _gml_id(bldg)
    parent = None
    plain = not srs_inside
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
        yield _mesh_spec(
            st,
            bldg,
            plain,
            owner,
            _ranked([g for g in gs if g.lod == lod]),
            lod,
            available,
            order,
            thematic,
            _object_attributes(st, owner),
            (parent[0], parent[1], copy.deepcopy(parent[2])) if owner is not bldg else None,
        )


def _geom(prop, lod, kind, polys, semantic, ids) -> _Geom:
    """The _Geom of one ``lodN...`` property (``kind``: Solid, MultiSurface, ...)."""
    child = None
    for c in prop:
        if isinstance(c.tag, str):
            child = c
            break
    geometry = child
    href = prop.get(XLINK_HREF)
    if geometry is None and href is not None and href.startswith("#"):
        geometry = ids.get(href[1:])  # <bldg:lod2Solid xlink:href="#solid"/>
    solid = None
    if kind in ("Solid", "MultiSolid", "Geometry") and geometry is not None and _local(geometry.tag) in SOLIDS:
        solid = _local(geometry.tag)
    return _Geom(prop, lod, polys, semantic, solid, (prop, child if child is not None else prop))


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
