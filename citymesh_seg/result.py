"""Segmentation: the result of segmenting and classifying one building."""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .figures import slope_azimuth, vote
from .mesh import BuildingMesh


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Labels, classes and per-segment figures of one building.

    mesh : BuildingMesh
    labels : (m,) int64, segment of each face (0..s-1)
    classes : (m,) str, RoofSurface / WallSurface / GroundSurface / ...
    confidence : (m,) float64 in [0, 1]
    normals : (m, 3) float64, outward unit normals used for classification
    method : str | None, params : dict
    """

    mesh: BuildingMesh
    labels: np.ndarray
    classes: np.ndarray
    confidence: np.ndarray
    normals: np.ndarray
    method: str | None = None
    params: dict = field(default_factory=dict)

    @classmethod
    def build(cls, mesh, labels, classes, confidence, normals, method=None, params=None):
        _, lab = np.unique(np.asarray(labels, np.int64), return_inverse=True)
        arrs = [lab.astype(np.int64), np.asarray(classes, dtype=str), np.asarray(confidence, np.float64),
                np.asarray(normals, np.float64)]
        for a in arrs:
            a.setflags(write=False)
        return cls(mesh, *arrs, method=method, params=dict(params or {}))

    @property
    def building_id(self) -> str:
        return self.mesh.id

    @property
    def n_segments(self) -> int:
        return int(self.labels.max()) + 1 if len(self.labels) else 0

    @cached_property
    def segments(self) -> dict:
        """Per segment (s,) arrays: ``segment, area`` (holes subtracted: triangles),
        ``mean_normal (s, 3)``, ``slope``, ``azimuth`` (degrees, grid north of
        ``mesh.crs``), ``z_min, z_max`` (real heights), ``class`` (area-weighted
        majority of its faces), ``confidence`` (area-weighted mean)."""
        s = self.n_segments
        a = self.mesh.face_areas
        lab = self.labels
        area = np.bincount(lab, a, s)
        wn = np.zeros((s, 3))
        np.add.at(wn, lab, self.normals * a[:, None])
        ln = np.linalg.norm(wn, axis=1, keepdims=True)
        mean_n = np.divide(wn, ln, out=np.zeros_like(wn), where=ln > 0)
        slope, az = slope_azimuth(mean_n)
        z = self.mesh.vertices[self.mesh.faces][:, :, 2] + self.mesh.origin[2]
        zmin = np.full(s, np.inf)
        zmax = np.full(s, -np.inf)
        np.minimum.at(zmin, lab, z.min(axis=1))
        np.maximum.at(zmax, lab, z.max(axis=1))
        seg_cls, _ = vote(lab, self.classes, a)
        _, first = np.unique(lab, return_index=True)  # a face of each segment
        conf = np.divide(np.bincount(lab, self.confidence * a, s), area, out=np.ones(s), where=area > 0)
        return {"segment": np.arange(s), "area": area, "mean_normal": mean_n, "slope": slope,
                "azimuth": az, "z_min": zmin, "z_max": zmax, "class": seg_cls[first],
                "confidence": conf}

    def class_areas(self) -> dict[str, float]:
        """Total face area per class."""
        out: dict[str, float] = {}
        for c in np.unique(self.classes):
            out[str(c)] = float(self.mesh.face_areas[self.classes == c].sum())
        return out

    def polygon_classes(self):
        """Area-weighted majority class of each source polygon, (p,) str and share (p,)."""
        c, share = vote(self.mesh.face_polygon, self.classes, self.mesh.face_areas)
        p = len(self.mesh.polygons)
        out = np.full(p, "", dtype=object)
        sh = np.zeros(p)
        out[self.mesh.face_polygon] = c
        sh[self.mesh.face_polygon] = share
        return out.astype(str), sh
