"""GIS layers say what the classification found: the layer's area per class equals the
faces' area per class, on every labeled file in ../shared/data (kmeans++, the default)."""

from __future__ import annotations

import logging

import numpy as np
import pyogrio
import pytest
import shapely

import citymesh_seg as cms
from citymesh_seg import georef
from citymesh_seg.pipeline import segment_mesh
from citymesh_seg.polygons import _ring_newell_vectors
from citymesh_seg.sample_data import neighbourhood

from ..support import class_areas

#: at most this many labeled buildings per file (spread over the file) keep the test fast
PER_FILE = 40


def _model_files(data):
    files = sorted(p for p in (data / "citygml").rglob("*") if p.suffix in (".gml", ".citygml"))
    files += sorted(p for p in (data / "cityjson").rglob("*") if p.is_file() and p.name.endswith((".json", ".jsonl")))
    return files


def _labeled(path):
    """The labeled buildings of a file (those with semantic surfaces), at most PER_FILE, evenly spread."""
    logging.disable(logging.WARNING)  # "no CRS in the file" is expected for some of them
    try:
        meshes = [m for m in cms.read(path) if m.truth is not None]
    finally:
        logging.disable(logging.NOTSET)
    idx = np.unique(np.linspace(0, len(meshes) - 1, min(len(meshes), PER_FILE)).round().astype(int))
    return [meshes[i] for i in idx] if meshes else []


def _area_3d(geoms) -> np.ndarray:
    """3D area (holes subtracted) of each MultiPolygon Z, in the units of the coordinates."""
    _, coords, (ring_off, poly_off, feat_off) = shapely.to_ragged_array(geoms, include_z=True)
    ring_area = 0.5 * np.linalg.norm(_ring_newell_vectors(coords, ring_off[:-1]), axis=1)
    exterior = np.zeros(len(ring_off) - 1, bool)
    exterior[poly_off[:-1]] = True
    poly_area = np.add.reduceat(np.where(exterior, ring_area, -ring_area), poly_off[:-1])
    return np.add.reduceat(poly_area, feat_off[:-1])


@pytest.fixture(scope="module")
def labeled_files(data_dir):
    files = [(p, _labeled(p)) for p in _model_files(data_dir)]
    files = [(p, ms) for p, ms in files if ms]
    # every labeled file of the shared data is covered (the count guards against a silent loss)
    assert len(files) >= 30 and {p.parent.name for p, _ in files} >= {"berlin", "nrw", "3dbag", "zurich", "plateau"}
    return files


def test_layer_class_areas_equal_face_class_areas_on_every_labeled_file(labeled_files, tmp_path):
    for path, meshes in labeled_files:
        segs = [segment_mesh(m, "kmeans++", random_state=0) for m in meshes]
        want = class_areas(segs)
        # a geographic input (PLATEAU) is written in its metric CRS so that areas can be measured
        to_crs = meshes[0].crs if georef.is_geographic(meshes[0].source_crs) else None
        for level in ("segment", "polygon"):
            out = tmp_path / f"{path.stem}_{level}.gpkg"
            cms.save(segs, out, level=level, to_crs=to_crs)
            g = pyogrio.read_dataframe(out)
            got = g.groupby("class")["area"].sum().to_dict()
            assert set(got) == set(want), (path.name, level)
            for c, a in want.items():
                # the issue asks for 0.01 %; the sums are equal up to rounding
                assert got[c] == pytest.approx(a, rel=1e-9, abs=1e-9), (path.name, level, c)
            # the geometry is what the area column says; a source polygon that is not plane
            # (Lyon's roofs) is written as the file gives it, and the area of its rings differs
            # from its triangles' by up to 1e-4
            geom = g.assign(a3=_area_3d(g.geometry.values)).groupby("class")["a3"].sum()
            for c, a in want.items():
                assert geom[c] == pytest.approx(a, rel=2e-4, abs=1e-6), (path.name, level, c)
            assert g["surface_id"].is_unique, (path.name, level)
            # every face of a feature has its class: a (segment, class) is one feature
            key = ["building_id", "segment", "class"] + (["polygon_id"] if level == "polygon" else [])
            assert not g.duplicated(key).any(), (path.name, level)


def test_neighbourhood_demo_class_areas(tmp_path):
    """The issue's figures: the segment layer said roofs 1836.8 m², walls 9884.6 m² and no
    outer ceiling; the faces say 3155.3 / 7623.0 / 97.6."""
    segs = [segment_mesh(m, "kmeans++") for m in neighbourhood()]
    want = class_areas(segs)
    assert want["RoofSurface"] == pytest.approx(3155.3, abs=0.1)
    assert want["WallSurface"] == pytest.approx(7623.0, abs=0.1)
    assert want["OuterCeilingSurface"] == pytest.approx(97.6, abs=0.1)
    out = tmp_path / "n.gpkg"
    cms.save(segs, out)
    g = pyogrio.read_dataframe(out)
    got = g.groupby("class")["area"].sum()
    for c, a in want.items():
        assert got[c] == pytest.approx(a, rel=1e-9)
    # a segment whose faces have two classes is two features, with ids .../segment<k>/<class>
    multi = g[g.duplicated(["building_id", "segment"], keep=False)]
    assert len(multi) and multi["surface_id"].str.fullmatch(r".+/segment\d+/[A-Za-z]+Surface").all()
    single = g.drop(multi.index)
    assert single["surface_id"].str.fullmatch(r".+/segment\d+").all()


def test_per_segment_classification_gives_one_feature_per_segment(data_dir, tmp_path):
    meshes = list(cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"))[:30]
    segs = [segment_mesh(m, "kmeans++", per="segment", random_state=0) for m in meshes]
    out = tmp_path / "s.gpkg"
    cms.save(segs, out)
    g = pyogrio.read_dataframe(out)
    assert len(g) == sum(s.n_segments for s in segs)
    assert set(g["surface_id"]) == {f"{s.mesh.id}/segment{k}" for s in segs for k in range(s.n_segments)}
    for s in segs:
        rows = g[g["building_id"] == s.mesh.id].set_index("segment")
        np.testing.assert_array_equal(rows.loc[np.arange(s.n_segments), "class"], s.segments["class"])
        np.testing.assert_allclose(rows.loc[np.arange(s.n_segments), "area"], s.segments["area"], rtol=1e-12)
