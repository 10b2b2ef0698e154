"""BuildingPoints: one building's point cloud, beside BuildingMesh and with its conventions.

Real coordinates are ``points + origin`` (local coordinates keep the precision
of 6-7 digit projected coordinates); the object is immutable (arrays read-only)
and what is derived from the points is cached: the k nearest neighbours, the
normals (Open3D's ``estimate_normals`` over those neighbours, then oriented by
:func:`orient_normals`) and the local planarity.

Neighbourhood (documented, :data:`K_NEIGHBOURS`): the 16 nearest points. At the
densities of airborne LiDAR (4-25 points/m2) that is a disc of 0.5-1.1 m radius
on a roof, small enough to keep a 1 m wide dormer face apart from its roof and
large enough to average 2-5 cm of noise.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np
import pyproj

from . import georef
from .errors import CRSError
from .mesh import _frozen

#: neighbours of each point for normals, planarity and the region growing graph
K_NEIGHBOURS = 16
#: a normal within this many degrees of horizontal counts as a wall's when orienting
WALL_NORMAL_DEG = 30.0

_ARRAY_FIELDS = ("points", "origin", "index", "truth", "truth_surface")


@dataclass(frozen=True, eq=False)
class BuildingPoints:
    """One building (or one cloud not split into buildings) as points.

    Attributes
    ----------
    id : str                          footprint id, cluster number or ``<stem>``
    points : (n, 3) float64           local coordinates (metres when ``crs`` is metric)
    origin : (3,) float64             real coordinates are ``points + origin``
    crs : pyproj.CRS | None           CRS of the real coordinates
    index : (n,) int64                position of each point in its source file (for
                                      writing results back in input order)
    point_attributes : mapping        name -> (n,) array per point: ``intensity``,
                                      ``return_number``, ``classification`` (ASPRS),
                                      ``point_source_id``, ``red`` / ``green`` / ``blue``,
                                      ``file_normals`` (n, 3) where the file had some
    footprint : shapely Polygon | MultiPolygon | None, in local x, y (the split's)
    truth : (n,) str | None           class of each point where known ('' where none)
    truth_surface : (n,) str | None   id of the surface each point was sampled from
    source_crs : pyproj.CRS | None    CRS of the file's coordinates
    attributes : mapping              the building's own (source_path, format, the
                                      footprint's columns, ...)
    """

    id: str
    points: np.ndarray
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    crs: Any = None
    index: np.ndarray | None = None
    point_attributes: Mapping = field(default_factory=dict)
    footprint: Any = None
    truth: np.ndarray | None = None
    truth_surface: np.ndarray | None = None
    source_crs: Any = None
    attributes: Mapping = field(default_factory=dict)

    def __post_init__(self):
        p = np.asarray(self.points, dtype=np.float64).reshape(-1, 3)
        if not np.isfinite(p).all():
            bad = int((~np.isfinite(p).all(axis=1)).sum())
            raise ValueError(f"point cloud {self.id}: {bad} points with non-finite coordinates")
        n = len(p)
        set_ = object.__setattr__
        set_(self, "points", _frozen(p))
        set_(self, "origin", _frozen(np.asarray(self.origin, dtype=np.float64).reshape(3)))
        set_(self, "index", _frozen(np.arange(n) if self.index is None else self.index, np.int64))
        if len(self.index) != n:
            raise ValueError(f"index of point cloud {self.id} has {len(self.index)} entries for {n} points")
        attrs = {}
        for name, val in dict(self.point_attributes).items():
            val = _frozen(val)
            if len(val) != n:
                raise ValueError(f"point attribute {name} of {self.id} has {len(val)} entries for {n} points")
            attrs[name] = val
        set_(self, "point_attributes", MappingProxyType(attrs))
        for name in ("truth", "truth_surface"):
            val = getattr(self, name)
            if val is not None:
                val = _frozen(val, str)
                if len(val) != n:
                    raise ValueError(f"{name} of point cloud {self.id} has {len(val)} entries for {n} points")
                set_(self, name, val)
        set_(self, "attributes", MappingProxyType(dict(self.attributes)))
        for name in ("crs", "source_crs"):
            val = getattr(self, name)
            if val is not None and not isinstance(val, pyproj.CRS):
                try:
                    set_(self, name, georef.as_crs(val, name=name))
                except CRSError as exc:
                    raise ValueError(f"{name}={val!r} of point cloud {self.id} is not a CRS ({exc.what})") from None
        if self.source_crs is None and self.crs is not None:
            set_(self, "source_crs", self.crs)

    # -- pickling: the fields only (caches are recomputed), read-only again --------
    def __getstate__(self) -> dict:
        state = {f.name: getattr(self, f.name) for f in fields(self)}
        state["attributes"] = dict(self.attributes)
        state["point_attributes"] = dict(self.point_attributes)
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        for name in _ARRAY_FIELDS:
            if state.get(name) is not None:
                state[name].setflags(write=False)
        for val in state["point_attributes"].values():
            val.setflags(write=False)
        state["attributes"] = MappingProxyType(state["attributes"])
        state["point_attributes"] = MappingProxyType(state["point_attributes"])
        for name, value in state.items():
            object.__setattr__(self, name, value)

    #: the cached derived arrays (``drop_caches``)
    CACHES = ("neighbours", "normals", "planarity")

    def drop_caches(self) -> BuildingPoints:
        """Forget the cached neighbours, normals and planarity (about 160 bytes a point),
        which a result kept for writing no longer needs; they are recomputed if asked
        for. Returns self."""
        for name in self.CACHES:
            self.__dict__.pop(name, None)
        return self

    def replace(self, **changes) -> BuildingPoints:
        """A new cloud with some fields changed (caches are not carried over)."""
        return replace(self, **changes)

    def subset(self, keep, id=None, **changes) -> BuildingPoints:
        """The points ``keep`` (a boolean mask or indices) with their attributes, index and truth."""
        keep = np.asarray(keep)

        def take(a):
            return None if a is None else a[keep]

        return replace(
            self,
            id=self.id if id is None else id,
            points=self.points[keep],
            index=self.index[keep],
            point_attributes={k: v[keep] for k, v in self.point_attributes.items()},
            truth=take(self.truth),
            truth_surface=take(self.truth_surface),
            **changes,
        )

    def without_truth(self) -> BuildingPoints:
        return self.replace(truth=None, truth_surface=None)

    # ---------------------------------------------------------------- derived
    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def real_points(self) -> np.ndarray:
        """(n, 3) float64 real coordinates in ``crs``."""
        return self.points + self.origin

    @cached_property
    def neighbours(self) -> np.ndarray:
        """(n, k) int64: the ``K_NEIGHBOURS`` nearest other points of each point (fewer
        columns when the cloud is smaller), nearest first."""
        from scipy.spatial import cKDTree

        k = min(K_NEIGHBOURS, self.n_points - 1)
        if k < 1:
            return _frozen(np.zeros((self.n_points, 0), np.int64))
        _, idx = cKDTree(self.points).query(self.points, k=k + 1)
        return _frozen(np.asarray(idx, np.int64)[:, 1:])

    @cached_property
    def normals(self) -> np.ndarray:
        """(n, 3) float64 unit normals: Open3D ``estimate_normals`` over the
        ``K_NEIGHBOURS`` nearest points, oriented by :func:`orient_normals`."""
        return _frozen(orient_normals(estimate_normals(self.points), self.points, self.footprint))

    @cached_property
    def planarity(self) -> np.ndarray:
        """(n,) float64 in [0, 1]: ``(l2 - l3) / (l2 + l3)`` of the eigenvalues
        l1 >= l2 >= l3 of the covariance of each point's neighbourhood: near 1 on a
        plane (however elongated the neighbourhood: l1 is not used), near 0 on a
        line, in a ball, across a fold."""
        return _frozen(local_planarity(self.points, self.neighbours))


def estimate_normals(points: np.ndarray, k: int = K_NEIGHBOURS) -> np.ndarray:
    """(n, 3) unit normals of ``points`` (n, 3) by Open3D's ``estimate_normals`` with
    ``KDTreeSearchParamKNN(k)``, unoriented (Open3D's sign). Fewer than 3 points:
    +z for each."""
    if len(points) < 3:
        return np.tile([0.0, 0.0, 1.0], (len(points), 1))
    from .errors import require

    o3d = require("open3d", "pointcloud", "point cloud normals")
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(points, np.float64)))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(int(min(k, len(points)))))
    n = np.asarray(pc.normals, np.float64)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(norm > 0, n / np.where(norm > 0, norm, 1.0), [0.0, 0.0, 1.0])


def orient_normals(normals: np.ndarray, points: np.ndarray, footprint=None) -> np.ndarray:
    """Normals (n, 3) turned consistently: up (nz >= 0) where the normal is more than
    ``WALL_NORMAL_DEG`` from horizontal (roofs, ground); outward where it is within
    it (walls): pointing away from the footprint's centroid (the points' x, y
    centroid without a footprint), in the horizontal plane."""
    n = np.array(normals, np.float64, copy=True)
    if not len(n):
        return n
    steep = np.abs(n[:, 2]) >= np.sin(np.radians(WALL_NORMAL_DEG))
    if footprint is not None and not footprint.is_empty:
        c = np.array(footprint.centroid.coords[0][:2])
    else:
        c = points[:, :2].mean(axis=0)
    out = np.einsum("ij,ij->i", n[:, :2], points[:, :2] - c)
    flip = np.where(steep, n[:, 2] < 0, out < 0)
    n[flip] *= -1.0
    return n


def local_planarity(points: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """(n,) ``(l2 - l3) / (l2 + l3)`` of each point's neighbourhood covariance (itself
    and ``neighbours`` (n, k)); 0 where the neighbourhood has fewer than 3 points or
    is a line (l2 = l3 = 0)."""
    n = len(points)
    if neighbours.shape[1] < 2:
        return np.zeros(n)
    nb = np.concatenate([np.arange(n)[:, None], neighbours], axis=1)
    q = points[nb]  # (n, k+1, 3)
    q = q - q.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", q, q) / nb.shape[1]
    w = np.linalg.eigvalsh(cov)  # ascending
    w = np.maximum(w, 0.0)
    total = w[:, 1] + w[:, 0]
    scale = np.maximum(w[:, 2], 1e-300)
    ok = total > 1e-12 * scale  # l2 = l3 = 0 (a line, to rounding): no plane
    return np.where(ok, (w[:, 1] - w[:, 0]) / np.where(ok, total, 1.0), 0.0)
