"""BuildingMesh: the one data type passed between the stages.

Real coordinates are ``vertices + origin``; all geometry is computed in the local
coordinates so that 6-7 digit projected coordinates keep their float64 precision.
A mesh is immutable: its arrays are read-only and derived quantities are cached.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np
import pyproj

from . import features, georef
from .classes import NAMES
from .errors import CRSError
from .polygons import SourcePolygon, split_rings, triangulate_many

#: Classes a thematic surface of CityGML / CityJSON can give a face (names, table order of ``classes.py``).
SURFACE_CLASSES = NAMES


#: the array fields of BuildingMesh (read-only after construction and after unpickling)
_ARRAY_FIELDS = ("vertices", "faces", "origin", "face_polygon", "truth", "truth_surface")


def _frozen(a, dtype=None):
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class BuildingMesh:
    """One building (or building part) as a triangle mesh.

    Attributes
    ----------
    id : str                         gml:id, CityJSON key, node name or ``<stem>/<i>``
    vertices : (n, 3) float64        local coordinates (metres when ``crs`` is metric)
    faces : (m, 3) int64             triangles, indices into ``vertices``
    origin : (3,) float64            real coordinates are ``vertices + origin``
    crs : pyproj.CRS | None          CRS of the real coordinates (always metric or None)
    face_polygon : (m,) int64        index into ``polygons`` of each triangle's source polygon
    polygons : tuple[SourcePolygon]  the source polygons, rings in local coordinates
    truth : (m,) str | None          class the file gave each face ('' where none)
    truth_surface : (m,) str | None  id of that thematic surface ('' where none)
    source_crs : pyproj.CRS | None   CRS of the file's coordinates (differs from ``crs``
                                     when a geographic input was converted to metres)
    skipped : tuple[(str, str)]      (polygon id, reason) of degenerate polygons left out
    attributes : mapping             anything else the reader knows (lod, format, ...)
    """

    id: str
    vertices: np.ndarray
    faces: np.ndarray
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    crs: Any = None
    face_polygon: np.ndarray | None = None
    polygons: tuple = ()
    truth: np.ndarray | None = None
    truth_surface: np.ndarray | None = None
    source_crs: Any = None
    skipped: tuple = ()
    attributes: Mapping = field(default_factory=dict)

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(self.faces, dtype=np.int64).reshape(-1, 3)
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"faces of building {self.id} index vertices outside 0..{len(v) - 1}")
        if not np.isfinite(v).all():
            raise ValueError(f"building {self.id} has non-finite vertex coordinates")
        set_ = object.__setattr__
        set_(self, "vertices", _frozen(v))
        set_(self, "faces", _frozen(f))
        set_(self, "origin", _frozen(np.asarray(self.origin, dtype=np.float64).reshape(3)))
        fp = np.arange(len(f)) if self.face_polygon is None else self.face_polygon
        set_(self, "face_polygon", _frozen(fp, np.int64))
        if len(self.face_polygon) != len(f):
            raise ValueError(
                f"face_polygon of building {self.id} has {len(self.face_polygon)} entries for {len(f)} faces"
            )
        for name in ("truth", "truth_surface"):
            val = getattr(self, name)
            if val is not None:
                val = _frozen(val, str)
                if len(val) != len(f):
                    raise ValueError(f"{name} of building {self.id} has {len(val)} entries for {len(f)} faces")
                set_(self, name, val)
        set_(self, "polygons", tuple(self.polygons))
        set_(self, "skipped", tuple(self.skipped))
        set_(self, "attributes", MappingProxyType(dict(self.attributes)))
        for name in ("crs", "source_crs"):  # "EPSG:25832" -> pyproj.CRS
            val = getattr(self, name)
            if val is not None and not isinstance(val, pyproj.CRS):
                try:
                    set_(self, name, georef.as_crs(val, name=name))
                except CRSError as exc:
                    raise ValueError(f"{name}={val!r} of building {self.id} is not a CRS ({exc.what})") from None
        if self.source_crs is None and self.crs is not None:
            set_(self, "source_crs", self.crs)

    # -- pickling (process pools, Dask): the fields, not the derived arrays -----------
    def __getstate__(self) -> dict:
        """The fields only (cached derived arrays are recomputed where needed, which
        keeps what crosses a process boundary small); the attributes as a dict."""
        state = {f.name: getattr(self, f.name) for f in fields(self)}
        state["attributes"] = dict(self.attributes)
        return state

    def __setstate__(self, state: dict) -> None:
        """Restore the fields as ``__post_init__`` left them: arrays read-only (an
        unpickled array is writeable), the attributes a read-only mapping."""
        state = dict(state)
        for name in _ARRAY_FIELDS:
            if state.get(name) is not None:
                state[name].setflags(write=False)
        for poly in state["polygons"]:
            for ring in poly.rings:
                if isinstance(ring, np.ndarray):
                    ring.setflags(write=False)
        state["attributes"] = MappingProxyType(state["attributes"])
        for name, value in state.items():
            object.__setattr__(self, name, value)

    # ------------------------------------------------------------------ build
    @classmethod
    def from_polygons(
        cls,
        id: str,
        polygons: Sequence[SourcePolygon],
        *,
        origin=None,
        crs=None,
        source_crs=None,
        attributes=None,
        skipped=(),
        tol=None,
    ):
        """Triangulate source polygons (rings in *real* coordinates) into a mesh.

        ``origin`` defaults to the minimum corner of the points, rounded to whole
        units; rings are stored relative to it. ``tol`` is the distance below which
        points merge into one vertex (default 1e-9 of the extent, at least 1e-9).
        Degenerate polygons are added to ``skipped`` with their reason.
        """
        (mesh,) = cls.from_polygons_many(
            [
                dict(
                    id=id,
                    polygons=polygons,
                    origin=origin,
                    crs=crs,
                    source_crs=source_crs,
                    attributes=attributes,
                    skipped=skipped,
                    tol=tol,
                )
            ]
        )
        return mesh

    @classmethod
    def from_polygons_many(cls, specs: Sequence[dict]) -> list[BuildingMesh]:
        """:meth:`from_polygons` of several meshes at once: ``specs`` are its keyword
        arguments, one dict per mesh; the meshes are those it makes of each, with
        the triangulation of all of them done in one pass (``polygons.triangulate_many``).
        """
        specs = [dict(s) for s in specs]
        polys_of = [list(s.get("polygons") or ()) for s in specs]
        rings = [np.asarray(r, np.float64) for ps in polys_of for p in ps for r in p.rings]
        ring_mesh = np.repeat(np.arange(len(specs)), [sum(len(p.rings) for p in ps) for ps in polys_of])
        sizes = np.array([len(r) for r in rings], dtype=np.int64)
        wrong = [i for i, r in enumerate(rings) if r.size and (r.ndim != 2 or r.shape[1] != 3)]
        if wrong:
            bad = specs[ring_mesh[wrong[0]]]["id"]
            raise ValueError(f"building {bad}: polygon rings must be (k, 3) arrays of x, y, z")
        pts = np.concatenate([r.reshape(-1, 3) for r in rings]) if rings else np.zeros((0, 3))
        pt_mesh = np.repeat(ring_mesh, sizes)
        cut = np.searchsorted(pt_mesh, np.arange(len(specs) + 1))
        has = cut[1:] > cut[:-1]
        lo = np.zeros((len(specs), 3))
        hi = np.zeros((len(specs), 3))
        if has.any():
            lo[has] = np.minimum.reduceat(pts, cut[:-1][has], axis=0)
            hi[has] = np.maximum.reduceat(pts, cut[:-1][has], axis=0)
        origins, tols = [], []
        for i, s in enumerate(specs):
            o = s.get("origin")
            o = (np.floor(lo[i]) if has[i] else np.zeros(3)) if o is None else o
            origins.append(np.asarray(o, dtype=np.float64).reshape(3))
            extent = float((hi[i] - lo[i]).max()) if has[i] else 1.0
            tols.append(max(extent * 1e-9, 1e-9) if s.get("tol") is None else s["tol"])
        # local rings: one subtraction for all, each ring a read-only view of it
        local_pts = pts - np.asarray(origins).reshape(-1, 3)[pt_mesh] if len(pts) else pts
        local_pts.setflags(write=False)
        views = split_rings(local_pts, sizes)
        local, group, k = [], [], 0
        for i, ps in enumerate(polys_of):
            for p in ps:
                n = len(p.rings)
                local.append(SourcePolygon(p.id, tuple(views[k : k + n]), p.truth, p.truth_surface, p.attributes))
                k += n
            group += [i] * len(ps)
        tris = triangulate_many(local, np.array(group, dtype=np.int64), tols)
        out, first = [], 0
        for s, ps, origin, (vertices, faces, face_polygon, kept, bad) in zip(specs, polys_of, origins, tris):
            mine = local[first : first + len(ps)]
            first += len(ps)
            kept_polys = tuple(mine[i] for i in kept)
            mid = s["id"]
            skipped = tuple(s.get("skipped") or ()) + tuple((mine[i].id or f"{mid}/polygon{i}", why) for i, why in bad)
            truth = truth_surface = None
            if any(p.truth for p in kept_polys):
                pt = np.array([p.truth or "" for p in kept_polys], dtype=object)
                pss = np.array([p.truth_surface or "" for p in kept_polys], dtype=object)
                truth, truth_surface = pt[face_polygon].astype(str), pss[face_polygon].astype(str)
            out.append(
                cls(
                    id=mid,
                    vertices=vertices,
                    faces=faces,
                    origin=origin,
                    crs=s.get("crs"),
                    face_polygon=face_polygon,
                    polygons=kept_polys,
                    truth=truth,
                    truth_surface=truth_surface,
                    source_crs=s.get("source_crs"),
                    skipped=skipped,
                    attributes=s.get("attributes") or {},
                )
            )
        return out

    def replace(self, **changes) -> BuildingMesh:
        """A new mesh with some fields changed (caches are not carried over)."""
        return replace(self, **changes)

    def without_truth(self) -> BuildingMesh:
        """The same mesh with ``truth`` and ``truth_surface`` removed."""
        return self.replace(
            truth=None,
            truth_surface=None,
            polygons=tuple(replace(p, truth=None, truth_surface=None) for p in self.polygons),
        )

    # ---------------------------------------------------------------- derived
    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def real_vertices(self) -> np.ndarray:
        """(n, 3) float64 real coordinates in ``crs``."""
        return self.vertices + self.origin

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(m, 3) float64, unit length (zero for degenerate faces)."""
        return _frozen(features.face_normals(self.vertices, self.faces))

    @cached_property
    def face_areas(self) -> np.ndarray:
        """(m,) float64, squared units of the vertices."""
        return _frozen(features.face_areas(self.vertices, self.faces))

    @cached_property
    def face_flip(self) -> np.ndarray:
        """(m,) bool: faces whose winding the orientation repair reverses (``orient.orient``:
        consistent across edges, then outward), computed once per mesh."""
        from .orient import orient

        return _frozen(orient(self.vertices, self.faces, self.face_areas))

    @cached_property
    def outward_normals(self) -> np.ndarray:
        """(m, 3) float64 unit face normals after the orientation repair (zero for degenerate faces)."""
        from .orient import oriented_normals

        return _frozen(oriented_normals(self.vertices, self.faces, self.face_flip))

    @cached_property
    def planar_regions(self) -> np.ndarray:
        """(m,) int64 planar region of each face (the ``planar`` method with its defaults),
        computed once per mesh: the building presets, roof types and facets share it."""
        from .segment.planar import PlanarRegions

        return _frozen(PlanarRegions().fit(self).labels_)

    @cached_property
    def face_centroids(self) -> np.ndarray:
        """(m, 3) float64, local coordinates."""
        return _frozen(features.face_centroids(self.vertices, self.faces))

    @cached_property
    def _adjacency(self):
        pairs, edges = features.face_adjacency(self.faces)
        return _frozen(pairs), _frozen(edges)

    @property
    def face_adjacency(self) -> np.ndarray:
        """(p, 2) int64 pairs of faces sharing an edge (non-manifold edges included)."""
        return self._adjacency[0]

    @property
    def face_adjacency_edges(self) -> np.ndarray:
        """(p, 2) int64 vertex indices of the edge each adjacent pair shares."""
        return self._adjacency[1]

    @cached_property
    def face_adjacency_matrix(self):
        """Sparse (m, m) CSR matrix, 1 where faces share an edge."""
        return features.adjacency_matrix(self.face_adjacency, self.n_faces)

    @cached_property
    def dihedral_angles(self) -> np.ndarray:
        """(p,) float64 radians: angle between the normals of each adjacent pair."""
        return _frozen(features.dihedral_angles(self.face_normals, self.face_adjacency))

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64 min and max corner in real coordinates."""
        v = self.real_vertices
        return np.stack([v.min(axis=0), v.max(axis=0)]) if len(v) else np.full((2, 3), np.nan)

    def truth_polygon_counts(self) -> dict[str, int]:
        """Number of source polygons per truth class."""
        out: dict[str, int] = {}
        for p in self.polygons:
            if p.truth:
                out[p.truth] = out.get(p.truth, 0) + 1
        return out

    def __repr__(self):
        crs = self.crs.to_string() if self.crs is not None else None
        return (
            f"BuildingMesh(id={self.id!r}, vertices={self.n_vertices}, faces={self.n_faces}, "
            f"polygons={len(self.polygons)}, crs={crs})"
        )
