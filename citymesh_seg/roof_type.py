"""The roof type of a building from its roof facets (issue 16, "Roof types").

:func:`roof_type` reads only the geometry of a Segmentation (faces, outward
normals, classes): the roof faces (RoofSurface) grouped into facets (the
``planar`` regions of the mesh restricted to them), each with its area, slope,
azimuth and height range. A building's own ``roofType`` attribute is never read.

Rules, on the facets that hold at least :data:`MIN_SHARE` of the roof area
(dormers, chimneys and slivers left out) and with directions grouped within
:data:`DIRECTION_TOL` degrees of azimuth:

* ``flat`` (1000): at least :data:`FLAT_SHARE` of the roof area slopes less
  than :data:`FLAT_SLOPE` degrees;
* ``shed`` (2100): one sloped direction, or several with no two opposite (no
  ridge: the wings of a corner building each sloping one way);
* ``gable`` (3100): two opposite directions, each with one slope;
* ``gable`` too: four directions in two opposite pairs with a valley between
  them (:func:`has_valley`: the wings of an L- or T-shaped house);
* ``hip`` (3200), ``half-hip`` (3300), ``pyramid`` (3500): four directions in two
  opposite pairs and no valley; pyramid when the four facets meet at one apex (their highest
  points within :data:`APEX_TOL` m), half-hip when the smaller pair starts
  well above the eaves of the larger (its lowest point above
  :data:`HALF_HIP_RISE` of the larger pair's height), hip otherwise;
* ``mansard`` (3400): two or four directions, each with a steep lower and a
  shallow upper facet (slopes at least :data:`MANSARD_STEP` degrees apart);
* ``mixed`` (5000): anything else with a roof (flat and sloped parts together,
  other direction patterns); ``other`` (9999): no roof face.

The confidence is the share of the roof area in the facets the rule used.
Codes are the AdV / SIG3D ``bldg:roofType`` codelist.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: English name -> AdV / SIG3D roofType code
CODES = {
    "flat": 1000,
    "shed": 2100,
    "gable": 3100,
    "hip": 3200,
    "half-hip": 3300,
    "mansard": 3400,
    "pyramid": 3500,
    "mixed": 5000,
    "other": 9999,
}
#: a facet below this share of the roof area is a detail (dormer, chimney, sliver)
MIN_SHARE = 0.04
#: slopes below this (degrees) are flat
FLAT_SLOPE = 10.0
#: a roof is flat when this share of its area is flat
FLAT_SHARE = 0.9
#: azimuths within this (degrees) are one direction
DIRECTION_TOL = 30.0
#: a pyramid's facets reach their top within this distance (metres) of each other
APEX_TOL = 0.5
#: a half-hip's small facets start above this share of the main facets' height
HALF_HIP_RISE = 0.3
#: a mansard's lower and upper slopes differ by at least this (degrees)
MANSARD_STEP = 15.0


class RoofType(NamedTuple):
    """name (a key of :data:`CODES`), code (int), confidence in [0, 1]."""

    name: str
    code: int
    confidence: float


class Facet(NamedTuple):
    """One roof facet: area (m²), slope and azimuth (degrees), z_min / z_max (m) and
    top (3,) its highest vertex."""

    area: float
    slope: float
    azimuth: float
    z_min: float
    z_max: float
    top: np.ndarray


def _result(name, conf) -> RoofType:
    return RoofType(name, CODES[name], float(np.clip(conf, 0.0, 1.0)))


def roof_facets(seg) -> list[Facet]:
    """The roof facets of ``seg`` (a Segmentation): the planar regions of its mesh
    (``planar``'s defaults; a planar segmentation's own segments) restricted to the
    faces classified RoofSurface, largest first."""
    from .figures import slope_azimuth

    mesh = seg.mesh
    roof = np.asarray(seg.classes) == "RoofSurface"
    if not roof.any():
        return []
    # a planar segmentation's segments are the regions already (its parameters may differ)
    regions = np.asarray(seg.labels) if seg.method == "planar" else mesh.planar_regions
    faces = np.flatnonzero(roof)
    reg = regions[faces]
    uniq, inv = np.unique(reg, return_inverse=True)
    inv = inv.ravel()
    areas = mesh.face_areas[faces]
    n = np.zeros((len(uniq), 3))
    np.add.at(n, inv, mesh.outward_normals[faces] * areas[:, None])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    slope, az = slope_azimuth(n)
    tri = mesh.vertices[mesh.faces[faces]]  # (r, 3, 3)
    zmin = np.full(len(uniq), np.inf)
    zmax = np.full(len(uniq), -np.inf)
    np.minimum.at(zmin, inv, tri[:, :, 2].min(axis=1))
    np.maximum.at(zmax, inv, tri[:, :, 2].max(axis=1))
    top_face = np.full(len(uniq), -1)
    order = np.argsort(tri[:, :, 2].max(axis=1), kind="stable")
    top_face[inv[order]] = order  # the last write is the highest face of each facet
    tops = tri[top_face, np.argmax(tri[top_face, :, 2], axis=1)]
    area = np.bincount(inv, areas, len(uniq))
    out = [
        Facet(float(area[i]), float(slope[i]), float(az[i]), float(zmin[i]), float(zmax[i]), tops[i])
        for i in np.argsort(-area)
    ]
    return out


def roof_facets_many(segs) -> list[list[Facet]]:
    """``roof_facets`` of each of ``segs``, computed in one pass over all their roof
    faces (the same facets, sums over the same faces in the same order)."""
    from .features import joined_meshes
    from .figures import slope_azimuth

    roofs = [np.flatnonzero(np.asarray(s.classes) == "RoofSurface") for s in segs]
    todo = [i for i, r in enumerate(roofs) if len(r)]
    out: list[list[Facet]] = [[] for _ in segs]
    if not todo:
        return out
    meshes = [segs[i].mesh for i in todo]
    faces = [roofs[i] for i in todo]
    nr = np.array([len(f) for f in faces], np.int64)
    verts, all_faces, _, nf = joined_meshes(meshes)
    f0 = np.concatenate([[0], np.cumsum(nf)[:-1]])
    # a planar segmentation's segments are the regions already (its parameters may differ)
    reg = np.concatenate(
        [
            (np.asarray(segs[i].labels) if segs[i].method == "planar" else m.planar_regions)[f]
            for i, m, f in zip(todo, meshes, faces)
        ]
    )
    which = np.repeat(np.arange(len(todo)), nr)
    order = np.lexsort((reg, which))
    new = np.ones(len(order), bool)
    new[1:] = (which[order][1:] != which[order][:-1]) | (reg[order][1:] != reg[order][:-1])
    inv = np.empty(len(order), np.int64)
    inv[order] = np.cumsum(new) - 1
    k = int(inv.max()) + 1
    first = np.concatenate([[0], np.cumsum(np.bincount(which[order][np.flatnonzero(new)], minlength=len(todo)))])
    areas = np.concatenate([m.face_areas[f] for m, f in zip(meshes, faces)])
    normals = np.concatenate([m.outward_normals[f] for m, f in zip(meshes, faces)])
    n = np.zeros((k, 3))
    np.add.at(n, inv, normals * areas[:, None])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    slope, az = slope_azimuth(n)
    tri = verts[all_faces[np.concatenate([f + o for f, o in zip(faces, f0)])]]  # (r, 3, 3)
    zmin = np.full(k, np.inf)
    zmax = np.full(k, -np.inf)
    np.minimum.at(zmin, inv, tri[:, :, 2].min(axis=1))
    np.maximum.at(zmax, inv, tri[:, :, 2].max(axis=1))
    top_face = np.full(k, -1)
    by_z = np.argsort(tri[:, :, 2].max(axis=1), kind="stable")
    top_face[inv[by_z]] = by_z  # the last write is the highest face of each facet
    tops = tri[top_face, np.argmax(tri[top_face, :, 2], axis=1)]
    area = np.bincount(inv, areas, k)
    cols = [x.tolist() for x in (area, slope, az, zmin, zmax)]
    for j, i in enumerate(todo):
        a, b = int(first[j]), int(first[j + 1])
        out[i] = [
            Facet(cols[0][a + t], cols[1][a + t], cols[2][a + t], cols[3][a + t], cols[4][a + t], tops[a + t])
            for t in np.argsort(-area[a:b]).tolist()
        ]
    return out


def _directions(facets) -> list[list[Facet]]:
    """Sloped facets grouped by azimuth (within DIRECTION_TOL of the group's first)."""
    groups: list[list[Facet]] = []
    for f in facets:  # largest first
        for g in groups:
            d = abs((f.azimuth - g[0].azimuth + 180.0) % 360.0 - 180.0)
            if d <= DIRECTION_TOL:
                g.append(f)
                break
        else:
            groups.append([f])
    return groups


def _opposite(a: float, b: float) -> bool:
    return abs(abs((a - b + 180.0) % 360.0 - 180.0) - 180.0) <= DIRECTION_TOL


def has_valley(seg, min_slope: float = FLAT_SLOPE) -> bool:
    """True when two adjacent sloped roof faces of different planes meet in a valley (a
    concave edge: each lies above the other's plane), as where the wings of an L- or
    T-shaped house meet; a hip, half-hip or pyramid roof has none."""
    from .figures import slope_azimuth

    mesh = seg.mesh
    roof = np.asarray(seg.classes) == "RoofSurface"
    pairs = mesh.face_adjacency
    if not len(pairs):
        return False
    n = mesh.outward_normals
    slope, _ = slope_azimuth(n)
    a, b = pairs[:, 0], pairs[:, 1]
    ok = roof[a] & roof[b] & (slope[a] >= min_slope) & (slope[b] >= min_slope)
    ok &= np.einsum("ij,ij->i", n[a], n[b]) < np.cos(np.radians(DIRECTION_TOL))  # different planes
    c = mesh.face_centroids
    tol = 1e-6 * float(np.ptp(mesh.vertices, axis=0).max() or 1.0)
    up_b = np.einsum("ij,ij->i", c[b] - c[a], n[a]) > tol
    up_a = np.einsum("ij,ij->i", c[a] - c[b], n[b]) > tol
    return bool((ok & up_a & up_b).any())


def roof_types(segs) -> list[RoofType]:
    """``roof_type`` of each of ``segs``, their facets found in one pass (``roof_facets_many``)."""
    return [roof_type(s, f) for s, f in zip(segs, roof_facets_many(segs))]


def roof_type(seg, facets=None) -> RoofType:
    """The roof type of one building (module docstring): ``RoofType(name, code, confidence)``;
    ``facets``: its ``roof_facets`` when known."""
    facets = roof_facets(seg) if facets is None else facets
    total = sum(f.area for f in facets)
    if not facets or total <= 0:
        return _result("other", 1.0)
    flat_area = sum(f.area for f in facets if f.slope < FLAT_SLOPE)
    if flat_area >= FLAT_SHARE * total:
        return _result("flat", flat_area / total)
    main = [f for f in facets if f.area >= MIN_SHARE * total]
    sloped = [f for f in main if f.slope >= FLAT_SLOPE]
    used = sum(f.area for f in sloped) / total
    if flat_area > (1.0 - FLAT_SHARE) * total and sum(f.area for f in main if f.slope < FLAT_SLOPE) > 0:
        return _result("mixed", 1.0 - used)  # flat and sloped parts together
    groups = _directions(sloped)
    if len(groups) == 1:
        return _result("mansard" if _stepped(groups[0]) else "shed", used)
    if not _any_opposite(groups) and not any(_stepped(g) for g in groups):
        return _result("shed", used)  # no ridge: each wing slopes one way (a corner building's sheds)
    if all(_stepped(g) for g in groups) and len(groups) in (2, 4) and _pairs(groups):
        return _result("mansard", used)
    if len(groups) == 2 and _pairs(groups):
        return _result("gable", used)
    if len(groups) == 4 and _pairs(groups):
        if has_valley(seg):  # two gables crossing (an L- or T-shaped house), not hips
            return _result("gable", used)
        return _result(_four_sided(groups), used)
    return _result("mixed", used)


def _stepped(group) -> bool:
    """A steep lower and a shallow upper facet in one direction."""
    if len(group) < 2:
        return False
    by_z = sorted(group, key=lambda f: f.z_min)
    return by_z[0].slope - by_z[-1].slope >= MANSARD_STEP and by_z[-1].z_min >= by_z[0].z_max - 0.5


def _any_opposite(groups) -> bool:
    az = [g[0].azimuth for g in groups]
    return any(_opposite(a, b) for i, a in enumerate(az) for b in az[i + 1 :])


def _pairs(groups) -> bool:
    """The directions pair up into opposite ones."""
    az = [g[0].azimuth for g in groups]
    left = list(range(len(az)))
    while left:
        i = left.pop(0)
        j = next((j for j in left if _opposite(az[i], az[j])), None)
        if j is None:
            return False
        left.remove(j)
    return True


def _four_sided(groups) -> str:
    """hip, half-hip or pyramid, from the four directions' largest facets."""
    main = [g[0] for g in groups]
    tops = np.array([f.top for f in main])
    if np.linalg.norm(tops - tops.mean(axis=0), axis=1).max() <= APEX_TOL:
        return "pyramid"
    by_area = sorted(main, key=lambda f: -f.area)
    big, small = by_area[:2], by_area[2:]
    eave = min(f.z_min for f in big)
    height = max(f.z_max for f in big) - eave
    if height > 0 and min(f.z_min for f in small) - eave > HALF_HIP_RISE * height:
        return "half-hip"
    return "hip"


__all__ = ["roof_type", "roof_facets", "has_valley", "RoofType", "Facet", "CODES"]
