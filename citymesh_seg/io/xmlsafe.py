"""Safe XML input: no DTDs, no entities, no network, bounded decompression; element names.

Every XML reader of the package opens files through ``open_xml`` and parses with
``PARSER_OPTIONS``: DTDs are not loaded, entities are not resolved, the network is
off. Any document type declaration (``<!DOCTYPE``, with or without an internal
subset of ``<!ENTITY`` declarations: the mechanism of both XXE and "billion
laughs") is refused by ``check_doctype`` as soon as the parser has read it (at the
root element, before any content is used), wherever it is in the bytes and in
any encoding: the check reads the parser's own document info, not the raw bytes.
``huge_tree`` is on so that one coordinate list longer than libxml2's 10 MB text
limit (a polygon of 10^6 vertices) is read, not reported as truncated; with
entities off, what a document can make the parser hold stays bounded by its size.

A gzip-compressed file is decompressed as a stream, and refused once it expands
beyond ``GZIP_MAX_RATIO`` times its compressed size (and at least
``GZIP_MIN_LIMIT`` bytes): real city models compress 5-30 fold, a gzip of
repeated elements a thousand fold.

``_local(tag)`` and ``_ns(element)`` (an element's local name and namespace URI)
are the one copy the CityGML, COLLADA and KML readers use.

Namespace errors only
---------------------
Real producers write files in which one element or attribute uses a namespace
prefix that is never declared (a PLATEAU ADE attribute ``<uro:buildingDetails>``
without ``xmlns:uro``). Such a file is well-formed XML but not namespace-well-formed,
and a strict parser refuses it. A reader that accepts them parses with
``RECOVER_OPTIONS`` (the same options plus lxml's ``recover=True``) and calls
``XMLErrors.check()`` after each top-level element and at the end: namespace errors
give one warning per file (the first one's line and prefix); any other error
(a truncated file, mismatched tags, text that is not XML) raises the usual
InputError "not well-formed XML" with its line. libxml2 reports fatal errors even
after its cap of 100 errors per document, so a broken file cannot hide behind many
namespace errors (and the log a check scans stays small). Recovering from the
start rather than after a strict attempt: libxml2's strict parser reads on past
namespace errors and refuses the file only at its end, so a strict first pass
would parse such a file twice.
"""

from __future__ import annotations

import gzip
import io
import os
import re
import zlib

from lxml import etree

from ..errors import InputError

#: keyword arguments for ``lxml.etree.iterparse`` / ``XMLParser``
PARSER_OPTIONS = dict(
    resolve_entities=False, no_network=True, load_dtd=False, huge_tree=True, remove_comments=True, remove_pis=True
)
#: a gzip stream may expand to this many times its compressed size (``max_gzip_ratio=``)
GZIP_MAX_RATIO = 200
#: ... and always to this many bytes (small files)
GZIP_MIN_LIMIT = 1 << 20
#: the same with lxml's recovering parser, for readers that use ``XMLErrors``
RECOVER_OPTIONS = dict(PARSER_OPTIONS, recover=True)

_PREFIX = re.compile(r"Namespace prefix (\S+)")


def _local(tag) -> str:
    """Local name of an lxml tag (``"{ns}Polygon"`` -> ``"Polygon"``); '' for a comment's or PI's tag."""
    return tag.rpartition("}")[2] if isinstance(tag, str) else ""


def _ns(el) -> str:
    """Namespace URI of an element ('' when it has none, e.g. an undeclared prefix)."""
    tag = el.tag
    return tag[1 : tag.index("}")] if isinstance(tag, str) and tag.startswith("{") else ""


def not_well_formed(path, message: str, line) -> InputError:
    """The InputError of a file that is not well-formed XML."""
    return InputError(
        path,
        f"not well-formed XML: {message.strip()}",
        where=f"line {line}",
        fix="the file may be truncated or not XML",
    )


class XMLErrors:
    """The error log of one ``iterparse`` run with ``RECOVER_OPTIONS``.

    ``check()`` raises InputError (``not_well_formed``) for the first error that is
    not a namespace error, and logs one warning (on ``logger``) for the first
    namespace error of the file. ``first_namespace_error`` is that one as
    ``(line, prefix or None, message)`` once seen.
    """

    def __init__(self, path, ctx, logger):
        self.path = str(path)
        self._ctx = ctx
        self._log = logger
        self.first_namespace_error = None

    def check(self) -> None:
        errors = self._ctx.error_log
        if not len(errors):
            return
        first_ns = None
        for e in errors:
            if e.level < etree.ErrorLevels.ERROR:
                continue
            if e.domain == etree.ErrorDomains.NAMESPACE:
                first_ns = first_ns or e
                continue
            raise not_well_formed(self.path, e.message, e.line)
        if first_ns is not None and self.first_namespace_error is None:
            m = _PREFIX.match(first_ns.message)
            prefix = m.group(1) if m else None
            self.first_namespace_error = (first_ns.line, prefix, first_ns.message.strip())
            what = f"namespace prefix {prefix!r} is not declared" if prefix else "namespace error"
            self._log.warning(
                "%s: line %d: %s (%s); read with the recovering XML parser: elements "
                "and attributes with an undeclared prefix have no namespace and are ignored",
                self.path,
                first_ns.line,
                what,
                first_ns.message.strip(),
            )


_PROLOG_BYTES = 1 << 20
_ENTITY = re.compile(rb"<!ENTITY", re.IGNORECASE)
_ROOT_START = re.compile(rb"<[A-Za-z_]")


def check_prolog(head: bytes, path) -> None:
    """Quick refusal of entity declarations in the first bytes (readers that parse a
    whole document also call ``check_doctype`` on the result, which is the real check)."""
    m = _ROOT_START.search(head)
    prolog = head if m is None else head[: m.start()]
    if _ENTITY.search(prolog):
        raise _doctype_error(path)


def _doctype_error(path) -> InputError:
    return InputError(
        path,
        "the XML has a document type declaration (<!DOCTYPE ...>: a DTD, or entities "
        "declared), which is refused (XXE / entity-expansion protection)",
        where="DOCTYPE",
        fix="remove the DOCTYPE; city models do not need one",
    )


def is_entity_error(message: str) -> bool:
    """True for a libxml2 error about entities (declarations, references, amplification)."""
    return "entity" in message.lower()


def doctype_error(path) -> InputError:
    """The InputError of a document with a DOCTYPE / entities."""
    return _doctype_error(path)


def check_doctype(el, path) -> None:
    """Refuse a document whose parser saw a DOCTYPE (internal subset or external DTD).

    ``el``: any element of the parsed (or being parsed) document, e.g. the root at
    iterparse's first "start" event.
    """
    info = el.getroottree().docinfo
    if info.internalDTD is not None or info.doctype or info.system_url or info.public_id:
        raise _doctype_error(path)


def open_xml(path, max_gzip_ratio: float | None = None):
    """Binary file object of an XML file (``.gz`` decompressed as a stream, bounded).

    The caller closes it. Raises InputError for a broken gzip stream, and while
    reading for one that expands beyond ``max_gzip_ratio`` (default
    ``GZIP_MAX_RATIO``) times the compressed size.
    """
    p = str(path)
    raw = open(p, "rb")
    try:
        magic = raw.read(2)
        raw.seek(0)
        if magic != b"\x1f\x8b":
            check_prolog(raw.read(_PROLOG_BYTES), p)  # the quick refusal; check_doctype is the rule
            raw.seek(0)
            return raw
        ratio = GZIP_MAX_RATIO if max_gzip_ratio is None else float(max_gzip_ratio)
        limit = max(int(ratio * max(os.path.getsize(p), 1)), GZIP_MIN_LIMIT)
        f = _Closing(gzip.GzipFile(fileobj=raw), raw, p, limit, ratio)
        check_prolog(f.peek_head(_PROLOG_BYTES), p)
        return f
    except (OSError, EOFError, zlib.error) as exc:
        raw.close()
        raise InputError(p, f"cannot decompress ({exc})", fix="check that the .gz file is complete") from None
    except InputError:
        raw.close()
        raise


class _Closing(io.RawIOBase):
    """A gzip stream that closes its underlying file too and stops past ``limit`` bytes."""

    def __init__(self, gz, raw, path, limit, ratio):
        self._gz, self._raw = gz, raw
        self._path, self._limit, self._ratio = path, limit, ratio
        self._n = 0

    def readable(self):
        return True

    def consumed(self) -> int:
        """Compressed bytes read so far (progress through the file on disk)."""
        return self._raw.tell()

    def peek_head(self, n) -> bytes:
        """The first ``n`` decompressed bytes; reading then starts again at 0."""
        head = self._gz.read(n)
        self._gz.seek(0)
        return head

    def _count(self, k):
        self._n += k
        if self._n > self._limit:
            raise InputError(
                self._path,
                f"the gzip stream expands beyond {self._limit >> 20} MB ({self._ratio:g} times its compressed size)",
                fix="a city model compresses 5-30 fold; if this one is real, raise the "
                "limit with max_gzip_ratio= or decompress it first",
            )

    def read(self, n=-1):
        try:
            data = self._gz.read(n)
        except (OSError, EOFError, zlib.error) as exc:
            raise InputError(
                self._path, f"cannot decompress ({exc})", fix="check that the .gz file is complete"
            ) from None
        self._count(len(data))
        return data

    def readinto(self, b):
        data = self.read(len(b))
        b[: len(data)] = data
        return len(data)

    def close(self):
        self._gz.close()
        self._raw.close()
        super().close()
