"""``polygons.split_rings``: the rings of a building as views of one array."""

from __future__ import annotations

import numpy as np

from citymesh_seg.io import read
from citymesh_seg.polygons import split_rings


def test_split_rings_gives_np_splits_views_on_real_rings(data_dir):
    """On the rings of the NRW tile's buildings (their points back to back), the same
    views as ``np.split`` at the running sums, read-only where the array is; none for
    no rings."""
    meshes = list(read(str(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml")))
    rings = [r for m in meshes for p in m.polygons for r in p.rings]
    sizes = np.array([len(r) for r in rings])
    pts = np.concatenate(rings)
    pts.setflags(write=False)
    got, want = split_rings(pts, sizes), np.split(pts, np.cumsum(sizes)[:-1])
    assert len(got) == len(want) == len(rings) > 1000
    assert all(g.base is pts and not g.flags.writeable and np.array_equal(g, w) for g, w in zip(got, want))
    assert all(np.array_equal(g, r) for g, r in zip(got, rings))
    assert split_rings(np.zeros((0, 3)), np.zeros(0, np.int64)) == []
