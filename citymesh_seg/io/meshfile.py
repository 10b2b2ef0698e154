"""Triangle mesh files: OBJ, PLY, OFF, STL (PLY, OFF, STL through Open3D).

One BuildingMesh per file: id = file stem, ``crs`` None (these formats carry no
CRS), faces in file order (the Princeton benchmark's ``.seg`` files give one
label per face in that order), every triangle its own source polygon
(``SourcePolygon(None, (triangle,))``, ``face_polygon = arange(m)``). Degenerate
triangles are kept (dropping them would break the face order); their normals
are zero. Polygons with more than three corners are fan-triangulated (by
Open3D for PLY / OFF, each triangle then its own polygon).
STL stores three vertices per triangle: coincident vertices are merged
(``merge_vertices``, default on for .stl) so that faces share edges.

OBJ is parsed here (numpy over regular-expression matches), not by Open3D: Open3D
0.20 reads OBJ through Assimp, which silently drops every face that is not a
triangle ("Skipping non-triangle primitive") and reorders the vertices. Each OBJ
face (``f`` line) is one source polygon, fan-triangulated in order; ``v/vt/vn``
and negative (relative) indices are understood; groups, materials, texture
coordinates and normals are ignored.

Open3D is imported inside the reader so that the package (and the QGIS plugin)
works without it. Open3D reports unreadable files with an empty mesh instead of
an error; the reader turns that, and OFF / PLY files with fewer faces than their
header announces (truncated files), into InputError.

Limits (memory follows the file's real content, not what its header claims):
Open3D reserves memory for every vertex an OFF / PLY header announces before it
reads one (a 44-byte header announcing 10^8 vertices made it allocate 2.5 GB,
2*10^9 gave ``MemoryError: std::bad_alloc``). So the header is read first
(``meshfile_header``, streamed in 64 KiB pieces) and its counts are checked against the file size;
a file too small for them is refused (InputError naming the counts, the bytes
they need and the file size) before Open3D is called. The minimum sizes are
facts of the formats, not tunable limits: ASCII OFF one line per vertex
(``OFF_MIN_VERTEX_BYTES``: 6 bytes "0 0 0\\n", NOFF 12, COFF 14, CNOFF 20) and
per face (``OFF_MIN_FACE_BYTES``: 8 bytes "3 0 1 2\\n", a face has 3 corners);
binary PLY the exact bytes of each element's scalar properties
(``PLY_TYPE_BYTES``) plus, per list, its count and, for the faces' vertex index
list, 3 indices; ASCII PLY 2 bytes per number; binary STL 84 + 50 bytes per
triangle (ASCII STL, "solid ...", has no count). OBJ has no counts: it is read
whole and parsed with numpy, memory about 8 times the file size (a 77 MB OBJ of
10^6 vertices and 2*10^6 faces: 0.62 GB for the arrays).
"""

from __future__ import annotations

import logging
import os
import re

import numpy as np

from ..errors import InputError, require
from ..mesh import BuildingMesh
from ..polygons import SourcePolygon
from . import register_reader

# the header size checks and the face checks live in their own modules; every name they
# had here stays importable from here
from .meshfile_faces import (  # noqa: F401
    _STRUCT,
    _bad_face,
    _check_faces,
    _check_index_lists,
    _data_lines,
    _text_faces,
)
from .meshfile_header import (  # noqa: F401
    _LINE_PIECE,
    _PLY_FORMATS,
    OFF_MIN_FACE_BYTES,
    OFF_MIN_VERTEX_BYTES,
    PLY_TYPE_BYTES,
    _count,
    _header_counts,
    _lines,
    _off_header,
    _ply_header,
    _stl_check,
    _too_small,
)
from .pointcloud.read import CLOUD_OPTIONS, read_ply_points

log = logging.getLogger(__name__)

_SUFFIXES = (".obj", ".ply", ".off", ".stl")


_OBJ_V = re.compile(rb"^[ \t]*v[ \t]+(\S+)[ \t]+(\S+)[ \t]+(\S+)", re.M)
_OBJ_F = re.compile(rb"^[ \t]*f[ \t]+([^\r\n#]*)", re.M)


def read_obj_arrays(path: str):
    """Parse an OBJ file.

    Returns
    -------
    vertices : (n, 3) float64
    triangles : (m, 3) int64, fan triangulation of the faces in file order
    triangle_face : (m,) int64, index of the ``f`` line each triangle comes from
    corners : (C,) int64 vertex index of every face corner, faces back to back
    counts : (F,) int64 number of corners of each face
    """
    with open(path, "rb") as f:
        data = f.read()
    try:
        v = np.array(_OBJ_V.findall(data), dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise InputError(path, "a vertex line ('v x y z') has coordinates that are not numbers") from None
    flines = _OBJ_F.findall(data)
    if not flines:
        raise InputError(path, "no faces ('f' lines)", fix="check that this is an OBJ mesh")
    tok = np.array(b" ; ".join(flines).split())
    sep = tok == b";"
    face_of = np.cumsum(sep)[~sep]
    try:
        idx = np.char.partition(tok[~sep], b"/")[:, 0].astype(np.int64)
    except ValueError:
        raise InputError(path, "a face line ('f ...') has vertex references that are not integers") from None
    counts = np.bincount(face_of, minlength=len(flines))
    if (counts < 3).any():
        k = int(np.flatnonzero(counts < 3)[0])
        raise InputError(path, f"face {k} (the {k + 1}th 'f' line) has {counts[k]} vertices; a face needs 3")
    if (idx == 0).any():
        raise InputError(path, "a face refers to vertex 0; OBJ indices start at 1")
    neg = idx < 0
    if neg.any():  # relative to the vertices defined before the face line
        vpos = np.array([m.start() for m in re.finditer(rb"^[ \t]*v[ \t]", data, re.M)], dtype=np.int64)
        fpos = np.array([m.start() for m in _OBJ_F.finditer(data)], dtype=np.int64)
        before = np.searchsorted(vpos, fpos)
        idx[neg] = before[face_of[neg]] + idx[neg]
    idx[~neg] -= 1
    if idx.min() < 0 or idx.max() >= len(v):
        raise InputError(path, f"a face refers to a vertex outside 1..{len(v)}")
    start = np.r_[0, np.cumsum(counts)[:-1]]
    ntri = counts - 2
    tri_face = np.repeat(np.arange(len(counts)), ntri)
    j = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
    s0 = start[tri_face]
    tris = np.stack([idx[s0], idx[s0 + j], idx[s0 + j + 1]], axis=1)
    return v, tris, tri_face, idx, counts


def triangle_polygons(local_vertices: np.ndarray, faces: np.ndarray) -> tuple:
    """One SourcePolygon per triangle; rings are read-only (3, 3) views, local coordinates."""
    tris = local_vertices[faces]
    tris.setflags(write=False)
    return tuple(SourcePolygon(None, (t,)) for t in tris)


@register_reader("Mesh", *_SUFFIXES, options=("merge_vertices", *CLOUD_OPTIONS))
def read_meshfile(path, meta: dict, *, merge_vertices: bool | None = None, **cloud_options):
    """Yield the one BuildingMesh of an OBJ / PLY / OFF / STL file.

    A PLY file with vertices and no faces (no face element, or 0 faces) is a point
    cloud: read by ``pointcloud.read_ply_points`` with ``cloud_options`` (``crs``,
    ``footprints``, ``split``, ``point_classes``), which yields BuildingPoints.

    Parameters
    ----------
    path : str | PathLike
    meta : filled with ``format`` ("Mesh"), ``version`` (None), ``crs`` (None), ``subformat``
    merge_vertices : merge exactly coincident vertices (default: only for .stl)
    cloud_options : the point cloud reader's options (PLY point clouds only; ignored for meshes)

    Yields
    ------
    BuildingMesh: vertices (n, 3) float64 in the file's units, faces (m, 3) in file order.
    """
    path = str(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in _SUFFIXES:
        raise InputError(path, f"suffix {suffix!r} is not one of {', '.join(_SUFFIXES)}")
    meta.update(version=None, crs=None, subformat=suffix[1:].upper())
    if suffix == ".obj":
        yield _obj_mesh(path)
        return
    o3d = require("open3d", "pointcloud", f"reading {suffix} files")
    counts = _header_counts(path, suffix)  # before Open3D reserves what the header announces
    if suffix == ".ply" and (counts is None or counts[1] == 0):  # vertices, no faces: a point cloud
        yield from read_ply_points(path, meta, **cloud_options)
        return
    _check_faces(path, suffix, counts)  # before Open3D crashes on a malformed face
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        m = o3d.io.read_triangle_mesh(path, enable_post_processing=False, print_progress=False)
    v = np.asarray(m.vertices, dtype=np.float64)
    f = np.asarray(m.triangles, dtype=np.int64)
    if len(f) == 0:
        what = "no triangles could be read"
        if len(v) and counts:
            what = f"the header announces {counts[1]} faces but none could be read (truncated file?)"
        raise InputError(path, what, fix=f"check that this is a valid {suffix[1:].upper()} mesh")
    if counts is not None:
        nv, nf = counts
        if len(v) != nv or len(f) < nf:
            raise InputError(
                path,
                f"the header announces {nv} vertices and {nf} faces, {len(v)} and {len(f)} were read",
                fix="the file is truncated or malformed",
            )
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(path, f"a face refers to vertex {int(f.max())}, the file has {len(v)} vertices")
    if not np.isfinite(v).all():
        raise InputError(path, "vertex coordinates are not finite (nan / inf)")
    if merge_vertices if merge_vertices is not None else suffix == ".stl":
        v, inv = np.unique(v, axis=0, return_inverse=True)
        f = inv.ravel()[f]
    origin = np.floor(v.min(axis=0))
    local = v - origin
    stem = os.path.splitext(os.path.basename(path))[0]
    yield BuildingMesh(
        id=stem,
        vertices=local,
        faces=f,
        origin=origin,
        crs=None,
        face_polygon=np.arange(len(f)),
        polygons=triangle_polygons(local, f),
        attributes={
            "format": "Mesh",
            "subformat": suffix[1:].upper(),
            "source_path": os.path.abspath(path),
            "georef": "none",
        },
    )


def _obj_mesh(path: str) -> BuildingMesh:
    v, f, tri_face, corners, counts = read_obj_arrays(path)
    if not np.isfinite(v).all():
        raise InputError(path, "vertex coordinates are not finite (nan / inf)")
    origin = np.floor(v.min(axis=0))
    local = v - origin
    if (counts == 3).all():
        polys = triangle_polygons(local, f)
    else:
        pts = local[corners]
        pts.setflags(write=False)
        polys = tuple(SourcePolygon(None, (r,)) for r in np.split(pts, np.cumsum(counts)[:-1]))
    stem = os.path.splitext(os.path.basename(path))[0]
    return BuildingMesh(
        id=stem,
        vertices=local,
        faces=f,
        origin=origin,
        crs=None,
        face_polygon=tri_face,
        polygons=polys,
        attributes={"format": "Mesh", "subformat": "OBJ", "source_path": os.path.abspath(path), "georef": "none"},
    )
