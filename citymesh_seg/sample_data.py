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
vertical. Each polygon corner that another polygon touches is a corner of that
polygon too (no T-junctions), so the triangle mesh shares every edge between
exactly two triangles.

Geometry is built in local metres (x east, y north, z up, base at z = 0) by small
builders that return ``Face`` lists, then rotated about z, placed on its lot and
shifted to the real origin. ``python -m citymesh_seg.sample_data OUTDIR`` writes
the neighbourhood as CityGML, CityJSON and Collada through ``citymesh_seg.io.save``.
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import zlib
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pyproj

from . import io as cio
from .georef import transform
from .mesh import BuildingMesh
from .polygons import SourcePolygon, newell

log = logging.getLogger(__name__)

ROOF, WALL, GROUND, CEILING, CLOSURE = (
    "RoofSurface", "WallSurface", "GroundSurface", "OuterCeilingSurface", "ClosureSurface")
#: short name of each class in polygon ids ("bldg_03_roof_1")
_SHORT = {ROOF: "roof", WALL: "wall", GROUND: "ground", CEILING: "ceiling", CLOSURE: "closure"}
UP, DOWN = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)

#: street grid: lot size and street width, metres
LOT, STREET = 36.0, 12.0
PITCH = LOT + STREET
#: terrain: base height above the origin's z, metres per metre east / north
TERRAIN_SLOPE = (0.010, 0.006)


@dataclass(frozen=True)
class Face:
    """One polygon of a building in local metres, before placement.

    truth : str                   semantic class (RoofSurface, WallSurface, ...)
    rings : tuple of (k, 3) float64  exterior first, then holes; open rings, metres
    outward : (3,) float          a rough outward direction; rings are oriented
                                  counter-clockwise around it (holes clockwise)
    """

    truth: str
    rings: tuple
    outward: tuple


# --------------------------------------------------------------- primitives
def _pts(*points) -> np.ndarray:
    """(k, 3) float64 array of 3D points, metres."""
    return np.array(points, dtype=np.float64).reshape(-1, 3)


def _at(ring2, z) -> np.ndarray:
    """A 2D ring (k, 2) lifted to height ``z`` (metres), (k, 3) float64."""
    r = np.asarray(ring2, dtype=np.float64)
    return np.column_stack([r, np.full(len(r), float(z))])


def _rect(x0, y0, x1, y1) -> np.ndarray:
    """Counter-clockwise (seen from above) rectangle [x0, x1] x [y0, y1], (4, 2) metres."""
    return np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], dtype=np.float64)


def _signed_area(ring2) -> float:
    """Shoelace area of a 2D ring, square metres; > 0 when counter-clockwise."""
    x, y = np.asarray(ring2, dtype=np.float64).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _ccw(ring2, ccw=True) -> np.ndarray:
    """The 2D ring in counter-clockwise (or clockwise) order seen from above."""
    r = np.asarray(ring2, dtype=np.float64)
    return r if (_signed_area(r) > 0) == ccw else r[::-1].copy()


def _horizontal(truth, ring2, z, holes=(), outward=UP) -> Face:
    """A horizontal polygon at height ``z`` metres (roof, ground or ceiling)."""
    return Face(truth, (_at(ring2, z), *(_at(h, z) for h in holes)), outward)


def _wall(p, q, top, z0=0.0) -> Face:
    """Vertical wall over the footprint edge p -> q (metres).

    The footprint runs counter-clockwise seen from above (clockwise for a hole), so
    the wall faces to the right of p -> q. ``top`` lists the wall's upper outline
    from above ``q`` back to above ``p`` as 3D points; the bottom is at ``z0``.
    """
    ring = _pts((p[0], p[1], z0), (q[0], q[1], z0), *top)
    return Face(WALL, (ring,), (q[1] - p[1], p[0] - q[0], 0.0))


def _walls(footprint, heights, extra=None) -> list[Face]:
    """Walls around a footprint ring (k, 2) metres from z = 0 up to ``heights``.

    heights : float or (k,) metres, the top of the wall at each footprint corner
    extra : {edge index: [3D points]} further top points of edge i (from above its
            end corner back to above its start corner), e.g. a gable apex
    """
    fp = np.asarray(footprint, dtype=np.float64)
    h = np.broadcast_to(np.asarray(heights, dtype=np.float64), (len(fp),))
    extra = extra or {}
    out = []
    for i in range(len(fp)):
        j = (i + 1) % len(fp)
        p, q = fp[i], fp[j]
        out.append(_wall(p, q, [(q[0], q[1], h[j]), *extra.get(i, ()), (p[0], p[1], h[i])]))
    return out


def _prism(footprint, h, holes=()) -> list[Face]:
    """Flat-roofed prism: ground, walls and roof of a footprint (k, 2) metres with
    optional holes (courtyards), eave height ``h`` metres."""
    outer = _ccw(footprint)
    inner = [_ccw(r, ccw=False) for r in holes]
    faces = [_horizontal(GROUND, outer, 0.0, inner, DOWN), _horizontal(ROOF, outer, h, inner, UP)]
    for ring in (outer, *inner):
        faces += _walls(ring, h)
    return faces


def _hip_roof(x0, y0, x1, y1, z, pitch) -> list[Face]:
    """Hip roof (pyramid when square) over [x0, x1] x [y0, y1] from height ``z``.

    Metres; ``pitch`` degrees, the same on all four sides; requires x1 - x0 >= y1 - y0
    (ridge along x at the middle of y).
    """
    w, d = x1 - x0, y1 - y0
    if w < d - 1e-9:
        raise ValueError(f"hip roof needs width {w} >= depth {d}; rotate the building instead")
    r = d / 2.0
    cy, top = y0 + r, z + r * math.tan(math.radians(pitch))
    c00, c10, c11, c01 = (x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)
    if w - d < 1e-9:  # pyramid
        apex = (x0 + r, cy, top)
        rings = [(c00, c10, apex), (c10, c11, apex), (c11, c01, apex), (c01, c00, apex)]
    else:
        a, b = (x0 + r, cy, top), (x1 - r, cy, top)
        rings = [(c00, c10, b, a), (c10, c11, b), (c11, c01, a, b), (c01, c00, a)]
    return [Face(ROOF, (_pts(*ring),), UP) for ring in rings]


# ----------------------------------------------------------------- builders
def flat(w, d, h) -> list[Face]:
    """Flat-roofed box, w x d metres, eave height h metres."""
    return _prism(_rect(0, 0, w, d), h)


def footprint_prism(footprint, h, holes=()) -> list[Face]:
    """Flat-roofed building on any footprint ((k, 2) metres, e.g. an L) with holes."""
    return _prism(footprint, h, holes)


def gable(w, d, h, pitch, overhang=0.0, dormers=()) -> list[Face]:
    """Gable roof over the rectangle [0, w] x [0, d] metres, ridge along x.

    h : metres, eave height (walls and, with ``overhang``, the horizontal soffits)
    pitch : degrees
    overhang : metres the roof reaches beyond the long walls; its underside is a
               horizontal OuterCeilingSurface at height h
    dormers : (x0, x1, y_front, front_height, pitch) per shed dormer on the south
              roof plane, metres / degrees; the roof plane gets a hole for each
    """
    t, o = math.tan(math.radians(pitch)), float(overhang)
    top = h + t * (d / 2.0 + o)
    # gable ends: apex, and with an overhang the end faces of the eaves
    east = [(w, d + o, h), (w, d / 2.0, top), (w, -o, h)] if o > 0 else [(w, d / 2.0, top)]
    west = [(0, -o, h), (0, d / 2.0, top), (0, d + o, h)] if o > 0 else [(0, d / 2.0, top)]
    faces = [_horizontal(GROUND, _rect(0, 0, w, d), 0.0, outward=DOWN)]
    faces += _walls(_rect(0, 0, w, d), h, {1: east, 3: west})
    holes, south_plane = [], (lambda y: h + t * (y + o))
    for x0, x1, yf, fh, dpitch in dormers:
        dormer_faces, hole = _shed_dormer(x0, x1, yf, fh, dpitch, south_plane, t, d / 2.0)
        faces += dormer_faces
        holes.append(hole)
    faces.append(Face(ROOF, (_pts((0, -o, h), (w, -o, h), (w, d / 2, top), (0, d / 2, top)), *holes), UP))
    faces.append(Face(ROOF, (_pts((w, d + o, h), (0, d + o, h), (0, d / 2, top), (w, d / 2, top)),), UP))
    if o > 0:
        faces.append(_horizontal(CEILING, _rect(0, -o, w, 0), h, outward=DOWN))
        faces.append(_horizontal(CEILING, _rect(0, d, w, d + o), h, outward=DOWN))
    return faces


def _shed_dormer(x0, x1, yf, front_height, pitch, plane, plane_slope, ridge_y):
    """A shed dormer on a roof plane facing -y whose height is ``plane(y)`` metres.

    Front wall at y = ``yf`` from x0 to x1, ``front_height`` metres tall; the dormer
    roof rises with ``pitch`` degrees (less than the main roof's slope
    ``plane_slope``, as a tangent) back until it meets the main roof plane.
    Returns the dormer's faces and the hole (4, 3) it cuts into the main roof.
    """
    s = math.tan(math.radians(pitch))
    zb = plane(yf)
    zt = zb + front_height
    yb = yf + front_height / (plane_slope - s)  # where the dormer roof meets the main roof
    if not yf < yb < ridge_y:
        raise ValueError(f"dormer reaches y={yb:.2f} m, beyond the ridge at {ridge_y} m; lower it")
    zbb = plane(yb)
    hole = _pts((x0, yf, zb), (x1, yf, zb), (x1, yb, zbb), (x0, yb, zbb))
    faces = [
        Face(WALL, (_pts((x0, yf, zb), (x1, yf, zb), (x1, yf, zt), (x0, yf, zt)),), (0, -1, 0)),
        Face(WALL, (_pts((x0, yf, zb), (x0, yb, zbb), (x0, yf, zt)),), (-1, 0, 0)),
        Face(WALL, (_pts((x1, yf, zb), (x1, yb, zbb), (x1, yf, zt)),), (1, 0, 0)),
        Face(ROOF, (_pts((x0, yf, zt), (x1, yf, zt), (x1, yb, zbb), (x0, yb, zbb)),), UP),
    ]
    return faces, hole


def hip(w, d, h, pitch) -> list[Face]:
    """Hip roof house, w x d metres (w >= d), eave height h metres, pitch degrees."""
    fp = _rect(0, 0, w, d)
    return [_horizontal(GROUND, fp, 0.0, outward=DOWN), *_walls(fp, h), *_hip_roof(0, 0, w, d, h, pitch)]


def pyramid(w, h, pitch) -> list[Face]:
    """Square tower, w x w metres, eave height h metres, pyramid roof of ``pitch`` degrees."""
    return hip(w, w, h, pitch)


def shed(w, d, h, pitch) -> list[Face]:
    """Mono-pitch roof rising from the front (y = 0, eave h metres) to the back."""
    hb = h + d * math.tan(math.radians(pitch))
    fp = _rect(0, 0, w, d)
    return [_horizontal(GROUND, fp, 0.0, outward=DOWN), *_walls(fp, [h, h, hb, hb]),
            Face(ROOF, (_pts((0, 0, h), (w, 0, h), (w, d, hb), (0, d, hb)),), UP)]


def mansard(w, d, h, lower_pitch, lower_rise, upper_pitch) -> list[Face]:
    """Mansard roof: steep lower slopes (``lower_pitch`` degrees, ``lower_rise``
    metres high) on all four sides, a shallow hip (``upper_pitch``) above them."""
    a = lower_rise / math.tan(math.radians(lower_pitch))
    z1 = h + lower_rise
    fp, inner = _rect(0, 0, w, d), _rect(a, a, w - a, d - a)
    faces = [_horizontal(GROUND, fp, 0.0, outward=DOWN), *_walls(fp, h)]
    for i in range(4):
        j = (i + 1) % 4
        faces.append(Face(ROOF, (np.vstack([_at(fp[[i, j]], h), _at(inner[[j, i]], z1)]),), UP))
    return faces + _hip_roof(a, a, w - a, d - a, z1, upper_pitch)


def l_gable(a, b, w, h, pitch) -> list[Face]:
    """L-shaped cross gable: a wing along x ([0, a] x [0, w]) and one along y
    ([a - w, a] x [0, b]), both w metres wide with the same eave h (metres) and
    pitch (degrees), meeting in a hip at the outer and a valley at the inner corner."""
    top = h + w / 2.0 * math.tan(math.radians(pitch))
    fp = np.array([(0, 0), (a, 0), (a, b), (a - w, b), (a - w, w), (0, w)], dtype=np.float64)
    faces = [_horizontal(GROUND, fp, 0.0, outward=DOWN)]
    faces += _walls(fp, h, {2: [(a - w / 2, b, top)], 5: [(0, w / 2, top)]})
    c = (a - w / 2, w / 2, top)  # where the two ridges meet
    for ring in [((0, 0, h), (a, 0, h), c, (0, w / 2, top)),           # x wing, south
                 ((a, 0, h), (a, b, h), (a - w / 2, b, top), c),        # y wing, east
                 ((0, w / 2, top), c, (a - w, w, h), (0, w, h)),        # x wing, north
                 ((a - w, w, h), c, (a - w / 2, b, top), (a - w, b, h))]:  # y wing, west
        faces.append(Face(ROOF, (_pts(*ring),), UP))
    return faces


def cantilever(w, d, h1, h2, c) -> list[Face]:
    """Flat-roofed building whose upper storeys reach ``c`` metres beyond the front
    (y < 0) from height h1 to h2 metres; the overhang's underside is an
    OuterCeilingSurface facing down."""
    fp = _rect(0, 0, w, d)
    faces = [_horizontal(GROUND, fp, 0.0, outward=DOWN)]
    faces += _walls(fp, [h1, h1, h2, h2], {1: [(w, -c, h2), (w, -c, h1)], 3: [(0, -c, h1), (0, -c, h2)]})
    faces.append(_wall((0, -c), (w, -c), [(w, -c, h2), (0, -c, h2)], z0=h1))
    faces.append(_horizontal(CEILING, _rect(0, -c, w, 0), h1, outward=DOWN))
    faces.append(_horizontal(ROOF, _rect(0, -c, w, d), h2))
    return faces


def passage(w, d, h, x0, x1, hp) -> list[Face]:
    """Flat-roofed block w x d x h metres with a passage through the ground floor
    from y = 0 to y = d, between x0 and x1, hp metres high (its ceiling is an
    OuterCeilingSurface)."""
    def facade(y, outward):  # the wall with the passage's opening at its foot
        ring = _pts((0, y, 0), (x0, y, 0), (x0, y, hp), (x1, y, hp), (x1, y, 0), (w, y, 0), (w, y, h), (0, y, h))
        return Face(WALL, (ring,), outward)

    return [
        _horizontal(GROUND, _rect(0, 0, x0, d), 0.0, outward=DOWN),
        _horizontal(GROUND, _rect(x1, 0, w, d), 0.0, outward=DOWN),
        facade(0.0, (0, -1, 0)), facade(d, (0, 1, 0)),
        _wall((w, 0), (w, d), [(w, d, h), (w, 0, h)]), _wall((0, d), (0, 0), [(0, 0, h), (0, d, h)]),
        _wall((x0, 0), (x0, d), [(x0, d, hp), (x0, 0, hp)]), _wall((x1, d), (x1, 0), [(x1, 0, hp), (x1, d, hp)]),
        _horizontal(CEILING, _rect(x0, 0, x1, d), hp, outward=DOWN),
        _horizontal(ROOF, _rect(0, 0, w, d), h),
    ]


def terrace(widths, d, eaves, pitch) -> list[Face]:
    """A row of gabled houses along x, ``widths`` metres each, d metres deep, ridge
    along x; neighbouring ``eaves`` (metres) must differ, the steps between the
    roofs are chevron-shaped walls. Same pitch (degrees) for every house."""
    X = np.r_[0.0, np.cumsum(widths)]
    h = np.asarray(eaves, dtype=np.float64)
    if np.any(h[1:] == h[:-1]):
        raise ValueError(f"neighbouring terrace houses need different eave heights, got {list(eaves)}")
    top = h + d / 2.0 * math.tan(math.radians(pitch))
    n, r = len(h), d / 2.0
    front = [(X[n], 0, 0)] + [p for i in range(n - 1, -1, -1) for p in ((X[i + 1], 0, h[i]), (X[i], 0, h[i]))]
    back = [(X[0], d, 0)] + [p for i in range(n) for p in ((X[i], d, h[i]), (X[i + 1], d, h[i]))]
    faces = [_horizontal(GROUND, _rect(0, 0, X[n], d), 0.0, outward=DOWN),
             Face(WALL, (_pts((X[0], 0, 0), *front),), (0, -1, 0)),
             Face(WALL, (_pts((X[n], d, 0), *back),), (0, 1, 0)),
             _wall((0, d), (0, 0), [(0, 0, h[0]), (0, r, top[0]), (0, d, h[0])]),
             _wall((X[n], 0), (X[n], d), [(X[n], d, h[-1]), (X[n], r, top[-1]), (X[n], 0, h[-1])])]
    for i in range(1, n):  # step walls, facing the lower neighbour
        lo, hi = sorted((i - 1, i), key=lambda k: h[k])
        x = X[i]
        ring = _pts((x, 0, h[lo]), (x, 0, h[hi]), (x, r, top[hi]), (x, d, h[hi]), (x, d, h[lo]), (x, r, top[lo]))
        faces.append(Face(WALL, (ring,), (1 if hi == i - 1 else -1, 0, 0)))
    for i in range(n):
        xa, xb = X[i], X[i + 1]
        faces.append(Face(ROOF, (_pts((xa, 0, h[i]), (xb, 0, h[i]), (xb, r, top[i]), (xa, r, top[i])),), UP))
        faces.append(Face(ROOF, (_pts((xb, d, h[i]), (xa, d, h[i]), (xa, r, top[i]), (xb, r, top[i])),), UP))
    return faces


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
    Building("bldg_02", "Detached house", "gable", gable, dict(w=12.0, d=9.0, h=6.2, pitch=38.0), (1, 0),
             rotation=25.0),
    Building("bldg_03", "Garage", "flat", flat, dict(w=3.5, d=6.5, h=2.8), (1, 0), (11.5, -11.0), 25.0),
    Building("bldg_04", "Villa", "hip", hip, dict(w=14.0, d=10.0, h=6.5, pitch=30.0), (2, 0), rotation=90.0),
    Building("bldg_05", "Studio", "shed", shed, dict(w=10.0, d=8.0, h=5.5, pitch=20.0), (3, 0)),
    Building("bldg_06", "Town house", "mansard", mansard,
             dict(w=13.0, d=11.0, h=7.0, lower_pitch=65.0, lower_rise=2.6, upper_pitch=20.0), (0, 1)),
    Building("bldg_07", "L-shaped farmhouse", "gable", l_gable, dict(a=16.0, b=14.0, w=8.0, h=5.8, pitch=40.0),
             (1, 1)),
    Building("bldg_08", "House with dormers", "gable", gable,
             dict(w=12.0, d=10.0, h=5.5, pitch=42.0,
                  dormers=((1.8, 4.8, 1.8, 1.5, 12.0), (7.0, 10.4, 2.2, 1.3, 12.0))), (2, 1), rotation=-15.0),
    Building("bldg_09", "Office with overhang", "flat", cantilever, dict(w=16.0, d=12.0, h1=3.2, h2=10.4, c=2.0),
             (3, 1)),
    Building("bldg_10", "Courtyard block", "flat", footprint_prism,
             dict(footprint=_rect(0, 0, 30.0, 26.0), h=10.5, holes=(_rect(8.0, 7.0, 22.0, 19.0),)), (0, 2)),
    Building("bldg_11", "Tower", "pyramid", pyramid, dict(w=7.0, h=15.0, pitch=45.0), (1, 2), rotation=15.0),
    Building("bldg_12", "Terrace row", "gable", terrace,
             dict(widths=(6.5, 6.5, 6.5, 6.5), d=10.0, eaves=(6.0, 6.6, 6.2, 6.9), pitch=35.0), (2, 2)),
    Building("bldg_13", "House with eaves", "gable", gable, dict(w=11.0, d=9.0, h=5.6, pitch=30.0, overhang=0.8),
             (3, 2), rotation=90.0),
    Building("bldg_14", "Block with passage", "flat", passage, dict(w=22.0, d=12.0, h=13.0, x0=9.0, x1=13.0, hp=4.2),
             (0, 3)),
    Building("bldg_15", "L-shaped shop", "flat", footprint_prism,
             dict(footprint=np.array([(0, 0), (20, 0), (20, 8), (9, 8), (9, 16), (0, 16)], float), h=4.5), (1, 3),
             rotation=-30.0),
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
    base = round(TERRAIN_SLOPE[0] * (STREET + col * PITCH + LOT / 2)
                 + TERRAIN_SLOPE[1] * (STREET + row * PITCH + LOT / 2), 2)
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
    return BuildingMesh.from_polygons(b.id, polys, crs=pyproj.CRS(crs),
                                      attributes={"roof_type": b.roof_type, "name": b.name})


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
    return [m.replace(faces=np.where(np.asarray(k, bool)[:, None], m.faces[:, ::-1], m.faces))
            for m, k in zip(meshes, masks)]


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
    dae = dict(up_axis="Y_UP", unit_meter=0.01, geographic_location=centre_wgs84(meshes, crs),
               created="2026-01-01T00:00:00+00:00")
    inconsistent = flipped(meshes, flip_masks(meshes, flip_fraction))
    jobs = [("neighbourhood.gml", meshes, {}), ("neighbourhood.city.json", meshes, {}),
            ("neighbourhood.dae", inconsistent, dae)]
    written = []
    for name, items, options in jobs:
        path = os.path.join(str(outdir), name)
        cio.save(items, path, **options)
        log.info("wrote %s", path)
        written.append(path)
    return written


def main(argv=None) -> int:
    """``python -m citymesh_seg.sample_data OUTDIR``: write the sample neighbourhood."""
    ap = argparse.ArgumentParser(prog="python -m citymesh_seg.sample_data",
                                 description="Write the sample neighbourhood as CityGML, CityJSON and Collada.")
    ap.add_argument("outdir", help="folder for neighbourhood.gml, neighbourhood.city.json, neighbourhood.dae")
    ap.add_argument("--flip-fraction", type=float, default=0.1,
                    help="fraction of Collada faces written reversed (default 0.1)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    meshes = neighbourhood()
    written = write(meshes, args.outdir, flip_fraction=args.flip_fraction)
    log.info("%d buildings, %d of 3 files written to %s", len(meshes), len(written), args.outdir)
    return 0


if __name__ == "__main__":
    main()
