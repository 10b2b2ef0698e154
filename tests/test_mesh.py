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


def _spec(mesh, **extra):
    """from_polygons arguments that rebuild ``mesh`` from its polygons in real coordinates."""
    polys = [dataclasses.replace(p, rings=tuple(r + mesh.origin for r in p.rings)) for p in mesh.polygons]
    return dict(id=mesh.id, polygons=polys, crs=mesh.crs, source_crs=mesh.source_crs, **extra)


def _same_mesh(a, b):
    assert a.id == b.id
    for name in ("vertices", "faces", "origin", "face_polygon", "truth", "truth_surface"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None and y is None) or np.array_equal(x, y), f"{a.id}: {name}"
    assert [p.id for p in a.polygons] == [p.id for p in b.polygons]
    assert all(np.array_equal(r, s) for p, q in zip(a.polygons, b.polygons) for r, s in zip(p.rings, q.rings))
    assert a.skipped == b.skipped


@pytest.mark.parametrize(
    "rel",
    [
        "citygml/nrw/LoD2_32_280_5657_1_NW.gml",
        "citygml/berlin/berlin_open_data_sample_data.citygml",
        "citygml/plateau/52397519_bldg_6697_op.gml",
        "citygml/fzk/FZK-Haus-LoD3-KIT-IAI-KHH-B36-V1__v3.gml",
        "collada/sketchup/house_js_house.dae",
        "cityjson/zurich/zurich_subset_lod2.json",
    ],
)
def test_meshes_built_together_equal_meshes_built_alone(data_dir, rel):
    """``from_polygons_many`` (the CityGML reader builds its meshes in groups) gives
    every mesh exactly as ``from_polygons`` of its polygons alone: points merge and
    polygons are duplicates only within a mesh, even when two meshes of the group
    have the very same polygons, and degenerate polygons are skipped with the
    same reasons."""
    path = data_dir / rel
    meshes = list(cms.read(path))[:40]
    specs = [_spec(m) for m in meshes]
    specs.append(_spec(meshes[0], attributes={"copy": True}))  # the same polygons twice in one group
    ring = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]) + meshes[0].origin
    bad = [SourcePolygon("line", (ring,)), SourcePolygon("two", (ring[:2],)), *specs[0]["polygons"][:3]]
    bad.append(specs[0]["polygons"][0])  # a repeated face: a duplicate within its mesh
    specs.append(dict(id="degenerate", polygons=bad))
    specs.append(dict(id="empty", polygons=[]))
    together = BuildingMesh.from_polygons_many(specs)
    assert len(together) == len(specs)
    for spec, mesh in zip(specs, together):
        _same_mesh(mesh, BuildingMesh.from_polygons(**spec))
    assert together[-3].n_faces == meshes[0].n_faces > 0  # the copy is whole, not a duplicate
    reasons = dict(together[-2].skipped)
    assert "distinct points" in reasons["two"] and "zero area" in reasons["line"]
    assert any("duplicate of polygon" in why for why in reasons.values())
    # the reader's meshes are those of their polygons alone
    for m in meshes[:10]:
        alone = BuildingMesh.from_polygons(**_spec(m))
        assert np.allclose(alone.vertices + alone.origin, m.vertices + m.origin, atol=1e-9)
        assert np.array_equal(alone.faces, m.faces)


def test_rings_that_are_not_3d_points_are_refused():
    """A ring of (x, y) pairs is refused naming the building, also inside a group, never
    read as the wrong points (six 2D points are twelve numbers: four 3D points)."""
    good = dict(id="good", polygons=box_polygons())
    flat = dict(id="flat", polygons=[SourcePolygon("p", (np.arange(12.0).reshape(6, 2),))])
    with pytest.raises(ValueError, match="building flat: polygon rings must be"):
        BuildingMesh.from_polygons_many([good, flat])
    with pytest.raises(ValueError, match="building flat"):
        BuildingMesh.from_polygons(**flat)
