"""CityGML written building by building: ``CityGMLStream`` (``io.open_writer``).

``CityGMLStream(path, **options)`` takes the options of ``write_citygml`` (which
is a thin wrapper over it: one code path) and follows the ``io.StreamWriter``
protocol: ``write(items)`` any number of times, ``close()`` -> path, ``abort()``,
context manager. Each Building is serialized when it is complete (see
BuildingParts) into a temporary body file next to the output (``atomic``'s
naming, so a killed run's file is removed by the next write to that output);
nothing of a written Building is kept but its ids. ``close()`` writes the
document through ``atomic_output``: the header with the Envelope, the body
copied (``shutil.copyfileobj``), the footer. The body file is removed on close,
on ``abort()``, and when ``write()`` / ``close()`` raise (also Ctrl-C); an
exception inside ``write()`` or ``close()`` aborts the stream.

The rules that look at the whole run, as they work incrementally:

- Envelope (``gml:boundedBy/gml:Envelope`` of the CityModel): the minimum and
  maximum of every coordinate written (parts included), in the output CRS and
  in the axis order written (latitude first for a geographic CRS), accumulated
  building by building and written at close, with the output's srsName; absent
  when nothing was written (an empty run is a valid empty CityModel).
- Output CRS: ``to_crs`` when given, else the first building's (``source_crs``,
  else ``crs``). A later building in another CRS is reprojected to it, with one
  warning per output naming both CRSs; a building without CRS in a run whose
  first building has one, or the reverse, is a CRSError (the output could place
  only one of them). With ``to_crs`` given, a building without CRS is written
  as it is (as before).
- Version (``version=None``): decided at the first building: 3.0 when it is
  written below LoD 2 and carries classes (CityGML 2.0 has no place for them),
  else 2.0. A stream cannot look ahead, and buffering until a LoD 0/1 building
  with classes shows up would hold the whole run of an all-LoD 2 city, so a
  later LoD 0/1 building with classes in a 2.0 stream loses its classes (the
  usual warning, which says so). Pass ``version="3.0"`` for mixed LoDs.
  ``write_citygml``, which is given every building, still decides from all of
  them and passes the version on.
- Building ids: unique for the run (``RunIds``, the incremental form of
  ``io.results.unique_ids``): the first occurrence of (source file, id) keeps
  its id, a later one becomes ``<id>_2``, ``<id>_3``, ... (the original in
  ``attributes["source_id"]``), in order of arrival; the k-th occurrence of a
  part hangs under the k-th occurrence of its parent in its file (an id is
  reserved for a parent that has not come yet). One warning at close. Every
  gml:id (buildings, polygons, surfaces) is unique in the document
  (``io/xmlids.py``).
- BuildingParts: the last ``OPEN`` (64) Buildings stay open (their XML in
  memory), so parts (and a parent after its parts) that come within 64
  Buildings of the Building's first piece are written inside it, where the
  Building first came: output identical to a writer that gathers the whole
  run. A piece that comes later is written as a Building of its own (id with a
  suffix), with one warning at close.
- Inputs: an item whose ``source_path`` is the output is refused (InputError)
  before anything of it is written; ``close()`` checks every input seen.
"""

from __future__ import annotations

import contextlib
import logging
import os
import weakref
from collections import deque

from ... import georef
from ...errors import CRSError, InputError
from ...mesh import BuildingMesh
from ...result import Segmentation
from .. import StreamWriter, as_models, register_stream_writer
from ..atomic import check_output_path, temp_path
from ..results import IdClaims, as_meshes, warn_renamed, with_mesh
from .writer import _Writer, check_options, needs_3, warn_version_3

log = logging.getLogger("citymesh_seg.io.citygml")

#: Buildings kept open for their parts (see the module docstring)
OPEN = 64


class RunIds:
    """Building ids unique for one output, item by item (``io.results.unique_ids``
    incrementally; rules in the module docstring). Keeps ids only."""

    def __init__(self):
        self.ids = IdClaims()
        self.used, self.claims, self._claim = self.ids.used, self.ids.claims, self.ids.claim
        self.seen: dict = {}  # (source, original id) -> meshes seen with it
        self.renamed, self.first = 0, None

    def _copy(self, key, k) -> str:
        """The id of the k-th occurrence of ``key`` (claimed now if not yet)."""
        lst = self.claims.get(key, ())
        while len(lst) <= k:
            self._claim(key)
            lst = self.claims[key]
        return lst[k]

    def rename(self, item):
        """``item`` with its id (and its ``parent``) made unique; the same object when unchanged."""
        m = getattr(item, "mesh", item)
        src = m.attributes.get("source_path")
        key = (src, str(m.id))
        k = self.seen.get(key, 0)
        self.seen[key] = k + 1
        new = self._copy(key, k)
        attrs = None
        if new != m.id:
            self.renamed += 1
            self.first = self.first if self.first is not None else m.id
            attrs = dict(m.attributes, source_id=m.id)
        parent = m.attributes.get("parent")
        if parent is not None:
            p = self._copy((src, str(parent)), k)
            if p != parent:
                attrs = dict(attrs or m.attributes, parent=p)
        if attrs is None:
            return item
        return with_mesh(item, m.replace(id=new, attributes=attrs))

    def warn(self) -> None:
        warn_renamed(log, self.renamed, self.first)


class _Group:
    """One Building of the output while it is open: its own geometry (or None) and its parts."""

    def __init__(self, pid, gid, attrs):
        self.pid, self.gid, self.attrs = pid, gid, attrs
        self.own = None
        self.parts: list = []  # (gid, body, attributes) per part


def _remove(path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.remove(path)


class CityGMLStream(StreamWriter):
    """CityGML written building by building (options: ``write_citygml``'s; rules in
    the module docstring)."""

    def __init__(
        self,
        path,
        to_crs=None,
        classes=None,
        surface_ids=None,
        lod=None,
        decimals=3,
        version=None,
        attributes=True,
        facets=True,
    ):
        check_options(version, lod)
        self.path = os.fspath(path)
        self._real = os.path.realpath(check_output_path(self.path))
        self._to_crs = georef.as_crs(to_crs, name="to_crs")
        self._classes, self._surface_ids = classes, surface_ids
        self._facets = bool(facets)
        self._opts = (lod, decimals, attributes)
        self._version = None if version is None else str(version)
        self._auto = version is None
        self._w = None  # the serializer, made at the first building
        self._crs, self._crs_known, self._crs_warned = self._to_crs, self._to_crs is not None, False
        self._ids = RunIds()
        self._open: deque = deque()  # open Buildings, oldest first
        self._latest: dict = {}  # object id -> its open Building
        self._written: set = set()  # object ids of Buildings already written
        self._late = self._need_3 = 0
        self._inputs: set = set()
        self._body = temp_path(self.path)
        self._out = open(self._body, "w", encoding="utf-8")
        self._done = False
        self._cleanup = weakref.finalize(self, _discard, self._out, self._body)

    # -- the protocol
    def write(self, items) -> None:
        if self._done:
            raise ValueError(f"{self.path}: the CityGML stream is closed")
        items = as_models(items)  # a point cloud's result: its facets
        try:
            for item in items:
                self._add(item)
        except BaseException:
            self.abort()
            raise

    def close(self):
        if self._done:
            return self.path
        try:
            while self._open:
                self._flush(self._open.popleft())
            w = self._w or self._writer(self._version or "2.0")
            self._out.close()
            self._ids.warn()
            if self._late:
                log.warning(
                    "%s: %d BuildingPart(s) or parent(s) came more than %d Buildings after the first "
                    "piece of their Building: written as Building(s) of their own",
                    self.path,
                    self._late,
                    OPEN,
                )
            if self._auto and self._version == "3.0" and self._need_3:
                warn_version_3(self.path, self._need_3, " (decided at the first building)")
            if self._auto and self._version == "2.0" and w.dropped_classes:
                log.warning(
                    "%s: the version (2.0) was decided at the first building, which needs no 3.0: "
                    "give version='3.0' for runs of mixed LoDs",
                    self.path,
                )
            w.finish(self._body, sorted(self._inputs))
        finally:
            self._done = True
            self._cleanup()
        return self.path

    def abort(self) -> None:
        self._done = True
        self._open.clear()
        self._latest.clear()
        self._cleanup()

    # -- one item
    def _add(self, item) -> None:
        if not isinstance(item, (BuildingMesh, Segmentation)):
            raise TypeError(f"expected BuildingMesh or Segmentation, got {type(item).__name__}")
        item = self._ids.rename(item)
        (mesh,), classes, surface_ids = as_meshes(item, self._classes, self._surface_ids, facets=self._facets)
        src = mesh.attributes.get("source_path")
        if src and src not in self._inputs:
            if os.path.realpath(src) == self._real:
                raise InputError(self.path, "refusing to overwrite the input file", fix="choose another output path")
            self._inputs.add(src)
        self._check_crs(mesh)
        if self._auto:
            three = needs_3(mesh, classes, self._opts[0])
            self._need_3 += three
            if self._version is None:
                self._version = "3.0" if three else "2.0"
        w = self._w or self._writer(self._version)
        parent = mesh.attributes.get("parent")
        if mesh.attributes.get("type") == "BuildingPart" and parent:
            group = self._latest.get(str(parent))
            if group is None:  # the parent has no mesh (yet): written from the part's parent_attributes
                group = self._group(str(parent), mesh.attributes.get("parent_attributes"))
            gid = w.ids.take(mesh.id)
            group.parts.append((gid, w.body(mesh, gid, classes, surface_ids), mesh.attributes.get("attributes")))
            return
        group = self._latest.get(str(mesh.id))
        if group is not None and group.own is None:  # the parent after (some of) its parts
            group.attrs = mesh.attributes.get("attributes")
        else:
            group = self._group(str(mesh.id), mesh.attributes.get("attributes"))
        group.own = w.body(mesh, group.gid, classes, surface_ids)

    def _writer(self, version) -> _Writer:
        lod, decimals, attributes = self._opts
        self._w = _Writer(version, self.path, self._crs, lod, decimals, attributes, self._out)
        return self._w

    def _group(self, pid, attrs) -> _Group:
        """A new open Building (the oldest open one is written when more than OPEN are)."""
        self._late += pid in self._written
        group = self._latest[pid] = _Group(pid, self._w.ids.take(pid), attrs)
        self._open.append(group)
        if len(self._open) > OPEN:
            self._flush(self._open.popleft())
        return group

    def _flush(self, group) -> None:
        if self._latest.get(group.pid) is group:
            del self._latest[group.pid]
        self._written.add(group.pid)
        self._w.flush(group)

    def _check_crs(self, mesh) -> None:
        """The output CRS rule of the module docstring, for one building."""
        own = mesh.source_crs or mesh.crs
        if self._to_crs is not None:
            return
        if not self._crs_known:
            self._crs, self._crs_known = own, True
            return
        if (own is None) != (self._crs is None):
            raise CRSError(
                mesh.attributes.get("source_path") or mesh.id,
                f"building {mesh.id} has {'no CRS' if own is None else 'a CRS'}, unlike the first "
                f"building written to {self.path}",
                fix="give its CRS with --crs (Python: crs=), or write it to another output",
            )
        if own is not None and own != self._crs and not self._crs_warned:
            self._crs_warned = True
            log.warning(
                "%s: building %s is in %s, the first building in %s: reprojected to %s (to_crs= / "
                "--to-crs chooses the output CRS)",
                self.path,
                mesh.id,
                own.to_string(),
                self._crs.to_string(),
                self._crs.to_string(),
            )


def _discard(out, body) -> None:
    """Close and remove the body file (on close, abort, or when the stream is collected)."""
    with contextlib.suppress(OSError):
        out.close()
    _remove(body)


register_stream_writer("CityGML", CityGMLStream)
