"""`qgis_process run citymesh_seg:segment -- INPUT=... OUTPUT=...` as a user runs it.

Debian's /usr/bin/qgis_process is a shell wrapper that adds ``--noversioncheck``
(from /etc/default/qgis), which qgis_process 3.22 rejects; the binary
qgis_process.bin is called instead. QGIS finds the plugin through
QGIS_PLUGINPATH, a throw-away profile (QGIS_CUSTOM_CONFIG_PATH) has it enabled,
and PYTHONPATH gives QGIS's embedded Python the packages of the QGIS venv.
"""

from __future__ import annotations

import json
import os
import subprocess

import pytest
from qgis.core import QgsVectorLayer, QgsWkbTypes

from .conftest import PLUGIN_DIR, PLUGIN_NAME, SAMPLE_GML, pythonpath_for_qgis, qgis_process_exe


def qgis_process_env(config_dir, plugin_dir=PLUGIN_DIR, pythonpath=None) -> dict:
    os.makedirs(config_dir, exist_ok=True)
    env = dict(os.environ)
    env.update(
        QT_QPA_PLATFORM="offscreen",
        QGIS_CUSTOM_CONFIG_PATH=str(config_dir),
        QGIS_PLUGINPATH=str(plugin_dir),
        PYTHONPATH=pythonpath or pythonpath_for_qgis(),
    )
    return env


def qgis_process(env, *args, timeout=600, cwd=None) -> subprocess.CompletedProcess:
    exe = qgis_process_exe()
    assert exe, "qgis_process not found"
    return subprocess.run(
        [exe, *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        cwd=str(cwd or env["QGIS_CUSTOM_CONFIG_PATH"]),
    )


def enable_plugin(env):
    r = qgis_process(env, "plugins", "enable", PLUGIN_NAME)
    assert r.returncode == 0, r.stdout + r.stderr
    r = qgis_process(env, "plugins")
    assert r.returncode == 0 and PLUGIN_NAME in r.stdout, r.stdout + r.stderr


@pytest.fixture(scope="module")
def qp_env(qgis_app, tmp_path_factory):
    env = qgis_process_env(tmp_path_factory.mktemp("qgis_process-profile"))
    enable_plugin(env)
    return env


def test_list_shows_the_provider(qp_env):
    r = qgis_process(qp_env, "list")
    assert r.returncode == 0, r.stderr
    assert "CityMesh Seg" in r.stdout
    assert "citymesh_seg:segment" in r.stdout and "citymesh_seg:export" in r.stdout


def test_help(qp_env):
    r = qgis_process(qp_env, "help", "citymesh_seg:segment")
    assert r.returncode == 0, r.stderr
    for name in ("INPUT", "METHOD", "K", "LEVEL", "LOD", "TARGET_CRS", "OUTPUT"):
        assert name in r.stdout


@pytest.mark.parametrize("alg", ["segment", "export", "compare", "generalize", "load"])
def test_help_of_every_algorithm_has_every_parameter_help(qp_env, plugin, alg):
    """qgis_process help shows the description and, under each parameter, its help text."""
    from qgis.core import QgsApplication

    r = qgis_process(qp_env, "help", f"citymesh_seg:{alg}")
    assert r.returncode == 0, r.stderr
    a = QgsApplication.processingRegistry().algorithmById(f"citymesh_seg:{alg}")
    assert a.shortHelpString().split("\n")[0] in r.stdout
    for p in a.parameterDefinitions():
        assert f"{p.name()}: " in r.stdout
        if p.help():
            assert p.help().split("\n")[0] in r.stdout, p.name()


def test_run_prints_whole_lines(qp_env, tmp_path, plugin):
    """Progress ticks (0...10...) and messages never share a line: every message of the
    run is a line of its own (before: '..80...90building 12: ...')."""
    import re

    out = tmp_path / "lines.gpkg"
    r = qgis_process(qp_env, "run", "citymesh_seg:segment", "--", f"INPUT={SAMPLE_GML}", f"OUTPUT={out}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    lines = r.stdout.splitlines()
    ticks = [line for line in lines if re.match(r"^[0-9.]+", line) and ".." in line]
    assert ticks and all(re.fullmatch(r"[0-9.]+( - done\.)?", t) for t in ticks), ticks
    assert "15 buildings segmented, 0 failed" in lines
    assert sum(line.startswith("building ") and "(neighbourhood.gml)" in line for line in lines) == 15


def test_run_segment(qp_env, tmp_path, plugin):
    from citymesh_seg.api import segment_files, to_layer

    out = tmp_path / "qp.gpkg"
    r = qgis_process(qp_env, "run", "citymesh_seg:segment", "--", f"INPUT={SAMPLE_GML}", f"OUTPUT={out}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "BUILDINGS:\t15" in r.stdout
    layer = QgsVectorLayer(str(out), "qp", "ogr")
    assert layer.isValid() and layer.wkbType() == QgsWkbTypes.MultiPolygonZ
    assert layer.crs().authid() == "EPSG:25832"
    results, _ = segment_files([SAMPLE_GML], random_state=0)
    gdf = to_layer(results)
    assert layer.featureCount() == len(gdf)
    assert sorted(f["class"] for f in layer.getFeatures()) == sorted(gdf["class"])


def test_run_json_two_inputs_and_method(qp_env, tmp_path, berlin, plugin):
    out = tmp_path / "both.gpkg"
    methods = __import__("citymesh_seg.api", fromlist=["available_methods"]).available_methods()
    planar = methods.index("planar")
    r = qgis_process(
        qp_env,
        "--json",
        "run",
        "citymesh_seg:segment",
        "--",
        f"INPUT={SAMPLE_GML}",
        f"INPUT={berlin}",
        f"METHOD={planar}",
        "LEVEL=0",
        f"OUTPUT={out}",
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    doc = json.loads(r.stdout)
    res = doc["results"]
    assert res["OUTPUT"] == str(out) and res["FAILED"] == 0
    layer = QgsVectorLayer(str(out), "both", "ogr")
    assert layer.featureCount() == res["FEATURES"] > 0
    assert {f["method"] for f in layer.getFeatures()} == {"planar"}
    assert any(line.startswith("building 16:") for line in doc["log"]["info"])


def test_run_export(qp_env, tmp_path, plugin):
    import citymesh_seg as cms

    out = tmp_path / "qp.city.json"
    dae = SAMPLE_GML.with_suffix(".dae")
    r = qgis_process(qp_env, "run", "citymesh_seg:export", "--", f"INPUT={dae}", f"OUTPUT={out}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    meshes = list(cms.read(str(out)))
    assert len(meshes) == 15
    assert {"RoofSurface", "WallSurface", "GroundSurface"} <= {p.truth for m in meshes for p in m.polygons}


def test_run_error_reports_the_package_message(qp_env, tmp_path):
    missing = tmp_path / "nothere.gml"
    out = tmp_path / "x.gpkg"
    r = qgis_process(qp_env, "run", "citymesh_seg:segment", "--", f"INPUT={missing}", f"OUTPUT={out}")
    assert r.returncode != 0
    assert f"{missing}: no such file" in r.stdout + r.stderr
    assert not out.exists()
