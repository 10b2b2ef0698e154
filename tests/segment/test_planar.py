"""Planar facets by region growing."""

from __future__ import annotations

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.sample_data import neighbourhood
from citymesh_seg.segment import get_segmenter


def same_partition(a, b):
    """True when labels a and b split the faces identically (up to renaming)."""
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def test_recovers_every_facet_of_the_neighbourhood():
    for m in neighbourhood():
        labels = get_segmenter("planar").fit_predict(m)
        assert same_partition(labels, m.face_polygon), m.id


def test_recovers_facets_from_the_collada_triangle_soup(sample_dir):
    """The sample Collada has no polygons (one per triangle) and 10% flipped faces; the
    facets found are exactly the CityGML polygons of the same buildings."""
    gml = {m.id: m for m in cms.read(sample_dir / "neighbourhood.gml")}
    for m in cms.read(sample_dir / "neighbourhood.dae"):
        labels = get_segmenter("planar").fit_predict(m)
        # every region is planar: all its vertices within 1 cm of its best plane
        for s in np.unique(labels):
            pts = m.vertices[m.faces[labels == s]].reshape(-1, 3)
            c = pts.mean(axis=0)
            n = np.linalg.svd(pts - c)[2][-1]
            assert np.abs((pts - c) @ n).max() < 0.01
        # and regions are maximal: two adjacent regions never share a plane
        p = m.face_adjacency
        cross = labels[p[:, 0]] != labels[p[:, 1]]
        d = np.degrees(m.dihedral_angles[cross])
        assert (np.minimum(d, 180 - d) > 5 - 1e-6).all()
        assert labels.max() + 1 == len(gml[m.id].polygons), m.id


def test_curved_surface_does_not_become_one_region():
    """A cylinder's side bends by 360/n° per face: with angle_tol above that, pairwise
    joins chain all around, but the plane fit splits it into planar-enough regions."""
    n = 64
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring0 = np.c_[10 * np.cos(t), 10 * np.sin(t), np.zeros(n)]
    ring1 = ring0 + [0, 0, 5]
    v = np.r_[ring0, ring1]
    i = np.arange(n)
    j = (i + 1) % n
    f = np.r_[np.c_[i, j, j + n], np.c_[i, j + n, i + n]]
    m = cms.BuildingMesh("cyl", v, f)
    labels = get_segmenter("planar", angle_tol=8.0, distance_tol=0.1, min_area=0.0).fit_predict(m)
    assert labels.max() + 1 > 4
    for s in np.unique(labels):
        pts = v[f[labels == s]].reshape(-1, 3)
        c = pts.mean(axis=0)
        nrm = np.linalg.svd(pts - c)[2][-1]
        assert np.abs((pts - c) @ nrm).max() < 0.1 + 1e-9


def test_small_regions_merge_into_most_similar_neighbour(data_dir):
    m = next(cms.read(data_dir / "citygml/berlin/berlin_open_data_sample_data.citygml"))
    labels = get_segmenter("planar", min_area=5.0).fit_predict(m)
    area = np.bincount(labels, m.face_areas)
    assert (area >= 5.0).all()
    with pytest.raises(ValueError, match="angle_tol"):
        get_segmenter("planar", angle_tol=0).fit(m)


@pytest.mark.parametrize(
    "rel",
    [
        "citygml/nrw/LoD2_32_280_5657_1_NW.gml",
        "citygml/berlin/berlin_open_data_sample_data.citygml",
        "citygml/plateau/52397519_bldg_6697_op.gml",
        "collada/cityengine/virtualCity.dae",
        "collada/gazebo",
    ],
)
def test_planar_regions_grown_together_equal_regions_grown_alone(data_dir, rel):
    """``cache_planar_regions`` (a chunk's buildings in one pass) gives every mesh the
    labels of ``planar`` run on it alone, for the defaults and for relative
    tolerances; the cached labels are what the default ``planar`` run returns."""
    from citymesh_seg.segment.planar import PlanarRegions, cache_planar_regions

    path = data_dir / rel
    files = sorted(path.rglob("*.dae")) if path.is_dir() else [path]  # the Gazebo models: soups
    meshes = [m for f in files for m in cms.read(f) if m.n_faces][:60]
    fresh = [m.replace() for m in meshes]  # no caches
    cache_planar_regions(meshes)
    assert len(meshes) > 1 and all("planar_regions" in vars(m) for m in meshes)
    n_regions = 0
    for m, f in zip(meshes, fresh):
        alone = PlanarRegions().fit(f).labels_
        assert np.array_equal(m.planar_regions, alone), m.id
        assert np.array_equal(get_segmenter("planar").fit(m).labels_, alone)
        n_regions += alone.max() + 1
    assert n_regions > 2 * len(meshes)  # real buildings: several facets each
    relative = PlanarRegions(relative=True, distance_tol=0.01, min_area=0.001, angle_tol=3)
    for f, lab in zip(fresh, relative._fit_many(fresh)):
        assert np.array_equal(cms.segment.base.contiguous_labels(lab), relative.fit(f.replace()).labels_), f.id
