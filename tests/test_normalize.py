"""Normalization by area-weighted centroid and max radius (kmeans++ paper §3.2.1)."""

from __future__ import annotations

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.normalize import area_weighted_centroid


def test_round_trip_and_unit_ball_on_real_buildings(data_dir):
    for path in ["citygml/berlin/berlin_open_data_sample_data.citygml", "citygml/plateau/52397519_bldg_6697_op.gml"]:
        for m in cms.read(data_dir / path):
            n, tf = cms.normalize(m)
            # area-weighted centroid of the normalized mesh is the origin, max radius 1
            assert np.abs(area_weighted_centroid(n)).max() < 1e-9
            assert np.linalg.norm(n.vertices, axis=1).max() == pytest.approx(1.0, abs=1e-12)
            back = tf.invert(n.vertices)
            rel = np.abs(back - m.vertices).max() / np.abs(m.vertices).max()
            assert rel < 1e-9
            assert n.faces is not m.faces and np.array_equal(n.faces, m.faces)
            np.testing.assert_array_equal(n.truth, m.truth)


def test_centroid_is_area_weighted_not_vertex_mean():
    # a big square and a tiny far triangle: the vertex mean moves, the area-weighted one barely
    from citymesh_seg import BuildingMesh

    v = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0], [100, 0, 0], [100.1, 0, 0], [100, 0.1, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]])
    g = area_weighted_centroid(BuildingMesh("t", v, f))
    expected = (np.array([5, 5, 0]) * 100 + np.array([100.0333, 0.0333, 0]) * 0.005) / 100.005
    assert np.allclose(g, expected, atol=1e-3)


def _flipped_box():
    """A 4 × 2 × 3 box far from the origin, with every other triangle wound inward."""
    from citymesh_seg import BuildingMesh

    v = np.array([[x, y, z] for x in (0, 4) for y in (0, 2) for z in (0, 3)], float) + [1e5, 2e5, 50]
    f = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    )
    f[::2] = f[::2][:, [0, 2, 1]]
    return BuildingMesh("box", v, f)


def test_with_orientation_carries_the_inputs_face_flip(monkeypatch):
    import citymesh_seg.orient as orient_mod
    from citymesh_seg.orient import orient, oriented_normals

    m = _flipped_box()
    n, _ = cms.normalize(m, with_orientation=True)
    assert "face_flip" in vars(m)  # computed once, on the input
    monkeypatch.setattr(orient_mod, "orient", None)  # the normalized mesh must not orient again
    assert n.face_flip is m.face_flip and m.face_flip.any()
    np.testing.assert_array_equal(n.outward_normals, oriented_normals(n.vertices, n.faces, m.face_flip))
    np.testing.assert_allclose(n.outward_normals, m.outward_normals, atol=1e-12)
    # the same flips the normalized mesh would find itself (not a tie: no flat part through the centroid)
    np.testing.assert_array_equal(orient(n.vertices, n.faces, n.face_areas), m.face_flip)


def test_without_orientation_nothing_is_carried_or_computed():
    m = _flipped_box()
    n, _ = cms.normalize(m)
    assert "face_flip" not in vars(m) and "face_flip" not in vars(n)
    assert "outward_normals" not in vars(n)
