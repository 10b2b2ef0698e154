"""Planar facets by region growing over the face adjacency (``--method planar``).

Recovers roof facets and wall planes from triangle soups (Collada has no
polygons) and gives the classifier and the polygon-level export their regions.

Algorithm (vectorized; each step works on all faces at once):

1. Outward, consistent normals (``orient.py``), so that a flipped triangle of a
   plane still joins it.
2. Two adjacent faces may join when their normals differ by less than
   ``angle_tol`` degrees and each face's centroid lies within ``distance_tol``
   of the other's plane.
3. Regions are the connected components of those joins. Each region gets an
   area-weighted plane (mean normal, mean offset); faces whose vertices lie
   farther than ``distance_tol`` from their region's plane, or whose normal is
   farther than ``angle_tol`` from it, lose their joins (this stops a chain of
   small bends — a cylinder — from growing into one region), and the regions are
   recomputed, at most ``max_refine`` times.
4. Regions smaller than ``min_area`` (units²) merge into the adjacent region
   whose plane normal is closest to theirs, round by round, until no small
   region has a neighbour left.

Units: ``distance_tol`` and ``min_area`` are in the mesh's units (metres for
georeferenced input); ``relative=True`` makes them fractions of the building's
maximum radius (and its square), for unitless meshes.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .base import Bool, Int, Real, Segmenter, register, report


def _components(pairs, keep, m):
    a = pairs[keep]
    g = sp.coo_matrix((np.ones(len(a)), (a[:, 0], a[:, 1])), shape=(m, m))
    return connected_components(g, directed=False)[1]


def _region_planes(labels, normals, centroids, areas):
    n_reg = labels.max() + 1
    wn = np.zeros((n_reg, 3))
    np.add.at(wn, labels, normals * areas[:, None])
    ln = np.linalg.norm(wn, axis=1, keepdims=True)
    rn = np.divide(wn, ln, out=np.zeros_like(wn), where=ln > 0)
    tot = np.bincount(labels, areas, n_reg)
    d = np.bincount(labels, np.einsum("ij,ij->i", centroids, rn[labels]) * areas, n_reg)
    d = np.divide(d, tot, out=np.zeros_like(d), where=tot > 0)
    return rn, d, tot


@register("planar")
class PlanarRegions(Segmenter):
    """Region growing of planar facets.

    Parameters
    ----------
    angle_tol : float, degrees between normals of faces of one facet
    distance_tol : float, distance of a face from its facet's plane (mesh units)
    min_area : float, facets below this area (units²) merge into a neighbour
    max_refine : int, rounds of plane fitting that split drifting regions
    relative : bool, ``distance_tol`` and ``min_area`` as fractions of the max radius
    """

    parameters = {
        "angle_tol": Real(0, 90, low_open=True, high_open=True, unit="degrees"),
        "distance_tol": Real(0, low_open=True, finite=False),
        "min_area": Real(0, finite=False),
        "max_refine": Int(0),
        "relative": Bool(),
    }

    def __init__(self, *, angle_tol=5.0, distance_tol=0.1, min_area=1.0, max_refine=3, relative=False):
        self.angle_tol = angle_tol
        self.distance_tol = distance_tol
        self.min_area = min_area
        self.max_refine = max_refine
        self.relative = relative

    def _fit(self, mesh, progress):
        if self._is_default():
            cached = vars(mesh).get("planar_regions")  # cache_planar_regions, for a group of buildings
            if cached is not None:
                report(progress, 1.0, "planar regions of the group")
                return cached
        return self._fit_many([mesh], progress)[0]

    def _is_default(self) -> bool:
        """The parameters of ``BuildingMesh.planar_regions`` (the defaults)."""
        return self.get_params() == _default_params()

    def _fit_many(self, meshes, progress=None) -> list[np.ndarray]:
        """Labels (m_i,) of each of ``meshes`` (none empty), all grown in one pass: faces
        back to back, each mesh's adjacency its own, so that regions never cross
        meshes and each mesh's labels are those of a run on it alone (up to an offset)."""
        nf = np.array([m.n_faces for m in meshes], np.int64)
        f0 = np.concatenate([[0], np.cumsum(nf)])
        m = int(f0[-1])
        face_mesh = np.repeat(np.arange(len(meshes)), nf)
        areas = np.concatenate([mesh.face_areas for mesh in meshes])
        cent = np.concatenate([mesh.face_centroids for mesh in meshes])
        normals = np.concatenate([mesh.outward_normals for mesh in meshes])  # the orientation repair, cached
        scale = np.ones(len(meshes))
        if self.relative:
            for b, mesh in enumerate(meshes):
                ca, aa = mesh.face_centroids, mesh.face_areas
                g = (ca * aa[:, None]).sum(axis=0) / max(aa.sum(), 1e-300)
                scale[b] = float(np.linalg.norm(mesh.vertices - g, axis=1).max())
        dtol = (float(self.distance_tol) * scale)[face_mesh]  # per face
        amin = (float(self.min_area) * scale**2)[face_mesh]
        cos_tol = np.cos(np.radians(float(self.angle_tol)))
        pairs = np.concatenate([mesh.face_adjacency + o for mesh, o in zip(meshes, f0)]).reshape(-1, 2)
        i, j = pairs[:, 0], pairs[:, 1]
        ni, nj = normals[i], normals[j]
        dc = cent[j] - cent[i]
        dt = dtol[i]
        keep = (
            (np.einsum("ij,ij->i", ni, nj) >= cos_tol)
            & (np.abs(np.einsum("ij,ij->i", ni, dc)) <= dt)
            & (np.abs(np.einsum("ij,ij->i", nj, dc)) <= dt)
        )
        labels = _components(pairs, keep, m)
        report(progress, 0.3, "regions grown")
        corners = np.concatenate([mesh.vertices[mesh.faces] for mesh in meshes])  # (m, 3, 3)
        for _ in range(int(self.max_refine)):
            rn, d, _ = _region_planes(labels, normals, cent, areas)
            dist = np.abs(np.einsum("ijk,ik->ij", corners, rn[labels]) - d[labels][:, None]).max(axis=1)
            out = (dist > dtol) | (np.einsum("ij,ij->i", normals, rn[labels]) < cos_tol)
            out &= np.bincount(labels, minlength=labels.max() + 1)[labels] > 1
            if not out.any():
                break
            keep &= ~(out[i] | out[j])
            labels = _components(pairs, keep, m)
        report(progress, 0.6, "planes fitted")
        labels = self._merge_small(labels, pairs, normals, cent, areas, amin)
        report(progress, 1.0, "small regions merged")
        return [labels[f0[b] : f0[b + 1]] for b in range(len(meshes))]

    @staticmethod
    def _merge_small(labels, pairs, normals, cent, areas, amin):
        """Merge regions below ``amin`` ((m,) per face: its mesh's) into their most
        similar neighbour, round by round."""
        for _ in range(64):
            rn, _, tot = _region_planes(labels, normals, cent, areas)
            region_min = np.zeros(len(tot))
            region_min[labels] = amin
            small = tot < region_min
            a, b = labels[pairs[:, 0]], labels[pairs[:, 1]]
            cross = a != b
            a, b = a[cross], b[cross]
            src = np.concatenate([a, b])
            dst = np.concatenate([b, a])
            sel = small[src]
            if not sel.any():
                break
            src, dst = src[sel], dst[sel]
            sim = np.einsum("ij,ij->i", rn[src], rn[dst])
            # best neighbour per small region: highest normal similarity, ties by larger area
            order = np.lexsort((-tot[dst], -sim, src))
            src, dst = src[order], dst[order]
            first = np.concatenate([[True], src[1:] != src[:-1]])
            target = np.arange(len(tot))
            target[src[first]] = dst[first]
            # two small regions pointing at each other: the smaller one moves
            mutual = target[target] == np.arange(len(tot))
            mutual &= target != np.arange(len(tot))
            keep_self = mutual & (tot > tot[target]) | (mutual & (tot == tot[target]) & (np.arange(len(tot)) < target))
            target[keep_self] = np.flatnonzero(keep_self)
            # follow chains to their end
            for _ in range(32):
                nxt = target[target]
                if np.array_equal(nxt, target):
                    break
                target = nxt
            new = target[labels]
            if np.array_equal(new, labels):
                break
            labels = np.unique(new, return_inverse=True)[1]
        return labels


def cache_planar_regions(meshes) -> None:
    """``BuildingMesh.planar_regions`` of many small meshes in one pass (``batch`` does
    this for a chunk's buildings, after ``orient_meshes``): the labels of one run
    each, cached on each mesh, without the per-call overhead."""
    from ..mesh import _frozen
    from .base import contiguous_labels

    todo = [mesh for mesh in meshes if mesh.n_faces and "planar_regions" not in vars(mesh)]
    if todo:
        for mesh, labels in zip(todo, PlanarRegions()._fit_many(todo)):
            vars(mesh)["planar_regions"] = _frozen(contiguous_labels(labels))


@functools.lru_cache(maxsize=1)
def _default_params() -> dict:
    """``PlanarRegions().get_params()``, made once (``_is_default`` runs per building)."""
    return PlanarRegions().get_params()
