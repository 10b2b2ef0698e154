"""Footprints and LoD1 blocks derived from a building (issue 16, "Derived LoDs").

    from citymesh_seg.lod1 import footprint, lod1
    fp = footprint(mesh)                    # shapely (Multi)Polygon, real x / y in the mesh CRS
    block = lod1(mesh, height="roof_p70")   # a closed BuildingMesh: Roof / Wall / Ground, lod 1, Solid

The footprint is the union of the ground surfaces' projections (faces of class
GroundSurface: the file's own semantics, else the classification's), or of the
projections of all faces when there is no ground. The block is the footprint
extruded from the ground height (the lowest point of the ground surfaces, else
of the building) to a roof height given by a rule (:data:`HEIGHT_RULES`), as
the 3D BAG's LoD1.2 does with the 70th percentile of its roof points: here the
area-weighted percentile of the heights of the roof surfaces (sampled at the
roof triangles' centroids, weighted by their area; without roof faces, of all
faces above the ground).
"""

from __future__ import annotations

import re

import numpy as np

from .mesh import BuildingMesh
from .polygons import SourcePolygon

#: gaps below this share of the building's extent between ground polygons are closed
CLOSE = 1e-4
#: footprint points closer than this (m) are one point (val3dity's snap tolerance)
SNAP = 0.001
#: height rules of :func:`lod1`: "max", "median", "min" or "roof_pNN" (NN in 0..100)
HEIGHT_RULES = ("max", "median", "min", "roof_pNN")


def _classes(mesh: BuildingMesh, classes=None) -> np.ndarray:
    """(m,) the face classes: ``classes``, the file's own (``mesh.truth``) or the classifier's."""
    if classes is not None:
        return np.asarray(classes, dtype=object)
    if mesh.truth is not None and any(t for t in mesh.truth):
        return np.asarray(mesh.truth, dtype=object)
    from .classify import classify

    return np.asarray(classify(mesh).classes, dtype=object)


def footprint(mesh: BuildingMesh, classes=None):
    """The footprint of ``mesh`` (module docstring): a shapely Polygon or MultiPolygon in
    the mesh CRS's real x / y (``vertices + origin``); empty for a building without area
    in plan. ``classes`` (m,) overrides the face classes."""
    import shapely

    cls = _classes(mesh, classes)
    ground = cls == "GroundSurface"
    faces = mesh.faces[ground] if ground.any() else mesh.faces
    tri = (mesh.vertices + mesh.origin)[faces][:, :, :2]  # (f, 3, 2)
    area2 = (tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1]) - (tri[:, 2, 0] - tri[:, 0, 0]) * (
        tri[:, 1, 1] - tri[:, 0, 1]
    )
    scale = float(np.ptp(tri.reshape(-1, 2), axis=0).max()) if len(tri) else 0.0
    tri = tri[np.abs(area2) > 1e-12 * max(scale, 1e-9) ** 2]  # vertical faces project to nothing
    if not len(tri):
        return shapely.Polygon()
    polys = shapely.polygons(np.concatenate([tri, tri[:, :1]], axis=1))
    merged = shapely.union_all(shapely.make_valid(polys), grid_size=1e-6 * max(scale, 1.0))
    # closing by CLOSE of the extent: ground polygons that meet along an edge with a
    # rounding gap between them become one part, not two touching ones
    eps = CLOSE * max(scale, 1e-9)
    merged = shapely.buffer(shapely.buffer(merged, eps, join_style="mitre"), -eps, join_style="mitre")
    merged = shapely.simplify(merged, eps)  # collinear vertices (and the closing's jitter) removed
    parts = []
    for g in getattr(merged, "geoms", [merged]):
        if g.geom_type != "Polygon" or g.area <= 0:
            continue
        # holes thinner than 10 eps (2 area / perimeter) are slivers between ground polygons
        holes = [h for h in g.interiors if 2 * shapely.Polygon(h).area / max(h.length, 1e-300) > 10 * eps]
        g = shapely.Polygon(g.exterior, holes)
        parts += [
            q for q in getattr(shapely.make_valid(g), "geoms", [shapely.make_valid(g)]) if q.geom_type == "Polygon"
        ]
    # points within val3dity's snap (1 mm) of the previous one are one point (no 101 / 102
    # in the walls built on the footprint's edges); a part that collapses is left out
    parts = [shapely.remove_repeated_points(q, SNAP) for q in parts]
    parts = [q for q in parts if q.geom_type == "Polygon" and q.is_valid and q.area > 0]
    return shapely.MultiPolygon(parts) if len(parts) > 1 else (parts[0] if parts else shapely.Polygon())


def height_rule(rule: str):
    """``"max"``, ``"min"`` or the percentile (0..100) of the rule ``rule`` (median = 50);
    ValueError naming the rules for any other."""
    if rule in ("max", "min"):
        return rule
    m = re.fullmatch(r"roof_p(\d{1,3}(?:\.\d+)?)", rule)
    q = 50.0 if rule == "median" else float(m.group(1)) if m else None
    if q is None or not 0.0 <= q <= 100.0:
        raise ValueError(f"height rule {rule!r}: use max, median, min or roof_pNN (NN in 0..100), e.g. roof_p70")
    return q


def roof_height(mesh: BuildingMesh, rule: str = "roof_p70", classes=None) -> float:
    """The height (real z) of the rule ``rule`` over the roof surfaces (module docstring)."""
    q = height_rule(rule)
    cls = _classes(mesh, classes)
    z = (mesh.vertices + mesh.origin)[mesh.faces][:, :, 2]
    roof = cls == "RoofSurface"
    if not roof.any():
        roof = z.mean(axis=1) > z.min() + 1e-9
    if not roof.any():
        roof = np.ones(len(z), bool)
    zc, w = z[roof].mean(axis=1), mesh.face_areas[roof]
    if q in ("max", "min"):
        return float(z[roof].max() if q == "max" else z[roof].min())
    order = np.argsort(zc)
    cum = np.cumsum(w[order])
    if cum[-1] <= 0:
        return float(np.percentile(zc, q))
    i = int(np.searchsorted(cum, q / 100.0 * cum[-1], side="left"))
    return float(zc[order][min(i, len(order) - 1)])


def _ring3(coords, z) -> np.ndarray:
    xy = np.asarray(coords, np.float64)[:-1, :2]  # shapely rings repeat the first point
    return np.c_[xy, np.full(len(xy), z)]


def lod1(mesh: BuildingMesh, height: str = "roof_p70", classes=None) -> BuildingMesh:
    """The LoD1 block of ``mesh`` (module docstring): a closed, outward BuildingMesh whose
    polygons are one RoofSurface and one GroundSurface per footprint part and one
    WallSurface per footprint edge (holes included), ``attributes["lod"] = 1`` and
    ``geometry_types = ["Solid"]`` (written as ``lod1Solid``; ``["MultiSurface"]`` for the
    rare footprint whose parts touch at a corner, whose blocks share an edge and are no
    2-manifold shell), the input's attributes
    kept plus ``lod1HeightRule`` and ``measuredHeight`` (m, roof height − ground).
    Raises ValueError for a building without footprint or a block of no height."""
    from shapely.geometry.polygon import orient

    cls = _classes(mesh, classes)
    fp = footprint(mesh, cls)
    if fp.is_empty:
        raise ValueError(f"building {mesh.id} has no footprint (no area in plan): no LoD1 block")
    z_all = (mesh.vertices + mesh.origin)[:, 2]
    ground = cls == "GroundSurface"
    z0 = float(((mesh.vertices + mesh.origin)[mesh.faces[ground]][:, :, 2]).min()) if ground.any() else z_all.min()
    z1 = roof_height(mesh, height, cls)
    if not z1 > z0 + SNAP:  # a block of no height (a flat plate: streets, ground) is no block
        raise ValueError(
            f"building {mesh.id}: roof height {z1:.3f} is not above the ground {z0:.3f} ({height}) by {SNAP} m"
        )
    polys, k = [], 0
    for part in getattr(fp, "geoms", [fp]):
        part = orient(part, 1.0)  # exterior counter-clockwise, holes clockwise
        rings = [part.exterior, *part.interiors]
        top = tuple(_ring3(r.coords, z1) for r in rings)
        bottom = tuple(r[::-1] for r in (_ring3(r.coords, z0) for r in rings))
        polys.append(SourcePolygon(f"{mesh.id}_lod1_roof_{k}", top, "RoofSurface", f"{mesh.id}_lod1_roof_{k}"))
        polys.append(SourcePolygon(f"{mesh.id}_lod1_ground_{k}", bottom, "GroundSurface", f"{mesh.id}_lod1_ground_{k}"))
        for r in rings:
            lo = _ring3(r.coords, z0)
            hi = lo + [0.0, 0.0, z1 - z0]
            nxt = np.roll(np.arange(len(lo)), -1)
            for i, j in zip(range(len(lo)), nxt):
                wid = f"{mesh.id}_lod1_wall_{len(polys)}"
                polys.append(SourcePolygon(wid, (np.stack([lo[i], lo[j], hi[j], hi[i]]),), "WallSurface", wid))
        k += 1
    own = dict(mesh.attributes.get("attributes") or {})
    own.update(lod1HeightRule=height, measuredHeight=round(z1 - z0, 3))
    attributes = {
        key: v for key, v in mesh.attributes.items() if key in ("type", "parent", "parent_attributes", "source_path")
    }
    attributes.update(lod=1, geometry_types=["Solid"], attributes=own)
    block = BuildingMesh.from_polygons(mesh.id, polys, crs=mesh.crs, source_crs=mesh.source_crs, attributes=attributes)
    from .facets import is_closed

    if not is_closed(block):  # footprint parts that touch at a corner share a vertical edge: not one Solid
        block = block.replace(attributes={**attributes, "geometry_types": ["MultiSurface"]})
    return block


__all__ = ["footprint", "lod1", "roof_height", "height_rule", "HEIGHT_RULES"]
