"""One id rule for the XML writers (io/xmlids.py): ids that collide after sanitizing
("a b" and "a_b") get suffixes, so CityGML stays schema-valid and COLLADA references
stay unambiguous."""

from __future__ import annotations

import re

import numpy as np
import pyproj
import pytest
from lxml import etree

import citymesh_seg as cms
from citymesh_seg.io.xmlids import XmlIds, xml_id
from citymesh_seg.mesh import BuildingMesh
from citymesh_seg.polygons import SourcePolygon

NCNAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*\Z")
CRS = pyproj.CRS.from_epsg(25832)
#: building ids that become equal (or equal to generated ones) once sanitized
COLLIDING = ["a b", "a_b", "a_b_2", "1", "id_1", "a/b"]


def box(bid, k, poly_ids=(None,) * 6):
    """A unit cube at x = 3 k, its polygons classed ground, roof and four walls."""
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    p += [500000.0 + 3 * k, 5400000.0, 100.0]
    quads = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    cls = ["GroundSurface", "RoofSurface"] + ["WallSurface"] * 4
    return BuildingMesh.from_polygons(
        bid, [SourcePolygon(pid, (p[q],), truth=c) for pid, q, c in zip(poly_ids, quads, cls)], crs=CRS
    )


def ids_of(doc) -> list:
    return [v for el in doc.iter() for k, v in el.attrib.items() if k == "id" or k.endswith("}id")]


def test_xml_id_rule():
    assert [xml_id(s) for s in ("a b", "a_b", "1x", "", "é-1", "_x", "x.y-z")] == [
        "a_b",
        "a_b",
        "id_1x",
        "id_",
        "_-1",
        "_x",
        "x.y-z",
    ]
    ids = XmlIds(["Scene"])
    taken = [ids.take(s) for s in ["Scene", *COLLIDING, "a b"]]
    assert taken == ["Scene_2", "a_b", "a_b_2", "a_b_2_2", "id_1", "id_1_2", "a_b_3", "a_b_4"]
    assert all(NCNAME.match(t) for t in taken)


def test_many_copies_of_one_id_are_linear():
    """20 000 copies of one id get the next suffixes in order, without scanning again the
    ones below the last taken; a reserved or taken ``a_3`` is still skipped."""
    ids = XmlIds(["a_3"])
    assert [ids.take("a") for _ in range(3)] == ["a", "a_2", "a_4"]
    assert ids.take("a_5") == "a_5" and ids.take("a") == "a_6"
    tried = []
    real = ids.used.__class__

    class Counting(real):
        def __contains__(self, x):
            tried.append(x)
            return super().__contains__(x)

    ids.used = Counting(ids.used)
    taken = [ids.take("a") for _ in range(20_000)]
    assert taken == [f"a_{k}" for k in range(7, 20_007)]
    # two tries per copy (the last suffix taken, then the next): linear, where a scan
    # from _2 each time would try 20 000 * 10 000 names
    assert len(tried) == 40_000 and len(set(tried)) == 20_001


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_citygml_ids_colliding_after_sanitizing(tmp_path, citygml_schemas, version):
    """Buildings (and polygons) whose ids collide once sanitized: valid, every gml:id distinct,
    read back as distinct buildings."""
    meshes = [box(b, k) for k, b in enumerate(COLLIDING)]
    meshes.append(box("poly", len(meshes), poly_ids=["p 1", "p_1", "p_1_2", "p/1", None, None]))
    path = tmp_path / "c.gml"
    cms.save(meshes, path, version=version)
    doc = etree.parse(str(path))
    assert citygml_schemas[version].validate(doc), citygml_schemas[version].error_log
    ids = ids_of(doc)
    assert len(ids) == len(set(ids)) and all(NCNAME.match(i) for i in ids)
    back = list(cms.read(path))
    assert [m.id for m in back] == ["a_b", "a_b_2", "a_b_2_2", "id_1", "id_1_2", "a_b_3", "poly"]
    assert [p.id for p in back[-1].polygons][:4] == ["p_1", "p_1_2", "p_1_2_2", "p_1_3"]
    assert [m.n_faces for m in back] == [m.n_faces for m in meshes]


def test_collada_ids_unique_and_references_resolve(tmp_path):
    """Node ids that collide after sanitizing, or with the writer's own geometry, material and
    scene ids, get suffixes: every id once, every #reference to the element meant."""
    names = ["geom1", "geom0-positions", *COLLIDING, "Scene", "mat-RoofSurface", "eff-WallSurface"]
    meshes = [box(b, k) for k, b in enumerate(names)]
    path = tmp_path / "c.dae"
    cms.save(meshes, path, created="2026-01-01T00:00:00+00:00")
    doc = etree.parse(str(path))
    ids = ids_of(doc)
    assert len(ids) == len(set(ids)) and all(NCNAME.match(i) for i in ids)
    by_id = {el.get("id"): el for el in doc.iter() if el.get("id")}
    refs = [
        (el, v[1:])
        for el in doc.iter()
        for k, v in el.attrib.items()
        if k in ("url", "source", "target") and v.startswith("#")
    ]
    kinds = {
        "instance_geometry": "geometry",
        "instance_effect": "effect",
        "instance_material": "material",
        "instance_visual_scene": "visual_scene",
        "input": ("source", "vertices"),
        "accessor": "float_array",
    }
    for el, ref in refs:
        want = kinds[etree.QName(el).localname]
        assert etree.QName(by_id[ref]).localname in (want if isinstance(want, tuple) else (want,)), ref
    nodes = doc.getroot().findall(".//{*}visual_scene/{*}node")
    assert [n.get("name") for n in nodes] == names
    # read back: one building per node, each with its own geometry and classes
    back = list(cms.read(path))
    assert [m.id for m in back] == names
    classes = ["GroundSurface", "RoofSurface", "WallSurface"]
    assert [sorted(set(m.truth.tolist())) for m in back] == [classes] * len(names)
    assert all(
        np.allclose(b.real_vertices.min(axis=0), m.real_vertices.min(axis=0), atol=1e-3) for b, m in zip(back, meshes)
    )
