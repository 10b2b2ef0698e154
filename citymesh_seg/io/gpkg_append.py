"""Append the features of one GeoPackage layer to the same layer of another, in SQLite.

A pool's workers (and Dask tasks) write the features of their chunk to a part
GeoPackage with the very writer the output uses (``vector_stream.write_part``);
the parent appends each part to the output with :func:`append_layer`: one
``INSERT ... SELECT`` per table in SQLite, so the parent neither unpickles the
buildings nor makes their features again.

The appended rows are the part's own bytes: the geometry blobs (whose header
carries the layer's ``srs_id``), the attributes, and the part's R-tree entries
(GDAL's float32 bounds), with each ``fid`` shifted past the target's last one
(the features keep their order: a part appended after another follows it, as a
one-process run writes them). The layer's triggers are dropped while the rows go
in and made again after (GDAL's R-tree triggers call ``ST_*`` functions that only
GDAL's own SQLite connection has), and the layer's extent in ``gpkg_contents``
and its ``gpkg_ogr_contents`` feature count are updated once. It all happens in
one transaction: a failure leaves the target as it was.
"""

from __future__ import annotations

import os
import sqlite3


def _q(name: str) -> str:
    """An SQL identifier, quoted."""
    return '"' + name.replace('"', '""') + '"'


def _schema(con, db: str, layer: str):
    """(columns: ((name, declared type), ...) without the fid, geometry column row,
    srs definition, rtree table or None) of ``layer`` in database ``db``."""
    cols = tuple((r[1], r[2].upper()) for r in con.execute(f"PRAGMA {db}.table_info({_q(layer)})") if not r[5])
    geom = con.execute(
        f"SELECT column_name, geometry_type_name, srs_id, z, m FROM {db}.gpkg_geometry_columns WHERE table_name = ?",
        (layer,),
    ).fetchone()
    if not cols or geom is None:
        return None
    srs = con.execute(f"SELECT definition FROM {db}.gpkg_spatial_ref_sys WHERE srs_id = ?", (geom[2],)).fetchone()
    rtree = con.execute(
        f"SELECT 1 FROM {db}.gpkg_extensions WHERE table_name = ? AND column_name = ? "
        "AND extension_name = 'gpkg_rtree_index'",
        (layer, geom[0]),
    ).fetchone()
    return cols, geom, srs[0] if srs else None, f"rtree_{layer}_{geom[0]}" if rtree else None


def same_layout(target, part, layer: str) -> bool:
    """Whether ``layer`` has the same columns (names and types), geometry column
    (``srs_id`` included), CRS (equal definitions) and spatial index in both
    GeoPackages: only then can :func:`append_layer` copy the part's rows (whose
    geometry blobs name the ``srs_id``; the target's definition stays)."""
    con = sqlite3.connect(os.fspath(target))
    try:
        con.execute("ATTACH DATABASE ? AS part", (os.fspath(part),))
        return _same(con, layer)
    except sqlite3.DatabaseError:
        return False
    finally:
        con.close()


def _same(con, layer):
    a, b = _schema(con, "main", layer), _schema(con, "part", layer)
    if a is None or b is None or a[:2] != b[:2] or a[3] != b[3]:
        return False
    return a[2] == b[2] or _same_crs(a[2], b[2])


def _same_crs(x, y) -> bool:
    """Two ``gpkg_spatial_ref_sys`` definitions of one CRS: the WKT GDAL writes for a
    CRS can differ between processes in details such as an ellipsoid's authority."""
    import pyproj

    try:
        return pyproj.CRS.from_wkt(x).equals(pyproj.CRS.from_wkt(y))
    except (pyproj.exceptions.CRSError, TypeError):
        return False


def append_layer(target, part, layer: str) -> int:
    """Append every feature of ``layer`` in the GeoPackage ``part`` to ``layer`` of
    ``target`` (see the module docstring); returns the number of features appended.
    ValueError (naming both files) when the layers differ (``same_layout``: the caller
    checks it first; parts are written with the output's writer and options)."""
    target, part = os.fspath(target), os.fspath(part)
    con = sqlite3.connect(target, isolation_level=None)
    try:
        con.execute("ATTACH DATABASE ? AS part", (part,))
        if not _same(con, layer):
            raise ValueError(f"{target}: layer {layer!r} of the part {part} has other columns, geometry or CRS")
        cols, geom, _, rtree = _schema(con, "main", layer)
        names = ", ".join(_q(c) for c, _ in cols)
        triggers = con.execute(
            "SELECT name, sql FROM main.sqlite_master WHERE type = 'trigger' AND tbl_name = ?", (layer,)
        ).fetchall()
        con.execute("BEGIN IMMEDIATE")
        try:
            for name, _ in triggers:
                con.execute(f"DROP TRIGGER main.{_q(name)}")
            (offset,) = con.execute(f"SELECT COALESCE(MAX(fid), 0) FROM main.{_q(layer)}").fetchone()
            n = con.execute(
                f"INSERT INTO main.{_q(layer)} (fid, {names}) "
                f"SELECT fid + ?, {names} FROM part.{_q(layer)} ORDER BY fid",
                (offset,),
            ).rowcount
            if rtree is not None:
                con.execute(
                    f"INSERT INTO main.{_q(rtree)} SELECT id + ?, minx, maxx, miny, maxy FROM part.{_q(rtree)}",
                    (offset,),
                )
            con.execute(
                "UPDATE main.gpkg_contents SET "
                "min_x = MIN(COALESCE(min_x, p.x0), COALESCE(p.x0, min_x)), "
                "min_y = MIN(COALESCE(min_y, p.y0), COALESCE(p.y0, min_y)), "
                "max_x = MAX(COALESCE(max_x, p.x1), COALESCE(p.x1, max_x)), "
                "max_y = MAX(COALESCE(max_y, p.y1), COALESCE(p.y1, max_y)), "
                "last_change = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') "
                "FROM (SELECT min_x AS x0, min_y AS y0, max_x AS x1, max_y AS y1 "
                "      FROM part.gpkg_contents WHERE table_name = ?) AS p "
                "WHERE table_name = ?",
                (layer, layer),
            )
            if con.execute("SELECT 1 FROM main.sqlite_master WHERE name = 'gpkg_ogr_contents'").fetchone():
                con.execute(
                    "UPDATE main.gpkg_ogr_contents SET feature_count = feature_count + ? "
                    "WHERE lower(table_name) = lower(?) AND feature_count IS NOT NULL",
                    (n, layer),
                )
            for _, sql in triggers:
                con.execute(sql)
            con.execute("COMMIT")
        except BaseException:
            con.execute("ROLLBACK")
            raise
        return n
    finally:
        con.close()
