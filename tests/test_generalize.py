"""Issue 16: closed soups as Solids, --facets / --triangles, simplify, LoD0, generalize --to."""

from __future__ import annotations

import numpy as np
import pytest

import citymesh_seg as cms
from citymesh_seg.facets import facet_mesh, is_closed
from citymesh_seg.generalize import derive, lod0, merge_facets, simplify, snap_to_planes
from citymesh_seg.lod1 import footprint
from citymesh_seg.mesh import BuildingMesh
from citymesh_seg.polygons import SourcePolygon
from citymesh_seg.result import Segmentation
from citymesh_seg.validate import validate_mesh

from .conftest import DATA

T1, T2 = np.tan(np.radians(5.0)), np.tan(np.radians(6.5))


def _z(y):
    """Roof height of the bent-roof house: 5° up to y = 4, then 6.5° (a 1.5° bend)."""
    return np.where(y <= 4, 6 + y * T1, 6 + 4 * T1 + (y - 4) * T2)


def bent_roof_house() -> BuildingMesh:
    """A closed 10 × 8 m house whose roof bends by 1.5° at y = 4 (one planar region for
    ``planar``'s 5°, 2.6 cm off its plane: not one flat facet), with a 0.5 × 0.5 m square
    piece cut out of the first roof half (a polygon of its own, in the hole it leaves)."""
    zD, zE = float(_z(4.0)), float(_z(8.0))

    def P(pid, pts, holes=()):
        return SourcePolygon(pid, tuple(np.asarray(r, float) for r in (pts, *holes)))

    sq = np.array([[4.0, 1.0], [4.5, 1.0], [4.5, 1.5], [4.0, 1.5]])
    sq3 = np.c_[sq, _z(sq[:, 1])]
    polys = [
        P("ground", [(0, 0, 0), (0, 8, 0), (10, 8, 0), (10, 0, 0)]),
        P("front", [(0, 0, 0), (10, 0, 0), (10, 0, 6), (0, 0, 6)]),
        P("back", [(10, 8, 0), (0, 8, 0), (0, 8, zE), (10, 8, zE)]),
        P("left", [(0, 8, 0), (0, 0, 0), (0, 0, 6), (0, 4, zD), (0, 8, zE)]),
        P("right", [(10, 0, 0), (10, 8, 0), (10, 8, zE), (10, 4, zD), (10, 0, 6)]),
        P("roof1", [(0, 0, 6), (10, 0, 6), (10, 4, zD), (0, 4, zD)], [sq3[::-1]]),
        P("square", sq3),
        P("roof2", [(0, 4, zD), (10, 4, zD), (10, 8, zE), (0, 8, zE)]),
    ]
    return BuildingMesh.from_polygons("bent", polys, crs="EPSG:25832", attributes={"format": "Collada"})


def _roof_seg(mesh, square_class="RoofSurface"):
    """The segmentation with the classes the geometry gives (ground, walls, roof); the
    square piece gets ``square_class``."""
    seg = cms.segment_mesh(mesh, per="segment")
    cls = np.asarray(seg.classes).astype(object)
    square = np.flatnonzero([p.id == "square" for p in mesh.polygons])[0]
    cls[mesh.face_polygon == square] = square_class
    return Segmentation.build(mesh, seg.labels, cls.astype(str), seg.confidence, seg.normals, seg.method)


def _class_areas(model):
    out = {}
    for p, a in zip(model.polygons, np.bincount(model.face_polygon, model.face_areas, len(model.polygons))):
        out[p.truth] = out.get(p.truth, 0.0) + a
    return out


def test_fixture_is_a_closed_house_with_a_bent_roof():
    m = bent_roof_house()
    assert is_closed(m) and validate_mesh(m.replace(attributes={"geometry_types": ["Solid"]})) == []
    seg = _roof_seg(m)
    roof = np.asarray(seg.classes) == "RoofSurface"
    assert roof.sum() and len(np.unique(m.planar_regions[roof])) == 1  # one region for planar's 5°
    f = facet_mesh(seg)
    roof_polys = [p for p in f.polygons if p.truth == "RoofSurface"]
    assert len(roof_polys) > 2  # not flat within 1 cm: the roof stays triangles


def test_facets_project_a_region_within_the_planarity_onto_its_plane():
    """generalize.facets: the bent roof is 2.6 cm off its plane; with planarity 3 cm it is
    projected and written as one flat polygon (valid closed Solid), with the default 1 cm
    it stays triangles, as facet_mesh alone (no point moved) writes it."""
    from citymesh_seg.generalize import facets

    m = bent_roof_house()
    seg = _roof_seg(m)
    loose = facets(seg, planarity=0.03)
    assert [p.truth for p in loose.polygons].count("RoofSurface") == 1
    assert validate_mesh(loose) == [] and "Solid" in loose.attributes["geometry_types"]
    strict = facets(seg)
    assert [p.truth for p in strict.polygons].count("RoofSurface") > 1 and validate_mesh(strict) == []
    assert len(strict.polygons) == len(facet_mesh(seg).polygons)
    with pytest.raises(ValueError, match="planarity"):
        facets(seg, planarity=-1)


def test_simplify_merges_the_bent_roof_into_one_flat_facet():
    m = bent_roof_house()
    seg = _roof_seg(m)
    s = simplify(seg)
    assert sorted(p.truth for p in s.polygons) == ["GroundSurface", "RoofSurface"] + ["WallSurface"] * 4
    assert validate_mesh(s) == [] and "Solid" in s.attributes["geometry_types"]  # flat, closed, outward
    a0, a1 = _class_areas(facet_mesh(seg)), _class_areas(s)
    for c in a0:
        assert abs(a1[c] - a0[c]) < 0.05 * 36  # points moved < 5 cm along the 36 m perimeter
    fid, _ = merge_facets(seg)
    moved = np.linalg.norm(snap_to_planes(m, fid) - m.vertices, axis=1)
    assert 0.005 < moved.max() < 0.05  # the roof's points, by up to half the bend
    # with max_distance below the bend's 2.6 cm the roof's plane cannot take its points: triangles
    kept = simplify(seg, max_distance=0.01)
    assert len([p for p in kept.polygons if p.truth == "RoofSurface"]) > 1 and validate_mesh(kept) == []


def test_simplify_drops_a_small_facet_into_its_best_neighbour():
    """The 0.25 m² square labelled WallSurface (a classification error) is a facet of its
    own; simplify gives it to the roof (coplanar, the longest shared edge): RoofSurface."""
    m = bent_roof_house()
    seg = _roof_seg(m, "WallSurface")
    assert any(p.truth == "WallSurface" and np.ptp(p.rings[0][:, 2]) > 0 for p in facet_mesh(seg).polygons)
    fid, cls = merge_facets(seg)
    square = np.flatnonzero([p.id == "square" for p in m.polygons])[0]
    assert set(cls[m.face_polygon == square]) == {"RoofSurface"}
    s = simplify(seg)
    assert sorted(p.truth for p in s.polygons).count("RoofSurface") == 1
    assert _class_areas(s)["WallSurface"] == pytest.approx(10 * 6 + 10 * float(_z(8.0)) + 2 * 8 * 6 + 0.0, rel=0.05)
    # below min_area only: with min_area 0.1 m² the square stays a wall facet
    assert "WallSurface" in set(merge_facets(seg, min_area=0.1)[1][m.face_polygon == square])
    with pytest.raises(ValueError, match="angle"):
        simplify(seg, angle=95)


def test_closed_soup_is_written_as_solid(sample_dir, tmp_path, citygml_schemas):
    """The sample .dae (15 closed buildings of triangles): CityGML lod2Solid referencing the
    thematic surfaces' facets, valid against the 2.0 schema, read back as closed, outward
    Solids without problems; CityJSON Solids; --triangles keeps the 348 triangles."""
    from lxml import etree

    from citymesh_seg.cli import main

    dae = sample_dir / "neighbourhood.dae"
    gml, cj, tri = tmp_path / "f.gml", tmp_path / "f.city.json", tmp_path / "t.gml"
    assert main(["segment", str(dae), "-o", str(gml)]) == 0
    doc = etree.parse(str(gml))
    assert citygml_schemas["2.0"].validate(doc), citygml_schemas["2.0"].error_log
    text = gml.read_text()
    assert text.count("<bldg:lod2Solid>") == 15 and text.count("xlink:href") == 143
    back = list(cms.read(gml))
    assert sum(len(b.polygons) for b in back) == 143
    assert all("Solid" in b.attributes["geometry_types"] and validate_mesh(b) == [] for b in back)
    assert main(["segment", str(dae), "-o", str(cj)]) == 0
    import json

    geoms = [g for o in json.loads(cj.read_text())["CityObjects"].values() for g in o.get("geometry", [])]
    assert len(geoms) == 15 and {g["type"] for g in geoms} == {"Solid"}
    assert main(["segment", str(dae), "-o", str(tri), "--triangles"]) == 0
    assert sum(len(b.polygons) for b in cms.read(tri)) == 348 and "lod2Solid" not in tri.read_text()
    assert main(["segment", str(dae), "-o", str(tmp_path / "x.gpkg"), "--triangles"]) == 2


def test_open_soup_is_not_a_solid(data_dir):
    """A SketchUp export that is not closed keeps a MultiSurface of facets."""
    for m in cms.read(data_dir / "collada/gazebo/house_1.dae"):
        f = facet_mesh(cms.segment_mesh(m, per="segment"))
        assert not is_closed(m) and "Solid" not in (f.attributes.get("geometry_types") or ())


def test_lod0_footprint_and_roof_edge(sample_dir, tmp_path, citygml_schemas):
    """LoD0 of the sample buildings: the footprint at the ground facing down, the roof edge
    at the eaves facing up, their areas those of the footprint / the roof's outline;
    CityGML 2.0 lod0FootPrint + lod0RoofEdge, valid."""
    from lxml import etree

    from citymesh_seg.cli import main

    meshes = list(cms.read(sample_dir / "neighbourhood.gml"))
    for m in meshes:
        z = lod0(m)
        cls = np.asarray(m.truth)
        fp = [p for p in z.polygons if p.truth == "GroundSurface"]
        edge = [p for p in z.polygons if p.truth == "RoofSurface"]
        assert z.attributes["lod"] == 0 and len(fp) >= 1 and len(edge) >= 1
        a = np.bincount(z.face_polygon, z.face_areas, len(z.polygons))
        ground_area = sum(a[i] for i, p in enumerate(z.polygons) if p.truth == "GroundSurface")
        assert ground_area == pytest.approx(footprint(m).area, rel=1e-6)
        roof_z = m.real_vertices[m.faces[cls == "RoofSurface"]][:, :, 2].min()
        assert all(np.allclose(p.rings[0][:, 2] + z.origin[2], roof_z) for p in edge)
        normals = z.face_normals
        up = np.isin(z.face_polygon, [i for i, p in enumerate(z.polygons) if p.truth == "RoofSurface"])
        assert (normals[up, 2] > 0.999).all() and (normals[~up, 2] < -0.999).all()
    out = tmp_path / "lod0.gml"
    assert main(["generalize", str(sample_dir / "neighbourhood.gml"), "-o", str(out), "--to", "lod0"]) == 0
    assert citygml_schemas["2.0"].validate(etree.parse(str(out))), citygml_schemas["2.0"].error_log
    text = out.read_text()
    assert text.count("<bldg:lod0FootPrint>") == 15 and text.count("<bldg:lod0RoofEdge>") == 15


@pytest.mark.parametrize("to", ["facets", "simplified"])
def test_generalize_to_facets_and_simplified(sample_dir, data_dir, tmp_path, to, citygml_schemas):
    """generalize --to facets / simplified: the sample soup gives the CityGML sample's 143
    polygons as closed Solids; the NRW tile (its own classes) a GeoPackage whose area per
    class is the models' (read back with pyogrio), and fewer polygons when simplified."""
    import pyogrio
    from lxml import etree

    from citymesh_seg.cli import main

    out = tmp_path / f"{to}.gml"
    assert main(["generalize", str(sample_dir / "neighbourhood.dae"), "-o", str(out), "--to", to]) == 0
    assert citygml_schemas["2.0"].validate(etree.parse(str(out)))
    back = list(cms.read(out))
    assert sum(len(b.polygons) for b in back) == 143 and all(validate_mesh(b) == [] for b in back)
    nrw = data_dir / "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
    gpkg = tmp_path / f"{to}.gpkg"
    assert main(["generalize", str(nrw), "-o", str(gpkg), "--to", to]) == 0
    layer = pyogrio.read_dataframe(gpkg)
    models = [derive(m, to) for m in cms.read(nrw)]
    want = {}
    for x in models:
        for c, a in _class_areas(x).items():
            want[c] = want.get(c, 0.0) + a
    got = layer.groupby("class")["area"].sum()
    for c, a in want.items():
        assert got[c] == pytest.approx(a, rel=1e-6)
    assert set(layer["method"]) == {f"generalize {to}"}
    n_in = sum(len(m.polygons) for m in cms.read(nrw))
    n_out = sum(len(x.polygons) for x in models)
    assert n_out < n_in


def _model_files():
    """Every readable file under the shared data's collada, citygml and cityjson folders."""
    from citymesh_seg.inputs import expand_paths_found

    roots = [DATA / d for d in ("collada", "citygml", "cityjson")]
    if not all(r.is_dir() for r in roots):
        return []
    return [p for p, _ in expand_paths_found([str(r) for r in roots])]


@pytest.mark.parametrize("path", _model_files() or ["(no shared data)"], ids=lambda p: p.rsplit("/data/", 1)[-1])
def test_every_derived_model_of_a_valid_building_is_valid(path):
    """Every building of ../shared/data (Collada / KML, CityGML, CityJSON) whose input has
    no problem (validate) gives facets, simplified, LoD1 and LoD0 models without any either;
    a building that gives no LoD1 / LoD0 (no footprint, no height: CityEngine's tree fans and
    street plates) raises ValueError, which the command lists as a failure."""
    if path == "(no shared data)":
        pytest.skip("no shared data")
    try:
        meshes = list(cms.read(path))
    except cms.CityMeshError:
        pytest.skip("not readable (a file of the odd / invalid samples, or missing references)")
    bad = []
    for m in meshes:
        if validate_mesh(m):
            continue
        for to in ("facets", "simplified", "lod1", "lod0"):
            try:
                out = derive(m, to)
            except ValueError:
                assert to in ("lod1", "lod0"), (m.id, to)
                continue
            bad += [(m.id, to, p.code, p.detail) for p in validate_mesh(out)]
    assert bad == []
