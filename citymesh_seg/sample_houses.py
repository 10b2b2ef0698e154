"""The house builders of the sample neighbourhood: one function per roof shape.

Each builder takes sizes in metres and pitches in degrees and returns the
``Face`` list (``sample_faces``) of one closed solid in local metres (x east,
y north, z up, base at z = 0): planar polygons, exactly vertical walls, and no
T-junctions (each polygon corner that another polygon touches is a corner of
that polygon too), so the triangle mesh shares every edge between exactly two
triangles. ``sample_data`` places them on the street grid.
"""

from __future__ import annotations

import math

import numpy as np

from .sample_faces import (
    CEILING,
    DOWN,
    GROUND,
    ROOF,
    UP,
    WALL,
    Face,
    hip_roof,
    horizontal,
    lift,
    prism,
    pts,
    rect,
    wall,
    walls,
)


def flat(w, d, h) -> list[Face]:
    """Flat-roofed box, w x d metres, eave height h metres."""
    return prism(rect(0, 0, w, d), h)


def footprint_prism(footprint, h, holes=()) -> list[Face]:
    """Flat-roofed building on any footprint ((k, 2) metres, e.g. an L) with holes."""
    return prism(footprint, h, holes)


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
    faces = [horizontal(GROUND, rect(0, 0, w, d), 0.0, outward=DOWN)]
    faces += walls(rect(0, 0, w, d), h, {1: east, 3: west})
    holes, south_plane = [], (lambda y: h + t * (y + o))
    for x0, x1, yf, fh, dpitch in dormers:
        dormer_faces, hole = _shed_dormer(x0, x1, yf, fh, dpitch, south_plane, t, d / 2.0)
        faces += dormer_faces
        holes.append(hole)
    faces.append(Face(ROOF, (pts((0, -o, h), (w, -o, h), (w, d / 2, top), (0, d / 2, top)), *holes), UP))
    faces.append(Face(ROOF, (pts((w, d + o, h), (0, d + o, h), (0, d / 2, top), (w, d / 2, top)),), UP))
    if o > 0:
        faces.append(horizontal(CEILING, rect(0, -o, w, 0), h, outward=DOWN))
        faces.append(horizontal(CEILING, rect(0, d, w, d + o), h, outward=DOWN))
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
    hole = pts((x0, yf, zb), (x1, yf, zb), (x1, yb, zbb), (x0, yb, zbb))
    faces = [
        Face(WALL, (pts((x0, yf, zb), (x1, yf, zb), (x1, yf, zt), (x0, yf, zt)),), (0, -1, 0)),
        Face(WALL, (pts((x0, yf, zb), (x0, yb, zbb), (x0, yf, zt)),), (-1, 0, 0)),
        Face(WALL, (pts((x1, yf, zb), (x1, yb, zbb), (x1, yf, zt)),), (1, 0, 0)),
        Face(ROOF, (pts((x0, yf, zt), (x1, yf, zt), (x1, yb, zbb), (x0, yb, zbb)),), UP),
    ]
    return faces, hole


def hip(w, d, h, pitch) -> list[Face]:
    """Hip roof house, w x d metres (w >= d), eave height h metres, pitch degrees."""
    fp = rect(0, 0, w, d)
    return [horizontal(GROUND, fp, 0.0, outward=DOWN), *walls(fp, h), *hip_roof(0, 0, w, d, h, pitch)]


def pyramid(w, h, pitch) -> list[Face]:
    """Square tower, w x w metres, eave height h metres, pyramid roof of ``pitch`` degrees."""
    return hip(w, w, h, pitch)


def shed(w, d, h, pitch) -> list[Face]:
    """Mono-pitch roof rising from the front (y = 0, eave h metres) to the back."""
    hb = h + d * math.tan(math.radians(pitch))
    fp = rect(0, 0, w, d)
    return [
        horizontal(GROUND, fp, 0.0, outward=DOWN),
        *walls(fp, [h, h, hb, hb]),
        Face(ROOF, (pts((0, 0, h), (w, 0, h), (w, d, hb), (0, d, hb)),), UP),
    ]


def mansard(w, d, h, lower_pitch, lower_rise, upper_pitch) -> list[Face]:
    """Mansard roof: steep lower slopes (``lower_pitch`` degrees, ``lower_rise``
    metres high) on all four sides, a shallow hip (``upper_pitch``) above them."""
    a = lower_rise / math.tan(math.radians(lower_pitch))
    z1 = h + lower_rise
    fp, inner = rect(0, 0, w, d), rect(a, a, w - a, d - a)
    faces = [horizontal(GROUND, fp, 0.0, outward=DOWN), *walls(fp, h)]
    for i in range(4):
        j = (i + 1) % 4
        faces.append(Face(ROOF, (np.vstack([lift(fp[[i, j]], h), lift(inner[[j, i]], z1)]),), UP))
    return faces + hip_roof(a, a, w - a, d - a, z1, upper_pitch)


def l_gable(a, b, w, h, pitch) -> list[Face]:
    """L-shaped cross gable: a wing along x ([0, a] x [0, w]) and one along y
    ([a - w, a] x [0, b]), both w metres wide with the same eave h (metres) and
    pitch (degrees), meeting in a hip at the outer and a valley at the inner corner."""
    top = h + w / 2.0 * math.tan(math.radians(pitch))
    fp = np.array([(0, 0), (a, 0), (a, b), (a - w, b), (a - w, w), (0, w)], dtype=np.float64)
    faces = [horizontal(GROUND, fp, 0.0, outward=DOWN)]
    faces += walls(fp, h, {2: [(a - w / 2, b, top)], 5: [(0, w / 2, top)]})
    c = (a - w / 2, w / 2, top)  # where the two ridges meet
    for ring in [
        ((0, 0, h), (a, 0, h), c, (0, w / 2, top)),  # x wing, south
        ((a, 0, h), (a, b, h), (a - w / 2, b, top), c),  # y wing, east
        ((0, w / 2, top), c, (a - w, w, h), (0, w, h)),  # x wing, north
        ((a - w, w, h), c, (a - w / 2, b, top), (a - w, b, h)),
    ]:  # y wing, west
        faces.append(Face(ROOF, (pts(*ring),), UP))
    return faces


def cantilever(w, d, h1, h2, c) -> list[Face]:
    """Flat-roofed building whose upper storeys reach ``c`` metres beyond the front
    (y < 0) from height h1 to h2 metres; the overhang's underside is an
    OuterCeilingSurface facing down."""
    fp = rect(0, 0, w, d)
    faces = [horizontal(GROUND, fp, 0.0, outward=DOWN)]
    faces += walls(fp, [h1, h1, h2, h2], {1: [(w, -c, h2), (w, -c, h1)], 3: [(0, -c, h1), (0, -c, h2)]})
    faces.append(wall((0, -c), (w, -c), [(w, -c, h2), (0, -c, h2)], z0=h1))
    faces.append(horizontal(CEILING, rect(0, -c, w, 0), h1, outward=DOWN))
    faces.append(horizontal(ROOF, rect(0, -c, w, d), h2))
    return faces


def passage(w, d, h, x0, x1, hp) -> list[Face]:
    """Flat-roofed block w x d x h metres with a passage through the ground floor
    from y = 0 to y = d, between x0 and x1, hp metres high (its ceiling is an
    OuterCeilingSurface)."""

    def facade(y, outward):  # the wall with the passage's opening at its foot
        ring = pts((0, y, 0), (x0, y, 0), (x0, y, hp), (x1, y, hp), (x1, y, 0), (w, y, 0), (w, y, h), (0, y, h))
        return Face(WALL, (ring,), outward)

    return [
        horizontal(GROUND, rect(0, 0, x0, d), 0.0, outward=DOWN),
        horizontal(GROUND, rect(x1, 0, w, d), 0.0, outward=DOWN),
        facade(0.0, (0, -1, 0)),
        facade(d, (0, 1, 0)),
        wall((w, 0), (w, d), [(w, d, h), (w, 0, h)]),
        wall((0, d), (0, 0), [(0, 0, h), (0, d, h)]),
        wall((x0, 0), (x0, d), [(x0, d, hp), (x0, 0, hp)]),
        wall((x1, d), (x1, 0), [(x1, 0, hp), (x1, d, hp)]),
        horizontal(CEILING, rect(x0, 0, x1, d), hp, outward=DOWN),
        horizontal(ROOF, rect(0, 0, w, d), h),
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
    faces = [
        horizontal(GROUND, rect(0, 0, X[n], d), 0.0, outward=DOWN),
        Face(WALL, (pts((X[0], 0, 0), *front),), (0, -1, 0)),
        Face(WALL, (pts((X[n], d, 0), *back),), (0, 1, 0)),
        wall((0, d), (0, 0), [(0, 0, h[0]), (0, r, top[0]), (0, d, h[0])]),
        wall((X[n], 0), (X[n], d), [(X[n], d, h[-1]), (X[n], r, top[-1]), (X[n], 0, h[-1])]),
    ]
    for i in range(1, n):  # step walls, facing the lower neighbour
        lo, hi = sorted((i - 1, i), key=lambda k: h[k])
        x = X[i]
        ring = pts((x, 0, h[lo]), (x, 0, h[hi]), (x, r, top[hi]), (x, d, h[hi]), (x, d, h[lo]), (x, r, top[lo]))
        faces.append(Face(WALL, (ring,), (1 if hi == i - 1 else -1, 0, 0)))
    for i in range(n):
        xa, xb = X[i], X[i + 1]
        faces.append(Face(ROOF, (pts((xa, 0, h[i]), (xb, 0, h[i]), (xb, r, top[i]), (xa, r, top[i])),), UP))
        faces.append(Face(ROOF, (pts((xb, d, h[i]), (xa, d, h[i]), (xa, r, top[i]), (xb, r, top[i])),), UP))
    return faces
