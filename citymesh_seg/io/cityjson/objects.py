"""CityObjects to BuildingMesh objects: LoD, parts and parents, installations, attributes.

Every CityObject of a type in ``types=`` (default Building, BuildingPart) with
surface geometry becomes one ``BuildingMesh`` (id = the CityObject key, attributes
as listed in the ``citymesh_seg.io.cityjson`` docstring). A BuildingInstallation
joins the mesh of its parent (its polygons carry ``attributes["object"]`` and
``["object_type"]``, so the writer makes it an object again).

LoD: per object the highest LoD that has surfaces, ``lod="2.2"`` exactly that
one, ``lod=2`` the highest 2.x present. Objects without the LoD asked for are left
out and listed in ``meta["skipped_objects"]``. By default (no ``lod``) a
Building whose own geometry is coarser than its BuildingParts' (3D BAG: an LoD 0
footprint over parts of LoD 2.2) is left out the same way: its parts are the
building (they carry its type and attributes as ``parent_type`` /
``parent_attributes``, so writers still write it). The geometries taken at that LoD
follow the rule of one geometry per object and LoD (see ``geometry``).

A CityObject that cannot be read (a vertex index out of range, bad semantics, a
broken template, a member of the wrong type) is skipped with a warning and listed in
``meta["skipped_objects"]`` and ``meta["failed_buildings"]`` as (id, message); a
broken BuildingInstallation leaves its building without it.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator

from ...errors import InputError
from ...mesh import BuildingMesh
from ...polygons import SourcePolygon
from .decode import _MALFORMED, WARN_FIRST, _as_input_error, _brief, _depth_exceeds, _Georef, _kept, _lod_key, _message
from .geometry import _Ctx, _Geom, _geometry_info, _geometry_polygons, _one_geometry, _surface_type

log = logging.getLogger(__package__)  # one logger for the format: citymesh_seg.io.cityjson

#: CityObject types that become one BuildingMesh each (default of ``types=``).
BUILDING_TYPES = ("Building", "BuildingPart")
#: CityObject types whose geometry joins the mesh of their parent.
JOIN_PARENT_TYPES = ("BuildingInstallation",)


def _finer_children_lod(ctx: _Ctx, objs: dict, obj: dict, types, lod: str | None) -> str | None:
    """The highest LoD of ``obj``'s children of ``types`` with surfaces, when it is finer
    than ``lod`` (the object's own); else None."""
    best = None
    kids = obj.get("children")
    for cid in kids if isinstance(kids, list) else ():
        child = objs.get(cid) if isinstance(cid, str) else None
        if not isinstance(child, dict) or child.get("type") not in types:
            continue
        geoms = child.get("geometry")
        for g in geoms if isinstance(geoms, list) else ():
            if not isinstance(g, dict):
                continue
            try:
                _, glod, has = _geometry_info(ctx, g, "")
            except InputError:  # reported when the child itself is read
                continue
            if has and glod is not None and (best is None or _lod_key(glod) > _lod_key(best)):
                best = glod
    return best if best is not None and _lod_key(best) > _lod_key(lod) else None


def _select(ctx: _Ctx, oid: str, obj: dict, matcher, prefer: float | None = None):
    """[(geometry index, geometry, lod string)] of an object's geometries at the LoD chosen."""
    geoms = obj.get("geometry") or []
    base = f"{ctx.where}CityObjects[{oid!r}].geometry"
    if not isinstance(geoms, list):
        raise InputError(ctx.path, '"geometry" is not an array', where=base, fix="fix the exporter")
    cand = []
    for gi, g in enumerate(geoms):
        gtype, lod, has = _geometry_info(ctx, g, f"{base}[{gi}]")
        if has:
            cand.append((gi, g, lod))
    if matcher is not None:
        cand = [c for c in cand if matcher(c[2])]
    if not cand:
        return []
    keys = [_lod_key(c[2]) for c in cand]
    best = prefer if prefer is not None and prefer in keys else max(keys)
    return [c for c, k in zip(cand, keys) if k == best]


def _object_geoms(ctx: _Ctx, oid: str, sel: list, attributes=None) -> list:
    """_Geom objects (polygons in the file's CRS) of the geometries ``sel`` of one object."""
    multi = len(sel) > 1
    out = []
    for gi, g, _ in sel:
        polys = _geometry_polygons(ctx, oid, gi, g, f"{oid}/{gi}" if multi else oid)
        if attributes:
            polys = [SourcePolygon(p.id, p.rings, p.truth, p.truth_surface, dict(attributes)) for p in polys]
        gt = _surface_type(ctx, g, f"{ctx.where}CityObjects[{oid!r}].geometry[{gi}]")
        out.append(_Geom(oid, gi, gt, g.get("type"), polys))
    return out


def _str_list(x) -> list:
    """The strings of a JSON array (``parents``, ``children``); anything else is ignored."""
    return [v for v in x if isinstance(v, str)] if isinstance(x, list) else []


def _parents_by_children(objs: dict) -> dict[str, list[str]]:
    """{child id: ids of the objects whose ``children`` name it, in file order}: one pass
    over the objects (a part without ``parents`` is looked up here, not by a scan each)."""
    out: dict[str, list[str]] = {}
    for pid, po in objs.items():
        if isinstance(po, dict):
            for c in _str_list(po.get("children")):
                out.setdefault(c, []).append(pid)
    return out


def _object_failed(ctx: _Ctx, opts: dict, meta: dict, oid, exc: InputError):
    """Report a CityObject that cannot be read; it is skipped, the others are read."""
    msg = _message(exc)
    meta["skipped_objects"].append((oid, msg))
    meta["failed_buildings"].append((oid, msg))
    meta["object_errors"] += 1
    opts["_errors"].append(_kept(exc))
    if len(opts["_errors"]) <= WARN_FIRST:
        log.warning("%s: CityObject %r skipped (the others are read): %s", ctx.path, oid, msg)
    else:
        log.debug("%s: CityObject %r skipped: %s", ctx.path, oid, msg)


def _objects(ctx: _Ctx, objs, opts: dict, geo: _Georef, meta: dict) -> Iterator[_Spec]:
    """The meshes to build (``_Spec``, see ``built``) of one CityObjects dictionary (a
    file or one feature).

    Not a generator itself: a "CityObjects" that is no object raises InputError at the
    call (an error of the whole file or feature). A CityObject that cannot be read is
    reported (``meta["skipped_objects"]``, a warning) and skipped; the others are read.
    """
    if not isinstance(objs, dict):
        raise InputError(
            ctx.path,
            '"CityObjects" is missing or not an object',
            where=f"{ctx.where}CityObjects",
            fix='"CityObjects": {"id": {"type": "Building", ...}, ...}',
        )
    types = opts["types"]
    joins: dict[str, list[str]] = {}
    failed = set()
    child_of = None  # {child id: [parent ids]} from the "children" members, made when first needed
    for oid, o in objs.items():
        where = f"{ctx.where}CityObjects[{oid!r}]"
        if not isinstance(o, dict):
            _object_failed(
                ctx,
                opts,
                meta,
                oid,
                InputError(ctx.path, "a CityObject is not an object", where=where, fix="fix the exporter"),
            )
            failed.add(oid)
            continue
        if not isinstance(o.get("type"), str):
            _object_failed(
                ctx,
                opts,
                meta,
                oid,
                InputError(
                    ctx.path,
                    f'"type" is {_brief(o.get("type"))}, not a string',
                    where=f"{where}.type",
                    fix='every CityObject has a "type" such as "Building"',
                ),
            )
            failed.add(oid)
            continue
        if o["type"] in JOIN_PARENT_TYPES:
            parents = [p for p in _str_list(o.get("parents")) if p in objs]
            if not parents:
                if child_of is None:
                    child_of = _parents_by_children(objs)
                parents = child_of.get(oid, [])
            parent = parents[0] if parents else None
            if parent is None or not isinstance(objs[parent], dict) or objs[parent].get("type") not in types:
                if o.get("geometry"):
                    log.warning("%s: %s %r has no Building parent in the file; left out", ctx.path, o.get("type"), oid)
                    meta["skipped_objects"].append((oid, f"{o.get('type')} without a building parent"))
                continue
            joins.setdefault(parent, []).append(oid)
    return _object_meshes(ctx, objs, opts, geo, meta, joins, failed)


def _object_meshes(ctx: _Ctx, objs: dict, opts: dict, geo: _Georef, meta: dict, joins: dict, failed: set):
    """The ``_Spec`` of each building object read (``built`` makes their meshes)."""
    for oid, o in objs.items():
        meta["n_objects"] += 1
        if oid in failed:
            continue
        try:
            spec = _object_mesh(ctx, objs, oid, o, opts, geo, meta, joins)
        except (InputError,) + _MALFORMED as exc:
            _object_failed(ctx, opts, meta, oid, _object_error(ctx, oid, exc))
            continue
        if spec is not None:
            yield spec


def _object_error(ctx: _Ctx, oid, exc) -> InputError:
    return _as_input_error(ctx.path, exc, "CityObject", f"{ctx.where}CityObjects[{oid!r}]")


class _Spec:
    """A building object read, its mesh not built yet: ``BuildingMesh.from_polygons``
    arguments, and what ``meta`` records once the mesh is made."""

    __slots__ = ("kwargs", "ctx", "opts", "skipped", "lod")

    def __init__(self, kwargs, ctx, opts, skipped, lod):
        self.kwargs, self.ctx, self.opts, self.skipped, self.lod = kwargs, ctx, opts, skipped, lod


#: meshes are built in groups of up to this many objects or polygons
#: (``BuildingMesh.from_polygons_many``; the CityGML reader's groups)
GROUP_MESHES, GROUP_POLYGONS = 32, 20_000


def built(items, meta: dict):
    """The meshes of ``items`` (``_Spec`` from ``_objects``; a BuildingMesh passes
    through), in order, built in groups; returns what the ``items`` generator returns.
    A mesh that cannot be built fails its object alone (the group is then built one
    by one), as when each object was built as it was read."""
    group, n_polygons = [], 0
    it = iter(items)
    while True:
        try:
            item = next(it)
        except StopIteration as stop:
            yield from _build(group, meta)
            return stop.value
        if isinstance(item, BuildingMesh):
            yield from _build(group, meta)
            group, n_polygons = [], 0
            yield item
            continue
        group.append(item)
        n_polygons += len(item.kwargs["polygons"])
        if len(group) >= GROUP_MESHES or n_polygons >= GROUP_POLYGONS:
            yield from _build(group, meta)
            group, n_polygons = [], 0


def _build(group: list, meta: dict):
    if not group:
        return
    try:
        meshes = BuildingMesh.from_polygons_many([g.kwargs for g in group])
    except (InputError,) + _MALFORMED:
        meshes = None
    for i, g in enumerate(group):
        mesh = meshes[i] if meshes is not None else None
        if mesh is None:
            try:
                mesh = BuildingMesh.from_polygons(**g.kwargs)
            except (InputError,) + _MALFORMED as exc:
                _object_failed(g.ctx, g.opts, meta, g.kwargs["id"], _object_error(g.ctx, g.kwargs["id"], exc))
                continue
        meta["n_buildings"] += 1
        if g.skipped:
            meta["skipped_geometries"] += len(g.skipped)
            if meta["skipped_geometry_example"] is None:
                meta["skipped_geometry_example"] = g.skipped[0]
        if g.lod is not None and g.lod not in meta["lods"]:
            meta["lods"].append(g.lod)
        yield mesh


def _check_depth(ctx: _Ctx, oid, key: str, value):
    if _depth_exceeds(value, ctx.max_attribute_depth):
        raise InputError(
            ctx.path,
            f'"{key}" nests arrays / objects more than {ctx.max_attribute_depth} levels deep',
            where=f"{ctx.where}CityObjects[{oid!r}].{key}",
            fix="such values cannot be written back; flatten them, or raise the reader option max_attribute_depth",
        )


def _object_mesh(
    ctx: _Ctx, objs: dict, oid, o: dict, opts: dict, geo: _Georef, meta: dict, joins: dict
) -> _Spec | None:
    """The mesh to build (``_Spec``) of one CityObject, or None (not a building type,
    nothing at the LoD)."""
    types, matcher = opts["types"], opts["lod_matcher"]
    t = o.get("type")
    if t not in types:
        if t not in JOIN_PARENT_TYPES:
            meta["ignored_types"][t] = meta["ignored_types"].get(t, 0) + 1
        return None
    own_attrs = o.get("attributes")
    _check_depth(ctx, oid, "attributes", own_attrs)
    _check_depth(ctx, oid, "address", o.get("address"))
    sel = _select(ctx, oid, o, matcher)
    geoms = o.get("geometry")
    lods = sorted(
        {lod for lod in (_geometry_info(ctx, g, "")[1] for g in (geoms if isinstance(geoms, list) else ())) if lod},
        key=_lod_key,
    )
    chosen = sel[0][2] if sel else None
    finer = _finer_children_lod(ctx, objs, o, types, chosen) if matcher is None and sel else None
    if finer is not None:
        # a Building whose own geometry is coarser than its parts' (3D BAG: an LoD 0
        # footprint over parts of LoD 1.2 / 1.3 / 2.2): its parts are the building;
        # reading it too would count the footprint as one more (up-facing) surface.
        # Writers still write it, from the parts' parent_type / parent_attributes.
        reason = f"its geometry is LoD {chosen}, its parts have LoD {finer}: the parts are read"
        meta["skipped_objects"].append((oid, reason))
        log.info("%s: %s %r: %s", ctx.path, t, oid, reason)
        return None
    own = _object_geoms(ctx, oid, sel)
    inst_ids, inst_geoms = [], []
    for iid in joins.get(oid, []):
        io = objs[iid]
        try:  # a broken installation is skipped; the building is read without it
            isel = _select(ctx, iid, io, matcher, prefer=_lod_key(chosen) if sel else None)
            ig = _object_geoms(ctx, iid, isel, {"object": iid, "object_type": io.get("type")}) if isel else None
        except (InputError,) + _MALFORMED as exc:
            _object_failed(
                ctx, opts, meta, iid, _as_input_error(ctx.path, exc, "CityObject", f"{ctx.where}CityObjects[{iid!r}]")
            )
            continue
        if isel:
            inst_geoms.append(ig)
            inst_ids.append(iid)
            chosen = chosen or isel[0][2]
    if not sel and not inst_ids:
        if o.get("geometry") or joins.get(oid):
            reason = (
                f"no surface geometry at LoD {opts['lod']} (has {', '.join(lods) or 'none'})"
                if matcher is not None
                else "no surface geometry"
            )
            meta["skipped_objects"].append((oid, reason))
            log.info("%s: %s %r: %s; left out", ctx.path, t, oid, reason)
        return None
    # one vectorized CRS conversion for every polygon of the object, then the rule in metres
    groups = [own] + inst_geoms
    flat = geo.convert([p for gl in groups for g in gl for p in g.polys])
    k = 0
    for gl in groups:
        for g in gl:
            g.polys, k = flat[k : k + len(g.polys)], k + len(g.polys)
    kept, skipped, extra = _one_geometry(own)
    polys: list[SourcePolygon] = []
    for g in kept:
        if len(kept) > 1:  # complementary geometries: say which polygon came from which type
            polys += [
                SourcePolygon(p.id, p.rings, p.truth, p.truth_surface, {**p.attributes, "geometry": g.gtype})
                for p in g.polys
            ]
        else:
            polys += g.polys
    for gl in inst_geoms:
        ikept, iskipped, _ = _one_geometry(gl)
        polys += [p for g in ikept for p in g.polys]
        skipped += iskipped
    gtypes = [g.outer_type for g in kept]
    gtypes += [x for x in extra if x not in gtypes]
    attrs = {
        "format": "CityJSON",
        "version": ctx.version,
        "type": t,
        "lod": chosen,
        "lods": lods,
        "geometry_types": gtypes,
        "attributes": own_attrs if isinstance(own_attrs, dict) else {},
        "source_path": os.path.abspath(ctx.path),
    }
    if skipped:
        attrs["skipped_geometries"] = skipped
    parents = _str_list(o.get("parents"))
    if t == "BuildingPart" or parents:
        pid = parents[0] if parents else None
        attrs["parent"] = pid
        po = objs.get(pid) if isinstance(pid, str) else None
        if isinstance(po, dict):
            attrs["parent_type"] = po.get("type") if isinstance(po.get("type"), str) else None
            pa = po.get("attributes")
            # too deep: the parent itself is reported when it is read
            ok = isinstance(pa, dict) and not _depth_exceeds(pa, ctx.max_attribute_depth)
            attrs["parent_attributes"] = pa if ok else {}
    children = _str_list(o.get("children"))
    if children:
        attrs["children"] = children
    if isinstance(o.get("address"), (list, dict)) and o["address"]:
        attrs["address"] = o["address"]
    if inst_ids:
        attrs["installations"] = inst_ids
    attrs.update(ctx.extra_attrs)
    kwargs = dict(id=oid, polygons=polys, crs=geo.metric, source_crs=geo.src, attributes=attrs)
    return _Spec(kwargs, ctx, opts, skipped, chosen)
