"""I/O registry: one module per format registers its readers (and writers) by suffix.

``read(path, **options)`` picks the reader by the file's suffix (longest match,
case-insensitive) and yields ``BuildingMesh`` objects one building at a time.
``open_stream`` gives the same iterator plus ``meta``: format, version and CRS of
the file, filled in by the reader as it goes.

A reader is a function ``reader(path, meta: dict, **options) -> Iterator[BuildingMesh]``
registered with ``@register_reader("CityGML", ".gml", ".citygml", ...)``.
"""

from __future__ import annotations

import importlib
import inspect
import logging
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from .. import georef
from ..errors import CRSError, InputError, UnknownFormatError
from ..suffixes import NAMED_ONLY, READER_SUFFIXES, WRITER_SUFFIXES

log = logging.getLogger(__name__)

_READERS: dict[str, Reader] = {}
_WRITERS: dict[str, Writer] = {}
#: the modules that register readers (and writers), and those that register writers only
_READER_MODULES = ("citygml", "cityjson", "collada", "kml", "meshfile", "pointcloud", "gislayer")
_MODULES = _READER_MODULES + ("vector", "vector_stream", "segfile")
_loaded: set = set()
#: the suffixes each format module registers (``suffixes.py``): finding the reader or
#: writer of a file imports that format's modules alone (``citymesh-seg info`` on a
#: CityGML file imports no CityJSON, Collada or point-cloud code, a GeoPackage output
#: no CityGML writer). A suffix that is in neither (one a caller registered itself) is
#: looked up after importing all.
_READER_SUFFIXES, _WRITER_SUFFIXES = READER_SUFFIXES, WRITER_SUFFIXES
#: modules that complete another's registrations (the streaming classes of the GIS layers)
_WITH = {"vector": ("vector_stream",)}


@dataclass(frozen=True)
class Reader:
    format: str
    suffixes: tuple
    func: Callable
    options: tuple = ()  # the keyword options the reader takes


@dataclass(frozen=True)
class Writer:
    format: str
    suffixes: tuple
    func: Callable
    options: tuple = ()  # the keyword options the writer takes
    stream: Callable | None = None  # ``stream(path, **options)`` -> a StreamWriter, or None


class StreamWriter:
    """Protocol of an output written building by building (``open_writer``).

    ``write(items)`` takes an iterable of Segmentation / BuildingMesh and may be
    called any number of times (zero: the output is written valid and empty);
    ``close()`` finishes the file and moves it into place (atomic, as every
    writer: see ``atomic``) and returns the path; ``abort()`` removes what was
    written so far (the output path is untouched). Used as a context manager,
    an exception aborts and a normal exit closes.

    This base class is the fallback for formats without a streaming writer of
    their own: it keeps the items and calls the format's ``save`` function on
    ``close`` (memory grows with the run).
    """

    def __init__(self, path, writer: Writer | None = None, **options):
        self.path, self._writer, self._options, self._items = str(path), writer, options, []

    def write(self, items) -> None:
        self._items.extend(items if self._writer.format in POINT_FORMATS else as_models(items))

    def close(self):
        items, self._items = self._items, []
        opts = dict(self._options)
        if "to_crs" in self._writer.options and opts.get("to_crs") is None:
            from ..api import common_crs  # inputs in several CRSs: the first file's, a warning

            crs = common_crs(items)
            if crs is not None:
                opts["to_crs"] = crs
        return self._writer.func(items, self.path, **opts)

    def abort(self) -> None:
        self._items = []

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def _keyword_names(func, skip: int = 2) -> tuple:
    """The named keyword parameters of ``func`` after its first ``skip`` (``path, meta``
    of a reader, ``items, path`` of a writer); ``**kwargs`` is not an option."""
    params = list(inspect.signature(func).parameters.values())[skip:]
    return tuple(p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


def register_reader(format: str, *suffixes: str, options: tuple | None = None):
    """Decorator: register ``func(path, meta, **options)`` for these suffixes.

    ``options``: the keyword options the reader takes (default: the named keyword
    parameters of ``func``); an option no reader takes is refused by ``open_stream``.
    """

    def deco(func):
        opts = tuple(options) if options is not None else _keyword_names(func)
        r = Reader(format, tuple(s.lower() for s in suffixes), func, opts)
        for s in r.suffixes:
            _READERS[s] = r
        return func

    return deco


def register_stream_writer(format: str, cls) -> None:
    """Give the writers registered for ``format`` a streaming class
    ``cls(path, **options)`` following the :class:`StreamWriter` protocol (its
    options are the function writer's)."""
    for suffix, w in list(_WRITERS.items()):
        if w.format == format:
            _WRITERS[suffix] = Writer(w.format, w.suffixes, w.func, w.options, cls)


def register_writer(format: str, *suffixes: str):
    """Decorator: register ``func(meshes_or_results, path, **options)`` for these suffixes.

    The writer's options are its named keyword parameters; ``save`` refuses any
    other (a typo, or an option of another format) before anything is written.
    """

    def deco(func):
        w = Writer(format, tuple(s.lower() for s in suffixes), func, _keyword_names(func))
        for s in w.suffixes:
            _WRITERS[s] = w
        return func

    return deco


def _load_modules(names: tuple = _MODULES) -> None:
    """Import the format modules ``names`` (default: all), which register their readers and writers."""
    for name in names:
        if name not in _loaded:
            importlib.import_module(f"{__name__}.{name}")
            _loaded.add(name)


def _match(path, table: dict, kind: str):
    name = os.path.basename(str(path)).lower()
    static = _READER_SUFFIXES if table is _READERS else _WRITER_SUFFIXES
    found = max(((s, m) for m, ss in static.items() for s in ss if name.endswith(s)), key=_suffix_len, default=None)
    if found is not None:  # the format's modules alone
        _load_modules((found[1], *_WITH.get(found[1], ())))
    if found is None or found[0] not in table:
        _load_modules(_READER_MODULES if table is _READERS else _MODULES)
    best = max((s for s in table if name.endswith(s)), key=len, default=None)
    if best is None:
        known = ", ".join(sorted({s for s in table}))
        raise UnknownFormatError(path, f"no {kind} for this file type", fix=f"known suffixes: {known}")
    return table[best]


def _suffix_len(item) -> int:
    return len(item[0])


def reader_for(path) -> Reader:
    return _match(path, _READERS, "reader")


def writer_for(path) -> Writer:
    return _match(path, _WRITERS, "writer")


def reader_options() -> frozenset:
    """Every keyword option some reader takes. One run passes the same options to files
    of every format (``lod`` means nothing to an OBJ file), so an option is accepted
    when any reader knows it, and refused when none does (a typo)."""
    _load_modules(_READER_MODULES)
    return frozenset(o for r in _READERS.values() for o in r.options)


#: options every stream takes whatever the format (``MeshStream``)
STREAM_OPTIONS = frozenset({"default_crs"})


def check_reader_options(options: dict, path=None, reader: Reader | None = None) -> None:
    """ValueError naming an option no reader takes, and the ones that exist. With
    ``reader`` (the file's), the options it takes are known without importing the
    other formats' modules."""
    given = set(options) - STREAM_OPTIONS - set(reader.options if reader is not None else ())
    if not given:
        return
    unknown = sorted(given - reader_options())
    if unknown:
        raise ValueError(
            f"unknown reader option{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}"
            f"{f' for {path}' if path else ''}; the readers take: {', '.join(sorted(reader_options()))}"
        )


def writers() -> tuple[Writer, ...]:
    """Every registered writer, once each."""
    _load_modules()
    return tuple({w.format: w for w in _WRITERS.values()}.values())


def readable_suffixes(in_folders: bool = False) -> tuple[str, ...]:
    """Every suffix a reader takes; ``in_folders``: those a folder's files are read by
    (without :data:`NAMED_ONLY`)."""
    known = {s for ss in _READER_SUFFIXES.values() for s in ss} | set(_READERS)  # no import
    return tuple(sorted(s for s in known if not (in_folders and s in NAMED_ONLY)))


class MeshStream:
    """Iterator over the buildings of one file; ``meta`` is filled while reading.

    meta keys: ``format``, ``version``, ``crs`` (pyproj.CRS of the file or None),
    and whatever else the reader records.

    A file whose buildings have no CRS (no ``srsName``, ``referenceSystem`` or
    geolocation) and no ``crs=`` from the caller is read with ``crs=None`` and
    one warning per file that says how to give it one.
    """

    def __init__(self, path, **options):
        self.path = str(path)
        if not os.path.isfile(self.path):
            raise InputError(self.path, "no such file" if not os.path.exists(self.path) else "not a file")
        self.reader = reader_for(self.path)
        check_reader_options(options, self.path, self.reader)
        self.meta: dict = {"format": self.reader.format, "version": None, "crs": None}
        # one run passes the same options to every file: each reader gets the ones it takes
        own = {k: v for k, v in options.items() if k in self.reader.options}
        self._it = self._checked(
            self.reader.func(self.path, self.meta, **own), options.get("crs"), options.get("default_crs")
        )

    def _checked(self, it, crs, default_crs=None):
        """The reader's meshes; ``crs=`` given to a format that has no CRS of its own
        (OBJ / PLY / a Collada model without geolocation) is applied here, and
        ``default_crs=`` to buildings that have none whatever the format (one warning
        per file: QGIS's project CRS for files without one)."""
        crs = georef.as_crs(crs, self.path)
        default = georef.as_crs(default_crs, self.path, "default_crs")
        warned = False
        for mesh in it:
            if mesh.crs is None and crs is None and default is not None:
                if georef.is_geographic(default):
                    raise CRSError(
                        self.path,
                        f"default_crs={default.name} is geographic, but the file's coordinates are not read as degrees",
                        fix="give the metric CRS the coordinates are in, e.g. EPSG:25832",
                    )
                if not warned:
                    warned = True
                    log.warning("%s: no CRS in the file: read in %s (the default CRS)", self.path, default.name)
                mesh = mesh.replace(crs=default, source_crs=default)
                self.meta["crs"] = self.meta.get("crs") or default
            elif mesh.crs is None and crs is not None:
                if georef.is_geographic(crs):
                    raise CRSError(
                        self.path,
                        f"crs={crs.name} is geographic, but the file's coordinates are not read as degrees",
                        fix="give the metric CRS the coordinates are in, e.g. EPSG:25832",
                    )
                mesh = mesh.replace(crs=crs, source_crs=crs)
                if self.meta.get("crs") is None:
                    self.meta["crs"] = crs
            elif mesh.crs is None and not warned:
                warned = True
                log.warning(
                    "%s: no CRS in the file (%s): read with crs=None; give the CRS with --crs "
                    "EPSG:XXXX (Python: crs=, QGIS: the CRS parameter) to georeference the output",
                    self.path,
                    _NO_CRS_BECAUSE.get(self.reader.format, "no srsName, referenceSystem or geolocation"),
                )
            yield mesh

    def __iter__(self) -> Iterator:
        return self._it

    def __next__(self):
        return next(self._it)


def open_stream(path, **options) -> MeshStream:
    """The buildings of ``path`` as a ``MeshStream`` (iterator + ``meta``)."""
    return MeshStream(path, **options)


def read(path, **options) -> Iterator:
    """Yield the ``BuildingMesh`` objects of a file, one building at a time."""
    yield from open_stream(path, **options)


def check_writer_options(path, options) -> Writer:
    """The writer for ``path``; ValueError naming each option it does not take (a
    typo, or another format's option such as ``level`` for CityGML) and the ones it
    does. Options whose value is None are "not given" and always pass."""
    writer = writer_for(path)
    unknown = sorted(k for k, v in dict(options).items() if v is not None and k not in writer.options)
    if unknown:
        raise ValueError(
            f"the {writer.format} writer ({path}) takes no option "
            f"{', '.join(unknown)}; its options: {', '.join(writer.options) or 'none'}"
        )
    return writer


#: what a file without CRS lacks, by format (the no-CRS warning)
_NO_CRS_BECAUSE = {
    "LAS": "no WKT or GeoTIFF CRS record in the LAS header",
    "PCD": "PCD files carry none",
    "XYZ": "XYZ files carry none",
    "Mesh": "OBJ, PLY, OFF and STL files carry none",
}

#: formats whose writers take a point cloud's result (PointSegmentation) as it is; the
#: others (CityGML, CityJSON, .seg) take its facets, a Segmentation of polygons
#: (``as_models``: ``save``, the buffering StreamWriter and the model streams call it)
POINT_FORMATS = ("LAS", "GeoPackage", "GeoJSON", "FlatGeobuf")


#: a point cloud's building without a plane of enough points: segmented, no polygon to write
NO_FACET = "building %s: no planar facet in its %d points (too few, or on a line); it has no polygon in the output"


def as_models(items) -> list:
    """``items`` (one item or an iterable) with each PointSegmentation replaced by its
    facets (a Segmentation), left out where its points gave none; others as they are."""
    from ..cloud.result import PointSegmentation
    from ..mesh import BuildingMesh
    from ..result import Segmentation

    if isinstance(items, (BuildingMesh, Segmentation, PointSegmentation)):
        items = [items]
    out = []
    for it in items:
        if isinstance(it, PointSegmentation):
            if it.facets is None:
                log.warning(NO_FACET, it.id, it.points.n_points)
                continue
            it = it.facets
        out.append(it)
    return out


def open_writer(path, **options) -> StreamWriter:
    """A :class:`StreamWriter` for ``path`` (its format's streaming writer, else one
    that buffers and calls the format's writer on close); options checked first."""
    writer = check_writer_options(path, options)
    options = {k: v for k, v in options.items() if v is not None or k in writer.options}
    if writer.stream is not None:
        return writer.stream(path, **options)
    return StreamWriter(path, writer, **options)


def save(obj, path, **options):
    """Write with the writer registered for the suffix of ``path`` (its options
    checked first: see :func:`check_writer_options`)."""
    writer = check_writer_options(path, options)
    if writer.format not in POINT_FORMATS:
        obj = as_models(obj)
    return writer.func(obj, path, **{k: v for k, v in options.items() if v is not None or k in writer.options})
