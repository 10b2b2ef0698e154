"""Polygons of the sample buildings in local metres, and the primitives that make them.

Geometry is built in local metres (x east, y north, z up, base at z = 0). A
``Face`` is one polygon with its semantic class and a rough outward direction;
the primitives here (rectangles, horizontal polygons, walls over a footprint
edge, flat-roofed prisms, hip roofs) return ``Face`` lists that the house
builders of ``sample_houses`` combine. Rings are open (first corner not
repeated); the outward hint decides their final orientation when
``sample_data`` places a building.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .classes import SurfaceClass

#: the classes of the sample buildings, as plain str names (``classes.SurfaceClass`` values)
ROOF, WALL, GROUND, CEILING, CLOSURE = (
    c.value
    for c in (
        SurfaceClass.ROOF,
        SurfaceClass.WALL,
        SurfaceClass.GROUND,
        SurfaceClass.OUTER_CEILING,
        SurfaceClass.CLOSURE,
    )
)
UP, DOWN = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)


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


def pts(*points) -> np.ndarray:
    """(k, 3) float64 array of 3D points, metres."""
    return np.array(points, dtype=np.float64).reshape(-1, 3)


def lift(ring2, z) -> np.ndarray:
    """A 2D ring (k, 2) lifted to height ``z`` (metres), (k, 3) float64."""
    r = np.asarray(ring2, dtype=np.float64)
    return np.column_stack([r, np.full(len(r), float(z))])


def rect(x0, y0, x1, y1) -> np.ndarray:
    """Counter-clockwise (seen from above) rectangle [x0, x1] x [y0, y1], (4, 2) metres."""
    return np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], dtype=np.float64)


def signed_area(ring2) -> float:
    """Shoelace area of a 2D ring, square metres; > 0 when counter-clockwise."""
    x, y = np.asarray(ring2, dtype=np.float64).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def ccw_ring(ring2, ccw=True) -> np.ndarray:
    """The 2D ring in counter-clockwise (or clockwise) order seen from above."""
    r = np.asarray(ring2, dtype=np.float64)
    return r if (signed_area(r) > 0) == ccw else r[::-1].copy()


def horizontal(truth, ring2, z, holes=(), outward=UP) -> Face:
    """A horizontal polygon at height ``z`` metres (roof, ground or ceiling)."""
    return Face(truth, (lift(ring2, z), *(lift(h, z) for h in holes)), outward)


def wall(p, q, top, z0=0.0) -> Face:
    """Vertical wall over the footprint edge p -> q (metres).

    The footprint runs counter-clockwise seen from above (clockwise for a hole), so
    the wall faces to the right of p -> q. ``top`` lists the wall's upper outline
    from above ``q`` back to above ``p`` as 3D points; the bottom is at ``z0``.
    """
    ring = pts((p[0], p[1], z0), (q[0], q[1], z0), *top)
    return Face(WALL, (ring,), (q[1] - p[1], p[0] - q[0], 0.0))


def walls(footprint, heights, extra=None) -> list[Face]:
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
        out.append(wall(p, q, [(q[0], q[1], h[j]), *extra.get(i, ()), (p[0], p[1], h[i])]))
    return out


def prism(footprint, h, holes=()) -> list[Face]:
    """Flat-roofed prism: ground, walls and roof of a footprint (k, 2) metres with
    optional holes (courtyards), eave height ``h`` metres."""
    outer = ccw_ring(footprint)
    inner = [ccw_ring(r, ccw=False) for r in holes]
    faces = [horizontal(GROUND, outer, 0.0, inner, DOWN), horizontal(ROOF, outer, h, inner, UP)]
    for ring in (outer, *inner):
        faces += walls(ring, h)
    return faces


def hip_roof(x0, y0, x1, y1, z, pitch) -> list[Face]:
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
    return [Face(ROOF, (pts(*ring),), UP) for ring in rings]
