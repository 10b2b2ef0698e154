"""Segmentation methods and their registry.

    from citymesh_seg.segment import get_segmenter, available_methods
    seg = get_segmenter("kmeans++", n_segments=5, random_state=0)
    labels = seg.fit_predict(mesh)            # (m,) int64, one segment per face

Each method module registers its class with ``@register(name)`` when imported;
the imports at the bottom of this file (one line per method) make them all
available.
"""

# one import per method module: importing it registers the method
from . import (
    kmeans,  # noqa: E402,F401  "kmeans++"
    planar,  # noqa: E402,F401  "planar"
    sharp_vertices,  # noqa: E402,F401  "sharp-vertex"
    spectral,  # noqa: E402,F401  "spectral"
)
from .base import (
    SEGMENTERS,
    Cancelled,
    Progress,
    Segmenter,
    available_methods,
    contiguous_labels,
    get_segmenter,
    register,
    report,
)
from .kmeans import KMeansPP, kmeans_pp  # noqa: E402

__all__ = [
    "SEGMENTERS",
    "register",
    "get_segmenter",
    "available_methods",
    "Segmenter",
    "Progress",
    "Cancelled",
    "report",
    "contiguous_labels",
    "KMeansPP",
    "kmeans_pp",
]
