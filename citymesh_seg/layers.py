"""City models as GIS layers as they are, and GIS layers back to city models (issue 17).

    from citymesh_seg.layers import load_layers, meshes_from_layer
    layers, report = load_layers(["city.gml"], bbox=(x0, y0, x1, y1), bbox_crs="EPSG:25832", split=True)
    meshes = meshes_from_layer(gdf)        # a layer with a class column -> BuildingMesh objects

``load_layers`` reads building models without segmenting them: each building's own
semantic surfaces (``truth``: the file's RoofSurface, WallSurface, ...), one feature
per thematic surface and class, ``surface_id`` the file's id of that surface (of the
polygon where the file has no thematic surfaces); where the file gives a face no class, the
classification of the geometry (``classify.classify``), and the building's
``method`` column says so (``file`` / ``derived (classify)`` / ``file + derived
(classify)``). A point cloud has no surfaces to read: its points go to a PointZ
layer ``points`` with the class of each derived from the geometry (``planar`` on the
points). Buildings are read one at a time and kept only when their bounds
intersect ``bbox`` (in ``bbox_crs``, default the building's own CRS) and their type
is among ``types``, so that a file larger than memory can be browsed by area.

``meshes_from_layer`` is the way back: the features of one ``building_id`` (every
feature its own building when the layer has no such column) become one building
whose polygons are the features' polygons (MultiPolygonZ, holes kept), ``truth`` the
feature's ``class`` and ``truth_surface`` its ``surface_id``; ``type``,
``parent_id`` and ``lod`` become the building's type, parent and LoD, and every
other column (but the package's computed ones: area, slope, ...) an attribute, so
that an edit made in a GIS (a class changed, an attribute added) is what the model
writers write.
"""

from __future__ import annotations

import logging
import os
from dataclasses import replace

import numpy as np

from .io.vector_columns import COLUMNS

log = logging.getLogger(__name__)

#: the ``method`` column of loaded features: the file's classes, derived ones, or both
FROM_FILE, DERIVED, MIXED = "file", "derived (classify)", "file + derived (classify)"
#: the package's columns that a layer carries back to its buildings (identity, class,
#: hierarchy); the others (``io.vector_columns.COLUMNS``: area, slope, ...) are computed
#: by the package and never become attributes
CARRIED = ("building_id", "surface_id", "class", "type", "parent_id", "lod")
COMPUTED = tuple(c for c in COLUMNS if c not in CARRIED)


def as_loaded(mesh):
    """``mesh`` as a Segmentation of its own surfaces (module docstring): segments are
    its thematic surfaces (its polygons where it has none), classes the file's where
    given and the classification's elsewhere."""
    from .classify import classify
    from .result import Segmentation

    n = mesh.n_faces
    truth = np.asarray(mesh.truth).astype(str) if mesh.truth is not None else np.full(n, "", dtype=str)
    given = truth != ""
    cls = truth.astype(object)
    if not given.all():
        derived = np.asarray(classify(mesh).classes).astype(str)
        cls[~given] = derived[~given]
    method = FROM_FILE if given.all() else (DERIVED if not given.any() else MIXED)
    surf = np.asarray(mesh.truth_surface).astype(str) if mesh.truth_surface is not None else np.full(n, "", dtype=str)
    key = np.where(surf != "", np.char.add("s", surf), np.char.add("p", mesh.face_polygon.astype(str)))
    names, labels = np.unique(key, return_inverse=True)
    pids = [p.id for p in mesh.polygons]
    # per segment the file's own id: the thematic surface's, else the polygon's
    ids = [k[1:] if k[0] == "s" else (pids[int(k[1:])] or f"{mesh.id}/polygon{k[1:]}") for k in names.tolist()]
    seg = Segmentation.build(mesh, labels.ravel(), cls.astype(str), np.ones(n), mesh.outward_normals, method=method)
    return replace(seg, params={"surface_ids": ids})


def _cloud_loaded(points):
    """A building's point cloud as loaded: no surfaces to read, so its points with the
    class of each derived from the geometry (``planar``'s planes on the points, the
    roof / wall / ground labels), ``method`` :data:`DERIVED`."""
    from dataclasses import replace as dc_replace

    from .pipeline import segment_item

    seg = segment_item(points, "planar")
    return dc_replace(seg, method=DERIVED)


def _in_bbox(mesh, bbox, bbox_crs, cache) -> bool:
    """The real bounds of ``mesh`` intersect ``bbox`` (x0, y0, x1, y1) given in ``bbox_crs``
    (None: the mesh's own CRS); ``cache`` holds the bbox transformed per mesh CRS."""
    if bbox is None:
        return True
    key = None if mesh.crs is None else mesh.crs.to_wkt()
    if key not in cache:
        box = tuple(float(b) for b in bbox)
        if bbox_crs is not None and mesh.crs is not None:
            from pyproj import CRS, Transformer

            t = Transformer.from_crs(CRS.from_user_input(bbox_crs), mesh.crs, always_xy=True)
            box = t.transform_bounds(*box, densify_pts=21)
        cache[key] = box
    x0, y0, x1, y1 = cache[key]
    if isinstance(getattr(type(mesh), "bounds", None), property):
        lo, hi = mesh.bounds  # real coordinates
    else:  # a building's points
        real = np.asarray(mesh.points) + mesh.origin
        lo, hi = real.min(axis=0), real.max(axis=0)
    return bool(lo[0] <= x1 and hi[0] >= x0 and lo[1] <= y1 and hi[1] >= y0)


def load_items(paths, *, lod=None, types=None, bbox=None, bbox_crs=None, crs=None, fallback_crs=None, progress=None):
    """(items, failures, outside): :func:`as_loaded` of every building of ``paths`` whose
    type is in ``types`` (None: all; a mesh without a type is a Building) and whose bounds
    meet ``bbox``; ``failures`` as ``api.read_files`` gives them; ``outside`` the number
    of buildings left out by the extent or the types. ``crs`` replaces every file's CRS
    (the readers' option); ``fallback_crs`` is given only to buildings that have none
    (one warning per file). Streams: only kept buildings stay."""
    from .api import expand_paths_found, open_stream
    from .errors import CityMeshError
    from .mesh import BuildingMesh
    from .segment import report

    found = expand_paths_found(paths)
    opts = {k: v for k, v in (("lod", lod), ("crs", crs)) if v is not None}
    items, failures, outside, cache = [], [], 0, {}
    wanted = None if not types else set(types)
    if fallback_crs is not None:
        opts["default_crs"] = fallback_crs  # the stream gives it to buildings without a CRS, warned
    for i, (path, _) in enumerate(found):
        report(progress, i / max(len(found), 1), f"reading {os.path.basename(path)}")
        try:
            for mesh in open_stream(path, **opts):
                kind = mesh.attributes.get("type") or "Building"
                if (wanted is not None and kind not in wanted) or not _in_bbox(mesh, bbox, bbox_crs, cache):
                    outside += 1
                    continue
                items.append(as_loaded(mesh) if isinstance(mesh, BuildingMesh) else _cloud_loaded(mesh))
                report(progress, i / max(len(found), 1), f"reading {os.path.basename(path)}: {len(items)} buildings")
        except CityMeshError as exc:
            failures.append((path, str(exc)))
    report(progress, 1.0, f"read {len(items)} buildings ({outside} outside the extent or types)")
    return items, failures, outside


def layer_name(kind, lod) -> str:
    """The layer of one object type and LoD: ``Building_lod2``, ``BuildingPart_lod2.2``;
    a building without type is a Building, one without LoD (a Collada model) ``lodx``."""
    kind, lod = _plain(kind), _plain(lod)
    return f"{kind or 'Building'}_lod{lod if lod not in (None, '') else 'x'}"


def load_layers(paths, *, split=False, to_crs=None, **options):
    """``({layer name: GeoDataFrame}, {"buildings", "outside", "failures"})``: the loaded
    buildings (:func:`load_items`, ``options``) as one layer ``surfaces``, or with
    ``split`` one layer per object type and LoD (:func:`layer_name`); the input's
    attributes as columns. Raises ValueError when nothing is left."""
    from .api import to_layer

    items, failures, outside = load_items(paths, **options)
    if not items:
        raise ValueError(f"no building to load ({outside} outside the extent or types, {len(failures)} files not read)")
    models = [it for it in items if hasattr(it, "mesh")]
    clouds = [it for it in items if not hasattr(it, "mesh")]
    layers = {}
    if models:
        gdf = to_layer(models, level="segment", to_crs=to_crs, attributes=True)
        own = {(it.mesh.id, k): sid for it in models for k, sid in enumerate(it.params["surface_ids"])}
        gdf["surface_id"] = [
            own.get((b, int(k)), s) for b, k, s in zip(gdf["building_id"], gdf["segment"], gdf["surface_id"])
        ]
        if split:
            key = [layer_name(t, lod) for t, lod in zip(gdf["type"], gdf["lod"])]
            layers = {name: gdf[np.asarray(key) == name].reset_index(drop=True) for name in dict.fromkeys(key)}
        else:
            layers = {"surfaces": gdf}
    if clouds:  # a PointZ layer: one feature per point
        pts = to_layer(clouds, level="point", to_crs=to_crs)
        pts.insert(len(pts.columns) - 1, "method", DERIVED)
        layers["points"] = pts
    return layers, {"buildings": len(items), "outside": outside, "failures": failures}


def write_layers(layers: dict, path) -> list[str]:
    """Write ``{name: GeoDataFrame}`` as the layers of one GeoPackage 1.3 ``path`` (written to
    a temporary name, then renamed: an interrupted run leaves no half-written file);
    the layer names in order."""
    import pyogrio

    from .io.atomic import atomic_output

    with atomic_output(path) as tmp:
        for name, gdf in layers.items():
            first = not os.path.exists(tmp)
            opts = {"dataset_options": {"VERSION": "1.3"}} if first else {"append": True}  # as the segment output
            pyogrio.write_dataframe(gdf, tmp, layer=name, driver="GPKG", **opts)
    return list(layers)


def frame(wkbs, columns: dict, crs=None):
    """A GeoDataFrame of WKB geometries and ``{column: values}`` (a GIS layer's features,
    e.g. QGIS's) in ``crs``: what :func:`meshes_from_layer` reads."""
    import geopandas as gpd
    import shapely

    return gpd.GeoDataFrame(columns, geometry=shapely.from_wkb(list(wkbs)), crs=crs)


def _rings(geom):
    """The polygons of a (Multi)Polygon Z as tuples of (k, 3) rings (closing point dropped)."""
    out = []
    for part in getattr(geom, "geoms", [geom]):
        if part.is_empty or part.geom_type != "Polygon":
            continue
        rings = [np.asarray(part.exterior.coords)] + [np.asarray(r.coords) for r in part.interiors]
        if any(r.shape[1] < 3 for r in rings):
            raise ValueError("a feature without Z: city models need 3D polygons (MultiPolygonZ)")
        out.append(tuple(r[:-1, :3] for r in rings))
    return out


def _plain(v):
    """A frame value as a plain Python value; None for missing (None, NaN)."""
    v = v.item() if hasattr(v, "item") else v
    return None if v is None or (isinstance(v, float) and np.isnan(v)) else v


def meshes_from_layer(gdf, crs=None) -> list:
    """BuildingMesh objects from a layer of MultiPolygonZ features with a ``class``
    column (module docstring); ``crs`` overrides the layer's. ValueError naming the
    column when there is no ``class``."""
    from .mesh import BuildingMesh
    from .polygons import SourcePolygon

    if "class" not in gdf.columns:
        raise ValueError(
            f"the layer has no 'class' column (columns: {', '.join(map(str, gdf.columns))}); "
            "add one with RoofSurface / WallSurface / GroundSurface / ... per feature"
        )
    from .georef import MetricChoice, as_crs

    crs = as_crs(crs if crs is not None else gdf.crs)
    metric = MetricChoice()  # a geographic layer (EPSG:6697, WGS 84): its buildings in metres
    ids = (
        gdf["building_id"].astype(str).tolist() if "building_id" in gdf.columns else [f"b{i}" for i in range(len(gdf))]
    )
    own = [c for c in gdf.columns if c not in ("geometry", *CARRIED, *COMPUTED)]
    classes = gdf["class"].tolist()
    sids = gdf["surface_id"].tolist() if "surface_id" in gdf.columns else [None] * len(gdf)
    rows: dict = {}
    for i, bid in enumerate(ids):
        rows.setdefault(bid, []).append(i)
    out = []
    geoms = gdf.geometry.tolist()
    for bid, idx in rows.items():
        polys = []
        for i in idx:
            cls = str(classes[i] or "")
            sid = str(sids[i]) if _plain(sids[i]) else None
            for k, rings in enumerate(_rings(geoms[i])):
                if crs is not None:
                    rings = tuple(metric.convert(r, crs)[0] for r in rings)
                polys.append(SourcePolygon(f"{bid}_f{i}_{k}", rings, cls or None, sid or f"{bid}_{cls}_{i}"))
        first = gdf.iloc[idx[0]]
        attrs = {"attributes": {c: _plain(first[c]) for c in own if _plain(first[c]) is not None}}
        for col, key in (("type", "type"), ("parent_id", "parent"), ("lod", "lod")):
            if col in gdf.columns and _plain(first[col]) not in (None, ""):
                attrs[key] = _plain(first[col])
        mesh_crs = metric.chosen if metric.chosen is not None else crs
        out.append(BuildingMesh.from_polygons(bid, polys, crs=mesh_crs, source_crs=crs, attributes=attrs))
    return out


__all__ = [
    "load_items",
    "load_layers",
    "write_layers",
    "frame",
    "as_loaded",
    "layer_name",
    "meshes_from_layer",
    "FROM_FILE",
    "DERIVED",
    "MIXED",
]
