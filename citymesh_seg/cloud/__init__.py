"""Point clouds: planar regions, classes and roof facets of building points.

    from citymesh_seg.cloud import segment_points
    res = segment_points(cloud)            # a BuildingPoints -> PointSegmentation
    res.classes, res.labels, res.facets    # per point; facets: a Segmentation of polygons

Modules: ``planes`` (least-squares planes per label), ``regions`` (planar
region growing on the k-NN graph), ``labels`` (roof / wall / ground per point),
``facets`` (alpha-shape polygons in the planes), ``pipeline`` (one building),
``result`` (PointSegmentation), ``sample`` (labelled clouds from labelled meshes).
"""

from .pipeline import POINT_METHODS, segment_points
from .result import CLASS_CODES, PointSegmentation

__all__ = ["segment_points", "POINT_METHODS", "PointSegmentation", "CLASS_CODES"]
