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
