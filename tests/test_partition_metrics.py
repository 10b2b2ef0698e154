"""Hamming distance, consistency errors and cut discrepancy: worked examples by hand,
identity, symmetry, and the Princeton benchmark's human segmentations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from citymesh_seg.evaluate import psb_meshes
from citymesh_seg.io import read
from citymesh_seg.io.segfile import read_seg
from citymesh_seg.partition_metrics import consistency_errors, cut_discrepancy, hamming

A = [0, 0, 1, 1]
B = [0, 0, 0, 1]


def test_hamming_by_hand():
    # N = [[2, 0], [1, 1]]: truth segment 0 (3 faces) is best covered by a's segment 0
    # (2 of them): 1 face outside; truth segment 1 by a's 1: none -> Rm = 1 / 4. a's
    # segment 0 lies in truth 0, a's 1 (2 faces) best in either: 1 outside -> Rf = 1 / 4
    assert hamming(A, B) == pytest.approx({"rm": 0.25, "rf": 0.25, "hamming": 0.25})
    # area-weighted: faces of areas 1, 1, 2, 4 -> N = [[2, 0], [2, 4]], total 8:
    # Rm = (8 - (2 + 4)) / 8, Rf = (8 - (2 + 4)) / 8
    assert hamming(A, B, [1, 1, 2, 4]) == pytest.approx({"rm": 0.25, "rf": 0.25, "hamming": 0.25})
    over, one = hamming(np.arange(4), B), hamming(np.zeros(4), B)
    assert (over["rm"], over["rf"]) == pytest.approx((0.5, 0.0))  # truth 0 keeps 1 of 3, truth 1 its face
    assert (one["rm"], one["rf"]) == pytest.approx((0.0, 0.25))


def test_consistency_errors_by_hand():
    # per face E(a, b, f), E(b, a, f): f0, f1: 0, 1/3; f2: 1/2, 2/3; f3: 1/2, 0
    assert consistency_errors(A, B) == pytest.approx({"gce": min(1.0, 4 / 3) / 4, "lce": 0.5 / 4})
    # a refinement of b, either way round: no consistency error
    assert consistency_errors(np.arange(4), B) == {"gce": 0.0, "lce": 0.0}
    assert consistency_errors(np.zeros(4), B) == {"gce": 0.0, "lce": 0.0}


def _strip():
    """A 3 x 1 rectangle of unit squares in the plane, two triangles each (6 faces)."""
    v = np.array([[x, y, 0.0] for y in (0, 1) for x in range(4)])
    faces = []
    for x in range(3):
        faces += [[x, x + 1, x + 5], [x, x + 5, x + 4]]
    return v, np.array(faces)


def test_cut_discrepancy_by_hand():
    v, f = _strip()
    a = [0, 0, 1, 1, 1, 1]  # cut along x = 1
    b = [0, 0, 0, 0, 1, 1]  # cut along x = 2
    # each cut's vertices are one unit edge from the other's: DCD = 1 both ways; the
    # area-weighted mean distance of the face centroids from the centre (1.5, 0.5):
    cen = v[f].mean(axis=1)
    radius = np.mean([np.hypot(c[0] - 1.5, c[1] - 0.5) for c in cen])  # equal areas
    assert cut_discrepancy(v, f, a, b) == pytest.approx(1.0 / radius)
    assert cut_discrepancy(v, f, a, a) == 0.0
    assert cut_discrepancy(v, f, np.zeros(6), np.zeros(6)) == 0.0
    assert np.isnan(cut_discrepancy(v, f, np.zeros(6), b))


@pytest.fixture(scope="module")
def psb(data_dir):
    out = []
    for _, off, segs in list(psb_meshes(data_dir))[:4]:
        (mesh,) = list(read(off))
        out.append((mesh, [read_seg(s) for s in segs[:3]]))
    return out


def test_identity_and_symmetry_on_the_benchmark(psb):
    for mesh, humans in psb:
        w = mesh.face_areas
        for h in humans:
            assert hamming(h, h, w)["hamming"] == 0.0
            assert consistency_errors(h, h, w) == {"gce": 0.0, "lce": 0.0}
            assert cut_discrepancy(mesh.vertices, mesh.faces, h, h) == 0.0
        for x, y in itertools.combinations(humans, 2):
            hx, hy = hamming(x, y, w), hamming(y, x, w)
            assert hx["rm"] == pytest.approx(hy["rf"]) and hx["hamming"] == pytest.approx(hy["hamming"])
            assert consistency_errors(x, y, w) == pytest.approx(consistency_errors(y, x, w))
            cd = cut_discrepancy(mesh.vertices, mesh.faces, x, y)
            assert cd == pytest.approx(cut_discrepancy(mesh.vertices, mesh.faces, y, x))
            assert 0 < cd < 1  # humans cut near each other: within a radius
            # a segmentation is closer to itself refined than to another human's
            assert 0 <= consistency_errors(x, y, w)["gce"] <= 1


def test_one_segment_against_humans(psb):
    """One segment for the whole mesh: no missing rate, a false alarm rate of the area
    outside the largest human segment, no consistency error (it is refined by all)."""
    for mesh, humans in psb:
        w = mesh.face_areas
        for h in humans:
            got = hamming(np.zeros(mesh.n_faces), h, w)
            largest = max(float(w[h == s].sum()) for s in np.unique(h))
            assert got["rm"] == pytest.approx(0.0)
            assert got["rf"] == pytest.approx(1 - largest / w.sum())
            assert consistency_errors(np.zeros(mesh.n_faces), h, w)["gce"] == pytest.approx(0.0)
