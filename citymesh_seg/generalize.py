"""Generalized models of a building (issue 16): facets, simplified facets, LoD0.

    from citymesh_seg.generalize import facets, simplify, lod0
    model = facets(seg)                              # a polygon per planar facet of one class
    simple = simplify(seg, angle=10, min_area=1.0)   # near-coplanar facets merged, slivers dropped
    outline = lod0(mesh)                             # footprint + roof edge, LoD 0

Every function returns a BuildingMesh whose polygons carry their class
(``truth``) and thematic surface (``truth_surface``): the model writers write it
as it is, the GIS writers one feature per polygon (:func:`as_result`). The LoD1
block is ``lod1.lod1``.

``simplify`` works on the facets of ``facets`` (planar regions of one class, each
connected part on its own) and merges, one pair at a time:

1. two adjacent facets of one class whose normals are within ``angle`` degrees
   (the closest pair first), when every vertex of both lies within
   ``max_distance`` m of the plane of their union (area-weighted normal through
   the area-weighted centroid);
2. then a facet smaller than ``min_area`` m² into the neighbour with which it
   shares the longest edge and whose plane (of the union) passes within
   ``max_distance`` of all its vertices: it takes that neighbour's class. A small
   facet that no neighbour can take (a chimney's side, well off the roof's
   plane) stays.

Then every vertex moves onto the planes of the facets it belongs to (one plane:
its projection; two: the nearest point of their line; three or more: their
least-squares intersection, regularized towards where it was), so that each
merged facet is flat and the shell stays closed: the vertices are shared, only
their positions change, and no vertex moves more than about ``max_distance``
(a facet that would need more keeps its triangles; ``facets`` falls back per
facet). The result is then made into facets like ``facets`` (a Solid when the
shell is closed); when merged planes leave more polygons than ``facets`` gives (a vertex
that cannot meet all its planes makes a facet that is not flat, written as triangles),
``facets`` is returned.
"""

from __future__ import annotations

import numpy as np

from .generalize_params import ANGLE, MAX_DISTANCE, MIN_AREA, PLANARITY, SNAP, TARGETS  # noqa: F401 (public names)
from .mesh import BuildingMesh
from .polygons import SourcePolygon


def facets(seg, planarity=PLANARITY) -> BuildingMesh:
    """``seg``'s building as planar facets: the planar regions of one class (each
    connected part apart) with every vertex moved onto the planes of its facets
    (:func:`snap_to_planes`; a region whose points lie farther than ``planarity`` m from
    its plane keeps them, and ``facets.facet_mesh`` writes it by its source polygons or
    triangles), vertices within 1 mm welded, then made into polygons by
    ``facets.facet_mesh``: flat within ``planarity``, neighbours sharing their vertices,
    a Solid when the shell is closed. The writers' own export of soups is
    ``facet_mesh`` alone (no point moves)."""
    from .facets import facet_mesh
    from .result import Segmentation

    if not planarity >= 0:
        raise ValueError(f"facets: planarity must be >= 0 m, got {planarity}")
    mesh = seg.mesh
    regions = np.asarray(seg.labels) if seg.method == "planar" else mesh.planar_regions
    fid = _facet_ids(seg, regions)
    moved, keep = _welded(mesh, snap_to_planes(mesh, fid, planarity))
    s2 = Segmentation.build(
        moved, seg.labels[keep], np.asarray(seg.classes)[keep], seg.confidence[keep], seg.normals[keep], seg.method
    )
    return facet_mesh(s2, regions=fid[keep])


def _facet_ids(seg, regions) -> np.ndarray:
    """(m,) facet of each face: its planar region and class, each connected part apart."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    mesh = seg.mesh
    key = np.char.add(np.char.add(np.asarray(regions).astype(str), "|"), np.asarray(seg.classes).astype(str))
    _, group = np.unique(key, return_inverse=True)
    pairs = mesh.face_adjacency
    same = pairs[group.ravel()[pairs[:, 0]] == group.ravel()[pairs[:, 1]]]
    g = sp.coo_matrix((np.ones(len(same)), (same[:, 0], same[:, 1])), shape=(mesh.n_faces,) * 2)
    return connected_components(g, directed=False)[1].astype(np.int64)


class _Facets:
    """The planes of unions of faces: area-weighted normal and centroid."""

    def __init__(self, v, faces, areas, normals):
        self.v, self.faces, self.areas, self.normals = v, faces, areas, normals
        self.cent = v[faces].mean(axis=1)

    def stats(self, members):
        a = self.areas[members]
        n = (self.normals[members] * a[:, None]).sum(axis=0)
        c = (self.cent[members] * a[:, None]).sum(axis=0) / max(a.sum(), 1e-300)
        nn = np.linalg.norm(n)
        return a.sum(), (n / nn if nn > 0 else n), c

    def spread(self, members) -> float:
        """Largest distance of the members' vertices from the plane of their union."""
        _, n, c = self.stats(members)
        pts = self.v[np.unique(self.faces[members])]
        return float(np.abs((pts - c) @ n).max()) if np.linalg.norm(n) > 0 else np.inf


def _neighbours(fid, pairs, edge_len):
    """(q, 2) adjacent facet pairs (a < b) and (q,) their shared edge length."""
    a, b = fid[pairs[:, 0]], fid[pairs[:, 1]]
    keep = a != b
    ab = np.sort(np.c_[a[keep], b[keep]], axis=1)
    if not len(ab):
        return np.zeros((0, 2), np.int64), np.zeros(0)
    uniq, inv = np.unique(ab, axis=0, return_inverse=True)
    return uniq, np.bincount(inv.ravel(), edge_len[keep], len(uniq))


def merge_facets(seg, angle=ANGLE, min_area=MIN_AREA, max_distance=MAX_DISTANCE, regions=None):
    """(facet id (m,), class (m,)) after the merges of :func:`simplify` (module docstring).
    A Python loop over merges (one per pair merged: tens per building), each a few numpy
    calls over the facet pairs."""
    mesh = seg.mesh
    regions = mesh.planar_regions if regions is None else regions
    fid = _facet_ids(seg, regions)
    cls = np.asarray(seg.classes).astype(object).copy()
    pairs = mesh.face_adjacency
    e = mesh.face_adjacency_edges
    edge_len = np.linalg.norm(mesh.vertices[e[:, 1]] - mesh.vertices[e[:, 0]], axis=1)
    from .orient import flipped_faces

    fc = _Facets(mesh.vertices, flipped_faces(mesh.faces, mesh.face_flip), mesh.face_areas, mesh.outward_normals)
    refused: set = set()
    cos_tol = np.cos(np.radians(angle))
    while True:
        nb, shared = _neighbours(fid, pairs, edge_len)
        ids = np.unique(fid)
        first = np.full(fid.max() + 1, -1)
        first[fid[::-1]] = np.arange(len(fid))[::-1]
        area = np.bincount(fid, mesh.face_areas, fid.max() + 1)
        nsum = np.stack(
            [np.bincount(fid, mesh.outward_normals[:, i] * mesh.face_areas, fid.max() + 1) for i in range(3)], 1
        )
        unit = nsum / np.maximum(np.linalg.norm(nsum, axis=1, keepdims=True), 1e-300)
        same = cls[first[nb[:, 0]]] == cls[first[nb[:, 1]]] if len(nb) else np.zeros(0, bool)
        cos = np.einsum("ij,ij->i", unit[nb[:, 0]], unit[nb[:, 1]]) if len(nb) else np.zeros(0)
        ok = np.array([(int(a), int(b)) not in refused for a, b in nb], bool) if len(nb) else np.zeros(0, bool)
        done = False
        for q in np.flatnonzero(same & (cos >= cos_tol) & ok)[np.argsort(-cos[same & (cos >= cos_tol) & ok])]:
            a, b = nb[q]
            if fc.spread(np.flatnonzero((fid == a) | (fid == b))) <= max_distance:
                fid[fid == b] = a
                done = True
                break
            refused.add((int(a), int(b)))
        if done:
            continue
        small = [f for f in ids[np.argsort(area[ids])] if area[f] < min_area]
        for f in small:
            rows = np.flatnonzero((nb[:, 0] == f) | (nb[:, 1] == f)) if len(nb) else []
            for q in sorted(rows, key=lambda r: -shared[r]):
                other = int(nb[q, 1] if nb[q, 0] == f else nb[q, 0])
                if (f, other) in refused:
                    continue
                if fc.spread(np.flatnonzero((fid == f) | (fid == other))) <= max_distance:
                    cls[fid == f] = cls[first[other]]
                    fid[fid == f] = other
                    done = True
                    break
                refused.add((f, other))
            if done:
                break
        if not done:
            return np.unique(fid, return_inverse=True)[1].ravel(), np.asarray(cls, dtype=str)


def snap_to_planes(mesh: BuildingMesh, fid, max_distance=MAX_DISTANCE, eps=1e-6) -> np.ndarray:
    """(n, 3) the mesh's local vertices moved onto the planes of their facets (module
    docstring); a facet whose vertices lie farther than ``max_distance`` from its plane
    (curved) gives no plane. Solves per vertex ``(Σ n nᵀ + ε I) x = Σ n d + ε x0``."""
    v, f = mesh.vertices, mesh.faces
    k = fid.max() + 1
    a = mesh.face_areas
    nsum = np.stack([np.bincount(fid, mesh.outward_normals[:, i] * a, k) for i in range(3)], 1)
    unit = nsum / np.maximum(np.linalg.norm(nsum, axis=1, keepdims=True), 1e-300)
    cent = np.stack([np.bincount(fid, mesh.face_centroids[:, i] * a, k) for i in range(3)], 1)
    cent /= np.maximum(np.bincount(fid, a, k), 1e-300)[:, None]
    d = np.einsum("ij,ij->i", unit, cent)
    vf = np.unique(np.c_[f.ravel(), np.repeat(fid, 3)], axis=0)  # (vertex, facet) pairs
    dev = np.abs(np.einsum("ij,ij->i", v[vf[:, 0]], unit[vf[:, 1]]) - d[vf[:, 1]])
    bad = np.zeros(k, bool)
    np.logical_or.at(bad, vf[:, 1], dev > max_distance)
    vf = vf[~bad[vf[:, 1]]]
    n = unit[vf[:, 1]]
    A = np.zeros((len(v), 3, 3))
    b = np.zeros((len(v), 3))
    np.add.at(A, vf[:, 0], n[:, :, None] * n[:, None, :])
    np.add.at(b, vf[:, 0], n * d[vf[:, 1], None])
    scale = float(np.ptp(v, axis=0).max() or 1.0)
    A += eps * np.eye(3)
    b += eps * v
    x = np.linalg.solve(A, b[..., None])[..., 0]
    far = np.linalg.norm(x - v, axis=1) > 2 * max_distance + 1e-9 * scale  # a near-parallel pair of planes
    x[far] = v[far]
    return x


def simplify(seg, angle=ANGLE, min_area=MIN_AREA, max_distance=MAX_DISTANCE) -> BuildingMesh:
    """``seg``'s building with near-coplanar facets merged and small ones dropped into a
    neighbour (module docstring), as facets: a BuildingMesh of planar polygons, ``truth``
    their class, a Solid when the shell is closed. ``angle`` degrees, ``min_area`` m²,
    ``max_distance`` m (in the mesh units)."""
    from .facets import facet_mesh
    from .result import Segmentation

    if not 0 <= angle < 90 or min_area < 0 or max_distance < 0:
        raise ValueError(
            f"simplify: angle in [0, 90) degrees, min_area >= 0, max_distance >= 0; "
            f"got {angle}, {min_area}, {max_distance}"
        )
    fid, cls = merge_facets(seg, angle, min_area, max_distance)
    mesh = seg.mesh
    moved, keep = _welded(mesh, snap_to_planes(mesh, fid, max_distance))
    s2 = Segmentation.build(
        moved, seg.labels[keep], cls[keep], seg.confidence[keep], seg.normals[keep], seg.method, seg.params
    )
    out = facet_mesh(s2, regions=fid[keep])
    # merged planes that a vertex cannot meet all at once leave facets that are not flat,
    # written as triangles: never more polygons than the facets themselves
    plain = facets(seg)
    return out if len(out.polygons) <= len(plain.polygons) else plain


def _welded(mesh: BuildingMesh, x, snap=SNAP):
    """``mesh`` with its vertices at ``x`` (n, 3), those that moved within ``snap`` (m) of
    each other made one (chains of them too), and the faces that became degenerate left
    out; (mesh, (m,) bool the faces kept)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(x).query_pairs(snap, output_type="ndarray")
    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(x), len(x)))
    _, weld = connected_components(g, directed=False)
    _, first = np.unique(weld, return_index=True)
    f = weld[mesh.faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])

    def pick(a):
        return None if a is None else np.asarray(a)[keep]

    out = mesh.replace(
        vertices=x[first],
        faces=f[keep],
        face_polygon=pick(mesh.face_polygon),
        truth=pick(mesh.truth),
        truth_surface=pick(mesh.truth_surface),
    )
    return out, keep


def _ring3(coords, z) -> np.ndarray:
    xy = np.asarray(coords, np.float64)[:-1, :2]
    return np.c_[xy, np.full(len(xy), z)]


def lod0(mesh: BuildingMesh, classes=None) -> BuildingMesh:
    """LoD0 of ``mesh``: its footprint (``lod1.footprint``) at the ground height as
    GroundSurface polygons facing down, and its roof edge (the outline of the roof
    surfaces in plan) at the eaves height (the lowest point of the roof surfaces) as
    RoofSurface polygons facing up; ``attributes["lod"] = 0``. CityGML 2.0 writes them
    as ``lod0FootPrint`` and ``lod0RoofEdge``. ValueError for a building without
    footprint."""
    from shapely.geometry.polygon import orient

    from .lod1 import _classes, footprint

    cls = _classes(mesh, classes)
    fp = footprint(mesh, cls)
    if fp.is_empty:
        raise ValueError(f"building {mesh.id} has no footprint (no area in plan): no LoD0")
    real = mesh.vertices + mesh.origin
    ground, roof = cls == "GroundSurface", cls == "RoofSurface"
    z0 = float(real[mesh.faces[ground]][:, :, 2].min()) if ground.any() else float(real[:, 2].min())
    polys = []

    def add(geom, z, c, up):
        for k, part in enumerate(getattr(geom, "geoms", [geom])):
            part = orient(part, 1.0 if up else -1.0)
            rings = tuple(_ring3(r.coords, z) for r in [part.exterior, *part.interiors])
            pid = f"{mesh.id}_lod0_{'roofedge' if up else 'footprint'}_{k}"
            polys.append(SourcePolygon(pid, rings, c, pid))

    add(fp, z0, "GroundSurface", False)
    if roof.any():
        edge = footprint(mesh, np.where(roof, "GroundSurface", ""))
        z1 = float(real[mesh.faces[roof]][:, :, 2].min())
        if not edge.is_empty and z1 > z0 + SNAP:  # a roof edge on the ground would repeat the footprint
            add(edge, z1, "RoofSurface", True)
    attributes = {
        k: v for k, v in mesh.attributes.items() if k in ("type", "parent", "parent_attributes", "source_path")
    }
    attributes.update(lod=0, attributes=dict(mesh.attributes.get("attributes") or {}))
    return BuildingMesh.from_polygons(mesh.id, polys, crs=mesh.crs, source_crs=mesh.source_crs, attributes=attributes)


def segmentation_for(mesh: BuildingMesh, method=None, **params):
    """The segmentation facets are made from: the file's own classes when every face has
    one (CityGML / CityJSON semantic surfaces; segments = ``mesh.planar_regions``), else
    ``method`` (default: the package's, kmeans++ ``preset=building``) with the class
    voted per segment."""
    from .result import Segmentation

    truth = mesh.truth
    if truth is not None and len(truth) and bool((np.asarray(truth).astype(str) != "").all()):
        regions = mesh.planar_regions
        return Segmentation.build(mesh, regions, truth, np.ones(mesh.n_faces), mesh.outward_normals, method="planar")
    from .pipeline import segment_mesh

    return segment_mesh(mesh, method, per="segment", **params)


def derive(
    mesh: BuildingMesh,
    to: str = "lod1",
    *,
    height: str = "roof_p70",
    angle: float = ANGLE,
    min_area: float = MIN_AREA,
    max_distance: float = MAX_DISTANCE,
    method=None,
) -> BuildingMesh:
    """The model ``to`` (:data:`TARGETS`) of ``mesh``: ``lod1.lod1(mesh, height)``,
    :func:`lod0`, :func:`facets` or :func:`simplify` of :func:`segmentation_for`
    (``method``); facets and simplified models carry the derived roof type
    (``roofType``, or ``derivedRoofType`` beside the input's own). ValueError for an
    unknown target or a building that gives no model."""
    if to == "lod1":
        from .lod1 import lod1

        return lod1(mesh, height=height)
    if to == "lod0":
        return lod0(mesh)
    if to not in TARGETS:
        raise ValueError(f"unknown target {to!r}: use one of {', '.join(TARGETS)}")
    from .io.results import with_roof_type

    seg = segmentation_for(mesh, method)
    model = facets(seg) if to == "facets" else simplify(seg, angle, min_area, max_distance)
    return with_roof_type(seg, model)


def as_result(model: BuildingMesh, method: str):
    """A Segmentation of ``model`` for the GIS writers: a segment per thematic surface
    (``truth_surface``), the classes the model carries (``truth``), confidence 1."""
    from .result import Segmentation

    surf = np.asarray(model.truth_surface if model.truth_surface is not None else model.face_polygon).astype(str)
    _, lab = np.unique(surf, return_inverse=True)
    cls = model.truth if model.truth is not None else np.full(model.n_faces, "", dtype=str)
    return Segmentation.build(model, lab.ravel(), cls, np.ones(model.n_faces), model.outward_normals, method=method)


__all__ = [
    "derive",
    "segmentation_for",
    "TARGETS",
    "facets",
    "simplify",
    "merge_facets",
    "snap_to_planes",
    "lod0",
    "as_result",
    "ANGLE",
    "MIN_AREA",
    "MAX_DISTANCE",
]
