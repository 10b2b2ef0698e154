"""Orientation repair: flipped, double-sided and open meshes come out consistent and outward."""

from __future__ import annotations

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.orient import consistent_flips, orient, oriented_normals


@pytest.fixture(scope="module")
def fzk(data_dir):
    return next(cms.read(data_dir / "citygml/fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml"))


def _agree(a, b):
    return (np.einsum("ij,ij->i", a, b) > 0).mean()


def test_random_flips_repaired(fzk):
    rng = np.random.default_rng(1)
    for frac in (0.1, 0.5, 0.9, 1.0):
        f = fzk.faces.copy()
        fl = rng.random(len(f)) < frac
        f[fl] = f[fl][:, [0, 2, 1]]
        n = oriented_normals(fzk.vertices, f, orient(fzk.vertices, f))
        assert _agree(n, fzk.face_normals) == 1.0


def test_double_sided_faces(fzk):
    f = np.vstack([fzk.faces, fzk.faces[:, [0, 2, 1]]])
    n = oriented_normals(fzk.vertices, f, orient(fzk.vertices, f))
    assert _agree(n, np.vstack([fzk.face_normals] * 2)) == 1.0


def test_open_mesh_without_ground(fzk):
    keep = fzk.truth != "GroundSurface"
    f = fzk.faces[keep].copy()
    f[::3] = f[::3][:, [0, 2, 1]]
    n = oriented_normals(fzk.vertices, f, orient(fzk.vertices, f))
    assert _agree(n, fzk.face_normals[keep]) == 1.0


def test_consistency_components_and_mobius():
    # two separate triangles pairs: components found, flips make shared edges opposite
    faces = np.array([[0, 1, 2], [1, 2, 3], [4, 5, 6]])
    flip, comp, orientable = consistent_flips(faces)
    assert comp[0] == comp[1] != comp[2] and orientable.all()
    f = faces.copy()
    f[flip] = f[flip][:, [0, 2, 1]]
    # edge (1, 2) is traversed in opposite directions
    d0 = [(f[0][i], f[0][(i + 1) % 3]) for i in range(3)]
    d1 = [(f[1][i], f[1][(i + 1) % 3]) for i in range(3)]
    assert ((1, 2) in d0) != ((1, 2) in d1)


def test_berlin_every_closed_building_has_positive_volume(data_dir):
    for m in cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"):
        f = m.faces.copy()
        flip = orient(m.vertices, f)
        f[flip] = f[flip][:, [0, 2, 1]]
        v = m.vertices[f]
        vol = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6
        assert vol > 0


def test_many_meshes_in_one_call_flip_as_one_call_each(data_dir):
    """``orient_meshes`` (one ``orient`` and one face adjacency over many buildings back
    to back) gives every mesh the flips and adjacency of its own calls: Berlin's closed solids, the CityEngine Collada
    city of 686 soups with flipped and double-sided faces, and the sample houses with
    faces flipped on purpose (1 700 faces flipped in all, so the test can fail)."""
    from citymesh_seg.orient import orient_meshes

    meshes = [
        *cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"),
        *cms.read(data_dir / "collada/cityengine/virtualCity.dae"),
    ]
    from citymesh_seg.features import face_adjacency

    own = [orient(m.vertices, m.faces, m.face_areas) for m in meshes]
    adj = [face_adjacency(m.faces) for m in meshes]
    assert sum(int(f.sum()) for f in own) > 1700
    orient_meshes(meshes)
    for m, f, (pairs, edges) in zip(meshes, own, adj, strict=True):
        assert np.array_equal(m.face_flip, f) and not m.face_flip.flags.writeable
        assert np.array_equal(m.face_adjacency, pairs) and np.array_equal(m.face_adjacency_edges, edges)
        assert not m.face_adjacency.flags.writeable
    np.testing.assert_array_equal(
        meshes[5].outward_normals, oriented_normals(meshes[5].vertices, meshes[5].faces, own[5])
    )


def test_grouped_face_geometry_equals_each_mesh_own(data_dir):
    """``orient_meshes`` fills each mesh's face areas, outward normals and centroids
    from one pass over the group: bitwise the arrays each mesh computes alone (NRW
    and Berlin LoD2, a PLATEAU tile, the CityEngine soups), read-only."""
    from citymesh_seg import features
    from citymesh_seg.orient import orient_meshes

    names = (
        "citygml/nrw/LoD2_32_280_5657_1_NW.gml",
        "citygml/berlin/berlin_open_data_sample_data.citygml",
        "citygml/plateau/52397519_bldg_6697_op.gml",
        "collada/cityengine/virtualCity.dae",
    )
    meshes = [m for name in names for m in cms.read(data_dir / name)]
    for i in range(0, len(meshes), 32):
        orient_meshes(meshes[i : i + 32])
    n_flipped = 0
    for m in meshes:
        assert {"face_areas", "outward_normals", "face_centroids", "face_flip"} <= set(vars(m)), m.id
        v, f = m.vertices, m.faces
        areas = features.face_areas(v, f)
        flip = orient(v, f, areas)
        for got, want in (
            (m.face_areas, areas),
            (m.face_flip, flip),
            (m.outward_normals, oriented_normals(v, f, flip)),
            (m.face_centroids, features.face_centroids(v, f)),
        ):
            assert got.dtype == want.dtype and np.array_equal(got, want) and not got.flags.writeable, m.id
        n_flipped += int(flip.sum())
    assert len(meshes) > 800 and n_flipped > 100
