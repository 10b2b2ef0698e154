"""A COLLADA document opened safely, and what its ``<asset>`` says (unit, up axis, geographic location).

``parse_xml`` parses with lxml under ``xmlsafe``'s rules (no DTD, no entities, no
network) and checks the root; ``_Doc`` gives namespace-aware access (1.4.1 and
1.5) and resolves local ``#id`` references, refusing any other.

Units and axes: coordinates are multiplied by ``<unit meter>`` and turned to Z up
with a proper rotation (right-handed, following the axis table of the COLLADA
spec: right / up / toward-the-viewer axes are (x, y, z) for Y_UP, (-y, x, z) for
X_UP, (x, z, -y) for Z_UP):

* ``Y_UP``: (x, y, z) -> (x, -z, y)   (rotation +90 deg about x)
* ``X_UP``: (x, y, z) -> (-y, -z, x)
* ``Z_UP``: unchanged
"""

from __future__ import annotations

import io
import logging
from dataclasses import dataclass

import numpy as np
from lxml import etree

from ...errors import InputError
from ..xmlsafe import PARSER_OPTIONS, _local, _ns, check_doctype, check_prolog, doctype_error, is_entity_error

#: one logger for the format (reader and writer), named as before the split
log = logging.getLogger("citymesh_seg.io.collada")

NS_141 = "http://www.collada.org/2005/11/COLLADASchema"
NS_150 = "http://www.collada.org/2008/03/COLLADASchema"

#: proper rotations (3, 3) taking a file's axes to Z up: new = R @ old
UP_AXIS_ROTATION = {
    "Z_UP": np.eye(3),
    "Y_UP": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "X_UP": np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]),
}


@dataclass
class GeoLocation:
    """``<geographic_location>``: degrees WGS84, metres."""

    longitude: float
    latitude: float
    altitude: float
    altitude_mode: str = "relativeToGround"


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
        raise InputError(
            label,
            f"the root element is <{_local(root.tag)}>, not <COLLADA>",
            where=f"line {root.sourceline}",
            fix="this is not a COLLADA document",
        )
    ns = _ns(root)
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
        self.ns = _ns(self.root)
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
            raise InputError(
                self.label,
                f"{what} url {url!r} is not a local '#id' reference",
                where=where,
                fix="external references are not supported",
            )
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
                raise InputError(
                    doc.label, f"<unit meter={unit.get('meter')!r}> is not a number", where=f"line {unit.sourceline}"
                ) from None
            if not np.isfinite(unit_meter) or unit_meter <= 0:
                raise InputError(
                    doc.label, f"<unit meter={unit_meter}> must be positive", where=f"line {unit.sourceline}"
                )
        up = _text(doc.find(asset, "up_axis"))
        if up:
            up_axis = up.upper()
            if up_axis not in UP_AXIS_ROTATION:
                raise InputError(
                    doc.label,
                    f"<up_axis>{up}</up_axis> is not X_UP, Y_UP or Z_UP",
                    where=f"line {doc.find(asset, 'up_axis').sourceline}",
                )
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
                raise InputError(
                    doc.label, f"longitude {vals['longitude']} / latitude {vals['latitude']} out of range", where=where
                )
            geo = GeoLocation(vals["longitude"], vals["latitude"], vals["altitude"], mode)
        tool = _text(doc.find(asset, "contributor", "authoring_tool"))
    return unit_meter, unit_name, up_axis, geo, tool
