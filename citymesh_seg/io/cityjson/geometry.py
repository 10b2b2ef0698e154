"""One CityJSON geometry object to source polygons, and one geometry per object and LoD.

Geometry: MultiSurface / CompositeSurface ``[surface][ring][vertex]``, Solid
``[shell][surface][ring][vertex]``, MultiSolid / CompositeSolid
``[solid][shell][surface][ring][vertex]``, and GeometryInstance (a template of
``geometry-templates``; template vertices are real coordinates relative to the
reference point, not compressed by ``transform``; real = M[:3, :3] @ v + M[:3, 3]
+ reference point with M the row-major 4x4 ``transformationMatrix``). Rings: the
first is the exterior, the others holes. MultiPoint / MultiLineString carry no
surfaces and are ignored.

Semantics: ``semantics.surfaces[i].type`` gives ``truth`` and ``semantics.values``
(the nesting of ``boundaries`` without the ring level; null = none) says which
surface each polygon belongs to; ``truth_surface`` is the surface's ``id``
member when it has one, else ``"<object id>/surface<i>"``. Polygon ids are
``"<object id>/<geometry index>/<flat surface index>"``.

One geometry per object and LoD: an object may carry several geometries at the
chosen LoD, and public models give the same surfaces twice (a MultiSurface *and* a
Solid at LoD 2); reading both would double every polygon and area. The rule (the
same in the CityGML reader): rank the object's geometries at that LoD -- the one
with semantics first, else a Solid (CompositeSolid / MultiSolid too), else the
first in the file (ties: file order) -- and take the best-ranked. A further
geometry is left out when its surfaces duplicate those already taken: the same
rings up to start vertex, orientation and ``DUPLICATE_TOL`` (1 mm, vertices snapped
in the metric CRS); one that duplicates only some of them keeps its other
surfaces; one with other surfaces (complementary, e.g. a canopy beside the shell)
is kept whole. What was left out is recorded in ``attributes["skipped_geometries"]``
as (description, reason) pairs and counted in ``meta["skipped_geometries"]``, with
one warning per file. The installations joined to a building follow the same rule.
"""

from __future__ import annotations

import logging

import numpy as np

from ...errors import GeometryError, InputError
from ...polygons import SourcePolygon
from .decode import _brief, _check_range, _finite, _fmt_path, _is_int, _norm_lod

log = logging.getLogger(__package__)  # one logger for the format: citymesh_seg.io.cityjson

#: Levels of arrays above a surface in ``boundaries``, per geometry type.
SURFACE_NESTING = {"MultiSurface": 1, "CompositeSurface": 1, "Solid": 2, "MultiSolid": 3, "CompositeSolid": 3}
#: Geometry types that bound a volume: ranked after a geometry with semantics, before the others.
SOLID_TYPES = ("Solid", "CompositeSolid", "MultiSolid")
#: Metres: vertices closer than this are the same when two geometries' surfaces are compared.
DUPLICATE_TOL = 1e-3


class _Ctx:
    """What is known while reading one CityJSON object or one CityJSONFeature.

    vertices : (n, 3) float64 real coordinates in the file's CRS
    templates, template_vertices : geometry templates and their (t, 3) float64 vertices
    where : prefix of error locations ("" or "line 12: ")
    max_coordinate, max_attribute_depth : the reader's limits
    """

    def __init__(self, path, version, vertices, templates, where, nverts_text, extra_attrs, opts):
        self.path = path
        self.max_coordinate = opts["max_coordinate"]
        self.max_attribute_depth = opts["max_attribute_depth"]
        self.version = version
        self.vertices = vertices
        self.templates = templates
        self.where = where
        self.nverts_text = nverts_text
        self.extra_attrs = extra_attrs
        self.warned_legacy_semantics = False


def _resolve_template(ctx: _Ctx, geom: dict, where: str):
    """(template index, template geometry) of a GeometryInstance."""
    t = geom.get("template")
    n = len(ctx.templates[0]) if ctx.templates else 0
    if not _is_int(t) or not 0 <= t < n:
        have = f"the file has {n} geometry-templates" if n else "the file has no geometry-templates"
        raise InputError(
            ctx.path,
            f"template {_brief(t)} does not exist ({have})",
            where=f"{where}.template",
            fix="the file's geometry-templates must hold the template the instance names",
        )
    tg = ctx.templates[0][t]
    if not isinstance(tg, dict) or tg.get("type") == "GeometryInstance":
        raise InputError(
            ctx.path,
            f"geometry-templates.templates[{t}] is not a geometry",
            where=f"{where}.template",
            fix="a template is a MultiSurface, Solid, ... geometry object",
        )
    return t, tg


def _geometry_info(ctx: _Ctx, geom, where: str):
    """(surface type or None, lod string or None, has surfaces) of a geometry object."""
    if not isinstance(geom, dict):
        raise InputError(ctx.path, "a geometry is not an object", where=where, fix="fix the exporter")
    g = geom
    if geom.get("type") == "GeometryInstance":
        _, g = _resolve_template(ctx, geom, where)
    gtype = g.get("type")
    lod = _norm_lod(g.get("lod", geom.get("lod")))
    b = g.get("boundaries")
    return gtype, lod, gtype in SURFACE_NESTING and isinstance(b, list) and len(b) > 0


def _walk(ctx: _Ctx, b, depth: int, where: str, gtype: str, path=()):
    """Yield (path, surface) for the surfaces of a boundaries array ``depth`` levels deep."""
    if depth == 0:
        if not isinstance(b, list):
            raise InputError(
                ctx.path,
                f"a surface is {_brief(b, 40)}, not an array of rings",
                where=f"{where}.boundaries{_fmt_path(path)}",
                fix=f"a {gtype} nests its boundaries {_nesting_text(gtype)}",
            )
        yield path, b
        return
    if not isinstance(b, list):
        raise InputError(
            ctx.path,
            f"is {_brief(b, 40)}, not an array",
            where=f"{where}.boundaries{_fmt_path(path)}",
            fix=f"a {gtype} nests its boundaries {_nesting_text(gtype)}",
        )
    for i, x in enumerate(b):
        yield from _walk(ctx, x, depth - 1, where, gtype, path + (i,))


def _nesting_text(gtype: str) -> str:
    d = SURFACE_NESTING.get(gtype, 1)
    return "".join(["[solid]", "[shell]", "[surface]"][3 - d :]) + "[ring][vertex index]"


def _ring_indices(ctx: _Ctx, ring, n: int, where: str, gtype: str, ntext: str) -> np.ndarray:
    """(k,) int64 vertex indices of a ring, checked against ``n`` vertices, closing repeat dropped."""
    a = None
    if isinstance(ring, list):
        try:
            a = np.asarray(ring)
        except (ValueError, TypeError, OverflowError, RecursionError):
            a = None
    if a is None or a.ndim != 1 or (a.size and a.dtype.kind not in "iu"):
        raise InputError(
            ctx.path,
            f"a ring is {_brief(ring, 40)}, not an array of vertex indices",
            where=where,
            fix=f"a {gtype} nests its boundaries {_nesting_text(gtype)}",
        )
    if a.size == 0:
        return np.zeros(0, dtype=np.int64)
    bad = (a >= n) if a.dtype.kind == "u" else (a < 0) | (a >= n)  # uint64: indices beyond int64
    if bad.any():
        raise GeometryError(
            ctx.path,
            f"vertex index {int(a[bad][0])} out of range ({ntext} has {n} vertices)",
            where=where,
            fix="the file is corrupt or was cut apart; export it again",
        )
    a = a.astype(np.int64)
    if len(a) > 1 and a[0] == a[-1]:
        a = a[:-1]
    return a


def _semantics(ctx: _Ctx, oid: str, geom: dict, where: str, surf_prefix: str):
    """(types, surface ids, values) of a geometry's semantics, or None."""
    sem = geom.get("semantics")
    if sem is None:
        return None
    if isinstance(sem, list):  # CityJSON 0.x: one name per surface, no surfaces/values
        if not ctx.warned_legacy_semantics:
            log.warning(
                "%s: %s.semantics is a CityJSON 0.x list of names, not {surfaces, values}; "
                "the polygons are read without truth",
                ctx.path,
                where,
            )
            ctx.warned_legacy_semantics = True
        return None
    if not isinstance(sem, dict):
        raise InputError(
            ctx.path,
            '"semantics" is not an object',
            where=f"{where}.semantics",
            fix='"semantics": {"surfaces": [...], "values": [...]}',
        )
    surfaces = sem.get("surfaces", [])
    if not isinstance(surfaces, list):
        raise InputError(
            ctx.path, '"surfaces" is not an array', where=f"{where}.semantics.surfaces", fix="fix the exporter"
        )
    types, ids = [], []
    for i, s in enumerate(surfaces):
        if not (isinstance(s, dict) and isinstance(s.get("type"), str)):
            raise InputError(
                ctx.path,
                f"semantic surface {_brief(s)} has no type",
                where=f"{where}.semantics.surfaces[{i}]",
                fix='every semantic surface is {"type": "RoofSurface", ...}',
            )
        types.append(s["type"])
        sid = s.get("id")
        ids.append(sid if isinstance(sid, str) and sid else f"{surf_prefix}/surface{i}")
    return types, ids, sem.get("values")


def _semantic_value(ctx: _Ctx, sem, path, where: str):
    """Index into ``sem`` types of the surface at ``path``, or None."""
    types, _, v = sem
    for d, p in enumerate(path):
        if v is None:
            return None
        if not isinstance(v, list) or p >= len(v):
            raise InputError(
                ctx.path,
                f"has no entry for boundaries{_fmt_path(path)}",
                where=f"{where}.semantics.values{_fmt_path(path[:d])}",
                fix="semantics.values has the nesting of boundaries without the ring level",
            )
        v = v[p]
    if v is None:
        return None
    if not _is_int(v) or not 0 <= v < len(types):
        raise InputError(
            ctx.path,
            f"value {_brief(v)} is not a surface index (there are {len(types)} surfaces)",
            where=f"{where}.semantics.values{_fmt_path(path)}",
            fix="values are indices into semantics.surfaces, or null",
        )
    return v


def _geometry_polygons(ctx: _Ctx, oid: str, gi: int, geom: dict, surf_prefix: str) -> list[SourcePolygon]:
    """Source polygons (rings in real coordinates of the file's CRS) of one geometry object."""
    where = f"{ctx.where}CityObjects[{oid!r}].geometry[{gi}]"
    coords, ntext, g = ctx.vertices, ctx.nverts_text, geom
    if geom.get("type") == "GeometryInstance":
        t, g = _resolve_template(ctx, geom, where)
        ref = geom.get("boundaries")
        if not (isinstance(ref, list) and len(ref) == 1 and _is_int(ref[0])):
            raise InputError(
                ctx.path,
                f"boundaries {_brief(ref, 40)} is not [reference point index]",
                where=f"{where}.boundaries",
                fix="a GeometryInstance has boundaries [vertex index]",
            )
        if not 0 <= ref[0] < len(ctx.vertices):
            raise GeometryError(
                ctx.path,
                f"vertex index {ref[0]} out of range ({ntext} has {len(ctx.vertices)} vertices)",
                where=f"{where}.boundaries[0]",
                fix="the file is corrupt or was cut apart; export it again",
            )
        m = geom.get("transformationMatrix", [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1])
        if not (isinstance(m, list) and len(m) == 16 and all(_finite(x) for x in m)):
            raise InputError(
                ctx.path,
                "transformationMatrix is not 16 finite numbers",
                where=f"{where}.transformationMatrix",
                fix="a 4x4 matrix, row by row",
            )
        M = np.asarray(m, dtype=np.float64).reshape(4, 4)
        with np.errstate(over="ignore", invalid="ignore", under="ignore"):
            coords = ctx.templates[1] @ M[:3, :3].T + M[:3, 3] + ctx.vertices[ref[0]]
        _check_range(
            coords,
            ctx.path,
            ctx.max_coordinate,
            f"{where}.transformationMatrix",
            "transformationMatrix times template vertex",
            ctx.templates[1],
            "geometry-templates.vertices-templates",
            fix="fix the transformationMatrix",
        )
        ntext = "geometry-templates"
        where = f"{where} (template {t})"
    gtype = g.get("type")
    depth = SURFACE_NESTING.get(gtype)
    if depth is None:
        return []
    sem = _semantics(ctx, oid, g, where, surf_prefix)
    out = []
    n = len(coords)
    for k, (path, surface) in enumerate(_walk(ctx, g.get("boundaries"), depth, where, gtype)):
        rings = []
        for r, ring in enumerate(surface):
            idx = _ring_indices(ctx, ring, n, f"{where}.boundaries{_fmt_path(path + (r,))}", gtype, ntext)
            rings.append(coords[idx])
        truth = ts = None
        if sem is not None:
            v = _semantic_value(ctx, sem, path, where)
            if v is not None:
                truth, ts = sem[0][v], sem[1][v]
        out.append(SourcePolygon(f"{oid}/{gi}/{k}", tuple(rings), truth, ts))
    return out


class _Geom:
    """One geometry object of a CityObject at the chosen LoD and its source polygons.

    oid, gi : object id and index in its ``geometry`` array
    gtype : the surface geometry type (a GeometryInstance's template type)
    outer_type : the type as written in the object ("GeometryInstance" for an instance)
    polys : list of SourcePolygon, one per surface of the file (degenerate ones included)
    """

    __slots__ = ("oid", "gi", "gtype", "outer_type", "polys")

    def __init__(self, oid, gi, gtype, outer_type, polys):
        self.oid, self.gi, self.gtype, self.outer_type, self.polys = oid, gi, gtype, outer_type, polys

    @property
    def semantic(self) -> bool:
        return any(p.truth for p in self.polys)

    @property
    def name(self) -> str:
        sem = "with semantics" if self.semantic else "without semantics"
        return f"{self.oid}/geometry[{self.gi}] ({self.gtype}, {len(self.polys)} surfaces, {sem})"


def _snap_labels(points: np.ndarray, tol: float) -> np.ndarray:
    """(n,) int64: one label per point, equal for points closer than ``tol`` (chained)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1].astype(np.int64)


def _ring_key(labels: np.ndarray) -> tuple:
    """A ring's vertex labels up to start vertex and orientation (repeats collapsed)."""
    if len(labels) > 1:
        keep = labels != np.roll(labels, 1)
        labels = labels[keep] if keep.any() else labels[:1]
    best = None
    for seq in (labels, labels[::-1]):
        for k in np.flatnonzero(seq == seq.min()):
            cand = tuple(np.roll(seq, -int(k)).tolist())
            best = cand if best is None or cand < best else best
    return best or ()


def _surface_keys(geoms: list, tol: float = DUPLICATE_TOL) -> list[list[tuple]]:
    """Per geometry, per polygon: (exterior key, sorted hole keys) after snapping the
    vertices of all the geometries together at ``tol`` (metres)."""
    rings = [r for g in geoms for p in g.polys for r in p.rings]
    if not rings:
        return [[] for _ in geoms]
    labels = _snap_labels(np.concatenate(rings), tol)
    bounds = np.cumsum([0] + [len(r) for r in rings])
    out, k = [], 0
    for g in geoms:
        keys = []
        for p in g.polys:
            rk = [_ring_key(labels[bounds[k + i] : bounds[k + i + 1]]) for i in range(len(p.rings))]
            k += len(p.rings)
            keys.append((rk[0] if rk else (), tuple(sorted(rk[1:]))))
        out.append(keys)
    return out


def _one_geometry(geoms: list) -> tuple[list, list, list]:
    """Apply the one-geometry rule to the geometries of one object at one LoD.

    Returns (kept geometries in file order, skipped [(description, reason)], types
    of the volumetric geometries left out as duplicates).
    """
    if len(geoms) < 2:
        return geoms, [], []
    keys = _surface_keys(geoms)
    order = sorted(range(len(geoms)), key=lambda i: (not geoms[i].semantic, geoms[i].gtype not in SOLID_TYPES, i))
    taken: dict = {}
    kept: dict = {}
    skipped, extra = [], []
    for rank, i in enumerate(order):
        g, ks = geoms[i], keys[i]
        dup = np.array([k in taken for k in ks], dtype=bool)
        if rank and dup.any():
            by = ", ".join(geoms[j].name for j in sorted({taken[k] for k, d in zip(ks, dup) if d}))
            if dup.all():
                skipped.append(
                    (
                        g.name,
                        f"its surfaces are those of {by}, taken first (rule: semantics, then Solid, then file order)",
                    )
                )
                if g.gtype in SOLID_TYPES and g.gtype not in extra:
                    extra.append(g.gtype)
                continue
            skipped.append(
                (
                    f"{int(dup.sum())} of the {len(ks)} surfaces of {g.name}",
                    f"duplicates of surfaces of {by}, taken first; its other surfaces are kept",
                )
            )
            g = _Geom(g.oid, g.gi, g.gtype, g.outer_type, [p for p, d in zip(g.polys, dup) if not d])
        for k in ks:
            taken.setdefault(k, i)
        kept[i] = g
    return [kept[i] for i in sorted(kept)], skipped, extra


def _surface_type(ctx: _Ctx, geom: dict, where: str) -> str | None:
    """The geometry type of a geometry object, a GeometryInstance's template type."""
    if geom.get("type") == "GeometryInstance":
        return _resolve_template(ctx, geom, where)[1].get("type")
    return geom.get("type")
