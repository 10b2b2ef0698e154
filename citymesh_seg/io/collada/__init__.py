"""COLLADA (.dae) reader and writer.

Importing this module registers both with ``citymesh_seg.io`` and keeps the
names of the format in one place (``from citymesh_seg.io.collada import
read_collada, write_collada, load_model, ...``). The code is in topic modules:

- ``document``: the document opened safely, namespace-aware access and
  ``#id`` references, the ``<asset>`` (unit, up axis, geographic location);
- ``model``: ``load_model``, the document as model-frame polygons
  (pycollada for the geometry library, the scene graph walked in float64), also
  used by the KML reader;
- ``reader``: ``read_collada``, buildings by node, scene or connected
  component, georeferenced by the geographic location;
- ``writer``: ``write_collada``.

Each module's docstring describes its part of the format. All of them log to
the logger ``citymesh_seg.io.collada``.
"""

from __future__ import annotations

from .document import NS_141, NS_150, UP_AXIS_ROTATION, GeoLocation, parse_xml
from .model import ColladaModel, ModelPart, load_model
from .reader import build_mesh, components, read_collada, select, split_parts
from .writer import write_collada

__all__ = [
    "read_collada",
    "write_collada",
    "load_model",
    "parse_xml",
    "build_mesh",
    "components",
    "select",
    "split_parts",
    "ColladaModel",
    "ModelPart",
    "GeoLocation",
    "UP_AXIS_ROTATION",
    "NS_141",
    "NS_150",
]
