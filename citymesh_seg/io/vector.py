"""GIS layers of segmentations: GeoPackage, GeoJSON, FlatGeobuf (geopandas + pyogrio).

Geometry MultiPolygonZ, one feature per (segment, class), per (polygon piece,
class) or per face (``level``), attributes (``COLUMNS``)::

    building_id, surface_id, segment, class, confidence, area, slope, azimuth, z_min, z_max, method,
    type, parent_id, lod, polygon_id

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
  the plane are written as they are, see ``_union_in_plane``). ``polygon_id`` is the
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
input has none. ``attributes=True`` adds the input's own attributes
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
"""

from __future__ import annotations

import json
import logging
import os
import warnings

import numpy as np
import pyproj

from .. import georef
from ..figures import group_faces
from . import register_writer
from .atomic import atomic_output, check_output_path, input_paths
from .vector_geometry import _multipolygons, _piece_geometry

log = logging.getLogger(__name__)

LEVELS = ("segment", "polygon", "face")
COLUMNS = [
    "building_id",
    "surface_id",
    "segment",
    "class",
    "confidence",
    "area",
    "slope",
    "azimuth",
    "z_min",
    "z_max",
    "method",
    "type",
    "parent_id",
    "lod",
    "polygon_id",
]
#: GeoPackage versions GDAL can write (dataset creation option VERSION)
GPKG_VERSIONS = ("1.0", "1.1", "1.2", "1.3", "1.4")
#: names an attribute column may not take as they are (case-insensitive): the package's
#: columns, the geometry column and the FID column names of GeoPackage / GDAL
RESERVED = tuple(COLUMNS) + ("geometry", "geom", "fid", "ogc_fid")


def _target_crs(mesh, to_crs):
    if to_crs is not None:
        return georef.as_crs(to_crs, name="to_crs")
    return mesh.source_crs or mesh.crs


def _azimuth_in(dst, mesh, centers, az):
    """Azimuth (degrees from north in ``dst``) of azimuths ``az`` (grid north of ``mesh.crs``)
    at local points ``centers`` (k, 3): the direction turned into ``dst``."""
    if dst is None or mesh.crs is None or dst == mesh.crs:
        return az
    ok = np.isfinite(az)
    if not ok.any():
        return az
    d = np.stack([np.sin(np.radians(az[ok])), np.cos(np.radians(az[ok])), np.zeros(ok.sum())], axis=1)
    a = georef.transform(centers[ok] + mesh.origin, mesh.crs, dst)
    b = georef.transform(centers[ok] + mesh.origin + d, mesh.crs, dst)
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    if georef.is_geographic(dst):
        dx = dx * np.cos(np.radians(a[:, 1]))
    out = az.copy()
    out[ok] = np.degrees(np.arctan2(dx, dy)) % 360.0
    return out


def layer_crs(crs):
    """The CRS a layer carries for output CRS ``crs`` (pyproj.CRS or None).

    ``georef.gis_crs`` (an EPSG code where there is one), else the CRS itself if
    GDAL can store it (WKT1), else its 2D form (x and y unchanged, Z as computed).
    """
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


def _polygon_ids(mesh) -> np.ndarray:
    """(p,) object: gml:id of each source polygon, or ``<building_id>/<index>``."""
    return np.array([p.id or f"{mesh.id}/{i}" for i, p in enumerate(mesh.polygons)], dtype=object)


def _suffix(flag: np.ndarray, text: np.ndarray) -> np.ndarray:
    """``text`` where ``flag``, else "" (object arrays)."""
    return np.where(flag, text.astype(object), "")


def _building(seg, level, dst):
    """Columns (dict of (F,) arrays, z_min/z_max missing) and geometry of one building.

    The figures of the features: ``seg.parts`` (segment level) or ``seg.figures_of``
    the polygon pieces / faces.

    Geometry: points (N, 3) of all open rings back to back (local coordinates),
    ring sizes (R,), number of rings of each polygon part (P,) and number of parts
    of each feature (F,).
    """
    mesh = seg.mesh
    m = mesh.n_faces
    names, ci = np.unique(seg.classes, return_inverse=True)
    ci = ci.astype(np.int64)
    lab = seg.labels
    fp = mesh.face_polygon
    have_polys = len(mesh.polygons) > (int(fp.max()) if m else -1)
    if not have_polys:  # a mesh without source polygons: every face is its own polygon
        fp = np.arange(m)
    pids = _polygon_ids(mesh) if have_polys else np.char.add(f"{mesh.id}/", np.arange(m).astype(str)).astype(object)
    if level == "face":
        fig = seg.figures_of(np.arange(m), m)
        sid = np.char.add(f"{mesh.id}/face", np.arange(m).astype(str)).astype(object)
        poly_id = pids[fp]
        pts = mesh.vertices[mesh.faces].reshape(-1, 3)
        ring_sizes = np.full(m, 3, np.int64)
        part_rings = np.ones(m, np.int64)
        feat_parts = np.ones(m, np.int64)
    else:
        # pieces: the faces of one polygon in one segment with one class
        pc, order, starts = group_faces(fp, lab, ci)
        pfirst = order[starts]
        p_of = fp[pfirst]
        n_in = np.diff(np.r_[starts, m])
        whole = n_in == np.bincount(fp, minlength=len(pids))[p_of]
        if level == "polygon":
            fid = pc
            fig = seg.figures_of(pc, len(starts))
            ps, ps_order, ps_starts = group_faces(fp, lab)
            multi_seg = np.bincount(fp[ps_order[ps_starts]], minlength=len(pids))[p_of] > 1
            multi_cls = np.bincount(ps[pfirst])[ps[pfirst]] > 1
            poly_id = pids[p_of]
            sid = (
                poly_id
                + _suffix(multi_seg, np.char.add("/segment", lab[pfirst].astype(str)))
                + _suffix(multi_cls, np.char.add("/", names[ci[pfirst]]))
            )
        else:  # the Segmentation's (segment, class) parts
            fig = seg.parts
            fid, f_seg = fig["part"], fig["segment"]
            multi_cls = np.bincount(f_seg)[f_seg] > 1
            sid = np.char.add(f"{mesh.id}/segment", f_seg.astype(str)).astype(object) + _suffix(
                multi_cls, np.char.add("/", fig["class"])
            )
            poly_id = np.full(len(f_seg), None, dtype=object)
        pts, ring_sizes, part_rings, feat_parts = _piece_geometry(
            mesh, have_polys, fp, order, starts, n_in, p_of, whole, fid[pfirst], len(fig["area"])
        )
    n = len(fig["area"])
    at = mesh.attributes
    lod = at.get("lod")
    cols = {
        "building_id": np.full(n, mesh.id, dtype=object),
        "surface_id": sid,
        "segment": fig["segment"].astype(np.int64),
        "class": fig["class"].astype(object),
        "confidence": fig["confidence"],
        "area": fig["area"],
        "slope": fig["slope"],
        "azimuth": _azimuth_in(dst, mesh, fig["center"], fig["azimuth"]),
        "method": np.full(n, seg.method or "", dtype=object),
        "type": np.full(n, at.get("type"), dtype=object),
        "parent_id": np.full(n, at.get("parent"), dtype=object),
        "lod": np.full(n, None if lod is None else str(lod), dtype=object),
        "polygon_id": poly_id,
    }
    return cols, (pts, ring_sizes, part_rings, feat_parts)


def _kind(v):
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, (int, np.integer)):
        return "int"
    if isinstance(v, (float, np.floating)):
        return "float"
    if isinstance(v, str):
        return "str"
    return "json"


def _as_text(v):
    """A value as a string column entry: strings as they are, everything else as JSON."""
    if v is None or isinstance(v, str):
        return v
    if isinstance(v, np.generic):
        v = v.item()
    return json.dumps(v, ensure_ascii=False, default=str)


def attribute_columns(per_building, taken=RESERVED):
    """Columns of the input's own attributes, one value per building.

    Parameters
    ----------
    per_building : list of dict (``mesh.attributes["attributes"]``, JSON-able)
    taken : names already used by the layer (compared ignoring case)

    Returns ``{column name: (b,) array}`` in order of first appearance. Names are
    kept; a name that equals a taken one (ignoring case: GeoPackage column names
    are case-insensitive) gets the prefix "attr_", and a number ("attr_class_2")
    if another attribute has that name already. Values: numbers stay numbers where every
    building that has the attribute gives a number (int64 where all are integers,
    else float64), likewise booleans and strings; a name with values of mixed
    types becomes strings (JSON for non-strings); nested values (dict, list) are
    JSON strings. A building without the attribute gets null.
    """
    import pandas as pd

    names: dict = {}
    for d in per_building:
        for k in d or {}:
            names.setdefault(k, None)
    # names: an attribute keeps its own name unless a package column has it; the renamed
    # ones (attr_<name>, attr_<name>_2, ...) come second and avoid every name already given
    taken_cf = {t.casefold() for t in taken}
    col_names: dict = {}
    used: set = set(taken_cf)
    for name in names:
        cf = str(name).casefold()
        if cf not in taken_cf and cf not in used:
            col_names[name] = str(name)
            used.add(cf)
    for name in names:
        if name in col_names:
            continue
        base = f"attr_{name}"
        col, i = base, 2
        while col.casefold() in used:
            col, i = f"{base}_{i}", i + 1
        col_names[name] = col
        used.add(col.casefold())
    out = {}
    for name in names:
        vals = [(d or {}).get(name) for d in per_building]
        present = [v for v in vals if v is not None]
        kinds = {_kind(v) for v in present}
        if kinds and kinds <= {"bool"}:
            col = pd.array(vals, dtype="boolean")
        elif kinds and kinds <= {"int"} and all(-(2**63) <= int(v) < 2**63 for v in present):
            col = pd.array([None if v is None else int(v) for v in vals], dtype="Int64")
        elif kinds and kinds <= {"int", "float"}:
            col = np.array([np.nan if v is None else float(v) for v in vals], dtype=np.float64)
        else:
            col = np.array([_as_text(v) for v in vals], dtype=object)
        out[col_names[name]] = col
    return out


def as_segmentations(items) -> list:
    """Segmentation objects of ``items``: a Segmentation, a BuildingMesh, or an iterable of them.

    A BuildingMesh (not segmented) becomes one segment per source polygon with the
    classes the file gave (``truth``; empty where none), confidence 1 and the
    file's face normals: a layer of the model as it is.
    """
    from ..mesh import BuildingMesh
    from ..result import Segmentation

    if isinstance(items, (BuildingMesh, Segmentation)):
        items = [items]
    out = []
    for it in items:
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
    parts, geoms, counts, attrs = [], [], [], []
    crs, first = None, True
    for seg in as_segmentations(results):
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
        cols, (pts, ring_sizes, part_rings, feat_parts) = _building(seg, level, dst)
        # all rings of the building transformed at once
        pts = pts + mesh.origin
        if dst is not None and mesh.crs is not None and dst != mesh.crs:
            pts = georef.transform(pts, mesh.crs, dst)
        feat_pts = np.add.reduceat(ring_sizes, np.r_[0, np.cumsum(part_rings)[:-1]]) if len(part_rings) else ring_sizes
        feat_pts = np.add.reduceat(feat_pts, np.r_[0, np.cumsum(feat_parts)[:-1]])
        f_start = np.r_[0, np.cumsum(feat_pts)[:-1]]
        cols["z_min"] = np.minimum.reduceat(pts[:, 2], f_start)
        cols["z_max"] = np.maximum.reduceat(pts[:, 2], f_start)
        parts.append(cols)
        geoms.append((pts, ring_sizes, part_rings, feat_parts))
        counts.append(len(cols["surface_id"]))
        # a part's own attributes, then its parent's where the part has none of that
        # name (3D BAG, Zurich: the year, the address are the Building's, not the parts')
        own = dict(mesh.attributes.get("parent_attributes") or {})
        own.update(mesh.attributes.get("attributes") or {})
        attrs.append(own)
    data = {c: (np.concatenate([p[c] for p in parts]) if parts else np.zeros(0, dtype=object)) for c in COLUMNS}
    if geoms:
        geometry = _multipolygons(*(np.concatenate([g[i] for g in geoms]) for i in range(4)))
    else:
        geometry = np.zeros(0, dtype=object)
    if attributes:
        for name, col in attribute_columns(attrs).items():
            data[name] = pd.Series(col).repeat(counts).reset_index(drop=True) if counts else col[:0]
    return gpd.GeoDataFrame(pd.DataFrame(data), geometry=geometry, crs=layer_crs(crs))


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
    results = as_segmentations(results)
    check_output_path(path, input_paths(results))
    gdf = to_geodataframe(results, level=level, to_crs=to_crs, attributes=attributes)
    stem = os.path.basename(path)[: -len(suffix)]
    dataset_options, layer_options = {}, {}
    if driver == "GPKG":
        dataset_options["VERSION"] = version
        name = layer or "segments"
    else:
        name = layer or stem
        if driver == "GeoJSON" and is_rfc7946_crs(gdf.crs):
            # 15 decimals: GDAL's RFC 7946 default (7) snap-rounds with GEOS and reshapes walls
            layer_options.update(RFC7946="YES", COORDINATE_PRECISION="15")
        if driver == "GeoJSON":
            # strings stay strings: GDAL would write an attribute "[]" as a JSON array
            layer_options["AUTODETECT_JSON_STRINGS"] = "NO"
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
                geometry_type="MultiPolygon Z",
                dataset_options=dataset_options or None,
                layer_options=layer_options or None,
            )
    log.info("%s: %d features (%s level) in layer %r", path, len(gdf), level, name)
    return path


def _other_layers(path, name) -> list[str]:
    """Layers other than ``name`` of an existing GeoPackage at ``path`` ([] if none or not one)."""
    import pyogrio

    if not os.path.isfile(path):
        return []
    try:
        layers = pyogrio.list_layers(path)
    except Exception:  # not a GeoPackage (or unreadable): it is replaced as a whole
        return []
    return [str(n) for n, _ in layers if str(n) != name]


register_writer("GeoPackage", ".gpkg")(_write)
register_writer("GeoJSON", ".geojson")(_write)
register_writer("FlatGeobuf", ".fgb")(_write)
