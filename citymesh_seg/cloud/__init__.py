"""Point clouds: planar regions, classes and roof facets of building points.

    from citymesh_seg.cloud import segment_points
    res = segment_points(cloud)            # a BuildingPoints -> PointSegmentation
    res.classes, res.labels, res.facets    # per point; facets: a Segmentation of polygons

Modules: ``planes`` (least-squares planes per label), ``regions`` (planar
region growing on the k-NN graph), ``labels`` (roof / wall / ground per point),
``facets`` (alpha-shape polygons in the planes), ``pipeline`` (one building),
``result`` (PointSegmentation), ``sample`` (labelled clouds from labelled meshes).
"""

import importlib

#: the package's names and the module that defines each: imported on first use, so
#: that ``cloud.result`` (which the GIS writers check every item against) comes
#: without the point pipeline's scipy.spatial / Open3D imports
_LAZY = {
    "segment_points": "pipeline",
    "POINT_METHODS": "pipeline",
    "PointSegmentation": "result",
    "CLASS_CODES": "result",
}


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["segment_points", "POINT_METHODS", "PointSegmentation", "CLASS_CODES"]
