"""QGIS is there: the plugin tests run in real QGIS (skipped, saying why, only where it cannot be installed)."""

import platform

import pytest

from .conftest import QGIS_ERROR, REQUIRED, qgis_missing_message, qgis_process_exe


def require_qgis():
    if QGIS_ERROR is not None:
        if REQUIRED:
            pytest.fail(qgis_missing_message())
        pytest.skip(qgis_missing_message())


def test_qgis_importable():
    require_qgis()
    from qgis.core import Qgis

    major, minor = (int(x) for x in Qgis.QGIS_VERSION.split(".")[:2])
    assert (major, minor) >= (3, 22), Qgis.QGIS_VERSION


def test_qgis_process_present():
    require_qgis()
    assert qgis_process_exe(), "qgis_process not found (Debian: /usr/bin/qgis_process.bin, package qgis)"


def test_numpy_and_geo_libraries_match_qgis():
    """The finding behind build/qgis-venv: numpy 1.x, and shapely / pyproj on QGIS's own GEOS / PROJ."""
    require_qgis()
    import numpy
    from osgeo import gdal_array  # noqa: F401  (compiled against Debian's numpy 1.24: fails under numpy 2)
    from qgis.core import Qgis, QgsProjUtils

    assert int(numpy.__version__.split(".")[0]) < 2, numpy.__version__
    if platform.system() != "Linux":
        return
    import pyproj
    import shapely

    geos = ".".join(map(str, shapely.geos_version))
    assert geos == Qgis.geosVersion().split("-")[0], (
        f"shapely uses GEOS {geos}, QGIS {Qgis.geosVersion()}: build it with --no-binary shapely (make qgis-venv)"
    )
    qgis_proj = f"{QgsProjUtils.projVersionMajor()}.{QgsProjUtils.projVersionMinor()}"
    assert pyproj.proj_version_str.startswith(qgis_proj + "."), (
        f"pyproj uses PROJ {pyproj.proj_version_str}, QGIS {qgis_proj}: "
        "build it with --no-binary pyproj (make qgis-venv)"
    )
