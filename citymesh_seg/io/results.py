"""What model writers (CityGML, CityJSON) write for a Segmentation.

Writers accept BuildingMesh objects (their ``truth`` is written) or
Segmentation results: then each source polygon gets the area-weighted majority
class of its faces, and the polygons of one segment and class form one
thematic surface with the id ``<building>_<class>_<segment>``.
"""

from __future__ import annotations

import logging

import numpy as np

from ..figures import vote
from ..mesh import BuildingMesh
from ..result import Segmentation

log = logging.getLogger(__name__)


class IdClaims:
    """The building ids taken in one output: ``claim((source, id))`` gives ``id`` itself
    when free, else ``id_2``, ``id_3``, ... (suffixes below the last one taken for
    ``id`` are all used, so they are not scanned again: linear in the copies);
    ``resolve(source, ref, k)`` the id of the k-th copy of ``ref`` (the last one
    when there are fewer, ``ref`` itself when it was never claimed)."""

    def __init__(self):
        self.used: set = set()
        self.claims: dict = {}  # (source, original id) -> [id of the 1st, 2nd, ... occurrence]
        self.last: dict = {}  # original id -> its last suffix taken

    def claim(self, key) -> str:
        k = self.last.get(key[1], 1)
        new = key[1] if k == 1 else f"{key[1]}_{k}"
        while new in self.used:
            k += 1
            new = f"{key[1]}_{k}"
        self.used.add(new)
        if k > 1:
            self.last[key[1]] = k
        self.claims.setdefault(key, []).append(new)
        return new

    def resolve(self, src, ref, k):
        lst = self.claims.get((src, str(ref)))
        return ref if lst is None else lst[min(k, len(lst) - 1)]


def with_mesh(item, mesh):
    """``item`` (BuildingMesh / Segmentation) with ``mesh`` in place of its own."""
    if isinstance(item, BuildingMesh):
        return mesh
    return Segmentation(mesh, item.labels, item.classes, item.confidence, item.normals, item.method, item.params)


def warn_renamed(logger, n: int, first) -> None:
    """The one warning per output when ``n`` building ids were renamed (``first`` is one of them)."""
    if n:
        logger.warning(
            "%d building id(s) occur more than once (e.g. %r, from overlapping inputs): later ones "
            "are written as <id>_2, <id>_3, ... (the original in attributes['source_id'])",
            n,
            first,
        )


def unique_ids(items):
    """``items`` (BuildingMesh / Segmentation) with building ids made unique for one output.

    Two inputs can hold the same building (tiles that overlap, a file given twice):
    the first occurrence of an id keeps it, a later one becomes ``<id>_2``,
    ``<id>_3``, ...; its original id stays in ``attributes["source_id"]``. A part's
    ``parent`` and a building's ``children`` follow the copy they belong to: the
    k-th occurrence of a part in a file hangs under the k-th occurrence of its
    parent in that file (a parent that is not a mesh gets one id per copy too).
    One warning per output.
    """
    items = list(items)
    meshes = [getattr(it, "mesh", it) for it in items]
    ids = IdClaims()
    claims, claim, resolve = ids.claims, ids.claim, ids.resolve

    def source(m):
        return m.attributes.get("source_path")

    copy_no = []  # which occurrence of its (source, id) each mesh is: 0, 1, ...
    new_ids = []
    for m in meshes:
        key = (source(m), str(m.id))
        copy_no.append(len(claims.get(key, ())))
        new_ids.append(claim(key))

    # parents that are not meshes: one id per copy of their parts
    mesh_keys = {(source(m), str(m.id)) for m in meshes}
    for m, k in zip(meshes, copy_no):
        parent = m.attributes.get("parent")
        if parent is not None:
            key = (source(m), str(parent))
            while key not in mesh_keys and len(claims.get(key, ())) <= k:
                claim(key)
    if all(n == m.id for n, m in zip(new_ids, meshes)) and all(len(v) == 1 for v in claims.values()):
        return items
    out = []
    n_renamed = 0
    for it, m, new, k in zip(items, meshes, new_ids, copy_no):
        src = source(m)
        attrs = dict(m.attributes)
        changed = new != m.id
        n_renamed += changed
        if changed:
            attrs["source_id"] = m.id
        if attrs.get("parent") is not None:
            p = resolve(src, attrs["parent"], k)
            changed |= p != attrs["parent"]
            attrs["parent"] = p
        if attrs.get("children"):
            ch = [resolve(src, c, k) for c in attrs["children"]]
            changed |= ch != list(attrs["children"])
            attrs["children"] = ch
        if changed:
            it = with_mesh(it, m.replace(id=new, attributes=attrs))
        out.append(it)
    if n_renamed:
        warn_renamed(log, n_renamed, next(m.id for m, n in zip(meshes, new_ids) if n != m.id))
    return out


def is_soup(mesh) -> bool:
    from ..facets import is_soup as soup

    return soup(mesh)


def facet_mesh(seg):
    from ..facets import facet_mesh as facets

    return facets(seg)


def with_roof_type(seg, mesh=None):
    """``mesh`` (default ``seg.mesh``) with ``seg``'s derived roof type (``roof_type.roof_type``,
    the AdV code as a string) among its attributes: as ``roofType`` when the input has
    none, else (the input's own kept) as the generic attribute ``derivedRoofType``."""
    from ..roof_type import roof_type

    mesh = seg.mesh if mesh is None else mesh
    own = dict(mesh.attributes.get("attributes") or {})
    code = str(roof_type(seg).code)
    own["derivedRoofType" if own.get("roofType") not in (None, "") else "roofType"] = code
    return mesh.replace(attributes={**mesh.attributes, "attributes": own})


def as_meshes(items, classes=None, surface_ids=None, facets=True):
    """(meshes, classes, surface_ids) for a model writer.

    The Segmentation of a triangle soup (Collada, KML, OBJ / PLY / OFF / STL) gives its
    facets (``facets.facet_mesh``: a polygon per planar facet of one class, not one per
    triangle); ``facets=False`` keeps a polygon per triangle.

    ``items`` is a BuildingMesh, a Segmentation or an iterable of either. When
    Segmentations are given and the caller gave no ``classes`` / ``surface_ids``,
    these become dicts ``{mesh.id: per-polygon sequence}``.
    """
    if isinstance(items, (BuildingMesh, Segmentation)):
        items = [items]
    items = unique_ids(items)
    meshes, cls, sids = [], {}, {}
    any_seg = False
    for it in items:
        if facets and isinstance(it, Segmentation) and is_soup(it.mesh):  # a polygon per facet, not per triangle
            any_seg = True
            mesh = with_roof_type(it, facet_mesh(it))
            cls[mesh.id] = [p.truth for p in mesh.polygons]
            sids[mesh.id] = [p.truth_surface for p in mesh.polygons]
        elif isinstance(it, Segmentation):
            any_seg = True
            mesh = it.mesh
            pc, _ = it.polygon_classes()
            # majority segment of each polygon (by area)
            seg_of, _ = vote(mesh.face_polygon, it.labels.astype(str), mesh.face_areas)
            pseg = np.full(len(mesh.polygons), "", dtype=object)
            pseg[mesh.face_polygon] = seg_of
            cls[mesh.id] = list(pc)
            sids[mesh.id] = [f"{mesh.id}_{c}_{s}" for c, s in zip(pc, pseg)]
            mesh = with_roof_type(it)
        elif isinstance(it, BuildingMesh):
            mesh = it
            cls[mesh.id] = [p.truth for p in mesh.polygons]
            sids[mesh.id] = [p.truth_surface for p in mesh.polygons]
        else:
            raise TypeError(f"expected BuildingMesh or Segmentation, got {type(it).__name__}")
        meshes.append(mesh)
    if not any_seg:
        return meshes, classes, surface_ids
    return meshes, classes if classes is not None else cls, surface_ids if surface_ids is not None else sids
