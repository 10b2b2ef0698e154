"""Planar region growing on the k-nearest-neighbour graph of a building's points.

The point-cloud counterpart of the ``planar`` mesh method, vectorized over all
points (no Python loop over points):

1. **Cores.** Points whose neighbourhood is planar (``planarity >= core_planarity``)
   are linked to their k nearest neighbours when the two normals are within
   ``angle`` and each lies within ``distance`` of the other's tangent plane; the
   connected components of at least ``min_points`` points are the seed regions.
   Points on ridges, eaves and corners have non-planar neighbourhoods: they join
   a region afterwards but never link two (as PCL's region growing lets
   high-curvature points join a region without growing it), so a ridge does not
   merge its two roof planes even where the normals turn gradually.
2. **Planes.** Each region gets its least-squares plane (``planes.fit_planes``);
   a region whose points lie farther than ``distance / 2`` (rms) from it leaked
   through a gentle fold (a low-pitched ridge): it is cut in two by 2-means on
   its normals and into connected parts, again while a part leaked.
3. **Assignment.** Every point takes, among the regions of itself and of its
   neighbours, the plane it is nearest to, if within ``distance``; repeated
   ``assign_rounds`` times, so regions also reach the points between them (a
   point's own normal is not asked: near an edge it is the average of two
   planes', and the nearest plane is the right one).
4. **Merge.** Neighbouring regions whose planes agree (normals within ``angle``,
   each centroid within ``distance`` of the other plane) become one; regions
   left with fewer than ``min_points`` points are dropped (label -1), and the
   final least-squares plane of each region is fitted.

Why not Open3D's iterated ``segment_plane`` (RANSAC): it fits the dominant plane
of the whole cloud at each step, so one plane takes every point near it,
including points of other facets lying on its extension (the far side of a
courtyard, a lower roof in the same plane) and the small facets go last or
never; RANSAC is random and its planes are not least-squares fits. Growing on
the neighbour graph keeps a facet connected and deterministic. Open3D's is the
anchor its benchmark measures against (``benchmarks/pointcloud.py``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .planes import Planes, fit_planes, plane_distance

#: defaults of :func:`grow_regions` (metres, degrees)
ANGLE_DEG = 10.0
DISTANCE = 0.15
MIN_POINTS = 20
CORE_PLANARITY = 0.7
ASSIGN_ROUNDS = 4


def _components(n, i, j, keep):
    """Connected component of each of n nodes over the edges (i, j) where ``keep``."""
    a = sp.coo_matrix((np.ones(int(keep.sum()), np.int8), (i[keep], j[keep])), shape=(n, n))
    return connected_components(a, directed=False)[1]


def _renumber(labels: np.ndarray, min_points: int) -> np.ndarray:
    """Labels of at least ``min_points`` points renumbered 0..s-1 by first point; others -1."""
    out = np.full(len(labels), -1, np.int64)
    ok = labels >= 0
    if not ok.any():
        return out
    u, first, inv, cnt = np.unique(labels[ok], return_index=True, return_inverse=True, return_counts=True)
    big = cnt >= min_points
    order = np.argsort(first[big], kind="stable")
    new = np.full(len(u), -1, np.int64)
    new[np.flatnonzero(big)[order]] = np.arange(int(big.sum()))
    out[ok] = new[inv.reshape(-1)]
    return out


def _edges(neighbours):
    n, k = neighbours.shape
    return np.repeat(np.arange(n), k), neighbours.reshape(-1)


def _core_regions(points, normals, neighbours, core, cos_angle, distance, min_points):
    i, j = _edges(neighbours)
    d = points[j] - points[i]
    keep = (
        core[i]
        & core[j]
        & (np.einsum("ij,ij->i", normals[i], normals[j]) >= cos_angle)
        & (np.abs(np.einsum("ij,ij->i", normals[i], d)) < distance)
        & (np.abs(np.einsum("ij,ij->i", normals[j], d)) < distance)
    )
    lab = _components(len(points), i, j, keep)
    lab = np.where(core, lab, -1)
    return _renumber(lab, min_points)


def assign_nearest(points, neighbours, labels, planes: Planes, distance, rounds=ASSIGN_ROUNDS):
    """Each point takes the nearest plane among its own and its neighbours' regions
    (within ``distance``, else -1), ``rounds`` times or until nothing changes."""
    n = len(points)
    for _ in range(rounds):
        cand = np.concatenate([labels[:, None], labels[neighbours]], axis=1)  # (n, k+1)
        has = cand >= 0
        c = np.where(has, cand, 0)
        dist = plane_distance(points[:, None, :], planes.normal[c], planes.offset[c])
        ok = has & (dist < distance)
        dist = np.where(ok, dist, np.inf)
        best = np.argmin(dist, axis=1)
        new = np.where(np.isfinite(dist[np.arange(n), best]), cand[np.arange(n), best], -1)
        if np.array_equal(new, labels):
            break
        labels = new
    return labels


def _merge(points, neighbours, labels, planes: Planes, cos_angle, distance):
    """Merge neighbouring regions whose least-squares planes agree."""
    s = len(planes.count)
    if s < 2:
        return labels
    i, j = _edges(neighbours)
    a, b = labels[i], labels[j]
    m = (a >= 0) & (b >= 0) & (a != b)
    pairs = np.unique(np.stack([np.minimum(a[m], b[m]), np.maximum(a[m], b[m])], axis=1), axis=0)
    if not len(pairs):
        return labels
    p, q = pairs[:, 0], pairs[:, 1]
    same = (
        (np.abs(np.einsum("ij,ij->i", planes.normal[p], planes.normal[q])) >= cos_angle)
        & (plane_distance(planes.centroid[p], planes.normal[q], planes.offset[q]) < distance)
        & (plane_distance(planes.centroid[q], planes.normal[p], planes.offset[p]) < distance)
    )
    comp = _components(s, p, q, same)
    return np.where(labels >= 0, comp[np.maximum(labels, 0)], -1)


#: how many times a leaked region is halved at most (2 ** SPLIT_DEPTH planes)
SPLIT_DEPTH = 3


def _split_leaked(points, normals, neighbours, labels, leaked, distance, min_points):
    """Labels with each ``leaked`` region (its points farther than ``distance / 2``
    rms from its plane) cut in two by 2-means on its normals, then into connected
    parts, each again while it leaked (``SPLIT_DEPTH`` times); parts below
    ``min_points`` are left to the assignment (-1)."""
    from scipy.cluster.vq import kmeans2

    labels = labels.copy()
    nxt = int(labels.max()) + 1
    todo = [(int(r), SPLIT_DEPTH) for r in leaked]
    while todo:
        r, depth = todo.pop()
        idx = np.flatnonzero(labels == r)
        if depth == 0 or len(idx) < 2 * min_points:
            continue
        nrm = normals[idx] * np.where(normals[idx, 2:3] < 0, -1.0, 1.0)  # one hemisphere
        _, half = kmeans2(nrm, 2, seed=0, minit="++")
        # connected parts of each half over the neighbour graph (within the region)
        pos = np.full(len(points), -1)
        pos[idx] = np.arange(len(idx))
        i = np.repeat(idx, neighbours.shape[1])
        j = neighbours[idx].reshape(-1)
        inside = pos[j] >= 0
        pi, pj = pos[i[inside]], pos[j[inside]]
        keep = half[pi] == half[pj]
        part = _components(len(idx), pi, pj, keep)
        labels[idx] = -1
        for q in np.unique(part):
            mine = idx[part == q]
            if len(mine) < min_points:
                continue
            labels[mine] = nxt
            pl = fit_planes(points[mine], np.zeros(len(mine), np.int64), 1)
            if pl.rms[0] > distance / 2:
                todo.append((nxt, depth - 1))
            nxt += 1
    return _renumber(labels, min_points)


def grow_regions(
    points: np.ndarray,
    normals: np.ndarray,
    neighbours: np.ndarray,
    planarity: np.ndarray,
    *,
    angle: float = ANGLE_DEG,
    distance: float = DISTANCE,
    min_points: int = MIN_POINTS,
    core_planarity: float = CORE_PLANARITY,
    assign_rounds: int = ASSIGN_ROUNDS,
) -> tuple[np.ndarray, Planes]:
    """Planar regions of one building's points.

    points (n, 3) local metres, normals (n, 3) unit, neighbours (n, k) int64,
    planarity (n,) in [0, 1]; angle in degrees, distance in metres.
    Returns labels (n,) int64 (0..s-1, -1 for points in no region) and the regions'
    least-squares :class:`Planes`.
    """
    n = len(points)
    if n == 0 or neighbours.shape[1] == 0:
        return np.full(n, -1, np.int64), fit_planes(points, np.full(n, -1), 0)
    cos_a = np.cos(np.radians(angle))
    core = planarity >= core_planarity
    labels = _core_regions(points, normals, neighbours, core, cos_a, distance, min_points)
    s = int(labels.max()) + 1
    planes = fit_planes(points, labels, s)
    leaked = np.flatnonzero(planes.rms > distance / 2)
    if len(leaked):  # split the regions that leaked through a gentle fold
        labels = _split_leaked(points, normals, neighbours, labels, leaked, distance, min_points)
        planes = fit_planes(points, labels, int(labels.max()) + 1)
    if not len(planes.count):  # no region of min_points: nothing planar enough
        return np.full(n, -1, np.int64), planes
    labels = assign_nearest(points, neighbours, labels, planes, distance, assign_rounds)
    labels = _renumber(labels, 1)
    planes = fit_planes(points, labels, int(labels.max()) + 1)
    labels = _merge(points, neighbours, labels, planes, cos_a, distance)
    labels = _renumber(labels, min_points)
    planes = fit_planes(points, labels, int(labels.max()) + 1)
    return labels, planes
