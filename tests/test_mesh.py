"""BuildingMesh: immutability, cached derived quantities, adjacency and dihedral angles."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg import BuildingMesh, SourcePolygon
from citymesh_seg.features import face_adjacency


def box_polygons(w=10.0, d=6.0, h=4.0, origin=(500000.0, 5400000.0, 100.0)):
    o = np.array(origin)
    c = np.array([[0, 0, 0], [w, 0, 0], [w, d, 0], [0, d, 0], [0, 0, h], [w, 0, h], [w, d, h], [0, d, h]]) + o
    quads = {
        "GroundSurface": [[0, 3, 2, 1]],
        "RoofSurface": [[4, 5, 6, 7]],
        "WallSurface": [[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]],
    }
    return [SourcePolygon(f"{k}{i}", (c[q],), k, f"{k}{i}") for k, qs in quads.items() for i, q in enumerate(qs)]


def test_box_from_polygons_is_closed_and_outward():
    m = BuildingMesh.from_polygons("box", box_polygons())
    assert m.n_faces == 12 and m.n_vertices == 8
    assert m.face_areas.sum() == pytest.approx(2 * (60 + 40 + 24))
    # precision: local coordinates are small, real ones are 6-7 digits
    assert np.abs(m.vertices).max() <= 10 and m.origin[1] == 5400000.0
    # every edge shared by exactly two faces, 18 adjacent pairs, dihedral 90° or 0°
    assert len(m.face_adjacency) == 18
    d = np.degrees(m.dihedral_angles)
    assert np.all(np.isclose(d, 90) | np.isclose(d, 0, atol=1e-6))
    # outward: signed volume positive
    v = m.vertices[m.faces]
    vol = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6
    assert vol == pytest.approx(240)
    walls = m.truth == "WallSurface"
    assert np.allclose(m.face_normals[walls, 2], 0) and (m.face_normals[m.truth == "RoofSurface", 2] == 1).all()


def test_immutable_and_cached():
    m = BuildingMesh.from_polygons("box", box_polygons())
    for arr in (m.vertices, m.faces, m.face_polygon, m.truth, m.face_normals, m.face_areas):
        with pytest.raises(ValueError):
            arr[0] = 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.id = "other"
    assert m.face_normals is m.face_normals  # cached


def test_validation_messages():
    with pytest.raises(ValueError, match="faces of building x index vertices outside"):
        BuildingMesh("x", np.zeros((3, 3)), [[0, 1, 5]])
    with pytest.raises(ValueError, match="non-finite"):
        BuildingMesh("x", [[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])


def test_non_manifold_edge_gives_all_pairs():
    # three triangles sharing edge (0, 1)
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    pairs, edges = face_adjacency(faces)
    assert pairs.tolist() == [[0, 1], [0, 2], [1, 2]]
    assert (np.sort(edges, axis=1) == [0, 1]).all()


def test_degenerate_polygons_reported_not_dropped_silently():
    o = np.array([500000.0, 5400000.0, 100.0])
    polys = box_polygons() + [
        SourcePolygon("line", (o + np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2.0]]),)),
        SourcePolygon("dup", (o + np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0.0]]),)),
    ]
    m = BuildingMesh.from_polygons("box", polys)
    assert len(m.polygons) == 6
    assert {s[0] for s in m.skipped} == {"line", "dup"}


def test_without_truth():
    m = BuildingMesh.from_polygons("box", box_polygons()).without_truth()
    assert m.truth is None and m.truth_surface is None and all(p.truth is None for p in m.polygons)


def test_real_building_adjacency_is_consistent(data_dir):
    m = next(cms.read(data_dir / "citygml/fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml"))
    A = m.face_adjacency_matrix
    assert (A != A.T).nnz == 0 and A.diagonal().sum() == 0
    # the FZK-Haus LoD2 is a closed solid: every face has at least 3 neighbours
    assert np.asarray(A.sum(axis=1)).ravel().min() >= 3


def test_crs_given_as_text_becomes_a_pyproj_crs():
    import numpy as np
    import pyproj
    import pytest

    from citymesh_seg import BuildingMesh

    m = BuildingMesh("b", np.eye(3), [[0, 1, 2]], crs="EPSG:25832")
    assert isinstance(m.crs, pyproj.CRS) and m.crs.to_epsg() == 25832 and m.source_crs == m.crs
    assert "EPSG:25832" in repr(m)
    with pytest.raises(ValueError, match="not a CRS"):
        BuildingMesh("b", np.eye(3), [[0, 1, 2]], crs="EPSG:nope")


def test_orientation_is_computed_once_and_cached(sample_dir):
    import citymesh_seg as cms
    from citymesh_seg.classify import classify

    m = next(cms.read(sample_dir / "neighbourhood.dae"))  # some faces flipped on purpose
    assert m.face_flip.any() and m.outward_normals is m.outward_normals
    seg = classify(m)
    assert (seg.normals == m.outward_normals).all()
