"""K-means++ (kmeanspp-building-models-3dgeoinfo2016 §3.2): each step on hand-made input, then real buildings."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import stats

import citymesh_seg as cms
from citymesh_seg import BuildingMesh
from citymesh_seg.errors import CityMeshError
from citymesh_seg.segment import SEGMENTERS, Cancelled, KMeansPP, available_methods, contiguous_labels, get_segmenter
from citymesh_seg.segment.kmeans import ConvergenceWarning, assign_labels, kmeans_pp, seed_centers, update_centers

FZK = "citygml/fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml"
BERLIN = "citygml/berlin/berlin_open_data_sample_data.citygml"
BERLIN_ID = "BLDG_0003000e00531835"  # 60 faces: 4 roof, 8 wall, 1 ground polygon


# ------------------------------------------------------------------ helpers
def sq_dists(X, C):
    """(n, k) squared distances by direct broadcasting (the reference, no tricks)."""
    return ((np.asarray(X)[:, None, :] - np.asarray(C)[None, :, :]) ** 2).sum(axis=2)


def assert_fixed_point(X, labels, centers, weights=None, tol=1e-12):
    """Each row is (up to rounding) nearest its own centre, and centres are the means of their members."""
    d2 = sq_dists(X, centers)
    own = d2[np.arange(len(X)), labels]
    assert (own <= d2.min(axis=1) + tol).all(), "a row is nearer another centre than its own"
    w = np.ones(len(X)) if weights is None else np.asarray(weights)
    for j in range(len(centers)):
        members = labels == j
        assert members.any(), f"cluster {j} is empty"
        np.testing.assert_allclose(
            centers[j], np.average(X[members], axis=0, weights=w[members]), rtol=1e-12, atol=1e-12
        )


def same_partition(a, b) -> bool:
    """True when labelings a and b are equal up to a renaming of the labels."""
    pairs = np.unique(np.stack([a, b]), axis=1)
    return len(pairs.T) == len(np.unique(a)) == len(np.unique(b))


def blobs(seed=0, n_per=100, sep=10.0, sigma=0.01):
    rng = np.random.default_rng(seed)
    means = np.array([[0, 0, 0], [sep, 0, 0], [0, sep, sep]], float)
    X = np.concatenate([m + sigma * rng.standard_normal((n_per, 3)) for m in means])
    truth = np.repeat(np.arange(3), n_per)
    perm = rng.permutation(len(X))
    return X[perm], truth[perm]


def box_mesh(size=(1.0, 1.0, 1.0), offset=(0.0, 0.0, 0.0), id="box"):
    """Axis-aligned box, 12 outward triangles."""
    sx, sy, sz = size
    v = (
        np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
        * [sx, sy, sz]
        + offset
    )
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
    return BuildingMesh(id, v, f)


@pytest.fixture(scope="module")
def fzk(data_dir):
    return next(iter(cms.read(data_dir / FZK)))


@pytest.fixture(scope="module")
def berlin(data_dir):
    return list(cms.read(data_dir / BERLIN))


# ------------------------------------------------------ Steps 1-4: seeding
# a tiny array with known distances: points on a line at 0, 1, 3, 6 (3-d rows)
LINE = np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0], [6, 0, 0]])


def _seed_pair_counts(seeding, weights=None, draws=6000):
    counts = np.zeros((4, 4))
    for s in range(draws):
        first, second = seed_centers(LINE, 2, seeding=seeding, weights=weights, rng=s)
        counts[first, second] += 1
    return counts


def _expected_pairs(power, weights=None):
    w = np.ones(4) if weights is None else np.asarray(weights, float)
    D = np.abs(LINE[:, None, 0] - LINE[None, :, 0])  # D(g_i, z) for z = first
    p_first = w / w.sum()
    p_second = (w * D**power) / (w * D**power).sum(axis=1, keepdims=True)
    return p_first[:, None] * p_second  # P(first=a, second=b)


@pytest.mark.parametrize("seeding,power", [("paper", 1), ("d2", 2)])
def test_first_centre_uniform_second_proportional_to_D_or_D2(seeding, power):
    draws = 6000
    counts = _seed_pair_counts(seeding, draws=draws)
    # Step 1: the first centre is uniform over the points
    assert stats.chisquare(counts.sum(axis=1), np.full(4, draws / 4)).pvalue > 1e-3
    # Steps 2-3: given the first, the second is drawn with P = D/ΣD ("paper") or D²/ΣD² ("d2")
    exp = _expected_pairs(power) * draws
    cells = exp > 0
    assert (counts[~cells] == 0).all()  # D = 0: never chosen again
    assert stats.chisquare(counts[cells], exp[cells]).pvalue > 1e-3
    # ... and the other rule is clearly rejected: the test can tell D from D²
    other = _expected_pairs(3 - power) * draws
    assert stats.chisquare(counts[cells], other[cells]).pvalue < 1e-6
    # example: first = 0 (at x=0): D = (0, 1, 3, 6), so x=6 is picked 6/10 (paper) or 36/46 (d2)
    row = counts[0] / counts[0].sum()
    assert row[3] == pytest.approx(6 / 10 if power == 1 else 36 / 46, abs=0.05)


def test_area_weighted_seeding_is_proportional_to_area_times_D():
    w = np.array([1.0, 4.0, 1.0, 2.0])
    draws = 6000
    counts = _seed_pair_counts("paper", weights=w, draws=draws)
    assert stats.chisquare(counts.sum(axis=1), w / w.sum() * draws).pvalue > 1e-3
    exp = _expected_pairs(1, w) * draws
    cells = exp > 0
    assert stats.chisquare(counts[cells], exp[cells]).pvalue > 1e-3


def _literal_algorithm_1(X, k, rng, power):
    """Algorithm 1 lines 8-20 / Steps 1-4 transcribed with Python loops (with the 'break' of Step 3)."""
    n = len(X)
    chosen = [int(rng.integers(n))]  # Step 1
    while len(chosen) < k:  # Step 4
        D = []
        for g in X:  # Step 2, Eq. 6
            D.append(min(np.sqrt(((g - X[c]) ** 2).sum()) for c in chosen) ** power)
        V = (1.0 - rng.random()) * sum(D)  # Step 3: V from (0, Sum]
        for i in range(n):
            V -= D[i]
            if V <= 0:
                chosen.append(i)
                break
    return chosen


@pytest.mark.parametrize("seeding,power", [("paper", 1), ("d2", 2)])
def test_vectorized_seeding_equals_literal_algorithm(seeding, power):
    X = np.random.default_rng(7).random((25, 3))
    for s in range(60):
        fast = seed_centers(X, 5, seeding=seeding, rng=s)
        slow = _literal_algorithm_1(X, 5, np.random.default_rng(s), power)
        assert fast.tolist() == slow


def test_seeding_stops_at_the_number_of_distinct_points():
    X = np.repeat(np.array([[0.0, 0, 0], [1, 0, 0]]), 3, axis=0)  # 6 rows, 2 distinct
    for s in range(20):
        idx = seed_centers(X, 4, rng=s)
        assert len(idx) == 2 and len({tuple(X[i]) for i in idx}) == 2
    res = kmeans_pp(X, 4, rng=0)
    assert len(res.centers) == 2 and set(res.labels) == {0, 1} and res.inertia == 0


# ------------------------------------------------- Step 5 and Step 6 alone
def test_assignment_is_the_nearest_centre_with_ties_to_lowest_index():
    rng = np.random.default_rng(3)
    X = rng.standard_normal((5000, 3))
    for k in (1, 2, 5, 9, 40):
        C = rng.standard_normal((k, 3))
        assert np.array_equal(assign_labels(X, C), sq_dists(X, C).argmin(axis=1))
    # exact ties (x=0.5 between centres 0 and 1; a duplicated centre) go to the lowest index
    X = np.array([[0.5, 0, 0], [2.0, 0, 0]])
    C = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [2.0, 0, 0]])
    assert assign_labels(X, C).tolist() == [0, 2]
    # more centres than the packed-index path handles: falls back to argmin, same answer
    C = rng.standard_normal((70000, 2))
    X2 = rng.standard_normal((50, 2))
    assert np.array_equal(assign_labels(X2, C), sq_dists(X2, C).argmin(axis=1))


def test_update_is_the_weighted_mean_of_members():
    X = np.array([[0.0, 0], [2, 0], [10, 10], [11, 12], [5, 5]])
    lab = np.array([0, 0, 1, 1, 1])
    np.testing.assert_allclose(update_centers(X, lab, 2), [[1, 0], [26 / 3, 9]])
    w = np.array([1.0, 3, 0, 1, 1])
    np.testing.assert_allclose(update_centers(X, lab, 2, weights=w), [[1.5, 0], [8, 8.5]])
    # a cluster without members keeps its previous centre
    prev = np.array([[0.0, 0], [1, 1], [7, 7]])
    np.testing.assert_allclose(update_centers(X, lab, 3, previous=prev)[2], [7, 7])


# -------------------------------------------------- Steps 5-7: convergence
@pytest.mark.parametrize("seeding", ["paper", "d2"])
def test_well_separated_blobs_give_the_true_partition_quickly(seeding):
    for s in range(20):
        X, truth = blobs(seed=s)
        res = kmeans_pp(X, 3, seeding=seeding, rng=s)
        assert res.converged and same_partition(res.labels, truth)
        assert res.n_iter <= 3  # seeds in every blob: one update, one unchanged pass
        assert_fixed_point(X, res.labels, res.centers)


def test_fixed_point_inertia_and_means_on_overlapping_data():
    """Uniform points in a cube need many iterations; the result must still be an exact fixed point."""
    X = np.random.default_rng(11).random((4000, 3))
    for seeding in ("paper", "d2"):
        res = kmeans_pp(X, 7, seeding=seeding, rng=5)
        assert res.converged and res.n_iter > 5
        # re-running one assignment step (Step 5) changes nothing
        assert np.array_equal(assign_labels(X, res.centers), res.labels)
        # ... nor does one update step (Step 6)
        np.testing.assert_allclose(update_centers(X, res.labels, 7), res.centers, rtol=0, atol=1e-14)
        assert_fixed_point(X, res.labels, res.centers)
        d2 = sq_dists(X, res.centers)[np.arange(len(X)), res.labels]
        assert res.inertia == pytest.approx(d2.sum(), rel=1e-12)


def test_area_weighted_means_and_inertia():
    rng = np.random.default_rng(2)
    X = rng.random((3000, 3))
    w = rng.random(3000) ** 3
    w[:100] = 0.0  # zero-area faces: no say in the means
    res = kmeans_pp(X, 6, weights=w, rng=1)
    assert res.converged
    assert_fixed_point(X, res.labels, res.centers, weights=w)
    d2 = sq_dists(X, res.centers)[np.arange(len(X)), res.labels]
    assert res.inertia == pytest.approx(d2 @ w, rel=1e-12)
    # weighted and unweighted runs from the same seeds end at different means
    plain = kmeans_pp(X, 6, init=res.centers)
    assert not np.allclose(plain.centers, res.centers)


def test_empty_cluster_is_reseeded_at_the_farthest_point():
    X, truth = blobs(seed=1)
    # centre 2 is far from everything: empty after the first assignment
    init = np.array([[0.0, 0, 0], [10, 0, 0], [1000, 1000, 1000]])
    res = kmeans_pp(X, 3, init=init)
    assert res.converged and len(res.centers) == 3
    assert np.bincount(res.labels).min() > 0
    assert_fixed_point(X, res.labels, res.centers)
    # the farthest point from its centre after the first assignment is in blob (0, sep, sep),
    # which was shared by the first two centres: re-seeding there recovers the blobs
    assert same_partition(res.labels, truth)


def test_max_iter_guard_warns_and_reports_not_converged():
    X = np.random.default_rng(11).random((4000, 3))
    with pytest.warns(ConvergenceWarning, match="max_iter=2"):
        res = kmeans_pp(X, 7, rng=5, max_iter=2)
    assert not res.converged and res.n_iter == 2
    # labels are still the nearest-centre assignment of the returned centres
    assert np.array_equal(assign_labels(X, res.centers), res.labels)
    # the segmenter warns with the building's id and records it
    rng = np.random.default_rng(0)
    soup = BuildingMesh("soup-7", rng.random((3000, 3)), np.arange(3000).reshape(-1, 3))
    with pytest.warns(ConvergenceWarning, match="building soup-7 stopped at max_iter=2"):
        seg = KMeansPP(n_segments=7, max_iter=2, random_state=0).fit(soup)
    assert not seg.converged_ and seg.n_iter_ == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert KMeansPP(n_segments=7, random_state=0).fit(soup).converged_


def test_tol_option_stops_earlier_than_the_paper_rule():
    X = np.random.default_rng(11).random((4000, 3))
    strict = kmeans_pp(X, 7, rng=5)
    loose = kmeans_pp(X, 7, rng=5, tol=1e-2)
    assert loose.converged and loose.n_iter < strict.n_iter
    assert np.array_equal(assign_labels(X, loose.centers), loose.labels)


# ------------------------------------------------ the segmenter on meshes
def test_features_are_the_normalized_centroids(fzk):
    seg = KMeansPP(random_state=3).fit(fzk)
    normed, _ = cms.normalize(fzk)
    res = kmeans_pp(normed.face_centroids, 5, rng=3)
    assert np.array_equal(seg.labels_, res.labels)
    np.testing.assert_allclose(seg.cluster_centers_, res.centers)
    assert np.linalg.norm(seg.cluster_centers_, axis=1).max() <= 1.0  # inside the unit ball


def test_translated_and_scaled_building_gives_the_same_labels(fzk):
    moved = fzk.replace(vertices=fzk.vertices * 37.5 + [1234.5, -99.0, 7.25])
    for s in range(10):
        a = KMeansPP(random_state=s).fit(fzk)
        b = KMeansPP(random_state=s).fit(moved)
        assert np.array_equal(a.labels_, b.labels_)
        np.testing.assert_allclose(a.cluster_centers_, b.cluster_centers_, atol=1e-12)
        assert a.inertia_ == pytest.approx(b.inertia_, rel=1e-9)


def test_random_state_reproducible_and_generator_accepted(fzk):
    runs = [KMeansPP(random_state=42).fit(fzk).labels_ for _ in range(3)]
    assert all(np.array_equal(runs[0], r) for r in runs)
    g1 = KMeansPP(random_state=np.random.default_rng(9)).fit(fzk).labels_
    g2 = KMeansPP(random_state=np.random.default_rng(9)).fit(fzk).labels_
    assert np.array_equal(g1, g2)
    distinct = {tuple(KMeansPP(random_state=s).fit(fzk).labels_) for s in range(20)}
    assert len(distinct) > 1  # the seeds matter: it is random


def test_n_init_keeps_the_lowest_inertia(berlin):
    mesh = next(m for m in berlin if m.id == BERLIN_ID)
    X = KMeansPP().feature_matrix(mesh)[0]
    rng = np.random.default_rng(123)
    singles = [kmeans_pp(X, 5, rng=rng) for _ in range(8)]  # the same stream n_init uses
    best = KMeansPP(n_init=8, random_state=123).fit(mesh)
    assert best.inertia_ == pytest.approx(min(r.inertia for r in singles), rel=1e-12)
    assert np.array_equal(best.labels_, singles[int(np.argmin([r.inertia for r in singles]))].labels)
    one = KMeansPP(n_init=1, random_state=123).fit(mesh)
    assert best.inertia_ <= one.inertia_
    assert len({round(r.inertia, 9) for r in singles}) > 1  # the runs really differ


def test_centroid_plus_normal_separates_the_sides_of_a_box():
    mesh = box_mesh(size=(2.0, 1.0, 1.0))
    seg = KMeansPP(
        n_segments=6, features="centroid+normal", normal_weight=10.0, seeding="d2", n_init=5, random_state=0
    ).fit(mesh)
    assert seg.cluster_centers_.shape == (6, 6)
    # every segment is one side: its two triangles share the normal
    for j in range(6):
        normals = mesh.face_normals[seg.labels_ == j]
        assert len(normals) == 2 and np.allclose(normals[0], normals[1])


def test_area_weighted_option_weights_the_means(fzk):
    seg = KMeansPP(area_weighted=True, random_state=1).fit(fzk)
    X, w, _ = seg.feature_matrix(fzk)
    np.testing.assert_allclose(w, cms.normalize(fzk)[0].face_areas)
    assert_fixed_point(X, seg.labels_, seg.cluster_centers_, weights=w, tol=1e-12)


def _report(mesh, labels, name):
    """Print how segments align with the file's semantic surfaces (area-weighted purity)."""
    a = mesh.face_areas
    lines, pure_area = [], 0.0
    for j in range(labels.max() + 1):
        sel = labels == j
        classes, inv = np.unique(mesh.truth[sel], return_inverse=True)
        share = np.bincount(inv, weights=a[sel])
        pure_area += share.max()
        mix = ", ".join(
            f"{c[:-7] if c.endswith('Surface') else c} {s / share.sum():.0%}"
            for c, s in sorted(zip(classes, share), key=lambda t: -t[1])
        )
        lines.append(f"  segment {j}: {sel.sum():3d} faces, {mix}")
    print(f"\n{name} {mesh.id}: area-weighted purity {pure_area / a.sum():.0%}")
    print("\n".join(lines))
    return pure_area / a.sum()


def test_fzk_haus_five_compact_segments(fzk):
    """FZK-Haus (gable house, 16 triangles): K=5 gives 5 segments at a k-means fixed point."""
    purities = []
    for s in range(10):
        seg = get_segmenter("kmeans++", random_state=s).fit(fzk)
        X = seg.feature_matrix(fzk)[0]
        assert seg.labels_.dtype == np.int64 and seg.labels_.shape == (fzk.n_faces,)
        assert sorted(set(seg.labels_)) == [0, 1, 2, 3, 4]
        assert seg.converged_
        # compact: every face centroid is nearer its own centre than any other, centres are means
        assert_fixed_point(X, seg.labels_, seg.cluster_centers_)
        d2 = sq_dists(X, seg.cluster_centers_)[np.arange(len(X)), seg.labels_]
        assert seg.inertia_ == pytest.approx(d2.sum(), rel=1e-12)
        purities.append(_report(fzk, seg.labels_, f"FZK-Haus random_state={s}") if s < 2 else None)
    assert all(p is None or 0 < p <= 1 for p in purities)


def test_berlin_buildings_fixed_point(berlin):
    mesh = next(m for m in berlin if m.id == BERLIN_ID)
    seg = KMeansPP(random_state=0).fit(mesh)
    X = seg.feature_matrix(mesh)[0]
    assert sorted(set(seg.labels_)) == [0, 1, 2, 3, 4]
    assert_fixed_point(X, seg.labels_, seg.cluster_centers_)
    _report(mesh, seg.labels_, "Berlin")
    # every building of the sample: contiguous labels, min(K, #distinct centroids) segments, fixed point
    for m in berlin:
        seg = KMeansPP(random_state=0).fit(m)
        X = seg.feature_matrix(m)[0]
        n_distinct = len(np.unique(X, axis=0))
        assert seg.n_segments_ == min(5, n_distinct) == len(seg.cluster_centers_)
        assert_fixed_point(X, seg.labels_, seg.cluster_centers_)


# --------------------------------------------------- registry, API, checks
def test_registry():
    assert "kmeans++" in available_methods() and SEGMENTERS["kmeans++"] is KMeansPP
    seg = get_segmenter("kmeans++", n_segments=3)
    assert isinstance(seg, KMeansPP) and seg.n_segments == 3 and seg.name == "kmeans++"
    with pytest.raises(ValueError, match=r"unknown segmentation method 'nope'; known methods: .*kmeans\+\+"):
        get_segmenter("nope")
    with pytest.raises(TypeError):
        get_segmenter("kmeans++", 3)  # parameters are keyword-only


def test_get_params_set_params_round_trip(fzk):
    seg = KMeansPP(n_segments=4, seeding="d2", random_state=7)
    params = seg.get_params()
    assert params == {
        "area_weighted": False,
        "features": "centroid",
        "max_iter": 300,
        "n_init": 1,
        "n_segments": 4,
        "normal_weight": 1.0,
        "preset": "paper",
        "random_state": 7,
        "seeding": "d2",
        "tol": 0.0,
    }
    clone = KMeansPP(**params)
    assert clone.get_params() == params
    assert np.array_equal(clone.fit_predict(fzk), seg.fit(fzk).labels_)
    assert seg.set_params(n_segments=2, seeding="paper") is seg
    assert seg.get_params()["n_segments"] == 2 and seg.seeding == "paper"
    with pytest.raises(ValueError, match="invalid parameter 'k' .* n_segments"):
        seg.set_params(k=3)
    assert repr(seg) == "KMeansPP(n_segments=2, random_state=7)"


def test_fit_predict_equals_fit_labels(fzk):
    a = KMeansPP(random_state=5).fit_predict(fzk)
    b = KMeansPP(random_state=5).fit(fzk).labels_
    assert np.array_equal(a, b)


@pytest.mark.parametrize(
    "params,match",
    [
        ({"n_segments": 0}, "n_segments must be an integer >= 1"),
        ({"n_segments": 2.5}, "n_segments must be an integer"),
        ({"n_segments": True}, "n_segments must be an integer"),
        ({"seeding": "D2"}, "seeding='D2' is not one of 'paper', 'd2'"),
        ({"n_init": 0}, "n_init must be"),
        ({"max_iter": 0}, "max_iter must be"),
        ({"features": "normal"}, "features='normal' is not one of"),
        ({"normal_weight": -1.0}, "normal_weight must be"),
        ({"tol": float("nan")}, "tol must be"),
        ({"random_state": "seed"}, "random_state must be"),
        ({"area_weighted": "yes"}, "area_weighted must be"),
    ],
)
def test_parameter_validation(fzk, params, match):
    with pytest.raises(ValueError, match=match):
        KMeansPP(**params).fit(fzk)


def test_input_checks(fzk):
    with pytest.raises(ValueError, match=f"n_segments=17 exceeds the 16 faces of building {fzk.id}"):
        KMeansPP(n_segments=17).fit(fzk)
    empty = BuildingMesh("empty-1", np.zeros((0, 3)), np.zeros((0, 3), int))
    with pytest.raises(ValueError, match="building empty-1 has no faces"):
        KMeansPP().fit(empty)
    with pytest.raises(TypeError, match="BuildingMesh"):
        KMeansPP().fit(np.zeros((10, 3)))
    assert KMeansPP(n_segments=16, random_state=0).fit(fzk).n_segments_ == 16  # K = m works


def test_low_level_validation():
    X = np.zeros((3, 2))
    with pytest.raises(ValueError, match="k=4 exceeds the 3 rows"):
        kmeans_pp(X, 4)
    with pytest.raises(ValueError, match="2-d"):
        kmeans_pp(np.zeros(5), 1)
    with pytest.raises(ValueError, match="NaN"):
        kmeans_pp(np.array([[np.nan, 0.0]]), 1)
    with pytest.raises(ValueError, match="weights"):
        kmeans_pp(X, 1, weights=[1, -1, 0])
    with pytest.raises(ValueError, match="init of shape"):
        kmeans_pp(X, 1, init=np.zeros((1, 3)))


def test_progress_and_cancel(fzk):
    seen = []
    KMeansPP(n_init=3, random_state=0).fit(fzk, progress=lambda f, msg: seen.append((f, msg)))
    fr = [f for f, _ in seen]
    assert fr[-1] == 1.0 and all(0 <= f <= 1 for f in fr) and fr == sorted(fr)
    assert any("seeding" in msg for _, msg in seen)
    X = np.random.default_rng(11).random((4000, 3))
    calls = []

    def stop_at_third(f, msg):
        calls.append(f)
        return len(calls) < 3

    with pytest.raises(Cancelled):
        kmeans_pp(X, 7, rng=5, progress=stop_at_third)
    assert len(calls) == 3 and issubclass(Cancelled, CityMeshError)
    with pytest.raises(Cancelled):
        KMeansPP().fit(fzk, progress=lambda f, m: False)


def test_contiguous_labels_keeps_order():
    assert contiguous_labels(np.array([3, 3, 7, 0])).tolist() == [1, 1, 2, 0]
    assert contiguous_labels(np.array([0, 2, 1])).tolist() == [0, 2, 1]
    assert contiguous_labels(np.array([-5, 10**12, -5])).tolist() == [0, 1, 0]
    with pytest.raises(ValueError):
        contiguous_labels(np.array([0.5, 1.0]))


def test_building_preset_follows_surfaces(data_dir):
    """preset="building": outward normals beside the centroids, area-weighted, K twice the
    planar regions. With the per-segment vote, the area accuracy on the NRW and Berlin
    files (truth stripped) is that of planar's regions, where the paper preset (K = 5 on
    centroids) cuts buildings into spatial chunks."""
    import citymesh_seg as cms
    from citymesh_seg.pipeline import segment_mesh
    from citymesh_seg.segment.kmeans import KMeansPP
    from citymesh_seg.segment.planar import PlanarRegions

    main = ("RoofSurface", "WallSurface", "GroundSurface")
    got = {"paper": [0.0, 0.0], "building": [0.0, 0.0]}
    for f in ("citygml/nrw/LoD2_32_280_5657_1_NW.gml", "citygml/berlin/berlin_open_data_sample_data.citygml"):
        for m in [m for m in cms.read(data_dir / f) if m.truth is not None][:30]:
            known = np.isin(m.truth, main)
            for preset in got:
                seg = segment_mesh(m.without_truth(), "kmeans++", per="segment", random_state=0, preset=preset)
                got[preset][0] += float(m.face_areas[known & (seg.classes == m.truth)].sum())
                got[preset][1] += float(m.face_areas[known].sum())
            k = KMeansPP(preset="building").building_k(m)
            regions = len(np.unique(PlanarRegions().fit(m).labels_))
            assert k == min(max(2 * regions, 5), m.n_faces)
    acc = {p: ok / tot for p, (ok, tot) in got.items()}
    assert acc["building"] >= 0.98 and acc["paper"] < 0.9


@pytest.mark.parametrize(
    "preset,features", [("building", "centroid"), ("paper", "centroid"), ("paper", "centroid+normal")]
)
def test_feature_matrix_is_that_of_the_normalized_mesh(data_dir, preset, features):
    """``feature_matrix`` computes the normalized mesh's centroids, areas and normals
    without making the mesh (its polygons are not clustered): bitwise the arrays of
    ``normalize(mesh)``, so the clusters are those of the paper's §3.2.1 model."""
    from citymesh_seg.normalize import normalize
    from citymesh_seg.segment.kmeans import BUILDING_NORMAL_WEIGHT, KMeansPP

    seg = KMeansPP(preset=preset, features=features, area_weighted=True)
    for mesh in list(cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"))[:20]:
        X, w, tf = seg.feature_matrix(mesh)
        normed, tf2 = normalize(mesh)
        want = normed.face_centroids
        if preset == "building":
            want = np.hstack([want, BUILDING_NORMAL_WEIGHT * mesh.outward_normals])
        elif features == "centroid+normal":
            want = np.hstack([want, seg.normal_weight * normed.face_normals])
        assert np.array_equal(X, want) and np.array_equal(w, normed.face_areas)
        assert np.array_equal(tf.centroid, tf2.centroid) and tf.scale == tf2.scale


@pytest.mark.parametrize("d, n", [(3, 7), (6, 500), (6, (1 << 16) + 123)])
def test_seeding_distances_add_the_coordinates_in_order(d, n):
    """The seeding's squared distances (a block of coordinates at a time) are bit for bit
    the sum of the coordinates' squares taken in order, as the seeding always summed
    them: the same seeds, the same segments, whatever the block (here across two)."""
    from citymesh_seg.segment.kmeans import _SEED_BLOCK, _sq_dist_to

    rng = np.random.default_rng(7)
    XT = np.ascontiguousarray(rng.normal(size=(d, n)) * rng.uniform(1e-3, 1e3, size=(d, 1)))
    c = rng.normal(size=d)
    want = (XT[0] - c[0]) ** 2
    for j in range(1, d):
        want = want + (XT[j] - c[j]) ** 2
    got = _sq_dist_to(XT, c, np.empty(n), np.empty((d, min(n, _SEED_BLOCK))))
    assert np.array_equal(got, want)
