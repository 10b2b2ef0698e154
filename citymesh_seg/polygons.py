"""Source polygons (rings in 3D, holes allowed) and their triangulation.

Each polygon is triangulated in its own plane with mapbox-earcut: the rings are
projected onto the plane of the exterior's Newell normal, earcut triangulates the
2D polygon with its holes, and the triangle indices go back to the 3D points.
Degenerate polygons (fewer than 3 distinct points, zero area) are not dropped
silently: they are returned in ``skipped`` with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mapbox_earcut
import numpy as np

from .features import cross, unique_rows


@dataclass(frozen=True, eq=False)
class SourcePolygon:
    """One polygon of the input file.

    id : str | None            gml:id, or None when the file gives none
    rings : tuple of (k, 3) float64   exterior first, then holes; open (last point
                                      is not a repeat of the first), local coordinates
    truth : str | None          thematic class of the file (RoofSurface, ...)
    truth_surface : str | None  id of the thematic surface it belongs to
    """

    id: str | None
    rings: tuple
    truth: str | None = None
    truth_surface: str | None = None
    attributes: dict = field(default_factory=dict)

    @property
    def area(self) -> float:
        """Area with holes subtracted (Newell), squared units."""
        a = [np.linalg.norm(newell(r)) * 0.5 for r in self.rings]
        return float(a[0] - sum(a[1:]))

    @property
    def planarity(self) -> float:
        """Largest distance of a ring point from the polygon's plane (Newell normal
        through the exterior's mean point), in units of the coordinates."""
        n = newell(self.rings[0])
        ln = np.linalg.norm(n)
        if ln == 0:
            return float("inf")
        pts = np.concatenate(self.rings)
        return float(np.abs((pts - self.rings[0].mean(axis=0)) @ (n / ln)).max())


def open_ring(points: np.ndarray) -> np.ndarray:
    """Drop the closing point of a ring (GML repeats the first point at the end)."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) > 1 and np.array_equal(p[0], p[-1]):
        p = p[:-1]
    return p


def split_rings(points: np.ndarray, sizes) -> list:
    """Views of ``points`` (N, ...), one per ring of ``sizes`` (r,) rows each, back to
    back: ``np.split`` at the running sums (the same views), without its per-piece
    overhead (about 5 times as fast on a building's rings); [] for no rings."""
    stops = np.cumsum(sizes).tolist()
    return [points[a:b] for a, b in zip([0, *stops[:-1]], stops)]


def newell(ring: np.ndarray) -> np.ndarray:
    """Newell vector of a ring (k, 3): direction = normal, length = 2 * area."""
    nxt = np.roll(ring, -1, axis=0)
    return cross(ring, nxt).sum(axis=0) if len(ring) else np.zeros(3)


def _ring_newell_vectors(points: np.ndarray, ring_start: np.ndarray) -> np.ndarray:
    """Newell vectors of many rings stored back to back, (r, 3).

    points (N, 3) all ring points; ring_start (r,) index of each ring's first point.
    Points are taken relative to their ring's first point, which keeps precision.
    """
    n = len(points)
    ring_end = np.concatenate([ring_start[1:], [n]])
    ring_of = np.repeat(np.arange(len(ring_start)), ring_end - ring_start)
    nxt = np.arange(1, n + 1)
    nxt[ring_end - 1] = ring_start
    p = points - points[ring_start[ring_of]]
    c = cross(p, p[nxt])
    return np.add.reduceat(c, ring_start, axis=0) if n else np.zeros((0, 3))


#: rings with more vertices than this are triangulated by GEOS's constrained Delaunay
#: triangulation (O(n log n)); earcut, fast on the small rings of buildings, grows
#: about quadratically on huge convex rings (100 000 vertices of a circle: 3.8 s;
#: 10^6: minutes; GEOS: 8 s for 10^6 vertices, 30 s with a hole); see benchmarks/huge_polygon.py
LARGE_RING = 20_000


def _triangulate_2d(uv: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Flat (3t,) int64 indices into ``uv`` (k, 2) of the triangles of a polygon whose
    rings end at ``ends`` (exterior first, then holes; open rings)."""
    if len(uv) <= LARGE_RING:
        return np.asarray(mapbox_earcut.triangulate_float64(uv, ends), dtype=np.int64)
    import shapely

    starts = np.concatenate([[0], ends[:-1]]).astype(np.int64)
    rings = [uv[a:b] for a, b in zip(starts, ends.astype(np.int64))]
    poly = shapely.Polygon(rings[0], rings[1:])
    if not poly.is_valid:  # GEOS needs a valid polygon; earcut copes with more
        return np.asarray(mapbox_earcut.triangulate_float64(uv, ends), dtype=np.int64)
    tri = shapely.get_coordinates(shapely.get_parts(shapely.constrained_delaunay_triangles(poly)))
    tri = tri.reshape(-1, 4, 2)[:, :3].reshape(-1, 2)  # closed triangles: drop the repeat
    # back to indices: the triangulation adds no points, every corner is a ring vertex;
    # numpy orders complex numbers lexicographically (real, then imaginary part)
    key = uv[:, 0] + 1j * uv[:, 1]
    order = np.argsort(key, kind="stable")
    pos = np.clip(np.searchsorted(key[order], tri[:, 0] + 1j * tri[:, 1]), 0, len(uv) - 1)
    hit = uv[order[pos]]
    if not ((hit[:, 0] == tri[:, 0]) & (hit[:, 1] == tri[:, 1])).all():  # GEOS moved a point: be safe
        return np.asarray(mapbox_earcut.triangulate_float64(uv, ends), dtype=np.int64)
    return order[pos].astype(np.int64)


_MIX = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9], dtype=np.uint64)


def _duplicates(q: np.ndarray, point_poly: np.ndarray, n: int, polys, group=None) -> np.ndarray:
    """For each of ``n`` polygons the index of the polygon with the same points that is kept, or -1.

    q : (N, 3) int64 points quantized to the merge tolerance, all rings of all polygons
    point_poly : (N,) int64 polygon of each point (non-decreasing)
    polys : the n SourcePolygons (of equal polygons the first with a ``truth``
        class is kept, else the first)
    group : (n,) int64 mesh of each polygon (``triangulate_many``): only polygons of
        one group are duplicates; None = one group

    "The same points" is the same multiset of quantized points over all rings, so a
    face listed twice (double-sided, or front and back of a SketchUp export) or
    repeated with other ids is found whatever its start vertex and orientation.
    Candidates come from an order-independent 64-bit hash per polygon (sum and xor
    of mixed point hashes, and the count) and are confirmed exactly.
    """
    out = np.full(n, -1, dtype=np.int64)
    if n < 2:
        return out
    with np.errstate(over="ignore"):
        h = (q.astype(np.uint64) * _MIX).sum(axis=1, dtype=np.uint64)
        h ^= h >> np.uint64(29)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(32)
    count = np.bincount(point_poly, minlength=n)
    starts = np.concatenate([[0], np.cumsum(count)[:-1]])
    # sum and xor per polygon over its run of points (point_poly is non-decreasing):
    # reduceat, wrapping like add.at / bitwise_xor.at, without their per-element cost
    hsum, hxor = np.zeros(n, dtype=np.uint64), np.zeros(n, dtype=np.uint64)
    ne = np.flatnonzero(count)
    if len(ne):
        with np.errstate(over="ignore"):
            hsum[ne] = np.add.reduceat(h, starts[ne])
        hxor[ne] = np.bitwise_xor.reduceat(h, starts[ne])
    keys = [hsum, hxor, count.astype(np.uint64)]
    if group is not None:
        keys.append(np.asarray(group).astype(np.uint64))
    keys = np.stack(keys, axis=1)
    _, inv, cnt = unique_rows(keys)
    if (cnt == 1).all():
        return out
    for g in np.flatnonzero(cnt > 1):  # only polygons that collide (rare): exact check
        classes: list[tuple[np.ndarray, list]] = []  # (sorted points, members) of equal polygons
        for j in np.flatnonzero(inv == g):
            a = q[starts[j] : starts[j] + count[j]]
            a = a[np.lexsort(a.T[::-1])]
            for pts_, mem in classes:
                if np.array_equal(pts_, a):
                    mem.append(j)
                    break
            else:
                classes.append((a, [j]))
        for _, mem in classes:
            keep = next((j for j in mem if polys[j].truth), mem[0])  # keep a labeled copy
            for j in mem:
                if j != keep:
                    out[j] = keep
    return out


def _quad_turn(uv: np.ndarray, start: np.ndarray) -> np.ndarray:
    """For quads of ``uv`` (N, 2) starting at ``start`` (k,): +1 when strictly convex
    counter-clockwise, -1 when strictly convex clockwise, 0 otherwise (a reflex or
    nearly collinear corner: relative to the quad's size, 1e-9)."""
    if not len(start):
        return np.zeros(0, np.int64)
    q = uv[start[:, None] + np.arange(4)]  # (k, 4, 2)
    e = np.roll(q, -1, axis=1) - q
    f = np.roll(e, -1, axis=1)
    z = e[..., 0] * f[..., 1] - e[..., 1] * f[..., 0]  # (k, 4) turn at each corner
    eps = 1e-9 * (np.ptp(q, axis=1) ** 2).sum(axis=1)
    return np.where((z > eps[:, None]).all(axis=1), 1, np.where((z < -eps[:, None]).all(axis=1), -1, 0))


def triangulate(polygons: list[SourcePolygon], tol: float):
    """Triangulate polygons; merge coincident points into shared vertices.

    Parameters
    ----------
    polygons : list of SourcePolygon, local coordinates
    tol : float, points closer than about ``tol`` (same units) become one vertex

    Returns
    -------
    vertices (n, 3) float64, faces (m, 3) int64, face_polygon (m,) int64 index into
    the *kept* polygons, kept (list[int]) indices of the polygons that produced
    triangles, skipped (list[(int, str)]) index and reason of the others.
    """
    (out,) = triangulate_many(polygons, np.zeros(len(polygons), np.int64), [tol])
    return out


def _empty(skipped):
    return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64), [], sorted(skipped)


def triangulate_many(polygons: list[SourcePolygon], group: np.ndarray, tols) -> list[tuple]:
    """:func:`triangulate` of several meshes' polygons in one pass, each group on its own.

    Parameters
    ----------
    polygons : list of SourcePolygon, each in its group's local coordinates
    group : (p,) int64 non-decreasing group (mesh) of each polygon, 0 .. len(tols) - 1
    tols : (g,) float, the merge tolerance of each group

    Returns
    -------
    One :func:`triangulate` result per group, with indices local to the group (its
    polygons numbered from 0), equal to ``triangulate`` of that group's polygons
    alone: points merge, and polygons are duplicates, only within a group. Most
    buildings have a few dozen polygons, where a call per building is nearly all
    overhead; the CityGML reader builds its meshes in groups.
    """
    group = np.asarray(group, dtype=np.int64)
    n_groups = len(tols)
    tols = np.asarray(tols, dtype=np.float64)
    g_start = np.searchsorted(group, np.arange(n_groups))  # first polygon of each group
    per: list[list] = [[] for _ in range(n_groups)]  # skipped (local index, reason) per group

    def skip(i, reason):
        per[group[i]].append((i - g_start[group[i]], reason))

    # distinct points of each exterior ring, counted for all polygons at once
    ext_sizes = np.array([len(p.rings[0]) if p.rings else 0 for p in polygons], dtype=np.int64)
    if ext_sizes.sum():
        ext_pts = np.concatenate([p.rings[0] for p in polygons if p.rings and len(p.rings[0])])
        owner = np.repeat(np.arange(len(polygons)), ext_sizes)
        order = np.lexsort((ext_pts[:, 2], ext_pts[:, 1], ext_pts[:, 0], owner))
        sp_, so = ext_pts[order], owner[order]
        new = np.concatenate([[True], (so[1:] != so[:-1]) | np.any(sp_[1:] != sp_[:-1], axis=1)])
        distinct = np.bincount(so[new], minlength=len(polygons))
    else:
        distinct = np.zeros(len(polygons), np.int64)
    cand = np.flatnonzero(distinct >= 3)
    for i in np.flatnonzero(distinct < 3):
        skip(i, f"exterior ring has {distinct[i]} distinct points")
    rings = [r for i in cand for r in polygons[i].rings if len(r) >= 3]
    ring_poly = np.array([j for j, i in enumerate(cand) for r in polygons[i].rings if len(r) >= 3], dtype=np.int64)
    if not rings:
        return [_empty(per[g]) for g in range(n_groups)]
    sizes = np.array([len(r) for r in rings])
    ring_start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    pts = np.concatenate(rings)
    nv = _ring_newell_vectors(pts, ring_start)
    first_ring = np.concatenate([[True], ring_poly[1:] != ring_poly[:-1]])
    ext_idx = np.flatnonzero(first_ring)  # exterior ring of each candidate polygon
    normal = nv[ext_idx]
    ext_area = 0.5 * np.linalg.norm(normal, axis=1)
    hole_area = np.bincount(ring_poly[~first_ring], 0.5 * np.linalg.norm(nv[~first_ring], axis=1), len(cand))
    area = ext_area - hole_area
    # zero area relative to the polygon's own size (scale-free): area <= 1e-10 * diagonal²
    lo = np.minimum.reduceat(pts, ring_start[ext_idx], axis=0)
    hi = np.maximum.reduceat(pts, ring_start[ext_idx], axis=0)
    diag2 = ((hi - lo) ** 2).sum(axis=1)
    area_tol = 1e-10 * diag2
    # 2D frame per polygon from the exterior's Newell normal
    nn = normal / np.where(ext_area > 0, 2 * ext_area, 1.0)[:, None]
    helper = np.where(np.abs(nn[:, [0]]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = cross(nn, helper)
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    w = cross(nn, u)
    rp = ring_poly.repeat(sizes)
    rel = pts - pts[ring_start[ext_idx]][rp]
    uv = np.stack([np.einsum("ij,ij->i", rel, u[rp]), np.einsum("ij,ij->i", rel, w[rp])], axis=1)

    poly_first_ring = ext_idx
    poly_ring_end = np.concatenate([ext_idx[1:], [len(rings)]])
    cand_group = group[cand]
    pt_group = cand_group[rp]
    q = np.round(pts / tols[pt_group][:, None]).astype(np.int64)
    dup_of = _duplicates(q, rp, len(cand), [polygons[i] for i in cand], cand_group)
    first_size = sizes[poly_first_ring]
    one_ring = (poly_ring_end - poly_first_ring) == 1
    p0 = ring_start[poly_first_ring]
    ok = area > area_tol  # (NaN areas fail too)
    for j in np.flatnonzero(~ok):
        skip(cand[j], f"zero area ({area[j]:.3g})")
    for j in np.flatnonzero(ok & (dup_of >= 0)):
        o = cand[dup_of[j]]
        name = polygons[o].id or o - g_start[group[o]]
        skip(cand[j], f"duplicate of polygon {name} (the same points: a double-sided or repeated face)")
    ok &= dup_of < 0
    # triangles and strictly convex quads (most walls) without a call each: earcut gives a
    # convex quad (0 1 2 3) the triangles (2 3 0)(2 0 1) counter-clockwise, (1 0 3)(1 3 2)
    # clockwise; anything else (holes, more points, collinear or reflex corners) goes to it
    tri1 = ok & one_ring & (first_size == 3)
    quads = np.flatnonzero(ok & one_ring & (first_size == 4))
    turn = _quad_turn(uv, p0[quads])
    ccw, cw = quads[turn > 0], quads[turn < 0]
    simple = tri1.copy()
    simple[ccw] = simple[cw] = True
    t_poly = [np.flatnonzero(tri1), np.repeat(ccw, 2), np.repeat(cw, 2)]
    t_idx = [
        p0[tri1][:, None] + [0, 1, 2],
        (p0[ccw][:, None] + [2, 3, 0, 2, 0, 1]).reshape(-1, 3),
        (p0[cw][:, None] + [1, 0, 3, 1, 3, 2]).reshape(-1, 3),
    ]
    for j in np.flatnonzero(ok & ~simple):
        r0, r1 = poly_first_ring[j], poly_ring_end[j]
        p1 = ring_start[r1] if r1 < len(rings) else len(pts)
        ends = (ring_start[r0:r1] - p0[j] + sizes[r0:r1]).astype(np.uint32)
        t = _triangulate_2d(uv[p0[j] : p1], ends)
        if len(t) == 0:
            skip(cand[j], "triangulation failed (self-intersecting or collinear ring)")
            continue
        t_idx.append(t.reshape(-1, 3) + p0[j])
        t_poly.append(np.full(len(t) // 3, j, dtype=np.int64))
    t_poly = np.concatenate(t_poly).astype(np.int64)
    order = np.argsort(t_poly, kind="stable")  # polygon order, each polygon's triangles in their order
    t_poly = t_poly[order]
    # candidates that gave triangles, in polygon (so group) order: t_poly is sorted
    # (not np.unique, whose first call imports numpy.ma, 0.1 s of `citymesh-seg info`)
    made = t_poly[np.diff(t_poly, prepend=-1) != 0]
    if not len(made):
        return [_empty(per[g]) for g in range(n_groups)]
    tri = np.concatenate(t_idx).astype(np.int64)[order]
    # merge coincident points of a group: quantize to its tolerance grid (q above); the
    # group leads the sort, so each group's vertices come out as they would alone
    first, inverse, _ = unique_rows(np.column_stack([pt_group, q]))
    vertices = pts[first]
    faces = inverse[tri]
    face_polygon = np.searchsorted(made, t_poly)  # index into the kept candidates (made)
    # triangles whose corners merged into one another carry no area
    good = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    faces, face_polygon = faces[good], face_polygon[good]
    # orient triangles like their polygon (earcut output order is not guaranteed)
    fn = cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    flip = np.einsum("ij,ij->i", fn, nn[made][face_polygon]) < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    # back to one result per group, indices local to it
    v_cut = np.searchsorted(pt_group[first], np.arange(n_groups + 1))
    k_group = cand_group[made]
    k_cut = np.searchsorted(k_group, np.arange(n_groups + 1))
    f_cut = np.searchsorted(k_group[face_polygon], np.arange(n_groups + 1))
    kept_all = cand[made]
    out = []
    for g in range(n_groups):
        if k_cut[g] == k_cut[g + 1]:
            out.append(_empty(per[g]))
            continue
        fs = slice(f_cut[g], f_cut[g + 1])
        out.append(
            (
                vertices[v_cut[g] : v_cut[g + 1]],
                faces[fs] - v_cut[g],
                face_polygon[fs] - k_cut[g],
                (kept_all[k_cut[g] : k_cut[g + 1]] - g_start[g]).tolist(),
                sorted(per[g]),
            )
        )
    return out
