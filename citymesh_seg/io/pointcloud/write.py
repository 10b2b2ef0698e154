"""LAS / LAZ output of point segmentations: the input file's points with the labels added.

The output has every point of the input file, in input order, with its
coordinates, ASPRS classification and other dimensions untouched (the same point
format, version, scales and offsets: the integers X, Y, Z are copied), and three
extra dimensions (LAS extra bytes, described in the header):

==============  =======  ===================================================
``segment``     int32    the point's segment in its building (``labels``), -1: none
``surface_class`` uint8  ``CLASS_CODES``: 0 none, 1 RoofSurface, 2 WallSurface,
                         3 GroundSurface, 4 OuterCeilingSurface
``building``    int32    1-based number of the point's building in the run, 0: none
==============  =======  ===================================================

A segment is named by ``(building, segment)``: segment numbers restart in each
building. Beside it, ``<out stem>.buildings.csv`` gives ``number, building_id,
n_points`` of each building (``out.laz`` -> ``out.buildings.csv``). An input that
has these dimensions already (an output segmented again) has them overwritten.

The results must all come from one LAS / LAZ file
(``points.attributes["source_path"]``), which is read again on ``close``; results
from several files, or from a PLY / PCD / XYZ file, are an InputError. When the
input header has no CRS and the results have one (``crs=`` when reading), it is
written into the output header (``LasHeader.add_crs``: GeoTIFF keys before LAS
1.4, WKT from 1.4). Both files go through ``atomic_output``; the input is never
overwritten.

Memory while streaming: per point of the results 17 bytes (file index, segment,
class code, building number) until ``close``, which then holds the input file
(``laspy.read``) and writes it.
"""

from __future__ import annotations

import csv
import logging
import os

import numpy as np

from ...errors import InputError, require
from .. import StreamWriter, register_stream_writer, register_writer
from ..atomic import atomic_output, check_output_path

log = logging.getLogger(__name__)

#: the extra dimensions: name, dtype, value where a point has none, description (at most 32 bytes)
EXTRA_DIMS = (
    ("segment", np.int32, -1, "segment in building, -1 none"),
    ("surface_class", np.uint8, 0, "1 roof 2 wall 3 ground 4 ceiling"),
    ("building", np.int32, 0, "building number (csv), 0 none"),
)


def buildings_csv_path(path) -> str:
    """``out.laz`` -> ``out.buildings.csv`` (beside it)."""
    return os.path.splitext(os.fspath(path))[0] + ".buildings.csv"


class LASStream(StreamWriter):
    """The LAS / LAZ output written building by building (the ``StreamWriter`` protocol):
    ``write`` keeps each result's file indices and codes, ``close`` writes the file."""

    def __init__(self, path, **options):
        super().__init__(path, None, **options)
        check_output_path(self.path)
        self._source = None
        self._parts = []  # (index, segment, surface_class) per building
        self._ids = []

    def write(self, items) -> None:
        for r in items:
            pts = getattr(r, "points", None)
            if pts is None or not hasattr(r, "class_codes"):
                raise TypeError(f"the LAS writer takes point segmentations, not {type(r).__name__}")
            src = pts.attributes.get("source_path")
            fmt = pts.attributes.get("format")
            if src is None or fmt != "LAS":
                raise InputError(
                    self.path,
                    f"building {pts.id} was not read from a LAS / LAZ file ({fmt or 'no source file'})",
                    fix="write it to a .gpkg (--level point), or read the points from LAS / LAZ",
                )
            if self._source is not None and os.path.realpath(src) != os.path.realpath(self._source):
                raise InputError(
                    self.path,
                    f"the results come from several files ({self._source}, {src}); a LAS output is "
                    "one input file's points with the labels added",
                    fix="write one output per input file, or write a .gpkg",
                )
            self._source = src
            labels = np.asarray(r.labels)
            self._parts.append((pts.index, np.where(labels >= 0, labels, -1).astype(np.int32), r.class_codes))
            self._ids.append((pts.id, pts.n_points, pts.crs))

    def close(self):
        parts, ids = self._parts, self._ids
        self._parts, self._ids = [], []
        las = _read_source(self._source) if self._source else _empty_las()
        n = len(las.points)
        values = _dims(las, parts, n, self._source)
        crs = next((c for _, _, c in ids if c is not None), None)
        _add_crs(las, crs, self._source)
        csv_path = buildings_csv_path(self.path)
        inputs = [self._source] if self._source else []
        with atomic_output(self.path, inputs) as tmp, atomic_output(csv_path, inputs) as tmp_csv:
            for name, _, _, _ in EXTRA_DIMS:
                las[name] = values[name]
            las.write(tmp, do_compress=self.path.lower().endswith(".laz"))
            with open(tmp_csv, "w", newline="", encoding="utf-8") as f:
                w = csv.writer(f)
                w.writerow(["number", "building_id", "n_points"])
                w.writerows((k, bid, npts) for k, (bid, npts, _) in enumerate(ids, 1))
        log.info("%s: %d of %d points in %d buildings", self.path, sum(len(p[0]) for p in parts), n, len(ids))
        return self.path

    def abort(self) -> None:
        self._parts, self._ids = [], []


def _read_source(path: str):
    laspy = require("laspy", "pointcloud", "writing LAS / LAZ files")
    try:
        return laspy.read(path)
    except Exception as exc:
        raise InputError(path, f"the input cannot be read again ({type(exc).__name__}: {exc})") from None


def _empty_las():
    """A LAS 1.4 file of no points (a run of no buildings)."""
    laspy = require("laspy", "pointcloud", "writing LAS / LAZ files")
    return laspy.LasData(laspy.LasHeader(version="1.4", point_format=6))


def _dims(las, parts, n: int, source) -> dict:
    """The extra dimensions' (n,) arrays (in ``las``'s header, added where missing)."""
    import laspy

    have = set(las.point_format.dimension_names)
    missing = [(name, dt, desc) for name, dt, _, desc in EXTRA_DIMS if name not in have]
    for name, dt, _, _ in EXTRA_DIMS:
        if name in have and las[name].dtype != np.dtype(dt):
            raise InputError(source, f"has a dimension {name!r} of type {las[name].dtype}, not {np.dtype(dt)}")
    if missing:
        las.add_extra_dims([laspy.ExtraBytesParams(name, dt, description=desc) for name, dt, desc in missing])
    values = {name: np.full(n, fill, dt) for name, dt, fill, _ in EXTRA_DIMS}
    taken = np.zeros(n, bool)
    for number, (index, seg, codes) in enumerate(parts, 1):
        if len(index) and (index.min() < 0 or index.max() >= n):
            raise InputError(source, f"building {number} has point indices beyond the file's {n} points")
        if taken[index].any():
            raise InputError(source, f"building {number} has points of an earlier building (read twice?)")
        taken[index] = True
        values["segment"][index] = seg
        values["surface_class"][index] = codes
        values["building"][index] = number
    return values


def _add_crs(las, crs, source) -> None:
    """Write ``crs`` into a header that has none; warn where the header's differs."""
    if crs is None:
        return
    try:
        have = las.header.parse_crs()
    except Exception:
        have = None
    if have is not None:
        if not have.equals(crs):
            log.warning("%s: results in %s, the header's CRS %s is kept", source, crs.name, have.name)
        return
    try:
        las.header.add_crs(crs)
    except Exception as exc:  # GeoTIFF keys cannot say every CRS (a custom one)
        log.warning("%s: the CRS %s cannot be written into the LAS header (%s)", source, crs.name, exc)


@register_writer("LAS", ".las", ".laz")
def write_las(results, path):
    """Write the point segmentations ``results`` of one LAS / LAZ file to ``path`` (see the
    module docstring); returns ``path``."""
    stream = LASStream(path)
    stream.write(results)
    return stream.close()


register_stream_writer("LAS", LASStream)
