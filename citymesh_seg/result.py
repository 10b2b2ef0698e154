"""Segmentation: the result of segmenting and classifying one building."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import cached_property

import numpy as np

from .features import joined_meshes
from .figures import contiguous_labels, group_faces, group_figures, vote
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
        lab = contiguous_labels(np.asarray(labels, np.int64).reshape(-1))  # 0..n-1, in the labels' order
        arrs = [
            lab.astype(np.int64),
            np.asarray(classes, dtype=str),
            np.asarray(confidence, np.float64),
            np.asarray(normals, np.float64),
        ]
        for a in arrs:
            a.setflags(write=False)
        return cls(mesh, *arrs, method=method, params=dict(params or {}))

    # -- pickling (process pools, Dask): the fields and what writers derived ahead
    # (``derive``); the cached tables are recomputed --
    def __getstate__(self) -> dict:
        state = {f.name: getattr(self, f.name) for f in fields(self)}
        if self.__dict__.get("_derived"):
            state["_derived"] = self.__dict__["_derived"]
        return state

    def __setstate__(self, state: dict) -> None:
        """Restore the fields with the arrays read-only, as ``build`` makes them."""
        for name in ("labels", "classes", "confidence", "normals"):
            state[name].setflags(write=False)
        for name, value in state.items():
            object.__setattr__(self, name, value)

    def derive(self, key, value) -> None:
        """Keep ``value``, something a writer derives from this result (``key``: the
        writer's, e.g. the GIS layer's features of this building at one level), with
        the result: it is pickled along, so a pool's worker derives it where the result
        is made and the parent only writes it."""
        self.__dict__.setdefault("_derived", {})[key] = value

    def derived(self, key):
        """The value ``derive`` kept under ``key``, or None."""
        return self.__dict__.get("_derived", {}).get(key)

    @property
    def building_id(self) -> str:
        return self.mesh.id

    @property
    def n_segments(self) -> int:
        return int(self.labels.max()) + 1 if len(self.labels) else 0

    def figures_of(self, groups: np.ndarray, n: int) -> dict:
        """Figures of ``n`` groups of faces that each lie in one segment and one class.

        groups : (m,) int64, group of each face (0..n-1, every group non-empty)

        Returns ``figures.group_figures`` (area, mean normal, slope, azimuth in grid
        north of ``mesh.crs``, confidence, centre in local coordinates, ``z_min`` /
        ``z_max`` real heights, ...) and ``segment``, ``class`` of each group.
        """
        mesh = self.mesh
        z = mesh.vertices[mesh.faces][:, :, 2] + mesh.origin[2]
        out = group_figures(
            groups, n, mesh.face_areas, self.normals, self.confidence, mesh.face_centroids, z.min(axis=1), z.max(axis=1)
        )
        face = np.zeros(n, np.int64)  # the first face of each group
        face[groups[::-1]] = np.arange(len(groups))[::-1]
        out["segment"] = self.labels[face]
        out["class"] = self.classes[face]
        return out

    @cached_property
    def parts(self) -> dict:
        """Per (segment, class) part (k,) arrays, in order of segment, then class name.

        ``figures_of`` of the parts: ``segment``, ``class``, ``area``, ``mean_normal (k, 3)``,
        ``slope``, ``azimuth``, ``confidence``, ``center (k, 3)``, ``z_min``, ``z_max``,
        ``normal_sum``, ``confidence_sum``, ``n_faces``; and the faces of each part:
        ``part (m,)`` the part of each face, ``faces (m,)`` the faces sorted by part
        (by face index within one) and ``starts (k,)`` where each part begins in
        ``faces``. A classification ``per="segment"`` has one part per segment.
        Read-only arrays, computed once (the GIS layers read them).
        """
        _, ci = np.unique(self.classes, return_inverse=True)
        part, order, starts = group_faces(self.labels, ci.astype(np.int64).reshape(-1))
        out = self.figures_of(part, len(starts))
        out.update(part=part, faces=order, starts=starts)
        for a in out.values():
            a.setflags(write=False)
        return out

    @cached_property
    def segments(self) -> dict:
        """Per segment (s,) arrays: ``segment, area`` (holes subtracted: triangles),
        ``mean_normal (s, 3)``, ``slope``, ``azimuth`` (degrees, grid north of
        ``mesh.crs``), ``z_min, z_max`` (real heights), ``class`` (area-weighted
        majority of its faces), ``confidence`` (area-weighted mean)."""
        s = self.n_segments
        f = self.figures_of(self.labels, s)
        # the class: the vote over the segment's parts (of the areas of its classes)
        p = self.parts
        names, pci = np.unique(p["class"], return_inverse=True)
        tally = np.zeros((s, len(names)))
        tally[p["segment"], pci.reshape(-1)] = p["area"]
        seg_cls = names[tally.argmax(axis=1)] if s else names[:0]
        # a segment of zero area has confidence 1 (the layers' features: the mean of their faces)
        conf = np.divide(f["confidence_sum"], f["area"], out=np.ones(s), where=f["area"] > 0)
        return {
            "segment": np.arange(s),
            "area": f["area"],
            "mean_normal": f["mean_normal"],
            "slope": f["slope"],
            "azimuth": f["azimuth"],
            "z_min": f["z_min"],
            "z_max": f["z_max"],
            "class": seg_cls,
            "confidence": conf,
        }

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


def cache_parts(results) -> None:
    """``Segmentation.parts`` of many results computed in one pass and cached on each
    (the GIS layer's features of a batch of buildings; a call per building is mostly
    per-call overhead on buildings of a few dozen faces). Each result's table is the
    one ``parts`` computes alone: the same groups in the same order, sums over the
    same faces in the same order. Results that have it already, or no faces, are
    left as they are."""
    segs = [r for r in results if isinstance(r, Segmentation) and "parts" not in vars(r) and len(r.labels)]
    if len(segs) < 2:
        return
    nf = np.array([len(r.labels) for r in segs], np.int64)
    f0 = np.concatenate([[0], np.cumsum(nf)])
    _, ci = np.unique(np.concatenate([np.asarray(r.classes, dtype=str) for r in segs]), return_inverse=True)
    which = np.repeat(np.arange(len(segs)), nf)
    labels = np.concatenate([r.labels for r in segs])
    part, order, starts = group_faces(which, labels, ci.astype(np.int64).reshape(-1))
    meshes = [r.mesh for r in segs]
    v, f, v0, _ = joined_meshes(meshes)
    z = v[:, 2] + np.repeat([m.origin[2] for m in meshes], np.diff(np.append(v0, len(v))))
    zf = z[f]
    out = group_figures(
        part,
        len(starts),
        np.concatenate([m.face_areas for m in meshes]),
        np.concatenate([r.normals for r in segs]),
        np.concatenate([r.confidence for r in segs]),
        np.concatenate([m.face_centroids for m in meshes]),
        zf.min(axis=1),
        zf.max(axis=1),
    )
    p0 = np.searchsorted(starts, f0)  # each result's first part (its faces come first in order)
    first = order[starts]  # the first face of each part (global)
    for i, r in enumerate(segs):
        a, b, fa = int(p0[i]), int(p0[i + 1]), int(f0[i])
        tab = {k: v[a:b] for k, v in out.items()}
        face = first[a:b] - fa
        tab["segment"] = r.labels[face]
        tab["class"] = r.classes[face]
        tab.update(part=part[fa : f0[i + 1]] - a, faces=order[fa : f0[i + 1]] - fa, starts=starts[a:b] - fa)
        for v in tab.values():
            v.setflags(write=False)
        r.__dict__["parts"] = tab
