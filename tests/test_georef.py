"""srsName spellings, axis order, metric conversion, ENU placement."""

from __future__ import annotations

import os
import re

import numpy as np
import pyproj
import pytest

from citymesh_seg import georef
from citymesh_seg.errors import CRSError

SPELLINGS = {
    "EPSG:25833": "25833",
    "urn:ogc:def:crs:EPSG::25832": "25832",
    "urn:ogc:def:crs,crs:EPSG::25832,crs:EPSG::7837": "25832+7837",
    "urn:ogc:def:crs,crs:EPSG:7.7:31468,crs:EPSG:7.7:5783": "31468+5783",
    "urn:ogc:def:crs,crs:EPSG:6.12:25833,crs:EPSG:6.12:5783": "25833+5783",
    "http://www.opengis.net/def/crs/EPSG/0/6697": "6697",
    "urn:adv:crs:ETRS89_UTM32*DE_DHHN2016_NH": "25832+7837",
    "urn:adv:crs:ETRS89_UTM32*DE_DHHN2016_NH*GCG2016": "25832+7837",
    "urn:adv:crs:ETRS89_UTM32*DE_DHHN92_NH": "25832+5783",
    "urn:adv:crs:DE_DHDN_3GK4*DE_DHHN92_NH": "31468+5783",
    "urn:ogc:def,crs::EPSG:31467": "31467",
    "urn:ogc:def:crs:EPSG::28992": "28992",
}


@pytest.mark.parametrize("name", sorted(SPELLINGS))
def test_spellings(name):
    srs = georef.parse_srs(name)
    lab = georef.epsg_label(srs.crs)
    assert lab["epsg"] == SPELLINGS[name] or "+".join(str(c.to_epsg()) for c in srs.crs.sub_crs_list) == SPELLINGS[name]


def test_every_srsname_in_shared_data_is_understood(data_dir):
    names = set()
    for p in (data_dir / "citygml").rglob("*.gml"):
        names.update(re.findall(r'srsName="([^"#]+)"', p.read_text(encoding="utf-8-sig", errors="replace")))
    assert len(names) >= 10
    for n in names:
        assert georef.parse_srs(n).crs is not None


def test_axis_order():
    assert georef.parse_srs("urn:ogc:def:crs:EPSG::4326").lat_first
    assert georef.parse_srs("http://www.opengis.net/def/crs/EPSG/0/6697").lat_first
    assert not georef.parse_srs("EPSG:4326").lat_first
    assert not georef.parse_srs("urn:ogc:def:crs:EPSG::25832").lat_first


def test_unknown_crs_error():
    with pytest.raises(CRSError, match="unknown CRS"):
        georef.parse_srs("EPSG:999999")
    with pytest.raises(CRSError, match="AdV"):
        georef.parse_srs("urn:adv:crs:NOPE")


def test_metric_conversion_keeps_vertical_and_datum():
    crs = georef.parse_srs("http://www.opengis.net/def/crs/EPSG/0/6697").crs
    pts = np.array([[139.74, 35.26, 10.0], [139.741, 35.26, 20.0]])
    out, dst = georef.to_metric(pts, crs)
    assert dst.to_epsg() is None and "JGD2011 / UTM zone 54N" in dst.name and "height" in dst.name
    assert out[:, 2].tolist() == [10.0, 20.0]  # heights unchanged
    assert np.hypot(*(out[1, :2] - out[0, :2])) == pytest.approx(91.0, abs=0.5)  # 0.001° lon at 35.26°N
    with pytest.raises(CRSError, match="geographic"):
        georef.to_metric(pts, crs, "EPSG:4326")


def test_transformer_is_cached():
    a, b = pyproj.CRS.from_epsg(25832), pyproj.CRS.from_epsg(4326)
    assert georef.transformer(a, b) is georef.transformer(a, b)


def test_enu_placement():
    pts = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 10]], float)
    out, dst = georef.enu_to_crs(pts, 8.4, 49.0, 110.0)
    assert "UTM zone 32N" in dst.name
    east, north, up = out[1] - out[0], out[2] - out[0], out[3] - out[0]
    # 100 m east is 100 m in UTM up to scale factor and meridian convergence (< 1° here)
    assert np.hypot(*east[:2]) == pytest.approx(100, rel=1e-3)
    assert abs(np.degrees(np.arctan2(east[1], east[0]))) < 1.5
    assert abs(np.degrees(np.arctan2(north[0], north[1]))) < 1.5
    assert up[2] == pytest.approx(10, abs=1e-3) and np.hypot(*up[:2]) < 1e-3


# ---------------------------------------------------------------- real files are messy
@pytest.mark.parametrize(
    "name, dropped",
    [
        ("urn:ogc:def:crs,crs:EPSG::25832,crs:EPSG::5215", "EPSG:5215"),  # a vertical *datum* code
        ("urn:ogc:def:crs,crs:EPSG::25832,crs:EPSG::99999", "EPSG:99999"),  # no such code
        ("urn:ogc:def:crs,crs:EPSG::25832,crs:EPSG::25833", "EPSG:25833"),  # a second horizontal CRS
        ("urn:adv:crs:ETRS89_UTM32*DE_NOSUCH_NH", "DE_NOSUCH_NH"),
    ],
)
def test_compound_with_unresolvable_part_reads_in_the_horizontal_crs(name, dropped):
    srs = georef.parse_srs(name)
    assert srs.crs.to_epsg() == 25832 and not srs.crs.is_compound
    assert len(srs.dropped) == 1 and srs.dropped[0].startswith(dropped)


def test_dropped_part_is_warned_once_per_file(tmp_path, caplog):
    """A CityGML file whose compound srsName has a datum code as second part is read
    in the horizontal CRS, Z as given, with one warning naming the part."""
    from citymesh_seg.io import read

    name = "urn:ogc:def:crs,crs:EPSG::25832,crs:EPSG::5215"
    ring = "0 0 10 4 0 10 4 3 10 0 3 10 0 0 10"
    shifted = " ".join(
        str(float(v) + 500000 * (k % 3 == 0) + 5700000 * (k % 3 == 1)) for k, v in enumerate(ring.split())
    )
    polys = "".join(
        f"<gml:surfaceMember><gml:Polygon><gml:exterior><gml:LinearRing><gml:posList>"
        f"{shifted}"
        f"</gml:posList></gml:LinearRing></gml:exterior></gml:Polygon></gml:surfaceMember>"
        for _ in range(1)
    )
    member = (
        f'<cityObjectMember><bldg:Building gml:id="B{{i}}"><bldg:lod2MultiSurface><gml:MultiSurface srsName="{name}">'
        f"{polys}</gml:MultiSurface></bldg:lod2MultiSurface></bldg:Building></cityObjectMember>"
    )
    text = (
        '<?xml version="1.0"?><CityModel xmlns="http://www.opengis.net/citygml/2.0" '
        'xmlns:bldg="http://www.opengis.net/citygml/building/2.0" xmlns:gml="http://www.opengis.net/gml">'
        + "".join(member.format(i=i) for i in range(3))
        + "</CityModel>"
    )
    p = tmp_path / "datum.gml"
    p.write_text(text)
    with caplog.at_level("WARNING", logger="citymesh_seg.georef"):
        meshes = list(read(p))
    assert len(meshes) == 3 and all(m.crs.to_epsg() == 25832 for m in meshes)
    assert meshes[0].bounds[0, 2] == 10.0 and meshes[0].bounds[0, 0] == 500000.0
    warns = [r.getMessage() for r in caplog.records if "left out" in r.getMessage()]
    assert len(warns) == 1 and "EPSG:5215" in warns[0] and str(p) in warns[0]


def test_gis_crs_of_a_placed_collada_model():
    """The 3D UTM made for a geolocated model has no EPSG code; layers get the zone's."""
    crs = georef.metric_crs_for(pyproj.CRS.from_epsg(4979), 13.4, 52.5)
    assert crs.to_epsg() is None
    assert georef.gis_crs(crs).to_epsg() == 32633
    comp = georef.parse_srs("urn:ogc:def:crs,crs:EPSG::25832,crs:EPSG::7837").crs
    assert georef.gis_crs(comp) is comp
    assert georef.gis_crs(None) is None


def test_missing_grid_is_named(caplog):
    """Where the best transformation needs a grid that is not installed, one warning
    names the grid and how to get it (pairs tried until one lacks its grid here)."""
    from pyproj.transformer import TransformerGroup

    georef._add_system_grids()
    pairs = [(28992, 4258), (27700, 4258), (4267, 4269), (7415, 4937)]
    import warnings

    for a, b in pairs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # pyproj's own note on the missing grid
            group = TransformerGroup(pyproj.CRS.from_epsg(a), pyproj.CRS.from_epsg(b), always_xy=True)
        if not group.best_available:
            break
    else:
        pytest.skip("every grid of the tried pairs is installed on this machine")
    grid = [g.short_name for g in group.unavailable_operations[0].grids if not g.available][0]
    georef._transformer.cache_clear()
    georef._WARNED_GRIDS.clear()
    with caplog.at_level("WARNING", logger="citymesh_seg.georef"):
        georef.transformer(pyproj.CRS.from_epsg(a), pyproj.CRS.from_epsg(b))
        georef.transformer(pyproj.CRS.from_epsg(a), pyproj.CRS.from_epsg(b))
    warns = [r.getMessage() for r in caplog.records if "not installed" in r.getMessage()]
    assert len(warns) == 1 and grid in warns[0] and "pyproj sync" in warns[0]


def test_dhdn_to_etrs89_matches_the_system_proj(tmp_path):
    """DHDN -> ETRS89 with BeTA2007 (about 0.8 m from the ballpark): where the system
    PROJ (QGIS's) has the grid, the package gives its coordinates within 1 cm."""
    import shutil
    import subprocess

    cs2cs = shutil.which("cs2cs")
    grids = [
        d
        for d in georef.SYSTEM_PROJ_DIRS
        if any(os.path.exists(os.path.join(d, g)) for g in ("BETA2007.gsb", "de_adv_BETA2007.tif"))
    ]
    if cs2cs is None or not grids:
        pytest.skip("no system PROJ with the BeTA2007 grid (Debian: apt-get install proj-bin proj-data)")
    pts = np.array([[3500000.0, 5400000.0, 100.0], [3565000.0, 5930000.0, 30.0]])
    got = georef.transform(pts, pyproj.CRS.from_epsg(31467), pyproj.CRS.from_epsg(25832))
    # cs2cs in the authority axis order: DHDN / 3-degree GK zone 3 is northing, easting
    text = "\n".join(f"{n} {e} {z}" for e, n, z in pts)
    out = subprocess.run(
        [cs2cs, "-f", "%.4f", "EPSG:31467", "EPSG:25832"], input=text, capture_output=True, text=True, check=True
    ).stdout.split()
    ref = np.array(out, dtype=float).reshape(-1, 3)
    assert np.abs(got[:, :2] - ref[:, :2]).max() < 0.01
    ballpark = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +inv +proj=tmerc +lat_0=0 +lon_0=9 +k=1 +x_0=3500000 +y_0=0 +ellps=bessel "
        "+step +proj=utm +zone=32 +ellps=GRS80"
    ).transform(pts[:, 0], pts[:, 1])
    assert np.hypot(got[:, 0] - ballpark[0], got[:, 1] - ballpark[1]).min() > 0.3  # the grid matters


def test_as_crs_is_the_one_coercion():
    """Every spelling a user or file gives goes through one function (parse_srs), a
    pyproj.CRS passes as it is, and a bad value names the parameter and the file."""
    c = pyproj.CRS("EPSG:25832")
    assert georef.as_crs(c) is c and georef.as_crs(None) is None
    for spelling in ("EPSG:25832", "urn:ogc:def:crs:EPSG::25832", "http://www.opengis.net/def/crs/EPSG/0/25832"):
        assert georef.as_crs(spelling) == c
    comp = georef.as_crs("urn:ogc:def:crs,crs:EPSG::25832,crs:EPSG::7837")
    assert comp.is_compound and georef.horizontal(comp) == c
    with pytest.raises(CRSError, match=r"to_crs='EPSG:99999999'") as exc:
        georef.as_crs("EPSG:99999999", "a.gml", "to_crs")
    assert exc.value.path == "a.gml"
