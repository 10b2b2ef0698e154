"""The CityJSON 2.0 writer: ``write_cityjson``.

``write_cityjson`` writes CityJSON 2.0 from the mesh attributes (listed in the
``citymesh_seg.io.cityjson`` docstring), whichever reader made the mesh (CityGML,
CityJSON, or none):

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
  horizontal part (see ``encode.epsg_url``: registered compounds by their own code,
  other compounds and 3D projected CRSs without code by the horizontal code), and
  ``geographicalExtent``.

Attribute values that are NaN or Infinity (a JSON ``1e400`` is read as Infinity)
cannot be JSON: they are written as null, with one warning per file.

The file is written to a temporary file beside the target and moved into place, so
an error leaves nothing half-written; an input file of the meshes is never
overwritten.
"""
from __future__ import annotations

import logging
import os

import numpy as np

from ... import georef
from ...classes import ALIASES
from ...errors import InputError
from ...mesh import SURFACE_CLASSES
from ..atomic import input_paths
from ..results import as_meshes
from .. import register_writer
from .decode import _LOD_RE, _norm_lod
from .encode import _atomic_json, _jsonable, epsg_url

log = logging.getLogger(__package__)  # one logger for the format: citymesh_seg.io.cityjson

#: short class name (lower case) -> class name, from the class table (``classes.py``)
_CLASS_ALIASES = {a: c.value for a, c in ALIASES.items()}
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
        reader: only ``mesh.attributes`` keys are used (listed in the docstring of
        ``citymesh_seg.io.cityjson``)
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
    dst = georef.as_crs(to_crs, path, "to_crs")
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
