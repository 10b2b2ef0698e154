"""CityGML writer: an object's attributes as XML (names, building properties, generic attributes, address).

What is written is described in ``writer`` ("Attributes").
"""

from __future__ import annotations

import json
import math
import re
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from .attributes import _REPEATED

#: simple properties in the schema's order (2.0 bldg:_AbstractBuilding; 3.0 con:AbstractConstruction
#: then bldg:AbstractBuilding)
_ORDER = {
    "2.0": (
        "class",
        "function",
        "usage",
        "yearOfConstruction",
        "yearOfDemolition",
        "roofType",
        "measuredHeight",
        "storeysAboveGround",
        "storeysBelowGround",
        "storeyHeightsAboveGround",
        "storeyHeightsBelowGround",
    ),
    "3.0": (
        "dateOfConstruction",
        "dateOfDemolition",
        "measuredHeight",
        "class",
        "function",
        "usage",
        "roofType",
        "storeysAboveGround",
        "storeysBelowGround",
        "storeyHeightsAboveGround",
        "storeyHeightsBelowGround",
    ),
}
_NIL = {"inapplicable", "missing", "template", "unknown", "withheld"}
_GYEAR = re.compile(r"-?\d{4,}(Z|[+-]\d\d:\d\d)?$")
_DATE = re.compile(r"-?\d{4,}-\d\d-\d\d(Z|[+-]\d\d:\d\d)?$")
_BAD_XML_CHARS = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")
#: address fields written, in xAL 2.0 spelling (what the reader gives)
_ADDRESS_FIELDS = ("CountryName", "LocalityName", "ThoroughfareNumber", "ThoroughfareName", "PostalCodeNumber")


def _text(v) -> str:
    return escape(_BAD_XML_CHARS.sub("", str(v)))


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_number(v) -> bool:
    return (_is_int(v) or isinstance(v, (float, np.floating))) and math.isfinite(float(v))


def _double(v) -> str:
    f = float(v)
    return "NaN" if math.isnan(f) else ("INF" if f == math.inf else ("-INF" if f == -math.inf else repr(f)))


def _attribute_xml(attrs: dict, version: str) -> dict:
    """XML pieces of an object's attributes: names, generic, props (in the schema's
    order) and address; a value that does not fit its property goes to generic."""
    v3 = version == "3.0"
    a = dict(attrs)
    names = a.pop("name", None)
    address = a.get("address")
    if isinstance(address, dict) or (
        isinstance(address, list) and address and all(isinstance(x, dict) for x in address)
    ):
        del a["address"]
    else:
        address = None  # not an address of fields: a generic attribute
    for what in ("Construction", "Demolition"):
        year, date = f"yearOf{what}", f"dateOf{what}"
        if v3 and year in a and date not in a and _is_int(a[year]) and a[year] >= 0:
            a[date] = f"{int(a.pop(year)):04d}-01-01"
        elif not v3 and date in a and year not in a and isinstance(a[date], str) and _DATE.match(a[date]):
            a[year] = int(re.match(r"-?\d+", a.pop(date)).group(0))
    props = []
    for key in _ORDER[version]:
        if key in a:
            xml = _property_xml(key, a[key], v3)
            if xml is not None:
                props.append(xml)
                del a[key]
    gml_names = names if isinstance(names, list) else ([] if names is None else [names])
    return {
        "names": "".join(f"<gml:name>{_text(n)}</gml:name>" for n in gml_names),
        "generic": "".join(_generic_xml(str(k), v, v3) for k, v in a.items()),
        "props": "".join(props),
        "address": _address_xml(address, v3),
    }


def _property_xml(key, value, v3):
    """The element(s) of one simple property, or None when the value does not fit its type."""
    ns = "con" if key in ("dateOfConstruction", "dateOfDemolition", "measuredHeight") and v3 else "bldg"
    if key in ("class", "roofType", "function", "usage"):
        vals = value if isinstance(value, list) and key in _REPEATED else [value]
        if not vals or not all(isinstance(v, str) or _is_int(v) for v in vals):
            return None
        return "".join(f"<{ns}:{key}>{_text(v)}</{ns}:{key}>" for v in vals)
    if key in ("yearOfConstruction", "yearOfDemolition"):
        if _is_int(value) and value >= 0:
            return f"<{ns}:{key}>{int(value):04d}</{ns}:{key}>"
        if isinstance(value, str) and _GYEAR.match(value):
            return f"<{ns}:{key}>{_text(value)}</{ns}:{key}>"
        return None
    if key in ("dateOfConstruction", "dateOfDemolition"):
        return f"<{ns}:{key}>{value}</{ns}:{key}>" if isinstance(value, str) and _DATE.match(value) else None
    if key == "measuredHeight":
        if not _is_number(value):
            return None
        if v3:
            return (
                "<con:height><con:Height><con:highReference>highestRoofEdge</con:highReference>"
                "<con:lowReference>lowestGroundPoint</con:lowReference><con:status>measured</con:status>"
                f'<con:value uom="m">{_double(value)}</con:value></con:Height></con:height>'
            )
        return f'<bldg:measuredHeight uom="m">{_double(value)}</bldg:measuredHeight>'
    if key in ("storeysAboveGround", "storeysBelowGround"):
        return f"<{ns}:{key}>{int(value)}</{ns}:{key}>" if _is_int(value) and value >= 0 else None
    if key in ("storeyHeightsAboveGround", "storeyHeightsBelowGround"):
        vals = value if isinstance(value, list) else [value]
        if not vals or not all(_is_number(v) or (isinstance(v, str) and v in _NIL) for v in vals):
            return None
        text = " ".join(v if isinstance(v, str) else _double(v) for v in vals)
        return f'<{ns}:{key} uom="m">{text}</{ns}:{key}>'
    return None


def _generic_xml(key: str, value, v3: bool) -> str:
    """One generic attribute (2.0 gen:xxxAttribute, 3.0 core:genericAttribute); '' for None
    or an empty set."""
    if value is None:
        return ""
    if isinstance(value, dict):
        inner = "".join(_generic_xml(str(k), v, v3) for k, v in value.items())
        if not inner:
            return ""
        if v3:
            inner = inner.replace("<core:genericAttribute>", "<gen:genericAttribute>").replace(
                "</core:genericAttribute>", "</gen:genericAttribute>"
            )
            return (
                f"<core:genericAttribute><gen:GenericAttributeSet><gen:name>{_text(key)}</gen:name>"
                f"{inner}</gen:GenericAttributeSet></core:genericAttribute>"
            )
        return (
            f"<gen:genericAttributeSet name={quoteattr(_BAD_XML_CHARS.sub('', key))}>{inner}</gen:genericAttributeSet>"
        )
    if isinstance(value, (bool, np.bool_)):
        typ, text = "string", "true" if value else "false"
    elif _is_int(value):
        typ, text = "int", str(int(value))
    elif isinstance(value, (float, np.floating)):
        typ, text = "double", _double(value)
    elif isinstance(value, str):
        typ, text = "string", value
    else:
        typ, text = "string", json.dumps(value, default=str, ensure_ascii=False)
    if v3:
        t = typ.capitalize()
        return (
            f"<core:genericAttribute><gen:{t}Attribute><gen:name>{_text(key)}</gen:name>"
            f"<gen:value>{_text(text)}</gen:value></gen:{t}Attribute></core:genericAttribute>"
        )
    return (
        f"<gen:{typ}Attribute name={quoteattr(_BAD_XML_CHARS.sub('', key))}>"
        f"<gen:value>{_text(text)}</gen:value></gen:{typ}Attribute>"
    )


def _address_xml(address, v3: bool) -> str:
    """bldg:address elements of an address dict (or a list of them); only the fields of
    ``_ADDRESS_FIELDS`` are written, '' when none of them is given."""
    if address is None:
        return ""
    out = []
    for a in address if isinstance(address, list) else [address]:
        if not isinstance(a, dict):
            continue
        f = {k: _text(a[k]) for k in _ADDRESS_FIELDS if a.get(k) not in (None, "")}
        if not f:
            continue
        if v3:
            x = ""
            if "CountryName" in f:
                x += f"<xAL:Country><xAL:NameElement>{f['CountryName']}</xAL:NameElement></xAL:Country>"
            if "LocalityName" in f:
                x += f"<xAL:Locality><xAL:NameElement>{f['LocalityName']}</xAL:NameElement></xAL:Locality>"
            if "ThoroughfareName" in f or "ThoroughfareNumber" in f:
                x += "<xAL:Thoroughfare>"
                if "ThoroughfareName" in f:
                    x += f"<xAL:NameElement>{f['ThoroughfareName']}</xAL:NameElement>"
                if "ThoroughfareNumber" in f:
                    x += f"<xAL:Number>{f['ThoroughfareNumber']}</xAL:Number>"
                x += "</xAL:Thoroughfare>"
            if "PostalCodeNumber" in f:
                x += f"<xAL:PostCode><xAL:Identifier>{f['PostalCodeNumber']}</xAL:Identifier></xAL:PostCode>"
            out.append(
                f"<bldg:address><core:Address><core:xalAddress><xAL:Address>{x}</xAL:Address>"
                f"</core:xalAddress></core:Address></bldg:address>"
            )
            continue
        x = f"<xAL:CountryName>{f['CountryName']}</xAL:CountryName>" if "CountryName" in f else ""
        if set(f) - {"CountryName"}:
            x += '<xAL:Locality Type="Town">'
            if "LocalityName" in f:
                x += f"<xAL:LocalityName>{f['LocalityName']}</xAL:LocalityName>"
            if "ThoroughfareName" in f or "ThoroughfareNumber" in f:
                x += '<xAL:Thoroughfare Type="Street">'
                if "ThoroughfareNumber" in f:
                    x += f"<xAL:ThoroughfareNumber>{f['ThoroughfareNumber']}</xAL:ThoroughfareNumber>"
                if "ThoroughfareName" in f:
                    x += f"<xAL:ThoroughfareName>{f['ThoroughfareName']}</xAL:ThoroughfareName>"
                x += "</xAL:Thoroughfare>"
            if "PostalCodeNumber" in f:
                x += (
                    f"<xAL:PostalCode><xAL:PostalCodeNumber>{f['PostalCodeNumber']}</xAL:PostalCodeNumber>"
                    f"</xAL:PostalCode>"
                )
            x += "</xAL:Locality>"
        out.append(
            f"<bldg:address><core:Address><core:xalAddress><xAL:AddressDetails><xAL:Country>{x}"
            f"</xAL:Country></xAL:AddressDetails></core:xalAddress></core:Address></bldg:address>"
        )
    return "".join(out)
