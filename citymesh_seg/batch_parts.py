"""Chunks whose GIS features the worker writes itself, as a part the parent appends.

With a layer output (GeoPackage, GeoJSON, FlatGeobuf) and a pool or a Dask
cluster, the run's :class:`batch.Job` carries ``layer_part`` (the options of
``vector_stream.write_part``, from ``vector_stream.part_options``) and the run a
``parts_dir``. Each worker then writes the features of its chunk to
``parts_dir/part-<index>.gpkg`` with the output's own writer
(:func:`finish_chunk`) and sends back only a :class:`Tally` of its buildings,
its failures and the part's name: the parent appends the part to the output in
SQLite (``GeoPackageStream.append_part``), and neither unpickles the buildings
nor makes their features again (:func:`written`). The output equals that of a
one-process run: the same features in the same order, made by the same code.

A part the output cannot take as it is (its first building's CRS is not the
layer's: inputs in several CRSs) is dropped and its chunk run again in the
parent, whose writer then reprojects or refuses its buildings as in any run.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field

from .errors import CityMeshError

log = logging.getLogger("citymesh_seg.batch")


@dataclass
class Tally:
    """What a run reports of the buildings it wrote: how many, their faces / points
    and the area (m²) of each class."""

    buildings: int = 0
    faces: int = 0
    points: int = 0
    areas: dict = field(default_factory=dict)

    def add(self, item) -> None:
        """Count one Segmentation (or a point cloud's result)."""
        self.buildings += 1
        if hasattr(item, "points"):
            self.points += item.points.n_points
        else:
            self.faces += item.mesh.n_faces
        for c, a in item.class_areas().items():
            self.areas[c] = self.areas.get(c, 0.0) + a

    def update(self, other: Tally) -> None:
        self.buildings += other.buildings
        self.faces += other.faces
        self.points += other.points
        for c, a in other.areas.items():
            self.areas[c] = self.areas.get(c, 0.0) + a


def part_path(parts_dir, index: int) -> str:
    return os.path.join(os.fspath(parts_dir), f"part-{index:06d}.gpkg")


def finish_chunk(res, job, parts_dir):
    """In a worker, after ``run_chunk``: with ``job.layer_part`` and a ``parts_dir``,
    the chunk's features written to its part (``res.part``: a LayerPart, ``res.tally``,
    ``res.results`` emptied); else, with ``job.layer_level``, the features made ahead
    (``vector_columns.prepare_layers``) for the parent to write. A part that cannot
    be written as one layer (its buildings in CRSs that cannot share one) is left
    to the parent, which reports it as a one-process run does."""
    if job.layer_part is not None and parts_dir is not None and res.results:
        from .io.vector_stream import write_part

        tally = Tally()
        for item in res.results:
            tally.add(item)
        try:
            res.part = write_part(res.results, part_path(parts_dir, res.chunk.index), job.layer_part)
        except CityMeshError as exc:
            log.info("%s: the parent writes this chunk's features (%s)", res.chunk.path, exc)
        else:
            res.tally, res.results = tally, []
            return res
    if job.layer_level is not None:
        from .io.vector_columns import prepare_layers

        prepare_layers(res.results, job.layer_level)
    return res


def written(results, sink, job, keep_parts: bool = False):
    """Yield, in input order, what the run's ChunkResults give a writer ``sink``: each
    Segmentation and Failure (as ``batch.iter_buildings``) for the caller to write,
    and for a chunk a worker wrote as a part, its :class:`Tally` once the part is
    appended to ``sink`` (then its failures). A part the sink does not take is run
    again here and its buildings yielded. Parts are removed once used, unless
    ``keep_parts`` (``--resume`` keeps them until the output is in place)."""
    from .batch import _one_blas_thread, iter_buildings, run_chunk

    for res in results:
        part = getattr(res, "part", None)
        if part is not None:
            taken = hasattr(sink, "append_part") and sink.append_part(part)
            if not keep_parts:
                _remove(part.path)
            if taken:
                yield res.tally
            else:
                log.info(
                    "%s: chunk %d run again here: its part's CRS or layer is not the output's",
                    res.chunk.path,
                    res.chunk.index,
                )
                with _one_blas_thread():  # as in-process chunks run
                    res = run_chunk(res.chunk, job)
        yield from iter_buildings([res])


def _remove(path) -> None:
    try:
        os.remove(path)
    except FileNotFoundError:
        pass
