"""The plugin in real QGIS: it loads, registers its provider, adds its menus, opens its dialog,
and says exactly what is missing when packages are not installed."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest
from qgis.core import QgsApplication, QgsProcessingException

from .conftest import PLUGIN_DIR, ROOT, SAMPLE_GML
from .test_isolation import BLOCKER

ALGS = [
    "citymesh_seg:compare",
    "citymesh_seg:export",
    "citymesh_seg:generalize",
    "citymesh_seg:load",
    "citymesh_seg:segment",
]


def test_provider_registered_with_its_algorithms(plugin):
    reg = QgsApplication.processingRegistry()
    prov = reg.providerById("citymesh_seg")
    assert prov is not None and prov.name() == "CityMesh Seg"
    assert sorted(a.id() for a in prov.algorithms()) == ALGS
    for alg_id in ALGS:
        alg = reg.algorithmById(alg_id)
        assert alg is not None and alg.displayName()
        assert alg.shortHelpString()
        assert not alg.icon().isNull()
        assert alg.flags() & alg.FlagCanCancel and alg.flags() & alg.FlagSupportsBatch
        assert not alg.flags() & alg.FlagNoThreading, "runs as a background task"
    assert not prov.icon().isNull()
    assert prov.defaultVectorFileExtension(True) == "gpkg"


def test_algorithms_come_from_one_list(plugin_module):
    from citymesh_seg_qgis.algorithms import ALGORITHMS
    from citymesh_seg_qgis.provider import CityMeshSegProvider

    assert [cls().name() for cls in ALGORITHMS] == ["segment", "export", "compare", "generalize", "load"]
    assert len(CityMeshSegProvider.loadAlgorithms.__code__.co_names) < 10  # a loop over ALGORITHMS


def test_segment_parameters(plugin):
    from qgis.core import QgsProcessing, QgsProcessingParameterMultipleLayers

    from citymesh_seg.api import available_methods

    alg = QgsApplication.processingRegistry().algorithmById("citymesh_seg:segment")
    names = [p.name() for p in alg.parameterDefinitions()]
    for n in ["INPUT", "METHOD", "K", "LOD", "LEVEL", "TARGET_CRS", "OUTPUT"]:
        assert n in names
    inp = alg.parameterDefinition("INPUT")
    assert isinstance(inp, QgsProcessingParameterMultipleLayers) and inp.layerType() == QgsProcessing.TypeFile
    assert alg.parameterDefinition("METHOD").options() == list(available_methods())
    assert alg.parameterDefinition("LEVEL").options() == ["segment", "polygon", "face"]
    for n in ["K", "LOD", "TARGET_CRS"]:
        assert alg.parameterDefinition(n).flags() & alg.parameterDefinition(n).FlagOptional, n
    assert alg.parameterDefinition("OUTPUT").type() == "sink"
    assert alg.canExecute() == (True, "")


def test_menus_and_toolbar(plugin):
    iface = plugin.fake_iface
    menus = {(m, a.text()) for m, a in iface.plugin_menu}
    assert ("&CityMesh Seg", "Segment building models…") in menus
    assert ("&CityMesh Seg", "Export CityGML / CityJSON with semantic surfaces…") in menus
    assert {(m, a.text()) for m, a in iface.vector_menu} == menus
    assert [a.text() for a in iface.toolbar] == ["Segment building models…"]
    assert not iface.toolbar[0].icon().isNull()
    assert not iface.bar.messages, "nothing is missing here, so no warning"


def test_actions_open_the_processing_dialog(plugin, monkeypatch):
    import processing

    opened = []
    monkeypatch.setattr(processing, "execAlgorithmDialog", lambda alg_id, params={}: opened.append(alg_id))
    plugin.fake_iface.toolbar[0].trigger()
    for _, action in plugin.fake_iface.plugin_menu:
        action.trigger()
    assert opened == ["citymesh_seg:segment", "citymesh_seg:segment", "citymesh_seg:export"]


def test_dialog_builds(plugin):
    """The Processing dialog (what the menu opens) builds its widgets for our parameters."""
    from processing.gui.AlgorithmDialog import AlgorithmDialog

    for alg_id in ALGS:
        alg = QgsApplication.processingRegistry().algorithmById(alg_id)
        dlg = AlgorithmDialog(alg.create(), parent=plugin.fake_iface.mainWindow())
        panel = dlg.mainWidget()
        assert panel is not None
        own = {"citymesh_seg:compare": "METHODS", "citymesh_seg:generalize": "HEIGHT", "citymesh_seg:load": "EXTENT"}
        own = own.get(alg_id, "METHOD")
        assert set(panel.wrappers) >= {"INPUT", own, "OUTPUT"}
        dlg.deleteLater()


def test_unload_and_reload(plugin):
    reg = QgsApplication.processingRegistry()
    plugin.unload()
    assert reg.providerById("citymesh_seg") is None
    assert not plugin.fake_iface.plugin_menu and not plugin.fake_iface.vector_menu and not plugin.fake_iface.toolbar
    plugin.initGui()
    assert reg.providerById("citymesh_seg") is not None
    assert len(plugin.fake_iface.toolbar) == 1


# --------------------------------------------------------- missing packages
def test_missing_format_package_is_named_with_pip_command(plugin, monkeypatch, tmp_path):
    """Collada without pycollada: canExecute is fine (CityGML works), the run says what to install."""
    import processing

    from citymesh_seg_qgis import deps

    real = deps.is_available
    monkeypatch.setattr(deps, "is_available", lambda m: m != "collada" and real(m))
    with pytest.raises(QgsProcessingException) as err:
        processing.run(
            "citymesh_seg:segment",
            {"INPUT": [str(ROOT / "sample_data" / "neighbourhood.dae")], "OUTPUT": str(tmp_path / "x.gpkg")},
        )
    msg = str(err.value)
    assert "'collada' (pip package 'pycollada')" in msg
    assert "-m pip install" in msg and "pycollada" in msg.split("pip install", 1)[1]
    assert '"numpy<2"' in msg  # QGIS's numpy here is 1.x: the command keeps it
    from citymesh_seg_qgis.deps import externally_managed

    assert ("--break-system-packages" in msg) == externally_managed()
    assert "--no-binary" not in msg, "pycollada is pure Python: nothing to build"
    assert not (tmp_path / "x.gpkg").exists()


def test_missing_core_package_blocks_the_algorithm(plugin, monkeypatch):
    from citymesh_seg_qgis import deps

    real = deps.is_available
    monkeypatch.setattr(deps, "is_available", lambda m: m not in ("geopandas", "shapely") and real(m))
    alg = QgsApplication.processingRegistry().algorithmById("citymesh_seg:segment")
    ok, msg = alg.canExecute()
    assert not ok
    assert "'geopandas'" in msg and "'shapely'" in msg and "pip install" in msg
    if sys.platform.startswith("linux"):  # build against QGIS's GEOS / PROJ
        assert "--no-binary shapely" in msg and "--no-binary pyproj" in msg and "PROJ_DIR=/usr" in msg
        assert '"pyproj>=3.5,<3.7"' in msg  # QGIS 3.22 on Debian 12 links PROJ 9.1


def test_plugin_starts_without_citymesh_seg_or_dependencies(qgis_app, tmp_path):
    """A fresh QGIS where citymesh_seg, open3d, pycollada and geopandas cannot be imported:
    the plugin loads, registers its algorithms, warns, and the run names the package."""
    code = (
        "BLOCKED = ['citymesh_seg', 'open3d', 'collada', 'geopandas']\n"
        + BLOCKER
        + textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(PLUGIN_DIR)!r}); sys.path.append('/usr/share/qgis/python/plugins')
        from qgis.core import QgsApplication, QgsProcessingException
        app = QgsApplication([], False, {str(tmp_path)!r}); app.initQgis()
        from processing.core.Processing import Processing; Processing.initialize(); import processing
        import citymesh_seg_qgis
        class Bar:
            messages = []
            def pushMessage(self, *a): self.messages.append(a)
        class Iface:
            bar = Bar()
            def mainWindow(self): return None
            def messageBar(self): return self.bar
            def __getattr__(self, name): return lambda *a, **k: None
        iface = Iface()
        p = citymesh_seg_qgis.classFactory(iface); p.initProcessing(); p.initGui()
        prov = QgsApplication.processingRegistry().providerById('citymesh_seg')
        print('ALGS', sorted(a.id() for a in prov.algorithms()))
        print('BAR', iface.bar.messages[0][1])
        alg = QgsApplication.processingRegistry().algorithmById('citymesh_seg:segment')
        print('CAN', alg.canExecute())
        try:
            processing.run('citymesh_seg:segment', {{'INPUT': [{str(SAMPLE_GML)!r}], 'OUTPUT': 'TEMPORARY_OUTPUT'}})
        except QgsProcessingException as exc:
            print('RUN', str(exc).replace(chr(10), ' '))
        assert 'citymesh_seg' not in sys.modules
    """)
    )
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    out = dict(line.split(" ", 1) for line in r.stdout.splitlines() if line[:4] in ("ALGS", "BAR ", "CAN ", "RUN "))
    assert out["ALGS"] == str(ALGS)
    assert "'citymesh_seg'" in out["BAR"] and "'geopandas'" in out["BAR"]
    assert out["CAN"].startswith("(False") and "pip install" in out["CAN"]
    assert "'citymesh_seg'" in out["RUN"] and "'geopandas'" in out["RUN"] and "-m pip install" in out["RUN"]
    assert "pycollada" not in out["RUN"], "a CityGML input needs no pycollada"
