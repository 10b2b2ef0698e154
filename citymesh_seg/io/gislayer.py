"""GeoPackage layers of surfaces read as building models: what ``segment`` and ``load``
write, or any layer of MultiPolygonZ features with a ``class`` column
(``layers.meshes_from_layer``: a building per ``building_id``, its polygons the
features', ``truth`` their class). A GeoPackage is read only when named: a folder's
``.gpkg`` files are outputs or footprints far more often than city models
(``inputs.expand_paths_found`` leaves them out)."""

from __future__ import annotations

from ..errors import InputError, NotACityModelError
from . import register_reader

#: what a layer needs to be read as buildings
NEEDS = "a MultiPolygonZ (or PolygonZ) layer with a 'class' column"


def _surface_layers(path, layer):
    import pyogrio
    from pyogrio.errors import DataSourceError

    try:
        listed = pyogrio.list_layers(path)
    except (DataSourceError, OSError) as exc:  # not a GeoPackage, a broken file
        raise InputError(path, f"cannot be opened as a GeoPackage: {exc}") from None
    names = [str(n) for n, g in listed if g and "Polygon" in str(g)]
    if layer is not None:
        if layer not in [str(n) for n, _ in listed]:
            raise InputError(path, f"has no layer {layer!r}", fix=f"its layers: {', '.join(map(str, listed[:, 0]))}")
        names = [layer]
    return names


@register_reader("GeoPackage", ".gpkg")
def read_gpkg(path, meta: dict, layer=None, crs=None):
    """Yield a BuildingMesh per ``building_id`` of every surface layer of ``path`` (or of
    ``layer``); NotACityModelError when no layer is one (:data:`NEEDS`)."""
    import pyogrio

    from ..georef import as_crs
    from ..layers import meshes_from_layer

    taken = 0
    for name in _surface_layers(path, layer):
        info = pyogrio.read_info(path, layer=name)
        if "class" not in list(info["fields"]):
            continue
        gdf = pyogrio.read_dataframe(path, layer=name)
        if not len(gdf) or not bool(gdf.geometry.has_z.all()):
            if layer is not None:
                raise InputError(path, f"layer {name!r}: features without Z", fix="city models need 3D polygons")
            continue
        layer_crs = as_crs(crs, path) if crs is not None else (as_crs(gdf.crs, path) if gdf.crs is not None else None)
        meta["crs"] = meta.get("crs") or layer_crs
        meta["version"] = "GeoPackage"
        for m in meshes_from_layer(gdf, crs=layer_crs):
            attrs = {**m.attributes, "format": "GeoPackage", "source_path": str(path), "layer": name}
            taken += 1
            yield m.replace(attributes=attrs)
    if not taken:
        raise NotACityModelError(path, f"no layer of building surfaces ({NEEDS})")
