"""The surface-class table (citymesh_seg/classes.py) is the one place of class names,
short names, CityGML 2.0 support, LAS codes and colours: every module agrees with it."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import numpy as np
import pyproj
import pytest
from lxml import etree

import citymesh_seg as cms
from citymesh_seg import classes
from citymesh_seg.classes import NAMES, OTHER_COLOR, TABLE, SurfaceClass, from_alias, from_las, las_code
from citymesh_seg.classify import CLASSES, classify
from citymesh_seg.io.citygml.elements import THEMATIC
from citymesh_seg.mesh import BuildingMesh
from citymesh_seg.polygons import SourcePolygon
from citymesh_seg.render import CLASS_COLORS

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_GML = ROOT / "sample_data" / "neighbourhood.gml"
CRS = pyproj.CRS.from_epsg(25832)


@pytest.fixture(scope="module")
def sample():
    """The buildings of the sample neighbourhood and their classification per face."""
    meshes = list(cms.read(SAMPLE_GML))
    return meshes, [classify(m) for m in meshes]


def strip(mesh, n):
    """One building of ``n`` unit squares side by side (x = 2 i), real coordinates in EPSG:25832."""
    rings = [
        np.array([[2.0 * i, 0, 0], [2.0 * i + 1, 0, 0], [2.0 * i + 1, 1, 0], [2.0 * i, 1, 0]])
        + [500000.0, 5400000.0, 100.0]
        for i in range(n)
    ]
    return BuildingMesh.from_polygons(mesh, [SourcePolygon(f"{mesh}_p{i}", (r,)) for i, r in enumerate(rings)], crs=CRS)


def test_members_are_their_names():
    assert SurfaceClass.ROOF == "RoofSurface" and {"RoofSurface": 1}[SurfaceClass.ROOF] == 1
    assert str(SurfaceClass.OUTER_CEILING) == f"{SurfaceClass.OUTER_CEILING}" == "OuterCeilingSurface"
    a = np.array(list(SurfaceClass))
    assert a.dtype.kind == "U" and a.tolist() == list(NAMES)
    assert np.full(2, SurfaceClass.WALL, dtype=object).astype(str).tolist() == ["WallSurface"] * 2
    assert cms.SURFACE_CLASSES == NAMES and len(set(NAMES)) == len(NAMES) == 11
    assert set(TABLE) == set(SurfaceClass)


def test_citygml_reader_takes_exactly_the_table_as_thematic(tmp_path):
    """Every class of the table is a thematic surface to the reader, and nothing else is."""
    assert THEMATIC == set(NAMES)

    def square(i):  # unit squares side by side
        return " ".join(f"{2 * i + x} {y} 0" for x, y in ((0, 0), (1, 0), (1, 1), (0, 1), (0, 0)))

    names = [*NAMES, "SolarPanelSurface"]  # the last one is no class
    surfaces = "".join(
        f'<bldg:boundedBy><bldg:{c} gml:id="s{i}"><bldg:lod2MultiSurface><gml:MultiSurface><gml:surfaceMember>'
        f'<gml:Polygon gml:id="p{i}"><gml:exterior><gml:LinearRing><gml:posList srsDimension="3">{square(i)}'
        f"</gml:posList></gml:LinearRing></gml:exterior></gml:Polygon></gml:surfaceMember></gml:MultiSurface>"
        f"</bldg:lod2MultiSurface></bldg:{c}></bldg:boundedBy>"
        for i, c in enumerate(names)
    )
    path = tmp_path / "all.gml"
    path.write_text(
        '<core:CityModel xmlns:core="http://www.opengis.net/citygml/2.0" '
        'xmlns:bldg="http://www.opengis.net/citygml/building/2.0" xmlns:gml="http://www.opengis.net/gml">'
        f'<core:cityObjectMember><bldg:Building gml:id="b">{surfaces}</bldg:Building>'
        "</core:cityObjectMember></core:CityModel>"
    )
    (m,) = list(cms.read(path, crs="EPSG:25832"))
    assert [p.truth for p in m.polygons] == [*NAMES, None]


def test_real_citygml_classes_are_in_the_table(data_dir):
    """Real files, LoD 2 and 3 (openings, closure surfaces): every class read is a SurfaceClass."""
    seen = set()
    for name in (
        "nrw/LoD2_32_280_5657_1_NW.gml",
        "sig3d/v2/Building_LOD3-EPSG25832.gml",
        "berlin/berlin_open_data_sample_data.citygml",
    ):
        for m in cms.read(data_dir / "citygml" / name):
            seen.update(m.truth.tolist())
    seen.discard("")
    assert seen <= set(NAMES)
    assert {"RoofSurface", "WallSurface", "GroundSurface", "ClosureSurface", "Window", "Door"} <= seen


def test_every_class_classify_gives_has_a_colour(sample):
    _, segs = sample
    found = set(np.concatenate([s.classes for s in segs]).tolist())
    assert {"RoofSurface", "WallSurface", "GroundSurface", "OuterCeilingSurface"} <= found <= set(CLASSES)
    assert set(CLASSES) <= set(classes.class_colors())
    for c in CLASSES:
        assert CLASS_COLORS[c] == SurfaceClass(c).color != OTHER_COLOR
    assert list(CLASS_COLORS) == list(CLASSES)  # the legend's order
    assert len(set(classes.class_colors().values())) == len(classes.class_colors())  # tell classes apart
    assert classes.color("") == classes.color("+Extension") == classes.color("FloorSurface") == OTHER_COLOR


def _load_style(monkeypatch):
    """The plugin's style module with stand-ins for the qgis modules (its palette is pure Python)."""
    qgis, core, pyqt, gui = (types.ModuleType(n) for n in ("qgis", "qgis.core", "qgis.PyQt", "qgis.PyQt.QtGui"))
    for name in (
        "QgsCategorizedSymbolRenderer",
        "QgsFeatureRequest",
        "QgsFillSymbol",
        "QgsProcessingLayerPostProcessorInterface",
        "QgsRendererCategory",
        "QgsVectorLayer",
        "QgsWkbTypes",
    ):
        setattr(core, name, type(name, (), {}))
    gui.QColor = type("QColor", (), {})
    for mod in (qgis, core, pyqt, gui):
        monkeypatch.setitem(sys.modules, mod.__name__, mod)
    spec = importlib.util.spec_from_file_location(
        "_style_under_test", ROOT / "qgis_plugin" / "citymesh_seg_qgis" / "style.py"
    )
    style = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(style)
    return style


def test_qgis_palette_is_the_render_palette(monkeypatch):
    colors, other = _load_style(monkeypatch).class_colors()
    assert colors == CLASS_COLORS and list(colors) == list(CLASS_COLORS) and other == OTHER_COLOR


def test_collada_materials_have_the_table_colours(sample, tmp_path):
    """The COLLADA writer's material colours are the table's hex colours, as floats."""
    meshes, segs = sample
    path = tmp_path / "s.dae"
    cms.save([segs[0], meshes[1]], path, created="2026-01-01T00:00:00+00:00")
    root = etree.parse(str(path)).getroot()
    effects = {e.get("id"): e for e in root.iter("{*}effect")}
    written = {}
    for mat in root.iter("{*}material"):
        eff = effects[mat.find("{*}instance_effect").get("url")[1:]]
        rgba = [float(x) for x in eff.find(".//{*}diffuse/{*}color").text.split()]
        written[mat.get("name")] = "#" + "".join(f"{round(x * 255):02x}" for x in rgba[:3])
    assert {"RoofSurface", "WallSurface", "GroundSurface"} <= set(written)
    assert written == {c: classes.color(c) for c in written}


def test_las_codes():
    codes = [TABLE[c].las for c in SurfaceClass]
    assert len(set(codes)) == len(codes) and 0 not in codes and max(codes) < 256
    # the codes documented for the point-cloud output (issue 14)
    documented = ["", "RoofSurface", "WallSurface", "GroundSurface", "OuterCeilingSurface"]
    assert las_code(documented).tolist() == [0, 1, 2, 3, 4]
    assert las_code(["+Extension", "unclassified", "roof"]).tolist() == [0, 0, 0]
    assert las_code([]).shape == (0,) and las_code([]).dtype == np.uint8
    np.testing.assert_array_equal(from_las(las_code(NAMES)), NAMES)
    assert from_las([0, 200, -1]).tolist() == ["", "", ""]


def test_las_codes_of_a_segmentation(sample):
    """Vectorized over the face classes of real output: one code per face, as the table says."""
    _, segs = sample
    names = np.concatenate([s.classes for s in segs])
    codes = las_code(names)
    assert codes.dtype == np.uint8 and codes.shape == names.shape and codes.min() >= 1
    for name in np.unique(names):
        assert set(codes[names == name].tolist()) == {SurfaceClass(name).las}


def test_aliases_round_trip():
    assert len({c.alias for c in SurfaceClass}) == len(SurfaceClass)
    for c in SurfaceClass:
        for spelling in (c.alias, c.alias.upper(), c.alias.replace("_", ""), c.value):
            assert from_alias(spelling) is c
    assert [c.alias for c in list(SurfaceClass)[:8]] == [
        "roof",
        "wall",
        "ground",
        "closure",
        "outer_ceiling",
        "outer_floor",
        "window",
        "door",
    ]
    for bad in ("ceiling", "floor", "roofs", ""):  # ceiling / floor: outer or a room's? Not guessed
        with pytest.raises(ValueError, match="short name"):
            from_alias(bad)


def test_cityjson_writer_takes_the_aliases(tmp_path):
    """Classes given by short name are written with the class's CityJSON type."""
    m = strip("b", len(NAMES))
    path = tmp_path / "a.city.json"
    cms.save([m], path, classes={"b": [c.alias for c in SurfaceClass]})
    (back,) = list(cms.read(path))
    assert [p.truth for p in back.polygons] == list(NAMES)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_citygml2_column_is_what_the_citygml_writer_writes(tmp_path, citygml_schemas, version):
    """A class with ``citygml2`` is written as a thematic surface, any other as unclassified geometry;
    the document is valid either way."""
    m = strip("b", len(NAMES))
    path = tmp_path / "c.gml"
    cms.save([m], path, classes={"b": list(NAMES)}, version=version, lod=2)
    assert citygml_schemas[version].validate(etree.parse(str(path))), citygml_schemas[version].error_log
    (back,) = list(cms.read(path))
    truth = {p.id: p.truth for p in back.polygons}
    assert truth == {f"b_p{i}": (c.value if c.citygml2 else None) for i, c in enumerate(SurfaceClass)}
    assert classes.BOUNDARY_2 == tuple(c.value for c in SurfaceClass if c.citygml2)
