"""Geometry of GIS layer features: polygon pieces of segments as MultiPolygonZ.

The part of ``io/vector.py`` that turns a building's source polygons, split by
segment and class, into rings: a polygon whole where all its triangles are in one
feature, else the union of its triangles in the polygon's plane (``_union_pieces``),
assembled into shapely MultiPolygons in one vectorized call (``_multipolygons``).
"""

from __future__ import annotations

import numpy as np
import shapely

from ..features import joined_meshes
from ..features import ranges as _ranges
from ..figures import group_faces


def _cum0(a) -> np.ndarray:
    """(len(a) + 1,) running sum of ``a`` from 0."""
    return np.concatenate([[0], np.cumsum(a)])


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
    return (
        pts,
        np.concatenate([[0], np.cumsum(sizes)[:-1]]),
        sizes,
        np.concatenate([[0], np.cumsum(n_rings)[:-1]]),
        n_rings,
    )


def _planes(pts, ring_start, sizes, ext):
    """Origin (k, 3) and axes u, w (k, 3) of the plane of each exterior ring ``ext`` (k,)
    (Newell normal n; u, w, n right-handed, so counter-clockwise in (u, w) = about n)."""
    from ..polygons import _ring_newell_vectors, cross

    n = _ring_newell_vectors(pts, ring_start)[ext]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    helper = np.where(np.abs(n[:, [0]]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = cross(n, helper)
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    origin = np.add.reduceat(pts, ring_start, axis=0)[ext] / sizes[ext, None] if len(pts) else np.zeros((0, 3))
    return origin, u, cross(n, u)


def _union_pieces(mesh, faces, piece, poly, n_pieces, origin, u, w, rtol: float = 1e-3):
    """Union of the triangles of each polygon piece in its polygon's plane, for all the
    split pieces of a building at once.

    faces (T,) the pieces' faces back to back, piece (T,) int64 the piece (0 .. J-1) of
    each, poly (J,) int64 each piece's polygon; origin, u, w (p, 3) the polygons'
    planes (``_planes``).

    Returns the rings of the pieces' polygon parts: points (N, 3) open rings back to
    back (local coordinates), their sizes (R,), and per ring its piece (R,) and its
    part within the piece (R,); a part's exterior comes first (counter-clockwise
    about the polygon's normal), then its holes (clockwise). Every vertex gets back
    the 3D position of the triangle vertex it comes from (a point the union creates is
    put on the plane), so the outline is the triangles' outline in 3D even where the
    polygon is not quite plane. A piece whose union's area in the plane differs from
    its triangles' (3D) area by more than ``rtol`` (triangles folded or far out of the
    plane, overlapping, or slivers that union to nothing) is given as its triangles,
    one part each. On the real files of ../shared/data, 2 % of the split pieces are
    kept as triangles, nearly all of them slivers whose union differs by more than 10 %.
    An invalid union is mended with buffer(0); a valid one is kept as GEOS gives it
    (buffer(0) would only reorder its rings: on the shared files every union is
    valid, and the buffer took a tenth of the default's GeoPackage write).
    GEOS runs once per piece (the union); everything else is one vectorized pass.
    """
    tri = mesh.vertices[mesh.faces[faces]]  # (T, 3, 3)
    p = poly[piece]
    rel = tri - origin[p][:, None, :]
    uv = np.stack([(rel @ u[p][:, :, None])[..., 0], (rel @ w[p][:, :, None])[..., 0]], axis=-1)
    bounds = np.concatenate([[0], np.cumsum(np.bincount(piece, minlength=n_pieces))])
    merged = _unions(shapely.polygons(uv), piece, bounds)
    bad = ~shapely.is_valid(merged)  # buffer(0) mends an invalid union; a valid one it only reorders
    merged[bad] = shapely.buffer(merged[bad], 0)
    area = np.bincount(piece, mesh.face_areas[faces], minlength=n_pieces)
    ok = np.flatnonzero((area > 0) & ~(np.abs(shapely.area(merged) - area) > rtol * area))
    parts, pi = shapely.get_parts(merged[ok], return_index=True)
    keep = (shapely.get_type_id(parts) == shapely.GeometryType.POLYGON) & ~shapely.is_empty(parts)
    parts, pi = shapely.orient_polygons(parts[keep], exterior_cw=False), ok[pi[keep]]
    part_no = np.arange(len(pi)) - np.searchsorted(pi, pi)  # get_parts keeps the pieces' order
    rings, ri = shapely.get_rings(parts, return_index=True)
    xy, ci = shapely.get_coordinates(rings, return_index=True)
    open_ = np.concatenate([ci[1:] == ci[:-1], [False]])  # drop each ring's closing point
    xy, ci = xy[open_], ci[open_]
    r_piece, r_part = pi[ri], part_no[ri]
    # exact match of the union's vertices with the triangles' of the same piece (GEOS keeps input coordinates)
    c_piece = np.repeat(piece, 3)
    f_piece = r_piece[ci]
    hit = _first_equal(c_piece, uv.reshape(-1, 2), f_piece, xy)
    fp = poly[f_piece]
    pts = np.where(
        (hit >= 0)[:, None], tri.reshape(-1, 3)[np.maximum(hit, 0)], origin[fp] + xy[:, :1] * u[fp] + xy[:, 1:2] * w[fp]
    )
    # pieces without a usable union: their triangles
    done = np.zeros(n_pieces, bool)
    done[pi] = True
    t_of = np.flatnonzero(~done[piece])
    t_part = t_of - bounds[piece[t_of]]  # a piece's faces are contiguous: one part per triangle
    sizes = np.concatenate([np.bincount(ci, minlength=len(rings)), np.full(len(t_of), 3)]).astype(np.int64)
    return (
        np.concatenate([pts, tri[t_of].reshape(-1, 3)]),
        sizes,
        np.concatenate([r_piece, piece[t_of]]).astype(np.int64),
        np.concatenate([r_part, t_part]).astype(np.int64),
    )


def _unions(tris, piece, bounds):
    """``shapely.union_all`` of each piece's triangles: tris (T,) polygons, piece (T,)
    sorted, bounds (J + 1,) each piece's first triangle. The pieces go to GEOS by
    rows of a padded table (``union_all(axis=1)``, missing ones ignored), pieces of
    up to 2, 4, 8, ... triangles in one table each: one vectorized call per size,
    the same union of the same triangles as one call per piece."""
    count = np.diff(bounds)
    out = np.empty(len(count), object)
    if not len(count):
        return out
    width = 1 << np.ceil(np.log2(np.maximum(count, 1))).astype(np.int64)
    col = np.arange(len(piece)) - bounds[piece]
    for w in np.unique(width).tolist():
        rows = np.flatnonzero(width == w)
        row_of = np.full(len(count), -1, np.int64)
        row_of[rows] = np.arange(len(rows))
        t = np.flatnonzero(row_of[piece] >= 0)
        table = np.full((len(rows), w), None, object)
        table[row_of[piece[t]], col[t]] = tris[t]
        out[rows] = shapely.union_all(table, axis=1)
    return out


def _first_equal(a_group, a_xy, b_group, b_xy) -> np.ndarray:
    """For each row of (b_group (n,), b_xy (n, 2)), the first row of (a_group (m,),
    a_xy (m, 2)) with the same group and exactly the same coordinates, else -1."""
    group = np.concatenate([a_group, b_group])
    xy = np.concatenate([a_xy, b_xy])
    m = len(a_group)
    o = np.lexsort((np.arange(len(group)), xy[:, 1], xy[:, 0], group))  # a's rows first among equals
    g, x = group[o], xy[o]
    new = np.ones(len(o), bool)
    new[1:] = (g[1:] != g[:-1]) | (x[1:, 0] != x[:-1, 0]) | (x[1:, 1] != x[:-1, 1])
    head = o[np.flatnonzero(new)[np.cumsum(new) - 1]]  # the first row of each run of equal keys
    hit = np.empty(len(o), np.int64)
    hit[o] = head
    hit = hit[m:]
    return np.where(hit < m, hit, -1)


def _piece_geometry(mesh, have_polys, fp, order, starts, n_in, p_of, whole, piece_feat, n_feat):
    """Geometry of polygon pieces grouped into features (see ``_building``).

    A piece that is a whole source polygon is that polygon's rings (gathered for
    all such pieces at once); the others are the union of their triangles in the
    polygon's plane, or their triangles (``_union_pieces``).
    """
    return _pieces(mesh, _ring_table(mesh, have_polys), fp, order, starts, n_in, p_of, whole, piece_feat, n_feat)


class _Meshes:
    """The meshes of a batch back to back (faces index the joined vertices), as
    ``_union_pieces`` reads a mesh; each building stays in its own local frame."""

    __slots__ = ("vertices", "faces", "face_areas")

    def __init__(self, meshes):
        self.vertices, self.faces, _, _ = joined_meshes(meshes)
        self.face_areas = np.concatenate([m.face_areas for m in meshes])


def piece_geometry_many(items) -> list:
    """``_piece_geometry`` of the features of many buildings in one pass, for each the
    same arrays as alone (the same pieces, rings and points in the same order).

    items : per building (mesh, have_polys, fp (m,) polygon of each face, labels (m,),
        classes (m,) str, feature (m,) of each face, number of features); every
        mesh has faces. Returns per building (pts, ring_sizes, part_rings, feat_parts).
    """
    meshes = [it[0] for it in items]
    tables = [_ring_table(m, hp) for m, hp, *_ in items]
    p0 = _cum0([len(t[3]) for t in tables])
    q0 = _cum0([it[6] for it in items])
    t0 = _cum0([len(t[0]) for t in tables])
    r0 = _cum0([len(t[2]) for t in tables])
    fp = np.concatenate([it[2] + p0[i] for i, it in enumerate(items)])
    lab = np.concatenate([it[3] for it in items])
    _, ci = np.unique(np.concatenate([np.asarray(it[4], dtype=str) for it in items]), return_inverse=True)
    feat = np.concatenate([it[5] + q0[i] for i, it in enumerate(items)])
    table = (
        np.concatenate([t[0] for t in tables]),
        np.concatenate([t[1] + t0[i] for i, t in enumerate(tables)]),
        np.concatenate([t[2] for t in tables]),
        np.concatenate([t[3] + r0[i] for i, t in enumerate(tables)]),
        np.concatenate([t[4] for t in tables]),
    )
    # pieces: the faces of one polygon in one segment with one class (polygons are
    # numbered building after building, so each building's pieces come in its order)
    _, order, starts = group_faces(fp, lab, ci.astype(np.int64).reshape(-1))
    pfirst = order[starts]
    p_of = fp[pfirst]
    n_in = np.diff(np.concatenate([starts, [len(fp)]]))
    whole = n_in == np.bincount(fp, minlength=int(p0[-1]))[p_of]
    pts, ring_sizes, part_rings, feat_parts = _pieces(
        _Meshes(meshes), table, fp, order, starts, n_in, p_of, whole, feat[pfirst], int(q0[-1])
    )
    # back to buildings: features, then their parts, rings and points, are in building order
    parts_at = _cum0(feat_parts)[q0]
    rings_at = _cum0(part_rings)[parts_at]
    pts_at = _cum0(ring_sizes)[rings_at]
    return [
        (
            pts[pts_at[i] : pts_at[i + 1]],
            ring_sizes[rings_at[i] : rings_at[i + 1]],
            part_rings[parts_at[i] : parts_at[i + 1]],
            feat_parts[q0[i] : q0[i + 1]],
        )
        for i in range(len(items))
    ]


def _pieces(mesh, table, fp, order, starts, n_in, p_of, whole, piece_feat, n_feat):
    """``_piece_geometry`` on the ring table of ``mesh`` (``_ring_table``)."""
    t_pts, t_start, t_size, poly_ring0, poly_nr = table
    # ring level records (piece, part within the piece, ring id): whole pieces first, vectorized
    wj = np.flatnonzero(whole)
    r_piece = [np.repeat(wj, poly_nr[p_of[wj]])]
    r_part = [np.zeros(len(r_piece[0]), np.int64)]
    r_id = [_ranges(poly_ring0[p_of[wj]], poly_nr[p_of[wj]])]
    split = np.flatnonzero(~whole)
    e_pts, e_sizes = np.zeros((0, 3)), np.zeros(0, np.int64)
    if len(split):
        faces = order[_ranges(starts[split], n_in[split])]
        s_piece = np.repeat(np.arange(len(split)), n_in[split])
        polys = np.unique(fp[faces])
        origin, u, w = (np.zeros((len(poly_nr), 3)) for _ in range(3))
        origin[polys], u[polys], w[polys] = _planes(t_pts, t_start, t_size, poly_ring0[polys])
        e_pts, e_sizes, e_piece, e_part = _union_pieces(mesh, faces, s_piece, p_of[split], len(split), origin, u, w)
        r_piece.append(split[e_piece])
        r_part.append(e_part)
        r_id.append(len(t_size) + np.arange(len(e_sizes)))
    r_piece, r_part, r_id = (np.concatenate(x) for x in (r_piece, r_part, r_id))
    # rings in feature order, then piece, part and their own order (exterior first)
    rank = np.empty(len(piece_feat), np.int64)
    rank[np.argsort(piece_feat, kind="stable")] = np.arange(len(piece_feat))
    o = np.lexsort((np.arange(len(r_id)), r_part, rank[r_piece]))
    r_piece, r_part, r_id = r_piece[o], r_part[o], r_id[o]
    all_pts = np.concatenate([t_pts, e_pts])
    all_start = (
        np.concatenate([t_start, len(t_pts) + np.concatenate([[0], np.cumsum(e_sizes)[:-1]])])
        if len(e_sizes)
        else t_start
    )
    all_size = np.concatenate([t_size, e_sizes])
    ring_sizes = all_size[r_id]
    pts = all_pts[_ranges(all_start[r_id], ring_sizes)]
    new_part = (
        np.concatenate([[True], (r_piece[1:] != r_piece[:-1]) | (r_part[1:] != r_part[:-1])])
        if len(r_id)
        else np.zeros(0, bool)
    )
    part_at = np.flatnonzero(new_part)
    part_rings = np.diff(np.concatenate([part_at, [len(r_id)]]))
    feat_parts = np.bincount(piece_feat[r_piece[part_at]], minlength=n_feat)
    return pts, ring_sizes, part_rings.astype(np.int64), feat_parts.astype(np.int64)


def _multipolygons(pts, ring_sizes, part_rings, feat_parts):
    """MultiPolygon Z array (F,) from open rings back to back (see ``_building``)."""
    ends = np.cumsum(ring_sizes)
    closed = np.insert(pts, ends, pts[ends - ring_sizes], axis=0)
    offsets = (_cum0(ring_sizes + 1), _cum0(part_rings), _cum0(feat_parts))
    return shapely.from_ragged_array(shapely.GeometryType.MULTIPOLYGON, closed, offsets)
