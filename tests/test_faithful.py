"""What is read is what the file holds, and what is written is what was read and found.

* every model file of ../shared/data reads, and no surface is counted twice: the
  summed triangle area of each file equals the summed area of its *distinct*
  source polygons (duplicates found by their points, whatever their ids);
* every reader's sample goes through every writer, and the file written, read
  back by another tool (pyogrio for GIS layers, the official schemas and the
  package's own reader for models), carries the same area, classes and CRS.
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pyogrio
import pytest
from lxml import etree

from citymesh_seg.api import crs_string, expand_paths, segment_files
from citymesh_seg.io import open_stream, read, save
from citymesh_seg.polygons import newell

from .support import class_areas

#: relative tolerance of the area test: a warped (non-planar) ring triangulates to a
#: little more area than its Newell (projected) area; 1e-4 is a 13 cm warp of a 6 m wall
AREA_RTOL = 1e-4


def _model_files(data_dir):
    return [p for p in expand_paths([data_dir]) if "/pointcloud/" not in p]


def _distinct_polygon_area(mesh) -> tuple[float, int]:
    """Area of the distinct polygons of a mesh (holes subtracted) and the number of repeats."""
    seen = {}
    step = 1e-7 * max(float(np.ptp(mesh.vertices, axis=0).max()), 1e-9) if mesh.n_vertices else 1.0
    for p in mesh.polygons:
        key = tuple(sorted(map(tuple, np.round(np.concatenate(p.rings) / step).astype(np.int64))))
        if key not in seen:
            seen[key] = 0.5 * (np.linalg.norm(newell(p.rings[0])) - sum(np.linalg.norm(newell(h)) for h in p.rings[1:]))
    return float(sum(seen.values())), len(mesh.polygons) - len(seen)


def test_every_model_file_reads_without_counting_a_surface_twice(data_dir):
    files = _model_files(data_dir)
    assert len(files) >= 80
    logging.disable(logging.WARNING)
    try:
        bad, buildings = [], 0
        for path in files:
            tri = distinct = 0.0
            repeats = 0
            for mesh in open_stream(path, missing="skip"):
                buildings += 1
                tri += float(mesh.face_areas.sum())
                a, r = _distinct_polygon_area(mesh)
                distinct += a
                repeats += r
            if repeats or abs(tri - distinct) > AREA_RTOL * max(distinct, 1e-9):
                bad.append((path, tri, distinct, repeats))
    finally:
        logging.disable(logging.NOTSET)
    assert buildings > 1000
    assert not bad, "\n".join(
        f"{p}: triangles {t:.3f} m2, distinct polygons {d:.3f} m2, {r} repeated" for p, t, d, r in bad
    )


def test_a_double_sided_face_is_read_once(tmp_path):
    """A triangle soup with each face listed twice (front and back, as SketchUp
    exports) reads each face once; the copies are listed in ``skipped``."""
    from citymesh_seg import BuildingMesh, SourcePolygon

    sq = np.array([[0, 0, 0], [4, 0, 0], [4, 3, 0], [0, 3, 0]], float)
    wall = np.array([[0, 0, 0], [4, 0, 0], [4, 0, 2.5], [0, 0, 2.5]], float)
    polys = [
        SourcePolygon("a", (sq,)),
        SourcePolygon("a_back", (sq[::-1],)),
        SourcePolygon("w", (wall,)),
        SourcePolygon("w2", (np.roll(wall, 2, axis=0),), truth="WallSurface"),
    ]
    m = BuildingMesh.from_polygons("b", polys)
    assert len(m.polygons) == 2 and m.face_areas.sum() == pytest.approx(12 + 10)
    assert sorted(s[0] for s in m.skipped) == ["a_back", "w"]
    assert all("duplicate of polygon" in s[1] for s in m.skipped)
    assert {p.id: p.truth for p in m.polygons} == {"a": None, "w2": "WallSurface"}  # the labeled copy is kept


# ---------------------------------------------------------------- every reader x every writer
READERS = {
    "CityGML": "sample:neighbourhood.gml",
    "CityJSON": "sample:neighbourhood.city.json",
    "CityJSONSeq": "data:cityjson/citygml4j/lod2_buildings_as_CityJSON_features.jsonl",
    "Collada": "sample:neighbourhood.dae",
    "KML": "data:collada/kml-samples/macky-normal.kml",
    "Mesh": "data:psb/off/341.off",
}
WRITERS = [".gpkg", ".geojson", ".fgb", ".gml", ".city.json", ".seg", ".dae"]


@pytest.fixture(scope="module")
def segmented(data_dir, sample_dir):
    cache = {}

    def get(reader):
        if reader not in cache:
            where, _, name = READERS[reader].partition(":")
            path = (sample_dir if where == "sample" else data_dir) / name
            results, failures = segment_files([path])  # the defaults a user gets
            assert results and not failures
            cache[reader] = (path, results)
        return cache[reader]

    return get


@pytest.fixture(scope="module")
def gml_schema(citygml_schemas):
    return citygml_schemas["2.0"]


@pytest.mark.parametrize("suffix", WRITERS)
@pytest.mark.parametrize("reader", sorted(READERS))
def test_reader_writer_pair(reader, suffix, segmented, tmp_path, gml_schema):
    path, results = segmented(reader)
    out = tmp_path / f"out{suffix}"
    save(results, out)
    faces = sum(r.mesh.n_faces for r in results)
    area = sum(float(r.mesh.face_areas.sum()) for r in results)
    crs = results[0].mesh.source_crs or results[0].mesh.crs
    if suffix in (".gpkg", ".geojson", ".fgb"):
        info = pyogrio.read_info(out)
        g = pyogrio.read_dataframe(out)
        assert info["geometry_type"] in ("MultiPolygon Z", "3D MultiPolygon")
        if crs is not None:
            assert info["crs"] == crs_string(crs)
        else:  # GeoJSON without a crs member is WGS84 by definition (RFC 7946): what GDAL reports
            assert info["crs"] in ((None, "EPSG:4979", "OGC:CRS84") if suffix == ".geojson" else (None,))
        assert g["area"].sum() == pytest.approx(area, rel=1e-6)
        # the layer's class areas are the classification's (default level and per)
        got = g.groupby("class")["area"].sum().to_dict()
        want = {c: a for c, a in class_areas(results).items() if a > 0}
        assert set(got) >= set(want) and all(got[c] == pytest.approx(a, rel=1e-4) for c, a in want.items())
    elif suffix == ".seg":
        assert len(out.read_text().split()) == faces
    else:
        if suffix == ".gml":
            assert gml_schema.validate(etree.parse(str(out))), gml_schema.error_log
        if suffix == ".city.json":
            doc = json.loads(out.read_text())
            assert doc["type"] == "CityJSON" and doc["version"] == "2.0"
            assert ("referenceSystem" in doc.get("metadata", {})) == (crs is not None)
        back = list(read(out))
        # coordinates are written to the millimetre: the area may move by up to
        # half a millimetre times the perimeter of every triangle
        tri = [r.mesh.vertices[r.mesh.faces] for r in results]
        perimeter = sum(float(np.linalg.norm(t - np.roll(t, 1, axis=1), axis=2).sum()) for t in tri)
        assert abs(sum(float(m.face_areas.sum()) for m in back) - area) <= 5e-4 * perimeter + 1e-9 * area
        if crs is not None:
            assert all(m.crs is not None for m in back)
        if suffix != ".dae":  # the model writers keep the classes found (per polygon)
            got: dict = {}
            for m in back:
                for c in np.unique(m.truth):
                    got[c] = got.get(c, 0.0) + float(m.face_areas[m.truth == c].sum())
            want = {}
            for r in results:
                pc, _ = r.polygon_classes()
                fa = np.bincount(r.mesh.face_polygon, r.mesh.face_areas, len(r.mesh.polygons))
                for c in np.unique(pc):
                    want[c] = want.get(c, 0.0) + float(fa[pc == c].sum())
            assert set(got) == set(want)
            assert all(abs(got[c] - a) <= 5e-4 * perimeter + 1e-9 * a for c, a in want.items())
