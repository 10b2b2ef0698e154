"""CityGML geometry: rings and coordinates, the one-geometry rule, CRS, and the mesh of one object.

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

CRS: ``srsName`` on the geometry, an ancestor, the building's or the file's
Envelope, or ``crs=`` given by the caller; local engineering CRSs defined in the
file (``#local-CRS-1`` with an ``anchorDefinition``) are resolved to their anchor
CRS by translation. Geographic CRSs are read in the axis order their name implies
and converted to the local UTM zone (or ``target_crs``); the file's CRS is kept as
``source_crs``.
"""

from __future__ import annotations

import functools
import logging
import os
import re

import numpy as np
import pyproj

from ... import georef
from ...errors import CRSError, GeometryError
from ...polygons import SourcePolygon
from .elements import OWNERS, THEMATIC, _File, _gml_id, _local, _srs, _where

#: one logger for the format (reader and writer), named as before the split
log = logging.getLogger("citymesh_seg.io.citygml")

#: two polygon copies are the same face when every point is within this distance (metres)
DUPLICATE_TOL = 1e-3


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


#: elements inside a building whose srsName / srsDimension reach no polygon (ring-level
#: elements such as posList hold none; ``_mesh_spec``'s ``plain``, ``reader._scan``)
_RING_LEVEL = ("posList", "pos", "coordinates", "coord", "LinearRing", "Ring", "LineString", "Point", "pointProperty")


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
        raise GeometryError(
            st.path, "coordinates are not numbers", where=_where(el), fix="check the posList / pos values"
        ) from None
    return a


def _dimension(st: _File, value, el) -> int:
    """srsDimension as 2 or 3; GeometryError naming the element otherwise."""
    if value is None or value == "3" or value == 3:
        return 3
    try:
        d = int(str(value).strip())
    except ValueError:
        d = None
    if d not in (2, 3):
        raise GeometryError(
            st.path,
            f"srsDimension={value!r} is not 2 or 3",
            where=_where(el),
            fix="coordinates are 2D or 3D: fix srsDimension",
        )
    return d


def _ring_points(st: _File, ring, dim: int):
    """(k, dim) float64 of a LinearRing (posList | pos* | coordinates | coord*)."""
    pl = next(ring.iterchildren("{*}posList"), None)
    if pl is not None:
        own = pl.get("srsDimension") or pl.get("dimension")
        d = dim if own is None else _dimension(st, own, pl)
        a = _numbers(st, pl.text, pl)
        if len(a) % d:
            raise GeometryError(
                st.path,
                f"posList has {len(a)} numbers, not a multiple of srsDimension={d}",
                where=_where(ring),
                fix="check srsDimension and the coordinates",
            )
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
            d = _dimension(st, p.get("srsDimension") or dim, p)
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
            rows.append(
                [
                    float(next(c.iterchildren(f"{{*}}{k}")).text)
                    for k in ("X", "Y", "Z")
                    if next(c.iterchildren(f"{{*}}{k}"), None) is not None
                ]
            )
        return np.array(rows, dtype=np.float64)
    raise GeometryError(
        st.path,
        "ring has no coordinates (posList, pos or coordinates)",
        where=_where(ring),
        fix="every LinearRing needs its points",
    )


#: the boundary elements of a surface, in the order their rings are taken
_BOUNDARIES = ("exterior", "outerBoundaryIs", "interior", "innerBoundaryIs")
_BOUNDARY_RANK = {name: i for i, name in enumerate(_BOUNDARIES)}


@functools.lru_cache(maxsize=1024)  # per tag, as ``attributes._tag_kind``: bounded whatever a file invents
def _boundary_rank(tag: str):
    """A surface child's ``_BOUNDARY_RANK`` by its full tag (None: not a boundary)."""
    return _BOUNDARY_RANK.get(_local(tag))


def _rank(item):
    return item[0]


def _polygon_rings(st: _File, poly, dim: int):
    """Rings of a surface element: exterior first, then interiors; each (k, dim)."""
    rings = []
    found = []  # (rank of the boundary's name, element), one pass over the children
    for b in poly:
        tag = b.tag
        if isinstance(tag, str):
            r = _boundary_rank(tag)
            if r is not None:
                found.append((r, b))
    if len(found) > 1:
        found.sort(key=_rank)  # stable: in file order within each boundary name
    for _, b in found:
        ring = next(b.iterchildren(), None)
        if ring is None:
            raise GeometryError(st.path, f"empty gml:{_local(b.tag)}", where=_where(poly))
        kind = _local(ring.tag)
        if kind == "LinearRing":
            rings.append(_ring_points(st, ring, dim))
        elif kind == "Ring":  # a Ring of curve members: take their points in order
            pts = [_ring_points(st, ls, dim) for ls in ring.iter("{*}LineString")]
            rings.append(np.concatenate(pts) if pts else np.zeros((0, dim)))
        else:
            raise GeometryError(
                st.path,
                f"unsupported ring type gml:{kind}",
                where=_where(ring),
                fix="use gml:LinearRing",
            )
    if not rings:
        raise GeometryError(st.path, "surface has no exterior ring", where=_where(poly))
    return rings


def _mesh_spec(st: _File, bldg, plain, owner, cands, lod, available, order, thematic, attributes, parent) -> dict:
    """The ``BuildingMesh.from_polygons`` arguments of one owner's mesh, from its ranked
    geometries at one LoD (the reader builds its meshes in groups: ``from_polygons_many``).
    ``bldg``: the Building element read; ``plain``: no element in it that can hold a
    polygon has srsName or srsDimension (``reader._scan``), so every polygon has the
    building's CRS context; ``thematic``: polygon element -> ``_thematic_of`` where the
    reader knows it already."""
    oid = _gml_id(owner) or f"{os.path.basename(st.path)}/line{owner.sourceline}"
    polys = list(dict.fromkeys(p for c in cands for p in c.polys))
    raw = []  # (poly element, rings, srs name)
    srs_names = {}
    shared = _srs_context(st, bldg, owner) if plain else None  # the same for every polygon
    shared_d = _dimension(st, shared[1], polys[0]) if plain and polys else None  # the first polygon named
    try:
        for poly in polys:
            if shared is None:
                name, dim, src = _srs_context(st, poly, owner)
                d = _dimension(st, dim, poly)
            else:
                name, _, src = shared
                src = poly if src is bldg else src  # no srsName above: the polygon is named
                d = shared_d
            rings = _polygon_rings(st, poly, d)
            rings = [r if r.shape[1] == 3 else np.c_[r[:, :2], np.zeros(len(r))] for r in rings]
            raw.append((poly, rings, name))
            srs_names.setdefault(name, src)
    except GeometryError:
        _check_finite(st, raw)  # a polygon before this one that is not finite is named first
        raise
    _check_finite(st, raw)
    srs_name = next(iter(srs_names)) if srs_names else None
    if len(srs_names) > 1:
        names = [n for n in srs_names if n is not None]
        if len({georef.parse_srs(n).crs.to_wkt() if not n.startswith("#") else n for n in names}) > 1:
            raise CRSError(
                st.path,
                f"building mixes CRSs {sorted(names)}",
                where=_where(owner),
                fix="give all geometries of a building one srsName",
            )
        srs_name = names[0] if names else None
    offset = np.zeros(3)
    lat_first = False
    if st.crs_override is not None:
        file_crs = (
            st.crs_override if isinstance(st.crs_override, pyproj.CRS) else georef.parse_srs(str(st.crs_override)).crs
        )
    elif srs_name is None:
        file_crs = None
    elif srs_name.startswith("#"):
        local = st.local_crs.get(srs_name[1:])
        if local is None:
            raise CRSError(
                st.path,
                f"srsName {srs_name!r} names no EngineeringCRS of this file",
                where=_where(srs_names[srs_name]),
                fix="pass crs='EPSG:…'",
            )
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
    pts, metric_crs = st.metric.convert(pts, file_crs)
    flat = _open_rings(pts, np.asarray(sizes, dtype=np.int64))
    rings_of, k = {}, 0
    for poly, rings, _ in raw:
        rings_of[poly] = tuple(flat[k : k + len(rings)])
        k += len(rings)
    kept, geometry_types, skipped = _one_geometry(st, owner, cands, rings_of)
    out = []
    for poly in sorted(kept, key=order.__getitem__):
        truth, surface = thematic[poly] if poly in thematic else _thematic_of(poly)
        out.append(SourcePolygon(_gml_id(poly), rings_of[poly], truth, surface))
    attrs = {
        "format": "CityGML",
        "version": st.version,
        "lod": lod,
        "lods": available,
        "type": _local(owner.tag),
        "source_path": os.path.abspath(st.path),
        "geometry_types": geometry_types,
        "skipped_geometries": skipped,
        "attributes": attributes,
    }
    if parent is not None:
        attrs["parent"], attrs["parent_type"], attrs["parent_attributes"] = parent
    if srs_name and srs_name.startswith("#"):
        attrs["local_crs"] = srs_name
    return dict(id=oid, polygons=out, crs=metric_crs, source_crs=file_crs, attributes=attrs)


def _check_finite(st: _File, raw) -> None:
    """GeometryError naming the first polygon of ``raw`` with a NaN or infinite coordinate."""
    if not raw or np.isfinite(np.concatenate([r for _, rings, _ in raw for r in rings])).all():
        return
    for poly, rings, _ in raw:
        if not all(np.isfinite(r).all() for r in rings):
            raise GeometryError(
                st.path, "coordinates contain NaN or infinity", where=_where(poly), fix="fix or remove the polygon"
            )


def _open_rings(pts: np.ndarray, sizes: np.ndarray) -> list:
    """The rings of ``pts`` (N, 3), ``sizes`` (r,) points each, back to back, as views
    without their closing point (``polygons.open_ring`` of each, in one pass)."""
    if not len(sizes):
        return []
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    last = start + sizes - 1
    closed = sizes > 1
    closed[closed] = (pts[start[closed]] == pts[last[closed]]).all(axis=1)
    stop = last + 1 - closed
    return [pts[a:b] for a, b in zip(start.tolist(), stop.tolist())]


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
                skipped.append(
                    (
                        c.desc,
                        f"its {len(new)} polygon(s) duplicate those of {first.desc} "
                        f"(same rings within {DUPLICATE_TOL * 1000:g} mm)",
                    )
                )
                cover.update(same)
            else:
                n_same = sum(s is not None for s in same)
                if n_same:
                    log.info(
                        "%s: %s: %s kept: %d of its %d new polygons duplicate taken ones",
                        st.path,
                        _where(owner),
                        c.desc,
                        n_same,
                        len(new),
                    )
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
            self.keys.append(p)
            self.rings.append(rings_of[p])
        self._array = None

    def find(self, rings):
        """The taken polygon with the same rings (within ``tol``), or None."""
        if not self.keys or not len(rings[0]):
            return None
        if self._array is None:  # the centres, when a second geometry is compared (not for most objects)
            for rr in self.rings[len(self._centres) :]:
                self._centres.append(rr[0].mean(axis=0) if len(rr[0]) else np.full(3, np.inf))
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
