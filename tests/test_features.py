"""``features.unique_rows``: the distinct rows of an integer array by one lexsort, equal to
``np.unique(axis=0)`` (the mesh builder, the duplicate-polygon check and the orientation's
duplicate faces use it on every group of buildings)."""

from __future__ import annotations

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.features import unique_rows


def _numpy(a):
    u, first, inverse, counts = np.unique(a, axis=0, return_index=True, return_inverse=True, return_counts=True)
    return first, inverse.ravel(), counts


def _same(a):
    first, inverse, counts = unique_rows(a)
    nf, ni, nc = _numpy(a)
    np.testing.assert_array_equal(first, nf)
    np.testing.assert_array_equal(inverse, ni)
    np.testing.assert_array_equal(counts, nc)
    assert first.dtype == inverse.dtype == counts.dtype == np.int64
    np.testing.assert_array_equal(a[first][inverse], a)  # every row is its distinct row


def test_unique_rows_is_numpys_on_the_points_and_faces_of_real_buildings(data_dir):
    """The NRW tile's vertices quantized to a millimetre grid, with the mesh of each point
    leading (as the mesh builder keys them), repeated so that every point occurs twice;
    and the sorted vertex triples of the faces, as ``orient.duplicate_groups`` keys them."""
    meshes = list(cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"))
    assert len(meshes) > 100
    q = np.concatenate(
        [np.column_stack([np.full(len(m.vertices), i), np.round(m.vertices * 1000)]) for i, m in enumerate(meshes)]
    ).astype(np.int64)
    both = np.concatenate([q, q[::-1]])
    _same(both)
    assert unique_rows(both)[2].min() == 2
    faces = np.concatenate([np.sort(m.faces, axis=1) + 10**6 * i for i, m in enumerate(meshes)])
    _same(np.concatenate([faces, faces[: len(faces) // 3]]))


@pytest.mark.parametrize("dtype", [np.int64, np.uint64])
def test_unique_rows_is_numpys_on_hostile_values(dtype):
    """Negative and huge values, many repeats, one column, one row, none."""
    rng = np.random.default_rng(7)
    info = np.iinfo(dtype)
    a = rng.integers(info.min // 2, info.max // 2, size=(500, 4), dtype=dtype, endpoint=True)
    a = np.concatenate([a, a[rng.integers(0, 500, 700)]])
    _same(a)
    _same(rng.integers(0, 3, size=(300, 1)).astype(dtype))
    _same(a[:1])
    first, inverse, counts = unique_rows(a[:0])
    assert len(first) == len(inverse) == len(counts) == 0
