"""Planar polygons from triangles (issue 16, "Facets"): a triangle soup's building as a
model of facets.

    from citymesh_seg.facets import facet_mesh
    model = facet_mesh(seg)   # BuildingMesh whose polygons are the facets, truth = their class

A facet is a connected set of triangles of one class and one plane (``planar``'s
regions: normals within its angle tolerance, points within its distance
tolerance; a planar segmentation's own segments), merged into one polygon per connected
part in its plane, holes kept (shapely's union of the triangles projected onto
the facet's plane). The facets' corners are the mesh's own (welded) vertices,
so that neighbouring facets share their boundary vertices exactly; a vertex is
dropped when it lies on a straight edge (within :data:`COLLINEAR` of the
extent) in every facet that has it, so a shared edge loses the same vertices on
both sides (no T-junction appears). Used by the CityGML and CityJSON export of
soups (Collada, KML, OBJ / PLY / OFF / STL): a polygon per facet instead of a
polygon per triangle.

Closed shells: when the building's welded mesh is closed and 2-manifold and its
facets are too (every edge of their triangulation used by exactly two faces: no
T-junction), the model is marked a Solid (``attributes["geometry_types"] =
["Solid"]``), so that CityGML gets an ``lod2Solid`` whose shell references the
thematic surfaces' polygons and CityJSON a ``Solid``; the facets are outward
(built from the outward-oriented faces).
"""

from __future__ import annotations

import logging

import numpy as np

from .mesh import BuildingMesh
from .polygons import SourcePolygon

logger = logging.getLogger(__name__)

#: a facet model whose area differs from the triangles' by more than this share is not used
AREA_TOL = 1e-4
#: formats whose polygons are triangles (soups): exported by facets
SOUP_FORMATS = ("Collada", "KML", "Mesh")
#: largest distance (m, the mesh units) of a facet's vertex from its plane; a region
#: that is not this flat is exported as its triangles
PLANARITY = 0.01
#: a vertex within this share of the building's extent of the line through its
#: neighbours is on a straight edge
COLLINEAR = 1e-6


def is_soup(mesh: BuildingMesh) -> bool:
    """True for a building read from a format of triangles (:data:`SOUP_FORMATS`)."""
    return mesh.attributes.get("format") in SOUP_FORMATS


def _basis(n):
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def _facet_rings(v, faces, n):
    """The polygons (each a list of rings of vertex indices, exterior counter-clockwise
    about ``n``, holes clockwise) of the union of ``faces`` (t, 3) in their plane, or None
    when the union is not the triangles' area exactly or a ring would need a point that
    is not a mesh vertex (overlapping or crossing triangles): the caller keeps them."""
    import shapely
    from scipy.spatial import cKDTree

    u, w = _basis(n)
    ids = np.unique(faces)
    xy = np.c_[v[ids] @ u, v[ids] @ w]
    tri = np.stack([v[faces] @ u, v[faces] @ w], axis=-1)  # (t, 3, 2)
    polys = shapely.polygons(np.concatenate([tri, tri[:, :1]], axis=1))
    scale = float(np.ptp(xy, axis=0).max()) or 1.0
    merged = shapely.union_all(polys)
    if not np.isclose(merged.area, float(shapely.area(polys).sum()), rtol=1e-6, atol=0.0):
        return None  # triangles overlap in the plane
    tree = cKDTree(xy)
    out = []
    for part in getattr(merged, "geoms", [merged]):
        if part.geom_type != "Polygon" or part.area <= 1e-12 * scale**2:
            continue
        part = shapely.geometry.polygon.orient(part, 1.0)
        rings = []
        for r in [part.exterior, *part.interiors]:
            d, j = tree.query(np.asarray(r.coords)[:-1])
            if (d > 1e-6 * scale).any():
                return None  # a corner that is no mesh vertex (crossing triangles)
            ring = [int(ids[k]) for k in j]
            rings.append([a for i, a in enumerate(ring) if a != ring[i - 1]])
        if not _same_polygon(xy, ids, rings, part.area):
            return None
        out.append(rings)
    return out


def _same_polygon(xy, ids, rings, area) -> bool:
    """The rings (vertex indices; ``xy`` the in-plane points of ``ids``) make a valid
    polygon of ``area``."""
    import shapely

    pts = [xy[np.searchsorted(ids, r)] for r in rings]
    if any(len(p) < 3 for p in pts):
        return False
    poly = shapely.Polygon(pts[0], pts[1:])
    return bool(poly.is_valid and np.isclose(poly.area, area, rtol=1e-6, atol=0.0))


def _still_same(v, rings, kept) -> bool:
    """``kept`` (rings without their straight-edge vertices) is the same valid polygon as
    ``rings`` in their least-squares plane."""
    import shapely

    if any(len(r) < 3 for r in kept):
        return False
    ids = np.unique(np.concatenate(rings))
    pts = v[ids]
    n = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][2]
    u, w = _basis(n)
    xy = np.c_[pts @ u, pts @ w]
    full = [xy[np.searchsorted(ids, r)] for r in rings]
    return _same_polygon(xy, ids, kept, shapely.Polygon(full[0], full[1:]).area)


def _flat(v, faces, n, areas) -> bool:
    """The triangles lie in one plane (within :data:`PLANARITY` m) and do not fold over
    each other when projected onto it (their projected area is their area)."""
    pts = v[np.unique(faces)]
    if np.ptp(pts @ n) > 2 * PLANARITY:
        return False
    t = v[faces]
    proj = 0.5 * np.abs(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]) @ n)
    return bool(np.isclose(proj.sum(), areas.sum(), rtol=1e-6, atol=0.0))


def _pieces(mesh, v, faces, normals, k, fk, forced):
    """[(key, rings)] of facet ``k`` (faces ``fk``): one polygon per connected part when it
    is flat; else (a curved region, or ``k`` in ``forced``) each of its source polygons'
    faces on their own (a CityGML polygon stays itself), and triangles where those are
    not flat either (or are single triangles, as in a soup)."""

    def rings_of(key, g):
        if key in forced:
            return None
        n = normals[g].sum(axis=0)
        if np.linalg.norm(n) == 0:
            return None
        n = n / np.linalg.norm(n)
        return _facet_rings(v, faces[g], n) if _flat(v, faces[g], n, mesh.face_areas[g]) else None

    whole = rings_of(k, fk)
    if whole is not None:
        return [(k, r) for r in whole]
    out = []
    poly = mesh.face_polygon[fk]
    for pid in np.unique(poly) if len(np.unique(poly)) < len(fk) else ():
        g = fk[poly == pid]
        part = rings_of((k, int(pid)), g) if len(g) > 1 else None
        if part is not None:
            out += [((k, int(pid)), r) for r in part]
        else:
            out += [((k, int(pid), "t"), [list(map(int, t))]) for t in faces[g]]
    if not out:  # every source polygon a triangle (a soup): the triangles
        out = [((k, "t"), [list(map(int, t))]) for t in faces[fk]]
    return out


def _off_plane(points) -> float:
    """Largest distance of ``points`` (n, 3) from their least-squares plane (what
    ``validate`` checks against its planarity tolerance, code 203)."""
    c = points.mean(axis=0)
    n = np.linalg.svd(points - c, full_matrices=False)[2][2]
    return float(np.abs((points - c) @ n).max())


def _collinear_vertices(v, rings, tol) -> set:
    """Vertices that lie on a straight edge (within ``tol``) in every ring that has them."""
    straight, bent = set(), set()
    for ring in rings:
        r = np.asarray(ring)
        a, b, c = v[np.roll(r, 1)], v[r], v[np.roll(r, -1)]
        ac = c - a
        d = np.linalg.norm(np.cross(b - a, ac), axis=1) / np.maximum(np.linalg.norm(ac, axis=1), 1e-300)
        between = np.einsum("ij,ij->i", b - a, ac) > 0
        on = (d <= tol) & between
        straight.update(r[on].tolist())
        bent.update(r[~on].tolist())
    return straight - bent


def is_closed(mesh: BuildingMesh) -> bool:
    """True when ``mesh`` welded at val3dity's snap (1 mm) is a closed 2-manifold shell:
    every edge used by exactly two faces (``validate.shell_problems``: no 302, no 303)."""
    from .validate import shell_problems

    return mesh.n_faces > 0 and not any(p.code in (302, 303) for p in shell_problems(mesh))


def _as_solid(model: BuildingMesh, source: BuildingMesh) -> BuildingMesh:
    """``model`` marked a Solid when ``source`` and ``model`` are closed shells (module
    docstring); else not a Solid, whatever the input was (its ``geometry_types`` without
    "Solid": facets that do not close are written as a MultiSurface, never as a Solid
    with holes)."""
    from dataclasses import replace

    from .validate import shell_problems

    types = [t for t in (model.attributes.get("geometry_types") or ()) if t != "Solid"]
    if is_closed(source) and is_closed(model):
        types = ["Solid", *types]
        inward = {p.polygon for p in shell_problems(model) if p.code == 307}
        if inward:  # the closed shell's own outward orientation wins: those polygons turned
            polys = [replace(p, rings=tuple(r[::-1] for r in p.rings)) if p.id in inward else p for p in model.polygons]
            model = _model(model, [replace(p, rings=tuple(r + model.origin for r in p.rings)) for p in polys])
    elif not types and "geometry_types" not in model.attributes:
        return model
    return model.replace(attributes={**model.attributes, "geometry_types": types})


def _model(mesh: BuildingMesh, polygons) -> BuildingMesh:
    """A BuildingMesh of ``polygons`` (real coordinates) with ``mesh``'s id, origin, CRS and
    attributes; polygons the triangulation leaves out (zero area, fewer than 3 points:
    slivers that hold no area) are not written at all."""
    kw = dict(origin=mesh.origin, crs=mesh.crs, source_crs=mesh.source_crs, attributes=dict(mesh.attributes))
    model = BuildingMesh.from_polygons(mesh.id, polygons, **kw)
    if model.skipped:
        gone = {pid for pid, _ in model.skipped}
        model = BuildingMesh.from_polygons(mesh.id, [p for p in polygons if p.id not in gone], **kw)
    return model


def facet_mesh(seg, regions=None) -> BuildingMesh:
    """``seg``'s building as facets (module docstring): polygons with real coordinates,
    ``truth`` the facet's class, ``truth_surface`` ``<id>_<class>_<segment>`` (the segment
    of most of the facet's area), so that the model writers write one thematic surface
    per segment and class; a Solid when the shell is closed.

    ``regions`` (m,) int: the planar region of each face (default: a planar
    segmentation's own segments, else ``mesh.planar_regions``); ``simplify`` gives its
    merged facets."""
    from .orient import flipped_faces

    mesh = seg.mesh
    v = mesh.vertices
    faces = flipped_faces(mesh.faces, mesh.face_flip)  # outward
    if regions is None:
        regions = np.asarray(seg.labels) if seg.method == "planar" else mesh.planar_regions
    regions = np.asarray(regions)
    classes = np.asarray(seg.classes).astype(str)
    _, facet = np.unique(np.char.add(np.char.add(regions.astype(str), "|"), classes), return_inverse=True)
    facet = facet.ravel()
    order = np.argsort(facet, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(facet))]
    normals = mesh.outward_normals * mesh.face_areas[:, None]
    labels = np.asarray(seg.labels)
    tol = COLLINEAR * float(np.ptp(v, axis=0).max() or 1.0)
    forced: set = set()  # facets written as their triangles
    keep_v: set = set()  # straight-edge vertices some polygon needs: kept in every polygon
    while True:
        polys = []  # (key, first face, segment, rings)
        for k in range(len(bounds) - 1):
            fk = order[bounds[k] : bounds[k + 1]]
            if np.linalg.norm(normals[fk].sum(axis=0)) == 0:
                continue
            lab = int(np.bincount(labels[fk], mesh.face_areas[fk]).argmax())  # the segment of most of its area
            polys += [(key, fk[0], lab, rings) for key, rings in _pieces(mesh, v, faces, normals, k, fk, forced)]
        drop = _collinear_vertices(v, [r for *_, rings in polys for r in rings], tol) - keep_v
        out, bent, needed = [], set(), set()
        for i, (k, f0, lab, rings) in enumerate(polys):
            kept = [[a for a in r if a not in drop] for r in rings]
            if kept != rings and not _still_same(v, rings, kept):
                # without its straight-edge vertices this polygon would break: they stay, in
                # the neighbours too (a vertex kept on one side only is a T-junction)
                needed |= {a for r in rings for a in r} & drop
                kept = rings
            if len(kept[0]) > 3 and _off_plane(v[np.concatenate(kept)]) > PLANARITY:
                bent.add(k)  # its least-squares plane (the validator's) is farther: split further
            cls = classes[f0]
            real = tuple(v[r] + mesh.origin for r in kept)
            out.append(SourcePolygon(f"{mesh.id}_facet{i}", real, cls, f"{mesh.id}_{cls}_{lab}"))
        if not bent - forced and not needed:
            break
        forced |= bent
        keep_v |= needed
    model = _model(mesh, out)
    a0, a1 = float(mesh.face_areas.sum()), float(model.face_areas.sum())
    if abs(a1 - a0) > AREA_TOL * a0:  # never lose a surface: the triangles then
        logger.info("building %s: facets would change its area (%.6g -> %.6g): its triangles kept", mesh.id, a0, a1)
        return _triangles(seg)
    return _as_solid(model, mesh)


def _triangles(seg) -> BuildingMesh:
    """The soup as it is: one polygon per triangle, with its class and segment."""
    mesh = seg.mesh
    classes = np.asarray(seg.classes).astype(str)
    real = mesh.vertices + mesh.origin
    polys = [
        SourcePolygon(f"{mesh.id}_t{i}", (real[f],), classes[i], f"{mesh.id}_{classes[i]}_{int(seg.labels[i])}")
        for i, f in enumerate(mesh.faces)
    ]
    return _as_solid(_model(mesh, polys), mesh)


__all__ = ["facet_mesh", "is_soup", "is_closed", "SOUP_FORMATS", "COLLINEAR"]
