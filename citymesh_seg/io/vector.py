"""GIS layers of segmentations: GeoPackage, GeoJSON, FlatGeobuf (geopandas + pyogrio).

Geometry MultiPolygonZ, one feature per (segment, class), per (polygon piece,
class) or per face (``level``), attributes (``COLUMNS``)::

    building_id, surface_id, segment, class, confidence, area, slope, azimuth, z_min, z_max, method,
    type, parent_id, lod, polygon_id, roof_type, roof_type_code

Every face of a feature has the feature's ``class``, so the layer's area per
class equals the classification's (``Segmentation.class_areas()``) at every
level. A classification ``per="face"`` may give the faces of one segment (or of
one polygon) several classes: such a segment (polygon piece) is written as one
feature per class. With ``per="segment"`` every segment has one class and the
segment level has one feature per segment.

* ``level="segment"``: one feature per (segment, class), the MultiPolygon of its
  polygon pieces. ``surface_id`` is ``<building_id>/segment<k>``, followed by
  ``/<class>`` when the faces of segment k have more than one class;
  ``polygon_id`` is empty (null).
* ``level="polygon"``: the original source polygons, holes kept; a polygon whose
  triangles fall into different segments or classes is split there (a piece is
  the union of its triangles, taken in the polygon's plane, with the triangles'
  own 3D vertices and the polygon's orientation; triangles folded or far out of
  the plane are written as they are, see ``vector_geometry._union_pieces``). ``polygon_id`` is the
  polygon's gml:id, or ``<building_id>/<polygon index>`` when it has none;
  ``surface_id`` is the ``polygon_id``, followed by ``/segment<k>`` when the
  polygon's faces lie in more than one segment, and by ``/<class>`` when its
  faces in segment k have more than one class.
* ``level="face"``: one feature per triangle; ``surface_id`` is
  ``<building_id>/face<i>`` (i the face index of the mesh), ``polygon_id`` as
  for polygons.

``surface_id`` is thus unique per feature in a layer whose building ids (and
gml:ids) are unique. ``area`` is in m² (the triangles' area: holes
subtracted), ``confidence`` the area-weighted mean of the faces', ``slope``
degrees from horizontal, ``azimuth`` degrees clockwise from north *in the
output CRS* (grid north of a projected CRS, true north of a geographic one),
NaN for horizontal surfaces; ``z_min``/``z_max`` heights in the output CRS.
These figures are the Segmentation's: ``Segmentation.parts`` at the segment
level, ``Segmentation.figures_of`` the pieces or faces at the others; the writer
only turns the azimuth into the output CRS (``_azimuth_in``) and takes the
heights from the written (transformed) points, which equal ``parts["z_min"]`` /
``["z_max"]`` where the layer is in the input's CRS.
``type``, ``parent_id`` and ``lod`` are the building's CityObject type
("Building", "BuildingPart"), its parent's id and the LoD read (as a string:
"2", "2.2"), from ``mesh.attributes`` "type", "parent", "lod"; null where the
input has none. ``roof_type`` / ``roof_type_code`` are the building's roof type
derived from its geometry and classes (``roof_type.roof_type``: flat, shed,
gable, hip, half-hip, mansard, pyramid, mixed, other and the AdV / SIG3D
``bldg:roofType`` code; an input's own ``roofType`` is never read, and with
``attributes=True`` it is its own column). ``attributes=True`` adds the input's own attributes
(``mesh.attributes["attributes"]``; a BuildingPart inherits those of its parent,
``parent_attributes``, that it does not have itself) as further columns, one
value per building (see ``attribute_columns``): names kept, except that a name equal to a package
column, "geometry" or a GDAL FID name ("fid", "ogc_fid"), ignoring case, gets
the prefix "attr_"; numbers stay numbers where all buildings give numbers (int64
where all are integers), booleans booleans, anything mixed becomes strings, and
nested values (dict, list) JSON strings.

The CRS is by default the input's (``mesh.source_crs``: a geographic input is
segmented in metres and written back in degrees), or ``to_crs``. The layer
carries ``layer_crs`` of it (``georef.gis_crs``): a CRS that GIS formats cannot
store (the 3D UTM made for a geolocated Collada / KML model has no EPSG code and
no WKT1 form) is written as its horizontal CRS with an EPSG code (EPSG:326xx,
the same UTM zone, so x and y are unchanged), and Z stays the ellipsoidal
height of the 3D CRS (a 2D layer CRS does not declare what Z is).

Formats: GeoPackage 1.3 by default (``gpkg_version=``: "1.0" to "1.4"; 1.4 is
GDAL's default, about which QGIS up to 3.22 warns), layer ``layer`` or
"segments". GeoJSON and FlatGeobuf layers are named after the output file's
stem (``layer=`` to override). GeoJSON in WGS 84 longitude/latitude (EPSG:4326,
OGC:CRS84, or their 3D forms EPSG:4979 / OGC:CRS84h, whose Z is the ellipsoidal
height that RFC 7946 means by altitude) is written with ``RFC7946=YES``: no
``crs`` member, and every exterior ring counter-clockwise in plan view (holes
clockwise), as RFC 7946 requires, so the ring of a downward face (ground) or of
a wall may be reversed: GeoPackage and FlatGeobuf keep the 3D orientation of
rings, RFC 7946 GeoJSON does not. Coordinates keep 15 decimals
(``COORDINATE_PRECISION=15``): GDAL's RFC 7946 default of 7 snaps them to a
grid with GEOS, which reshapes walls (degenerate in plan view): 11 to 29 % of
the features of the Berlin sample and the demo, depending on the level.
GeoJSON in any other CRS is GDAL's pre-RFC 7946 GeoJSON, with a ``"crs"``
member naming it (e.g. ``urn:ogc:def:crs:EPSG::25832``) and full precision.
GeoJSON cannot say "no CRS": a layer of an input without CRS is written without
``crs`` member, which readers take for WGS 84 (the writer warns). GeoJSON string
attributes stay strings (``AUTODETECT_JSON_STRINGS=NO``: GDAL would otherwise
write a string such as 3D BAG's ``"[]"`` as a JSON array).
Files are written to a temporary name beside the output and renamed into place
(removed again on failure); an input is never overwritten.
The columns of a building's features are made in ``vector_columns``, their
geometry in ``vector_geometry``.
"""

from __future__ import annotations

import logging
import os
import warnings

import numpy as np
import pyproj

from .. import georef
from . import register_writer
from .atomic import atomic_output, check_output_path, input_paths

# the columns (figures, ids, attributes) live in their own module; every name they had here
# stays importable from here
from .vector_columns import (  # noqa: F401
    COLUMNS,
    LEVELS,
    RESERVED,
    _as_text,
    _azimuth_in,
    _building,
    _kind,
    _polygon_ids,
    _suffix,
    attribute_columns,
    geometry_type,
    layer_parts_many,
    prepare_figures,
)
from .vector_geometry import _multipolygons, _piece_geometry  # noqa: F401

log = logging.getLogger(__name__)

#: GeoPackage versions GDAL can write (dataset creation option VERSION)
GPKG_VERSIONS = ("1.0", "1.1", "1.2", "1.3", "1.4")


def _target_crs(mesh, to_crs):
    if to_crs is not None:
        return georef.as_crs(to_crs, name="to_crs")
    return mesh.source_crs or mesh.crs


def layer_crs(crs):
    """The CRS a layer carries for output CRS ``crs`` (pyproj.CRS or None).

    ``georef.gis_crs`` (an EPSG code where there is one), else the CRS itself if
    GDAL can store it (WKT1), else its 2D form (x and y unchanged, Z as computed).
    """
    if crs is None:
        return None
    key = crs.srs  # the definition it was made from: equal text, equal CRS
    if key not in _LAYER_CRS:
        if len(_LAYER_CRS) > 64:
            _LAYER_CRS.clear()
        _LAYER_CRS[key] = _layer_crs(crs)
    return _LAYER_CRS[key]


#: ``layer_crs`` by CRS definition: finding the EPSG code (``to_epsg``) takes
#: milliseconds, and a streaming writer asks for every batch it writes (its
#: buildings' CRSs are equal objects, one per chunk a pool's worker sent)
_LAYER_CRS: dict = {}


def _layer_crs(crs):
    from ..errors import CRSError

    out = georef.gis_crs(crs)
    if out is None or out.to_epsg() is not None:
        return out
    for make in (lambda: out, out.to_2d):
        try:
            cand = make()
            cand.to_wkt("WKT1_GDAL")
            return cand
        except (pyproj.exceptions.CRSError, TypeError):  # TypeError: to_2d of a CompoundCRS
            continue
    raise CRSError(
        None,
        f"GIS layers cannot store the CRS {crs.name!r}",
        fix="write the layer in a CRS with an EPSG code (--to-crs, Python to_crs=)",
    )


def as_segmentations(items, level: str = "segment") -> list:
    """Segmentation objects of ``items``: a Segmentation, a BuildingMesh, a
    PointSegmentation, or an iterable of them.

    A BuildingMesh (not segmented) becomes one segment per source polygon with the
    classes the file gave (``truth``; empty where none), confidence 1 and the
    file's face normals: a layer of the model as it is. A PointSegmentation is its
    facets (a building whose points gave no facet has no feature), or itself at
    ``level="point"``.
    """
    from ..cloud.result import PointSegmentation
    from ..mesh import BuildingMesh
    from ..result import Segmentation

    if isinstance(items, (BuildingMesh, Segmentation, PointSegmentation)):
        items = [items]
    out = []
    for it in items:
        if level == "point":
            if not isinstance(it, PointSegmentation):
                raise ValueError(
                    f"level='point' is for point clouds; {getattr(it, 'id', None) or it.mesh.id} is a mesh: "
                    "use segment, polygon or face"
                )
            out.append(it)
            continue
        if isinstance(it, PointSegmentation):
            if it.facets is None:
                from . import NO_FACET

                log.warning(NO_FACET, it.id, it.points.n_points)
                continue
            it = it.facets
        if isinstance(it, BuildingMesh):
            cls = it.truth if it.truth is not None else np.full(it.n_faces, "", dtype=str)
            it = Segmentation.build(
                it, it.face_polygon, cls, np.ones(it.n_faces), it.face_normals, method="none (as read)"
            )
        elif not isinstance(it, Segmentation):
            raise TypeError(
                f"a GIS layer is written from Segmentation or BuildingMesh objects, got {type(it).__name__}"
            )
        out.append(it)
    return out


def to_geodataframe(results, level: str = "segment", to_crs=None, attributes: bool = False):
    """GeoDataFrame of MultiPolygonZ features for an iterable of Segmentation.

    Parameters
    ----------
    results : Segmentation / BuildingMesh or an iterable of them (see ``as_segmentations``);
        all georeferenced, or none
    level : "segment", "polygon" or "face" (see the module docstring)
    to_crs : output CRS (anything pyproj accepts); None = the first building's input CRS
    attributes : add the input's own attributes as columns (``attribute_columns``)

    Columns ``COLUMNS`` (then the attributes), one feature per (segment, class),
    (polygon piece, class) or face; CRS ``layer_crs`` of the output CRS.
    """
    import geopandas as gpd
    import pandas as pd

    if level not in LEVELS:
        raise ValueError(f"level={level!r}: use one of {', '.join(LEVELS)}")
    if level == "point":
        from .pointcloud.layer import point_layer

        gdf = point_layer(as_segmentations(results, level), to_crs=to_crs)
        return gdf.set_crs(layer_crs(gdf.crs), allow_override=True) if gdf.crs is not None else gdf
    parts, geoms, counts, attrs = [], [], [], []
    crs, first = None, True
    from ..result import Segmentation

    segs = as_segmentations(results)
    # the batch's features in one pass (a pool's worker made them ahead)
    prepare_figures(segs, level)
    todo = [s for s in segs if isinstance(s, Segmentation) and s.mesh.n_faces and s.derived(("layer", level)) is None]
    made = {id(s): got for s, got in zip(todo, layer_parts_many(todo, level))}
    for seg in segs:
        mesh = seg.mesh
        # one layer, one CRS: to_crs, else the first building's output CRS for all
        dst = _target_crs(mesh, to_crs) if first else crs
        if to_crs is not None and mesh.crs is None:
            raise ValueError(
                f"building {mesh.id} has no CRS, so it cannot be written in to_crs={to_crs}; "
                f"give the input's CRS (--crs, Python crs=)"
            )
        if first:
            crs, first = dst, False
        elif (dst is None) != (mesh.crs is None):
            raise ValueError(
                f"building {mesh.id} is {'not ' if mesh.crs is None else ''}georeferenced, "
                f"unlike the first building of the layer; write them to separate layers"
            )
        if mesh.n_faces == 0:
            continue
        cols, (pts, ring_sizes, part_rings, feat_parts) = _building(seg, level, dst, made.get(id(seg)))
        # all rings of the building transformed at once
        pts = pts + mesh.origin
        if dst is not None and mesh.crs is not None and not georef.same_crs(dst, mesh.crs):
            pts = georef.transform(pts, mesh.crs, dst)
        parts.append(cols)
        geoms.append((pts, ring_sizes, part_rings, feat_parts))
        counts.append(len(cols["surface_id"]))
        # a part's own attributes, then its parent's where the part has none of that
        # name (3D BAG, Zurich: the year, the address are the Building's, not the parts')
        own = dict(mesh.attributes.get("parent_attributes") or {})
        own.update(mesh.attributes.get("attributes") or {})
        attrs.append(own)
    if geoms:
        pts, ring_sizes, part_rings, feat_parts = (np.concatenate([g[i] for g in geoms]) for i in range(4))
        # each feature's lowest and highest point, for all buildings at once (every
        # feature has a part, every part a ring, every ring points)
        part_pts = np.add.reduceat(ring_sizes, _starts(part_rings))
        feat_pts = np.add.reduceat(part_pts, _starts(feat_parts))
        f_start = _starts(feat_pts)
        z_min, z_max = np.minimum.reduceat(pts[:, 2], f_start), np.maximum.reduceat(pts[:, 2], f_start)
        geometry = _multipolygons(pts, ring_sizes, part_rings, feat_parts)
    else:
        z_min = z_max = np.zeros(0)
        geometry = np.zeros(0, dtype=object)
    data = {
        c: (np.concatenate([p[c] for p in parts]) if parts else np.zeros(0, dtype=object))
        for c in COLUMNS
        if c not in ("z_min", "z_max")
    }
    data["z_min"], data["z_max"] = z_min, z_max
    data = {c: data[c] for c in COLUMNS}
    if attributes:
        for name, col in attribute_columns(attrs).items():
            data[name] = pd.Series(col).repeat(counts).reset_index(drop=True) if counts else col[:0]
    return gpd.GeoDataFrame(pd.DataFrame(data), geometry=geometry, crs=layer_crs(crs))


def _starts(counts) -> np.ndarray:
    """(n,) index where each of ``counts`` (n,) consecutive runs starts."""
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)


_DRIVERS = {".gpkg": "GPKG", ".geojson": "GeoJSON", ".fgb": "FlatGeobuf"}
_WGS84_LONLAT = pyproj.CRS("OGC:CRS84")


def is_rfc7946_crs(crs) -> bool:
    """True when ``crs`` is WGS 84 longitude/latitude (EPSG:4326, OGC:CRS84, 2D or
    with ellipsoidal height): GeoJSON in it is written as RFC 7946."""
    if crs is None:
        return False
    try:
        return georef.horizontal(crs).to_2d().equals(_WGS84_LONLAT, ignore_axis_order=True)
    except pyproj.exceptions.CRSError:  # pragma: no cover - a CRS without a 2D form
        return False


def _write(results, path, level="segment", to_crs=None, layer=None, attributes=False, gpkg_version=None):
    """Write a GeoPackage / GeoJSON / FlatGeobuf layer (see the module docstring).

    gpkg_version : "1.0" .. "1.4", GeoPackage only; None = "1.3"
    layer : layer name; None = "segments" (GeoPackage) or the file's stem
    """
    import pyogrio

    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    driver = _DRIVERS[suffix]
    version = "1.3" if gpkg_version is None else str(gpkg_version)
    if version not in GPKG_VERSIONS:
        raise ValueError(f"gpkg_version={gpkg_version!r}: use one of {', '.join(GPKG_VERSIONS)}")
    results = as_segmentations(results, level)
    check_output_path(path, input_paths(results))
    gdf = to_geodataframe(results, level=level, to_crs=to_crs, attributes=attributes)
    stem = os.path.basename(path)[: -len(suffix)]
    dataset_options, layer_options = {}, _layer_options(driver, gdf.crs)
    if driver == "GPKG":
        dataset_options["VERSION"] = version
        name = layer or "segments"
    else:
        name = layer or stem
    # a GeoPackage that holds other layers keeps them: only this layer is replaced
    keep = driver == "GPKG" and _other_layers(path, name)
    if keep:
        log.info("%s: layer %r replaced, the other layers (%s) kept", path, name, ", ".join(keep))
    if gdf.crs is None and len(gdf):
        log.warning(
            "%s: written without a CRS (the input has none)%s; give the input's CRS "
            "(--crs, Python crs=) to georeference the layer",
            path,
            ", and GeoJSON readers take a layer without CRS for WGS 84 longitude/latitude"
            if driver == "GeoJSON"
            else "",
        )
    with atomic_output(path, input_paths(results), keep_existing=bool(keep)) as tmp:
        with warnings.catch_warnings():  # pyogrio's own no-CRS warning: said above, once
            warnings.filterwarnings("ignore", message="'crs' was not provided", category=UserWarning)
            pyogrio.write_dataframe(
                gdf,
                tmp,
                layer=name,
                driver=driver,
                geometry_type=geometry_type(level),
                dataset_options=dataset_options or None,
                layer_options=layer_options or None,
            )
    log.info("%s: %d features (%s level) in layer %r", path, len(gdf), level, name)
    return path


def _layer_options(driver: str, crs) -> dict:
    """GDAL layer creation options of a ``driver`` layer in ``crs`` (the layer's)."""
    opts = {}
    if driver == "GeoJSON":
        if is_rfc7946_crs(crs):
            # 15 decimals: GDAL's RFC 7946 default (7) snap-rounds with GEOS and reshapes walls
            opts.update(RFC7946="YES", COORDINATE_PRECISION="15")
        # strings stay strings: GDAL would write an attribute "[]" as a JSON array
        opts["AUTODETECT_JSON_STRINGS"] = "NO"
    return opts


def _other_layers(path, name) -> list[str]:
    """Layers other than ``name`` of an existing GeoPackage at ``path`` ([] if none or not one)."""
    if not os.path.isfile(path):
        return []  # (pyogrio, which imports geopandas, not needed: a pool's parent may never write)
    import pyogrio

    try:
        layers = pyogrio.list_layers(path)
    except Exception:  # not a GeoPackage (or unreadable): it is replaced as a whole
        return []
    return [str(n) for n, _ in layers if str(n) != name]


register_writer("GeoPackage", ".gpkg")(_write)
register_writer("GeoJSON", ".geojson")(_write)
register_writer("FlatGeobuf", ".fgb")(_write)
