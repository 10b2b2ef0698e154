"""A deterministic sample neighbourhood: LoD2 building solids with semantic surfaces.

``neighbourhood()`` builds fifteen buildings on a 4 x 4 street grid (36 m lots,
12 m streets) in EPSG:25832 near Munich: flat, gable, hip, shed, mansard and
pyramid roofs, an L-shaped cross gable, dormers, eaves and a cantilevered upper
storey (downward OuterCeilingSurface), a garage, a courtyard block (ground and
roof polygons with holes), a terrace row with stepped heights and a block with a
passage through its ground floor. The terrain rises gently, so base heights vary
between about 500 and 503 m.

Every building is a closed, watertight solid whose polygons are planar and
counter-clockwise seen from outside (holes clockwise); walls are exactly
vertical. The house builders (``sample_houses``, on the primitives of
``sample_faces``) work in local metres; this module holds the table of
buildings, rotates each about z, places it on its lot and shifts it to the real
origin. ``python -m citymesh_seg.sample_data OUTDIR`` writes the neighbourhood
as CityGML, CityJSON and Collada through ``citymesh_seg.io.save``.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pyproj

from . import io as cio
from .georef import transform
from .mesh import BuildingMesh
from .polygons import SourcePolygon, newell
from .sample_faces import CEILING, CLOSURE, DOWN, GROUND, ROOF, UP, WALL, Face, rect
from .sample_houses import (
    cantilever,
    flat,
    footprint_prism,
    gable,
    hip,
    l_gable,
    mansard,
    passage,
    pyramid,
    shed,
    terrace,
)

__all__ = [
    "ROOF",
    "WALL",
    "GROUND",
    "CEILING",
    "CLOSURE",
    "UP",
    "DOWN",
    "LOT",
    "STREET",
    "PITCH",
    "TERRAIN_SLOPE",
    "Face",
    "Building",
    "BUILDINGS",
    "flat",
    "footprint_prism",
    "gable",
    "hip",
    "pyramid",
    "shed",
    "mansard",
    "l_gable",
    "cantilever",
    "passage",
    "terrace",
    "building",
    "neighbourhood",
    "flip_masks",
    "flipped",
    "centre_wgs84",
    "write",
    "main",
]

log = logging.getLogger(__name__)

#: short name of each class in polygon ids ("bldg_03_roof_1")
_SHORT = {ROOF: "roof", WALL: "wall", GROUND: "ground", CEILING: "ceiling", CLOSURE: "closure"}

#: street grid: lot size and street width, metres
LOT, STREET = 36.0, 12.0
PITCH = LOT + STREET
#: terrain: base height above the origin's z, metres per metre east / north
TERRAIN_SLOPE = (0.010, 0.006)


# --------------------------------------------------------------- the table
@dataclass(frozen=True)
class Building:
    """One entry of the neighbourhood.

    lot : (column, row) on the street grid; offset : (dx, dy) metres from the lot
    centre to the footprint's bounding-box centre; rotation : degrees counter-
    clockwise about z.
    """

    id: str
    name: str
    roof_type: str
    builder: Callable[..., list]
    params: dict
    lot: tuple
    offset: tuple = (0.0, 0.0)
    rotation: float = 0.0


BUILDINGS = (
    Building("bldg_01", "Apartment block", "flat", flat, dict(w=24.0, d=12.0, h=12.5), (0, 0)),
    Building(
        "bldg_02", "Detached house", "gable", gable, dict(w=12.0, d=9.0, h=6.2, pitch=38.0), (1, 0), rotation=25.0
    ),
    Building("bldg_03", "Garage", "flat", flat, dict(w=3.5, d=6.5, h=2.8), (1, 0), (11.5, -11.0), 25.0),
    Building("bldg_04", "Villa", "hip", hip, dict(w=14.0, d=10.0, h=6.5, pitch=30.0), (2, 0), rotation=90.0),
    Building("bldg_05", "Studio", "shed", shed, dict(w=10.0, d=8.0, h=5.5, pitch=20.0), (3, 0)),
    Building(
        "bldg_06",
        "Town house",
        "mansard",
        mansard,
        dict(w=13.0, d=11.0, h=7.0, lower_pitch=65.0, lower_rise=2.6, upper_pitch=20.0),
        (0, 1),
    ),
    Building("bldg_07", "L-shaped farmhouse", "gable", l_gable, dict(a=16.0, b=14.0, w=8.0, h=5.8, pitch=40.0), (1, 1)),
    Building(
        "bldg_08",
        "House with dormers",
        "gable",
        gable,
        dict(w=12.0, d=10.0, h=5.5, pitch=42.0, dormers=((1.8, 4.8, 1.8, 1.5, 12.0), (7.0, 10.4, 2.2, 1.3, 12.0))),
        (2, 1),
        rotation=-15.0,
    ),
    Building(
        "bldg_09", "Office with overhang", "flat", cantilever, dict(w=16.0, d=12.0, h1=3.2, h2=10.4, c=2.0), (3, 1)
    ),
    Building(
        "bldg_10",
        "Courtyard block",
        "flat",
        footprint_prism,
        dict(footprint=rect(0, 0, 30.0, 26.0), h=10.5, holes=(rect(8.0, 7.0, 22.0, 19.0),)),
        (0, 2),
    ),
    Building("bldg_11", "Tower", "pyramid", pyramid, dict(w=7.0, h=15.0, pitch=45.0), (1, 2), rotation=15.0),
    Building(
        "bldg_12",
        "Terrace row",
        "gable",
        terrace,
        dict(widths=(6.5, 6.5, 6.5, 6.5), d=10.0, eaves=(6.0, 6.6, 6.2, 6.9), pitch=35.0),
        (2, 2),
    ),
    Building(
        "bldg_13",
        "House with eaves",
        "gable",
        gable,
        dict(w=11.0, d=9.0, h=5.6, pitch=30.0, overhang=0.8),
        (3, 2),
        rotation=90.0,
    ),
    Building(
        "bldg_14", "Block with passage", "flat", passage, dict(w=22.0, d=12.0, h=13.0, x0=9.0, x1=13.0, hp=4.2), (0, 3)
    ),
    Building(
        "bldg_15",
        "L-shaped shop",
        "flat",
        footprint_prism,
        dict(footprint=np.array([(0, 0), (20, 0), (20, 8), (9, 8), (9, 16), (0, 16)], float), h=4.5),
        (1, 3),
        rotation=-30.0,
    ),
)


# ---------------------------------------------------------------- assembly
def _oriented(face: Face) -> tuple:
    """The face's rings ordered counter-clockwise around ``face.outward`` (holes clockwise)."""
    out = np.asarray(face.outward, dtype=np.float64)
    rings = []
    for k, ring in enumerate(face.rings):
        n = newell(ring)
        dot = float(n @ out)
        if abs(dot) < 1e-6 * np.linalg.norm(n) * np.linalg.norm(out):
            raise ValueError(f"{face.truth} polygon is perpendicular to its outward hint {face.outward}")
        rings.append(ring if (dot > 0) == (k == 0) else ring[::-1].copy())
    return tuple(rings)


def _place(b: Building, faces: list[Face], origin) -> list[tuple]:
    """Rotate a building's rings about z, move it to its lot, add the origin.

    Elementwise arithmetic only (no matrix products), so a corner shared by several
    polygons gets bit-identical real coordinates in each. Returns the rings of
    every face in real coordinates; the base height follows the terrain slope at
    the lot centre (metres above ``origin[2]``, rounded to centimetres).
    """
    allpts = np.concatenate([r for f in faces for r in f.rings])
    cx0, cy0 = (allpts[:, 0].min() + allpts[:, 0].max()) / 2, (allpts[:, 1].min() + allpts[:, 1].max()) / 2
    col, row = b.lot
    tx = STREET + col * PITCH + LOT / 2 + b.offset[0]
    ty = STREET + row * PITCH + LOT / 2 + b.offset[1]
    base = round(
        TERRAIN_SLOPE[0] * (STREET + col * PITCH + LOT / 2) + TERRAIN_SLOPE[1] * (STREET + row * PITCH + LOT / 2), 2
    )
    a = math.radians(b.rotation)
    c, s = (1.0, 0.0) if b.rotation == 0 else (math.cos(a), math.sin(a))
    ox, oy, oz = (float(v) for v in origin)

    def real(r):
        x, y = r[:, 0] - cx0, r[:, 1] - cy0
        return np.column_stack([ox + (tx + (c * x - s * y)), oy + (ty + (s * x + c * y)), oz + (base + r[:, 2])])

    return [tuple(real(r) for r in _oriented(f)) for f in faces]


def building(b: Building, crs="EPSG:25832", origin=(692000.0, 5336000.0, 500.0)) -> BuildingMesh:
    """The BuildingMesh of one table entry; polygon ids ``<id>_<class>_<k>``."""
    faces = b.builder(**b.params)
    placed = _place(b, faces, origin)
    count: dict[str, int] = {}
    polys = []
    for f, rings in zip(faces, placed):
        count[f.truth] = count.get(f.truth, 0) + 1
        pid = f"{b.id}_{_SHORT[f.truth]}_{count[f.truth]}"
        polys.append(SourcePolygon(pid, rings, f.truth, f"{pid}_surface"))
    return BuildingMesh.from_polygons(
        b.id, polys, crs=pyproj.CRS(crs), attributes={"roof_type": b.roof_type, "name": b.name}
    )


def neighbourhood(crs="EPSG:25832", origin=(692000.0, 5336000.0, 500.0)) -> list[BuildingMesh]:
    """The sample neighbourhood: one watertight BuildingMesh per entry of ``BUILDINGS``.

    crs : CRS of the real coordinates (metres); origin : (3,) metres, the south-west
    corner of the street grid at the lowest terrain height. Deterministic.
    """
    meshes = [building(b, crs, origin) for b in BUILDINGS]
    for m in meshes:
        if m.skipped:
            raise RuntimeError(f"sample building {m.id} lost polygons: {m.skipped}")
    log.debug("sample neighbourhood: %d buildings, %d triangles", len(meshes), sum(m.n_faces for m in meshes))
    return meshes


# -------------------------------------------------------------------- files
def flip_masks(meshes, fraction=0.1) -> list[np.ndarray]:
    """A deterministic (m,) bool mask per mesh, about ``fraction`` of the faces True
    (seeded by the building id), for writing inconsistently oriented Collada."""
    return [np.random.default_rng(zlib.crc32(m.id.encode())).random(m.n_faces) < fraction for m in meshes]


def flipped(meshes, masks) -> list[BuildingMesh]:
    """The meshes with the triangles where ``masks`` (one (m,) bool per mesh) is True
    wound the other way, facing inward (as SketchUp exports often do)."""
    return [
        m.replace(faces=np.where(np.asarray(k, bool)[:, None], m.faces[:, ::-1], m.faces))
        for m, k in zip(meshes, masks)
    ]


def centre_wgs84(meshes, crs="EPSG:25832") -> tuple[float, float, float]:
    """(longitude, latitude, altitude) degrees / metres of the centre of the meshes' bounds."""
    lo = np.min([m.bounds[0] for m in meshes], axis=0)
    hi = np.max([m.bounds[1] for m in meshes], axis=0)
    c = np.array([[(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]])
    lon, lat, alt = transform(c, pyproj.CRS(crs), pyproj.CRS("EPSG:4326"))[0]
    return float(lon), float(lat), float(alt)


def write(meshes, outdir, crs="EPSG:25832", flip_fraction=0.1) -> list[str]:
    """Write ``neighbourhood.gml``, ``.city.json`` and ``.dae`` into ``outdir``.

    Each goes through ``citymesh_seg.io.save``; in the .dae about ``flip_fraction``
    of the triangles face inward (``flip_masks``). Returns the paths written.
    """
    os.makedirs(outdir, exist_ok=True)
    dae = dict(
        up_axis="Y_UP",
        unit_meter=0.01,
        geographic_location=centre_wgs84(meshes, crs),
        created="2026-01-01T00:00:00+00:00",
    )
    inconsistent = flipped(meshes, flip_masks(meshes, flip_fraction))
    jobs = [
        ("neighbourhood.gml", meshes, {}),
        ("neighbourhood.city.json", meshes, {}),
        ("neighbourhood.dae", inconsistent, dae),
    ]
    written = []
    for name, items, options in jobs:
        path = os.path.join(str(outdir), name)
        cio.save(items, path, **options)
        log.info("wrote %s", path)
        written.append(path)
    return written


def main(argv=None) -> int:
    """``python -m citymesh_seg.sample_data OUTDIR``: write the sample neighbourhood."""
    ap = argparse.ArgumentParser(
        prog="python -m citymesh_seg.sample_data",
        description="Write the sample neighbourhood as CityGML, CityJSON and Collada.",
    )
    ap.add_argument("outdir", help="folder for neighbourhood.gml, neighbourhood.city.json, neighbourhood.dae")
    ap.add_argument(
        "--flip-fraction", type=float, default=0.1, help="fraction of Collada faces written reversed (default 0.1)"
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    meshes = neighbourhood()
    written = write(meshes, args.outdir, flip_fraction=args.flip_fraction)
    log.info("%d buildings, %d of 3 files written to %s", len(meshes), len(written), args.outdir)
    return 0


if __name__ == "__main__":
    main()
