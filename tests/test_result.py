"""Segmentation.parts and .segments: the per-(segment, class) and per-segment figures
that the GIS layers read, on real buildings (Berlin sample, planar segments with a
class per face, so that some segments hold faces of several classes)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.classify import classify
from citymesh_seg.figures import slope_azimuth


@pytest.fixture(scope="module")
def berlin(data_dir):
    logging.disable(logging.WARNING)
    try:
        meshes = list(cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"))[:12]
    finally:
        logging.disable(logging.NOTSET)
    return [cms.segment_mesh(m, "planar", per="face") for m in meshes]


def test_parts_partition_the_faces_by_segment_and_class(berlin):
    n_mixed = 0
    for s in berlin:
        p = s.parts
        k, m = len(p["segment"]), s.mesh.n_faces
        # the faces of each part: sorted by part, by face index inside one
        assert np.array_equal(np.sort(p["faces"]), np.arange(m))
        assert np.array_equal(p["part"][p["faces"]], np.repeat(np.arange(k), p["n_faces"]))
        assert np.array_equal(p["starts"], np.r_[0, np.cumsum(p["n_faces"])[:-1]])
        assert all(np.all(np.diff(p["faces"][a:b]) > 0) for a, b in zip(p["starts"], np.r_[p["starts"][1:], m]))
        # every face lies in the part of its segment and class; parts in (segment, class) order
        assert np.array_equal(p["segment"][p["part"]], s.labels)
        assert np.array_equal(p["class"][p["part"]], s.classes)
        key = list(zip(p["segment"].tolist(), p["class"].tolist()))
        assert key == sorted(set(key))
        np.testing.assert_array_equal(p["area"], np.bincount(p["part"], s.mesh.face_areas, k))
        n_mixed += k - s.n_segments
        assert all(not a.flags.writeable for a in p.values())
    assert n_mixed > 0  # some segments hold faces of two classes


def test_part_figures_are_those_of_their_faces(berlin):
    """Brute force, part by part: area, mean normal, slope, azimuth, heights, confidence."""
    for s in berlin[:4]:
        p, mesh = s.parts, s.mesh
        z = mesh.vertices[mesh.faces][:, :, 2] + mesh.origin[2]
        for j in range(len(p["segment"])):
            f = np.flatnonzero(p["part"] == j)
            a = mesh.face_areas[f]
            n = (s.normals[f] * a[:, None]).sum(axis=0)
            n /= np.linalg.norm(n)
            assert p["area"][j] == pytest.approx(a.sum(), rel=1e-12)
            np.testing.assert_allclose(p["mean_normal"][j], n, atol=1e-12)
            slope = np.degrees(np.arccos(abs(n[2])))
            assert p["slope"][j] == pytest.approx(slope, abs=1e-9)
            if np.hypot(n[0], n[1]) > 1e-6:
                assert p["azimuth"][j] == pytest.approx(np.degrees(np.arctan2(n[0], n[1])) % 360, abs=1e-9)
            assert (p["z_min"][j], p["z_max"][j]) == (z[f].min(), z[f].max())
            assert p["confidence"][j] == pytest.approx((s.confidence[f] * a).sum() / a.sum(), rel=1e-12)
            np.testing.assert_allclose(p["center"][j], mesh.face_centroids[f].mean(axis=0), atol=1e-9)


def test_segments_are_their_parts_taken_together(berlin):
    for s in berlin:
        p, g = s.parts, s.segments
        assert list(g) == [
            "segment",
            "area",
            "mean_normal",
            "slope",
            "azimuth",
            "z_min",
            "z_max",
            "class",
            "confidence",
        ]
        seg = p["segment"]
        np.testing.assert_allclose(g["area"], np.bincount(seg, p["area"]), rtol=1e-12)
        for col, red in (("z_min", np.minimum), ("z_max", np.maximum)):
            acc = np.full(s.n_segments, np.inf if red is np.minimum else -np.inf)
            red.at(acc, seg, p[col])
            np.testing.assert_array_equal(g[col], acc)
        # the class of a segment: that of its largest part (area-weighted vote)
        for k in range(s.n_segments):
            mine = np.flatnonzero(seg == k)
            assert g["class"][k] == p["class"][mine[np.argmax(p["area"][mine])]]
        slope, az = slope_azimuth(g["mean_normal"])
        np.testing.assert_array_equal(g["slope"], slope)
        np.testing.assert_array_equal(g["azimuth"], az)


def test_one_part_per_segment_when_classified_per_segment(berlin):
    for s in berlin[:6]:
        one = classify(s.mesh, s.labels, per="segment")
        p, g = one.parts, one.segments
        assert np.array_equal(p["segment"], np.arange(one.n_segments))
        for col in ("area", "mean_normal", "slope", "azimuth", "z_min", "z_max", "class", "confidence"):
            np.testing.assert_array_equal(p[col], g[col])
