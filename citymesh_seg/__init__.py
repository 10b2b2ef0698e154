"""citymesh_seg: segment 3D building models into roofs, walls and ground.

Public API::

    import citymesh_seg as cms
    for mesh in cms.read("city.gml"):          # BuildingMesh, one building at a time
        normalized, tf = cms.normalize(mesh)
        seg = cms.segment_mesh(mesh, "kmeans++")   # Segmentation: labels, classes, per-segment figures
    results, failures = cms.segment_files(["a.gml", "b.dae"], method="planar")
    cms.save(results, "out.gpkg")

The segmentation entry points are loaded on first use, so ``import citymesh_seg``
stays light for readers and ``citymesh-seg info``.
"""

from . import georef  # noqa: F401  (public: cms.georef)
from .classes import SurfaceClass
from .errors import CityMeshError, CRSError, GeometryError, InputError, UnknownFormatError
from .io import open_stream, open_writer, read, readable_suffixes, save
from .mesh import SURFACE_CLASSES, BuildingMesh
from .normalize import Normalization, normalize
from .polygons import SourcePolygon

__version__ = "0.1.0"

_LAZY = {
    "segment_mesh": ("pipeline", "segment_mesh"),
    "classify": ("classify", "classify"),
    "Segmentation": ("result", "Segmentation"),
    "segment_files": ("api", "segment_files"),
    "to_layer": ("api", "to_layer"),
    "available_methods": ("segment", "available_methods"),
    "get_segmenter": ("segment", "get_segmenter"),
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        mod, attr = _LAZY[name]
        value = getattr(importlib.import_module(f"{__name__}.{mod}"), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BuildingMesh",
    "SourcePolygon",
    "SURFACE_CLASSES",
    "read",
    "open_stream",
    "save",
    "readable_suffixes",
    "normalize",
    "Normalization",
    "CityMeshError",
    "InputError",
    "UnknownFormatError",
    "CRSError",
    "GeometryError",
    "__version__",
    "segment_mesh",
    "classify",
    "Segmentation",
    "segment_files",
    "to_layer",
    "available_methods",
    "get_segmenter",
    "SurfaceClass",
    "open_writer",
]
