"""The mesh methods (spectral, sharp-vertex) on points, through a reconstructed surface.

Their affinities need a surface (dihedral angles, curvature, geodesic distances
over faces), which a k-NN graph does not give. So the points are meshed with
Open3D's **ball pivoting** (``create_from_point_cloud_ball_pivoting``, on the
oriented normals, balls of ``RADII`` median spacings): unlike Poisson it keeps
the points themselves as the vertices (no new geometry, no smoothing over
edges, holes where there are no points), so each point gets the label of the
faces around it directly: the majority over its incident faces, or, for a
point no ball reached, the label of its nearest meshed point.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..errors import require
from ..mesh import BuildingMesh

#: ball radii, in median nearest-neighbour spacings
RADII = (2.0, 4.0, 8.0)


def reconstruct(cloud) -> BuildingMesh:
    """A BuildingMesh whose vertices are ``cloud.points`` (same order) and whose faces
    Open3D's ball pivoting found; no faces when the cloud has fewer than 3 points."""
    o3d = require("open3d", "pointcloud", "meshing point clouds")
    pts = np.array(cloud.points)
    faces = np.zeros((0, 3), np.int64)
    if len(pts) >= 3:
        d, _ = cKDTree(pts).query(pts, k=2)
        spacing = float(np.median(d[:, 1])) or 1.0
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        pc.normals = o3d.utility.Vector3dVector(np.array(cloud.normals))
        radii = o3d.utility.DoubleVector([r * spacing for r in RADII])
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(pc, radii)
        faces = np.asarray(mesh.triangles, np.int64).reshape(-1, 3)
    return BuildingMesh(cloud.id, pts, faces, crs=None, attributes={"reconstructed": "ball pivoting"})


def point_labels(mesh: BuildingMesh, face_labels: np.ndarray) -> np.ndarray:
    """(n,) label of each vertex (point): the most common label of its faces; a point
    in no face takes its nearest meshed point's."""
    n, f = mesh.n_vertices, mesh.faces
    s = int(face_labels.max()) + 1 if len(face_labels) else 1
    votes = np.zeros((n, s), np.int64)
    np.add.at(votes, (f.reshape(-1), np.repeat(face_labels, 3)), 1)
    meshed = votes.sum(axis=1) > 0
    out = votes.argmax(axis=1)
    if not meshed.all() and meshed.any():
        _, near = cKDTree(mesh.vertices[meshed]).query(mesh.vertices[~meshed])
        out[~meshed] = out[meshed][near]
    return out.astype(np.int64)
