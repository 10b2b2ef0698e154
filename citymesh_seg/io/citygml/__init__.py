"""CityGML 1.0 / 2.0 / 3.0 reader (streaming) and CityGML 2.0 / 3.0 writer.

Importing this module registers both with ``citymesh_seg.io`` and keeps the
names of the format in one place (``from citymesh_seg.io.citygml import
read_citygml, write_citygml, srs_name_of``). The code is in topic modules:

- ``reader``: the file (streaming, XML errors), its Buildings and
  BuildingParts, their geometry properties and the LoD read;
- ``geometry``: rings and coordinates, the one-geometry-per-LoD rule,
  the CRS, and the BuildingMesh of one object;
- ``attributes``: the attributes read (names, building properties,
  generic attributes, address);
- ``elements``: element names and helpers the reader parts share;
- ``writer``: ``write_citygml`` (LoD, solids, BuildingParts, ids) and the
  serializer of one member;
- ``stream``: ``CityGMLStream``, the output written building by building
  (``io.open_writer``; Envelope, CRS, version and id rules of a stream);
- ``attribute_xml``: the attributes written.

Each module's docstring describes its part of the format. All of them log to
the logger ``citymesh_seg.io.citygml``.
"""

from __future__ import annotations

from .reader import read_citygml
from .stream import CityGMLStream  # noqa: E402  (registers the stream writer)
from .writer import srs_name_of, write_citygml

__all__ = ["read_citygml", "write_citygml", "srs_name_of", "CityGMLStream"]
