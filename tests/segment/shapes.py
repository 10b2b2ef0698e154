"""Hand-made meshes with known answers for the segmenter tests (voxel unions, a flat grid)."""

from __future__ import annotations

import numpy as np

from citymesh_seg import BuildingMesh


def voxel_quads(occupied) -> np.ndarray:
    """Outward quads (q, 4, 3) of the boundary of a union of unit voxels (integer corners)."""
    occ = set(map(tuple, occupied))
    quads = []
    for i, j, k in sorted(occ):
        for a in range(3):
            b, c = (a + 1) % 3, (a + 2) % 3
            for s in (1, -1):
                nb = [i, j, k]
                nb[a] += s
                if tuple(nb) in occ:
                    continue
                base = np.array([i, j, k], float)
                if s > 0:
                    base[a] += 1
                eb, ec = np.eye(3)[b], np.eye(3)[c]
                q = [base, base + eb, base + eb + ec, base + ec]  # counter-clockwise seen from outside
                quads.append(q if s > 0 else q[::-1])
    return np.array(quads)


def mesh_from_quads(quads, id="shape") -> BuildingMesh:
    """Two triangles per quad, coincident corners merged."""
    pts = np.round(np.asarray(quads, float).reshape(-1, 3), 9)
    uniq, inv = np.unique(pts, axis=0, return_inverse=True)
    q = inv.reshape(-1, 4)
    return BuildingMesh(id, uniq, np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]))


def voxels(occupied, id="voxels") -> BuildingMesh:
    return mesh_from_quads(voxel_quads(occupied), id)


def block(nx, ny, nz, minus=()):
    return [(i, j, k) for i in range(nx) for j in range(ny) for k in range(nz) if (i, j, k) not in minus]


def grid(nx, ny, h=0.5):
    """Flat (nx+1)×(ny+1) grid, spacing h, each cell cut by its (i, j)-(i+1, j+1) diagonal."""
    ij = np.array([(i, j) for i in range(nx + 1) for j in range(ny + 1)])
    v = np.c_[ij * h, np.zeros(len(ij))]
    idx = lambda i, j: i * (ny + 1) + j  # noqa: E731
    f = []
    for i in range(nx):
        for j in range(ny):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            f += [[a, b, c], [a, c, d]]
    return v, np.array(f), ij
