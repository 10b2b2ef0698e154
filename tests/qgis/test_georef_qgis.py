"""The command line (the project's venv, pyproj's own PROJ) and QGIS (the system PROJ)
transform coordinates alike, datum-shift grids included."""

from __future__ import annotations

import json
import os
import subprocess

import pytest

from .conftest import ROOT

POINTS = [(3500000.0, 5400000.0, 100.0), (3565000.0, 5930000.0, 30.0)]  # DHDN / 3-degree GK zone 3


def test_dhdn_to_etrs89_same_in_qgis_and_the_cli(qgis_app):
    from qgis.core import QgsCoordinateReferenceSystem, QgsCoordinateTransform, QgsPointXY, QgsProject

    cli_py = ROOT / ".venv" / "bin" / "python"
    if not cli_py.exists():
        pytest.skip(f"the command line's venv {cli_py} is not built (make venv)")
    ct = QgsCoordinateTransform(
        QgsCoordinateReferenceSystem("EPSG:31467"), QgsCoordinateReferenceSystem("EPSG:25832"), QgsProject.instance()
    )
    qgis_xy = [ct.transform(QgsPointXY(x, y)) for x, y, _ in POINTS]
    code = (
        "import json, sys, numpy as np, pyproj; from citymesh_seg import georef; "
        "p = np.array(json.loads(sys.argv[1])); "
        "print(json.dumps(georef.transform(p, pyproj.CRS.from_epsg(31467), pyproj.CRS.from_epsg(25832)).tolist()))"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PROJ_LIB", "PROJ_DATA")}
    out = subprocess.run(
        [str(cli_py), "-c", code, json.dumps(POINTS)], capture_output=True, text=True, check=True, env=env
    ).stdout
    cli = json.loads(out)
    for q, c in zip(qgis_xy, cli):
        assert abs(q.x() - c[0]) < 0.01 and abs(q.y() - c[1]) < 0.01, (q, c)
