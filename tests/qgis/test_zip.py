"""`make plugin-zip`: the installable zip -- its structure, its metadata, and that QGIS runs it."""

from __future__ import annotations

import configparser
import re
import subprocess
import zipfile

import pytest

from .conftest import PLUGIN_NAME, ROOT, SAMPLE_GML, pythonpath_for_qgis

REQUIRED_FILES = [
    "__init__.py",
    "metadata.txt",
    "icon.png",
    "README.md",
    "LICENSE",
    "plugin.py",
    "provider.py",
    "deps.py",
    "style.py",
    "algorithms/__init__.py",
    "algorithms/base.py",
    "algorithms/segment.py",
    "algorithms/export.py",
    "vendor/citymesh_seg/__init__.py",
    "vendor/citymesh_seg/api.py",
    "vendor/citymesh_seg/io/citygml/__init__.py",
    "vendor/citymesh_seg/io/citygml/reader.py",
    "vendor/citymesh_seg/io/collada/writer.py",
    "vendor/citymesh_seg/io/cityjson/read.py",
    "vendor/citymesh_seg/segment/__init__.py",
]


@pytest.fixture(scope="module")
def plugin_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("zip")
    r = subprocess.run(
        ["make", "-s", "-C", str(ROOT), "plugin-zip", f"PLUGIN_ZIP_DIR={out}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    zips = list(out.glob("*.zip"))
    assert len(zips) == 1 and r.stdout.strip() == str(zips[0])
    return zips[0]


def _version():
    return re.search(r'^version\s*=\s*"([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M).group(1)


def test_zip_name_and_structure(plugin_zip):
    assert plugin_zip.name == f"{PLUGIN_NAME}-{_version()}.zip"
    with zipfile.ZipFile(plugin_zip) as z:
        assert z.testzip() is None
        names = z.namelist()
    assert {n.split("/")[0] for n in names} == {PLUGIN_NAME}, "one top-level folder, named as the plugin"
    for f in REQUIRED_FILES:
        assert f"{PLUGIN_NAME}/{f}" in names, f
    assert not [n for n in names if "__pycache__" in n or n.endswith((".pyc", ".pyo")) or "/." in n]
    assert not [n for n in names if "/tests/" in n]
    vendored = {n.split("vendor/citymesh_seg/", 1)[1] for n in names if "/vendor/citymesh_seg/" in n}
    source = {
        str(p.relative_to(ROOT / "citymesh_seg"))
        for p in (ROOT / "citymesh_seg").rglob("*.py")
        if "__pycache__" not in p.parts
    }
    assert source <= vendored, sorted(source - vendored)


def test_metadata(plugin_zip):
    with zipfile.ZipFile(plugin_zip) as z:
        text = z.read(f"{PLUGIN_NAME}/metadata.txt").decode("utf-8")
        icon = None
        cp = configparser.ConfigParser(interpolation=None)
        cp.read_string(text)
        meta = cp["general"]
        icon = z.read(f"{PLUGIN_NAME}/{meta['icon']}")
    for key in (
        "name",
        "description",
        "about",
        "version",
        "qgisMinimumVersion",
        "author",
        "email",
        "homepage",
        "tracker",
        "repository",
        "category",
        "icon",
        "hasProcessingProvider",
    ):
        assert meta.get(key, "").strip(), key
    assert meta["name"] == "CityMesh Seg"
    assert meta["version"] == _version()
    assert meta["qgisMinimumVersion"] == "3.22"
    assert meta["hasProcessingProvider"] == "yes"
    assert meta["category"] in ("Vector", "Raster", "Database", "Web", "Mesh", "Analysis", "Plugins")
    for key in ("homepage", "tracker", "repository"):
        assert re.match(r"https?://\S+$", meta[key]), key
    assert len(meta["about"]) > len(meta["description"]) > 40
    assert icon[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(icon[16:20], "big"), int.from_bytes(icon[20:24], "big")
    assert 16 <= width == height <= 256


def test_metadata_read_by_qgis(plugin_zip, tmp_path, qgis_app, monkeypatch):
    """QGIS's own metadata parser (qgis.utils) reads what the plugin manager shows."""
    import qgis.utils

    with zipfile.ZipFile(plugin_zip) as z:
        z.extractall(tmp_path)
    for name in ("plugin_paths", "available_plugins", "plugins_metadata_parser"):
        monkeypatch.setattr(qgis.utils, name, getattr(qgis.utils, name))  # restored afterwards
    qgis.utils.plugin_paths = [str(tmp_path)]
    qgis.utils.updateAvailablePlugins()
    assert PLUGIN_NAME in qgis.utils.available_plugins
    assert qgis.utils.pluginMetadata(PLUGIN_NAME, "name") == "CityMesh Seg"
    assert qgis.utils.pluginMetadata(PLUGIN_NAME, "hasProcessingProvider") == "yes"


def test_installed_zip_runs_in_qgis_process_with_the_vendored_package(plugin_zip, tmp_path, qgis_app):
    """Unzipped into a plugin folder, with QGIS's Python lacking citymesh_seg (only its
    dependencies on PYTHONPATH): qgis_process runs the algorithm from the zip's vendor/ copy."""
    from qgis.core import QgsVectorLayer

    from .test_qgis_process import enable_plugin, qgis_process, qgis_process_env

    plugins = tmp_path / "plugins"
    with zipfile.ZipFile(plugin_zip) as z:
        z.extractall(plugins)
    deps_only = pythonpath_for_qgis(tmp_path / "nothing-here")  # no repository root
    probe = subprocess.run(
        ["/usr/bin/python3", "-c", "import citymesh_seg"],
        capture_output=True,
        text=True,
        env={"PYTHONPATH": deps_only, "PATH": "/usr/bin:/bin"},
        cwd=str(tmp_path),
    )
    assert probe.returncode != 0, "citymesh_seg must not be importable without the vendored copy"
    env = qgis_process_env(tmp_path / "profile", plugin_dir=plugins, pythonpath=deps_only)
    enable_plugin(env)
    out = tmp_path / "from_zip.gpkg"
    r = qgis_process(env, "run", "citymesh_seg:segment", "--", f"INPUT={SAMPLE_GML}", f"OUTPUT={out}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    layer = QgsVectorLayer(str(out), "z", "ogr")
    assert layer.isValid() and layer.featureCount() > 15
