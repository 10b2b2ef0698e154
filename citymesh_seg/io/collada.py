"""COLLADA (.dae) reader and writer.

Reading
-------
The document is opened safely (``xmlsafe``: no DTD, no entities, no network) with
lxml. pycollada parses the geometry library (sources, ``<triangles>``,
``<polylist>``, ``<polygons>``); the scene graph is walked here, in float64
(pycollada keeps matrices and sources in float32, which loses centimetres at 6-7
digit coordinates): ``<node>`` transforms (``matrix``, ``translate``, ``rotate``,
``scale``, ``lookat``) are composed from the visual scene down,
``<instance_node>`` (library nodes, SketchUp components) and
``<instance_geometry>`` are followed, and source positions are re-read as
float64 from their ``<float_array>``. A node whose matrix mirrors (negative
determinant) has its polygon rings reversed so that faces keep facing outward.

Polygons: a ``<triangles>`` primitive gives one SourcePolygon per triangle; a
``<polylist>`` / ``<polygons>`` primitive one per polygon (quads stay one polygon,
triangulated by ``BuildingMesh.from_polygons``). Lines and points are left out.
Textures and images are never needed.

External references: reading a .dae opens no file but the .dae itself. Image
``<init_from>`` hrefs (textures, in ``<library_images>`` or effects) are never
followed: pycollada is given, from memory, only ``<asset>`` and the geometry
library, so it has no file to resolve them against and no image to load; the
``url`` of ``<instance_geometry>`` / ``<instance_node>`` /
``<instance_visual_scene>`` and the ``source`` of a mesh ``<input>`` must be local
``#id`` references, anything else (``other.dae#g``, ``file:///...``, ``http://...``)
is refused with InputError without being looked at.

Units and axes: coordinates are multiplied by ``<unit meter>`` and turned to Z up
with a proper rotation (right-handed, following the axis table of the COLLADA
spec: right / up / toward-the-viewer axes are (x, y, z) for Y_UP, (-y, x, z) for
X_UP, (x, z, -y) for Z_UP):

* ``Y_UP``: (x, y, z) -> (x, -z, y)   (rotation +90 deg about x)
* ``X_UP``: (x, y, z) -> (-y, -z, x)
* ``Z_UP``: unchanged

Georeference: COLLADA 1.5 ``<asset><coverage><geographic_location>``
(longitude, latitude, altitude in WGS84; pycollada does not parse it, it is read
from the XML here, in 1.4.1 documents too) places the model with a topocentric
east-north-up frame at that point (``georef.enu_to_crs``): the output is in the
local UTM zone, 3D, ellipsoidal heights; the altitude is taken as ellipsoidal
whatever its ``mode`` (recorded in ``attributes["altitude_mode"]``). Without it
the model is local: ``crs=None``, ``attributes["georef"] == "none"``.

COLLADA 1.5: pycollada knows the 1.4.1 schema only. A 1.5 document is read with
its namespace URI replaced by the 1.4.1 one and the libraries this reader does
not use (images, effects, materials, ...) left out; geometry and scene elements
have the same structure in both versions.

Splitting (``split=``): ``"node"`` (default) one building per top-level node of
the visual scene that holds geometry (id = node name or id, else
``<file stem>/<index>``); ``"scene"`` the whole scene as one building (id = file
stem); ``"component"`` one building per connected component of the scene's
polygons over shared (coincident) vertices (id = ``<file stem>/<index>``).

Material names equal to a surface class (``RoofSurface``, ``WallSurface``, ...,
as the writer here writes them) become the polygons' ``truth`` unless
``truth_from_material=False``; every polygon's ``attributes["material"]`` is the
bound material's name.

Writing
-------
``write_collada`` writes BuildingMesh objects as COLLADA 1.4.1: one node with
one geometry of ``<triangles>`` per mesh (one primitive and one material per
truth class when the mesh has truth), with ``up_axis``, ``unit_meter``,
``geographic_location`` and ``flip_faces`` options (see its docstring).
"""
from __future__ import annotations

import copy
import io
import logging
import warnings
import os
import re
from dataclasses import dataclass, field
from datetime import datetime, timezone

import numpy as np
import pyproj
from lxml import etree
from lxml.builder import ElementMaker

from .. import georef
from ..errors import InputError
from ..mesh import SURFACE_CLASSES, BuildingMesh
from ..polygons import SourcePolygon
from . import register_reader, register_writer
from .atomic import atomic_output, check_output_path, input_paths
from .xmlsafe import PARSER_OPTIONS, check_doctype, check_prolog, doctype_error, is_entity_error

log = logging.getLogger(__name__)

NS_141 = "http://www.collada.org/2005/11/COLLADASchema"
NS_150 = "http://www.collada.org/2008/03/COLLADASchema"

#: proper rotations (3, 3) taking a file's axes to Z up: new = R @ old
UP_AXIS_ROTATION = {
    "Z_UP": np.eye(3),
    "Y_UP": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "X_UP": np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]),
}

#: libraries pycollada is given (the scene graph is walked here)
_KEEP_FOR_PYCOLLADA = ("asset", "library_geometries")
_SPLITS = ("node", "scene", "component")
_WGS84_3D = pyproj.CRS.from_epsg(4979)


# ----------------------------------------------------------------- data types
@dataclass
class GeoLocation:
    """``<geographic_location>``: degrees WGS84, metres."""

    longitude: float
    latitude: float
    altitude: float
    altitude_mode: str = "relativeToGround"


@dataclass
class ModelPart:
    """Polygons of (part of) a COLLADA scene, Z up, metres, model frame.

    points : (N, 3) float64   all ring points back to back
    sizes : (P,) int64         number of points of each polygon (one ring each)
    materials : (P,) object    material name of each polygon ('' when none)
    """

    id: str
    points: np.ndarray
    sizes: np.ndarray
    materials: np.ndarray
    node: str | None = None

    @property
    def n_polygons(self) -> int:
        return len(self.sizes)


@dataclass
class ColladaModel:
    """A COLLADA document read into model-frame polygons (unit and up axis applied)."""

    label: str
    version: str | None
    unit_meter: float
    unit_name: str | None
    up_axis: str
    geographic_location: GeoLocation | None
    authoring_tool: str | None
    parts: list = field(default_factory=list)  # list[ModelPart], one per top-level node
    errors: list = field(default_factory=list)  # pycollada errors that were ignored

    def merged(self, id: str) -> ModelPart:
        """All parts as one ModelPart."""
        return _concat_parts(id, self.parts)


def _concat_parts(id, parts) -> ModelPart:
    if not parts:
        return ModelPart(id, np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, object))
    return ModelPart(id, np.concatenate([p.points for p in parts]),
                     np.concatenate([p.sizes for p in parts]),
                     np.concatenate([p.materials for p in parts]))


# ------------------------------------------------------------------ XML input
def _local(tag) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def parse_xml(data: bytes, label) -> etree._ElementTree:
    """Parse COLLADA bytes safely; InputError naming ``label`` for anything wrong.

    Refuses entity declarations (XXE), reports empty / truncated / malformed XML
    with the parser's line, and checks that the root element is ``<COLLADA>``.
    """
    if not data or data.isspace():  # (no copy of a large document)
        raise InputError(label, "the file is empty", fix="export the model again")
    check_prolog(data[: 1 << 20], label)
    parser = etree.XMLParser(**dict(PARSER_OPTIONS, huge_tree=True))
    try:
        tree = etree.parse(io.BytesIO(data), parser)
    except etree.XMLSyntaxError as exc:
        if is_entity_error(str(exc)):
            raise doctype_error(label) from None
        msg = str(exc)
        low = msg.lower()
        last_line = data.rstrip().count(b"\n") + 1
        at_end = exc.lineno is not None and exc.lineno >= last_line
        if at_end or "premature end" in low or "end of data" in low:
            what = f"the XML is truncated or not closed ({msg})"
            fix = "the file looks cut off: download or export it again"
        else:
            what = f"not well-formed XML ({msg})"
            fix = "check that this is a COLLADA .dae file"
        raise InputError(label, what, where=f"line {exc.lineno}" if exc.lineno else None, fix=fix) from None
    root = tree.getroot()
    check_doctype(root, label)
    if _local(root.tag) != "COLLADA":
        raise InputError(label, f"the root element is <{_local(root.tag)}>, not <COLLADA>",
                         where=f"line {root.sourceline}", fix="this is not a COLLADA document")
    ns = root.tag[1:].split("}")[0] if root.tag.startswith("{") else ""
    if ns not in (NS_141, NS_150, ""):
        log.warning("%s: unknown COLLADA namespace %r, read as 1.4.1", label, ns)
    if any(True for _ in root.iter(etree.Entity)):
        raise InputError(label, "the XML uses entity references, which are not resolved", fix="remove them")
    return tree


class _Doc:
    """Namespace-aware access to a parsed COLLADA tree."""

    def __init__(self, tree, label):
        self.tree = tree
        self.root = tree.getroot()
        self.label = label
        tag = self.root.tag
        self.ns = tag[1:].split("}")[0] if tag.startswith("{") else ""
        self._ids = None

    def t(self, name: str) -> str:
        return f"{{{self.ns}}}{name}" if self.ns else name

    def path(self, *names) -> str:
        return "/".join(self.t(n) for n in names)

    def find(self, el, *names):
        return el.find(self.path(*names))

    def findall(self, el, *names):
        return el.findall(self.path(*names))

    @property
    def ids(self) -> dict:
        if self._ids is None:
            self._ids = {}
            for el in self.root.xpath("//*[@id]"):
                self._ids.setdefault(el.get("id"), el)
        return self._ids

    def ref(self, url: str | None, what: str, where):
        """The element a ``#id`` url points at, or InputError."""
        if not url or not url.startswith("#"):
            raise InputError(self.label, f"{what} url {url!r} is not a local '#id' reference",
                             where=where, fix="external references are not supported")
        el = self.ids.get(url[1:])
        if el is None:
            raise InputError(self.label, f"{what} refers to {url!r}, which is not in the file", where=where)
        return el


def _text(el) -> str | None:
    return None if el is None or el.text is None else el.text.strip()


def _floats(text: str | None, label, where, n: int | None = None) -> np.ndarray:
    """(k,) float64 from whitespace-separated text; InputError on junk or a wrong count."""
    try:
        a = np.array((text or "").split(), dtype=np.float64)
    except ValueError:
        raise InputError(label, "numbers cannot be read", where=where) from None
    if n is not None and len(a) != n:
        raise InputError(label, f"expected {n} numbers, found {len(a)}", where=where)
    return a


def _asset_info(doc: _Doc):
    asset = doc.find(doc.root, "asset")
    unit_meter, unit_name, up_axis, geo, tool = 1.0, None, "Y_UP", None, None
    if asset is not None:
        unit = doc.find(asset, "unit")
        if unit is not None:
            unit_name = unit.get("name")
            try:
                unit_meter = float(unit.get("meter", "1"))
            except ValueError:
                raise InputError(doc.label, f"<unit meter={unit.get('meter')!r}> is not a number",
                                 where=f"line {unit.sourceline}") from None
            if not np.isfinite(unit_meter) or unit_meter <= 0:
                raise InputError(doc.label, f"<unit meter={unit_meter}> must be positive",
                                 where=f"line {unit.sourceline}")
        up = _text(doc.find(asset, "up_axis"))
        if up:
            up_axis = up.upper()
            if up_axis not in UP_AXIS_ROTATION:
                raise InputError(doc.label, f"<up_axis>{up}</up_axis> is not X_UP, Y_UP or Z_UP",
                                 where=f"line {doc.find(asset, 'up_axis').sourceline}")
        gl = doc.find(asset, "coverage", "geographic_location")
        if gl is not None:
            where = f"<geographic_location> (line {gl.sourceline})"
            vals = {}
            for k in ("longitude", "latitude", "altitude"):
                el = doc.find(gl, k)
                v = _floats(_text(el), doc.label, where) if el is not None else np.zeros(0)
                if k != "altitude" and len(v) != 1:
                    raise InputError(doc.label, f"<{k}> is missing or not one number", where=where)
                vals[k] = float(v[0]) if len(v) else 0.0
            alt_el = doc.find(gl, "altitude")
            mode = alt_el.get("mode", "relativeToGround") if alt_el is not None else "relativeToGround"
            if not (-180 <= vals["longitude"] <= 180 and -90 <= vals["latitude"] <= 90):
                raise InputError(doc.label, f"longitude {vals['longitude']} / latitude {vals['latitude']} "
                                 "out of range", where=where)
            geo = GeoLocation(vals["longitude"], vals["latitude"], vals["altitude"], mode)
        tool = _text(doc.find(asset, "contributor", "authoring_tool"))
    return unit_meter, unit_name, up_axis, geo, tool


# --------------------------------------------------------------- pycollada
def _check_inputs(doc: _Doc):
    """Every ``<input source>`` of a mesh names a ``<source>`` / ``<vertices>`` of that mesh."""
    for g in doc.findall(doc.root, "library_geometries", "geometry"):
        mesh = doc.find(g, "mesh")
        if mesh is None:
            continue
        local = {el.get("id") for el in mesh if _local(el.tag) in ("source", "vertices")}
        for inp in mesh.iter(doc.t("input")):
            src = inp.get("source") or ""
            if not src.startswith("#") or src[1:] not in local:
                raise InputError(doc.label, f"geometry '{g.get('id')}' cannot be read: <input semantic="
                                 f"\"{inp.get('semantic')}\"> refers to {src!r}, which is not a <source> or "
                                 "<vertices> of its mesh", where=f"line {inp.sourceline}",
                                 fix="the file is incomplete or was edited by hand")


def _pycollada_geometries(doc: _Doc):
    """Geometries parsed by pycollada from the geometry library of ``doc``.

    pycollada is given a copy of the document holding only ``<asset>`` and the
    geometry library (1.5 namespace swapped for 1.4.1); its errors become
    InputError. Returns (dict id -> collada.geometry.Geometry, ignored errors).
    """
    import collada
    from collada.common import DaeBrokenRefError, DaeError, DaeUnsupportedError

    _check_inputs(doc)
    root = etree.Element(etree.QName(NS_141, "COLLADA"), nsmap={None: NS_141}, version="1.4.1")
    for child in doc.root:
        if _local(child.tag) in _KEEP_FOR_PYCOLLADA:
            root.append(copy.deepcopy(child))
    data = etree.tostring(root)
    if doc.ns and doc.ns != NS_141:
        data = data.replace(doc.ns.encode(), NS_141.encode())
    try:
        with warnings.catch_warnings():  # pycollada still uses numpy.matrix
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            c = collada.Collada(io.BytesIO(data), ignore=[DaeUnsupportedError, DaeBrokenRefError])
    except DaeError as exc:
        raise InputError(doc.label, f"COLLADA geometry cannot be read: {exc}") from None
    except (ValueError, TypeError, IndexError, KeyError, AttributeError) as exc:
        raise InputError(doc.label, f"COLLADA geometry cannot be read ({type(exc).__name__}: {exc})") from None
    return {g.id: g for g in c.geometries}, list(c.errors)


def _positions64(src) -> np.ndarray:
    """(n, 3) float64 positions of a pycollada FloatSource, re-read from its XML."""
    ns = src.xmlnode.tag[1:].split("}")[0] if src.xmlnode.tag.startswith("{") else ""
    q = (lambda n: f"{{{ns}}}{n}") if ns else (lambda n: n)
    arr = src.xmlnode.find(q("float_array"))
    acc = src.xmlnode.find(f"{q('technique_common')}/{q('accessor')}")
    data32 = np.asarray(src.data, dtype=np.float64).reshape(len(src.data), -1)
    if arr is None or acc is None:
        return data32[:, :3]
    try:
        data = np.array((arr.text or "").split(), dtype=np.float64)
        stride = int(acc.get("stride", len(src.components)))
        count = int(acc.get("count", len(data) // max(stride, 1)))
        offset = int(acc.get("offset", 0))
        v = data[offset: offset + count * stride].reshape(count, stride)[:, :3]
    except (ValueError, TypeError):
        return data32[:, :3]
    if v.shape != data32[:, :3].shape:
        return data32[:, :3]
    return v


@dataclass
class _Prim:
    """One primitive in its geometry's frame: points (N, 3), sizes (P,), material symbol."""

    points: np.ndarray
    sizes: np.ndarray
    symbol: str | None


def _geometry_prims(geom, label) -> list:
    """Primitives of a pycollada Geometry as ring points (float64)."""
    from collada.polylist import Polylist
    from collada.triangleset import TriangleSet

    out, cache = [], {}
    for k, prim in enumerate(geom.primitives):
        where = f"geometry '{geom.id}', primitive {k} ({type(prim).__name__})"
        if not isinstance(prim, (TriangleSet, Polylist)):
            continue  # lines, points
        if prim.vertex_index is None or len(prim.vertex_index) == 0:
            continue
        src = prim.sources["VERTEX"][0][4]
        key = id(src)
        if key not in cache:
            cache[key] = _positions64(src)
        v = cache[key]
        idx = np.asarray(prim.vertex_index, dtype=np.int64)
        if isinstance(prim, TriangleSet):
            idx = idx.reshape(-1, 3)
            sizes = np.full(len(idx), 3, dtype=np.int64)
            idx = idx.ravel()
        else:
            sizes = np.asarray(prim.vcounts, dtype=np.int64).ravel()
            idx = idx.ravel()
            if sizes.sum() != len(idx):
                raise InputError(label, f"vcount sums to {sizes.sum()} but <p> has {len(idx)} vertices",
                                 where=where)
        if len(idx) and (idx.min() < 0 or idx.max() >= len(v)):
            raise InputError(label, f"vertex index {int(idx.max()) if idx.max() >= len(v) else int(idx.min())} "
                             f"outside the {len(v)} positions of its source", where=where)
        out.append(_Prim(v[idx], sizes, prim.material))
    return out


# ------------------------------------------------------------ scene graph walk
def _rotation(axis, angle_deg) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    n = np.linalg.norm(a)
    if n == 0:
        return np.eye(4)
    x, y, z = a / n
    t = np.radians(angle_deg)
    c, s, C = np.cos(t), np.sin(t), 1 - np.cos(t)
    m = np.eye(4)
    m[:3, :3] = [[x * x * C + c, x * y * C - z * s, x * z * C + y * s],
                 [y * x * C + z * s, y * y * C + c, y * z * C - x * s],
                 [z * x * C - y * s, z * y * C + x * s, z * z * C + c]]
    return m


def _node_matrix(doc: _Doc, node) -> np.ndarray:
    """(4, 4) float64 local transform of a ``<node>``: its transform children in order."""
    m = np.eye(4)
    for ch in node:
        name = _local(ch.tag)
        if name not in ("matrix", "translate", "rotate", "scale", "lookat", "skew"):
            continue
        where = f"<{name}> (line {ch.sourceline})"
        if name == "matrix":
            t = _floats(ch.text, doc.label, where, 16).reshape(4, 4)
        elif name == "translate":
            t = np.eye(4)
            t[:3, 3] = _floats(ch.text, doc.label, where, 3)
        elif name == "rotate":
            r = _floats(ch.text, doc.label, where, 4)
            t = _rotation(r[:3], r[3])
        elif name == "scale":
            t = np.diag(np.r_[_floats(ch.text, doc.label, where, 3), 1.0])
        elif name == "lookat":
            e, i, u = _floats(ch.text, doc.label, where, 9).reshape(3, 3)
            f = i - e
            f /= np.linalg.norm(f) or 1.0
            s = np.cross(f, u)
            s /= np.linalg.norm(s) or 1.0
            t = np.eye(4)
            t[:3, :3] = np.stack([s, np.cross(s, f), -f], axis=1)
            t[:3, 3] = e
        else:
            log.warning("%s: <skew> transform ignored %s", doc.label, where)
            continue
        m = m @ t
    return m


def _bindings(doc: _Doc, inst) -> dict:
    """symbol -> material name of an ``<instance_geometry>``'s ``<bind_material>``."""
    out = {}
    for im in doc.findall(inst, "bind_material", "technique_common", "instance_material"):
        target = im.get("target") or ""
        mat = doc.ids.get(target[1:]) if target.startswith("#") else None
        name = (mat.get("name") or mat.get("id")) if mat is not None else target.lstrip("#")
        out[im.get("symbol")] = name or ""
    return out


def _walk(doc: _Doc, el, m, stack, out, warned):
    """Collect (geometry id, (4, 4) world matrix, bindings) under element ``el``."""
    for ch in el:
        name = _local(ch.tag)
        if name == "node":
            _walk(doc, ch, m @ _node_matrix(doc, ch), stack, out, warned)
        elif name == "instance_geometry":
            where = f"<instance_geometry> (line {ch.sourceline})"
            g = doc.ref(ch.get("url"), "<instance_geometry>", where)
            out.append((g.get("id"), m, _bindings(doc, ch), where))
        elif name == "instance_node":
            where = f"<instance_node> (line {ch.sourceline})"
            url = ch.get("url")
            target = doc.ref(url, "<instance_node>", where)
            if url in stack:
                raise InputError(doc.label, f"<instance_node url={url!r}> instantiates itself", where=where)
            _walk(doc, target, m @ _node_matrix(doc, target), stack + (url,), out, warned)
        elif name == "instance_controller" and "controller" not in warned:
            warned.add("controller")
            log.warning("%s: <instance_controller> (skinned / morphed geometry) is not read", doc.label)


def _top_level_items(doc: _Doc):
    """[(name, element, matrix)] of the top-level nodes of the default visual scene.

    Without a scene: every geometry of the library, each as its own item.
    """
    scene = None
    ivs = doc.find(doc.root, "scene", "instance_visual_scene")
    if ivs is not None:
        scene = doc.ref(ivs.get("url"), "<instance_visual_scene>", f"line {ivs.sourceline}")
    else:
        scenes = doc.findall(doc.root, "library_visual_scenes", "visual_scene")
        scene = scenes[0] if scenes else None
    if scene is None:
        geoms = doc.findall(doc.root, "library_geometries", "geometry")
        if geoms:
            log.warning("%s: no visual scene; every geometry of the library is read once, untransformed",
                        doc.label)
        return [(g.get("name") or g.get("id"), g, None) for g in geoms]
    return [(n.get("name") or n.get("id"), n, _node_matrix(doc, n))
            for n in doc.findall(scene, "node")]


def load_model(data: bytes, label, *, apply_units: bool = True) -> ColladaModel:
    """Read COLLADA bytes into model-frame polygons.

    Parameters
    ----------
    data : bytes of a .dae document
    label : str, the file (or ``archive.kmz!inner.dae``) named in errors
    apply_units : multiply by ``<unit meter>`` and turn to Z up (default)

    Returns
    -------
    ColladaModel whose parts (one per top-level scene node with geometry) hold
    ring points in metres, Z up, in the model's own frame (no georeference).
    """
    doc = _Doc(parse_xml(data, label), label)
    version = doc.root.get("version")
    unit_meter, unit_name, up_axis, geo, tool = _asset_info(doc)
    geometries, errors = _pycollada_geometries(doc)
    for e in errors:
        log.warning("%s: ignored: %s", label, e)
    lib = {g.get("id"): g for g in doc.findall(doc.root, "library_geometries", "geometry")}
    has_mesh = any(doc.find(g, "mesh") is not None for g in lib.values())
    if not has_mesh:
        raise InputError(label, "the file has no <geometry> with a <mesh>", fix="export the model with its geometry")
    prim_cache: dict = {}

    def prims_of(gid, where):
        if gid not in prim_cache:
            g = geometries.get(gid)
            if g is None:
                gel = lib.get(gid)
                if gel is not None and doc.find(gel, "mesh") is None:
                    prim_cache[gid] = []  # spline / convex_mesh / brep: not a mesh
                    return prim_cache[gid]
                reasons = "; ".join(str(e) for e in errors) or "pycollada could not load it"
                raise InputError(label, f"geometry '{gid}' cannot be read ({reasons})", where=where,
                                 fix="check that every <input> of the mesh refers to a <source> or <vertices> "
                                     "that exists")
            prim_cache[gid] = _geometry_prims(g, label)
        return prim_cache[gid]

    # model frame: metres, Z up
    R = UP_AXIS_ROTATION[up_axis] * unit_meter if apply_units else np.eye(3)
    if any(True for _ in doc.root.iter(doc.t("ph"))):
        log.warning("%s: <polygons> with holes (<ph>) are not read (pycollada does not parse them)", label)
    parts = []
    for i, (name, el, m) in enumerate(_top_level_items(doc)):
        insts, warned = [], set()
        if m is None:  # a bare geometry (no scene)
            insts.append((el.get("id"), np.eye(4), {}, f"geometry '{el.get('id')}'"))
        else:
            _walk(doc, el, m, (), insts, warned)
        chunks_p, chunks_s, chunks_m = [], [], []
        for gid, world, binds, where in insts:
            A = R @ world[:3, :3]
            t = R @ world[:3, 3]
            flip = np.linalg.det(A) < 0
            for p in prims_of(gid, where):
                pts = p.points @ A.T + t
                if flip:
                    pts = pts[_reverse_rings(p.sizes)]
                chunks_p.append(pts)
                chunks_s.append(p.sizes)
                chunks_m.append(np.full(len(p.sizes), binds.get(p.symbol, p.symbol or "") or "", dtype=object))
        if chunks_s and sum(len(s) for s in chunks_s):
            parts.append(ModelPart(name or f"{_stem(label)}/{i}", np.concatenate(chunks_p),
                                   np.concatenate(chunks_s), np.concatenate(chunks_m), node=name))
    return ColladaModel(label=str(label), version=version, unit_meter=unit_meter, unit_name=unit_name,
                        up_axis=up_axis, geographic_location=geo, authoring_tool=tool, parts=parts,
                        errors=[str(e) for e in errors])


def _reverse_rings(sizes: np.ndarray) -> np.ndarray:
    """(N,) permutation reversing the point order inside every ring (rings back to back)."""
    starts = np.r_[0, np.cumsum(sizes)[:-1]]
    ring = np.repeat(np.arange(len(sizes)), sizes)
    within = np.arange(int(sizes.sum())) - starts[ring]
    return starts[ring] + sizes[ring] - 1 - within


def _stem(label) -> str:
    base = os.path.basename(str(label).split("!")[-1])
    return os.path.splitext(base)[0]


# --------------------------------------------------------- building assembly
def components(points: np.ndarray, sizes: np.ndarray, tol: float | None = None) -> np.ndarray:
    """(P,) int64 connected-component label of each polygon over shared vertices.

    Points closer than about ``tol`` (default 1e-9 of the extent, at least 1e-9,
    as ``BuildingMesh.from_polygons`` merges them) count as one vertex. Labels are
    numbered in order of first appearance.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    P = len(sizes)
    if P == 0:
        return np.zeros(0, np.int64)
    lo = points.min(axis=0)
    extent = float(np.ptp(points, axis=0).max())
    tol = max(extent * 1e-9, 1e-9) if tol is None else tol
    q = np.round((points - lo) / tol).astype(np.int64)
    _, vid = np.unique(q, axis=0, return_inverse=True)
    vid = vid.ravel()
    poly = np.repeat(np.arange(P), sizes)
    nv = int(vid.max()) + 1
    g = coo_matrix((np.ones(len(vid)), (poly, P + vid)), shape=(P + nv, P + nv))
    _, lab = connected_components(g, directed=False)
    lab = lab[:P]
    _, first = np.unique(lab, return_index=True)
    order = np.argsort(np.argsort(first))  # component -> rank of its first polygon
    uniq = np.unique(lab)
    return order[np.searchsorted(uniq, lab)].astype(np.int64)


def select(part: ModelPart, mask: np.ndarray, id: str) -> ModelPart:
    """The polygons of ``part`` where ``mask`` (P,) is true."""
    pt_mask = np.repeat(mask, part.sizes)
    return ModelPart(id, part.points[pt_mask], part.sizes[mask], part.materials[mask], part.node)


def build_mesh(part: ModelPart, points: np.ndarray, *, crs=None, attributes=None,
               truth_from_material: bool = True) -> BuildingMesh:
    """A BuildingMesh from a part's polygons with ``points`` (N, 3) as real coordinates.

    Polygons with non-finite coordinates are left out and listed in ``skipped``.
    """
    sizes = part.sizes
    starts = np.r_[0, np.cumsum(sizes)[:-1]]
    finite = np.isfinite(points).all(axis=1)
    ok = np.logical_and.reduceat(finite, starts) if len(sizes) else np.zeros(0, bool)
    ok &= sizes > 0
    skipped = tuple((f"{part.id}/polygon{i}", "non-finite coordinates")
                    for i in np.flatnonzero(~ok & (sizes > 0)))
    rings = np.split(points, np.cumsum(sizes)[:-1]) if len(sizes) else []
    mats = part.materials
    attr_of = {m: {"material": m} for m in set(mats.tolist())}
    truth_of = {m: (m if truth_from_material and m in SURFACE_CLASSES else None) for m in attr_of}
    polys = [SourcePolygon(None, (rings[i],), truth=truth_of[mats[i]], attributes=attr_of[mats[i]])
             for i in np.flatnonzero(ok)]
    return BuildingMesh.from_polygons(part.id, polys, crs=crs, attributes=attributes or {}, skipped=skipped)


def _unique_ids(ids):
    seen: dict = {}
    out = []
    for i in ids:
        if i in seen:
            seen[i] += 1
            out.append(f"{i}/{seen[i]}")
        else:
            seen[i] = 0
            out.append(i)
    return out


def split_parts(model: ColladaModel, split: str, stem: str) -> list:
    """ModelParts for one split mode (``node``, ``scene`` or ``component``)."""
    if split not in _SPLITS:
        raise ValueError(f"split={split!r}: choose one of {', '.join(_SPLITS)}")
    if split == "node":
        parts = list(model.parts)
        for p, new in zip(parts, _unique_ids([p.id for p in parts])):
            p.id = new
        return parts
    whole = model.merged(stem)
    if split == "scene":
        return [whole] if whole.n_polygons else []
    lab = components(whole.points, whole.sizes)
    return [select(whole, lab == k, f"{stem}/{k}") for k in range(int(lab.max()) + 1 if len(lab) else 0)]


@register_reader("Collada", ".dae")
def read_collada(path, meta: dict, *, split: str = "node", truth_from_material: bool = True,
                 georeference: bool = True, **options):
    """Yield the buildings of a COLLADA file (see the module docstring).

    Parameters
    ----------
    path : str | PathLike
    meta : dict filled with ``format``, ``version``, ``crs``, ``unit_meter``, ``up_axis``, ``georef``
    split : "node" | "scene" | "component"
    truth_from_material : material names equal to a surface class become ``truth``
    georeference : place the model at its ``<geographic_location>`` when it has one

    Yields
    ------
    BuildingMesh, real coordinates in metres: local model frame (crs None) or the
    local UTM zone (3D) when georeferenced.
    """
    if options:
        log.debug("read_collada: options %s not used", sorted(options))
    if split not in _SPLITS:
        raise ValueError(f"split={split!r}: choose one of {', '.join(_SPLITS)}")
    path = str(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise InputError(path, f"cannot be opened ({exc.strerror})") from None
    model = load_model(data, path)
    stem = _stem(path)
    geo = model.geographic_location if georeference else None
    crs = None
    if geo is not None:
        crs = georef.metric_crs_for(_WGS84_3D, geo.longitude, geo.latitude)
        kind = "collada_geographic_location"
    else:
        kind = "none"
        # the registry warns once per file that has no CRS (and says how to give one)
        log.info("%s: the model is not georeferenced (no <geographic_location>); "
                 "coordinates are local metres", path)
    meta.update(version=model.version, crs=crs, unit_meter=model.unit_meter, up_axis=model.up_axis,
                georef=kind)
    base = {"format": "Collada", "version": model.version, "unit_meter": model.unit_meter,
            "unit_name": model.unit_name, "up_axis": model.up_axis, "georef": kind,
            "source_file": path, "authoring_tool": model.authoring_tool}
    if geo is not None:
        base.update(geographic_location=(geo.longitude, geo.latitude, geo.altitude),
                    altitude_mode=geo.altitude_mode)
    parts = split_parts(model, split, stem)
    if not parts:
        raise InputError(path, "the scene has no polygons (only lines, points or empty geometry)")
    for part in parts:
        pts = part.points
        if geo is not None:
            pts, _ = georef.enu_to_crs(pts, geo.longitude, geo.latitude, geo.altitude, dst=crs)
        attrs = dict(base, node=part.node, split=split)
        yield build_mesh(part, pts, crs=crs, attributes=attrs, truth_from_material=truth_from_material)


# ------------------------------------------------------------------- writing
_PALETTE = {
    "RoofSurface": (0.8, 0.2, 0.15), "WallSurface": (0.85, 0.85, 0.8), "GroundSurface": (0.4, 0.35, 0.3),
    "ClosureSurface": (0.6, 0.6, 0.9), "OuterCeilingSurface": (0.9, 0.7, 0.3),
    "OuterFloorSurface": (0.5, 0.7, 0.4), "Window": (0.5, 0.7, 0.95), "Door": (0.55, 0.35, 0.2),
}
_UNIT_NAMES = {1.0: "meter", 0.01: "centimeter", 0.001: "millimeter", 0.0254: "inch", 0.3048: "foot"}


def _ncname(s: str, used: set) -> str:
    base = re.sub(r"[^A-Za-z0-9_.-]", "_", str(s)) or "node"
    if not re.match(r"[A-Za-z_]", base):
        base = "_" + base
    name, k = base, 1
    while name in used:
        k += 1
        name = f"{base}_{k}"
    used.add(name)
    return name


def _fmt(a) -> str:
    return " ".join(map(repr, np.asarray(a, dtype=np.float64).ravel().tolist()))


def _flip_masks(meshes, flip_faces, random_state):
    total = sum(m.n_faces for m in meshes)
    if flip_faces is None or flip_faces is False:
        return [np.zeros(m.n_faces, bool) for m in meshes]
    if isinstance(flip_faces, (float, int)) and not isinstance(flip_faces, bool):
        frac = float(flip_faces)
        if not 0 <= frac <= 1:
            raise ValueError(f"flip_faces={frac} must be a fraction in [0, 1]")
        rng = np.random.default_rng(random_state)
        out = []
        for m in meshes:
            mask = np.zeros(m.n_faces, bool)
            mask[rng.choice(m.n_faces, int(round(frac * m.n_faces)), replace=False)] = True
            out.append(mask)
        return out
    if isinstance(flip_faces, (list, tuple)) and len(flip_faces) == len(meshes) and all(
            np.ndim(f) == 1 and len(f) == m.n_faces for f, m in zip(flip_faces, meshes)):
        return [np.asarray(f, dtype=bool) for f in flip_faces]  # one mask per mesh
    mask = np.asarray(flip_faces, dtype=bool).ravel()
    if len(mask) != total:
        raise ValueError(f"flip_faces has {len(mask)} entries for the {total} faces of the meshes")
    return np.split(mask, np.cumsum([m.n_faces for m in meshes])[:-1])


@register_writer("Collada", ".dae")
def write_collada(meshes, path, *, up_axis: str = "Z_UP", unit_meter: float = 1.0,
                  geographic_location="auto", altitude_mode: str = "absolute", flip_faces=None,
                  materials: bool = True, random_state=None, created=None, **options):
    """Write BuildingMesh objects as a COLLADA 1.4.1 document.

    Parameters
    ----------
    meshes : BuildingMesh, Segmentation, or an iterable of them. A Segmentation's
        faces get the classes found (one material per class), a mesh's its ``truth``
    path : output .dae; written to a temporary name and moved into place, refused
        if it is one of the inputs
    up_axis : "Z_UP" | "Y_UP" | "X_UP", the axis convention of the written coordinates
    unit_meter : metres per file unit (0.01: centimetres; coordinates are divided by it)
    geographic_location : ``"auto"`` (default), (lon, lat, alt) degrees WGS84 / metres,
        or None. When given it is written to ``<asset><coverage><geographic_location>``
        (a 1.5 element, written in this 1.4.1 file as SketchUp-era tools do) and
        vertices are written in east-north-up metres about that point
        (``crs_to_enu``); every mesh needs a ``crs`` then. ``"auto"``: when every
        mesh has a ``crs``, the WGS84 position of the centre of their bounding box
        at its lowest height (so the file stays georeferenced), else None. None:
        real coordinates are written: each mesh's node carries its ``origin`` as
        ``<translate>`` and the vertices relative to it.
    altitude_mode : ``mode`` attribute of ``<altitude>``
    flip_faces : None, a fraction in [0, 1] of each mesh's faces picked at random
        (``random_state``), or a boolean mask over all faces of all meshes in order;
        those triangles are written with reversed winding (as SketchUp exports do)
    materials : one material per truth class (named like the class) when a mesh has truth
    created : ISO 8601 time for ``<created>``/``<modified>`` (default: now); give a
        fixed one for byte-identical, reproducible files

    Returns the path written.
    """
    if isinstance(meshes, BuildingMesh) or hasattr(meshes, "mesh"):
        meshes = [meshes]
    items = list(meshes)
    meshes = [getattr(m, "mesh", m) for m in items]
    # per face: the classes found (Segmentation) or the file's (BuildingMesh)
    face_classes = [np.asarray(it.classes) if hasattr(it, "classes") else it.truth for it in items]
    check_output_path(path, input_paths(meshes))
    if isinstance(geographic_location, str):
        if geographic_location != "auto":
            raise ValueError(f"geographic_location={geographic_location!r}: 'auto', (lon, lat, alt) or None")
        geographic_location = _auto_location(meshes)
    up_axis = up_axis.upper()
    if up_axis not in UP_AXIS_ROTATION:
        raise ValueError(f"up_axis={up_axis!r}: choose Z_UP, Y_UP or X_UP")
    if not unit_meter > 0:
        raise ValueError(f"unit_meter={unit_meter} must be positive")
    # file coordinates = Rinv @ metres / unit
    to_file = UP_AXIS_ROTATION[up_axis].T / unit_meter
    masks = _flip_masks(meshes, flip_faces, random_state)

    E = ElementMaker(namespace=NS_141, nsmap={None: NS_141})
    now = created or datetime.now(timezone.utc).replace(microsecond=0).isoformat()
    asset = E.asset(E.contributor(E.authoring_tool("citymesh_seg")))
    if geographic_location is not None:
        lon, lat, alt = (float(x) for x in geographic_location)
        asset.append(E.coverage(E.geographic_location(
            E.longitude(repr(lon)), E.latitude(repr(lat)), E.altitude(repr(alt), mode=altitude_mode))))
    asset.extend([E.created(now), E.modified(now),
                  E.unit(meter=repr(float(unit_meter)), name=_UNIT_NAMES.get(float(unit_meter), "unit")),
                  E.up_axis(up_axis)])
    lib_geom, lib_mat, lib_eff = E.library_geometries(), E.library_materials(), E.library_effects()
    scene = E.visual_scene(id="Scene", name="Scene")
    used_ids: set = {"Scene"}
    classes_written: dict = {}
    for i, (mesh, flip, fclass) in enumerate(zip(meshes, masks, face_classes)):
        faces = np.array(mesh.faces)
        faces[flip] = faces[flip][:, ::-1]
        if geographic_location is not None:
            if mesh.crs is None:
                raise ValueError(f"building {mesh.id} has no crs: geographic_location needs georeferenced meshes")
            verts = georef.crs_to_enu(mesh.real_vertices, mesh.crs, lon, lat, alt) @ to_file.T
            translate = None
        else:
            verts = mesh.vertices @ to_file.T
            translate = to_file @ mesh.origin
        gid = f"geom{i}"
        used_ids.add(gid)
        src = E.source(
            E.float_array(_fmt(verts), id=f"{gid}-positions-array", count=str(verts.size)),
            E.technique_common(E.accessor(E.param(name="X", type="float"), E.param(name="Y", type="float"),
                                          E.param(name="Z", type="float"),
                                          source=f"#{gid}-positions-array", count=str(len(verts)), stride="3")),
            id=f"{gid}-positions")
        mesh_el = E.mesh(src, E.vertices(E.input(semantic="POSITION", source=f"#{gid}-positions"),
                                         id=f"{gid}-vertices"))
        binds = []
        if materials and fclass is not None:
            classes = np.where(fclass == "", "unclassified", fclass)
            groups = [(c, np.flatnonzero(classes == c)) for c in np.unique(classes)]
        else:
            groups = [(None, np.arange(len(faces)))]
        for cls, sel in groups:
            tri = E.triangles(E.input(semantic="VERTEX", source=f"#{gid}-vertices", offset="0"),
                              E.p(" ".join(map(str, faces[sel].ravel().tolist()))), count=str(len(sel)))
            if cls is not None:
                tri.set("material", cls)
                if cls not in classes_written:
                    mid = _ncname(f"mat-{cls}", used_ids)
                    eid = _ncname(f"eff-{cls}", used_ids)
                    col = " ".join(map(str, _PALETTE.get(cls, (0.7, 0.7, 0.7)) + (1.0,)))
                    lib_eff.append(E.effect(E.profile_COMMON(E.technique(
                        E.lambert(E.diffuse(E.color(col))), sid="common")), id=eid))
                    lib_mat.append(E.material(E.instance_effect(url=f"#{eid}"), id=mid, name=cls))
                    classes_written[cls] = mid
                binds.append(E.instance_material(symbol=cls, target=f"#{classes_written[cls]}"))
            mesh_el.append(tri)
        lib_geom.append(E.geometry(mesh_el, id=gid, name=str(mesh.id)))
        inst = E.instance_geometry(url=f"#{gid}")
        if binds:
            inst.append(E.bind_material(E.technique_common(*binds)))
        node = E.node(id=_ncname(mesh.id, used_ids), name=str(mesh.id))
        if translate is not None and np.any(translate):
            node.append(E.translate(_fmt(translate)))
        node.append(inst)
        scene.append(node)
    root = E.COLLADA(asset, version="1.4.1")
    if len(lib_eff):
        root.append(lib_eff)
    if len(lib_mat):
        root.append(lib_mat)
    root.extend([lib_geom, E.library_visual_scenes(scene), E.scene(E.instance_visual_scene(url="#Scene"))])
    path = os.fspath(path)
    with atomic_output(path, input_paths(meshes)) as tmp:
        etree.ElementTree(root).write(tmp, xml_declaration=True, encoding="utf-8", pretty_print=True)
    return str(path)


def _auto_location(meshes):
    """(lon, lat, alt) WGS84 of the centre of the meshes' bounding box at its lowest
    height, or None when a mesh has no CRS (then real coordinates are written)."""
    if not meshes or any(m.crs is None for m in meshes) or not any(m.n_vertices for m in meshes):
        return None
    lo = np.min([m.bounds[0] for m in meshes if m.n_vertices], axis=0)
    hi = np.max([m.bounds[1] for m in meshes if m.n_vertices], axis=0)
    centre = np.array([[(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]])
    src = georef.horizontal(meshes[0].crs)
    src = src if len(src.axis_info) == 3 else src.to_3d()   # heights taken as ellipsoidal, as crs_to_enu does
    lon, lat, alt = georef.transform(centre, src, georef._WGS84_3D)[0]
    return float(lon), float(lat), float(alt)
