"""CityGML element names and the helpers every part of the CityGML reader uses.

``_File`` is what the reader knows about the file as a whole (options, the
Envelope's srsName, local CRSs, the metric CRS chosen for geographic input);
``_where`` names an element in messages (``Polygon 'P1' (line 42)``).
"""

from __future__ import annotations

import numpy as np

from ... import georef
from ...classes import NAMES
from ...errors import CRSError
from ..xmlsafe import _local, _ns  # noqa: F401  (the reader's modules import them from here)

XLINK_HREF = "{http://www.w3.org/1999/xlink}href"
GML_IDS = ("{http://www.opengis.net/gml}id", "{http://www.opengis.net/gml/3.2}id")

OWNERS = {"Building", "BuildingPart"}
#: local names of the thematic surfaces read as a face's class: every class of ``classes.py``
THEMATIC = frozenset(NAMES)
INTERIOR = {
    "interiorRoom",
    "Room",
    "interiorFurniture",
    "BuildingFurniture",
    "IntBuildingInstallation",
    "interiorBuildingInstallation",
    "roomInstallation",
    "buildingRoom",
    "buildingFurniture",
    "BuildingRoom",
    "buildingSubdivision",
    "Storey",
    "BuildingUnit",
}
SURFACES = {"Polygon", "PolygonPatch", "Triangle", "Rectangle"}
SOLIDS = {"Solid", "CompositeSolid", "MultiSolid"}


def _gml_id(el):
    for a in GML_IDS:
        v = el.get(a)
        if v is not None:
            return v
    return None


def _where(el) -> str:
    """'Polygon 'P1' (line 42)', or 'LinearRing in Polygon 'P1' (line 42)' for an element without id."""
    gid = _gml_id(el)
    name = _local(el.tag)
    if gid:
        return f"{name} '{gid}' (line {el.sourceline})"
    anc = el.getparent()
    while anc is not None and _gml_id(anc) is None:
        anc = anc.getparent()
    inside = f" in {_local(anc.tag)} '{_gml_id(anc)}'" if anc is not None else ""
    return f"{name}{inside} (line {el.sourceline})"


class _File:
    """What the reader knows about the file as a whole."""

    def __init__(self, path, options):
        self.path = path
        self.lod = options.get("lod")
        self.crs_override = options.get("crs")
        self.target_crs = options.get("target_crs")
        self.srs_name = None  # file Envelope's srsName
        self.srs_dim = None
        self.local_crs: dict[str, tuple[str, np.ndarray]] = {}  # id -> (anchor srsName, offset)
        self.metric = georef.MetricChoice(self.target_crs)  # the metric CRS, chosen once per file
        self.version = None


def _srs(st: _File, name: str, el) -> georef.Srs:
    try:
        srs = georef.parse_srs(name)
    except CRSError as exc:
        raise CRSError(
            st.path, exc.what, where=_where(el), fix="pass crs='EPSG:…' to read the file with a known CRS"
        ) from None
    georef.warn_dropped(st.path, name, srs)
    return srs
