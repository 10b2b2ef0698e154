"""Facts about the sample neighbourhood (the geometry, not the files)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pyproj
import pytest

import citymesh_seg as cms
from citymesh_seg import sample_data
from citymesh_seg.polygons import newell
from citymesh_seg.sample_data import neighbourhood

ORIGIN = np.array([692000.0, 5336000.0, 500.0])
CLASSES = {"RoofSurface", "WallSurface", "GroundSurface", "OuterCeilingSurface", "ClosureSurface"}
HALF_DEGREE = math.sin(math.radians(0.5))


@pytest.fixture(scope="module")
def hood():
    return neighbourhood()


@pytest.fixture(scope="module")
def by_name(hood):
    return {m.attributes["name"]: m for m in hood}


def _directed_edges(faces):
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def _volume(mesh):
    v, f = mesh.vertices, mesh.faces
    return float(np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0)


def _faces_of(mesh, truth):
    return np.flatnonzero(mesh.truth == truth)


def test_buildings_ids_and_roof_types(hood):
    assert len(hood) >= 12
    ids = [m.id for m in hood]
    assert len(set(ids)) == len(ids)
    assert all(i.startswith("bldg_") for i in ids)
    types = {m.attributes["roof_type"] for m in hood}
    assert {"flat", "gable", "hip", "shed", "mansard", "pyramid"} <= types
    names = " ".join(m.attributes["name"] for m in hood).lower()
    for word in ("l-shaped", "dormer", "overhang", "garage", "courtyard", "terrace", "passage"):
        assert word in names


def test_every_face_has_a_class_and_surface(hood):
    for m in hood:
        assert not m.skipped, m.skipped
        assert m.truth is not None and set(m.truth) <= CLASSES
        assert {"RoofSurface", "WallSurface", "GroundSurface"} <= set(m.truth)
        for i, p in enumerate(m.polygons):
            short = p.id.split("_")[2]
            assert p.id.startswith(m.id + "_") and short in {"roof", "wall", "ground", "ceiling", "closure"}
            assert p.truth_surface == f"{p.id}_surface"
            assert set(m.truth[m.face_polygon == i]) == {p.truth}
        assert len({p.id for p in m.polygons}) == len(m.polygons)


def test_watertight_and_outward(hood):
    for m in hood:
        d = _directed_edges(m.faces)
        und, counts = np.unique(np.sort(d, axis=1), axis=0, return_counts=True)
        assert (counts == 2).all(), f"{m.id}: edges used by {sorted(set(counts))} faces"
        # consistent orientation: each directed edge once, and its reverse once
        assert len(np.unique(d, axis=0)) == len(d), m.id
        rev = {tuple(e) for e in d[:, ::-1]}
        assert {tuple(e) for e in d} == rev, m.id
        assert _volume(m) > 0, m.id
        assert m.face_areas.min() > 1e-3, f"{m.id} has a sliver triangle"


@pytest.mark.parametrize(
    "name, volume",
    [
        ("Apartment block", 24 * 12 * 12.5),
        ("Garage", 3.5 * 6.5 * 2.8),
        ("Courtyard block", (30 * 26 - 14 * 12) * 10.5),
        ("Block with passage", 22 * 12 * 13 - 4 * 12 * 4.2),
        ("Office with overhang", 16 * 12 * 3.2 + 16 * 14 * (10.4 - 3.2)),
        ("Detached house", 12 * 9 * 6.2 + 12 * 0.5 * 9 * 4.5 * math.tan(math.radians(38))),
        ("Tower", 7 * 7 * 15 + 7 * 7 * 3.5 / 3),
    ],
)
def test_volumes(by_name, name, volume):
    assert _volume(by_name[name]) == pytest.approx(volume, rel=1e-9)


def test_polygons_planar_and_holes_reversed(hood):
    for m in hood:
        for p in m.polygons:
            ext = p.rings[0]
            n = newell(ext)
            n = n / np.linalg.norm(n)
            pts = np.concatenate(p.rings)
            dist = np.abs((pts - pts.mean(axis=0)) @ n)
            assert dist.max() < 1e-6, f"{p.id} is not planar ({dist.max():.2e} m)"
            for hole in p.rings[1:]:
                assert newell(hole) @ n < 0, f"hole of {p.id} runs the same way as its exterior"


def test_walls_vertical(hood):
    for m in hood:
        nz = m.face_normals[_faces_of(m, "WallSurface"), 2]
        assert len(nz) and (np.abs(nz) < HALF_DEGREE).all(), m.id


def test_roofs_face_up(hood):
    for m in hood:
        n = m.face_normals[_faces_of(m, "RoofSurface")]
        assert len(n) and (n[:, 2] > 0.3).all(), m.id
        if m.attributes["roof_type"] == "flat":
            assert (n[:, 2] > 0.999).all(), m.id
        else:
            assert (n[:, 2] < 0.999).any(), m.id


def test_pitches_realistic(by_name):
    for name in ("Detached house", "Villa", "Studio", "L-shaped farmhouse", "House with eaves", "Terrace row", "Tower"):
        n = by_name[name].face_normals[_faces_of(by_name[name], "RoofSurface")]
        pitch = np.degrees(np.arccos(n[:, 2]))
        assert ((pitch >= 20 - 1e-6) & (pitch <= 45 + 1e-6)).all(), (name, np.unique(pitch.round(3)))


def test_ground_at_base_facing_down(hood):
    for m in hood:
        g = _faces_of(m, "GroundSurface")
        assert len(g)
        assert (m.face_normals[g, 2] < -math.cos(math.radians(0.5))).all(), m.id
        z = m.real_vertices[m.faces[g]][..., 2]
        assert np.allclose(z, m.bounds[0, 2], atol=1e-9), m.id
        # nothing but the ground at the base height
        others = np.setdiff1d(np.arange(m.n_faces), g)
        centroid_z = m.face_centroids[others, 2] + m.origin[2]
        assert (centroid_z > m.bounds[0, 2] + 1e-6).all(), m.id


def test_outer_ceilings_face_down_above_base(hood):
    with_ceiling = []
    for m in hood:
        c = _faces_of(m, "OuterCeilingSurface")
        if len(c):
            with_ceiling.append(m.attributes["name"])
            assert (m.face_normals[c, 2] < -0.999).all(), m.id
            z = m.real_vertices[m.faces[c]][..., 2]
            assert (z > m.bounds[0, 2] + 2.0).all(), m.id
    assert {"Office with overhang", "House with eaves", "Block with passage"} <= set(with_ceiling)


def test_courtyard_holes_and_areas(hood, by_name):
    court = by_name["Courtyard block"]
    holed = [p for p in court.polygons if len(p.rings) > 1]
    assert {p.truth for p in holed} == {"GroundSurface", "RoofSurface"}
    # inner courtyard walls face the courtyard centre
    centre = np.array([court.face_centroids[:, 0].mean(), court.face_centroids[:, 1].mean()])
    walls = _faces_of(court, "WallSurface")
    to_centre = centre - court.face_centroids[walls, :2]
    facing = np.einsum("ij,ij->i", court.face_normals[walls, :2], to_centre)
    assert (facing > 0).sum() >= 4 and (facing < 0).sum() >= 4
    dormer = by_name["House with dormers"]
    assert any(len(p.rings) > 1 and p.truth == "RoofSurface" for p in dormer.polygons)
    for m in hood:
        poly_area = sum(p.area for p in m.polygons)
        assert m.face_areas.sum() == pytest.approx(poly_area, rel=1e-9), m.id
        per_poly = np.bincount(m.face_polygon, m.face_areas, len(m.polygons))
        assert np.allclose(per_poly, [p.area for p in m.polygons], rtol=1e-9), m.id


def test_deterministic(hood):
    again = neighbourhood()
    assert [m.id for m in again] == [m.id for m in hood]
    for a, b in zip(hood, again):
        for name in ("vertices", "faces", "origin", "face_polygon", "truth", "truth_surface"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (a.id, name)
        assert [p.id for p in a.polygons] == [p.id for p in b.polygons]


def test_no_overlap_in_plan(hood):
    for a, b in itertools.combinations(hood, 2):
        (ax0, ay0, _), (ax1, ay1, _) = a.bounds
        (bx0, by0, _), (bx1, by1, _) = b.bounds
        assert ax1 < bx0 or bx1 < ax0 or ay1 < by0 or by1 < ay0, (a.id, b.id)


def test_crs_and_coordinates(hood):
    bases = set()
    for m in hood:
        assert m.crs == pyproj.CRS("EPSG:25832")
        lo, hi = m.bounds
        assert (lo[:2] >= ORIGIN[:2]).all() and (hi[:2] <= ORIGIN[:2] + 250).all(), m.id
        assert 500.0 <= lo[2] <= 503.0 and hi[2] < lo[2] + 25, m.id
        bases.add(round(lo[2], 2))
        assert (np.abs(m.vertices) < 100).all()  # local coordinates stay small
    assert len(bases) >= 5


def test_realistic_sizes(by_name):
    for name in ("Detached house", "Villa", "Studio", "Town house", "House with dormers", "House with eaves"):
        m = by_name[name]
        g = m.real_vertices[m.faces[_faces_of(m, "GroundSurface")]].reshape(-1, 3)
        walls = m.real_vertices[m.faces[_faces_of(m, "WallSurface")]].reshape(-1, 3)
        span = np.linalg.norm(g[:, None, :2] - g[None, :, :2], axis=2).max()  # diagonal
        assert 8 * math.sqrt(2) <= span <= 15 * math.sqrt(2), (name, span)
        eave = np.median(walls[:, 2]) - m.bounds[0, 2]
        assert 0 < eave and m.bounds[1, 2] - m.bounds[0, 2] < 15, name


def test_main_writes_the_three_formats_and_they_read_back(tmp_path):
    out = tmp_path / "out"
    assert sample_data.main([str(out)]) == 0
    hood = neighbourhood()
    n_faces = sum(m.n_faces for m in hood)
    for name in ("neighbourhood.gml", "neighbourhood.city.json"):
        back = list(cms.read(out / name))
        assert [m.id for m in back] == [m.id for m in hood]
        assert sum(len(m.polygons) for m in back) == sum(len(m.polygons) for m in hood)
        for a, b in zip(hood, back):
            assert b.truth_polygon_counts() == a.truth_polygon_counts()
            assert b.crs.to_epsg() == 25832
            assert abs(b.face_areas.sum() - a.face_areas.sum()) < 1e-3 * a.face_areas.sum()
    dae = list(cms.read(out / "neighbourhood.dae"))
    assert len(dae) == len(hood) and sum(m.n_faces for m in dae) == n_faces
    assert dae[0].attributes["up_axis"] == "Y_UP" and dae[0].attributes["unit_meter"] == 0.01
    # placed through its geographic_location: back in the UTM zone, within a few cm of the source
    lo = np.min([m.bounds[0] for m in dae], axis=0)
    lo_src = np.min([m.bounds[0] for m in hood], axis=0)
    assert np.abs(lo[:2] - lo_src[:2]).max() < 0.5
    # some faces were written reversed, as SketchUp exports do
    flips = sample_data.flip_masks(hood)
    frac = sum(k.sum() for k in flips) / n_faces
    assert 0.02 < frac < 0.25


def test_committed_sample_data_is_what_the_generator_writes(tmp_path, sample_dir):
    out = tmp_path / "regen"
    sample_data.main([str(out)])
    for name in ("neighbourhood.gml", "neighbourhood.city.json", "neighbourhood.dae"):
        assert (sample_dir / name).read_bytes() == (out / name).read_bytes(), f"run `make sample-data`: {name}"
    assert sum(p.stat().st_size for p in sample_dir.iterdir()) < 1_000_000
