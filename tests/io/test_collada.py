"""COLLADA reader and writer: real models under shared/data/collada and generated files."""

from __future__ import annotations

import numpy as np
import pyproj
import pytest
from scipy.spatial import cKDTree

from citymesh_seg import BuildingMesh, SourcePolygon, georef
from citymesh_seg.errors import CRSError, InputError
from citymesh_seg.georef import crs_to_enu
from citymesh_seg.io import open_stream, read
from citymesh_seg.io.collada import UP_AXIS_ROTATION, write_collada

NS14 = "http://www.collada.org/2005/11/COLLADASchema"
NS15 = "http://www.collada.org/2008/03/COLLADASchema"


# ----------------------------------------------------------------- helpers
def house(w=4.0, d=3.0, h=2.0, ridge=1.5):
    """A closed gable-roof house, Z up, outward winding: (points (n, 3), polygons list of index lists)."""
    p = np.array(
        [
            [0, 0, 0],
            [w, 0, 0],
            [w, d, 0],
            [0, d, 0],
            [0, 0, h],
            [w, 0, h],
            [w, d, h],
            [0, d, h],
            [0, d / 2, h + ridge],
            [w, d / 2, h + ridge],
        ],
        float,
    )
    polys = [
        [0, 3, 2, 1],  # ground (down)
        [0, 1, 5, 4],  # south wall
        [1, 2, 6, 9, 5],  # east gable wall
        [2, 3, 7, 6],  # north wall
        [3, 0, 4, 8, 7],  # west gable wall
        [4, 5, 9, 8],  # south roof
        [6, 7, 8, 9],
    ]  # north roof
    return p, polys


def dae(
    points,
    polys,
    *,
    up="Z_UP",
    unit=None,
    ns=NS14,
    version="1.4.1",
    geo=None,
    prim="polylist",
    node_xml=None,
    extra_asset="",
    extra_libs="",
):
    """COLLADA text of one geometry (and a scene instancing it once unless ``node_xml``)."""
    pts = " ".join(repr(float(x)) for x in np.asarray(points).ravel())
    if prim == "polylist":
        body = (
            f'<polylist count="{len(polys)}"><input semantic="VERTEX" source="#g-v" offset="0"/>'
            f"<vcount>{' '.join(str(len(q)) for q in polys)}</vcount>"
            f"<p>{' '.join(str(i) for q in polys for i in q)}</p></polylist>"
        )
    elif prim == "polygons":
        body = (
            f'<polygons count="{len(polys)}"><input semantic="VERTEX" source="#g-v" offset="0"/>'
            + "".join(f"<p>{' '.join(map(str, q))}</p>" for q in polys)
            + "</polygons>"
        )
    else:  # triangles (fan)
        tris = [(q[0], q[k], q[k + 1]) for q in polys for k in range(1, len(q) - 1)]
        body = (
            f'<triangles count="{len(tris)}"><input semantic="VERTEX" source="#g-v" offset="0"/>'
            f"<p>{' '.join(str(i) for t in tris for i in t)}</p></triangles>"
        )
    unit_xml = f'<unit meter="{unit}" name="u"/>' if unit is not None else ""
    geo_xml = ""
    if geo is not None:
        geo_xml = (
            f"<coverage><geographic_location><longitude>{geo[0]}</longitude><latitude>{geo[1]}</latitude>"
            f'<altitude mode="absolute">{geo[2]}</altitude></geographic_location></coverage>'
        )
    node_xml = node_xml or '<node id="n0" name="House"><instance_geometry url="#g"/></node>'
    return f"""<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="{ns}" version="{version}">
  <asset>{geo_xml}<created>2020-01-01T00:00:00</created><modified>2020-01-01T00:00:00</modified>
    {unit_xml}<up_axis>{up}</up_axis>{extra_asset}</asset>
  {extra_libs}
  <library_geometries><geometry id="g" name="g"><mesh>
    <source id="g-p"><float_array id="g-p-a" count="{np.asarray(points).size}">{pts}</float_array>
      <technique_common><accessor source="#g-p-a" count="{len(points)}" stride="3">
        <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
      </accessor></technique_common></source>
    <vertices id="g-v"><input semantic="POSITION" source="#g-p"/></vertices>
    {body}
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s">{node_xml}</visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
"""


def signed_volume(m: BuildingMesh) -> float:
    """Volume of a closed mesh, positive when the faces point outward (m^3)."""
    v = m.vertices[m.faces]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6)


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def one(path, **kw) -> BuildingMesh:
    ms = list(read(path, **kw))
    assert len(ms) == 1
    return ms[0]


def hausdorff(a, b) -> float:
    return float(max(cKDTree(a).query(b)[0].max(), cKDTree(b).query(a)[0].max()))


def used_vertices(m: BuildingMesh) -> np.ndarray:
    return m.real_vertices[np.unique(m.faces)]


# ------------------------------------------------------------ real data
def _daes():
    from tests.conftest import DATA

    return sorted((DATA / "collada").rglob("*.dae"))


@pytest.mark.parametrize("path", _daes(), ids=lambda p: p.name)
def test_every_dae_reads(path):
    s = open_stream(path)
    ms = list(s)
    assert s.meta["format"] == "Collada" and s.meta["version"] == "1.4.1"
    assert s.meta["crs"] is None and s.meta["georef"] == "none"  # none of them has <geographic_location>
    assert ms and all(m.n_faces > 0 for m in ms)
    assert len({m.id for m in ms}) == len(ms)
    for m in ms:
        assert np.isfinite(m.vertices).all() and m.crs is None
        assert m.attributes["georef"] == "none" and m.attributes["format"] == "Collada"
        # every face comes from a polygon that has at least 3 corners
        assert min(len(p.rings[0]) for p in m.polygons) >= 3


def test_house_1_inches_to_metres(data_dir):
    s = open_stream(data_dir / "collada/gazebo/house_1.dae")
    (m,) = list(s)
    assert s.meta["unit_meter"] == pytest.approx(0.0254)
    ext = np.ptp(m.real_vertices, axis=0)
    np.testing.assert_allclose(ext, [11.0, 8.6, 5.1], rtol=0.05)
    assert m.id == "uitt002"  # the node's name


def test_house_1_node_transforms_match_pycollada(data_dir):
    """The float64 scene walk gives pycollada's (float32) world positions."""
    import collada

    path = data_dir / "collada/gazebo/house_1.dae"
    c = collada.Collada(str(path))
    ref = (
        np.concatenate(
            [p.vertex[p.vertex_index].reshape(-1, 3) for g in c.scene.objects("geometry") for p in g.primitives()]
        )
        * 0.0254
    )
    m = one(path, split="scene")
    assert hausdorff(used_vertices(m), ref) < 1e-4


def test_virtualcity_y_up_becomes_z_up(data_dir):
    import collada

    path = data_dir / "collada/cityengine/virtualCity.dae"
    c = collada.Collada(str(path))
    raw = np.concatenate(
        [p.vertex[p.vertex_index].reshape(-1, 3) for g in c.scene.objects("geometry") for p in g.primitives()]
    ).astype(np.float64)
    m = one(path, split="scene")
    v = m.real_vertices
    # z is the file's y (the building heights, ground at ~0.2), y is minus the file's z
    assert v[:, 2].min() == pytest.approx(raw[:, 1].min(), abs=1e-4)
    assert v[:, 2].max() == pytest.approx(raw[:, 1].max(), abs=1e-4)
    assert v[:, 1].min() == pytest.approx(-raw[:, 2].max(), abs=1e-3)
    assert np.ptp(v[:, 2]) < 0.35 * np.ptp(v[:, :2], axis=0).min()
    n, a = m.face_normals, m.face_areas
    zs = m.vertices[m.faces][:, :, 2]
    walls = np.abs(n[:, 2]) < 0.05
    assert a[walls].sum() > 0.5 * a.sum()
    # >= 90 % of the area of near-horizontal-normal faces is walls spanning z
    assert a[walls & (np.ptp(zs, axis=1) > 0.5)].sum() >= 0.9 * a[walls].sum()
    # the highest faces (roofs) point up; horizontal faces mostly point up (roofs, outward winding kept)
    top = m.face_centroids[:, 2] >= m.vertices[:, 2].max() - 0.01
    assert top.any() and (n[top, 2] > 0.9).all()
    flat = np.abs(n[:, 2]) > 0.9
    assert a[flat & (n[:, 2] > 0)].sum() > 0.95 * a[flat].sum()
    # per building (top-level node): the top faces of >= 99 % of them face up
    ms = list(read(path))
    assert len(ms) == 686
    ok = [(b.face_normals[b.face_centroids[:, 2] >= b.vertices[:, 2].max() - 0.01, 2] > 0.9).all() for b in ms]
    assert np.mean(ok) >= 0.99


def test_cu_macky_instance_nodes(data_dir):
    """CU-Macky places library nodes with <instance_node> under matrices (SketchUp components)."""
    import collada

    path = data_dir / "collada/kml-samples/geometry/CU-Macky.dae"
    c = collada.Collada(str(path))
    ref = (
        np.concatenate(
            [
                p.vertex[p.vertex_index].reshape(-1, 3)
                for g in c.scene.objects("geometry")
                for p in g.primitives()
                if hasattr(p, "vertex_index") and p.vertex_index is not None and type(p).__name__ != "BoundLineSet"
            ]
        )
        * 0.0254
    )
    m = one(path)
    assert m.id == "Model"
    d_ours = cKDTree(ref).query(used_vertices(m))[0]
    d_ref = cKDTree(used_vertices(m)).query(ref)[0]
    assert d_ours.max() < 1e-3  # every vertex we place is one pycollada places
    assert np.mean(d_ref < 1e-3) > 0.99  # all but the corners of skipped zero-area slivers
    assert m.n_faces + len(m.skipped) >= 2684 - 70  # pycollada's 2684 triangles, slivers skipped


def test_split_modes_on_real_scene(data_dir):
    path = data_dir / "collada/cityengine/virtualCity.dae"
    by = {s: list(read(path, split=s)) for s in ("node", "scene", "component")}
    n_polys = {s: sum(len(m.polygons) + len(m.skipped) for m in ms) for s, ms in by.items()}
    assert len(by["scene"]) == 1 and by["scene"][0].id == "virtualCity"
    assert n_polys["node"] == n_polys["scene"] == n_polys["component"]
    comps = by["component"]
    assert len(comps) > 1 and all(m.id.startswith("virtualCity/") for m in comps)
    # a component is connected: its face adjacency graph has one component
    from scipy.sparse.csgraph import connected_components

    for m in comps[:50]:
        k, _ = connected_components(_vertex_face_graph(m), directed=False)
        assert k == 1


def _vertex_face_graph(m):
    from scipy.sparse import coo_matrix

    f = m.faces
    rows = np.repeat(np.arange(len(f)), 3)
    n = len(f) + m.n_vertices
    return coo_matrix((np.ones(rows.size), (rows, len(f) + f.ravel())), shape=(n, n))


# -------------------------------------------------------- generated files
@pytest.mark.parametrize("prim", ["polylist", "polygons", "triangles"])
def test_primitives_and_polygons(tmp_path, prim):
    p, polys = house()
    m = one(write(tmp_path, "h.dae", dae(p, polys, prim=prim)))
    assert m.n_faces == sum(len(q) - 2 for q in polys) == 16
    if prim == "triangles":
        assert len(m.polygons) == 16  # one source polygon per triangle
    else:
        assert sorted(len(q.rings[0]) for q in m.polygons) == sorted(len(q) for q in polys)  # quads stay whole
    assert signed_volume(m) == pytest.approx(4 * 3 * 2 + 0.5 * 3 * 1.5 * 4)


def test_up_axis_rotations_agree(tmp_path):
    """The same house written Z_UP, Y_UP and X_UP (axes per the COLLADA spec) reads the same."""
    p, polys = house()
    x, y, z = p.T
    files = {
        "Z_UP": p,
        "Y_UP": np.stack([x, z, -y], axis=1),  # right x, up y, toward viewer z
        "X_UP": np.stack([z, -x, -y], axis=1),  # right -y, up x, toward viewer z
    }
    got = {}
    for up, pts in files.items():
        got[up] = one(write(tmp_path, f"{up}.dae", dae(pts, polys, up=up, unit=0.5)))
        assert got[up].attributes["up_axis"] == up
    ref = got["Z_UP"].real_vertices
    np.testing.assert_allclose(ref.max(axis=0) - ref.min(axis=0), [2, 1.5, 1.75])  # unit 0.5 m
    for up in ("Y_UP", "X_UP"):
        np.testing.assert_allclose(got[up].real_vertices, ref, atol=1e-12)
        np.testing.assert_array_equal(got[up].faces, got["Z_UP"].faces)
        assert signed_volume(got[up]) > 0  # a proper rotation: faces still point outward
    for R in UP_AXIS_ROTATION.values():
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_node_transforms_instance_node_and_mirror(tmp_path):
    p, polys = house()
    lib = (
        '<library_nodes><node id="comp" name="comp"><translate>0 0 1</translate>'
        '<instance_geometry url="#g"/></node></library_nodes>'
    )
    nodes = (
        '<node id="a" name="A"><translate>10 0 0</translate><rotate>0 0 1 90</rotate>'
        '<instance_node url="#comp"/></node>'
        '<node id="b" name="B"><matrix>1 0 0 0  0 1 0 20  0 0 1 0  0 0 0 1</matrix>'
        '<node><scale>-1 1 1</scale><instance_node url="#comp"/></node></node>'
    )
    ms = list(read(write(tmp_path, "t.dae", dae(p, polys, node_xml=nodes, extra_libs=lib))))
    a, b = ms
    assert (a.id, b.id) == ("A", "B")
    # A: rotate +90 about z then translate x by 10; library node lifts by 1
    exp_a = p @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]).T + [10, 0, 1]
    assert hausdorff(a.real_vertices, exp_a) < 1e-12
    exp_b = p * [-1, 1, 1] + [0, 20, 1]
    assert hausdorff(b.real_vertices, exp_b) < 1e-12
    assert signed_volume(a) > 0 and signed_volume(b) > 0  # the mirrored copy was re-wound


def test_split_node_scene_component(tmp_path):
    p, polys = house()
    q = [list(np.array(poly) + 10) for poly in polys]
    pts = np.concatenate([p, p + [20, 0, 0]])  # two disjoint houses in one geometry
    nodes = (
        '<node name="one"><instance_geometry url="#g"/></node>'
        '<node name="two"><translate>0 50 0</translate><instance_geometry url="#g"/></node>'
        '<node name="light"/>'
    )
    path = write(tmp_path, "city.dae", dae(pts, polys + q, node_xml=nodes))
    node = list(read(path))
    assert [m.id for m in node] == ["one", "two"]
    assert all(m.n_faces == 32 for m in node)
    (scene,) = list(read(path, split="scene"))
    assert scene.id == "city" and scene.n_faces == 64
    comp = list(read(path, split="component"))
    assert [m.id for m in comp] == ["city/0", "city/1", "city/2", "city/3"]
    assert all(m.n_faces == 16 and signed_volume(m) > 0 for m in comp)
    np.testing.assert_allclose([m.bounds[0] for m in comp], [[0, 0, 0], [20, 0, 0], [0, 50, 0], [20, 50, 0]])
    with pytest.raises(ValueError, match="split"):
        list(read(path, split="floor"))


def test_duplicate_and_missing_node_names(tmp_path):
    p, polys = house()
    nodes = (
        '<node name="x"><instance_geometry url="#g"/></node>'
        '<node name="x"><instance_geometry url="#g"/></node>'
        '<node><instance_geometry url="#g"/></node>'
    )
    ms = list(read(write(tmp_path, "dup.dae", dae(p, polys, node_xml=nodes))))
    assert [m.id for m in ms] == ["x", "x/1", "dup/2"]


def test_collada_15_geographic_location(tmp_path):
    """A COLLADA 1.5 file (1.5 namespace, 1.5 image syntax) placed by <geographic_location>."""
    lon, lat, alt = 8.4037, 49.0069, 115.0  # Karlsruhe, UTM 32N
    p, polys = house()
    images = '<library_images><image id="img"><init_from><ref>missing.jpg</ref></init_from></image></library_images>'
    path = write(tmp_path, "geo15.dae", dae(p, polys, ns=NS15, version="1.5.0", geo=(lon, lat, alt), extra_libs=images))
    s = open_stream(path)
    (m,) = list(s)
    assert s.meta["version"] == "1.5.0" and m.attributes["georef"] == "collada_geographic_location"
    assert m.crs is not None and m.crs == s.meta["crs"]
    assert georef.horizontal(m.crs).to_epsg() in (32632, None) and "UTM zone 32N" in m.crs.name
    e, n = pyproj.Transformer.from_crs(4326, 32632, always_xy=True).transform(lon, lat)
    # the model's origin corner (0, 0, 0) is at the anchor, its axes east / north / up
    corner = m.real_vertices[np.argmin(np.linalg.norm(m.real_vertices - [e, n, alt], axis=1))]
    np.testing.assert_allclose(corner, [e, n, alt], atol=1e-3)
    # exactly the inverse of the placement
    back = crs_to_enu(m.real_vertices, m.crs, lon, lat, alt)
    assert hausdorff(back, p) < 1e-6
    # lengths are kept (UTM scale factor ~0.9996 here) and heights are exact
    d_utm = np.linalg.norm(m.real_vertices[:, None] - m.real_vertices[None], axis=2)
    d_enu = np.linalg.norm(back[:, None] - back[None], axis=2)
    assert np.abs(d_utm - d_enu).max() < 5e-3
    np.testing.assert_allclose(np.ptp(m.real_vertices[:, 2]), 3.5, atol=1e-5)  # curvature: d^2 / 2R
    # exactly the inverse of the placement


def test_not_georeferenced_is_logged(tmp_path, caplog):
    p, polys = house()
    with caplog.at_level("WARNING", logger="citymesh_seg.io"):
        s = open_stream(write(tmp_path, "local.dae", dae(p, polys)))
        (m,) = list(s)
    assert m.crs is None and s.meta["crs"] is None and m.attributes["georef"] == "none"
    # one warning for the file, and it says how to give a CRS
    msgs = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(msgs) == 1 and "no CRS" in msgs[0] and "--crs" in msgs[0]


def test_crs_option_georeferences_a_local_model(tmp_path, caplog):
    """--crs for a model without geolocation: the coordinates are taken as in that CRS."""
    p, polys = house()
    path = write(tmp_path, "local.dae", dae(p, polys))
    with caplog.at_level("WARNING", logger="citymesh_seg.io"):
        s = open_stream(path, crs="EPSG:25832")
        (m,) = list(s)
    assert m.crs.to_epsg() == 25832 and m.source_crs.to_epsg() == 25832 and s.meta["crs"].to_epsg() == 25832
    assert "no CRS" not in caplog.text
    (plain,) = list(open_stream(path))
    np.testing.assert_array_equal(m.real_vertices, plain.real_vertices)
    with pytest.raises(CRSError, match="geographic"):
        list(open_stream(path, crs="EPSG:4326"))


def test_material_names_give_truth(tmp_path):
    p, polys = house()
    body_roof = [polys[5], polys[6]]
    body_rest = polys[:5]
    text = dae(p, body_rest)
    roof = (
        f'<polylist count="2" material="r"><input semantic="VERTEX" source="#g-v" offset="0"/>'
        f"<vcount>4 4</vcount><p>{' '.join(str(i) for q in body_roof for i in q)}</p></polylist>"
    )
    text = text.replace("</polylist>", "</polylist>" + roof, 1)
    text = text.replace(
        '<instance_geometry url="#g"/>',
        '<instance_geometry url="#g"><bind_material><technique_common>'
        '<instance_material symbol="r" target="#m-roof"/></technique_common></bind_material>'
        "</instance_geometry>",
    )
    text = text.replace(
        "<library_geometries>",
        '<library_materials><material id="m-roof" name="RoofSurface">'
        '<instance_effect url="#nowhere"/></material></library_materials><library_geometries>',
    )
    m = one(write(tmp_path, "mat.dae", text))
    roof_faces = m.truth == "RoofSurface"
    assert roof_faces.sum() == 4 and (m.face_normals[roof_faces, 2] > 0.5).all()
    assert (m.truth[~roof_faces] == "").all()
    assert {q.attributes["material"] for q in m.polygons} == {"", "RoofSurface"}
    m2 = one(write(tmp_path, "mat.dae", text), truth_from_material=False)
    assert m2.truth is None


# ------------------------------------------------------------------ writer
def utm_house(offset=(512345.678, 5432109.876, 101.25), crs=None):
    p, polys = house()
    polys_sp = [
        SourcePolygon(None, (p[q] + offset,), truth=t)
        for q, t in zip(polys, ["GroundSurface"] + ["WallSurface"] * 4 + ["RoofSurface"] * 2)
    ]
    crs = crs or pyproj.CRS.from_epsg(32632).to_3d()
    return BuildingMesh.from_polygons("bldg-1", polys_sp, crs=crs)


def test_writer_georeferences_by_default(tmp_path):
    """A georeferenced mesh written without geographic_location stays georeferenced:
    placed at its bounding box's centre, it reads back where it was (within 1 mm)."""
    m = utm_house()
    path = tmp_path / "auto.dae"
    write_collada(m, path)
    (r,) = list(open_stream(path))
    assert r.attributes["georef"] == "collada_geographic_location" and "UTM zone 32N" in r.crs.name
    lon, lat, _ = r.attributes["geographic_location"]
    c = georef.transform(((m.bounds[0] + m.bounds[1]) / 2)[None], m.crs, pyproj.CRS.from_epsg(4979))[0]
    assert abs(lon - c[0]) < 1e-9 and abs(lat - c[1]) < 1e-9
    assert np.abs(np.sort(r.real_vertices, axis=0) - np.sort(m.real_vertices, axis=0)).max() < 1e-3
    with pytest.raises(InputError, match="overwrite"):
        write_collada(r, path)


@pytest.mark.parametrize(
    "kw",
    [
        dict(geographic_location=None),
        dict(up_axis="Y_UP", unit_meter=0.01, geographic_location=None),
        dict(up_axis="X_UP", unit_meter=0.0254, geographic_location=None),
        dict(geographic_location=(9.17, 49.02, 250.0)),
        dict(geographic_location=(9.17, 49.02, 250.0), up_axis="Y_UP", unit_meter=0.01),
    ],
)
def test_writer_round_trip(tmp_path, kw):
    m = utm_house()
    path = tmp_path / "rt.dae"
    write_collada(m, path, **kw)
    s = open_stream(path)
    (r,) = list(s)
    assert s.meta["version"] == "1.4.1" and s.meta["up_axis"] == kw.get("up_axis", "Z_UP")
    assert r.id == m.id and r.n_faces == m.n_faces
    np.testing.assert_array_equal(np.sort(r.truth), np.sort(m.truth))
    # same triangles (as corner sets) within 1 mm
    assert hausdorff(r.real_vertices, m.real_vertices) < 1e-3
    tr = np.sort(r.real_vertices[r.faces].reshape(-1, 9), axis=0)
    tm = np.sort(m.real_vertices[m.faces].reshape(-1, 9), axis=0)
    assert np.abs(tr - tm).max() < 1e-3
    if kw.get("geographic_location"):
        assert r.attributes["georef"] == "collada_geographic_location"
        assert r.attributes["geographic_location"] == kw["geographic_location"]
        assert "UTM zone 32N" in r.crs.name
    else:
        assert r.crs is None
    text = path.read_text()
    if "unit_meter" in kw:
        # coordinates are written in the file unit
        assert f'meter="{kw["unit_meter"]!r}"' in text


def flipped(mesh, mask):
    """``mesh`` with the triangles where ``mask`` (m,) bool is True wound the other way."""
    return mesh.replace(faces=np.where(mask[:, None], mesh.faces[:, ::-1], mesh.faces))


def test_writer_keeps_each_face_winding(tmp_path):
    m = utm_house()
    mask = np.arange(m.n_faces) % 3 == 0
    write_collada(flipped(m, mask), tmp_path / "f.dae", materials=False)  # one primitive: face order kept
    (r,) = list(read(tmp_path / "f.dae"))
    # faces come back in order; the flipped ones point the other way
    dots = np.einsum("ij,ij->i", r.face_normals, m.face_normals)
    np.testing.assert_allclose(dots, np.where(mask, -1.0, 1.0), atol=1e-9)
    # the writer flips nothing itself: its former test-fixture options are refused
    for option in ({"flip_faces": mask}, {"random_state": 0}):
        with pytest.raises(TypeError, match=next(iter(option))):
            write_collada(m, tmp_path / "h.dae", **option)
    assert not (tmp_path / "h.dae").exists()


def test_writer_round_trip_real_model(tmp_path, data_dir):
    """Macky placed by its KML, written with a geographic location, read back within 1 mm."""
    (m,) = list(read(data_dir / "collada/kml-samples/macky-normal.kml"))
    write_collada(
        [m], tmp_path / "macky.dae", geographic_location=(-105.2728, 40.0100, 1655.0), up_axis="Y_UP", unit_meter=0.0254
    )
    (r,) = list(read(tmp_path / "macky.dae"))
    assert hausdorff(used_vertices(r), used_vertices(m)) < 1e-3
    assert abs(r.n_faces - m.n_faces) <= 5  # near-zero-area slivers may be judged differently
    assert "UTM zone 13N" in r.crs.name


def test_writer_needs_crs_for_geographic_location(tmp_path):
    p, polys = house()
    local = BuildingMesh.from_polygons("x", [SourcePolygon(None, (p[q],)) for q in polys])
    with pytest.raises(ValueError, match="crs"):
        write_collada(local, tmp_path / "x.dae", geographic_location=(0, 0, 0))


def test_crs_to_enu_inverts_enu_to_crs():
    rng = np.random.default_rng(1)
    enu = rng.uniform(-200, 200, (100, 3))
    pts, crs = georef.enu_to_crs(enu, 13.03, 52.33, 80.0)
    np.testing.assert_allclose(crs_to_enu(pts, crs, 13.03, 52.33, 80.0), enu, atol=1e-6)


# --------------------------------------------------------------- bad input
def test_bad_input_not_xml(tmp_path):
    p = tmp_path / "bin.dae"
    p.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InputError, match="bin.dae.*not well-formed XML"):
        list(read(p))


def test_bad_input_truncated(tmp_path, data_dir):
    data = (data_dir / "collada/gazebo/house_1.dae").read_bytes()
    p = tmp_path / "cut.dae"
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="cut.dae.*truncated"):
        list(read(p))


def test_bad_input_empty(tmp_path):
    p = tmp_path / "empty.dae"
    p.write_bytes(b"")
    with pytest.raises(InputError, match="empty.dae.*empty"):
        list(read(p))


def test_bad_input_not_collada_root(tmp_path, data_dir):
    p = tmp_path / "kml.dae"
    p.write_bytes((data_dir / "collada/kml-samples/macky-normal.kml").read_bytes())
    with pytest.raises(InputError, match=r"kml.dae.*<kml>, not <COLLADA>"):
        list(read(p))


def test_bad_input_missing_geometry_source(tmp_path):
    p, polys = house()
    text = dae(p, polys).replace(
        '<input semantic="POSITION" source="#g-p"/>', '<input semantic="POSITION" source="#nowhere"/>'
    )
    with pytest.raises(InputError, match=r"bad.dae.*geometry 'g' cannot be read.*nowhere"):
        list(read(write(tmp_path, "bad.dae", text)))


def test_bad_input_index_out_of_range(tmp_path):
    p, polys = house()
    text = dae(p, polys, prim="triangles").replace("<p>0 ", "<p>99 ", 1)
    with pytest.raises(InputError, match="idx.dae"):
        list(read(write(tmp_path, "idx.dae", text)))


def test_bad_input_broken_instance_url(tmp_path):
    p, polys = house()
    text = dae(p, polys).replace('url="#g"', 'url="#gone"')
    with pytest.raises(InputError, match=r"url.dae.*'#gone'"):
        list(read(write(tmp_path, "url.dae", text)))


def test_bad_input_no_geometry(tmp_path):
    text = (
        f'<COLLADA xmlns="{NS14}" version="1.4.1"><asset/><library_visual_scenes>'
        '<visual_scene id="s"/></library_visual_scenes></COLLADA>'
    )
    with pytest.raises(InputError, match="nogeom.dae.*no <geometry>"):
        list(read(write(tmp_path, "nogeom.dae", text)))


def test_bad_input_external_entity_is_refused(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET-CONTENT")
    p, polys = house()
    text = dae(p, polys).replace(
        '<?xml version="1.0" encoding="utf-8"?>',
        f'<?xml version="1.0"?>\n<!DOCTYPE COLLADA [<!ENTITY x SYSTEM "file://{secret}">]>',
    )
    text = text.replace("<created>", "<created>&x;")
    with pytest.raises(InputError, match="xxe.dae.*entit") as exc:
        list(read(write(tmp_path, "xxe.dae", text)))
    assert "TOP-SECRET" not in str(exc.value)


def test_bad_input_bad_unit(tmp_path):
    p, polys = house()
    with pytest.raises(InputError, match="unit.dae.*unit meter"):
        list(read(write(tmp_path, "unit.dae", dae(p, polys, unit="abc"))))
