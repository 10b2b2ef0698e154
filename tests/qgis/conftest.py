"""Real QGIS for the plugin tests: a headless QgsApplication, Processing, the plugin.

Run with the QGIS venv (``make test`` does): ``build/qgis-venv/bin/python -m pytest tests/qgis``.
Without an importable ``qgis`` the QGIS tests are skipped with a message saying
why -- unless ``CITYMESH_REQUIRE_QGIS=1`` (set by ``make test`` whenever QGIS is
installed) or ``CI`` is set: then they fail.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("XDG_RUNTIME_DIR", tempfile.mkdtemp(prefix="xdg-"))

ROOT = Path(__file__).resolve().parents[2]
PLUGIN_DIR = ROOT / "qgis_plugin"
PLUGIN_NAME = "citymesh_seg_qgis"
SAMPLE_GML = ROOT / "sample_data" / "neighbourhood.gml"
SHARED = Path(os.environ.get("CITYMESH_SHARED", ROOT.parent / "shared")).resolve()
BERLIN = SHARED / "data" / "citygml" / "berlin" / "berlin_open_data_sample_data.citygml"
QGIS_PLUGINS = Path("/usr/share/qgis/python/plugins")  # Debian: processing lives here

REQUIRED = os.environ.get("CITYMESH_REQUIRE_QGIS") == "1" or bool(os.environ.get("CI"))
try:
    import qgis.core  # noqa: F401

    QGIS_ERROR = None
except Exception as exc:  # ImportError, or a broken binding
    QGIS_ERROR = exc

#: test modules that need no QGIS (they run, and check things, everywhere)
NO_QGIS_NEEDED = {"test_qgis_available.py", "test_isolation.py"}
if QGIS_ERROR is not None:
    collect_ignore = [p.name for p in Path(__file__).parent.glob("test_*.py") if p.name not in NO_QGIS_NEEDED]


def qgis_missing_message() -> str:
    return (
        f"QGIS cannot be imported by {sys.executable} ({QGIS_ERROR!r}): the QGIS plugin tests need "
        f"Debian's QGIS (apt-get install --no-install-recommends qgis python3-qgis qgis-providers) and "
        f"the venv made by `make qgis-venv` (build/qgis-venv); `make test` does both on Debian"
    )


def qgis_process_exe() -> str | None:
    """qgis_process: Debian's /usr/bin/qgis_process is a wrapper adding --noversioncheck
    from /etc/default/qgis, which qgis_process 3.22 rejects; the binary is qgis_process.bin."""
    for cand in ("/usr/bin/qgis_process.bin", shutil.which("qgis_process.bin"), shutil.which("qgis_process")):
        if cand and os.path.isfile(cand) and os.access(cand, os.X_OK):
            return cand
    return None


def pythonpath_for_qgis(*first) -> str:
    """PYTHONPATH that gives an embedded QGIS Python (qgis_process) this venv's packages.

    The venv's own site-packages are not on an embedded interpreter's path; an
    editable install's .pth finder is not read from PYTHONPATH, so the repository
    root goes first (unless ``first`` replaces it).
    """
    import sysconfig

    paths = [str(p) for p in first] if first else [str(ROOT)]
    paths += [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    return os.pathsep.join(dict.fromkeys(paths))


@pytest.fixture(scope="session")
def qgis_app(tmp_path_factory):
    """One headless QgsApplication (GUI classes usable, offscreen) with Processing initialized."""
    if QGIS_ERROR is not None:
        if REQUIRED:
            pytest.fail(qgis_missing_message())
        pytest.skip(qgis_missing_message())
    from qgis.core import QgsApplication

    profile = tmp_path_factory.mktemp("qgis-profile")
    app = QgsApplication.instance()
    if app is None:
        app = QgsApplication([], True, str(profile))
        app.initQgis()
    if str(QGIS_PLUGINS) not in sys.path and QGIS_PLUGINS.is_dir():
        sys.path.append(str(QGIS_PLUGINS))
    from processing.core.Processing import Processing

    Processing.initialize()
    yield app
    # no exitQgis(): tearing QGIS down while Python still holds layers can crash the interpreter


class FakeMessageBar:
    def __init__(self):
        self.messages = []

    def pushMessage(self, *args):  # noqa: N802
        self.messages.append(args)


class FakeIface:
    """The parts of QgisInterface the plugin uses, recording what it adds."""

    def __init__(self):
        from qgis.PyQt.QtWidgets import QMainWindow

        self.window = QMainWindow()
        self.plugin_menu, self.vector_menu, self.toolbar = [], [], []
        self.bar = FakeMessageBar()

    def mainWindow(self):  # noqa: N802
        return self.window

    def messageBar(self):  # noqa: N802
        return self.bar

    def addPluginToMenu(self, menu, action):  # noqa: N802
        self.plugin_menu.append((menu, action))

    def addPluginToVectorMenu(self, menu, action):  # noqa: N802
        self.vector_menu.append((menu, action))

    def addToolBarIcon(self, action):  # noqa: N802
        self.toolbar.append(action)

    def removePluginMenu(self, menu, action):  # noqa: N802
        self.plugin_menu.remove((menu, action))

    def removePluginVectorMenu(self, menu, action):  # noqa: N802
        self.vector_menu.remove((menu, action))

    def removeToolBarIcon(self, action):  # noqa: N802
        self.toolbar.remove(action)


@pytest.fixture(scope="session")
def plugin_module(qgis_app):
    if str(PLUGIN_DIR) not in sys.path:
        sys.path.insert(0, str(PLUGIN_DIR))
    import citymesh_seg_qgis

    return citymesh_seg_qgis


@pytest.fixture(scope="session")
def plugin(plugin_module):
    """The plugin as QGIS starts it: classFactory, initProcessing, initGui (fake iface)."""
    iface = FakeIface()
    p = plugin_module.classFactory(iface)
    p.initProcessing()
    p.initGui()
    p.fake_iface = iface
    yield p
    p.unload()


@pytest.fixture(scope="session")
def berlin() -> Path:
    if not BERLIN.is_file():
        msg = (
            f"the shared test data is expected at {BERLIN.parents[2]} (make test SHARED=/path/to/shared, "
            f"or CITYMESH_SHARED=/path/to/shared for pytest)"
        )
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return BERLIN


@pytest.fixture
def feedback():
    from qgis.core import QgsProcessingFeedback

    return QgsProcessingFeedback()
