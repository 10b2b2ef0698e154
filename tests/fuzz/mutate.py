"""Mutations of real files, drawn by hypothesis, each described in words.

``mutate(data, seed)`` draws 1-3 operations for the seed's kind and applies them
in stage order, returning the mutant's bytes and one description per step:

1. structure (``lxml`` for XML, ``json`` for JSON, lines for CityJSONSeq and
   text meshes, the zip for KMZ): drop / duplicate / move elements or members,
   duplicate ids, references that point at an ancestor (cycles) or nowhere,
   nasty texts and attribute values (NaN, 1e400, huge integers, negative
   counts, paths outside the input, URLs), deep nesting (up to 10^5 levels),
   header counts of OFF / PLY / STL;
2. text: a number replaced by a nasty one, a DOCTYPE with entities (internal,
   external, "billion laughs", after a 1 MiB comment);
3. encoding: UTF-16 / UTF-32 (with or without BOM, declared or not, or declared
   as UTF-8), latin-1 declared as UTF-8, UTF-8 BOM, an unknown declared encoding;
4. packing: gzip (``.gml.gz``) or zip (``.kmz``);
5. bytes: truncate, flip bits, replace / delete / duplicate / insert bytes.

The operation names are listed in shrink order (hypothesis shrinks toward the
first): simple byte damage first, structure last. Every parameter is drawn
through ``data.draw`` so that a failing mutant shrinks and its draws are printed.
"""

from __future__ import annotations

import copy
import io
import json
import re
import warnings
import zipfile
from dataclasses import dataclass

from hypothesis import strategies as st
from lxml import etree

from .seeds import Seed, gzip_bytes

NASTY_NUMBERS = (
    "NaN",
    "nan",
    "-NaN",
    "inf",
    "-inf",
    "Infinity",
    "-Infinity",
    "1e400",
    "-1e400",
    "1e308",
    "1.7976931348623157e308",
    "4.9e-324",
    "1e-400",
    "9" * 400,
    "-" + "9" * 400,
    "1" + "0" * 5000,
    "-1",
    "-2",
    "-2147483649",
    "2147483648",
    "4294967296",
    "18446744073709551616",
    "0",
    "-0",
    "0.5",
    "1.5",
    "",
    "x",
    "0x1F",
    "1,5",
    "1e",
    "--1",
    "+1",
    "1_000",
    "\u0663",
    "\uff11",
)
PATHS = (
    "../../../../../../etc/passwd",
    "/etc/passwd",
    "file:///etc/passwd",
    "/proc/self/environ",
    "/dev/zero",
    "/dev/stdin",
    "http://127.0.0.1:9/x.dae",
    "https://example.invalid/x.dae",
    "C:\\Windows\\win.ini",
    "\\\\server\\share\\x.dae",
    "geometry/../../x.dae",
    "%2e%2e/%2e%2e/etc/passwd",
)
NASTY_TEXT = (
    "",
    " ",
    "\t\n ",
    "Stra\u00dfe \u00e9",
    "\u202e",
    "\ufeff",
    "&",
    "<x/>",
    "#",
    "#nonexistent",
    "EPSG:4326",
    "urn:ogc:def:crs:EPSG::999999",
    "EPSG:25832+5783",
    "x" * 100_000,
    "0 0 0 " * 50_000,
    "1 2",
    "1 2 3 4",
) + PATHS
NUMBER_RE = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
DEPTHS = (64, 300, 3000, 100_000)
#: bytes that repeating an element / item may add: a mutant stays a file that is read in
#: about a second (1350 CityGML buildings, 8 MB, took 10 s to read and segment)
REPEAT_MAX_BYTES = 2 << 20
COUNTS = (
    "0",
    "1",
    "-1",
    "-3",
    "1.5",
    "NaN",
    "2147483647",
    "2147483648",
    "4294967295",
    "4294967296",
    "100000000",
    "2000000000",
    "99999999999999999999",
    "n+1",
    "n-1",
)
BYTE_TOKENS = (
    b"\x00",
    b"\xff",
    b"\xc3",
    b"\xef\xbb\xbf",
    b"<",
    b">",
    b"&",
    b"&#0;",
    b"&#xD800;",
    b"<!--",
    b"]]>",
    b"<![CDATA[",
    b'"',
    b"'",
    b"{",
    b"}",
    b"[",
    b"]",
    b",",
    b":",
    b"\\",
    b"\\u0000",
    b"\\ud800",
    b"\n",
    b"\r",
    b" ",
    b"NaN",
    b"1e400",
    b"-1",
    b"9" * 400,
)
MESH_LINES = (
    "",
    "#",
    "f 1 2",
    "f 1 2 3 4 5 6 7 8 9",
    "f 0 0 0",
    "f -1000 1 2",
    "f 999999999 1 2",
    "f 1/1/1 2//2 3",
    "v nan nan nan",
    "v 1e400 0 0",
    "v 1 2",
    "3 0 1 99999999",
    "3 0 0 0",
    "-3 0 1 2",
    "4294967299 0 1 2",
    "element face 5",
    "end_header",
    "endsolid",
    "solid x",
    "facet normal 0 0 1",
    "vertex 1 2",
)
JSONL_LINES = (
    "",
    "null",
    "[]",
    "{}",
    '{"type":"CityJSONFeature"}',
    '{"type":"CityJSONFeature","id":"x","CityObjects":{"x":{"type":"Building"}},"vertices":[[0,0,0]]}',
    "garbage",
    '{"type":"CityJSON","version":"2.0","CityObjects":{},"vertices":[]}',
    '{"type":"CityJSON"}',
)
PLY_TYPES = ("char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int8", "uint64", "bogus")
KMZ_NAMES = (
    "../geometry/bldg.dae",
    "/geometry/bldg.dae",
    "GEOMETRY/BLDG.DAE",
    "geometry\\bldg.dae",
    "geometry/bldg.dae/",
    "doc.kml",
    "",
    "a" * 300,
)
REF_ATTRS = ("href", "url", "source", "target", "material", "symbol", "texture")
XLINK_HREF = "{http://www.w3.org/1999/xlink}href"
NON_ASCII = "Stra\u00dfe \u00e9\u00e8 \u00fc"

BYTE_OPS = ("truncate", "flip_bits", "replace_bytes", "delete_bytes", "duplicate_bytes", "insert_token", "append_bytes")
TEXT_OPS = ("number",)
XML_OPS = (
    "drop_element",
    "duplicate_element",
    "set_text",
    "set_attribute",
    "duplicate_id",
    "reference",
    "move_element",
    "repeat_element",
    "deep_nesting",
    "doctype",
    "encoding",
)
JSON_OPS = (
    "drop_member",
    "duplicate_member",
    "set_value",
    "duplicate_id",
    "copy_value",
    "link_objects",
    "repeat_item",
    "deep_nesting",
    "encoding",
)
LINE_OPS = ("drop_line", "duplicate_line", "swap_lines", "insert_line", "join_lines")
MESH_OPS = ("header_count", "ply_format", "ply_type")
ZIP_OPS = ("zip_drop_member", "zip_rename_member", "zip_duplicate_member", "zip_extra_kml", "zip_compression")
GZIP_OPS = ("gzip_concat",)
#: the stage each operation runs in (lower first)
STAGE = {
    **{op: 1 for op in XML_OPS + JSON_OPS + LINE_OPS + MESH_OPS},
    "number": 2,
    "doctype": 2,
    "encoding": 3,
    **{op: 4 for op in ZIP_OPS + GZIP_OPS},
    **{op: 5 for op in BYTE_OPS},
}


def ops_for(kind: str) -> tuple[str, ...]:
    """The operations a seed of ``kind`` can be mutated by, in shrink order."""
    return {
        "xml": BYTE_OPS + TEXT_OPS + XML_OPS,
        "gzip-xml": BYTE_OPS + TEXT_OPS + XML_OPS + GZIP_OPS,
        "kmz": BYTE_OPS + TEXT_OPS + XML_OPS + ZIP_OPS,
        "json": BYTE_OPS + TEXT_OPS + JSON_OPS,
        "jsonl": BYTE_OPS + TEXT_OPS + LINE_OPS + JSON_OPS,
        "text": BYTE_OPS + TEXT_OPS + LINE_OPS + MESH_OPS + ("encoding",),
        "binary": BYTE_OPS + MESH_OPS,
    }[kind]


@dataclass
class Mutant:
    data: bytes
    steps: list

    def describe(self) -> str:
        return "; ".join(self.steps) or "unchanged"


class Raw:
    """JSON text written as it is (NaN, 1e400, 10^400, deep nesting)."""

    def __init__(self, text: str):
        self.text = text

    def __deepcopy__(self, memo):
        return self


class Pairs(list):
    """A JSON object as its list of (key, value) pairs: keeps order and duplicate keys."""


def dumps(x) -> str:
    if isinstance(x, Raw):
        return x.text
    if isinstance(x, Pairs):
        return "{" + ",".join(json.dumps(k) + ":" + dumps(v) for k, v in x) + "}"
    if isinstance(x, list):
        return "[" + ",".join(dumps(v) for v in x) + "]"
    return json.dumps(x)


def _short(s, n: int = 40) -> str:
    s = repr(s)
    return s if len(s) <= n else s[: n - 5] + "..." + s[-2:]


def _local(tag) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else str(tag)


def _qname(el) -> str:
    return f"{el.prefix}:{_local(el.tag)}" if el.prefix else _local(el.tag)


def _label(el) -> str:
    ids = [f"{_local(k)}={v!r}" for k, v in el.attrib.items() if _local(k) == "id"]
    return f"<{_qname(el)}{' ' + ids[0] if ids else ''}> (seed line {el.sourceline})"


_DECL = re.compile(rb"^(\xef\xbb\xbf)?<\?xml[^>]*\?>")
_DECL_ENC = re.compile(rb"""encoding\s*=\s*["']([^"']*)["']""")


class _Mutator:
    def __init__(self, data, seed: Seed):
        self.data = data
        self.seed = seed
        self.steps: list[str] = []
        self.subs: list[tuple[bytes, bytes]] = []  # marker -> text, after XML serialization

    def draw(self, strategy, label):
        return self.data.draw(strategy, label=label)

    def index(self, n: int, label: str) -> int:
        return self.draw(st.integers(0, n - 1), label)

    def pick(self, options, label: str):
        """One of ``options``; drawn as an index when some are long (hypothesis prints draws)."""
        if any(len(repr(o)) > 60 for o in options):
            return options[self.index(len(options), label + " (index)")]
        return self.draw(st.sampled_from(options), label)

    def note(self, text: str):
        self.steps.append(text)

    # ---------------------------------------------------------------- the plan
    def run(self) -> Mutant:
        ops = self.draw(st.lists(st.sampled_from(ops_for(self.seed.kind)), min_size=1, max_size=3), "ops")
        ops = sorted(ops, key=lambda op: STAGE[op])
        kind = self.seed.kind
        if kind in ("xml", "gzip-xml", "kmz"):
            out = self._xml_family(ops)
        elif kind == "json":
            out = self._json_file(self.seed.data, [o for o in ops if STAGE[o] <= 3])
        elif kind == "jsonl":
            out = self._jsonl(ops)
        else:
            out = self._mesh(ops)
        for op in ops:
            if STAGE[op] == 5:
                out = getattr(self, "b_" + op)(out)
        return Mutant(out, self.steps)

    # ---------------------------------------------------------------- bytes
    def b_truncate(self, b: bytes) -> bytes:
        at = self.index(max(len(b), 1), "truncate at")
        self.note(f"bytes: truncate at {at} of {len(b)}")
        return b[:at]

    def b_flip_bits(self, b: bytes) -> bytes:
        if not b:
            return b
        out = bytearray(b)
        flips = []
        for _ in range(self.draw(st.integers(1, 8), "n flips")):
            pos, bit = self.index(len(b), "flip at"), self.draw(st.integers(0, 7), "bit")
            out[pos] ^= 1 << bit
            flips.append(f"{pos}:{bit}")
        self.note(f"bytes: flip bits (offset:bit) {', '.join(flips)} of {len(b)}")
        return bytes(out)

    def b_replace_bytes(self, b: bytes) -> bytes:
        pos = self.index(max(len(b), 1), "replace at")
        new = self.draw(st.binary(min_size=1, max_size=16), "new bytes")
        self.note(f"bytes: replace {len(new)} bytes at {pos} of {len(b)} with {new!r}")
        return b[:pos] + new + b[pos + len(new) :]

    def b_delete_bytes(self, b: bytes) -> bytes:
        pos = self.index(max(len(b), 1), "delete at")
        n = self.draw(st.integers(1, 4096), "delete length")
        self.note(f"bytes: delete {n} bytes at {pos} of {len(b)}")
        return b[:pos] + b[pos + n :]

    def b_duplicate_bytes(self, b: bytes) -> bytes:
        pos = self.index(max(len(b), 1), "copy from")
        n = self.draw(st.integers(1, 4096), "copy length")
        at = self.index(len(b) + 1, "copy to")
        self.note(f"bytes: copy {n} bytes from {pos} to {at} of {len(b)}")
        return b[:at] + b[pos : pos + n] + b[at:]

    def b_insert_token(self, b: bytes) -> bytes:
        pos = self.index(len(b) + 1, "insert at")
        tok = self.pick(BYTE_TOKENS, "token")
        self.note(f"bytes: insert {_short(tok)} at {pos} of {len(b)}")
        return b[:pos] + tok + b[pos:]

    def b_append_bytes(self, b: bytes) -> bytes:
        tail = self.draw(st.one_of(st.sampled_from(BYTE_TOKENS), st.binary(min_size=1, max_size=64)), "tail")
        self.note(f"bytes: append {_short(tail)}")
        return b + tail

    # ---------------------------------------------------------------- text
    def t_number(self, b: bytes) -> bytes:
        found = list(NUMBER_RE.finditer(b))
        if not found:
            self.note("number: none in the file")
            return b
        m = found[self.index(len(found), "number")]
        new = self.pick(NASTY_NUMBERS, "nasty number")
        self.note(f"number: #{found.index(m)} of {len(found)} ({m.group().decode()!r} at {m.start()}) -> {_short(new)}")
        return b[: m.start()] + new.encode() + b[m.end() :]

    # ---------------------------------------------------------------- XML
    def _xml_family(self, ops) -> bytes:
        kind = self.seed.kind
        members = dict(self.seed.members)
        inner_ops = [o for o in ops if STAGE[o] <= 3]
        if kind == "xml":
            return self._xml_file(self.seed.data, inner_ops)
        if kind == "gzip-xml":
            ((name, raw),) = members.items()
            out = gzip_bytes(self._xml_file(raw, inner_ops)) if inner_ops else self.seed.data
            if "gzip_concat" in ops:
                extra = self.pick(("the same file", "an empty stream", "garbage"), "second gzip member")
                more = {"the same file": raw, "an empty stream": b"", "garbage": b"\x00garbage<"}[extra]
                self.note(f"gzip: a second member ({extra}) after the first")
                out += gzip_bytes(more)
            return out
        # kmz
        names = list(members)
        for op in inner_ops:
            name = self.pick(names, "kmz member")
            self.note(f"kmz member {name}:")
            members[name] = self._xml_file(members[name], [op])
        compression = zipfile.ZIP_DEFLATED
        entries = list(members.items())
        for op in ops:
            if op == "zip_drop_member" and entries:
                i = self.index(len(entries), "member")
                self.note(f"zip: drop member {entries[i][0]}")
                del entries[i]
            elif op == "zip_rename_member" and entries:
                i = self.index(len(entries), "member")
                new = self.pick(KMZ_NAMES, "new name")
                self.note(f"zip: rename member {entries[i][0]} -> {_short(new)}")
                entries[i] = (new, entries[i][1])
            elif op == "zip_duplicate_member" and entries:
                i = self.index(len(entries), "member")
                self.note(f"zip: member {entries[i][0]} twice")
                entries.insert(i + 1, entries[i])
            elif op == "zip_extra_kml":
                href = self.pick(("doc.kml", "other.kml", "models.kmz", "../models.kmz") + PATHS, "href")
                kml = (
                    '<?xml version="1.0" encoding="UTF-8"?><kml xmlns="http://www.opengis.net/kml/2.2">'
                    f"<NetworkLink><Link><href>{_xml_escape(href)}</href></Link></NetworkLink></kml>"
                )
                name = self.pick(("aaa.kml", "other.kml", "doc.kml"), "name")
                self.note(f"zip: first member {name}, a NetworkLink to {_short(href)}")
                entries.insert(0, (name, kml.encode()))
            elif op == "zip_compression":
                compression = self.pick((zipfile.ZIP_STORED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA), "method")
                self.note(f"zip: compression method {compression}")
        if not any(STAGE[o] in (1, 2, 3, 4) for o in ops):
            return self.seed.data
        return _zip_entries(entries, compression)

    def _xml_file(self, raw: bytes, ops) -> bytes:
        struct_ops = [o for o in ops if STAGE[o] == 1]
        out = raw
        if struct_ops:
            parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, huge_tree=True)
            try:
                root = etree.fromstring(raw, parser)
            except etree.XMLSyntaxError:  # an earlier step broke it (deep nesting)
                self.note("(not XML any more, left alone)")
                struct_ops, root = [], None
        if struct_ops:
            self.subs = []
            for op in struct_ops:
                getattr(self, "x_" + op)(root)
            out = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
            for marker, text in self.subs:
                out = out.replace(marker, text, 1)
        for op in ops:
            if op == "number":
                out = self.t_number(out)
            elif op == "doctype":
                out = self.x_doctype(out)
            elif op == "encoding":
                out = self.x_encoding(out)
        return out

    def _elements(self, root):
        return [e for e in root.iter() if isinstance(e.tag, str)]

    def _element(self, root, label, allow_root=True):
        els = self._elements(root)
        if not allow_root:
            els = els[1:]
        return els[self.index(len(els), label)] if els else None

    def x_drop_element(self, root):
        el = self._element(root, "element", allow_root=False)
        if el is not None:
            self.note(f"xml: drop {_label(el)}")
            el.getparent().remove(el)

    def x_duplicate_element(self, root):
        el = self._element(root, "element", allow_root=False)
        if el is not None:
            self.note(f"xml: duplicate {_label(el)}")
            parent = el.getparent()
            parent.insert(parent.index(el) + 1, copy.deepcopy(el))

    def x_repeat_element(self, root):
        el = self._element(root, "element", allow_root=False)
        if el is None:
            return
        k = self.pick((10, 200, 2000), "copies")
        size = len(etree.tostring(el))
        k = max(1, min(k, REPEAT_MAX_BYTES // max(size, 1)))
        self.note(f"xml: {k} copies of {_label(el)} ({size} bytes each)")
        parent = el.getparent()
        at = parent.index(el) + 1
        for _ in range(k):
            parent.insert(at, copy.deepcopy(el))

    def x_move_element(self, root):
        el = self._element(root, "element", allow_root=False)
        if el is None:
            return
        inside = set(el.iter())
        targets = [e for e in self._elements(root) if e not in inside]
        to = targets[self.index(len(targets), "new parent")]
        self.note(f"xml: move {_label(el)} into {_label(to)}")
        to.append(el)

    def x_set_text(self, root):
        el = self._element(root, "element")
        new = self.pick(NASTY_TEXT + NASTY_NUMBERS, "text")
        self.note(f"xml: text of {_label(el)} -> {_short(new)}")
        el.text = new
        if self.draw(st.booleans(), "drop children"):
            self.note("xml: ... and its child elements dropped")
            for c in list(el):
                el.remove(c)

    def _ids(self, root):
        return [(e, k) for e in self._elements(root) for k in e.attrib if _local(k) == "id"]

    def x_set_attribute(self, root):
        el = self._element(root, "element")
        names = sorted(
            {k for e in self._elements(root) for k in e.attrib}
            | {"srsName", "srsDimension", "count", "stride", "offset", "url", "source", "id"}
        )
        name = self.pick(tuple(names), "attribute")
        ids = [e.get(k) for e, k in self._ids(root)]
        values = NASTY_NUMBERS + NASTY_TEXT + tuple(ids[:20]) + tuple("#" + i for i in ids[:20])
        value = self.pick(values, "value")
        self.note(f"xml: {_label(el)} attribute {_local(name)}= {_short(value)}")
        el.set(name, value)

    def x_duplicate_id(self, root):
        ids = self._ids(root)
        if len(ids) < 2:
            self.note("xml: duplicate id: fewer than 2 ids")
            return
        (a, ka), (b, kb) = ids[self.index(len(ids), "id from")], ids[self.index(len(ids), "id to")]
        self.note(f"xml: {_label(b)} gets the id of {_label(a)} ({a.get(ka)!r})")
        b.set(kb, a.get(ka))

    def x_reference(self, root):
        el = self._element(root, "element")
        refs = [k for k in el.attrib if _local(k) in REF_ATTRS] or [XLINK_HREF]
        attr = self.pick(tuple(refs), "reference attribute")
        chain = [e for e in [el, *el.iterancestors()] for k in e.attrib if _local(k) == "id"]
        what = self.pick(("an ancestor (a cycle)", "another id", "nothing"), "target")
        if what == "an ancestor (a cycle)" and chain:
            tgt = chain[self.index(len(chain), "ancestor")]
            value = "#" + next(v for k, v in tgt.attrib.items() if _local(k) == "id")
        elif what == "another id" and self._ids(root):
            ids = self._ids(root)
            e, k = ids[self.index(len(ids), "id")]
            value = "#" + e.get(k)
        else:
            value = self.pick(("#nonexistent", "#", "") + PATHS, "dangling")
        self.note(f"xml: {_label(el)} {_local(attr)}={value!r} ({what})")
        el.set(attr, value)
        if attr == XLINK_HREF and self.draw(st.booleans(), "drop children"):
            self.note("xml: ... and its child elements dropped")
            for c in list(el):
                el.remove(c)

    def x_deep_nesting(self, root):
        el = self._element(root, "element")
        depth = self.pick(DEPTHS, "depth")
        children = [c for c in el if isinstance(c.tag, str)]
        tag_of = self.pick(("itself", "its first child"), "nested tag") if children else "itself"
        q = _qname(el) if tag_of == "itself" else _qname(children[0])
        self.note(f"xml: content of {_label(el)} wrapped in {depth} nested <{q}>")
        k = len(self.subs)
        a, b = etree.Comment(f"fuzz-open-{k}"), etree.Comment(f"fuzz-close-{k}")
        a.tail, el.text = el.text, None
        el.insert(0, a)
        el.append(b)
        self.subs += [
            (f"<!--fuzz-open-{k}-->".encode(), f"<{q}>".encode() * depth),
            (f"<!--fuzz-close-{k}-->".encode(), f"</{q}>".encode() * depth),
        ]

    def x_doctype(self, b: bytes) -> bytes:
        m = re.search(rb"<([A-Za-z_][\w.:-]*)", b[_DECL.match(b).end() if _DECL.match(b) else 0 :])
        root = m.group(1).decode() if m else "r"
        kind = self.pick(
            (
                "internal entity",
                "billion laughs",
                "external entity",
                "external DTD",
                "parameter entity",
                "after a 1 MiB comment",
            ),
            "doctype",
        )
        ref = ""
        if kind == "internal entity":
            dt, ref = f'<!DOCTYPE {root} [<!ENTITY e "0 0 0 1 1 1">]>', "&e;"
        elif kind == "billion laughs":
            ents = '<!ENTITY l0 "lol">' + "".join(f'<!ENTITY l{i} "{f"&l{i - 1};" * 10}">' for i in range(1, 10))
            dt, ref = f"<!DOCTYPE {root} [{ents}]>", "&l9;"
        elif kind == "external entity":
            dt, ref = f'<!DOCTYPE {root} [<!ENTITY x SYSTEM "file:///etc/passwd">]>', "&x;"
        elif kind == "external DTD":
            dt = f'<!DOCTYPE {root} SYSTEM "http://127.0.0.1:9/x.dtd">'
        elif kind == "parameter entity":
            dt = f'<!DOCTYPE {root} [<!ENTITY % p SYSTEM "file:///etc/passwd"> %p;]>'
        else:
            dt, ref = "<!--" + " " * (1 << 20) + f'-->\n<!DOCTYPE {root} [<!ENTITY e "1 2 3">]>', "&e;"
        d = _DECL.match(b)
        at = d.end() if d else 0
        out = b[:at] + b"\n" + dt.encode() + b"\n" + b[at:]
        if ref:
            texts = list(re.finditer(rb">([^<]+)<", out[at + len(dt) + 2 :]))
            if texts:
                t = texts[self.index(len(texts), "text node")]
                s = at + len(dt) + 2
                out = out[: s + t.start(1)] + ref.encode() + out[s + t.end(1) :]
        self.note(f"xml: DOCTYPE ({kind}){' referenced as ' + ref if ref else ''}")
        return out

    def x_encoding(self, b: bytes) -> bytes:
        d = _DECL.match(b)
        declared = _DECL_ENC.search(d.group()) if d else None
        enc = declared.group(1).decode() if declared else "utf-8"
        try:
            text = b.decode(enc, errors="replace")
        except LookupError:
            text = b.decode("utf-8", errors="replace")
        text = text.lstrip("\ufeff")
        how = self.pick(
            (
                "UTF-16",
                "UTF-16 declared as UTF-8",
                "UTF-16 without declaration",
                "UTF-16LE without BOM",
                "UTF-16BE with BOM",
                "UTF-32",
                "latin-1 declared as UTF-8",
                "UTF-8 with BOM",
                "declared x-fuzz-unknown",
                "declared EBCDIC-US",
                "declared UTF-7",
            ),
            "encoding",
        )
        self.note(f"encoding: {how}")

        def decl(e):
            body = re.sub(r"^<\?xml[^>]*\?>", "", text)
            return f'<?xml version="1.0" encoding="{e}"?>' + body if e else body

        if how == "UTF-16":
            return decl("UTF-16").encode("utf-16")
        if how == "UTF-16 declared as UTF-8":
            return decl("UTF-8").encode("utf-16")
        if how == "UTF-16 without declaration":
            return decl(None).encode("utf-16")
        if how == "UTF-16LE without BOM":
            return decl("UTF-16").encode("utf-16-le")
        if how == "UTF-16BE with BOM":
            return b"\xfe\xff" + decl("UTF-16").encode("utf-16-be")
        if how == "UTF-32":
            return decl("UTF-32").encode("utf-32")
        if how == "latin-1 declared as UTF-8":
            body = decl("UTF-8")
            texts = list(re.finditer(r">([^<]*[A-Za-z][^<]*)<", body))
            if texts:
                t = texts[self.index(len(texts), "text node")]
                body = body[: t.start(1)] + NON_ASCII + " " + body[t.start(1) :]
            return body.encode("latin-1", errors="replace")
        if how == "UTF-8 with BOM":
            return b"\xef\xbb\xbf" + text.encode("utf-8")
        return decl(how.split()[-1]).encode("utf-8")

    # ---------------------------------------------------------------- JSON
    def _json_file(self, raw: bytes, ops) -> bytes:
        struct_ops = [o for o in ops if STAGE[o] == 1]
        out = raw
        if struct_ops:
            doc = json.loads(raw, object_pairs_hook=Pairs)  # the seed: parsed once per mutant
            for op in struct_ops:
                doc = getattr(self, "j_" + op)(doc)
            out = dumps(doc).encode()
        for op in ops:
            if op == "number":
                out = self.t_number(out)
            elif op == "encoding":
                out = self.j_encoding(out)
        return out

    def _slots(self, doc):
        """(container, index, path) of every value inside ``doc``."""
        out, todo = [], [(doc, "$")]
        while todo:
            x, path = todo.pop()
            if isinstance(x, Pairs):
                for i, (k, v) in enumerate(x):
                    out.append((x, i, f"{path}.{k}"))
                    todo.append((v, f"{path}.{k}"))
            elif isinstance(x, list):
                for i, v in enumerate(x):
                    out.append((x, i, f"{path}[{i}]"))
                    todo.append((v, f"{path}[{i}]"))
        return out

    def _slot(self, doc, label):
        slots = self._slots(doc)
        return slots[self.index(len(slots), label)] if slots else None

    @staticmethod
    def _get(c, i):
        return c[i][1] if isinstance(c, Pairs) else c[i]

    @staticmethod
    def _set(c, i, v):
        if isinstance(c, Pairs):
            c[i] = (c[i][0], v)
        else:
            c[i] = v

    def j_drop_member(self, doc):
        s = self._slot(doc, "member")
        if s:
            self.note(f"json: drop {s[2]}")
            del s[0][s[1]]
        return doc

    def j_duplicate_member(self, doc):
        s = self._slot(doc, "member")
        if s:
            c, i, path = s
            self.note(f"json: {path} twice" + (" (duplicate key)" if isinstance(c, Pairs) else ""))
            c.insert(i + 1, copy.deepcopy(c[i]))
        return doc

    def j_repeat_item(self, doc):
        lists = [s for s in self._slots(doc) if isinstance(s[0], list) and not isinstance(s[0], Pairs)]
        if not lists:
            return doc
        c, i, path = lists[self.index(len(lists), "item")]
        k = self.pick((100, 10_000), "copies")
        size = len(dumps(c[i]))
        k = max(1, min(k, REPEAT_MAX_BYTES // max(size, 1)))
        self.note(f"json: {k} more copies of {path} ({size} bytes each)")
        c[i + 1 : i + 1] = [copy.deepcopy(c[i]) for _ in range(k)]
        return doc

    def j_set_value(self, doc):
        s = self._slot(doc, "member")
        if not s:
            return doc
        values = (
            Raw("NaN"),
            Raw("Infinity"),
            Raw("-Infinity"),
            Raw("1e400"),
            Raw("-1e400"),
            Raw("9" * 400),
            Raw("1" + "0" * 5000),
            Raw("1e-320"),
            -1,
            -(2**63) - 1,
            2**64,
            0,
            0.5,
            "",
            "x",
            None,
            True,
            False,
            [],
            Pairs(),
            [[]],
            [[[]]],
            [0, 0],
            "EPSG:4326",
            "\u0663",
            Pairs([("type", "Building")]),
        )
        values += PATHS
        v = self.pick(values, "value")
        self.note(f"json: {s[2]} = {_short(v.text if isinstance(v, Raw) else v)}")
        self._set(s[0], s[1], v)
        return doc

    def j_duplicate_id(self, doc):
        objs = [
            c for c in [doc] + [self._get(c, i) for c, i, _ in self._slots(doc)] if isinstance(c, Pairs) and len(c) >= 2
        ]
        if not objs:
            return doc
        c = objs[self.index(len(objs), "object")]
        i, j = self.index(len(c), "key from"), self.index(len(c), "key to")
        self.note(f"json: member {c[j][0]!r} renamed to {c[i][0]!r} (duplicate key)")
        c[j] = (c[i][0], c[j][1])
        return doc

    def j_copy_value(self, doc):
        a, b = self._slot(doc, "copy from"), self._slot(doc, "copy to")
        if a and b:
            self.note(f"json: {b[2]} = a copy of {a[2]}")
            self._set(b[0], b[1], copy.deepcopy(self._get(a[0], a[1])))
        return doc

    def j_deep_nesting(self, doc):
        s = self._slot(doc, "member")
        if not s:
            return doc
        n = self.pick(DEPTHS, "depth")
        shape = self.pick(("arrays", "arrays around a number", "objects"), "shape")
        text = {
            "arrays": "[" * n + "]" * n,
            "arrays around a number": "[" * n + "0" + "]" * n,
            "objects": '{"a":' * n + "0" + "}" * n,
        }[shape]
        self.note(f"json: {s[2]} = {n} nested {shape}")
        self._set(s[0], s[1], Raw(text))
        return doc

    def j_link_objects(self, doc):
        objs = dict(doc).get("CityObjects") if isinstance(doc, Pairs) else None
        if not isinstance(objs, Pairs) or not objs:
            self.note("json: link objects: no CityObjects")
            return doc
        a, b = objs[self.index(len(objs), "object a")], objs[self.index(len(objs), "object b")]
        target = self.pick((b[0], "nonexistent", 7, None), "child id")
        self.note(
            f"json: CityObjects.{a[0]} gets child {target!r}" + (", which gets it as parent" if target == b[0] else "")
        )
        for obj, key, val in ((a[1], "children", target), (b[1], "parents", a[0])):
            if key == "parents" and target != b[0]:
                continue
            if not isinstance(obj, Pairs):
                continue
            for k, v in obj:
                if k == key and isinstance(v, list):
                    v.append(val)
                    break
            else:
                obj.append((key, [val]))
        return doc

    def j_encoding(self, b: bytes) -> bytes:
        how = self.pick(
            ("UTF-16", "UTF-16LE without BOM", "UTF-16BE", "UTF-32", "UTF-8 with BOM", "latin-1 with non-ASCII"),
            "encoding",
        )
        self.note(f"encoding: {how}")
        text = b.decode("utf-8", errors="replace").lstrip("\ufeff")
        if how == "latin-1 with non-ASCII":
            quotes = list(re.finditer(r'"(?=[A-Za-z])', text))
            if quotes:
                q = quotes[self.index(len(quotes), "string")]
                text = text[: q.end()] + NON_ASCII + text[q.end() :]
            return text.encode("latin-1", errors="replace")
        codec = {
            "UTF-16": "utf-16",
            "UTF-16LE without BOM": "utf-16-le",
            "UTF-16BE": "utf-16-be",
            "UTF-32": "utf-32",
            "UTF-8 with BOM": "utf-8-sig",
        }[how]
        return text.encode(codec)

    # ---------------------------------------------------------------- lines
    def _line_op(self, op, lines: list, extra) -> list:
        n = len(lines)
        if op == "drop_line" and n:
            i = self.index(n, "line")
            self.note(f"lines: drop line {i + 1} of {n}")
            del lines[i]
        elif op == "duplicate_line" and n:
            i = self.index(n, "line")
            self.note(f"lines: line {i + 1} of {n} twice")
            lines.insert(i + 1, lines[i])
        elif op == "swap_lines" and n >= 2:
            i, j = self.index(n, "line a"), self.index(n, "line b")
            self.note(f"lines: swap lines {i + 1} and {j + 1} of {n}")
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "insert_line":
            i = self.index(n + 1, "line")
            new = self.pick(extra, "new line")
            self.note(f"lines: insert {_short(new)} before line {i + 1} of {n}")
            lines.insert(i, new.encode())
        elif op == "join_lines" and n >= 2:
            i = self.index(n - 1, "line")
            self.note(f"lines: join lines {i + 1} and {i + 2} of {n}")
            lines[i : i + 2] = [lines[i] + b" " + lines[i + 1]]
        return lines

    def _jsonl(self, ops) -> bytes:
        raw = self.seed.data
        struct = [o for o in ops if STAGE[o] == 1]
        if struct:
            lines = raw.rstrip(b"\n").split(b"\n")
            for op in struct:
                if op in LINE_OPS:
                    lines = self._line_op(op, lines, JSONL_LINES)
                elif lines:
                    i = self.index(len(lines), "line")
                    self.note(f"line {i + 1} of {len(lines)}:")
                    try:
                        doc = json.loads(lines[i], object_pairs_hook=Pairs)
                    except (ValueError, RecursionError):
                        self.note("(not JSON any more, left alone)")
                        continue
                    lines[i] = dumps(getattr(self, "j_" + op)(doc)).encode()
            raw = b"\n".join(lines) + b"\n"
        for op in ops:
            if op == "number":
                raw = self.t_number(raw)
            elif op == "encoding":
                raw = self.j_encoding(raw)
        return raw

    # ---------------------------------------------------------------- meshes
    def _mesh(self, ops) -> bytes:
        raw = self.seed.data
        binary = self.seed.kind == "binary"
        for op in ops:
            if op in LINE_OPS:
                lines = raw.split(b"\n")
                raw = b"\n".join(self._line_op(op, lines, MESH_LINES))
            elif op == "header_count":
                raw = self.m_header_count(raw)
            elif op in ("ply_format", "ply_type"):
                raw = getattr(self, "m_" + op)(raw)
            elif op == "number" and not binary:
                raw = self.t_number(raw)
            elif op == "encoding":
                how = self.pick(("UTF-16", "UTF-8 with BOM"), "encoding")
                self.note(f"encoding: {how}")
                raw = raw.decode("latin-1").encode("utf-16") if how == "UTF-16" else b"\xef\xbb\xbf" + raw
        return raw

    def _count(self, n: int) -> int | str:
        c = self.pick(COUNTS, "count")
        return n + 1 if c == "n+1" else n - 1 if c == "n-1" else c

    def m_header_count(self, raw: bytes) -> bytes:
        name = self.seed.filename
        if name.endswith(".stl") and self.seed.kind == "binary":
            n = int.from_bytes(raw[80:84], "little")
            c = self._count(n)
            try:
                v = int(c) % (1 << 32)
            except ValueError:
                v = 0xFFFFFFFF
            self.note(f"stl: triangle count {n} -> {v}")
            return raw[:80] + v.to_bytes(4, "little") + raw[84:]
        if name.endswith(".ply"):
            found = list(re.finditer(rb"(?m)^element (\w+) (\d+)", raw))
        elif name.endswith(".off"):
            found = list(re.finditer(rb"(\d+)", raw[: raw.find(b"\n", raw.find(b"\n") + 1)]))
        else:
            found = []
        if not found:
            self.note("header count: no header counts in this format")
            return raw
        m = found[self.index(len(found), "count")]
        g = m.lastindex
        n = int(m.group(g))
        c = self._count(n)
        self.note(f"header: count {m.group().decode()!r} -> {c}")
        return raw[: m.start(g)] + str(c).encode() + raw[m.end(g) :]

    def m_ply_format(self, raw: bytes) -> bytes:
        m = re.search(rb"(?m)^format (\S+)", raw)
        if not raw.startswith(b"ply") or not m:
            self.note("ply format: not a PLY file")
            return raw
        new = self.pick(("ascii", "binary_little_endian", "binary_big_endian", "binary", ""), "format")
        self.note(f"ply: format {m.group(1).decode()} -> {new!r}")
        return raw[: m.start(1)] + new.encode() + raw[m.end(1) :]

    def m_ply_type(self, raw: bytes) -> bytes:
        found = list(re.finditer(rb"(?m)^property (?:list (\w+) )?(\w+)", raw))
        if not raw.startswith(b"ply") or not found:
            self.note("ply type: not a PLY file")
            return raw
        m = found[self.index(len(found), "property")]
        g = self.pick(tuple(i for i in (1, 2) if m.group(i)), "which type")
        new = self.pick(PLY_TYPES, "type")
        self.note(f"ply: {m.group().decode()!r} type {m.group(g).decode()} -> {new}")
        return raw[: m.start(g)] + new.encode() + raw[m.end(g) :]


def _xml_escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _zip_entries(entries, compression) -> bytes:
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "Duplicate name" is the point
        with zipfile.ZipFile(buf, "w") as z:
            for name, data in entries:
                info = zipfile.ZipInfo(name or "_", date_time=(2020, 1, 1, 0, 0, 0))
                info.compress_type = compression
                z.writestr(info, data)
    return buf.getvalue()


def mutate(data, seed: Seed) -> Mutant:
    """Draw (through hypothesis ``data``) and apply 1-3 mutations of ``seed``."""
    return _Mutator(data, seed).run()
