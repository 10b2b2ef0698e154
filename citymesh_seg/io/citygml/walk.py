"""The element lookups of one CityGML building, for ``reader._read_building``.

The walks that select by tag or name go through lxml's ``iter`` / compiled XPath
(in document order, as ``el.iter()``): lxml walks the tree in C and Python sees
only the elements that matter, not every ring and posList. Those that select by
attribute are one pass of ``_scan`` instead (an XPath with an attribute test walks
the tree about as slowly as Python does). ``_surfaces`` follows a geometry
property's xlinks inside the building; ``_context`` names the Building /
BuildingPart and the thematic surface a property belongs to.
"""

from __future__ import annotations

from lxml import etree

from ...errors import InputError
from .elements import GML_IDS, INTERIOR, OWNERS, SURFACES, THEMATIC, XLINK_HREF, _File, _gml_id, _local, _where
from .geometry import _RING_LEVEL

_XNS = {"xl": XLINK_HREF[1:].split("}")[0]}  # the xlink namespace of ``_SURFACE_OR_LINK``
_SURFACE_TAGS = tuple(f"{{*}}{n}" for n in sorted(SURFACES))
#: polygon-like elements (``SURFACES``) and childless xlinks (``len(e) == 0``: no
#: element, comment or processing-instruction child)
_SURFACE_OR_LINK = etree.XPath(
    "descendant-or-self::*["
    + " or ".join(f"local-name() = '{n}'" for n in sorted(SURFACES))
    + " or (@xl:href and not(*|comment()|processing-instruction()))]",
    namespaces=_XNS,
)


class _Ids:
    """gml:id -> element inside one building (``_scan``'s elements with an id, the last
    one of an id kept), made when the first xlink is followed (most buildings have
    none, or only a few)."""

    __slots__ = ("_nodes", "_map")

    def __init__(self, nodes):
        self._nodes, self._map = nodes, None

    def get(self, key, default=None):
        if self._map is None:
            self._map = {_gml_id(e): e for e in self._nodes}
        return self._map.get(key, default)


_RING_LEVEL_NAMES = frozenset(_RING_LEVEL)


def _scan(bldg):
    """One pass over the elements of a building (itself included, in document order):
    (the elements with a gml:id, GML 3.1 or 3.2; those with an xlink:href; whether an
    element that can hold a polygon, i.e. not a ring-level one, sets srsName or
    srsDimension: if not, every polygon has the building's CRS context, see
    ``_mesh_spec``'s ``plain``)."""
    g31, g32 = GML_IDS
    with_id, links, srs = [], [], False
    for e in bldg.iter(tag=etree.Element):
        keys = e.keys()
        if not keys:
            continue
        if g31 in keys or g32 in keys:
            with_id.append(e)
        if XLINK_HREF in keys:
            links.append(e)
        if not srs and ("srsName" in keys or "srsDimension" in keys):
            srs = _local(e.tag) not in _RING_LEVEL_NAMES
    return with_id, links, srs


def _linked(bldg, links) -> set:
    """The elements of a building that hold an xlink:href (itself or below; ``links``:
    those that have one, from ``_scan``): only there does ``_surfaces`` need to look
    for links; elsewhere a property's polygons are its own surface elements (``iter``,
    in document order as ``_surfaces`` gives them)."""
    out: set = set()
    for e in links:
        while e is not None and e not in out:
            out.add(e)
            if e is bldg:
                break
            e = e.getparent()
    return out


_NO_THEME = (None, None)


def _context(prop, bldg) -> tuple:
    """(owner, (local name, gml:id) of the thematic surface) of a geometry property,
    in one walk up from it: the owner is the nearest Building / BuildingPart ancestor
    (None inside an interior object: the property is not read), the thematic surface
    (or opening) the nearest one below the owner, or (None, None)."""
    them = _NO_THEME
    anc = prop.getparent()
    while anc is not None:
        name = _local(anc.tag)
        if name in INTERIOR:
            return None, _NO_THEME
        if name in OWNERS:
            return anc, them
        if them is _NO_THEME and name in THEMATIC:
            them = (name, _gml_id(anc))
        anc = anc.getparent()
    return bldg, them


def _surfaces(st: _File, prop, ids):
    """(polygon-like element, whether it lies inside ``prop``) under a geometry
    property, following xlinks (no cycles)."""
    stack = [prop]
    seen = set()
    while stack:
        el = stack.pop()
        inside = el is prop
        for e in _SURFACE_OR_LINK(el):
            name = _local(e.tag)
            if name in SURFACES:
                yield e, inside
                continue
            href = e.get(XLINK_HREF)
            if href is not None and len(e) == 0:
                target = ids.get(href.lstrip("#")) if href.startswith("#") else None
                if target is None:
                    raise InputError(
                        st.path,
                        f"xlink:href {href!r} does not resolve inside this building",
                        where=_where(e),
                        fix="the referenced element must be in the same city object",
                    )
                if target not in seen:
                    seen.add(target)
                    if _local(target.tag) in SURFACES:
                        yield target, False
                    else:
                        stack.append(target)
