"""Consistent, outward face orientation — input orientation is never trusted blindly.

Collada from SketchUp and 3D Warehouse often has flipped or double-sided faces;
CityGML polygons are sometimes wound the wrong way. ``orient(mesh)`` returns a
per-face flip mask such that, after flipping, faces of each connected component
are consistently wound across manifold edges and point away from the inside:

1. Double-sided faces (two faces on the same three vertices) are grouped; one
   representative per group takes part, the others copy its result.
2. Consistency: on the dual graph over manifold edges (exactly two faces), two
   faces agree when they traverse the shared edge in opposite directions. The
   flip of every face is found for all components at once from the connected
   components of the doubled graph (face, state): ``(i, s) — (j, s xor differ(i, j))``.
   A component whose two states are connected is not orientable (Möbius-like or
   inconsistent soups); its faces are left to step 3 individually.
3. Outward: a closed component is flipped when its signed volume is negative.
   An open component (or a single face) is flipped when its area-weighted
   normals point on average toward the building's area-weighted centroid rather
   than away from it (a wall or roof of a building faces away from its centre).

A mesh orients itself once: ``BuildingMesh.face_flip`` caches ``orient()`` (or
``orient_meshes`` fills it for many small meshes in one call) and
``outward_normals`` the normals after it; ``normalize(mesh, with_orientation=True)``
hands the flips on to the normalized copy (they do not change under translation and
uniform scaling), so segmenters and ``classify`` share one ``orient()`` per building.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .features import edge_face_incidence, face_cross, joined_meshes, unique_rows


def duplicate_groups(faces: np.ndarray) -> np.ndarray:
    """Representative face of each face's group of faces on the same vertex set, (m,) int64."""
    key = np.sort(faces, axis=1)
    first, inv, _ = unique_rows(key)
    return first[inv]


def consistent_flips(faces: np.ndarray, active: np.ndarray | None = None):
    """Flip mask making faces consistently wound across manifold edges.

    Parameters
    ----------
    faces : (m, 3) int64
    active : (m,) bool, faces taking part (default all)

    Returns
    -------
    flip : (m,) bool
    component : (m,) int64, component id of each face (-1 for inactive faces)
    orientable : (c,) bool per component
    """
    m = len(faces)
    active = np.ones(m, bool) if active is None else active
    idx = np.flatnonzero(active)
    f = faces[idx]
    edges, eoc = edge_face_incidence(f)
    # direction of each face corner edge relative to the sorted edge
    a, b = f, np.roll(f, -1, axis=1)
    forward = (a < b).ravel()
    e = eoc.ravel()
    fid = np.repeat(np.arange(len(f)), 3)
    count = np.bincount(e, minlength=len(edges))
    man = count[e] == 2
    order = np.argsort(e[man], kind="stable")
    ff, fw = fid[man][order], forward[man][order]
    i, j = ff[0::2], ff[1::2]
    differ = fw[0::2] == fw[1::2]  # same direction on the shared edge: windings disagree
    n = len(f)
    # doubled graph: node (face, state) -> face + state * n
    rows = np.r_[i, i + n]
    cols = np.r_[j + n * differ, j + n * (1 - differ)]
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * n, 2 * n))
    _, lab2 = connected_components(g, directed=False)
    g1 = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    ncomp, comp = connected_components(g1, directed=False)
    # reference: the first face of each component in state 0
    _, first = np.unique(comp, return_index=True)
    ref = lab2[first[comp]]
    orientable_face = lab2[np.arange(n)] != lab2[np.arange(n) + n]
    orientable = np.ones(ncomp, bool)
    np.logical_and.at(orientable, comp, orientable_face)
    flip_local = lab2[np.arange(n)] != ref
    flip_local &= orientable[comp]
    flip = np.zeros(m, bool)
    flip[idx] = flip_local
    component = np.full(m, -1, np.int64)
    component[idx] = comp
    return flip, component, orientable


def orient(
    vertices: np.ndarray, faces: np.ndarray, areas: np.ndarray | None = None, group: np.ndarray | None = None
) -> np.ndarray:
    """Per-face flip mask (m,) bool making faces consistent and outward.

    vertices (n, 3) float64 local coordinates, faces (m, 3) int64, areas (m,) the
    faces' areas (computed when None). ``group`` (m,) int64, non-decreasing: several
    buildings back to back (no vertex shared between groups), each oriented about its
    own centroid, as one call per building would (``orient_meshes``).
    """
    m = len(faces)
    if m == 0:
        return np.zeros(0, bool)
    rep = duplicate_groups(faces)
    active = rep == np.arange(m)
    flip, comp, orientable = consistent_flips(faces, active)
    f = flipped_faces(faces, flip)
    cross = face_cross(vertices, f)  # 2 * area * normal
    v0 = vertices[f[:, 0]]
    area = 0.5 * np.linalg.norm(cross, axis=1) if areas is None else areas
    cent = vertices[f].mean(axis=1)
    if group is None:
        g = (cent * area[:, None]).sum(axis=0) / max(area.sum(), 1e-300)
    else:  # each face's building centroid
        at = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
        wsum = (
            np.add.reduceat(cent * area[:, None], at, axis=0) / np.maximum(np.add.reduceat(area, at), 1e-300)[:, None]
        )
        g = np.repeat(wsum, np.diff(np.r_[at, m]), axis=0)
    ncomp = len(orientable)
    # per-face decision unit: the component when orientable, else the face itself
    unit = np.where(active & (comp >= 0), comp, -1)
    bad = np.flatnonzero(active & ~orientable[np.maximum(comp, 0)])
    unit[bad] = ncomp + np.arange(len(bad))
    nunits = ncomp + len(bad)
    act = np.flatnonzero(active)
    u = unit[act]
    g = g[act] if g.ndim == 2 else g
    vol = np.bincount(u, np.einsum("ij,ij->i", v0[act] - g, cross[act]) / 6.0, nunits)
    closed = _closed_units(f[act], u, nunits)
    outward = np.bincount(u, np.einsum("ij,ij->i", cent[act] - g, cross[act]), nunits)
    score = np.where(closed, vol, outward)
    unit_flip = score < 0
    flip[act] ^= unit_flip[u]
    # duplicates copy their representative: same final orientation as it
    f_final = flipped_faces(faces, flip)
    dup = np.flatnonzero(~active)
    if len(dup):
        r = rep[dup]
        n_rep = face_cross(vertices, f_final[r])
        n_dup = face_cross(vertices, faces[dup])
        flip[dup] = np.einsum("ij,ij->i", n_rep, n_dup) < 0
    return flip


def orient_meshes(meshes) -> None:
    """Cache ``face_flip``, the face areas, outward normals, centroids and the face
    adjacency on each BuildingMesh of ``meshes`` from one ``orient`` and one
    ``features.face_adjacency_many`` call (meshes whose caches are filled already
    are left as they are); ``batch`` does this for a chunk's buildings before
    segmenting them one by one (``classify`` and the segmenters read them).

    The meshes go back to back (``features.joined_meshes``), so that the numpy /
    csgraph calls run once for all of them instead of once per building (about 2 ms
    each on a building of a hundred faces, nearly all call overhead). Components
    never span two meshes, and each mesh's open components are judged about its
    own centroid, so every array is that of the mesh alone."""
    from .features import face_adjacency_many
    from .mesh import _frozen

    todo = [m for m in meshes if "face_flip" not in vars(m) and m.n_faces]
    if todo:
        # the group's face geometry in one pass too (each mesh's cached_property slots:
        # the same arrays as computed mesh by mesh): areas, flips, outward normals, centroids
        v, f, _, nf = joined_meshes(todo)
        at = np.cumsum(nf)[:-1]
        c = face_cross(v, f)
        for m, a in zip(todo, np.split(0.5 * np.linalg.norm(c, axis=1), at)):
            vars(m).setdefault("face_areas", _frozen(a))
        flip = orient(v, f, np.concatenate([m.face_areas for m in todo]), np.repeat(np.arange(len(todo)), nf))
        c[flip] *= -1
        n = np.linalg.norm(c, axis=1, keepdims=True)
        normals = np.divide(c, n, out=np.zeros_like(c), where=n > 0)
        for m, fl, nn, cc in zip(todo, np.split(flip, at), np.split(normals, at), np.split(v[f].mean(axis=1), at)):
            vars(m)["face_flip"] = _frozen(fl, bool)
            vars(m).setdefault("outward_normals", _frozen(nn))
            vars(m).setdefault("face_centroids", _frozen(cc))
    todo = [m for m in meshes if "_adjacency" not in vars(m)]
    for m, (pairs, edges) in zip(todo, face_adjacency_many([m.faces for m in todo])):
        vars(m)["_adjacency"] = (_frozen(pairs), _frozen(edges))  # BuildingMesh._adjacency's slot


def _closed_units(f: np.ndarray, unit: np.ndarray, nunits: int) -> np.ndarray:
    """(nunits,) bool: every edge of the unit's faces is shared by exactly two of its faces."""
    edges, eoc = edge_face_incidence(f)
    u3 = np.repeat(unit, 3)
    key = eoc.ravel().astype(np.int64) * nunits + u3
    _, cnt = np.unique(key, return_counts=True)
    k_unique = np.unique(key)
    open_edge = cnt != 2
    is_open = np.zeros(nunits, bool)
    is_open[(k_unique % nunits)[open_edge]] = True
    return ~is_open


def flipped_faces(faces: np.ndarray, flip: np.ndarray) -> np.ndarray:
    """A new (m, 3) int64 array: ``faces`` with the winding of the ``flip`` (m,) bool rows reversed."""
    f = np.array(faces, dtype=np.int64)
    f[flip] = f[flip][:, [0, 2, 1]]
    return f


def oriented_normals(vertices: np.ndarray, faces: np.ndarray, flip: np.ndarray) -> np.ndarray:
    """Unit normals (m, 3) after applying ``flip``."""
    c = face_cross(vertices, faces)
    c[flip] *= -1
    n = np.linalg.norm(c, axis=1, keepdims=True)
    return np.divide(c, n, out=np.zeros_like(c), where=n > 0)
