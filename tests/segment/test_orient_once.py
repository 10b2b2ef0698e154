"""Orientation is repaired once per building: the segmenters (on the input or its
normalized copy) and ``classify`` share the input mesh's cached ``face_flip``.
Every registered method is checked, so a new method that orients again fails here.
"""

from __future__ import annotations

import numpy as np
import pytest

import citymesh_seg.orient
from citymesh_seg import BuildingMesh, api
from citymesh_seg.pipeline import segment_mesh
from citymesh_seg.segment import available_methods
from tests.segment.shapes import block, mesh_from_quads, voxel_quads


@pytest.fixture
def orient_calls(monkeypatch):
    """The ``faces`` array of every ``orient()`` call, in order.

    Counted at ``consistent_flips``, which ``orient()`` calls once (for any non-empty
    mesh) through its module's globals: whatever name a caller imported ``orient``
    under, the call is seen.
    """
    calls = []
    real = citymesh_seg.orient.consistent_flips

    def counting(faces, active=None):
        calls.append(faces)
        return real(faces, active)

    monkeypatch.setattr(citymesh_seg.orient, "consistent_flips", counting)
    return calls


def l_block() -> BuildingMesh:
    """An L-shaped block of unit voxels, wound outward."""
    return mesh_from_quads(voxel_quads(block(3, 2, 2, minus={(2, 1, 1)})), "l-block")


def flipped_l_block() -> BuildingMesh:
    """The L-shaped block with every third triangle wound inward."""
    m = l_block()
    f = m.faces.copy()
    f[::3] = f[::3][:, [0, 2, 1]]
    return m.replace(faces=f)


@pytest.mark.parametrize("method", available_methods())
def test_segment_mesh_orients_once(method, orient_calls):
    mesh = flipped_l_block()
    seg = segment_mesh(mesh, method, random_state=0)
    assert len(orient_calls) == 1 and orient_calls[0] is mesh.faces  # on the input, not a copy
    np.testing.assert_array_equal(seg.normals, mesh.outward_normals)
    assert (np.einsum("ij,ij->i", seg.normals, l_block().face_normals) > 0).all()  # repaired outward


@pytest.mark.parametrize("method", available_methods())
def test_segment_files_orients_once_per_building(method, orient_calls, sample_dir):
    """The buildings are oriented together (``orient_meshes``, one call for the 15
    houses of a group) and nothing orients them again."""
    results, failures = api.segment_files(sample_dir / "neighbourhood.gml", method)
    assert failures == [] and len(results) == 15
    assert len(orient_calls) == 1
    np.testing.assert_array_equal(
        orient_calls[0],
        np.concatenate([r.mesh.faces + sum(q.mesh.n_vertices for q in results[:i]) for i, r in enumerate(results)]),
    )
    assert all(np.array_equal(r.normals, r.mesh.outward_normals) for r in results)
