"""Layer columns type / parent_id / lod, and the input's own attributes (attributes=True)."""

from __future__ import annotations

import json

import numpy as np
import pyogrio
import pytest

import citymesh_seg as cms
from citymesh_seg.classify import classify
from citymesh_seg.io.vector import COLUMNS, attribute_columns, to_geodataframe

SUFFIXES = [".gpkg", ".geojson", ".fgb"]


@pytest.fixture(scope="module")
def bag(data_dir):
    """3D BAG: 54 Buildings (LoD 0 footprint, with attributes) and their 54 BuildingParts (LoD 2.2)."""
    return [classify(m) for m in cms.read(data_dir / "cityjson/3dbag/5870_ext.jsonl")]


def test_type_parent_and_lod_columns(bag, tmp_path):
    out = tmp_path / "bag.gpkg"
    cms.save(bag, out)
    info = pyogrio.read_info(out)
    assert list(info["fields"]) == COLUMNS  # no attribute columns unless asked
    g = pyogrio.read_dataframe(out)
    meshes = {s.mesh.id: s.mesh for s in bag}
    for bid, rows in g.groupby("building_id"):
        at = meshes[bid].attributes
        assert set(rows["type"]) == {at["type"]}
        assert set(rows["lod"]) == {str(at["lod"])}
        assert set(rows["parent_id"].fillna("-")) == {at.get("parent") or "-"}
    parts = g[g["type"] == "BuildingPart"]
    assert parts["building_id"].nunique() == 54 and set(parts["lod"]) == {"2.2"}
    # a 3D BAG part "<building>-0" names its building as parent
    assert (parts["building_id"].str.rsplit("-", n=1).str[0] == parts["parent_id"]).all()
    assert set(g.loc[g["type"] == "Building", "lod"]) == {"0"}


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_bag_attributes_as_typed_columns(bag, tmp_path, suffix):
    out = tmp_path / f"bag{suffix}"
    cms.save(bag, out, attributes=True)
    info = pyogrio.read_info(out)
    fields = dict(zip(info["fields"], info["dtypes"]))
    assert list(info["fields"])[: len(COLUMNS)] == COLUMNS
    # numbers stay numbers, booleans booleans, strings strings
    assert fields["oorspronkelijkbouwjaar"].startswith("int") and fields["gid"].startswith("int")
    assert fields["h_dak_50p"] == "float64" and fields["rmse_lod22"] == "float64"
    assert fields["geconstateerd"] == "bool" and fields["kas_warenhuis"] == "bool"
    assert fields["dak_type"] == "object" and fields["identificatie"] == "object"
    # a string that looks like JSON stays a string (GDAL's GeoJSON writer would make it an array)
    assert fields["val3dity_codes_lod12"] == "object"
    g = pyogrio.read_dataframe(out)
    for s in bag:
        rows = g[g["building_id"] == s.mesh.id]
        # a part has no attributes of its own: it carries its Building's (parent_attributes)
        attrs = {**(s.mesh.attributes.get("parent_attributes") or {}), **(s.mesh.attributes.get("attributes") or {})}
        assert attrs and isinstance(attrs["oorspronkelijkbouwjaar"], int)
        for name, value in attrs.items():
            got = rows[name].tolist()
            if isinstance(value, float):
                np.testing.assert_allclose(got, value, rtol=1e-12)
            else:
                assert got == [value] * len(rows), (s.mesh.id, name)


def test_attribute_named_like_a_column_gets_the_prefix(data_dir, tmp_path):
    """multi_lod.json has an attribute "fid", the GeoPackage's FID column: written as attr_fid."""
    segs = [classify(m) for m in cms.read(data_dir / "cityjson/multilod/multi_lod.json")]
    out = tmp_path / "m.gpkg"
    cms.save(segs, out, attributes=True, level="polygon")
    g = pyogrio.read_dataframe(out)
    assert "attr_fid" in g.columns and "fid" not in g.columns
    for s in segs:
        rows = g[g["building_id"] == s.mesh.id]
        assert (rows["attr_fid"] == s.mesh.attributes["attributes"]["fid"]).all()
    # an attribute that is null in every building stays, as an empty column
    assert g["eindgeldigheid"].isna().all()


def test_mixed_nested_and_clashing_attributes(bag):
    """Mixed types become strings, nested values JSON, clashing names attr_<name>."""
    a, b, c = (s.mesh for s in bag[:3])
    given = [
        {"class": "house", "Area": 5, "height": 3, "tags": ["a", "b"], "mixed": 1, "obj": {"k": 1}},
        {"height": 3.5, "mixed": "one", "obj": {"k": [2]}},
        {"attr_class": "clash", "mixed": True},
    ]
    segs = [
        classify(m.replace(attributes={**m.attributes, "attributes": d, "parent_attributes": {}}))
        for m, d in zip((a, b, c), given)
    ]
    gdf = to_geodataframe(segs, attributes=True)
    extra = [col for col in gdf.columns if col not in COLUMNS and col != "geometry"]
    # "attr_class" is an attribute's own name: it keeps it, and "class" becomes attr_class_2
    assert extra == ["attr_class_2", "attr_Area", "height", "tags", "mixed", "obj", "attr_class"]
    per_b = gdf.groupby("building_id").first()
    assert per_b.loc[a.id, "attr_class_2"] == "house" and per_b.loc[c.id, "attr_class"] == "clash"
    assert gdf["height"].dtype == np.float64 and per_b.loc[a.id, "height"] == 3.0
    assert str(gdf["attr_Area"].dtype) == "Int64" and per_b.loc[a.id, "attr_Area"] == 5
    assert pd_isna(per_b.loc[b.id, "attr_Area"])
    assert json.loads(per_b.loc[a.id, "tags"]) == ["a", "b"]
    assert [per_b.loc[m.id, "mixed"] for m in (a, b, c)] == ["1", "one", "true"]
    assert json.loads(per_b.loc[b.id, "obj"]) == {"k": [2]}
    # the same from the helper alone
    cols = attribute_columns(given)
    assert list(cols) == extra


def pd_isna(v) -> bool:
    import pandas as pd

    return bool(pd.isna(v))
