"""Sharp-vertex hierarchical segmentation (Yoo et al. 2009): each step on hand-made meshes
with known answers, then real data (a CityGML building, a Princeton benchmark mesh)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from scipy.cluster.hierarchy import linkage
from scipy.spatial.distance import squareform

import citymesh_seg as cms
import citymesh_seg.features as features
import citymesh_seg.segment.sharp_marks as sharp_marks
from citymesh_seg import BuildingMesh
from citymesh_seg.features import face_adjacency
from citymesh_seg.segment import SEGMENTERS, Cancelled, get_segmenter
from citymesh_seg.segment.sharp_vertices import (
    Mark,
    SharpVertexHierarchical,
    approximate_convex_patches,
    choose_n_clusters,
    convex_edges,
    curvature_unit,
    cut_tree,
    geodesic_distances,
    medoids,
    merge_curve,
    nearest_member_distances,
    sharp_priorities,
    vertex_graph,
    vertex_marks,
)
from tests.segment.shapes import block, grid, mesh_from_quads, voxel_quads, voxels

FZK = "citygml/fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml"

E, P, H, LID, B = (
    int(Mark.EXTREME),
    int(Mark.IN_POCKET_FACE),
    int(Mark.IN_HULL_FACE),
    int(Mark.IN_LID_FACE),
    int(Mark.IN_BOUNDARY_EDGE),
)


# ------------------------------------------------------------------ shapes
def bar_quads(x0, x1, center, rings=9, half=0.5, bulge=0.5) -> np.ndarray:
    """A square tube along x whose half-width swells from ``half`` at the ends to
    ``half + bulge`` in the middle (planar trapezoid sides, convex along its length)."""
    cy, cz = center
    r = half + bulge * np.sin(np.pi * np.linspace(0, 1, rings))
    corner = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    R = np.array(
        [[[x, cy + ri * c[0], cz + ri * c[1]] for c in corner] for x, ri in zip(np.linspace(x0, x1, rings), r)]
    )
    return np.array(
        [[R[i, j], R[i, (j + 1) % 4], R[i + 1, (j + 1) % 4], R[i + 1, j]] for i in range(rings - 1) for j in range(4)]
    )


def dumbbell(L=6.0, n=3, rings=9) -> BuildingMesh:
    """Two n-voxel cubes, [0, n]³ and [n + L, 2n + L] × [0, n]², joined by a swelling bar
    from the centre cell of one facing side to the other's; watertight, outward."""
    c = n / 2

    def without_centre(q, x):
        ctr = q.mean(axis=1)
        hole = (np.abs(ctr[:, 0] - x) < 1e-9) & (np.abs(ctr[:, 1] - c) < 1e-9) & (np.abs(ctr[:, 2] - c) < 1e-9)
        return q[~hole]

    cube = voxel_quads(block(n, n, n))
    qa = without_centre(cube, n)
    qb = without_centre(cube, 0) + [n + L, 0, 0]
    return mesh_from_quads(np.concatenate([qa, bar_quads(n, n + L, (c, c), rings), qb]), "dumbbell")


def cube12() -> BuildingMesh:
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    f = np.array(
        [
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [1, 2, 6],
            [1, 6, 5],
            [2, 3, 7],
            [2, 7, 6],
            [3, 0, 4],
            [3, 4, 7],
        ]
    )
    return BuildingMesh("cube", v, f)


def marks_of(mesh, tolerance_angle=10.0):
    v, f = mesh.vertices, mesh.faces
    pairs, shared = face_adjacency(f)
    acp = approximate_convex_patches(len(f), pairs, convex_edges(v, f, pairs, shared, tolerance_angle))
    marks, on_hull = vertex_marks(v, f, acp)
    return acp, marks, on_hull


def vertex_at(mesh, p) -> int:
    i = np.flatnonzero(np.all(np.isclose(mesh.vertices, p), axis=1))
    assert len(i) == 1, f"no single vertex at {p}"
    return int(i[0])


def signed_volume(mesh) -> float:
    v, f = mesh.vertices, mesh.faces
    return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6)


@pytest.fixture(scope="module")
def fzk(data_dir):
    return next(iter(cms.read(data_dir / FZK)))


@pytest.fixture(scope="module")
def human(data_dir):
    return next(iter(cms.read(data_dir / "psb/off/1.off")))


# ------------------------------------------------------------- registry / params
def test_registered():
    assert SEGMENTERS["sharp-vertex"] is SharpVertexHierarchical
    seg = get_segmenter("sharp-vertex", n_segments=4)
    assert isinstance(seg, SharpVertexHierarchical) and seg.n_segments == 4
    assert seg.get_params() == {
        "n_segments": 4,
        "tolerance_angle": 20.0,
        "w1": 0.4,
        "w2": 0.6,
        "linkage": "average",
        "curvature": "mean",
        "curvature_scale": 0.95,
        "assignment": "nearest",
        "n_clusters_rule": "jump",
        "preset": "paper",
        "normal_angle_weight": 3.0,
    }


@pytest.mark.parametrize(
    "params",
    [
        {"n_segments": 0},
        {"n_segments": 2.5},
        {"n_segments": True},
        {"tolerance_angle": -1},
        {"tolerance_angle": 180},
        {"w1": -0.1},
        {"w1": 0, "w2": 0},
        {"linkage": "ward"},
        {"curvature": "gauss"},
        {"assignment": "medoid"},
        {"curvature_scale": 0},
        {"curvature_scale": 1.5},
        {"curvature_scale": True},
        {"curvature_scale": "p95"},
        {"n_clusters_rule": "elbow"},
    ],
)
def test_bad_params(params):
    with pytest.raises(ValueError):
        SharpVertexHierarchical(**params).fit(cube12())


# ----------------------------------------------------------- 1-2. convex edges, ACPs
def test_convex_edges_and_tolerance():
    # an L-shaped block: 1 concave crease (its 2 triangle pairs per unit length), rest convex or flat
    m = voxels(block(2, 2, 1, minus={(1, 1, 0)}), "L")
    pairs, shared = face_adjacency(m.faces)
    convex = convex_edges(m.vertices, m.faces, pairs, shared, 10.0)
    concave_pairs = pairs[~convex]
    # the only concave edge is the inner vertical crease x = y = 1
    crease = shared[~convex]
    assert len(crease) == 1
    np.testing.assert_allclose(m.vertices[crease[0]][:, :2], [[1, 1], [1, 1]])
    n = m.face_normals[concave_pairs[0]]
    assert abs(n[0] @ n[1]) < 1e-12  # 90° between the two walls
    # a tolerance above the crease's 90° makes it convex
    assert convex_edges(m.vertices, m.faces, pairs, shared, 91.0).all()


def test_slight_concavity_within_tolerance():
    # a square roof made of 4 triangles whose centre is pushed down by 5°: concave edges of ~7°
    h = np.tan(np.radians(5)) * 0.5
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, -h]])
    f = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    pairs, shared = face_adjacency(f)
    assert not convex_edges(v, f, pairs, shared, 0.0).any()
    assert convex_edges(v, f, pairs, shared, 10.0).all()
    assert len(np.unique(approximate_convex_patches(4, pairs, convex_edges(v, f, pairs, shared, 10.0)))) == 1
    assert len(np.unique(approximate_convex_patches(4, pairs, convex_edges(v, f, pairs, shared, 0.0)))) == 4


# --------------------------------------------------------------------- 3-4. marks
@pytest.mark.parametrize("mesh", [cube12(), voxels(block(2, 2, 2), "cube8")], ids=["12 faces", "2x2x2 grid"])
def test_cube_marks(mesh):
    acp, marks, on_hull = marks_of(mesh)
    assert (acp == 0).all()  # one ACP
    assert on_hull.all()  # no pocket
    corner = np.all(np.isin(mesh.vertices, [0.0, mesh.vertices.max()]), axis=1)
    assert corner.sum() == 8
    np.testing.assert_array_equal(marks[corner], E | H)  # 8 extreme vertices, all hull, no lid
    np.testing.assert_array_equal(marks[~corner], H)  # grid points on the faces: hull only
    np.testing.assert_array_equal(sharp_priorities(marks), np.where(corner, 2, 0))


def test_corner_notch_marks():
    """[0, 2]³ minus the corner cube [1, 2]³: the notch's three inner faces are the pocket;
    the lid is the triangle (2,2,1) (2,1,2) (1,2,2) and three triangles in the cube's faces."""
    m = voxels(block(2, 2, 2, minus={(1, 1, 1)}), "notch")
    acp, marks, on_hull = marks_of(m)
    assert (acp == 0).all()
    pocket = m.face_centroids[~on_hull]
    assert len(pocket) == 6  # 3 inner faces, 2 triangles each
    assert (np.isclose(pocket, 1.0).sum(axis=1) == 1).all() and (pocket >= 1 - 1e-12).all()
    expect = {
        (1, 1, 1): P,  # inner corner: inside the hull
        (2, 1, 1): P | H | LID,
        (1, 2, 1): P | H | LID,
        (1, 1, 2): P | H | LID,  # on a hull face, next to the lid
        (2, 2, 1): E | P | H | LID,
        (2, 1, 2): E | P | H | LID,
        (1, 2, 2): E | P | H | LID,  # extreme, lid corners
    }
    for p, mk in expect.items():
        assert marks[vertex_at(m, p)] == mk, p
    prio = sharp_priorities(marks)
    for p in [(2, 2, 1), (2, 1, 2), (1, 2, 2)]:
        assert prio[vertex_at(m, p)] == 3
    for p in [(0, 0, 0), (2, 0, 0), (0, 2, 0), (0, 0, 2), (2, 2, 0), (2, 0, 2), (0, 2, 2)]:
        assert marks[vertex_at(m, p)] == E | H and prio[vertex_at(m, p)] == 2
    assert (prio > 0).sum() == 10
    assert not (marks & B).any()  # closed, one ACP: no boundary


def test_pit_marks():
    """[0, 3]² × [0, 2] minus the cell [1, 2]² × [1, 2]: a pit in the top face. Its walls are the
    pocket, its opening the lid; its floor meets the walls at concave edges: an ACP of its own."""
    m = voxels(block(3, 3, 2, minus={(1, 1, 1)}), "pit")
    acp, marks, on_hull = marks_of(m)
    floor = np.isclose(m.face_centroids[:, 2], 1.0) & (np.abs(m.face_centroids[:, :2] - 1.5) < 0.5).all(axis=1)
    assert floor.sum() == 2 and len(np.unique(acp[floor])) == 1 and len(np.unique(acp)) == 2
    walls = ~on_hull
    assert walls.sum() == 8 and not (walls & floor).any()
    for x in (1, 2):
        for y in (1, 2):
            assert marks[vertex_at(m, (x, y, 2))] == P | H | LID  # rim: on the top face, not extreme
            assert marks[vertex_at(m, (x, y, 1))] == E | B  # floor corners: boundary of the floor ACP
    prio = sharp_priorities(marks)
    corner = (
        np.all(np.isin(m.vertices, [0.0, 3.0]) | np.isin(m.vertices[:, [2]], [2.0]), axis=1)
        & np.isin(m.vertices[:, 0], [0, 3])
        & np.isin(m.vertices[:, 1], [0, 3])
    )
    assert corner.sum() == 8
    np.testing.assert_array_equal(prio, np.where(corner, 2, 0))


def test_flat_patch_2d_hull():
    """An L-shaped flat patch (open, its own ACP): qhull in 3-d fails, the 2-d hull is used.
    The outer corners are extreme; the lid is the triangle (2, 1), (1, 1), (1, 2) that fills
    the L's notch up to its hull."""
    v = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0], [1, 2, 0], [0, 2, 0], [1, 0, 0], [0, 1, 0]], float)
    f = np.array([[0, 6, 3], [0, 3, 7], [6, 1, 2], [6, 2, 3], [7, 3, 4], [7, 4, 5]])
    acp = np.zeros(len(f), np.int64)
    marks, on_hull = vertex_marks(v, f, acp)
    assert on_hull.all()
    ext = np.flatnonzero(marks & E)
    np.testing.assert_array_equal(ext, [0, 1, 2, 4, 5])  # (1, 1) is the reflex corner
    # every vertex is on the patch's open boundary, so none carries hull / lid tags ...
    np.testing.assert_array_equal(marks, np.where(np.isin(np.arange(8), ext), E | B, B))
    # ... but the hull helper itself finds the lid
    ex, oh, lid = sharp_marks._hull_2d(v, f, sharp_marks._corner_angles(v, f), np.eye(3)[:, :2])
    np.testing.assert_array_equal(np.flatnonzero(ex), [0, 1, 2, 4, 5])
    np.testing.assert_array_equal(np.flatnonzero(lid), [2, 3, 4])


def test_priorities_table2():
    mk = np.array([E | LID, E | H, E | H | LID, E | B, E | H | B, H, LID, P, 0, E | P | LID], np.uint8)
    np.testing.assert_array_equal(sharp_priorities(mk), [1, 2, 3, 0, 0, 0, 0, 0, 0, 1])


# ----------------------------------------------------------------- 8. eq. 4
def test_nearest_member_distances_brute_force():
    """Eq. 4 to the nearest member of each cluster, chunked and reduced, equals the brute force."""
    v, f, _ = grid(9, 7, h=0.5)
    v = v + np.c_[np.zeros((len(v), 2)), 0.1 * np.sin(v[:, 0])]  # not flat: curvature varies
    g = vertex_graph(v, f)
    rng = np.random.default_rng(5)
    members = rng.choice(len(v), 12, replace=False)
    labels = np.r_[np.arange(4), rng.integers(0, 4, 8)]
    C = rng.normal(size=len(v))
    D = geodesic_distances(g, members)  # (12, n)
    brute = np.stack(
        [(0.4 * D[labels == c] + 0.6 * abs(C[None] - C[members[labels == c], None])).min(0) for c in range(4)]
    )
    old = features.DIJKSTRA_CHUNK_ELEMENTS
    try:
        for chunk in (old, 3 * len(v), 1):  # one block, several, one row each
            features.DIJKSTRA_CHUNK_ELEMENTS = chunk
            got = nearest_member_distances(g, members, labels, 4, C, 0.4, 0.6)
            np.testing.assert_allclose(got, brute, rtol=1e-12, atol=1e-12)
    finally:
        features.DIJKSTRA_CHUNK_ELEMENTS = old
    # a second shell without members: Euclidean distances stand in
    v2 = np.r_[v, v + [20, 0, 0]]
    f2 = np.r_[f, f + len(v)]
    C2 = np.r_[C, C]
    got = nearest_member_distances(vertex_graph(v2, f2), members, labels, 4, C2, 0.4, 0.6, v2)
    far = len(v) + 7
    e = 0.4 * np.linalg.norm(v2[members] - v2[far], axis=1) + 0.6 * abs(C2[far] - C2[members])
    np.testing.assert_allclose(got[:, far], [e[labels == c].min() for c in range(4)])
    assert np.isfinite(got).all()


def test_curvature_unit():
    C = np.r_[np.linspace(-1.0, 1.0, 101), 50.0, -80.0]  # two spikes at creases
    assert curvature_unit(C, 0.95) == pytest.approx(np.quantile(abs(C), 0.95))
    assert curvature_unit(C, 1.0) == 80.0
    assert curvature_unit(C, None) == 1.0
    assert curvature_unit(np.zeros(10), 0.95) == 1.0  # flat: no scaling
    assert curvature_unit(np.array([np.nan, np.inf, 2.0]), 0.5) == 2.0
    # the fitted unit makes eq. 4 scale-free: the same for a mesh in mm and in m
    m = dumbbell(L=6.0)
    a = SharpVertexHierarchical().fit(m)
    b = SharpVertexHierarchical().fit(BuildingMesh("mm", m.vertices * 1000.0, m.faces))
    assert a.curvature_unit_ == pytest.approx(b.curvature_unit_, rel=1e-9) and a.curvature_unit_ > 0


# ------------------------------------------------------------ 6-7. clustering, G(h)
def test_merge_curve_by_hand():
    """Leaves on a line at 0, 1, 3, 10, 12.6 (distance |x - y|), average linkage:
    {0,1} at 1, {0,1,3} at 2.5, {10,12.6} at 2.6, all.
    Medoids: h=4 → 0 (tie → smallest index), 3, 10, 12.6; h=3 → 1, 10, 12.6; h=2 → 1, 10."""
    x = np.array([0.0, 1.0, 3.0, 10.0, 12.6])
    D = np.abs(x[:, None] - x[None, :])
    Z = linkage(squareform(D), method="average")
    G = merge_curve(D, Z)
    np.testing.assert_allclose(G[2:], [9.0, 2.6, 2.6, 1.0])
    assert np.isnan(G[:2]).all()
    assert choose_n_clusters(G) == 2  # jumps: h=2: 6.4, h=3: 0, h=4: 1.6
    np.testing.assert_array_equal(cut_tree(Z, 5, 2), [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(cut_tree(Z, 5, 3), [0, 0, 0, 1, 2])
    np.testing.assert_array_equal(medoids(D, cut_tree(Z, 5, 3), 3), [1, 3, 4])


def test_choose_n_clusters_rule():
    nan = np.nan
    # G[h] for h = 0..7: the largest increase G(h) - G(h+1) is from h=4 to h=3 (3.8)
    assert choose_n_clusters(np.array([nan, nan, 5.0, 4.8, 1.0, 0.9, 0.5, 0.1])) == 3
    # ties: the largest h (the first met while merging)
    assert choose_n_clusters(np.array([nan, nan, 3.0, 2.0, 1.0])) == 3
    assert choose_n_clusters(np.array([nan, nan, 1.0, 1.0, 1.0, 1.0])) == 4
    # a decreasing step is not an increase
    assert choose_n_clusters(np.array([nan, nan, 1.0, 4.0, 0.5])) == 3
    assert choose_n_clusters(np.array([nan, nan, 2.0])) == 2
    assert choose_n_clusters(np.array([nan, nan])) == 1
    assert choose_n_clusters(np.array([nan, nan, 5.0, 4.0, 1.0]), "jump") == 3
    with pytest.raises(ValueError):
        choose_n_clusters(np.array([nan, nan, 5.0, 4.0, 1.0]), "elbow")


def test_choose_n_clusters_knee():
    nan = np.nan
    # G(2..8) = 10, 5, 1, .9, .8, .7, .6: scaled, the chord from h=2 to h=8 is y = 1 - x and the
    # curve is farthest below it at h=4 (0.624, against 0.408 at h=3 and 0.468 at h=5)
    G = np.array([nan, nan, 10.0, 5.0, 1.0, 0.9, 0.8, 0.7, 0.6])
    assert choose_n_clusters(G, "knee") == 4
    assert choose_n_clusters(G, "jump") == 2
    # the chord runs between the end points, whatever G's extremes: a rise at the far end
    G2 = np.array([nan, nan, 10.0, 5.0, 1.0, 0.9, 0.8, 0.7, 2.0])
    x = np.arange(7) / 6.0
    y = (G2[2:] - 0.7) / 9.3
    below = y[0] + (y[-1] - y[0]) * x - y
    assert choose_n_clusters(G2, "knee") == int(np.argmax(below)) + 2 == 4
    # nothing below the chord (concave or straight) or constant: the jump decides
    assert choose_n_clusters(np.array([nan, nan, 3.0, 2.0, 1.0]), "knee") == 3
    assert choose_n_clusters(np.array([nan, nan, 1.0, 1.0, 1.0, 1.0]), "knee") == 4
    assert choose_n_clusters(np.array([nan, nan, 2.0]), "knee") == 2


def test_merge_curve_against_brute_force():
    rng = np.random.default_rng(3)
    X = rng.random((40, 3))
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    Z = linkage(squareform(D, checks=False), method="average")
    G = merge_curve(D, Z)
    for h in range(2, 41):
        lab = cut_tree(Z, 40, h)
        med = medoids(D, lab, h)
        sub = D[np.ix_(med, med)] + np.diag(np.full(h, np.inf))
        assert G[h] == pytest.approx(sub.min(), rel=1e-12), h


# ----------------------------------------------------------------- whole method
def test_dumbbell_three_parts():
    """Two cubes joined by a bar, raw coordinates: the G rule finds 3 clusters, one per part."""
    m = dumbbell(L=6.0)
    assert signed_volume(m) > 0 and len(face_adjacency(m.faces)[0]) * 2 == 3 * m.n_faces  # closed, outward
    seg = SharpVertexHierarchical().fit(m)
    assert seg.n_clusters_auto_ == 3 and seg.n_segments_ == 3
    # the knee reading stops where G stops being flat: with eq. 1 as printed (λ = 0) both
    # cubes and four pieces of the bar; the preset's λ = 3 lengthens the paths across the
    # bar's bends, and the knee then keeps two pieces of it
    assert SharpVertexHierarchical(n_clusters_rule="knee", normal_angle_weight=0).fit(m).n_clusters_auto_ == 6
    assert SharpVertexHierarchical(n_clusters_rule="knee").fit(m).n_clusters_auto_ == 4
    # the jump finds the three parts for every λ from eq. 1 as printed up to above the preset's
    assert [SharpVertexHierarchical(normal_angle_weight=lam).fit(m).n_clusters_auto_ for lam in (0, 1, 2, 4)] == [3] * 4
    assert len(np.unique(seg.acp_)) == 3
    x = m.vertices[:, 0]
    sharp = seg.sharp_
    parts = [x[sharp] <= 3 + 1e-9, (x[sharp] > 3 + 1e-9) & (x[sharp] < 9 - 1e-9), x[sharp] >= 9 - 1e-9]
    assert [p.sum() for p in parts] == [8, 28, 8]  # cube corners; the bar's 7 inner rings
    lab = [np.unique(seg.vertex_labels_[sharp[p]]) for p in parts]
    assert all(len(lb) == 1 for lb in lab) and len({int(lb[0]) for lb in lab}) == 3
    # faces: every part is one cluster but for the faces at the joints, in the preset (eq. 4 to
    # the nearest sharp vertex of each cluster) and with the curvature summed along paths
    cx = m.face_centroids[:, 0]
    fparts = [cx < 3, (cx > 3) & (cx < 9), cx > 9]
    end_ring = np.isclose(x, 3) | np.isclose(x, 9)
    joint = end_ring[m.faces].any(axis=1) & fparts[1]
    for seg_ in (seg, SharpVertexHierarchical(assignment="path").fit(m)):
        assert seg_.n_segments_ == 3
        for p in fparts:
            assert len(np.unique(seg_.labels_[p & ~joint])) == 1
        assert len({int(seg_.labels_[p & ~joint][0]) for p in fparts}) == 3
    # eq. 4 to each cluster's medoid with raw curvature lets the curvature term pull cube faces
    # to the bar (the module docstring: why the preset reads eq. 4 to the nearest member)
    cen = SharpVertexHierarchical(assignment="centroid", curvature_scale=None).fit(m)
    bar = np.bincount(cen.labels_[fparts[1] & ~joint]).argmax()
    assert (cen.labels_[fparts[0]] == bar).any() and (cen.labels_[fparts[2]] == bar).any()
    maj = [np.bincount(cen.labels_[p]).argmax() for p in fparts]
    assert len(set(maj)) == 3


def test_scale_and_translation_invariant():
    m = dumbbell(L=6.0)
    moved = BuildingMesh("moved", m.vertices * 1000.0 + [3.5e5, 5.6e6, 40.0], m.faces)
    a = SharpVertexHierarchical().fit_predict(m)
    b = SharpVertexHierarchical().fit_predict(moved)
    np.testing.assert_array_equal(a, b)


def test_flipped_faces_do_not_matter():
    m = dumbbell(L=6.0)
    f = np.array(m.faces)
    f[::3] = f[::3][:, [0, 2, 1]]
    a = SharpVertexHierarchical().fit_predict(m)
    b = SharpVertexHierarchical().fit_predict(BuildingMesh("flipped", m.vertices, f))
    np.testing.assert_array_equal(a, b)


def test_deterministic(human):
    a = SharpVertexHierarchical(n_segments=6).fit(human)
    b = SharpVertexHierarchical(n_segments=6).fit(human)
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.centroids_, b.centroids_)
    np.testing.assert_array_equal(a.merge_curve_, b.merge_curve_)


def test_n_segments_given():
    m = dumbbell(L=6.0)
    for k in (1, 2, 5):
        seg = SharpVertexHierarchical(n_segments=k).fit(m)
        assert seg.n_segments_ == k and len(seg.centroids_) == k
        assert seg.n_clusters_auto_ == 3


def test_n_segments_above_sharp_count_warns(caplog):
    with caplog.at_level(logging.WARNING):
        seg = SharpVertexHierarchical(n_segments=20).fit(cube12())
    assert seg.n_segments_ <= 8 and len(seg.centroids_) == 8
    assert "exceeds the 8 sharp vertices" in caplog.text and "building cube" in caplog.text


def test_no_sharp_vertex_is_one_segment(caplog):
    v, f, _ = grid(3, 3)  # flat open patch: every extreme point on its boundary
    with caplog.at_level(logging.WARNING):
        labels = SharpVertexHierarchical().fit_predict(BuildingMesh("flat", v, f))
    assert (labels == 0).all() and "no sharp vertex" in caplog.text


def test_two_shells():
    """Two disjoint cubes: geodesic distance across shells is Euclidean; k=2 separates them."""
    a = voxel_quads(block(2, 2, 2))
    m = mesh_from_quads(np.concatenate([a, a + [5, 0, 0]]), "two")
    labels = SharpVertexHierarchical(n_segments=2).fit_predict(m)
    left = m.face_centroids[:, 0] < 3
    assert len(np.unique(labels[left])) == 1 and len(np.unique(labels[~left])) == 1
    assert labels[left][0] != labels[~left][0]


def test_progress_and_cancel():
    m = dumbbell(L=6.0)
    seen = []
    SharpVertexHierarchical().fit(m, progress=lambda fr, msg: seen.append((fr, msg)))
    fr = [s[0] for s in seen]
    assert fr == sorted(fr) and fr[-1] == 1.0 and len(seen) >= 8
    for stop in ("patches", "geodesics", "clusters", "vertices assigned"):
        with pytest.raises(Cancelled):
            SharpVertexHierarchical().fit(m, progress=lambda fr, msg, stop=stop: stop not in msg)


# ------------------------------------------------------------------- real data
def test_fzk_house(fzk):
    """The FZK-Haus (a gabled box, 10 vertices, 16 triangles) is convex: one ACP, every vertex
    extreme and on hull faces only (priority 2); with 2 clusters the two gable ends part."""
    seg = SharpVertexHierarchical(n_segments=2).fit(fzk)
    assert (seg.acp_ == 0).all()
    np.testing.assert_array_equal(seg.marks_, E | H)
    np.testing.assert_array_equal(seg.priority_, 2)
    x = fzk.vertices[:, 0]
    end = x > x.mean()  # the two gable ends: x = 0 and x = 12 m
    assert set(np.unique(x[~end])) == {x.min()} and set(np.unique(x[end])) == {x.max()}
    assert len(np.unique(seg.vertex_labels_[end])) == 1 and len(np.unique(seg.vertex_labels_[~end])) == 1
    assert seg.vertex_labels_[end][0] != seg.vertex_labels_[~end][0]
    # every face takes the side of the majority of its corners
    side = end[fzk.faces].sum(axis=1) >= 2
    assert len(np.unique(seg.labels_[side])) == 1 and len(np.unique(seg.labels_[~side])) == 1
    # the gable walls are whole
    gable0 = (~end)[fzk.faces].all(axis=1)
    assert gable0.sum() == 3 and (seg.labels_[gable0] == seg.labels_[~side][0]).all()


def test_human_benchmark(data_dir, human):
    """Princeton benchmark mesh 1 (a human, 9408 faces): the marks are consistent, the
    sharp vertices are 5-20 % of the vertices as in the paper's Table 3, and with the
    number of segments of the first human segmentation the Rand Index error is low."""
    from citymesh_seg.evaluate import psb_rand_index
    from citymesh_seg.io.segfile import read_seg

    segs = sorted((data_dir / "psb/seg/1").glob("*.seg"))
    k = len(np.unique(read_seg(data_dir / "psb/seg/1/1_0.seg")))
    seg = SharpVertexHierarchical(n_segments=k).fit(human)
    mk, prio = seg.marks_, seg.priority_
    inner_ext = ((mk & E) > 0) & ((mk & B) == 0)
    assert (((mk & (H | LID)) > 0) | ~inner_ext).all()  # an extreme inner vertex is on hull or lid faces
    assert ((prio > 0) == inner_ext).all()
    assert 0.05 < (prio > 0).mean() < 0.2
    assert (prio == 1).sum() > 0 and seg.n_segments_ == k
    assert psb_rand_index(seg.labels_, segs) < 0.2


def test_building_preset_cuts_along_creases(data_dir):
    """preset="building": the paper's segments cut along the creases. Every segment lies
    in one planar region and in one paper segment, and with the per-segment vote the area
    accuracy on NRW and Berlin buildings (truth stripped) is ≥ 0.98, where the paper's
    vertex clusters, spread over both sides of every eave, stay below 0.9."""
    from citymesh_seg.pipeline import segment_mesh
    from citymesh_seg.segment.planar import PlanarRegions

    main = ("RoofSurface", "WallSurface", "GroundSurface")
    got = {"paper": [0.0, 0.0], "building": [0.0, 0.0]}
    for f in ("citygml/nrw/LoD2_32_280_5657_1_NW.gml", "citygml/berlin/berlin_open_data_sample_data.citygml"):
        for m in [m for m in cms.read(data_dir / f) if m.truth is not None][:20]:
            known = np.isin(m.truth, main)
            labels = {}
            for preset in got:
                seg = segment_mesh(m.without_truth(), "sharp-vertex", per="segment", preset=preset)
                labels[preset] = seg.labels
                got[preset][0] += float(m.face_areas[known & (seg.classes == m.truth)].sum())
                got[preset][1] += float(m.face_areas[known].sum())
            regions = PlanarRegions().fit(m).labels_
            for s in np.unique(labels["building"]):
                inside = labels["building"] == s
                assert len(np.unique(regions[inside])) == 1
                assert len(np.unique(labels["paper"][inside])) == 1
    acc = {p: ok / tot for p, (ok, tot) in got.items()}
    assert acc["building"] >= 0.98 and acc["paper"] < 0.9


def test_normal_angle_weight_lengthens_edges_across_bends():
    """normal_angle_weight λ (§3.2's metric "composed of the geodesic distance and the angle
    between the normal vectors"): 0 is eq. 1 (edge lengths); λ > 0 multiplies each edge by
    1 + λ·θ/π, so an edge between vertices of equal normal (inside a face of a box) keeps
    its length and an edge along a box's bend is longer, never more than 1 + λ times."""
    from citymesh_seg.features import edge_face_incidence
    from citymesh_seg.normalize import normalize
    from citymesh_seg.orient import flipped_faces

    m = mesh_from_quads(voxel_quads(block(3, 3, 3)), "box")
    n, _ = normalize(m, with_orientation=True)
    v, f = n.vertices, flipped_faces(n.faces, n.face_flip)
    edges, _ = edge_face_incidence(f, len(v))
    plain = vertex_graph(v, f, edges)
    assert abs(SharpVertexHierarchical(normal_angle_weight=0.0)._graph(v, f, edges) - plain).max() == 0
    bent = SharpVertexHierarchical(normal_angle_weight=4.0)._graph(v, f, edges)
    a, b = edges[:, 0], edges[:, 1]
    ratio = np.asarray(bent[a, b]).ravel() / np.asarray(plain[a, b]).ravel()
    assert ratio.min() == pytest.approx(1.0) and 1.5 < ratio.max() <= 5.0
    # inside the sides of the box (normals equal) the lengths are kept
    flat = np.isclose(ratio, 1.0)
    assert flat.sum() > len(edges) / 4


def test_normal_angle_weight_keeps_scale_and_translation_invariance():
    """The weights are rounded to 1e-9 of the normalized radius: a moved, scaled copy of
    the (tie-heavy) dumbbell gets the same labels with λ = 20 too."""
    m = dumbbell(L=6.0)
    moved = BuildingMesh("moved", m.vertices * 1000.0 + [3.5e5, 5.6e6, 40.0], m.faces)
    a = SharpVertexHierarchical(normal_angle_weight=20.0).fit_predict(m)
    b = SharpVertexHierarchical(normal_angle_weight=20.0).fit_predict(moved)
    np.testing.assert_array_equal(a, b)
