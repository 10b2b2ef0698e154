"""Rand Index of the Princeton segmentation benchmark."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from citymesh_seg.evaluate import psb_category, psb_human_rand_index, psb_meshes, psb_rand_index, rand_index_error
from citymesh_seg.io.segfile import read_seg


def brute_force(a, b, w=None):
    w = np.ones(len(a)) if w is None else w
    num = den = 0.0
    for i, j in itertools.combinations(range(len(a)), 2):
        pw = w[i] * w[j]
        den += pw
        num += pw * ((a[i] == a[j]) != (b[i] == b[j]))
    return num / den


def test_contingency_equals_the_pair_count():
    rng = np.random.default_rng(3)
    for m, k1, k2 in [(40, 3, 5), (25, 1, 4), (30, 30, 2), (60, 7, 7)]:
        a, b = rng.integers(0, k1, m), rng.integers(0, k2, m)
        w = rng.uniform(0.1, 3, m)
        assert rand_index_error(a, b) == pytest.approx(brute_force(a, b), abs=1e-12)
        assert rand_index_error(a, b, w) == pytest.approx(brute_force(a, b, w), abs=1e-12)


def test_renaming_and_extremes():
    a = np.array([0, 0, 1, 1, 2, 2])
    assert rand_index_error(a, np.array([7, 7, -1, -1, 3, 3])) == 0.0
    assert rand_index_error(a.astype(str), a) == 0.0
    # one segment against every face its own: every pair disagrees
    assert rand_index_error(np.zeros(10, int), np.arange(10)) == 1.0
    assert rand_index_error([1], [2]) == 0.0
    with pytest.raises(ValueError, match="same faces"):
        rand_index_error(a, a[:-1])
    with pytest.raises(ValueError, match="weights"):
        rand_index_error(a, a, -np.ones(6))


def test_many_segments_stays_linear():
    """300 000 faces each its own segment: a dense k1 × k2 table would need 720 GB."""
    m = 300_000
    a = np.arange(m)
    b = a // 2
    # pairs together in b: m/2; all are split in a
    assert rand_index_error(a, b) == pytest.approx((m / 2) / (m * (m - 1) / 2))


def test_psb_meshes_lists_the_19_categories(data_dir):
    meshes = list(psb_meshes(data_dir))
    assert len(meshes) == 19
    assert [psb_category(i) for i, _, _ in meshes].count("Spring") == 0
    assert len({psb_category(i) for i, _, _ in meshes}) == 19
    mid, off, segs = meshes[0]
    assert off.name == f"{mid}.off" and segs[0].name == f"{mid}_0.seg"
    assert all(s.parent.name == mid for s in segs)
    assert list(psb_meshes(data_dir / "psb"))[0][0] == mid


def test_benchmark_baselines(data_dir):
    """Human-vs-human about 0.096 and a single segment about 0.67 on these 19 meshes,
    with the benchmark's face-count Rand Index (the area-weighted one gives 0.100 and 0.654)."""
    human, single = [], []
    for _mid, _off, segs in psb_meshes(data_dir):
        labs = [read_seg(s) for s in segs]
        human.append(psb_human_rand_index(labs))
        single.append(psb_rand_index(np.zeros(len(labs[0]), int), segs))
    assert np.mean(human) == pytest.approx(0.0956, abs=0.001)
    assert np.mean(single) == pytest.approx(0.6696, abs=0.001)


def test_psb_rand_index_checks_the_face_count(data_dir):
    mid, off, segs = next(psb_meshes(data_dir))
    with pytest.raises(ValueError, match=segs[0].name):
        psb_rand_index(np.zeros(5, int), segs)
    assert psb_rand_index(read_seg(segs[0]), segs[:1]) == 0.0
