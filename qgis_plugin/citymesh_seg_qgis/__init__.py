"""CityMesh Seg QGIS plugin: segment 3D building models into roofs, walls and ground.

The plugin imports only the public ``citymesh_seg`` API (``citymesh_seg`` and
``citymesh_seg.api``), and only when an algorithm runs, so that it starts (and
says what is missing) without the package or its dependencies.

An installed ``citymesh_seg`` is used first; the plugin zip also carries a copy
of the pure-Python package in ``vendor/``, used when none is installed.
"""

import os
import sys

VENDOR = os.path.join(os.path.dirname(__file__), "vendor")
if os.path.isdir(VENDOR) and VENDOR not in sys.path:
    sys.path.append(VENDOR)  # after site-packages: an installed citymesh_seg wins


def classFactory(iface):  # noqa: N802 (QGIS API)
    """QGIS entry point."""
    from .plugin import CityMeshSegPlugin

    return CityMeshSegPlugin(iface)
