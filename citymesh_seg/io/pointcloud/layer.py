"""The point level of a GIS layer: one PointZ feature per point of point segmentations."""

from __future__ import annotations

import numpy as np

from ... import georef
from ...errors import require

#: the columns of :func:`point_layer`, before the geometry
POINT_COLUMNS = ("building_id", "segment", "class", "confidence", "slope", "azimuth")


def point_layer(results, to_crs=None):
    """A GeoDataFrame of one PointZ feature per point of the PointSegmentation ``results``.

    Buildings in the order given, points in input order within each (their
    ``index`` order as read). Columns: ``building_id`` (str), ``segment`` (int64,
    -1 none), ``class`` (str, '' none), ``confidence`` (float64, [0, 1]), ``slope``
    and ``azimuth`` (float64 degrees of the point's segment plane, NaN none; the
    azimuth from grid north of the layer's CRS), geometry in real coordinates.

    CRS: ``to_crs`` when given (the points are transformed, the azimuths turned
    into its grid north), else the first building's; a building in another CRS
    is transformed into it. A building without a CRS among buildings with one is
    a ValueError (its coordinates cannot be placed).
    """
    gpd = require("geopandas", "gis", "writing GIS layers")
    import shapely

    from ..vector_columns import _azimuth_in

    results = list(results)
    dst = georef.as_crs(to_crs, name="to_crs")
    if dst is None:
        dst = next((r.points.crs for r in results if r.points.crs is not None), None)
    cols: dict = {name: [] for name in POINT_COLUMNS}
    xyz = []
    for r in results:
        pts = r.points
        if (pts.crs is None) != (dst is None):
            raise ValueError(
                f"building {pts.id} has {'no CRS' if pts.crs is None else 'a CRS'}, the layer "
                f"{'is in ' + dst.name if dst is not None else 'has none'}: give the input's CRS (crs=, --crs)"
            )
        real = pts.real_points
        xyz.append(real if dst is None or pts.crs == dst else georef.transform(real, pts.crs, dst))
        cols["building_id"].append(np.full(pts.n_points, pts.id, dtype=object))
        cols["segment"].append(np.asarray(r.labels, np.int64))
        cols["class"].append(np.asarray(r.classes, dtype=object))
        cols["confidence"].append(np.asarray(r.confidence, np.float64))
        cols["slope"].append(np.asarray(r.slope, np.float64))
        cols["azimuth"].append(_azimuth_in(dst, pts, pts.points, np.asarray(r.azimuth, np.float64)))
    dtypes = {"building_id": object, "segment": np.int64, "class": object}
    data = {k: np.concatenate(v) if v else np.zeros(0, dtypes.get(k, np.float64)) for k, v in cols.items()}
    p = np.concatenate(xyz) if xyz else np.zeros((0, 3))
    geometry = shapely.points(p[:, 0], p[:, 1], p[:, 2]) if len(p) else np.zeros(0, dtype=object)
    return gpd.GeoDataFrame(data, geometry=gpd.GeoSeries(geometry, crs=dst), crs=dst)
