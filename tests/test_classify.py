"""Roof / wall / ground classification on real labeled files and on the sample neighbourhood."""

from __future__ import annotations

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.classes import SurfaceClass
from citymesh_seg.classify import classify, vote
from citymesh_seg.sample_data import neighbourhood

MAIN = (SurfaceClass.ROOF.value, SurfaceClass.WALL.value, SurfaceClass.GROUND.value)
# honest exceptions (see issue 3): libcitygml labels two vertical gables RoofSurface;
# LoD3 reveals of windows and doors are WallSurface by convention although horizontal
EXCEPTIONS = {
    "libcitygml/b1_lod2_cs_w_sem.gml": 0.9,
    "fzk/FZK-Haus-LoD3-KIT-IAI-KHH-B36-V1__v3.gml": 0.98,
    "sig3d/v2/Building_LOD3-EPSG25832.gml": 0.98,
}


def polygon_accuracy(path, **opts):
    tot = ok = 0.0
    for m in cms.read(path, **opts):
        if m.truth is None:
            continue
        seg = classify(m.without_truth())
        pc, _ = seg.polygon_classes()
        for p, c in zip(m.polygons, pc):
            if p.truth in MAIN:
                tot += p.area
                ok += p.area * (c == p.truth)
    return ok / tot if tot else None


def labeled_citygml(data):
    return sorted(p for p in (data / "citygml").rglob("*") if p.suffix in (".gml", ".citygml"))


def test_polygon_accuracy_on_every_labeled_citygml(data_dir):
    seen = 0
    for path in labeled_citygml(data_dir):
        acc = polygon_accuracy(path)
        if acc is None:
            continue
        seen += 1
        name = str(path.relative_to(data_dir / "citygml"))
        print(f"{name}: area-weighted polygon accuracy {acc:.5f}")
        assert acc >= EXCEPTIONS.get(name, 0.995), name
    assert seen >= 20


LABELED_CITYJSON = [
    "zurich/zurich_subset_lod2.json",
    "rotterdam/rotterdam_subset.json",
    "citygml4j/lod2_buildings_v2.json",
    "denhaag/DH_01_subs.city.json",
    "3dbag/5870_ext.jsonl",
    "multilod/multi_lod.json",
]


@pytest.mark.parametrize("name", LABELED_CITYJSON)
def test_polygon_accuracy_on_labeled_cityjson(data_dir, name):
    acc = polygon_accuracy(data_dir / "cityjson" / name)
    if acc is None:
        pytest.skip(f"{name} carries no roof/wall/ground semantics")
    print(f"{name}: area-weighted polygon accuracy {acc:.5f}")
    assert acc >= 0.995


def test_collada_sample_with_flipped_faces(sample_dir):
    """The sample Collada has 10% of its faces reversed (as SketchUp writes them); after
    orientation repair, face-level accuracy by area is at least 0.99."""
    tot = ok = 0.0
    for m in cms.read(sample_dir / "neighbourhood.dae"):
        seg = classify(m.without_truth())
        tot += m.face_areas.sum()
        ok += m.face_areas[seg.classes == m.truth].sum()
    print(f"Collada sample face accuracy {ok / tot:.5f}")
    assert ok / tot >= 0.99


def test_walls_vertical_everywhere(data_dir):
    """Every face whose outward normal is within 2° of horizontal is a wall, on every building."""
    for m in cms.read(data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"):
        seg = classify(m.without_truth())
        near = np.abs(seg.normals[:, 2]) < np.sin(np.radians(2))
        assert (seg.classes[near] == "WallSurface").all()
        assert (seg.classes[seg.normals[:, 2] > np.sin(np.radians(10))] == "RoofSurface").all()


def test_classification_never_reads_truth(data_dir):
    m = next(cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"))
    a, b = classify(m), classify(m.without_truth())
    np.testing.assert_array_equal(a.classes, b.classes)
    np.testing.assert_array_equal(a.confidence, b.confidence)


def test_sample_neighbourhood_every_face_right_including_ceilings():
    total = 0
    for m in neighbourhood():
        seg = classify(m.without_truth())
        np.testing.assert_array_equal(seg.classes, m.truth, err_msg=m.id)
        total += (seg.classes == "OuterCeilingSurface").sum()
    assert total >= 8  # overhang, eaves and passage ceilings


def test_flipped_faces_do_not_change_classes(data_dir):
    m = next(cms.read(data_dir / "citygml/fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml"))
    f = m.faces.copy()
    f[::2] = f[::2][:, [0, 2, 1]]
    flipped = m.replace(faces=f)
    np.testing.assert_array_equal(classify(flipped).classes, classify(m).classes)


def test_segment_vote_and_figures(data_dir):
    m = next(cms.read(data_dir / "citygml/fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml"))
    # one segment for the whole house: the majority class by area wins everywhere
    seg = classify(m, np.zeros(m.n_faces, np.int64), per="segment")
    areas = classify(m).class_areas()
    assert set(seg.classes) == {max(areas, key=areas.get)}
    assert seg.confidence[0] == pytest.approx(max(areas.values()) / sum(areas.values()))
    # per polygon: figures of each segment
    seg = classify(m)
    s = seg.segments
    assert s["area"].sum() == pytest.approx(m.face_areas.sum())
    walls = s["class"] == "WallSurface"
    assert np.allclose(s["slope"][walls], 90, atol=1)
    az = np.sort(np.round(s["azimuth"][walls]).astype(int) % 360)
    # the house's four walls face four directions 90° apart
    d = np.diff(np.unique(az))
    assert len(np.unique(az)) == 4 and np.allclose(d, 90, atol=2)
    g = s["class"] == "GroundSurface"
    assert np.isnan(s["azimuth"][g]).all() and np.allclose(s["slope"][g], 0)
    assert (s["z_min"] <= s["z_max"]).all() and s["z_min"].min() == pytest.approx(m.bounds[0, 2])


def test_vote_is_area_weighted():
    labels = np.array([0, 0, 0, 1])
    classes = np.array(["A", "B", "B", "A"])
    cls, share = vote(labels, classes, np.array([10.0, 1.0, 1.0, 1.0]))
    assert cls.tolist() == ["A", "A", "A", "A"] and share[0] == pytest.approx(10 / 12)


def test_classes_of_many_buildings_at_once_equal_one_call_each(data_dir, sample_dir):
    """``cache_face_classes`` (the rays, regions and votes of 32 buildings back to back,
    as ``batch`` runs them) gives each building the classes, confidences and dtype of
    its own ``face_classes`` call: the sample houses (ceilings of the overhang and the
    passage), Berlin and the CityEngine soups; a ray never meets another building."""
    from citymesh_seg.classify import cache_face_classes, face_classes
    from citymesh_seg.orient import orient_meshes

    paths = [
        sample_dir / "neighbourhood.gml",
        data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml",
        data_dir / "collada/cityengine/virtualCity.dae",
    ]
    own = [face_classes(m)[:2] for p in paths for m in cms.read(p)]
    meshes = [m for p in paths for m in cms.read(p)]
    for i in range(0, len(meshes), 32):
        orient_meshes(meshes[i : i + 32])
        cache_face_classes(meshes[i : i + 32])
    assert all(len(vars(m)["_face_classes"]) == 1 for m in meshes if m.n_faces)
    counts = {}
    for m, (cls, conf) in zip(meshes, own, strict=True):
        got, got_conf, _ = face_classes(m)
        assert got.dtype == cls.dtype and np.array_equal(got, cls) and np.array_equal(got_conf, conf)
        for c in np.unique(cls):
            counts[c] = counts.get(c, 0) + int((cls == c).sum())
    assert counts[SurfaceClass.OUTER_CEILING] > 0
    assert counts["GroundSurface"] > 100 and counts["RoofSurface"] > 100
