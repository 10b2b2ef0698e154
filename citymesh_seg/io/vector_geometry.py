"""Geometry of GIS layer features: polygon pieces of segments as MultiPolygonZ.

The part of ``io/vector.py`` that turns a building's source polygons, split by
segment and class, into rings: a polygon whole where all its triangles are in one
feature, else the union of its triangles in the polygon's plane (``_union_in_plane``),
assembled into shapely MultiPolygons in one vectorized call (``_multipolygons``).
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry.polygon import orient


def _ranges(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s, s + l) for s, l in zip(starts, lengths)])``, vectorized."""
    lengths = np.asarray(lengths, np.int64)
    if not len(lengths):
        return np.zeros(0, np.int64)
    return np.repeat(np.asarray(starts, np.int64) - np.r_[0, np.cumsum(lengths)[:-1]], lengths) + np.arange(
        int(lengths.sum())
    )


def _ring_table(mesh, have_polys: bool):
    """The source polygons' rings back to back (holes of fewer than 3 points left out).

    Returns points (N, 3) local coordinates, ring start (R,) and size (R,) into
    them, and per polygon (p,) its first ring and number of rings. A mesh without
    source polygons gets one triangle ring per face.
    """
    if have_polys:
        rings = [[r for r in p.rings if len(r) >= 3] for p in mesh.polygons]
        n_rings = np.array([len(rs) for rs in rings], np.int64)
        flat = [r for rs in rings for r in rs]
        sizes = np.array([len(r) for r in flat], np.int64)
        pts = np.concatenate(flat) if flat else np.zeros((0, 3))
    else:
        pts = mesh.vertices[mesh.faces].reshape(-1, 3)
        sizes = np.full(mesh.n_faces, 3, np.int64)
        n_rings = np.ones(mesh.n_faces, np.int64)
    return pts, np.r_[0, np.cumsum(sizes)[:-1]], sizes, np.r_[0, np.cumsum(n_rings)[:-1]], n_rings


def _planes(pts, ring_start, sizes, ext):
    """Origin (k, 3) and axes u, w (k, 3) of the plane of each exterior ring ``ext`` (k,)
    (Newell normal n; u, w, n right-handed, so counter-clockwise in (u, w) = about n)."""
    from ..polygons import _ring_newell_vectors

    n = _ring_newell_vectors(pts, ring_start)[ext]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    helper = np.where(np.abs(n[:, [0]]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(n, helper)
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    origin = np.add.reduceat(pts, ring_start, axis=0)[ext] / sizes[ext, None] if len(pts) else np.zeros((0, 3))
    return origin, u, np.cross(n, u)


def _union_in_plane(tri, uv, area, origin, u, w, rtol: float = 1e-3):
    """Union of the triangles of one polygon piece in the polygon's plane.

    tri (t, 3, 3) local coordinates, uv (t, 3, 2) the same in the plane's (u, w)
    axes, area: the triangles' total (3D) area; origin, u, w (3,) the plane.

    Returns a list of polygons, each a list of open rings (k, 3), exterior first,
    oriented like the polygon (exterior counter-clockwise about its normal, holes
    clockwise). Every vertex gets back the 3D position of the triangle vertex it
    comes from (a point the union creates is put on the plane), so the piece's
    outline is the triangles' outline in 3D even where the polygon is not quite
    plane. None when the union's area in the plane differs from the triangles'
    by more than ``rtol`` (triangles folded or far out of the plane, overlapping,
    or slivers that union to nothing): the caller keeps the triangles then. On
    the real files of ../shared/data, 2 % of the split pieces are kept as
    triangles, nearly all of them slivers whose union differs by more than 10 %.
    """
    merged = shapely.buffer(shapely.union_all(shapely.polygons(uv), grid_size=None), 0)
    if not area > 0 or abs(merged.area - area) > rtol * area:
        return None
    polys = [orient(g, 1.0) for g in getattr(merged, "geoms", [merged]) if g.geom_type == "Polygon" and not g.is_empty]
    rings2 = [np.asarray(r.coords)[:-1] for g in polys for r in [g.exterior, *g.interiors]]
    if not rings2:
        return None
    flat = np.concatenate(rings2)
    # exact match of the union's vertices with the triangles' (GEOS keeps input coordinates)
    cand = uv.reshape(-1, 2)
    _, inv = np.unique(np.concatenate([cand, flat]), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    src = np.full(int(inv.max()) + 1, -1, np.int64)
    src[inv[: len(cand)][::-1]] = np.arange(len(cand))[::-1]
    hit = src[inv[len(cand) :]]
    pts = np.where(
        (hit >= 0)[:, None], tri.reshape(-1, 3)[np.maximum(hit, 0)], origin + flat[:, :1] * u + flat[:, 1:2] * w
    )
    rings = np.split(pts, np.cumsum([len(r) for r in rings2])[:-1])
    out, k = [], 0
    for g in polys:
        out.append(rings[k : k + 1 + len(g.interiors)])
        k += 1 + len(g.interiors)
    return out


def _piece_geometry(mesh, have_polys, fp, order, starts, n_in, p_of, whole, piece_feat, n_feat):
    """Geometry of polygon pieces grouped into features (see ``_building``).

    A piece that is a whole source polygon is that polygon's rings (gathered for
    all such pieces at once); the others are the union of their triangles in the
    polygon's plane, or their triangles (``_union_in_plane``).
    """
    t_pts, t_start, t_size, poly_ring0, poly_nr = _ring_table(mesh, have_polys)
    # ring level records (piece, part within the piece, ring id): whole pieces first, vectorized
    wj = np.flatnonzero(whole)
    r_piece = [np.repeat(wj, poly_nr[p_of[wj]])]
    r_part = [np.zeros(len(r_piece[0]), np.int64)]
    r_id = [_ranges(poly_ring0[p_of[wj]], poly_nr[p_of[wj]])]
    split = np.flatnonzero(~whole)
    extra, e_piece, e_part = [], [], []
    if len(split):
        faces = np.concatenate([order[starts[j] : starts[j] + n_in[j]] for j in split])
        polys = np.unique(fp[faces])
        origin, u, w = (np.zeros((len(poly_nr), 3)) for _ in range(3))
        origin[polys], u[polys], w[polys] = _planes(t_pts, t_start, t_size, poly_ring0[polys])
        area = mesh.face_areas
        for j in split:
            g = order[starts[j] : starts[j] + n_in[j]]
            p = p_of[j]
            tri = mesh.vertices[mesh.faces[g]]
            rel = tri - origin[p]
            uv = np.stack([rel @ u[p], rel @ w[p]], axis=-1)
            parts = _union_in_plane(tri, uv, area[g].sum(), origin[p], u[p], w[p]) or [[t] for t in tri]
            for k, part in enumerate(parts):
                extra.extend(part)
                e_piece.extend([j] * len(part))
                e_part.extend([k] * len(part))
    e_sizes = np.array([len(r) for r in extra], np.int64)
    r_piece.append(np.array(e_piece, np.int64))
    r_part.append(np.array(e_part, np.int64))
    r_id.append(len(t_size) + np.arange(len(extra)))
    r_piece, r_part, r_id = (np.concatenate(x) for x in (r_piece, r_part, r_id))
    # rings in feature order, then piece, part and their own order (exterior first)
    rank = np.empty(len(piece_feat), np.int64)
    rank[np.argsort(piece_feat, kind="stable")] = np.arange(len(piece_feat))
    o = np.lexsort((np.arange(len(r_id)), r_part, rank[r_piece]))
    r_piece, r_part, r_id = r_piece[o], r_part[o], r_id[o]
    all_pts = np.concatenate([t_pts] + extra) if extra else t_pts
    all_start = np.r_[t_start, len(t_pts) + np.r_[0, np.cumsum(e_sizes)[:-1]]] if extra else t_start
    all_size = np.r_[t_size, e_sizes]
    ring_sizes = all_size[r_id]
    pts = all_pts[_ranges(all_start[r_id], ring_sizes)]
    new_part = (
        np.r_[True, (r_piece[1:] != r_piece[:-1]) | (r_part[1:] != r_part[:-1])] if len(r_id) else np.zeros(0, bool)
    )
    part_at = np.flatnonzero(new_part)
    part_rings = np.diff(np.r_[part_at, len(r_id)])
    feat_parts = np.bincount(piece_feat[r_piece[part_at]], minlength=n_feat)
    return pts, ring_sizes, part_rings.astype(np.int64), feat_parts.astype(np.int64)


def _multipolygons(pts, ring_sizes, part_rings, feat_parts):
    """MultiPolygon Z array (F,) from open rings back to back (see ``_building``)."""
    ends = np.cumsum(ring_sizes)
    closed = np.insert(pts, ends, pts[ends - ring_sizes], axis=0)
    offsets = (np.r_[0, np.cumsum(ring_sizes + 1)], np.r_[0, np.cumsum(part_rings)], np.r_[0, np.cumsum(feat_parts)])
    return shapely.from_ragged_array(shapely.GeometryType.MULTIPOLYGON, closed, offsets)
