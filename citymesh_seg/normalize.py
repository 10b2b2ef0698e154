"""Normalization of a building by its area-weighted centroid and maximum radius.

From kmeanspp-building-models-3dgeoinfo2016 §3.2.1: the area-weighted centroid
``G = Σ s_i G_i / S`` of the triangle centroids ``G_i`` (areas ``s_i``, total ``S``),
translation by ``−G`` and scaling by ``C = 1 / max‖p − G‖`` over the vertices, so the
normalized building lies in the unit ball centred at the origin.

Orientation does not change under translation and uniform positive scaling, so
``normalize(mesh, with_orientation=True)`` hands the input's orientation repair
(``BuildingMesh.face_flip``) to the normalized mesh instead of computing it again:
``orient()`` runs once per building across the segmenters and ``classify``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .mesh import BuildingMesh


@dataclass(frozen=True)
class Normalization:
    """``p_norm = (p_local − centroid) · scale``; local coordinates of the input mesh.

    centroid : (3,) float64, local coordinates; scale : float, 1 / max radius.
    """

    centroid: np.ndarray
    scale: float

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) local → normalized."""
        return (np.asarray(points, np.float64) - self.centroid) * self.scale

    def invert(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) normalized → local."""
        return np.asarray(points, np.float64) / self.scale + self.centroid


def area_weighted_centroid(mesh: BuildingMesh) -> np.ndarray:
    """G = Σ s_i G_i / S, (3,) float64 local coordinates."""
    s = mesh.face_areas
    total = s.sum()
    if not total > 0:
        raise ValueError(f"building {mesh.id} has zero total face area; it cannot be normalized")
    return (mesh.face_centroids * s[:, None]).sum(axis=0) / total


def normalization(mesh: BuildingMesh) -> Normalization:
    """The transform :func:`normalize` applies: the area-weighted centroid and 1 / the
    maximum radius (ValueError naming the building for zero area or extent)."""
    g = area_weighted_centroid(mesh)
    r = np.linalg.norm(mesh.vertices - g, axis=1).max()
    if not r > 0:
        raise ValueError(f"building {mesh.id} has zero extent; it cannot be normalized")
    return Normalization(centroid=g, scale=1.0 / r)


def normalize(mesh: BuildingMesh, *, with_orientation: bool = False) -> tuple[BuildingMesh, Normalization]:
    """Normalized copy of ``mesh`` (same faces, polygons and truth) and the transform.

    The returned mesh records the transform and the input's origin in
    ``attributes["normalization"]``; its own origin is zero and its crs None:
    normalized coordinates are unitless. Polygon rings are normalized too. ``tf.invert(normalized.vertices)``
    restores the input's local vertices.

    ``with_orientation``: the normalized mesh carries the input's ``face_flip``
    ((m,) bool, computed on the input if not cached yet, then cached on both), so its
    ``face_flip`` and ``outward_normals`` (on the normalized vertices) need no second
    ``orient()``. Without it nothing is carried, and the normalized mesh would orient
    itself on demand: the same flips up to rounding in ties (a flat part through the
    centroid, a closed part of zero volume), where the input's are the ones ``classify`` uses.
    """
    tf = normalization(mesh)
    g = tf.centroid
    attrs = dict(mesh.attributes)
    attrs["normalization"] = {"centroid": g.tolist(), "scale": tf.scale, "origin": mesh.origin.tolist()}
    polygons = tuple(replace(p, rings=tuple(tf.apply(r) for r in p.rings)) for p in mesh.polygons)
    out = mesh.replace(
        vertices=tf.apply(mesh.vertices),
        origin=np.zeros(3),
        crs=None,
        source_crs=None,
        polygons=polygons,
        attributes=attrs,
    )
    if with_orientation:
        # BuildingMesh caches derived arrays as functools.cached_property values in the
        # instance __dict__ (the frozen dataclass does not block that): seed the cache
        vars(out)["face_flip"] = mesh.face_flip
    return out, tf
