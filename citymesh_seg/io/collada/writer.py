"""COLLADA (.dae) writer.

``write_collada`` writes BuildingMesh objects (or a Segmentation's classes) as
COLLADA 1.4.1: one node with one geometry of ``<triangles>`` per mesh (one
primitive and one material per class when the mesh has classes, coloured as in
the class table ``classes.py``; ids valid and unique, ``io/xmlids.py``), with
``up_axis``, ``unit_meter`` and ``geographic_location`` options (see its
docstring). Triangles are written with the winding the mesh has.
"""

from __future__ import annotations

import os
from datetime import datetime, timezone

import numpy as np
from lxml import etree
from lxml.builder import ElementMaker

from ... import classes as surface_classes
from ... import georef
from ...mesh import BuildingMesh
from .. import register_writer
from ..atomic import atomic_output, check_output_path, input_paths
from ..xmlids import XmlIds
from .document import NS_141, UP_AXIS_ROTATION

_UNIT_NAMES = {1.0: "meter", 0.01: "centimeter", 0.001: "millimeter", 0.0254: "inch", 0.3048: "foot"}


def _fmt(a) -> str:
    return " ".join(map(repr, np.asarray(a, dtype=np.float64).ravel().tolist()))


@register_writer("Collada", ".dae")
def write_collada(
    meshes,
    path,
    *,
    up_axis: str = "Z_UP",
    unit_meter: float = 1.0,
    geographic_location="auto",
    altitude_mode: str = "absolute",
    materials: bool = True,
    created=None,
    **options,
):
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
    materials : one material per truth class (named like the class) when a mesh has truth
    created : ISO 8601 time for ``<created>``/``<modified>`` (default: now); give a
        fixed one for byte-identical, reproducible files
    options : other writers' options (``to_crs``, ``level``, ...) are ignored; the
        former ``flip_faces`` / ``random_state`` are refused: give meshes whose faces
        are wound as they should be written (``mesh.replace(faces=...)``)

    Triangles are written with each mesh's own winding. Returns the path written.
    """
    for name in ("flip_faces", "random_state"):
        if name in options:
            raise TypeError(
                f"write_collada() no longer takes {name}=: give meshes with the winding to write "
                "(mesh.replace(faces=...) with the faces to flip reversed)"
            )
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

    E = ElementMaker(namespace=NS_141, nsmap={None: NS_141})
    now = created or datetime.now(timezone.utc).replace(microsecond=0).isoformat()
    asset = E.asset(E.contributor(E.authoring_tool("citymesh_seg")))
    if geographic_location is not None:
        lon, lat, alt = (float(x) for x in geographic_location)
        asset.append(
            E.coverage(
                E.geographic_location(
                    E.longitude(repr(lon)), E.latitude(repr(lat)), E.altitude(repr(alt), mode=altitude_mode)
                )
            )
        )
    asset.extend(
        [
            E.created(now),
            E.modified(now),
            E.unit(meter=repr(float(unit_meter)), name=_UNIT_NAMES.get(float(unit_meter), "unit")),
            E.up_axis(up_axis),
        ]
    )
    lib_geom, lib_mat, lib_eff = E.library_geometries(), E.library_materials(), E.library_effects()
    scene = E.visual_scene(id="Scene", name="Scene")
    # the geometries' own ids first: a node, material or effect id taken later avoids them
    ids = XmlIds(
        ["Scene"]
        + [f"geom{i}{s}" for i in range(len(meshes)) for s in ("", "-positions", "-positions-array", "-vertices")]
    )
    classes_written: dict = {}
    for i, (mesh, fclass) in enumerate(zip(meshes, face_classes)):
        faces = mesh.faces
        if geographic_location is not None:
            if mesh.crs is None:
                raise ValueError(f"building {mesh.id} has no crs: geographic_location needs georeferenced meshes")
            verts = georef.crs_to_enu(mesh.real_vertices, mesh.crs, lon, lat, alt) @ to_file.T
            translate = None
        else:
            verts = mesh.vertices @ to_file.T
            translate = to_file @ mesh.origin
        gid = f"geom{i}"
        src = E.source(
            E.float_array(_fmt(verts), id=f"{gid}-positions-array", count=str(verts.size)),
            E.technique_common(
                E.accessor(
                    E.param(name="X", type="float"),
                    E.param(name="Y", type="float"),
                    E.param(name="Z", type="float"),
                    source=f"#{gid}-positions-array",
                    count=str(len(verts)),
                    stride="3",
                )
            ),
            id=f"{gid}-positions",
        )
        mesh_el = E.mesh(
            src, E.vertices(E.input(semantic="POSITION", source=f"#{gid}-positions"), id=f"{gid}-vertices")
        )
        binds = []
        if materials and fclass is not None:
            classes = np.where(fclass == "", "unclassified", fclass)
            groups = [(c, np.flatnonzero(classes == c)) for c in np.unique(classes)]
        else:
            groups = [(None, np.arange(len(faces)))]
        for cls, sel in groups:
            tri = E.triangles(
                E.input(semantic="VERTEX", source=f"#{gid}-vertices", offset="0"),
                E.p(" ".join(map(str, faces[sel].ravel().tolist()))),
                count=str(len(sel)),
            )
            if cls is not None:
                tri.set("material", cls)
                if cls not in classes_written:
                    mid = ids.take(f"mat-{cls}")
                    eid = ids.take(f"eff-{cls}")
                    col = " ".join(repr(round(x, 4)) for x in surface_classes.rgb(cls) + (1.0,))
                    lib_eff.append(
                        E.effect(
                            E.profile_COMMON(E.technique(E.lambert(E.diffuse(E.color(col))), sid="common")), id=eid
                        )
                    )
                    lib_mat.append(E.material(E.instance_effect(url=f"#{eid}"), id=mid, name=cls))
                    classes_written[cls] = mid
                binds.append(E.instance_material(symbol=cls, target=f"#{classes_written[cls]}"))
            mesh_el.append(tri)
        lib_geom.append(E.geometry(mesh_el, id=gid, name=str(mesh.id)))
        inst = E.instance_geometry(url=f"#{gid}")
        if binds:
            inst.append(E.bind_material(E.technique_common(*binds)))
        node = E.node(id=ids.take(mesh.id), name=str(mesh.id))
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
    src = src if len(src.axis_info) == 3 else src.to_3d()  # heights taken as ellipsoidal, as crs_to_enu does
    lon, lat, alt = georef.transform(centre, src, georef._WGS84_3D)[0]
    return float(lon), float(lat), float(alt)
