"""Normal-cycle principal curvatures on shapes with known curvature."""

from __future__ import annotations

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.curvature import face_curvatures, vertex_curvatures


# ------------------------------------------------------------ test shapes
def icosphere(level: int = 4, r: float = 1.0, center=(0.0, 0.0, 0.0)):
    """Subdivided icosahedron on a sphere of radius r: (vertices, faces), outward winding."""
    t = (1 + 5**0.5) / 2
    v = np.array(
        [
            [-1, t, 0],
            [1, t, 0],
            [-1, -t, 0],
            [1, -t, 0],
            [0, -1, t],
            [0, 1, t],
            [0, -1, -t],
            [0, 1, -t],
            [t, 0, -1],
            [t, 0, 1],
            [-t, 0, -1],
            [-t, 0, 1],
        ],
        float,
    )
    f = np.array(
        [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ]
    )
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(level):
        e = np.sort(np.r_[f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1)
        uniq, inv = np.unique(e, axis=0, return_inverse=True)
        mid = v[uniq].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        k = len(f)
        m01, m12, m20 = (inv.ravel()[i * k : (i + 1) * k] + len(v) for i in range(3))
        v = np.r_[v, mid]
        f = np.r_[np.c_[f[:, 0], m01, m20], np.c_[f[:, 1], m12, m01], np.c_[f[:, 2], m20, m12], np.c_[m01, m12, m20]]
    return v * r + np.asarray(center, float), f


def cylinder(r: float = 1.0, n: int = 64, rows: int = 20, height: float | None = None, inward=False):
    """Open cylinder around z, n segments around, rows of quads split in two: (vertices, faces).

    ``inward``: faces wound so that the normals point to the axis (the inside of a
    pipe seen from within: concave)."""
    height = 2 * np.pi * r * rows / n if height is None else height  # square-ish quads
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.linspace(0, height, rows + 1)
    v = np.stack([np.tile(r * np.cos(t), rows + 1), np.tile(r * np.sin(t), rows + 1), np.repeat(z, n)], axis=1)
    i = np.arange(n)
    j = (i + 1) % n
    row = np.arange(rows)[:, None] * n
    a, b, c, d = (row + i).ravel(), (row + j).ravel(), (row + n + j).ravel(), (row + n + i).ravel()
    f = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    if inward:
        f = f[:, ::-1]
    return v, f


def plane(n: int = 20, jitter: float = 0.0, seed: int = 0):
    """Flat triangulated grid in z = 0 (optionally with in-plane jitter)."""
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0))
    v = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    v[:, :2] += np.random.default_rng(seed).uniform(-jitter, jitter, (len(v), 2))
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return v, np.r_[np.c_[a, b, c], np.c_[a, c, d]]


def voxel_mesh(occupied, h: float = 1.0):
    """Closed surface of a set of voxels (cubes of side h): (vertices, faces), outward winding.

    Each exposed voxel side is a square of two triangles; vertices are shared, so the
    surface is a manifold wherever voxels meet along whole sides.
    """
    occ = np.pad(np.asarray(occupied, bool), 1)
    corners, tris = [], []
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        ea, eb, ec = np.eye(3, dtype=np.int64)[[a, b, c]]
        for sign in (1, -1):
            nb = np.roll(occ, -sign, axis=a)
            p = np.argwhere(occ & ~nb) - 1  # voxel index in the unpadded grid
            q0 = p + (ea if sign > 0 else 0)
            quad = np.stack([q0, q0 + eb, q0 + eb + ec, q0 + ec], axis=1)  # (k, 4, 3)
            if sign < 0:
                quad = quad[:, [0, 3, 2, 1]]
            base = sum(len(x) for x in corners)
            corners.append(quad.reshape(-1, 3))
            i = base + 4 * np.arange(len(p))[:, None]
            tris.append(np.r_[np.c_[i, i + 1, i + 2], np.c_[i, i + 2, i + 3]])
    pts = np.concatenate(corners)
    uniq, inv = np.unique(pts, axis=0, return_inverse=True)
    return uniq * float(h), inv.ravel()[np.concatenate(tris)]


def box(nx=4, ny=3, nz=2, h=0.25):
    """A solid box of nx × ny × nz voxels: (vertices, faces)."""
    return voxel_mesh(np.ones((nx, ny, nz), bool), h)


def l_block(n: int = 4):
    """L-shaped block: [0,2]×[0,1] ∪ [0,1]×[1,2] in x, y, height 1, n voxels per unit.
    Its only concave edge is the vertical line x = y = 1."""
    occ = np.zeros((2 * n, 2 * n, n), bool)
    occ[:, :n] = True
    occ[:n, :] = True
    return voxel_mesh(occ, 1.0 / n)


def dumbbell(n: int = 4, neck: int = 1, neck_len: int = 2):
    """Two cubes of side 1 (n voxels per unit) joined along x by a thin square neck of
    neck × neck voxels and neck_len voxels long: (vertices, faces, x of the neck's middle)."""
    L = 2 * n + neck_len
    occ = np.zeros((L, n, n), bool)
    occ[:n] = True
    occ[n + neck_len :] = True
    lo = (n - neck) // 2
    occ[n : n + neck_len, lo : lo + neck, lo : lo + neck] = True
    return voxel_mesh(occ, 1.0 / n) + ((n + neck_len / 2) / n,)


def interior_vertices(v, f):
    """Vertices not on a boundary edge: (n,) bool."""
    e = np.sort(np.r_[f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1)
    uniq, cnt = np.unique(e, axis=0, return_counts=True)
    out = np.ones(len(v), bool)
    out[uniq[cnt == 1].ravel()] = False
    return out


def away_from_boundary(v, f, rings: int = 2):
    """Vertices more than ``rings`` edges from any boundary vertex."""
    ok = interior_vertices(v, f)
    e = np.r_[f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]
    for _ in range(rings):
        bad = ~ok
        nb = bad[e[:, 0]] | bad[e[:, 1]]
        ok[e[nb].ravel()] = False
    return ok


# ------------------------------------------------------------------ tests
@pytest.mark.parametrize("r", [1.0, 0.37, 250.0])
def test_sphere_both_curvatures_are_one_over_r(r):
    v, f = icosphere(4, r)
    kmin, kmax, dmin, dmax = vertex_curvatures(v, f)
    assert np.all(kmin <= kmax)
    np.testing.assert_allclose(kmin * r, 1.0, rtol=0.03)
    np.testing.assert_allclose(kmax * r, 1.0, rtol=0.03)
    # directions: unit, tangent, orthogonal
    nrm = v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(np.linalg.norm(dmin, axis=1), 1.0, atol=1e-12)
    assert np.abs(np.einsum("ij,ij->i", dmin, nrm)).max() < 0.05
    assert np.abs(np.einsum("ij,ij->i", dmin, dmax)).max() < 1e-12
    fkmin, fkmax = face_curvatures(v, f)
    assert fkmin.shape == fkmax.shape == (len(f),)
    np.testing.assert_allclose(fkmin * r, 1.0, rtol=0.03)


def test_cylinder_kmax_is_one_over_r_kmin_zero_along_the_axis():
    r = 2.5
    v, f = cylinder(r, n=64, rows=20)
    kmin, kmax, dmin, dmax = vertex_curvatures(v, f)
    ok = away_from_boundary(v, f, 1)
    assert ok.sum() > 500
    np.testing.assert_allclose(kmax[ok] * r, 1.0, rtol=0.02)
    assert np.abs(kmin[ok] * r).max() < 0.02
    # k_min runs along the axis, k_max around it
    assert np.abs(dmin[ok, 2]).min() > 0.999
    assert np.abs(dmax[ok, 2]).max() < 0.05


def test_plane_has_zero_curvature_even_when_irregular():
    v, f = plane(20, jitter=0.3)
    kmin, kmax, _, _ = vertex_curvatures(v, f)
    assert np.abs(kmin).max() < 1e-12 and np.abs(kmax).max() < 1e-12
    fk = face_curvatures(v, f)
    assert np.abs(fk[0]).max() < 1e-12


def test_inward_cylinder_is_concave_sign_flips():
    """Same cylinder with its normals to the axis (the inside of a pipe, a concave
    fillet): k_min ≈ -1/r, k_max ≈ 0 — the values of the outward one negated and swapped."""
    r = 1.5
    v, f = cylinder(r, inward=True)
    kmin, kmax, dmin, _ = vertex_curvatures(v, f)
    ok = away_from_boundary(v, f, 1)
    np.testing.assert_allclose(kmin[ok] * r, -1.0, rtol=0.02)
    assert np.abs(kmax[ok] * r).max() < 0.02
    assert np.abs(dmin[ok, 2]).max() < 0.05  # the concave direction is around
    out = vertex_curvatures(*cylinder(r))
    np.testing.assert_allclose(kmin, -out[1], atol=1e-12)
    np.testing.assert_allclose(kmax, -out[0], atol=1e-12)


def test_concave_crease_of_a_l_block_is_negative():
    """Box corners are convex (positive k_max), the re-entrant edge of an L is concave."""
    v, f = l_block(n=6)
    kmin, kmax, _, _ = vertex_curvatures(v, f)
    # vertices on the re-entrant edge: x = 1, y = 1 (the inner corner line), away from ends
    on = (np.abs(v[:, 0] - 1) < 1e-9) & (np.abs(v[:, 1] - 1) < 1e-9) & (v[:, 2] > 0.2) & (v[:, 2] < 0.8)
    assert on.sum() >= 3
    assert (kmin[on] < -1.0).all() and (np.abs(kmax[on]) < 1e-9).all()
    outer = (np.abs(v[:, 0] - 2) < 1e-9) & (np.abs(v[:, 1]) < 1e-9) & (v[:, 2] > 0.2) & (v[:, 2] < 0.8)
    assert outer.sum() >= 3
    assert (kmax[outer] > 1.0).all() and (np.abs(kmin[outer]) < 1e-9).all()


def test_curvature_times_radius_is_scale_free():
    v, f = icosphere(3)
    base = vertex_curvatures(v, f)[0]
    for s in (1e-3, 7.0, 1e4):
        np.testing.assert_allclose(vertex_curvatures(v * s + 123.0, f)[0] * s, base, rtol=1e-9)
    # and the normalized mesh of a building gives the same values whatever its size
    m1 = cms.BuildingMesh("a", v * 3.0, f)
    m2 = cms.BuildingMesh("b", v * 300.0 + 5e5, f)
    from citymesh_seg.normalize import normalize

    k1 = face_curvatures(normalize(m1)[0].vertices, f)[0]
    k2 = face_curvatures(normalize(m2)[0].vertices, f)[0]
    np.testing.assert_allclose(k1, k2, rtol=1e-6)


def test_rings_parameter_and_bad_input():
    v, f = icosphere(3)
    k0 = vertex_curvatures(v, f, rings=0)[0]
    k2 = vertex_curvatures(v, f, rings=2)[0]
    np.testing.assert_allclose(k0, 1.0, rtol=0.15)  # valence-5 vertices: own cell is too small
    np.testing.assert_allclose(k2, 1.0, rtol=0.05)
    with pytest.raises(ValueError, match="rings"):
        vertex_curvatures(v, f, rings=-1)
    with pytest.raises(ValueError, match="shape"):
        vertex_curvatures(v[:, :2], f)
    # an unused vertex gets zeros, no NaN
    k = vertex_curvatures(np.r_[v, [[9.0, 9, 9]]], f)
    assert np.isfinite(k[0]).all() and k[0][-1] == 0 and not k[2][-1].any()


def test_real_mesh_curvature_is_finite(data_dir):
    m = next(cms.read(data_dir / "psb/off/1.off"))
    kmin, kmax = face_curvatures(m.vertices, m.faces)
    assert np.isfinite(kmin).all() and np.all(kmin <= kmax)
    # the human model is closed and outward: mean curvature is positive on average
    assert np.average(kmin + kmax, weights=m.face_areas) > 0
