"""CityGML 2.0 / 3.0 writer.

``write_citygml`` writes CityGML 2.0 (default) or 3.0, valid against the official
schemas (building, generics and the xAL address schema):

- LoD: ``attributes["lod"]`` of each mesh (``int(float(lod))``), 2 when absent;
  an explicit ``lod=`` wins. CityGML 2.0 has no thematic surfaces below LoD 2:
  LoD 1 is written as ``lod1Solid`` / ``lod1MultiSurface`` and LoD 0 as
  ``lod0FootPrint`` (RoofSurface polygons as ``lod0RoofEdge``: ``generalize.lod0``)
  without ``boundedBy`` (other classes are not written; one warning says how many
  buildings lost them). CityGML 3.0 carries thematic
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
  parent are gathered as they come (CityJSON lists them in any order) while
  their Building is open (``stream``: within 64 Buildings of its first piece);
  the Building is placed where its parent or first part came.
- Every gml:id written is a valid, unique xs:ID (``io/xmlids.py``: characters
  outside letters, digits, ``_ - .`` become ``_``, ``id_`` is put before an id
  that does not start with a letter, and an id already used in the document,
  also one that became equal to another by that rule, gets a suffix ``_2``,
  ``_3``, ...).

The attributes are turned into XML in ``attribute_xml``; ``write_citygml`` is a
thin wrapper over ``stream.CityGMLStream``, which documents the rules of a run
written building by building (Envelope, output CRS, version, ids).
"""

from __future__ import annotations

import logging
import os
import shutil
from xml.sax.saxutils import quoteattr

import numpy as np

from ... import georef
from ...classes import BOUNDARY_2, SurfaceClass
from ...errors import CRSError
from ...mesh import BuildingMesh
from ...result import Segmentation
from .. import register_writer
from ..atomic import atomic_output, check_output_path, input_paths
from ..results import as_meshes
from ..xmlids import XmlIds
from .attribute_xml import _attribute_xml

#: one logger for the format (reader and writer), named as before the split
log = logging.getLogger("citymesh_seg.io.citygml")

_XLINK_XSI = {"xlink": "http://www.w3.org/1999/xlink", "xsi": "http://www.w3.org/2001/XMLSchema-instance"}
#: per output version: namespaces, schema location, and how a building's boundary
#: surfaces, LoD geometry, solids and parts are spelled (2.0: bldg:boundedBy /
#: bldg:lodN... / gml:CompositeSurface shells; 3.0: core:boundary with con:/core:
#: surfaces / core:lodN... / gml:Shell)
_DIALECTS = {
    "2.0": {
        "ns": {
            "core": "http://www.opengis.net/citygml/2.0",
            "bldg": "http://www.opengis.net/citygml/building/2.0",
            "gen": "http://www.opengis.net/citygml/generics/2.0",
            "gml": "http://www.opengis.net/gml",
            "xAL": "urn:oasis:names:tc:ciq:xsdschema:xAL:2.0",
            **_XLINK_XSI,
        },
        "schema": "http://www.opengis.net/citygml/building/2.0 "
        "http://schemas.opengis.net/citygml/building/2.0/building.xsd",
        "gen_schema": "http://www.opengis.net/citygml/generics/2.0 "
        "http://schemas.opengis.net/citygml/generics/2.0/generics.xsd",
        "boundary": "bldg:boundedBy",
        "lod": "bldg",
        "surface": lambda c: f"bldg:{c}",
        "shell": "gml:CompositeSurface",
        "part": "bldg:consistsOfBuildingPart",
    },
    "3.0": {
        "ns": {
            "core": "http://www.opengis.net/citygml/3.0",
            "bldg": "http://www.opengis.net/citygml/building/3.0",
            "con": "http://www.opengis.net/citygml/construction/3.0",
            "gen": "http://www.opengis.net/citygml/generics/3.0",
            "gml": "http://www.opengis.net/gml/3.2",
            "xAL": "urn:oasis:names:tc:ciq:xal:3",
            **_XLINK_XSI,
        },
        "schema": "http://www.opengis.net/citygml/building/3.0 "
        "http://schemas.opengis.net/citygml/building/3.0/building.xsd",
        "gen_schema": "http://www.opengis.net/citygml/generics/3.0 "
        "http://schemas.opengis.net/citygml/generics/3.0/generics.xsd",
        "boundary": "core:boundary",
        "lod": "core",
        "surface": lambda c: f"core:{c}" if c == SurfaceClass.CLOSURE else f"con:{c}",
        "shell": "gml:Shell",
        "part": "bldg:buildingPart",
    },
}
#: the classes written as thematic surfaces (what CityGML 2.0 has as building boundary surfaces)
_CLASSES_2 = BOUNDARY_2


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


def check_options(version, lod) -> None:
    """ValueError for a version or LoD CityGML does not have."""
    if version is not None and str(version) not in _DIALECTS:
        raise ValueError(f"version={version!r}: CityGML {', '.join(_DIALECTS)} can be written")
    if lod is not None and not (isinstance(lod, (int, np.integer)) and 0 <= int(lod) <= 4):
        raise ValueError(f"lod={lod!r}: CityGML LoDs are 0, 1, 2, 3 and 4")


@register_writer("CityGML", ".gml", ".citygml", ".xml")
def write_citygml(
    meshes,
    path,
    to_crs=None,
    classes=None,
    surface_ids=None,
    lod=None,
    decimals=3,
    version=None,
    attributes=True,
    facets=True,
):
    """Write buildings as CityGML 2.0 (or 3.0) with semantic boundary surfaces.

    What is written (LoD, solids, attributes, BuildingParts) is described in the
    module docstring.

    Parameters
    ----------
    meshes : BuildingMesh, Segmentation or an iterable of them (their source
        ``polygons`` are written, holes kept; a Segmentation's classes, see
        ``io/results.py``); BuildingPart meshes go into their parent
    path : output file; refused if it is one of the inputs
    to_crs : CRS of the output (default: the first building's ``source_crs``;
        see ``stream`` for buildings in other CRSs)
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
        LoD 0/1 thematic surfaces): then 3.0, with a warning (this function sees
        every building; ``CityGMLStream`` decides from the first one)
    attributes : bool, write the name, building properties, generic attributes
        and address of ``attributes["attributes"]`` (and ``parent_attributes``)
    facets : bool, a triangle soup's Segmentation written as a polygon per planar facet
        of one class (default; ``facets.facet_mesh``, an ``lod2Solid`` when closed), or
        False: a polygon per triangle (``--triangles``)
    """
    check_options(version, lod)
    path = os.fspath(path)
    items = [meshes] if isinstance(meshes, (BuildingMesh, Segmentation)) else list(meshes)
    check_output_path(path, input_paths(items))  # before any work or warning
    if version is None:  # this call sees every building: the rule of the whole run (see stream)
        version = _auto_version(items, classes, lod, path)
    from .stream import CityGMLStream

    with CityGMLStream(
        path,
        to_crs=to_crs,
        classes=classes,
        surface_ids=surface_ids,
        lod=lod,
        decimals=decimals,
        version=version,
        attributes=attributes,
        facets=facets,
    ) as sink:
        sink.write(items)
    return path


class _Writer:
    """Serializer of one output: members go to ``out`` (the body file) as they are
    flushed; kept: their envelope, the ids and the namespace prefixes used."""

    def __init__(self, version, path, to_crs, lod, decimals, attributes, out=None):
        self.version, self.dia = version, _DIALECTS[version]
        self.path, self.to_crs, self.lod, self.decimals = path, to_crs, lod, decimals
        self.attributes = attributes
        self.ids = XmlIds()  # the last suffix of each id kept: a repeated file costs no rescans
        self.out = out  # text file the members are written to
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
        dst = georef.as_crs(dst, name="to_crs")
        name = srs_name_of(dst) if dst is not None else None
        self.srs = self.srs or name
        lat_first = dst is not None and georef.is_geographic(dst)
        lod = self.lod if self.lod is not None else _mesh_lod(mesh)
        if v3 and lod == 4:
            lod = 3
            self.lod4 += 1
        solid = "Solid" in (mesh.attributes.get("geometry_types") or ())
        cls = _per_polygon(classes, mesh, [p.truth for p in mesh.polygons])
        sids = _per_polygon(
            surface_ids,
            mesh,
            [p.truth_surface for p in mesh.polygons] if classes is None else [None] * len(mesh.polygons),
        )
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
        if not thematic and _loses_classes(cls, lod):
            self.dropped_classes += 1
        groups: dict = {}
        for i, (c, sid) in enumerate(zip(cls, sids)):
            key = (c if thematic and c in _CLASSES_2 else None, sid if thematic else None)
            groups.setdefault(key, []).append(i)
        pids = [
            self.ids.take(p.id or f"{gid}_poly{i}") if (p.id or solid) else None for i, p in enumerate(mesh.polygons)
        ]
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
            boundary.append(
                f"<{dia['boundary']}><{el} gml:id={quoteattr(sgid)}><{lp}:lod{L}MultiSurface>"
                f"<gml:MultiSurface>{polys}</gml:MultiSurface></{lp}:lod{L}MultiSurface>"
                f"</{el}></{dia['boundary']}>"
            )
        loose_xml = "".join(loose)
        geometry = ""
        if L == 0 and not v3:  # roof polygons are the roof edge, the others the footprint
            edge = "".join(_polygon_xml(pids[i], rings_real[i], dec) for i, c in enumerate(cls) if c == "RoofSurface")
            foot = "".join(_polygon_xml(pids[i], rings_real[i], dec) for i, c in enumerate(cls) if c != "RoofSurface")
            geometry = "".join(
                f"<bldg:{tag}><gml:MultiSurface>{xml}</gml:MultiSurface></bldg:{tag}>"
                for tag, xml in (("lod0FootPrint", foot), ("lod0RoofEdge", edge))
                if xml
            )
        elif (solid and L >= 1 and (refs or loose_xml)) or (v3 and L == 1 and loose_xml):
            members = "".join(f'<gml:surfaceMember xlink:href="#{r}"/>' for r in refs) + loose_xml
            geometry = (
                f"<{lp}:lod{L}Solid><gml:Solid><gml:exterior><{dia['shell']}>{members}</{dia['shell']}>"
                f"</gml:exterior></gml:Solid></{lp}:lod{L}Solid>"
            )
        elif loose_xml:
            geometry = (
                f"<{lp}:lod{L}MultiSurface><gml:MultiSurface>{loose_xml}</gml:MultiSurface></{lp}:lod{L}MultiSurface>"
            )
        if v3:
            return {"boundary": "".join(boundary), "early": geometry, "late": ""}
        early = geometry if L <= 2 else ""
        return {"early": early, "boundary": "".join(boundary), "late": geometry if L > 2 else ""}

    # -- one Building (with its parts) into the document
    def flush(self, group):
        if group is None:
            return
        parts = "".join(
            f"<{self.dia['part']}>{self._object('bldg:BuildingPart', gid, body, attrs, '')}</{self.dia['part']}>"
            for gid, body, attrs in group.parts
        )
        empty = {"early": "", "boundary": "", "late": ""}
        member = (
            "<core:cityObjectMember>"
            + self._object("bldg:Building", group.gid, group.own or empty, group.attrs, parts)
            + "</core:cityObjectMember>\n"
        )
        self.prefixes.update(k for k in ("gen", "xAL") if k not in self.prefixes and f"<{k}:" in member)
        self.out.write(member)

    def _object(self, tag, gid, body, attrs, parts) -> str:
        a = _attribute_xml(attrs or {}, self.version) if self.attributes else {}
        head = a.get("names", "") + a.get("generic", "")
        if self.version == "3.0":
            inner = head + body["boundary"] + body["early"] + a.get("props", "") + a.get("address", "") + parts
        else:
            inner = (
                head
                + a.get("props", "")
                + body["early"]
                + body["boundary"]
                + body["late"]
                + parts
                + a.get("address", "")
            )
        return f"<{tag} gml:id={quoteattr(gid)}>{inner}</{tag}>"

    def finish(self, body, inputs=()):
        """Write the document to ``path`` (atomic): header with the Envelope, the
        members of the file ``body`` (copied, not read into memory), footer."""
        if self.dropped_classes:
            log.warning(
                "%s: CityGML 2.0 has no thematic surfaces below LoD 2: the classes of %d LoD 0/1 "
                "building(s) are not written (write version='3.0', or lod=2, to keep them)",
                self.path,
                self.dropped_classes,
            )
        if self.lod4:
            log.warning("%s: CityGML 3.0 has no LoD 4: %d building(s) written as LoD 3", self.path, self.lod4)
        # the generics and xAL namespaces (and the generics schema) only when used
        ns = " ".join(
            f'xmlns:{k}="{v}"' for k, v in self.dia["ns"].items() if k not in ("gen", "xAL") or k in self.prefixes
        )
        schema = self.dia["schema"] + (" " + self.dia["gen_schema"] if "gen" in self.prefixes else "")
        srs_attr = f" srsName={quoteattr(self.srs)}" if self.srs else ""
        head = ['<?xml version="1.0" encoding="UTF-8"?>\n', f'<core:CityModel {ns} xsi:schemaLocation="{schema}">\n']
        if np.isfinite(self.lo).all():
            head.append(
                f'<gml:boundedBy><gml:Envelope{srs_attr} srsDimension="3">'
                f"<gml:lowerCorner>{' '.join(map(repr, self.lo.tolist()))}</gml:lowerCorner>"
                f"<gml:upperCorner>{' '.join(map(repr, self.hi.tolist()))}</gml:upperCorner>"
                f"</gml:Envelope></gml:boundedBy>\n"
            )
        with atomic_output(self.path, inputs) as tmp, open(tmp, "wb") as out, open(body, "rb") as src:
            out.write("".join(head).encode("utf-8"))
            shutil.copyfileobj(src, out, 1 << 20)
            out.write(b"</core:CityModel>\n")


def needs_3(mesh, classes, lod) -> bool:
    """True when ``mesh`` is written below LoD 2 and carries classes (``classes``: the
    per-polygon spec of ``as_meshes``), which CityGML 2.0 cannot hold."""
    L = int(lod) if lod is not None else _mesh_lod(mesh)
    return L < 2 and _loses_classes(_per_polygon(classes, mesh, [p.truth for p in mesh.polygons]), L)


def _loses_classes(cls, lod) -> bool:
    """CityGML 2.0 below LoD 2 has no place for these classes: LoD 1 for none, LoD 0 for
    classes other than RoofSurface (``lod0RoofEdge``) and GroundSurface (``lod0FootPrint``)."""
    keeps = ("RoofSurface", "GroundSurface") if lod == 0 else ()
    return any(c in _CLASSES_2 and c not in keeps for c in cls)


def warn_version_3(path, n, rule="") -> None:
    log.warning(
        "%s: written as CityGML 3.0%s: %d building(s) of LoD 0/1 carry roof/wall/ground "
        "classes, which CityGML 2.0 has no place for (version='2.0' / --citygml-version 2.0 "
        "writes 2.0 without them)",
        path,
        rule,
        n,
    )


def _auto_version(items, classes, lod, path) -> str:
    """ "3.0" when a building written below LoD 2 has classes (2.0 cannot hold them), else "2.0"."""
    n = 0
    for it in items:
        mesh = getattr(it, "mesh", it)
        if (int(lod) if lod is not None else _mesh_lod(mesh)) < 2:
            _, cls, _ = as_meshes(it, classes, None)
            n += needs_3(mesh, cls, lod)
    if n:
        warn_version_3(path, n)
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


def _polygon_xml(gid, rings, decimals):
    ident = f" gml:id={quoteattr(gid)}" if gid else ""
    ext = (
        f'<gml:exterior><gml:LinearRing><gml:posList srsDimension="3">{_poslist(rings[0], decimals)}'
        f"</gml:posList></gml:LinearRing></gml:exterior>"
    )
    ints = "".join(
        f'<gml:interior><gml:LinearRing><gml:posList srsDimension="3">{_poslist(r, decimals)}'
        f"</gml:posList></gml:LinearRing></gml:interior>"
        for r in rings[1:]
    )
    return f"<gml:surfaceMember><gml:Polygon{ident}>{ext}{ints}</gml:Polygon></gml:surfaceMember>"
