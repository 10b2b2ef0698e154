"""The Processing algorithms of CityMesh Seg.

Adding an algorithm: write a QgsProcessingAlgorithm subclass in this folder and
add one line to ``ALGORITHMS``.
"""

from .compare import CompareAlgorithm
from .export import ExportAlgorithm
from .generalize import GeneralizeAlgorithm
from .load import LoadAlgorithm
from .segment import SegmentAlgorithm

ALGORITHMS = [
    SegmentAlgorithm,  # citymesh_seg:segment
    ExportAlgorithm,  # citymesh_seg:export
    CompareAlgorithm,  # citymesh_seg:compare
    GeneralizeAlgorithm,  # citymesh_seg:generalize
    LoadAlgorithm,  # citymesh_seg:load
]
