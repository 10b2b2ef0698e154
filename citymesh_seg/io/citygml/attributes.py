"""The attributes a CityGML reader gives each object (``attributes["attributes"]``).

Attributes (``attributes["attributes"]``, JSON-able): ``name`` (gml:name; a list
when there are several), the building's simple properties ``class``,
``function``, ``usage`` (a list when repeated), ``yearOfConstruction``,
``yearOfDemolition`` (int), ``roofType``, ``measuredHeight`` (float, metres as
written; the unit is not kept), ``storeysAboveGround``, ``storeysBelowGround``
(int), ``storeyHeightsAboveGround``, ``storeyHeightsBelowGround`` (list of
float); CityGML 3.0: ``dateOfConstruction``, ``dateOfDemolition`` (text) and a
``con:height`` from ``lowestGroundPoint`` to ``highestRoofEdge`` as
``measuredHeight`` (other heights are not read); generic attributes (2.0
``gen:stringAttribute`` ..., 3.0 ``genericAttribute``; int / double / measure as
numbers, the others as text, sets as dicts; a name already used is not
overwritten); ``address``: a dict of its text fields with the xAL 2.0 names
(``CountryName``, ``LocalityName``, ``ThoroughfareName``, ``ThoroughfareNumber``,
``PostalCodeNumber``, ...; xAL 3 addresses are mapped onto the same names), a
list of dicts when the building has several. ADE properties are not read.
"""

from __future__ import annotations

import functools
import logging
import re

from .elements import _File, _local, _ns, _where

#: one logger for the format (reader and writer), named as before the split
log = logging.getLogger("citymesh_seg.io.citygml")


_PROPS = {  # simple building properties (bldg: / 3.0 con:) -> how the text is read
    "class": "text",
    "function": "text",
    "usage": "text",
    "roofType": "text",
    "yearOfConstruction": "year",
    "yearOfDemolition": "year",
    "measuredHeight": "number",
    "storeysAboveGround": "int",
    "storeysBelowGround": "int",
    "storeyHeightsAboveGround": "numbers",
    "storeyHeightsBelowGround": "numbers",
    "dateOfConstruction": "text",
    "dateOfDemolition": "text",
}
_REPEATED = {"function", "usage"}
_GENERIC_2 = {
    "stringAttribute": "text",
    "intAttribute": "int",
    "doubleAttribute": "number",
    "measureAttribute": "number",
    "dateAttribute": "text",
    "uriAttribute": "text",
}
_GENERIC_3 = {
    "StringAttribute": "text",
    "IntAttribute": "int",
    "DoubleAttribute": "number",
    "MeasureAttribute": "number",
    "DateAttribute": "text",
    "UriAttribute": "text",
    "CodeAttribute": "text",
}
#: xAL 3 (parent element, leaf) -> the xAL 2.0 field name used in ``address``
_XAL3 = {
    ("Country", "NameElement"): "CountryName",
    ("AdministrativeArea", "NameElement"): "AdministrativeAreaName",
    ("SubAdministrativeArea", "NameElement"): "SubAdministrativeAreaName",
    ("Locality", "NameElement"): "LocalityName",
    ("SubLocality", "NameElement"): "DependentLocalityName",
    ("Thoroughfare", "NameElement"): "ThoroughfareName",
    ("Thoroughfare", "Number"): "ThoroughfareNumber",
    ("PostCode", "Identifier"): "PostalCodeNumber",
    ("Premises", "NameElement"): "PremiseName",
    ("Premises", "Number"): "PremiseNumber",
    ("FreeTextAddress", "AddressLine"): "AddressLine",
}


@functools.lru_cache(maxsize=1024)
def _tag_kind(tag) -> tuple:
    """(local name, namespace kind) of an element tag (a file has a few dozen): the kind
    is 'gml', 'building', 'construction', 'generics', 'core' or ''."""
    ns = tag[1 : tag.index("}")] if isinstance(tag, str) and tag.startswith("{") else ""
    return _local(tag), _kind_of(ns)


def _kind_of(ns: str) -> str:
    if ns.startswith("http://www.opengis.net/gml"):
        return "gml"
    m = re.match(r"http://www\.opengis\.net/citygml/(?:([a-z]+)/)?\d\.\d$", ns)
    if not m:
        return ""
    return m.group(1) or "core"


def _typed(text: str, how: str):
    """A property's text as its value: numbers as numbers, text kept where it is not one."""
    t = (text or "").strip()
    try:
        if how == "int":
            return int(t)
        if how == "number":
            return float(t)
        if how == "year":
            m = re.match(r"-?\d{4,}", t)
            return int(m.group(0)) if m else t
        if how == "numbers":
            out = []
            for x in t.split():
                try:
                    out.append(float(x))
                except ValueError:
                    out.append(x)  # a nil reason (unknown, missing, ...)
            return out
    except ValueError:
        return t
    return t


def _child(el, name):
    return next((c for c in el if _local(c.tag) == name), None)


def _object_attributes(st: _File, obj) -> dict:
    """The attributes of one Building / BuildingPart element (module docstring)."""
    out: dict = {}
    names, addresses, generic = [], [], []
    for ch in obj:
        tag = ch.tag
        if not isinstance(tag, str):
            continue
        name, kind = _tag_kind(tag)
        if not name:
            continue
        if kind == "gml" and name == "name":
            if (ch.text or "").strip():
                names.append(ch.text.strip())
        elif kind in ("building", "construction") and name in _PROPS:
            v = _typed(ch.text, _PROPS[name])
            if name in _REPEATED and name in out:
                out[name] = (out[name] if isinstance(out[name], list) else [out[name]]) + [v]
            else:
                out.setdefault(name, v)
        elif kind == "construction" and name == "height":
            h = _child(ch, "Height")
            if h is None:
                continue
            refs = [
                (_child(h, k).text or "").strip() if _child(h, k) is not None else None
                for k in ("highReference", "lowReference")
            ]
            val = _child(h, "value")
            if refs == ["highestRoofEdge", "lowestGroundPoint"] and val is not None:
                out.setdefault("measuredHeight", _typed(val.text, "number"))
        elif kind == "generics" and (name in _GENERIC_2 or name == "genericAttributeSet"):
            generic.append(_generic_2(ch))
        elif name == "genericAttribute":
            for g in ch:
                if _local(g.tag) in _GENERIC_3 or _local(g.tag) == "GenericAttributeSet":
                    generic.append(_generic_3(g))
        elif kind == "building" and name == "address":
            a = _address(ch)
            if a:
                addresses.append(a)
    res: dict = {}
    if names:
        res["name"] = names[0] if len(names) == 1 else names
    res.update(out)
    for key, value in generic:
        if key is None:
            continue
        if key in res:
            log.debug(
                "%s: %s: generic attribute %r has the name of another attribute; not read", st.path, _where(obj), key
            )
            continue
        res[key] = value
    if addresses:
        res["address"] = addresses[0] if len(addresses) == 1 else addresses
    return res


def _generic_2(el):
    """(name, value) of a CityGML 1.0 / 2.0 generic attribute (sets as dicts)."""
    name = _local(el.tag)
    if name == "genericAttributeSet":
        return el.get("name"), dict(
            _generic_2(c) for c in el if _local(c.tag) in _GENERIC_2 or _local(c.tag) == "genericAttributeSet"
        )
    v = _child(el, "value")
    return el.get("name"), _typed(v.text if v is not None else "", _GENERIC_2[name])


def _generic_3(el):
    """(name, value) of a CityGML 3.0 generic attribute (gen:StringAttribute, ...)."""
    n = _child(el, "name")
    key = (n.text or "").strip() if n is not None else None
    if _local(el.tag) == "GenericAttributeSet":
        inner = [
            g
            for prop in el
            if _local(prop.tag) == "genericAttribute"
            for g in prop
            if _local(g.tag) in _GENERIC_3 or _local(g.tag) == "GenericAttributeSet"
        ]
        return key, dict(_generic_3(g) for g in inner)
    v = _child(el, "value")
    return key, _typed(v.text if v is not None else "", _GENERIC_3[_local(el.tag)])


def _address(prop) -> dict:
    """Text fields of one bldg:address, by their xAL 2.0 names."""
    fields: dict = {}
    for e in prop.iter():
        if not isinstance(e.tag, str) or len(e) or not (e.text or "").strip():
            continue
        anc = e.getparent()
        if _in_point(e, prop):
            continue
        key = _XAL3.get((_local(anc.tag), _local(e.tag)), _local(e.tag)) if _ns(e).endswith(":xal:3") else _local(e.tag)
        fields.setdefault(key, e.text.strip())
    return fields


_POINTS = frozenset(("multiPoint", "MultiPoint", "Point"))


def _in_point(e, prop) -> bool:
    """Whether ``e`` lies in a (multi)point of the address ``prop`` (its location, not a text field)."""
    a = e.getparent()
    while a is not None and a is not prop:
        if _local(a.tag) in _POINTS:
            return True
        a = a.getparent()
    return False
