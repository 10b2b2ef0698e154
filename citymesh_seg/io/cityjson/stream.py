"""``CityJSONStream``: CityJSON 2.0 / CityJSONSeq written building by building.

``CityJSONStream(path, **options)`` takes the options of ``write_cityjson`` (which is
a thin wrapper over it) and follows the ``io.StreamWriter`` protocol: ``write(items)``
any number of times, ``close()`` -> path, ``abort()``, context manager.

Each building becomes one CityJSONFeature (its CityObjects and its own vertex list,
see ``feature``), appended as one line to a temporary file beside the output. What
stays in memory is ids (the parent / children links, unique ids) and bounds, not
geometry. On ``close`` the output is made from that file in one pass (``assemble``)
and moved into place (``io.atomic.atomic_output``): ``.city.jsonl`` / ``.jsonl`` get
the header line (``transform``, ``metadata``, empty ``CityObjects`` / ``vertices``) and
the feature lines as written (re-encoded only where ``children`` changed; ``indent``
does not apply: one line per feature); ``.city.json`` / ``.json`` get one CityJSON
document. Temporary files are removed on close, abort and any exception.

Rules that look at the whole run, made incremental:

* ``transform``: ``scale`` as ``scale=`` or the default (1 mm; 1e-9 degrees
  horizontally in a geographic CRS); ``translate`` = the minimum x, y, z of the first
  building with coordinates (in the output CRS), fixed before it is written. A
  coordinate reads back as ``round((c - translate) / scale) * scale + translate``:
  within scale/2 of the building's coordinate, as in the one-shot writer before it,
  whose translate was the minimum of the whole run. One building: the same bytes.
* vertices are deduplicated within each building (sorted, as ``np.unique``) in its
  feature; a ``.city.json`` document writes a vertex shared with a building written
  shortly before once (``assemble.VertexWindow``: exact up to 262 144 vertices,
  bounded memory past that), in the order the features give (the one-shot writer
  sorted the whole run's vertices), so the bytes differ from before for more than
  one building, the coordinates read back do not.
* ids: unique over the run (``ids.RunIds``: later duplicates ``<id>_2``), parts
  under the copy of their parent; a parent without geometry is written once, with
  its first part; ``children`` are set on close to the objects written that name the
  object as parent (those the input listed first, in its order).
* output CRS: ``to_crs`` when given, else the first building's (``source_crs``, else
  ``crs``); a later building in another CRS is reprojected to it, with one warning;
  a building without CRS in a run with georeferenced ones is a CRSError.
* ``metadata.geographicalExtent``: min / max of every coordinate written.
* a mesh read from the output path is refused (InputError) before anything is written.
"""

from __future__ import annotations

import contextlib
import logging
import os

import numpy as np

from ... import georef
from ...errors import CRSError, InputError
from ...polygons import split_rings
from .. import StreamWriter, as_models
from ..atomic import atomic_output, temp_path
from ..results import as_meshes
from .assemble import JsonText, write_document, write_seq
from .decode import _LOD_RE, _norm_lod
from .encode import _jsonable, _standard_json, epsg_url
from .feature import WRITE_GEOMETRIES, Options, class_name, encode_building, per_polygon, stub_object
from .ids import RunIds

log = logging.getLogger(__package__)  # one logger for the format: citymesh_seg.io.cityjson

SEQ_SUFFIXES = (".jsonl", ".city.jsonl")


def _same_file(a, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


def _scale(scale, geographic: bool) -> np.ndarray:
    if scale is None:
        return np.array([1e-9, 1e-9, 1e-3]) if geographic else np.full(3, 1e-3)
    sc = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)).copy()
    if not (np.isfinite(sc).all() and (sc > 0).all()):
        raise ValueError(f"scale={scale!r} must be positive numbers")
    return sc


class CityJSONStream(StreamWriter):
    """CityJSON 2.0 (``.city.json``) or CityJSONSeq (``.city.jsonl``) written building
    by building (the ``io.StreamWriter`` protocol, its context manager inherited);
    options and returned figures as ``write_cityjson``."""

    def __init__(
        self,
        path,
        *,
        lod=None,
        geometry=None,
        classes=None,
        surface_ids=None,
        to_crs=None,
        scale=None,
        parts="keep",
        attributes=True,
        metadata=None,
        indent=None,
        facets=True,
    ):
        path = os.fspath(path)
        if geometry is not None and geometry not in WRITE_GEOMETRIES:
            raise ValueError(f"geometry={geometry!r}; use None (as read) or one of {', '.join(WRITE_GEOMETRIES)}")
        lod_s = None
        if lod is not None:
            lod_s = _norm_lod(lod)
            if lod_s is None or not _LOD_RE.match(lod_s):
                raise ValueError(f"lod={lod!r} is not a CityJSON LoD; use e.g. '2' or '2.2', or None for the LoD read")
        if parts not in ("keep", "flatten"):
            raise ValueError(f"parts={parts!r}; use 'keep' or 'flatten'")
        if not os.path.isdir(os.path.dirname(os.path.abspath(path))):
            raise InputError(path, "the output folder does not exist", fix="create it first")
        self.path = path
        self.seq = path.lower().endswith(SEQ_SUFFIXES)
        self._opt = Options(lod_s, geometry, parts, bool(attributes), path)
        self._classes, self._surface_ids, self._metadata, self._indent = classes, surface_ids, metadata, indent
        self._facets = bool(facets)
        self._dst = georef.as_crs(to_crs, path, "to_crs")
        self._to_crs_given = self._dst is not None
        self._crs_known = self._to_crs_given  # the output CRS is decided
        self._first_src = None  # (file, CRS) of the building that decided it
        self._sc = _scale(scale, self._dst is not None and georef.is_geographic(self._dst))
        self._scale_arg = scale
        self._translate = None
        self._qmin = np.full(3, np.iinfo(np.int64).max)  # minimum integer vertex written
        self._lo, self._hi = np.full(3, np.inf), np.full(3, -np.inf)
        self._ids = RunIds()
        self._written: set = set()  # ids of the CityObjects written
        self._parent_of: dict = {}  # object id -> its parent's id
        self._kids: dict = {}  # parent id -> written children, in write order
        self._wanted: dict = {}  # object id -> children written provisionally (the input's, installations)
        self._line_of: dict = {}  # object id -> feature line (0-based)
        self._inputs: set = set()
        self._n = {"buildings": 0, "polygons": 0, "vertices": 0, "degenerate": 0, "nonfinite": 0}
        self._warned_crs = False
        self._lines = 0
        self.summary = None
        self._tmp = temp_path(path)
        self._f = open(self._tmp, "w", encoding="utf-8")

    # ------------------------------------------------------------ writing
    def _output_crs(self, m):
        """Decide / check the output CRS for mesh ``m`` (see the module docstring)."""
        own = m.source_crs or m.crs
        if not self._crs_known:
            self._crs_known, self._dst = True, own
            self._first_src = (m.attributes.get("source_path") or m.id, own)
            if self._scale_arg is None and own is not None:
                self._sc = _scale(None, georef.is_geographic(own))
            return
        if (self._dst is None) != (m.crs is None):
            nocrs = (m.attributes.get("source_path") or m.id) if m.crs is None else self._first_src[0]
            raise CRSError(
                nocrs,
                "has no CRS, unlike other inputs of this run",
                fix="give its CRS with --crs (Python: crs=), or write it to another output",
            )
        if not self._to_crs_given and not self._warned_crs and own is not None and own != self._dst:
            self._warned_crs = True
            from ...api import crs_string

            log.warning(
                "inputs in different CRSs (%s: %s; %s: %s): all written in %s, the first building's; "
                "--to-crs (Python: to_crs=) chooses another",
                os.path.basename(str(self._first_src[0])),
                crs_string(self._dst),
                os.path.basename(str(m.attributes.get("source_path") or m.id)),
                crs_string(own),
                crs_string(self._dst),
            )

    def _rings(self, m) -> list:
        rr = [np.asarray(r, dtype=np.float64) + m.origin for p in m.polygons for r in p.rings]
        if rr and self._dst is not None and m.crs is None:
            raise CRSError(
                m.attributes.get("source_path") or m.id,
                f"building {m.id!r} has no CRS, so it cannot be written in {self._dst.name}",
                fix="leave to_crs=None or give the mesh a crs",
            )
        if rr and self._dst is not None and m.crs is not self._dst and self._dst != m.crs:
            sizes = [len(r) for r in rr]
            pts = georef.transform(np.concatenate(rr), m.crs, self._dst)
            rr = split_rings(pts, sizes)
        return rr

    def write(self, items) -> None:
        """Append buildings (BuildingMesh / Segmentation, or an iterable of them)."""
        if self._f is None:
            raise ValueError(f"{self.path}: the writer is closed")
        items = as_models(items)  # a point cloud's result: its facets
        items = [self._ids.take(it) for it in items]
        for it in items:
            src = getattr(it, "mesh", it).attributes.get("source_path")
            if src and os.path.exists(self.path) and _same_file(src, self.path):
                raise InputError(
                    self.path,
                    f"is the input file of building {getattr(it, 'mesh', it).id!r}; refusing to overwrite it",
                    fix="write to another path",
                )
        n = len(items)
        for k, it in enumerate(items):
            (m,), seg_cls, seg_sids = as_meshes(it, facets=self._facets)
            cls = per_polygon(self._classes if self._classes is not None else seg_cls, m, k, n, "classes")
            sids = per_polygon(self._surface_ids if self._surface_ids is not None else seg_sids, m, k, n, "surface_ids")
            if cls is None:
                cls = [p.truth for p in m.polygons]
                if sids is None:
                    sids = [p.truth_surface for p in m.polygons]
            cls = [class_name(c) for c in cls]
            if sids is None:
                sids = [None] * len(cls)
            self._output_crs(m)
            self._feature(m, cls, sids, self._rings(m))

    def _feature(self, m, cls, sids, rings) -> None:
        pts = np.concatenate(rings) if rings else np.zeros((0, 3))
        if len(pts):
            if self._translate is None:
                self._translate = pts.min(axis=0)
            self._lo, self._hi = np.minimum(self._lo, pts.min(axis=0)), np.maximum(self._hi, pts.max(axis=0))
        enc = encode_building(
            m, cls, sids, rings, self._translate if self._translate is not None else np.zeros(3), self._sc, self._opt
        )
        if m.id in self._written:
            raise ValueError(f"building {m.id!r} has the id of an installation written before; CityJSON ids are unique")
        for iid in list(enc.objects)[1:]:
            if iid in self._written:
                raise ValueError(
                    f"installation {iid!r} of building {m.id!r} has the id of another object; CityJSON ids are unique"
                )
        if len(enc.vertices):
            self._qmin = np.minimum(self._qmin, enc.vertices.min(axis=0))
        fid = m.id
        if enc.stub is not None and enc.stub[0] not in self._written and enc.stub[0] not in enc.objects:
            pid, par = stub_object(enc, self._opt, m.id)
            enc.objects[pid] = par
            fid = pid
        for oid, o in enc.objects.items():
            self._written.add(oid)
            self._line_of[oid] = self._lines
            for pid in o.get("parents", ()):
                self._parent_of[oid] = pid
                self._kids.setdefault(pid, []).append(oid)
            if enc.wanted.get(oid):
                self._wanted[oid] = enc.wanted[oid]
                o["children"] = list(enc.wanted[oid])
        feat = {"type": "CityJSONFeature", "id": fid, "CityObjects": enc.objects, "vertices": enc.vertices.tolist()}
        with _standard_json():
            self._f.write(JsonText().dumps(feat) + "\n")
        self._lines += 1
        self._inputs.update([m.attributes["source_path"]] if m.attributes.get("source_path") else [])
        self._n["buildings"] += 1
        self._n["polygons"] += enc.n_polygons
        self._n["vertices"] += len(enc.vertices)
        self._n["degenerate"] += enc.degenerate
        self._n["nonfinite"] += len(enc.nonfinite)

    # ------------------------------------------------------------ closing
    def _children(self) -> tuple[dict, set]:
        """({object id: final children} for the objects whose children differ from what
        was written, the feature lines they are on)."""
        changed = {}
        for oid in set(self._wanted) | set(self._kids):
            if oid not in self._written:
                continue
            wanted = self._wanted.get(oid, [])
            ws = set(wanted)
            final = [c for c in wanted if self._parent_of.get(c) == oid]
            final += [c for c in self._kids.get(oid, ()) if c not in ws]
            if final != wanted:
                changed[oid] = final
        return changed, {self._line_of[o] for o in changed}

    def _header(self) -> dict:
        nonfinite: list = []
        md = {}
        url = epsg_url(self._dst)
        if url:
            md["referenceSystem"] = url
        if np.isfinite(self._lo).all():
            md["geographicalExtent"] = np.r_[self._lo, self._hi].tolist()
        if self._metadata:
            md.update(_jsonable(dict(self._metadata), nonfinite))
        self._n["nonfinite"] += len(nonfinite)
        translate = self._translate if self._translate is not None else np.zeros(3)
        self._url = url
        return {
            "type": "CityJSON",
            "version": "2.0",
            "transform": {"scale": self._sc.tolist(), "translate": translate.tolist()},
            "metadata": md,
        }

    def close(self):
        """Write the output (atomic) and return its path; ``summary`` holds the figures."""
        if self._f is None:
            return self.path
        try:
            self._f.close()
            self._ids.warn()
            if self._n["degenerate"]:
                log.warning(
                    "%s: %d ring(s) have fewer than 3 distinct vertices at scale %s",
                    self.path,
                    self._n["degenerate"],
                    self._sc.tolist(),
                )
            header = self._header()
            if self._n["nonfinite"]:
                log.warning(
                    "%s: %d attribute value(s) are NaN or Infinity, which JSON cannot hold: written as null",
                    self.path,
                    self._n["nonfinite"],
                )
            changed, fix_lines = self._children()
            with atomic_output(self.path, sorted(self._inputs)) as out, _standard_json():
                if self.seq:
                    write_seq(out, self._tmp, dict(header, CityObjects={}, vertices=[]), changed, fix_lines)
                else:
                    shift = self._qmin if self._n["vertices"] else np.zeros(3, np.int64)
                    if shift.any():
                        header["transform"]["translate"] = (self._translate + shift * self._sc).tolist()
                    self._n["vertices"] = write_document(out, self._tmp, header, changed, self._indent, shift)
        finally:
            self._cleanup()
        n = self._n
        log.info(
            "%s: wrote %d buildings (%d objects), %d polygons, %d vertices",
            self.path,
            n["buildings"],
            len(self._written),
            n["polygons"],
            n["vertices"],
        )
        self.summary = {
            "path": self.path,
            "buildings": n["buildings"],
            "objects": len(self._written),
            "polygons": n["polygons"],
            "vertices": n["vertices"],
            "referenceSystem": self._url,
        }
        return self.path

    def _cleanup(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
        with contextlib.suppress(FileNotFoundError):
            os.remove(self._tmp)

    def abort(self) -> None:
        """Remove what was written; the output path is untouched."""
        self._cleanup()

    def __del__(self):
        with contextlib.suppress(Exception):
            self._cleanup()
