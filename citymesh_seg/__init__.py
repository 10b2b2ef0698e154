"""citymesh_seg: segment 3D building models into roofs, walls and ground.

Public API::

    import citymesh_seg as cms
    for mesh in cms.read("city.gml"):          # BuildingMesh, one building at a time
        normalized, tf = cms.normalize(mesh)
        seg = cms.segment_mesh(mesh, "kmeans++")   # Segmentation: labels, classes, per-segment figures
    results, failures = cms.segment_files(["a.gml", "b.dae"], method="planar")
    cms.save(results, "out.gpkg")

Every name is imported on first use (PEP 562, ``_lazy``), so ``import citymesh_seg``
costs next to nothing: the command line's ``--help`` and ``info`` import only what they use.
"""

from . import _lazy

__version__ = "0.1.0"

#: public name -> the submodule that defines it, imported on first use (``_lazy``): ``import
#: citymesh_seg`` (and ``citymesh-seg --help``) imports neither numpy nor pyproj nor scipy
_LAZY = {
    "SurfaceClass": "classes",
    "CityMeshError": "errors",
    "CRSError": "errors",
    "GeometryError": "errors",
    "InputError": "errors",
    "UnknownFormatError": "errors",
    "open_stream": "io",
    "open_writer": "io",
    "read": "io",
    "readable_suffixes": "io",
    "save": "io",
    "SURFACE_CLASSES": "mesh",
    "BuildingMesh": "mesh",
    "Normalization": "normalize",
    "normalize": "normalize",
    "SourcePolygon": "polygons",
    "segment_mesh": "pipeline",
    "classify": "classify",
    "Segmentation": "result",
    "segment_files": "api",
    "to_layer": "api",
    "available_methods": "segment",
    "get_segmenter": "segment",
}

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

# every submodule is an attribute too, imported on first use (cms.georef, cms.io)
__getattr__, __dir__ = _lazy.lazy_names(__name__, _LAZY, [*__all__, "georef"])
