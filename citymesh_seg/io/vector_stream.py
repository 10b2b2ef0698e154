"""GIS layers written building by building (``io.open_writer``), in bounded memory.

GeoPackage: ``GeoPackageStream``; GeoJSON and FlatGeobuf: ``StagedLayerStream``
(a GeoPackage stage, copied into the format as one Arrow stream on close).

Buildings given to :meth:`GeoPackageStream.write` are kept until a batch holds
``BATCH_FACES`` faces; the batch then becomes features (``to_geodataframe``,
exactly as the one-shot writer makes them) appended to the layer of a temporary
GeoPackage (pyogrio ``append=True``), which ``close`` moves into place. The
layer is the same as ``vector._write`` gives for the same buildings: the same
features in the same order, the same columns, CRS and dataset options.

Rules that the one-shot writer takes from the whole run are taken from the
first building here: the layer's CRS is ``to_crs``, else the first building's
input CRS; a later building in another CRS is reprojected to it (one warning
naming both); a building without CRS in a georeferenced layer (or the reverse)
is an error, as in ``to_geodataframe``. Failures given to ``add_failures`` go to
a non-spatial ``errors`` layer (``failures.ERROR_COLUMNS``) of the same file.

``attributes=True`` is not streamed: the type of an attribute column (numbers
where every building gives numbers, else strings) depends on every building, so
such a layer is made in one piece on close — memory then grows with the run.
"""

from __future__ import annotations

import logging
import os
import shutil
import warnings
from dataclasses import dataclass, field

from .. import georef
from ..errors import CRSError
from . import StreamWriter, register_stream_writer, writer_for
from .atomic import atomic_output, check_output_path, input_paths
from .vector import (
    _DRIVERS,
    GPKG_VERSIONS,
    _layer_options,
    _other_layers,
    _target_crs,
    _write,
    as_segmentations,
    geometry_type,
    layer_crs,
    to_geodataframe,
)

log = logging.getLogger("citymesh_seg.io.vector")

#: faces per appended batch: small enough that, in a pool run, the parent turns
#: buildings into features while the workers segment (a 20 MB run has ~30 000 faces)
BATCH_FACES = 10_000
#: features per Arrow batch when a staged layer is copied into GeoJSON / FlatGeobuf
BATCH_FEATURES = 20_000
#: the non-spatial layer of a run's failures
ERRORS_LAYER = "errors"


class _BatchedLayer(StreamWriter):
    """Buildings appended in batches to a GeoPackage layer at ``self._stage`` (the
    output's temporary file here; ``StagedLayerStream`` stages elsewhere). Options:
    those of ``vector._write``."""

    _failures: list

    def __init__(self, path, level="segment", to_crs=None, layer=None, attributes=False, gpkg_version=None):
        self.path = os.fspath(path)
        self._opts = dict(level=level, to_crs=to_crs, layer=layer, attributes=attributes, gpkg_version=gpkg_version)
        self._failures = []
        if attributes:  # see the module docstring: made on close
            super().__init__(path, writer_for(self.path), **self._opts)
            self._streaming = False
            return
        self._streaming = True
        version = "1.3" if gpkg_version is None else str(gpkg_version)
        if version not in GPKG_VERSIONS:
            raise ValueError(f"gpkg_version={gpkg_version!r}: use one of {', '.join(GPKG_VERSIONS)}")
        self._version, self._level = version, level
        self._name = layer or "segments"
        self._to_crs = georef.as_crs(to_crs, self.path, "to_crs")
        self._batch, self._faces = [], 0
        self._crs = self._first = None
        self._warned_crs = False
        self._n_features = 0
        self._ctx = self._tmp = self._stage = None
        self._quiet = False  # a worker's part (``write_part``): the parent warns, once
        self._created = False  # the layer exists in the stage

    # -- StreamWriter ---------------------------------------------------------------
    def write(self, items) -> None:
        if not self._streaming:
            return super().write(items)
        for seg in as_segmentations(items, self._level):
            if self._ctx is None:
                self._open(seg)
            self._check_crs(seg)
            self._batch.append(seg)
            self._faces += _source(seg).n_points if self._level == "point" else seg.mesh.n_faces
            if self._faces >= BATCH_FACES:
                self._flush()

    def close(self):
        if not self._streaming:
            path = super().close()
            self._errors_to(path)
            return path
        if self._ctx is None:  # nothing written: a valid, empty layer
            _write([], self.path, **{**self._opts, "to_crs": self._to_crs})
            self._errors_to(self.path)
            return self.path
        self._flush(final=True)
        self._finish()
        ctx, self._ctx = self._ctx, None
        ctx.__exit__(None, None, None)  # the atomic rename
        log.info("%s: %d features (%s level) in layer %r", self.path, self._n_features, self._level, self._name)
        return self.path

    def _finish(self) -> None:
        """What the temporary output still needs once every batch is in its stage."""

    def _errors_to(self, target) -> None:
        """Write the run's failures into ``target`` (a GeoPackage only)."""

    def abort(self) -> None:
        if not self._streaming:
            return super().abort()
        self._batch = []
        if self._ctx is not None:
            ctx, self._ctx = self._ctx, None
            try:
                raise RuntimeError("aborted")
            except RuntimeError as exc:
                ctx.__exit__(type(exc), exc, exc.__traceback__)  # removes the temporary file

    def append_part(self, part: LayerPart) -> bool:
        """Append the features of a worker's part (``write_part`` with this writer's
        ``part_options``) after those given so far, copied in SQLite
        (``gpkg_append``). False, appending nothing, when the part's CRS is not the
        layer's (or one of them has none) or its layer differs: the caller then
        writes the chunk's buildings with :meth:`write`, which reprojects or fails
        exactly as for any building."""
        from .gpkg_append import append_layer

        if not self._streaming:
            return False
        if self._ctx is None:
            self._open(part)
        if (self._crs is None) != (part.crs is None) or (
            part.crs is not None and not georef.same_crs(part.crs, self._crs)
        ):
            return False
        self._flush()  # the buildings given before come first
        if not self._created:
            if self._keep:
                return False
            shutil.copyfile(part.path, self._stage)  # the first features: the part is the layer
            self._created = True
        else:
            try:
                append_layer(self._stage, part.path, self._name)  # checks the layouts first
            except ValueError:  # another layout: nothing was appended
                return False
        self._n_features += part.features
        return True

    # -- internals ------------------------------------------------------------------
    def _open(self, first) -> None:
        """Output checks and the temporary file, at the first building (or part)."""
        inputs = list(first.inputs) if isinstance(first, LayerPart) else input_paths([first])
        check_output_path(self.path, inputs)
        keep = self._kept_layers()
        if keep:
            log.info("%s: layer %r replaced, the other layers (%s) kept", self.path, self._name, ", ".join(keep))
        self._ctx = atomic_output(self.path, inputs, keep_existing=bool(keep))
        self._tmp = self._ctx.__enter__()
        self._stage = self._stage_path()
        self._keep = bool(keep)
        self._first = first if isinstance(first, LayerPart) else _source(first)
        if self._to_crs is not None:
            self._crs = self._to_crs
        else:
            self._crs = first.crs if isinstance(first, LayerPart) else _target_crs(self._first, None)
        if self._crs is None and not self._quiet:
            log.warning(
                "%s: written without a CRS (the input has none); give the input's CRS "
                "(--crs, Python crs=) to georeference the layer",
                self.path,
            )

    def _check_crs(self, seg) -> None:
        mesh = _source(seg)
        if (self._crs is None) != (mesh.crs is None):
            none, other = (mesh, self._first) if mesh.crs is None else (self._first, mesh)
            raise CRSError(
                none.attributes.get("source_path") or none.id,
                f"building {none.id} has no CRS, unlike building {other.id} of "
                f"{other.attributes.get('source_path') or 'this run'}, written to the same layer {self.path}",
                fix="give its CRS with --crs (Python crs=), or write it to another output",
            )
        own = mesh.source_crs or mesh.crs
        if self._to_crs is None and own is not None and not self._warned_crs and not georef.same_crs(own, self._crs):
            self._warned_crs = True
            from ..api import crs_string

            log.warning(
                "inputs in different CRSs (%s: %s; %s: %s): all written in %s, the first "
                "building's; --to-crs chooses another",
                self._first.id,
                crs_string(self._crs),
                mesh.id,
                crs_string(own),
                crs_string(self._crs),
            )

    def _flush(self, final: bool = False) -> None:
        if not self._batch and not (final and self._n_features == 0):
            return  # (a pool's parent, appending parts, never needs pyogrio nor geopandas)
        import pyogrio

        gdf = to_geodataframe(self._batch, level=self._level, to_crs=self._crs)
        self._batch, self._faces = [], 0
        first_batch = self._n_features == 0 and not self._created
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="'crs' was not provided", category=UserWarning)
            pyogrio.write_dataframe(
                gdf,
                self._stage,
                layer=self._name,
                driver="GPKG",
                geometry_type=geometry_type(self._level),
                append=not first_batch,
                dataset_options={"VERSION": self._version} if first_batch and not self._keep else None,
            )
        self._created = True
        self._n_features += len(gdf)

    def _kept_layers(self) -> list[str]:
        return []

    def _stage_path(self) -> str:
        return self._tmp


class GeoPackageStream(_BatchedLayer):
    """Streaming form of the GeoPackage writer (options: those of ``vector._write``),
    with the run's failures as an ``errors`` layer (``add_failures``)."""

    def add_failures(self, failures) -> None:
        """Failures (``batch.Failure``) to write as the ``errors`` layer."""
        self._failures.extend(failures)

    def _kept_layers(self) -> list[str]:
        return _other_layers(self.path, self._name)

    def _finish(self) -> None:
        self._errors_to(self._tmp)
        if not self._failures:
            _drop_table(self._tmp, ERRORS_LAYER)  # an earlier run's list, copied with the kept layers

    def _errors_to(self, target) -> None:
        if not self._failures:
            return
        import geopandas as gpd  # noqa: F401  (pandas through geopandas' import)
        import pandas as pd
        import pyogrio

        from ..failures import ERROR_COLUMNS

        df = pd.DataFrame(
            [(f.file, f.building_id or "", f.stage, f.message) for f in self._failures], columns=list(ERROR_COLUMNS)
        )
        pyogrio.write_dataframe(df, target, layer=ERRORS_LAYER, driver="GPKG", append=False)


@dataclass(frozen=True)
class LayerPart:
    """The features of one chunk, written by a worker to a part GeoPackage
    (:func:`write_part`) for the parent to append (``append_part``).

    path : the part file; crs : its layer's CRS (pyproj.CRS or None)
    features : how many; inputs : the source files of its buildings
    id, attributes : of its first building (the layer's first, for messages)
    """

    path: str
    crs: object
    features: int
    inputs: tuple = ()
    id: str = ""
    attributes: dict = field(default_factory=dict)


def part_options(path, level="segment", to_crs=None, layer=None, attributes=False, gpkg_version=None):
    """The options of :func:`write_part` for a streamed layer output ``path`` (GeoPackage,
    GeoJSON, FlatGeobuf), or None where the output cannot take parts: a layer made on
    close (``attributes=True``, see the module docstring) or a GeoPackage whose other
    layers are kept (their file is the output's start, not a part)."""
    cls = writer_for(path).stream
    if attributes or not (isinstance(cls, type) and issubclass(cls, _BatchedLayer)):
        return None
    name = cls(path, level=level, to_crs=to_crs, layer=layer, gpkg_version=gpkg_version)._name
    if cls is GeoPackageStream and _other_layers(os.fspath(path), name):
        return None
    return {"level": level, "to_crs": to_crs, "layer": name, "gpkg_version": gpkg_version}


def write_part(results, path, options: dict) -> LayerPart:
    """Write the layer features of ``results`` (Segmentations, in order) to the part
    GeoPackage ``path`` with ``options`` (:func:`part_options`), exactly as the
    output's writer makes them."""
    sink = GeoPackageStream(path, **options)
    sink._quiet = True
    try:
        sink.write(results)
    except BaseException:
        sink.abort()  # no temporary file is left in the parts folder
        raise
    sink.close()
    first = sink._first
    return LayerPart(
        path=os.fspath(path),
        crs=sink._crs,
        features=sink._n_features,
        inputs=tuple(dict.fromkeys(input_paths(results))),
        id=getattr(first, "id", "") or "",
        attributes={"source_path": (getattr(first, "attributes", None) or {}).get("source_path")},
    )


def _source(seg):
    """The mesh of a Segmentation, the cloud of a PointSegmentation (the point level)."""
    return getattr(seg, "mesh", None) or seg.points


def _drop_table(gpkg, name: str) -> None:
    """Remove the non-spatial table ``name`` from a GeoPackage, if it has one."""
    import sqlite3

    con = sqlite3.connect(gpkg)
    try:
        if con.execute("SELECT 1 FROM gpkg_contents WHERE table_name = ?", (name,)).fetchone():
            con.execute(f'DROP TABLE IF EXISTS "{name}"')
            con.execute("DELETE FROM gpkg_contents WHERE table_name = ?", (name,))
            if con.execute("SELECT 1 FROM sqlite_master WHERE name = 'gpkg_ogr_contents'").fetchone():
                con.execute("DELETE FROM gpkg_ogr_contents WHERE table_name = ?", (name,))
            con.commit()
    finally:
        con.close()


class StagedLayerStream(_BatchedLayer):
    """Streaming form of the GeoJSON and FlatGeobuf writers, whose GDAL drivers cannot
    append: the batches go to a GeoPackage staged beside the output's temporary
    file, which ``close`` copies into the output's format as one Arrow stream
    (pyogrio ``open_arrow`` -> ``write_arrow``: batches of features, never the whole
    layer in memory), with the one-shot writer's layer name and layer options
    (RFC 7946 GeoJSON in WGS 84, JSON strings kept strings). Failures go to
    ``OUT.errors.csv`` (``failures.write_errors``): these formats hold one layer."""

    def __init__(self, path, level="segment", to_crs=None, layer=None, attributes=False, gpkg_version=None):
        super().__init__(path, level=level, to_crs=to_crs, layer=layer, attributes=attributes)
        suffix = os.path.splitext(self.path)[1]
        self._driver = _DRIVERS[suffix.lower()]
        if self._streaming:
            self._name = layer or os.path.basename(self.path)[: -len(suffix)]

    def _stage_path(self) -> str:
        return self._tmp + ".stage.gpkg"

    def _finish(self) -> None:
        import pyogrio
        from pyogrio.raw import write_arrow

        crs = layer_crs(self._crs) if self._crs is not None else None
        opts = _layer_options(self._driver, crs)
        if crs is not None:  # as pyogrio.write_dataframe gives it to GDAL
            epsg = crs.to_epsg()
            crs = f"EPSG:{epsg}" if epsg else crs.to_wkt("WKT1_GDAL")
        try:
            with pyogrio.open_arrow(self._stage, layer=self._name, batch_size=BATCH_FEATURES) as (meta, stream):
                write_arrow(
                    stream,
                    self._tmp,
                    layer=self._name,
                    driver=self._driver,
                    geometry_name=meta["geometry_name"] or "geometry",
                    geometry_type=geometry_type(self._level),
                    crs=crs,
                    layer_options=opts or None,
                )
        finally:
            _remove(self._stage)

    def abort(self) -> None:
        stage = self._stage
        super().abort()
        if stage is not None:
            _remove(stage)


def _remove(path) -> None:
    try:
        os.remove(path)
    except FileNotFoundError:
        pass


register_stream_writer("GeoPackage", GeoPackageStream)
register_stream_writer("GeoJSON", StagedLayerStream)
register_stream_writer("FlatGeobuf", StagedLayerStream)
