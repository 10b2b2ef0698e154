"""Labelled point clouds sampled from labelled meshes (tests and benchmarks).

``sample_mesh(mesh, density=10, noise=0.02, wall_keep=1.0)`` draws points
uniformly by area on the faces of a mesh (``density`` points per m2, Poisson
numbers per face), adds isotropic Gaussian noise of standard deviation
``noise`` metres, keeps each wall point with probability ``wall_keep``
(airborne-like clouds: 0.2; terrestrial-like: 1) and carries each point's class
and thematic surface id from the mesh's ``truth`` / ``truth_surface``.
"""

from __future__ import annotations

import numpy as np

from ..points import BuildingPoints

#: surfaces no sensor sees: virtual closures between building parts or of open sides
UNSEEN = ("ClosureSurface",)


def sample_mesh(
    mesh, density: float = 10.0, noise: float = 0.02, wall_keep: float = 1.0, rng=None, unseen=UNSEEN
) -> BuildingPoints:
    """A BuildingPoints of ``mesh`` (same id, origin, crs) with ``truth`` per point when
    the mesh has it; ``point_attributes["truth_normal"]`` (n, 3) the sampled face's
    normal. Faces whose truth is in ``unseen`` get no points."""
    rng = np.random.default_rng(rng)
    areas = mesh.face_areas
    if mesh.truth is not None and unseen:
        areas = np.where(np.isin(mesh.truth, unseen), 0.0, areas)
    count = rng.poisson(areas * float(density))
    face = np.repeat(np.arange(mesh.n_faces), count)
    r1, r2 = rng.random(len(face)), rng.random(len(face))
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)  # uniform barycentric
    tri = mesh.vertices[mesh.faces[face]]
    pts = np.einsum("ni,nij->nj", w, tri) + rng.normal(0.0, float(noise), (len(face), 3))
    truth = mesh.truth[face] if mesh.truth is not None else None
    surf = mesh.truth_surface[face] if mesh.truth_surface is not None else None
    keep = np.ones(len(face), bool)
    if truth is not None and wall_keep < 1.0:
        keep = (truth != "WallSurface") | (rng.random(len(face)) < wall_keep)
    return BuildingPoints(
        id=mesh.id,
        points=pts[keep],
        origin=mesh.origin,
        crs=mesh.crs,
        truth=None if truth is None else truth[keep],
        truth_surface=None if surf is None else surf[keep],
        point_attributes={"truth_normal": mesh.face_normals[face][keep]},
        attributes={"source_path": mesh.attributes.get("source_path", ""), "format": "sampled"},
    )
