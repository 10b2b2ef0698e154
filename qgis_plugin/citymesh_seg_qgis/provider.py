"""The Processing provider ``citymesh_seg`` ("CityMesh Seg")."""

from __future__ import annotations

from qgis.core import QgsProcessingProvider
from qgis.PyQt.QtGui import QIcon

from .algorithms import ALGORITHMS
from .algorithms.base import ICON


class CityMeshSegProvider(QgsProcessingProvider):
    """Registers every class of ``algorithms.ALGORITHMS``."""

    ID = "citymesh_seg"
    NAME = "CityMesh Seg"

    def id(self):
        return self.ID

    def name(self):
        return self.NAME

    def longName(self):
        try:
            from citymesh_seg import __version__
        except ImportError:
            return self.NAME
        return f"{self.NAME} (citymesh_seg {__version__})"

    def icon(self):
        return QIcon(ICON)

    def loadAlgorithms(self):
        for cls in ALGORITHMS:
            self.addAlgorithm(cls())

    def defaultVectorFileExtension(self, hasGeometry=True):
        return "gpkg"

    def supportsNonFileBasedOutput(self):
        return True
