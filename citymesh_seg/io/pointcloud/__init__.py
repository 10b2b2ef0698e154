"""Point clouds: readers of LAS / LAZ, PLY (without faces), PCD and XYZ files, the LAS /
LAZ writer of per-point results, and the GIS layer of one feature per point.

``read`` registers the readers (``.las``, ``.laz``, ``.pcd``, ``.xyz``; ``.ply`` stays the
mesh reader's, which hands a PLY without faces to :func:`read_ply_points`), ``write`` the
LAS / LAZ writer; :func:`point_layer` gives the ``--level point`` GeoDataFrame.
laspy, Open3D and geopandas are imported when a file is read or written.
"""

from __future__ import annotations

from . import write  # noqa: F401  (registers the LAS / LAZ writer)
from .layer import point_layer
from .read import CLOUD_OPTIONS, SPLITS, read_las, read_open3d, read_ply_points

__all__ = ["CLOUD_OPTIONS", "SPLITS", "point_layer", "read_las", "read_open3d", "read_ply_points"]
