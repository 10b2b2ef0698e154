"""The surface classes of the package: one table of names, short names, CityGML 2.0 support, LAS codes, colours.

``SurfaceClass`` is a ``str`` enum whose values are the CityGML / CityJSON names,
so ``SurfaceClass.ROOF == "RoofSurface"``, a member is a dict key equal to its
name, and numpy arrays built from members hold the plain names (``str(member)``
is the name). Every other module takes class names, aliases, LAS codes and
colours from here.

Per class (``TABLE``):

* ``alias``: the short name, for ids and accepted as a CityJSON class (``roof``,
  ``wall``, ``outer_ceiling``, ...; also without the underscore, any case). The
  room surfaces are ``interior_*`` so that ``ceiling`` and ``floor`` are not taken
  for the outer ceilings and floors the segmentation finds.
* ``citygml2``: CityGML 2.0 can write it as a boundary surface of a building
  (``bldg:boundedBy``); the CityGML writer writes these as thematic surfaces (in
  2.0 and 3.0) and any other class as unclassified geometry. Window and Door are
  openings, the room surfaces bound rooms.
* ``las``: the ``surface_class`` code (uint8) of the point-cloud output (issue 14):
  0 none, 1 RoofSurface, 2 WallSurface, 3 GroundSurface, 4 OuterCeilingSurface as
  documented there; the other classes take the next codes in the table's order
  (5 ClosureSurface ... 11 FloorSurface).
* ``color``: ``'#rrggbb'`` of the PNG rendering, the QGIS style and the Collada
  materials, or None (drawn in ``OTHER_COLOR``, like any unknown value).
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import numpy as np


class SurfaceClass(str, enum.Enum):
    """A thematic surface class; the value is its CityGML / CityJSON name."""

    ROOF = "RoofSurface"
    WALL = "WallSurface"
    GROUND = "GroundSurface"
    CLOSURE = "ClosureSurface"
    OUTER_CEILING = "OuterCeilingSurface"
    OUTER_FLOOR = "OuterFloorSurface"
    WINDOW = "Window"
    DOOR = "Door"
    INTERIOR_WALL = "InteriorWallSurface"
    CEILING = "CeilingSurface"
    FLOOR = "FloorSurface"

    # the name, not 'SurfaceClass.ROOF': numpy's astype(str), f-strings and % see plain names
    __str__ = str.__str__
    __format__ = str.__format__

    @property
    def alias(self) -> str:
        return TABLE[self].alias

    @property
    def citygml2(self) -> bool:
        return TABLE[self].citygml2

    @property
    def las(self) -> int:
        return TABLE[self].las

    @property
    def color(self) -> str | None:
        return TABLE[self].color


class ClassInfo(NamedTuple):
    """One row of ``TABLE`` (see the module docstring)."""

    alias: str
    citygml2: bool
    las: int
    color: str | None


_S = SurfaceClass
#: the one table: alias, CityGML 2.0 boundary surface, LAS code, colour
TABLE: dict[SurfaceClass, ClassInfo] = {
    _S.ROOF: ClassInfo("roof", True, 1, "#d7301f"),  # red
    _S.WALL: ClassInfo("wall", True, 2, "#d9d9d9"),  # light grey
    _S.GROUND: ClassInfo("ground", True, 3, "#525252"),  # dark grey
    _S.CLOSURE: ClassInfo("closure", True, 5, "#9ecae1"),
    _S.OUTER_CEILING: ClassInfo("outer_ceiling", True, 4, "#fd8d3c"),  # orange
    _S.OUTER_FLOOR: ClassInfo("outer_floor", True, 6, "#fdd0a2"),
    _S.WINDOW: ClassInfo("window", False, 7, "#80b2f2"),
    _S.DOOR: ClassInfo("door", False, 8, "#8c5933"),
    _S.INTERIOR_WALL: ClassInfo("interior_wall", False, 9, None),
    _S.CEILING: ClassInfo("interior_ceiling", False, 10, None),
    _S.FLOOR: ClassInfo("interior_floor", False, 11, None),
}
#: colour of any class without one (and of values that are no class)
OTHER_COLOR = "#756bb1"

#: every class name (plain str), in the table's order
NAMES: tuple[str, ...] = tuple(c.value for c in SurfaceClass)
#: the classes CityGML 2.0 writes as building boundary surfaces
BOUNDARY_2: tuple[str, ...] = tuple(c.value for c in SurfaceClass if TABLE[c].citygml2)
#: short name (and the same without '_') -> class
ALIASES: dict[str, SurfaceClass] = {a: c for c in SurfaceClass for a in (c.alias, c.alias.replace("_", ""))}

_BY_NAME = {c.value: c for c in SurfaceClass}
_SORTED_NAMES = np.array(sorted(_BY_NAME))
_SORTED_LAS = np.array([TABLE[_BY_NAME[n]].las for n in _SORTED_NAMES], dtype=np.uint8)
_LAS_NAMES = np.full(256, "", dtype=_SORTED_NAMES.dtype)  # code -> name ('' where none)
_LAS_NAMES[_SORTED_LAS] = _SORTED_NAMES


def from_alias(name: str) -> SurfaceClass:
    """The class of a short name (``"roof"``, ``"Outer_Ceiling"``, ``"outerceiling"``) or a class name.

    Raises ValueError naming the accepted short names for anything else.
    """
    s = str(name)
    if s in _BY_NAME:
        return _BY_NAME[s]
    c = ALIASES.get(s.lower())
    if c is None:
        raise ValueError(
            f"{s!r} is not a surface class; use one of {', '.join(NAMES)} or a short name "
            f"({' / '.join(k.alias for k in SurfaceClass)})"
        )
    return c


def las_code(names) -> np.ndarray:
    """LAS ``surface_class`` codes of class names.

    names : (m,) str (a numpy array or any sequence; '' or any value that is no
        class, e.g. an extension type ``+Foo``, gives 0 "none")
    Returns (m,) uint8. Vectorized (a sorted-table search, no loop over names).
    """
    a = np.asarray(names, dtype=str).ravel()
    i = np.clip(np.searchsorted(_SORTED_NAMES, a), 0, len(_SORTED_NAMES) - 1)
    return np.where(_SORTED_NAMES[i] == a, _SORTED_LAS[i], np.uint8(0)).astype(np.uint8)


def from_las(codes) -> np.ndarray:
    """Class names of LAS ``surface_class`` codes: (m,) int -> (m,) str, '' for 0 and unknown codes."""
    a = np.asarray(codes).ravel().astype(np.int64)
    return np.where((a >= 0) & (a < 256), _LAS_NAMES[np.clip(a, 0, 255)], "")


def color(name) -> str:
    """``'#rrggbb'`` of a class name, ``OTHER_COLOR`` for a class without one or any other value."""
    c = _BY_NAME.get(str(name))
    return (TABLE[c].color if c is not None else None) or OTHER_COLOR


def rgb(name) -> tuple[float, float, float]:
    """``color(name)`` as (r, g, b) floats in [0, 1] (channel / 255)."""
    h = color(name)
    return tuple(int(h[k : k + 2], 16) / 255 for k in (1, 3, 5))


def class_colors(classes=None) -> dict[str, str]:
    """``{class name: '#rrggbb'}`` of ``classes`` (default: every class that has a colour, table order).

    Given ``classes``, each of them in their order, ``OTHER_COLOR`` where a class has none.
    """
    if classes is None:
        return {c.value: TABLE[c].color for c in SurfaceClass if TABLE[c].color}
    return {str(c): color(c) for c in classes}


#: the classes a segmentation gives a face (``classify.CLASSES``; the last two only by a
#: segment vote of a labeled model), in the order of the legends
FACE_CLASSES = (_S.ROOF, _S.WALL, _S.GROUND, _S.OUTER_CEILING, _S.OUTER_FLOOR, _S.CLOSURE)
#: ``{class name: colour}`` of ``FACE_CLASSES``, in that order (the PNG rendering,
#: ``api.CLASS_COLORS``), shared with the QGIS style: roofs red, walls light grey,
#: ground dark grey
CLASS_COLORS = class_colors(FACE_CLASSES)
