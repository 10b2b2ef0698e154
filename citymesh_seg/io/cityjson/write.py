"""The CityJSON 2.0 writer: ``write_cityjson``.

``write_cityjson`` writes CityJSON 2.0 from the mesh attributes (listed in the
``citymesh_seg.io.cityjson`` docstring), whichever reader made the mesh (CityGML,
CityJSON, or none):

* objects: one per mesh, of its ``type`` (a BuildingPart with a parent stays a
  BuildingPart unless ``parts="flatten"``; anything else is a Building), with its
  ``attributes`` (and ``address``), ``parents`` and ``children`` (the input's
  children that were written and name it as parent, and its written parts and
  installations; the order of children carries no meaning in CityJSON). A parent
  that is no mesh (no geometry of its own, or none at the LoD read: the 3D BAG,
  Zurich and Den Haag Buildings) is written once, without geometry, from
  ``parent_type`` and ``parent_attributes``; a parent type that CityJSON 2.0 does not
  allow for a BuildingPart is written as Building with a warning. Polygons of a joined
  BuildingInstallation become that installation again (a MultiSurface, parent = the
  building);
* geometry: at the LoD the mesh was read with (``attributes["lod"]`` as is, "2.2"
  stays "2.2"; "2" for a mesh without one; ``lod=`` wins), a ``Solid`` with semantics
  (``boundaries [shell][surface][ring]``, ``semantics.values [shell][surface]``) when
  ``geometry_types`` contains "Solid" (polygons of a complementary geometry of another
  type beside it are written as a second, MultiSurface geometry), else a MultiSurface;
  ``geometry=`` forces one type for all. Holes are kept; ``semantics`` has one surface
  per thematic surface; integer vertices with a ``transform``, deduplicated;
* ``metadata.referenceSystem``: an OGC CRS URL for every CRS with an EPSG code in its
  horizontal part (see ``encode.epsg_url``: registered compounds by their own code,
  other compounds and 3D projected CRSs without code by the horizontal code), and
  ``geographicalExtent``.

Attribute values that are NaN or Infinity (a JSON ``1e400`` is read as Infinity)
cannot be JSON: they are written as null, with one warning per file.

``write_cityjson`` is one ``write`` of ``stream.CityJSONStream`` (the streaming
writer of ``io.open_writer``): buildings are encoded one by one as CityJSONFeatures
into a temporary CityJSONSeq file beside the target, from which the output is made
and moved into place on close (see ``stream`` for the transform, ids, CRS and
children rules of a run written in parts). An error leaves nothing half-written;
an input file of the meshes is never overwritten. A ``.city.jsonl`` / ``.jsonl``
path gets CityJSONSeq (a header line, then one CityJSONFeature per building).
"""

from __future__ import annotations

from .. import register_stream_writer, register_writer
from .feature import DEFAULT_LOD  # noqa: F401
from .stream import CityJSONStream

__all__ = ["write_cityjson", "CityJSONStream"]


@register_writer("CityJSON", ".json", ".city.json", ".jsonl", ".city.jsonl")
def write_cityjson(
    meshes,
    path,
    *,
    lod=None,
    geometry=None,
    classes=None,
    surface_ids=None,
    to_crs=None,
    scale=None,
    parts="keep",
    attributes=True,
    metadata=None,
    indent=None,
    facets=True,
) -> dict:
    """Write buildings as CityJSON 2.0 with semantic surfaces.

    Parameters
    ----------
    meshes : BuildingMesh, Segmentation or an iterable of them; their source
        ``polygons`` (local rings + ``origin``, holes kept) are written, with the
        classes of the segmentation when given (see ``io/results.py``). Meshes of any
        reader: only ``mesh.attributes`` keys are used (listed in the docstring of
        ``citymesh_seg.io.cityjson``)
    path : output ``.json`` / ``.city.json`` (CityJSON) or ``.jsonl`` / ``.city.jsonl``
        (CityJSONSeq; ``indent`` does not apply); refused (InputError) when it is the file
        a mesh was read from (``mesh.attributes["source_path"]``)
    lod : None (default: each mesh's ``attributes["lod"]`` as read, "2.2" stays "2.2";
        "2" for a mesh without one) or str | int, the LoD of every geometry
    geometry : None (default: "Solid" for a mesh whose ``geometry_types`` contains
        "Solid", else "MultiSurface"), or "MultiSurface", "CompositeSurface", "Solid"
        for every mesh (say Solid only when the polygons close a volume)
    classes : per polygon the class to write (RoofSurface, ... or roof / wall /
        ground ...; None / "" = no semantics): a callable ``mesh -> sequence``, a dict
        ``{mesh.id: sequence}``, one sequence per mesh, or, for a single mesh, one
        sequence. Default: the polygons' ``truth``
    surface_ids : same forms, the thematic surface each polygon belongs to; default:
        the polygons' ``truth_surface`` when ``classes`` is None, else one surface per
        class and building
    to_crs : CRS of the output (default: the first mesh's ``source_crs``, else ``crs``;
        meshes in another CRS are reprojected to it, with one warning; a mesh without
        CRS among georeferenced ones is a CRSError)
    scale : float or 3 floats, the transform's scale (default 0.001 = 1 mm in a
        metric CRS, 1e-9 degrees horizontally in a geographic one)
    parts : "keep" (the hierarchy of the input: a mesh of a BuildingPart is written as
        BuildingPart of its parent, and a parent that is not among the meshes is written
        once, without geometry, with its type and attributes) or "flatten" (every mesh
        a Building, no parents / children)
    attributes : bool, write the CityObject attributes (and parent attributes) the
        meshes were read with
    metadata : dict merged into ``metadata`` (title, identifier, ...)
    indent : None (compact) or int, JSON indentation
    facets : bool, a triangle soup's Segmentation written as a polygon per planar facet
        of one class (default; a ``Solid`` when closed), or False: a polygon per triangle

    Returns
    -------
    dict with ``path``, ``buildings`` (meshes), ``objects`` (CityObjects written),
    ``polygons``, ``vertices``, ``referenceSystem``
    """
    with CityJSONStream(
        path,
        lod=lod,
        geometry=geometry,
        classes=classes,
        surface_ids=surface_ids,
        to_crs=to_crs,
        scale=scale,
        parts=parts,
        attributes=attributes,
        metadata=metadata,
        indent=indent,
        facets=facets,
    ) as out:
        out.write(meshes)
    return out.summary


register_stream_writer("CityJSON", CityJSONStream)
