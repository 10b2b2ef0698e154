"""CityJSON 1.0 / 1.1 / 2.0 and CityJSONSeq reader, CityJSON 2.0 writer.

``read_cityjson`` (``.json``, ``.city.json``, ``.jsonl``, ``.city.jsonl``) yields one
``BuildingMesh`` per CityObject of type Building or BuildingPart with surface
geometry (id = the CityObject key); ``write_cityjson`` (``.json``, ``.city.json``)
writes CityJSON 2.0 with semantic surfaces from the mesh attributes below, whichever
reader made the mesh. Importing this package registers both with ``citymesh_seg.io``.

Modules, in the order the data goes through them (each docstring documents its part):

* ``decode``: JSON text to checked values: parse errors explained, version and type,
  ``transform``, ``vertices``, geometry templates, the CRS and the metric CRS the
  meshes are built in; the limits and what hostile input gives;
* ``geometry``: one geometry object to source polygons (boundaries, GeometryInstance,
  semantics) and the rule of one geometry per object and LoD;
* ``objects``: CityObjects to meshes: the LoD chosen, BuildingParts and their parents,
  joined BuildingInstallations, the mesh attributes; a broken object is skipped;
* ``read``: the drivers: ``read_cityjson``, a CityJSON document read whole, CityJSONSeq
  read line by line, the reader's options and ``meta``;
* ``write``: ``write_cityjson``;
* ``encode``: the JSON side of the writer: ``epsg_url`` (``metadata.referenceSystem``),
  attribute values made JSON, the atomic write with the standard float encoding.

Every module logs to the logger ``citymesh_seg.io.cityjson``.

Mesh attributes (the keys every reader fills and the writers use):
``format``, ``version``, ``source_path``; ``type`` (Building / BuildingPart);
``lod`` (the string of the file: "2", "2.2"); ``lods`` (all LoDs of the object);
``geometry_types`` (types of the geometries taken, in file order, plus "Solid"
when a Solid was left out as a duplicate: the input was a closed shell);
``attributes`` (the object's ``attributes`` member as is); ``parent`` (first of
``parents``), ``parent_type`` and ``parent_attributes`` (of the parent object, so
that a writer can write a parent without geometry); ``children``; ``address``
(the object's ``address`` member, when it has one); ``installations``;
``skipped_geometries``; for CityJSONSeq ``feature`` and ``line``. When more than
one geometry is taken, each polygon's ``attributes["geometry"]`` names the type of
the geometry it came from.
"""

from __future__ import annotations

# importing read and write registers the reader and the writer with citymesh_seg.io
# public constants of the module before the split, not in __all__
from .decode import MAX_ATTRIBUTE_DEPTH, MAX_COORDINATE, VERSIONS, WARN_FIRST  # noqa: F401
from .encode import epsg_url
from .geometry import DUPLICATE_TOL, SOLID_TYPES, SURFACE_NESTING
from .objects import (
    BUILDING_TYPES,
    JOIN_PARENT_TYPES,  # noqa: F401
)
from .read import read_cityjson
from .write import (
    DEFAULT_LOD,  # noqa: F401
    write_cityjson,
)

__all__ = [
    "read_cityjson",
    "write_cityjson",
    "epsg_url",
    "BUILDING_TYPES",
    "SURFACE_NESTING",
    "SOLID_TYPES",
    "DUPLICATE_TOL",
    "MAX_COORDINATE",
    "MAX_ATTRIBUTE_DEPTH",
]
