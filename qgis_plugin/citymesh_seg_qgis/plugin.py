"""The plugin object: Processing provider, menu entries, toolbar button."""

from __future__ import annotations

from qgis.core import Qgis, QgsApplication, QgsMessageLog
from qgis.PyQt.QtGui import QIcon
from qgis.PyQt.QtWidgets import QAction

from . import deps
from .algorithms.base import ICON
from .provider import CityMeshSegProvider

MENU = "&CityMesh Seg"
LOG_TAG = "CityMesh Seg"


class CityMeshSegPlugin:
    """Plugins ▸ CityMesh Seg and Vector ▸ CityMesh Seg, a toolbar button, the provider."""

    def __init__(self, iface):
        self.iface = iface
        self.provider = None
        self.actions: list[QAction] = []
        self.toolbar_action = None

    # ------------------------------------------------------------ processing
    def initProcessing(self):  # noqa: N802 (QGIS API)
        """Register the provider (QGIS calls this for hasProcessingProvider=yes, also in qgis_process)."""
        if self.provider is None:
            self.provider = CityMeshSegProvider()
            QgsApplication.processingRegistry().addProvider(self.provider)
        msg = deps.check()
        if msg:
            QgsMessageLog.logMessage(msg, LOG_TAG, Qgis.Warning)
        return msg

    # ------------------------------------------------------------------- gui
    def initGui(self):  # noqa: N802 (QGIS API)
        msg = self.initProcessing()
        parent = self.iface.mainWindow()
        icon = QIcon(ICON)
        segment = QAction(icon, "Segment building models…", parent)
        segment.setObjectName("citymesh_seg_segment")
        segment.setToolTip("CityMesh Seg: segment building models into roofs, walls and ground")
        segment.triggered.connect(lambda: self.open_dialog("segment"))
        export = QAction(icon, "Export CityGML / CityJSON with semantic surfaces…", parent)
        export.setObjectName("citymesh_seg_export")
        export.triggered.connect(lambda: self.open_dialog("export"))
        self.actions = [segment, export]
        for action in self.actions:
            self.iface.addPluginToMenu(MENU, action)
            self.iface.addPluginToVectorMenu(MENU, action)
        self.iface.addToolBarIcon(segment)
        self.toolbar_action = segment
        if msg:
            bar = self.iface.messageBar()
            if bar is not None:
                bar.pushMessage(LOG_TAG, msg.splitlines()[0] + " (see the log for the pip command)", Qgis.Warning, 15)

    def unload(self):
        for action in self.actions:
            self.iface.removePluginMenu(MENU, action)
            self.iface.removePluginVectorMenu(MENU, action)
        if self.toolbar_action is not None:
            self.iface.removeToolBarIcon(self.toolbar_action)
        self.actions, self.toolbar_action = [], None
        if self.provider is not None:
            QgsApplication.processingRegistry().removeProvider(self.provider)
            self.provider = None

    @staticmethod
    def algorithm_id(name: str) -> str:
        return f"{CityMeshSegProvider.ID}:{name}"

    def open_dialog(self, name: str = "segment"):
        """The Processing dialog of an algorithm (runs as a background task, the window stays responsive)."""
        import processing

        return processing.execAlgorithmDialog(self.algorithm_id(name), {})
