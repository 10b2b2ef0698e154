"""The CRS of a GeoPackage layer written by another program set to the one the
package's own GIS writer gives it (``vector.layer_crs``), so that every front end
writes the same layer: QGIS 3.22's writer keeps only the horizontal part of a compound
CRS (EPSG:6668 for PLATEAU's EPSG:6697; EPSG:25832 for NRW's ETRS89 / UTM 32N +
DHHN2016, which has no EPSG code and which GDAL stores as WKT)."""

from __future__ import annotations

import contextlib
import sqlite3

from ..errors import InputError


def set_layer_crs(path, crs, layer: str | None = None) -> bool:
    """Give ``layer`` (default: every feature table) of the GeoPackage ``path`` the layer
    CRS of ``crs`` (anything pyproj takes): a ``gpkg_spatial_ref_sys`` row added when
    missing, as GDAL writes one (an EPSG code: organization EPSG, definition WKT 1 or
    "undefined" where WKT 1 cannot hold it; no code: organization NONE, srs_id 100000
    or the next free one, definition WKT 1), ``gpkg_geometry_columns`` and
    ``gpkg_contents`` pointed at it. False when nothing had to change."""
    import pyproj

    from .vector import layer_crs

    c = layer_crs(pyproj.CRS.from_user_input(crs))
    if c is None:
        return False
    code = c.to_epsg()
    try:
        wkt = c.to_wkt("WKT1_GDAL") or "undefined"
    except pyproj.exceptions.CRSError:
        wkt = "undefined"
    try:
        return _set(path, layer, c, code, wkt)
    except sqlite3.Error as exc:
        raise InputError(str(path), f"cannot set the layer CRS to {c.name}: {exc}") from None


def _set(path, layer, c, code, wkt) -> bool:
    """The rows of :func:`set_layer_crs` for CRS ``c`` (EPSG ``code`` or None, its WKT 1)."""
    with contextlib.closing(sqlite3.connect(str(path))) as db, db:
        where, args = ("", ()) if layer is None else (" WHERE table_name = ?", (layer,))
        rows = db.execute(f"SELECT table_name, srs_id FROM gpkg_geometry_columns{where}", args).fetchall()
        if code is not None:
            srs_id, org = code, "EPSG"
            known = db.execute("SELECT 1 FROM gpkg_spatial_ref_sys WHERE srs_id = ?", (srs_id,)).fetchone()
        else:
            org = "NONE"
            same = db.execute(
                "SELECT srs_id FROM gpkg_spatial_ref_sys WHERE organization = 'NONE' AND definition = ?", (wkt,)
            ).fetchone()
            known = same is not None
            srs_id = (
                same[0]
                if known
                else max(100000, *[r[0] + 1 for r in db.execute("SELECT srs_id FROM gpkg_spatial_ref_sys")])
            )
        if not rows or all(r[1] == srs_id for r in rows):
            return False
        if not known:
            db.execute(
                "INSERT INTO gpkg_spatial_ref_sys (srs_name, srs_id, organization, organization_coordsys_id, "
                "definition, description) VALUES (?, ?, ?, ?, ?, ?)",
                (c.name, srs_id, org, srs_id, wkt, c.name),
            )
        for table, _ in rows:
            db.execute("UPDATE gpkg_geometry_columns SET srs_id = ? WHERE table_name = ?", (srs_id, table))
            db.execute("UPDATE gpkg_contents SET srs_id = ? WHERE table_name = ?", (srs_id, table))
    return True
