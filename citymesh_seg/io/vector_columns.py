"""The columns of a GIS layer: figures and ids of a building's features, and its attributes.

``_building`` gives the columns (``COLUMNS`` but z_min / z_max, which the writer
takes from the transformed points) and the geometry arrays of one building's
features at a ``LEVELS`` level; ``attribute_columns`` types the input's own
attributes as columns (names outside ``RESERVED``). ``vector.to_geodataframe``
puts them together; the layout of the layer is described in ``vector``.
"""

from __future__ import annotations

import json

import numpy as np

from .. import georef
from ..figures import group_faces
from .vector_geometry import _piece_geometry, piece_geometry_many

LEVELS = ("segment", "polygon", "face", "point")  # "point": point clouds, one PointZ per point


def geometry_type(level: str) -> str:
    """The OGR geometry type of a layer at ``level``."""
    return "Point Z" if level == "point" else "MultiPolygon Z"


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
    "roof_type",
    "roof_type_code",
]
#: names an attribute column may not take as they are (case-insensitive): the package's
#: columns, the geometry column and the FID column names of GeoPackage / GDAL
RESERVED = tuple(COLUMNS) + ("geometry", "geom", "fid", "ogc_fid")


def _azimuth_in(dst, mesh, centers, az):
    """Azimuth (degrees from north in ``dst``) of azimuths ``az`` (grid north of ``mesh.crs``)
    at local points ``centers`` (k, 3): the direction turned into ``dst``."""
    if dst is None or mesh.crs is None or georef.same_crs(dst, mesh.crs):
        return az
    ok = np.isfinite(az)
    if not ok.any():
        return az
    d = np.stack([np.sin(np.radians(az[ok])), np.cos(np.radians(az[ok])), np.zeros(ok.sum())], axis=1)
    a = georef.transform(centers[ok] + mesh.origin, mesh.crs, dst)
    b = georef.transform(centers[ok] + mesh.origin + d, mesh.crs, dst)
    out = az.copy()
    if georef.is_geographic(dst):  # the geodesic's azimuth on dst's ellipsoid (lon, lat in degrees)
        fwd, _, _ = georef.horizontal(dst).get_geod().inv(a[:, 0], a[:, 1], b[:, 0], b[:, 1])
        out[ok] = np.asarray(fwd) % 360.0
    else:
        out[ok] = np.degrees(np.arctan2(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])) % 360.0
    return out


def _polygon_ids(mesh) -> np.ndarray:
    """(p,) object: gml:id of each source polygon, or ``<building_id>/<index>``."""
    return np.array([p.id or f"{mesh.id}/{i}" for i, p in enumerate(mesh.polygons)], dtype=object)


def _suffix(flag: np.ndarray, text: np.ndarray) -> np.ndarray:
    """``text`` where ``flag``, else "" (object arrays)."""
    return np.where(flag, text.astype(object), "")


def _building(seg, level, dst, made=None):
    """Columns (dict of (F,) arrays, z_min/z_max missing) and geometry of one building.

    The figures of the features: ``seg.parts`` (segment level) or ``seg.figures_of``
    the polygon pieces / faces; what does not depend on the output CRS ``dst``
    (everything but the azimuth) comes from ``layer_parts``.

    Geometry: points (N, 3) of all open rings back to back (local coordinates),
    ring sizes (R,), number of rings of each polygon part (P,) and number of parts
    of each feature (F,). ``made``: its ``layer_parts``, when made already.
    """
    cols, center, azimuth, geometry = layer_parts(seg, level) if made is None else made
    cols = dict(cols, azimuth=_azimuth_in(dst, seg.mesh, center, azimuth))
    return cols, geometry


def layer_parts(seg, level):
    """The part of ``_building`` that does not depend on the output CRS: columns but
    the azimuth, the features' centres (F, 3) and grid azimuths (F,), and the
    geometry; from ``prepare_layer`` when it was done for ``level``, else made now."""
    got = seg.derived(("layer", level))
    return got if got is not None else _layer_parts(seg, level)


def prepare_layer(seg, level) -> None:
    """Make ``layer_parts(seg, level)`` now and keep it with ``seg`` (``Segmentation.derive``):
    a pool's worker does this, so that the parent only transforms and writes. For a
    point cloud's result: on its facets (nothing at the point level)."""
    seg = getattr(seg, "facets", seg)
    if seg is None or level == "point":
        return
    seg.derive(("layer", level), _layer_parts(seg, level))


def prepare_layers(results, level) -> None:
    """``prepare_layer`` of each of ``results``, after ``prepare_figures``, the features
    of the buildings with faces made in one pass (``layer_parts_many``)."""
    from ..result import Segmentation

    if level == "point":
        return
    prepare_figures(results, level)
    batch = [s for s in results if isinstance(s, Segmentation) and s.mesh.n_faces]
    for seg, got in zip(batch, layer_parts_many(batch, level)):
        seg.derive(("layer", level), got)
    for seg in results:
        if not (isinstance(seg, Segmentation) and seg.mesh.n_faces):
            prepare_layer(seg, level)


def prepare_figures(results, level) -> None:
    """What the features of ``results`` (Segmentations) need from each building, made
    for all of them in one pass and kept with each: ``Segmentation.parts`` (segment
    level, ``result.cache_parts``) and the roof type (``roof_type.roof_types``)."""
    from ..result import Segmentation, cache_parts
    from ..roof_type import roof_types

    segs = [s for s in results if isinstance(s, Segmentation) and s.derived(("layer", level)) is None]
    if level == "segment":
        cache_parts(segs)
    todo = [s for s in segs if s.derived(("roof_type",)) is None and s.mesh.n_faces]
    for s, rt in zip(todo, roof_types(todo)):
        s.derive(("roof_type",), rt)


def layer_parts_many(results, level) -> list:
    """``_layer_parts`` of each of ``results`` (Segmentations with faces); at the segment
    level the features' geometry of all of them made in one pass
    (``vector_geometry.piece_geometry_many``): the same arrays as one by one."""
    if level != "segment" or len(results) < 2:
        return [_layer_parts(s, level) for s in results]
    items = []
    for s in results:
        fp, have_polys = _face_polygons(s.mesh)
        items.append((s.mesh, have_polys, fp, s.labels, s.classes, s.parts["part"], len(s.parts["area"])))
    return [_layer_parts(s, level, g) for s, g in zip(results, piece_geometry_many(items))]


def _face_polygons(mesh):
    """(polygon of each face (m,), whether the mesh has source polygons): a mesh
    without them has every face as its own polygon."""
    m = mesh.n_faces
    fp = mesh.face_polygon
    have_polys = len(mesh.polygons) > (int(fp.max()) if m else -1)
    return (fp if have_polys else np.arange(m)), have_polys


def _layer_parts(seg, level, geometry=None):
    """``layer_parts`` made now; ``geometry``: the features' (segment level), when known."""
    mesh = seg.mesh
    m = mesh.n_faces
    fp, have_polys = _face_polygons(mesh)
    if level == "segment" and geometry is not None:
        fig = seg.parts
        f_seg = fig["segment"]
        multi_cls = np.bincount(f_seg)[f_seg] > 1
        sid = np.char.add(f"{mesh.id}/segment", f_seg.astype(str)).astype(object) + _suffix(
            multi_cls, np.char.add("/", fig["class"])
        )
        return _columns(seg, fig, sid, np.full(len(f_seg), None, dtype=object), geometry)
    names, ci = np.unique(seg.classes, return_inverse=True)
    ci = ci.astype(np.int64)
    lab = seg.labels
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
        n_in = np.diff(np.concatenate([starts, [m]]))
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
    return _columns(seg, fig, sid, poly_id, (pts, ring_sizes, part_rings, feat_parts))


def _columns(seg, fig, sid, poly_id, geometry):
    """``layer_parts`` from the features' figures ``fig``, ids and geometry."""
    mesh = seg.mesh
    n = len(fig["area"])
    at = mesh.attributes
    lod = at.get("lod")
    rt = _roof_type(seg)
    cols = {
        "building_id": np.full(n, mesh.id, dtype=object),
        "surface_id": sid,
        "segment": fig["segment"].astype(np.int64),
        "class": fig["class"].astype(object),
        "confidence": fig["confidence"],
        "area": fig["area"],
        "slope": fig["slope"],
        "method": np.full(n, seg.method or "", dtype=object),
        "type": np.full(n, at.get("type"), dtype=object),
        "parent_id": np.full(n, at.get("parent"), dtype=object),
        "lod": np.full(n, None if lod is None else str(lod), dtype=object),
        "polygon_id": poly_id,
        "roof_type": np.full(n, rt.name, dtype=object),
        "roof_type_code": np.full(n, rt.code, dtype=np.int64),
    }
    return cols, fig["center"], fig["azimuth"], geometry


def _roof_type(seg):
    """The building's roof type (``roof_type.roof_type``, from its geometry and classes;
    ``prepare_figures`` may have found it already)."""
    from ..roof_type import roof_type

    got = seg.derived(("roof_type",))
    return got if got is not None else roof_type(seg)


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
