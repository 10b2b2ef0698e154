"""One building to CityObjects and its own vertex list (one CityJSONFeature).

``encode_building`` turns one mesh, its classes / surface ids per polygon and its
ring coordinates in the output CRS into the CityObjects of the building (the
mesh's object, its installations again as their own objects, the parent without
geometry it names) and the feature's integer vertices: ``rint((xyz - translate) /
scale)``, deduplicated and sorted (``np.unique``) within the building, indices into
that list. The rules of what is written (types, LoD, geometry type, semantics,
attributes) are those documented in ``write``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ...classes import ALIASES
from ...features import unique_rows
from ...mesh import SURFACE_CLASSES
from .decode import _LOD_RE, _norm_lod
from .encode import _jsonable

log = logging.getLogger(__package__)  # one logger for the format: citymesh_seg.io.cityjson

#: short class name (lower case) -> class name, from the class table (``classes.py``)
_CLASS_ALIASES = {a: c.value for a, c in ALIASES.items()}
WRITE_GEOMETRIES = ("MultiSurface", "CompositeSurface", "Solid")
#: Parent types a BuildingPart may have in CityJSON 2.0 (besides extension types "+...").
_PART_PARENTS = ("Building", "BuildingPart")
#: LoD written for a mesh that carries none (Collada, meshes, sample data).
DEFAULT_LOD = "2"


def class_name(c) -> str | None:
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
    raise ValueError(
        f"class {s!r} is not a CityJSON building surface type; use one of "
        f"{', '.join(SURFACE_CLASSES)} (or roof / wall / ground / closure / outer_ceiling / "
        f"outer_floor), or an extension type starting with '+'"
    )


def per_polygon(arg, mesh, k: int, n_meshes: int, name: str):
    """The ``name`` values (one per polygon) of the k-th of ``n_meshes`` meshes from a
    callable, dict or sequence (None: not given)."""
    if arg is None:
        return None
    if callable(arg):
        vals = arg(mesh)
    elif isinstance(arg, dict):
        if mesh.id not in arg:
            raise ValueError(f"{name} has no entry for building {mesh.id!r}")
        vals = arg[mesh.id]
    elif (
        n_meshes == 1
        and len(arg) == len(mesh.polygons)
        and (len(arg) == 0 or isinstance(arg[0], (str, type(None), np.str_)))
    ):
        vals = arg
    else:
        if len(arg) != n_meshes:
            raise ValueError(
                f"{name} has {len(arg)} entries for {n_meshes} buildings; give one array per "
                f"building, a dict {{id: array}} or a callable mesh -> array"
            )
        vals = arg[k]
    vals = list(vals)
    if len(vals) != len(mesh.polygons):
        raise ValueError(
            f"{name} for building {mesh.id!r} has {len(vals)} entries for its {len(mesh.polygons)} polygons"
        )
    return vals


def mesh_lod(m, lod_s: str | None) -> str:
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


@dataclass
class Options:
    """The writer options that decide what one building becomes (checked by the stream)."""

    lod: str | None = None  # normalised LoD string, or None: as read
    geometry: str | None = None
    parts: str = "keep"
    attributes: bool = True
    path: str = ""  # the output, for log messages


@dataclass
class Encoded:
    """One building encoded: ``objects`` {id: CityObject} in write order (the mesh's
    object first, then its installations), ``vertices`` (V, 3) int64, ``wanted``
    {object id: children the input named, and its installations}, ``stub`` the
    parent without geometry (id, object) that a part names, or None."""

    objects: dict
    vertices: np.ndarray
    wanted: dict
    stub: tuple | None = None
    n_polygons: int = 0
    degenerate: int = 0
    nonfinite: list = field(default_factory=list)


def _ring_indices(q: np.ndarray, sizes: list) -> tuple:
    """(unique vertices (V, 3), per ring its vertex indices without repeats / closing vertex, degenerate count)."""
    if len(q):
        first, inv, _ = unique_rows(q)
        uniq = q[first]
    else:
        uniq, inv = np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    rings, degenerate, start = [], 0, 0
    for n in sizes:
        a = inv[start : start + n]
        start += n
        if len(a):
            a = a[np.r_[True, a[1:] != a[:-1]]]
            if len(a) > 1 and a[-1] == a[0]:
                a = a[:-1]
        degenerate += len(a) < 3
        rings.append(a.tolist())
    return uniq, rings, degenerate


def encode_building(m, cls: list, sids: list, rings: list, translate, scale, opt: Options) -> Encoded:
    """The CityObjects and vertices of mesh ``m``.

    ``cls`` / ``sids``: per polygon the CityJSON class (or None) and thematic surface
    id (or None); ``rings``: (n, 3) float arrays, the real coordinates of every ring
    of every polygon in the output CRS, polygon by polygon; ``translate`` / ``scale``:
    (3,) the transform of the output.
    """
    sizes = [len(r) for r in rings]
    q = np.rint((np.concatenate(rings) - translate) / scale).astype(np.int64) if rings else np.zeros((0, 3), np.int64)
    uniq, ring_idx, degenerate = _ring_indices(q, sizes)
    out = Encoded({}, uniq, {}, degenerate=degenerate)
    rings_of, r = [], 0
    for p in m.polygons:
        rings_of.append(ring_idx[r : r + len(p.rings)])
        r += len(p.rings)
    out.n_polygons = len(rings_of)
    lod_m = mesh_lod(m, opt.lod)
    gtype = _mesh_geometry(m, opt.geometry)
    # which object and which geometry each polygon goes to: installations (joined to
    # the mesh by the reader) become their own objects again; beside a Solid read
    # from the file, a complementary geometry of another type stays its own geometry
    groups: dict = {}
    for j, p in enumerate(m.polygons):
        obj = p.attributes.get("object")
        if obj is not None and obj != m.id:
            key = (str(obj), p.attributes.get("object_type") or "BuildingInstallation", "MultiSurface")
        elif opt.geometry is None and gtype == "Solid" and p.attributes.get("geometry") not in (None, "Solid"):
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
    is_part = opt.parts == "keep" and otype == "BuildingPart" and parent
    if otype not in (None, "Building") and not is_part:
        log.info(
            "%s: %s %r written as a Building%s",
            opt.path,
            otype,
            m.id,
            " (parts='flatten')"
            if opt.parts == "flatten"
            else " (a BuildingPart without parent)"
            if otype == "BuildingPart"
            else "",
        )
    obj = {"type": "BuildingPart" if is_part else "Building"}
    if opt.attributes and a.get("attributes"):
        obj["attributes"] = _jsonable(dict(a["attributes"]), out.nonfinite)
    if opt.attributes and isinstance(a.get("address"), (list, dict)) and a["address"]:
        addr = _jsonable(a["address"], out.nonfinite)
        obj["address"] = addr if isinstance(addr, list) else [addr]
    obj["geometry"] = own_geoms
    if is_part:
        obj["parents"] = [str(parent)]
    out.objects[m.id] = obj
    wanted = [str(c) for c in (a.get("children") or [])] if opt.parts == "keep" else []
    for (iid, itype), gl in geoms_of.items():
        if iid in out.objects:
            raise ValueError(
                f"installation {iid!r} of building {m.id!r} has the id of another object; CityJSON ids are unique"
            )
        out.objects[iid] = {"type": itype, "geometry": gl, "parents": [m.id]}
        if iid not in wanted:
            wanted.append(iid)
    out.wanted[m.id] = wanted
    if is_part:
        ptype = a.get("parent_type") or "Building"
        if ptype not in _PART_PARENTS and not str(ptype).startswith("+"):
            ptype = None  # warned about (and written as Building) only when the stub is written
        par = {"type": ptype}
        if opt.attributes and a.get("parent_attributes"):
            par["attributes"] = a["parent_attributes"]
        out.stub = (str(parent), par, a.get("parent_type"))
    return out


def stub_object(enc: Encoded, opt: Options, part_id) -> tuple:
    """(id, CityObject) of the parent without geometry of ``enc``'s part, to write once."""
    pid, par, ptype = enc.stub
    par = dict(par)
    if par["type"] is None:
        log.warning(
            "%s: parent %r of %r has the type %r, not a CityJSON 2.0 parent of a BuildingPart; written as a Building",
            opt.path,
            pid,
            part_id,
            ptype,
        )
        par["type"] = "Building"
    if "attributes" in par:
        par["attributes"] = _jsonable(dict(par["attributes"]), enc.nonfinite)
    return pid, par
