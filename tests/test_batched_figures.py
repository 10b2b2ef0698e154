"""The GIS layer's per-building figures made for a batch of buildings in one pass
(``result.cache_parts``, ``roof_type.roof_facets_many`` / ``roof_types``) equal those
made building by building, on real buildings of every kind of input: CityGML LoD2
with semantics (NRW, Berlin, PLATEAU), CityJSON (3D BAG), triangle soups (CityEngine,
Gazebo), with the default method, planar and one class per segment."""

from __future__ import annotations

import logging

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg import batch
from citymesh_seg.result import cache_parts
from citymesh_seg.roof_type import roof_facets, roof_facets_many, roof_type, roof_types

FILES = (
    "citygml/nrw/LoD2_32_280_5657_1_NW.gml",
    "citygml/berlin/berlin_open_data_sample_data.citygml",
    "citygml/plateau/52397519_bldg_6697_op.gml",
    "cityjson/3dbag/5870_ext.jsonl",
    "collada/cityengine/virtualCity.dae",
    "collada/gazebo/house_1.dae",
)
RUNS = (("kmeans++", {}), ("planar", {}), ("kmeans++", {"per": "segment"}))


@pytest.fixture(scope="module")
def results(data_dir):
    """Per file and run: the results of two identical runs (one for each way)."""
    logging.disable(logging.WARNING)
    try:
        out = []
        for name in FILES:
            meshes = [m for m, _ in batch._prepared_groups(cms.open_stream(data_dir / name))][:60]
            for method, kw in RUNS:
                twice = [[cms.segment_mesh(m, method, random_state=0, **kw) for m in meshes] for _ in range(2)]
                out.append((name, method, kw, *twice))
        return out
    finally:
        logging.disable(logging.NOTSET)


def _equal(a, b) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")


def test_parts_of_a_batch_equal_parts_alone(results):
    n = 0
    for name, method, kw, alone, together in results:
        cache_parts(together)
        for a, b in zip(alone, together):
            # made by the batch, not on access (a batch of one is left to ``parts``)
            assert ("parts" in vars(b)) == (len(together) > 1), (name, b.building_id)
            pa, pb = a.parts, b.parts
            assert pa.keys() == pb.keys()
            for k in pa:
                assert _equal(pa[k], pb[k]), (name, method, kw, b.building_id, k)
                assert not pb[k].flags.writeable
            n += 1
    assert n > 600


def test_roof_facets_of_a_batch_equal_roof_facets_alone(results):
    n_facets = 0
    for name, method, kw, alone, together in results:
        for a, fb in zip(alone, roof_facets_many(together)):
            fa = roof_facets(a)
            assert len(fa) == len(fb), (name, a.building_id)
            for x, y in zip(fa, fb):
                assert np.array_equal(np.array(x[:5]), np.array(y[:5]), equal_nan=True), (name, a.building_id)
                assert np.array_equal(x.top, y.top)
            n_facets += len(fa)
        assert roof_types(together) == [roof_type(s) for s in alone], (name, method, kw)
    assert n_facets > 1000


def test_layer_features_of_a_batch_equal_features_alone(results):
    """The GIS layer's features (columns, centres, azimuths and MultiPolygon rings) of
    a batch, their geometry made in one pass (``layer_parts_many``), equal those of
    each building alone: the same pieces, unions of split pieces, rings and points."""
    from citymesh_seg.io.vector_columns import _layer_parts, layer_parts_many

    def same(x, y):
        x, y = np.asarray(x), np.asarray(y)
        if x.dtype.kind == "O":
            return x.shape == y.shape and x.tolist() == y.tolist()
        return _equal(x, y)

    n_split = 0
    for name, method, kw, alone, together in results:
        for a, b in zip(alone, layer_parts_many(together, "segment")):
            want = _layer_parts(a, "segment")
            assert want[0].keys() == b[0].keys()
            for c in want[0]:
                assert same(want[0][c], b[0][c]), (name, method, kw, a.building_id, c)
            assert same(want[1], b[1]) and same(want[2], b[2])
            for x, y in zip(want[3], b[3]):
                assert same(x, y), (name, method, kw, a.building_id)
            n_split += int(len(want[3][1]) > len(a.mesh.polygons))  # more rings than polygons: pieces split
    assert n_split > 50
