"""A COLLADA document read into model-frame polygons (``load_model``), for the Collada and KML readers.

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

COLLADA 1.5: pycollada knows the 1.4.1 schema only. A 1.5 document is read with
its namespace URI replaced by the 1.4.1 one and the libraries this reader does
not use (images, effects, materials, ...) left out; geometry and scene elements
have the same structure in both versions.
"""

from __future__ import annotations

import copy
import io
import logging
import os
import warnings
from dataclasses import dataclass, field

import numpy as np
from lxml import etree

from ...errors import InputError
from ..xmlsafe import _ns
from .document import NS_141, UP_AXIS_ROTATION, GeoLocation, _asset_info, _Doc, _floats, _local, parse_xml

#: one logger for the format (reader and writer), named as before the split
log = logging.getLogger("citymesh_seg.io.collada")

#: libraries pycollada is given (the scene graph is walked here)
_KEEP_FOR_PYCOLLADA = ("asset", "library_geometries")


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
    return ModelPart(
        id,
        np.concatenate([p.points for p in parts]),
        np.concatenate([p.sizes for p in parts]),
        np.concatenate([p.materials for p in parts]),
    )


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
                raise InputError(
                    doc.label,
                    f"geometry '{g.get('id')}' cannot be read: <input semantic="
                    f'"{inp.get("semantic")}"> refers to {src!r}, which is not a <source> or '
                    "<vertices> of its mesh",
                    where=f"line {inp.sourceline}",
                    fix="the file is incomplete or was edited by hand",
                )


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
    ns = _ns(src.xmlnode)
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
        v = data[offset : offset + count * stride].reshape(count, stride)[:, :3]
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
                raise InputError(label, f"vcount sums to {sizes.sum()} but <p> has {len(idx)} vertices", where=where)
        if len(idx) and (idx.min() < 0 or idx.max() >= len(v)):
            raise InputError(
                label,
                f"vertex index {int(idx.max()) if idx.max() >= len(v) else int(idx.min())} "
                f"outside the {len(v)} positions of its source",
                where=where,
            )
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
    m[:3, :3] = [
        [x * x * C + c, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, y * y * C + c, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, z * z * C + c],
    ]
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
            log.warning("%s: no visual scene; every geometry of the library is read once, untransformed", doc.label)
        return [(g.get("name") or g.get("id"), g, None) for g in geoms]
    return [(n.get("name") or n.get("id"), n, _node_matrix(doc, n)) for n in doc.findall(scene, "node")]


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
                raise InputError(
                    label,
                    f"geometry '{gid}' cannot be read ({reasons})",
                    where=where,
                    fix="check that every <input> of the mesh refers to a <source> or <vertices> that exists",
                )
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
            parts.append(
                ModelPart(
                    name or f"{_stem(label)}/{i}",
                    np.concatenate(chunks_p),
                    np.concatenate(chunks_s),
                    np.concatenate(chunks_m),
                    node=name,
                )
            )
    return ColladaModel(
        label=str(label),
        version=version,
        unit_meter=unit_meter,
        unit_name=unit_name,
        up_axis=up_axis,
        geographic_location=geo,
        authoring_tool=tool,
        parts=parts,
        errors=[str(e) for e in errors],
    )


def _reverse_rings(sizes: np.ndarray) -> np.ndarray:
    """(N,) permutation reversing the point order inside every ring (rings back to back)."""
    starts = np.r_[0, np.cumsum(sizes)[:-1]]
    ring = np.repeat(np.arange(len(sizes)), sizes)
    within = np.arange(int(sizes.sum())) - starts[ring]
    return starts[ring] + sizes[ring] - 1 - within


def _stem(label) -> str:
    base = os.path.basename(str(label).split("!")[-1])
    return os.path.splitext(base)[0]
