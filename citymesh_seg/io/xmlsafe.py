"""Safe XML input: no external entities, no network, no entity expansion bombs.

Every XML reader of the package opens files through ``open_xml`` and parses with
``PARSER_OPTIONS``: DTDs are not loaded, entities are not resolved, the network is
off. A document that declares entities (``<!ENTITY``, the mechanism of both XXE and
"billion laughs") is refused before parsing starts, in constant time and memory.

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
import re

from lxml import etree

from ..errors import InputError

#: keyword arguments for ``lxml.etree.iterparse`` / ``XMLParser``
PARSER_OPTIONS = dict(resolve_entities=False, no_network=True, load_dtd=False,
                      huge_tree=False, remove_comments=True, remove_pis=True)
#: the same with lxml's recovering parser, for readers that use ``XMLErrors``
RECOVER_OPTIONS = dict(PARSER_OPTIONS, recover=True)

_PREFIX = re.compile(r"Namespace prefix (\S+)")


def not_well_formed(path, message: str, line) -> InputError:
    """The InputError of a file that is not well-formed XML."""
    return InputError(path, f"not well-formed XML: {message.strip()}", where=f"line {line}",
                      fix="the file may be truncated or not XML")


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
            self._log.warning("%s: line %d: %s (%s); read with the recovering XML parser: elements "
                              "and attributes with an undeclared prefix have no namespace and are ignored",
                              self.path, first_ns.line, what, first_ns.message.strip())

_PROLOG_BYTES = 1 << 20
_ENTITY = re.compile(rb"<!ENTITY", re.IGNORECASE)
_ROOT_START = re.compile(rb"<[A-Za-z_]")


def check_prolog(head: bytes, path) -> None:
    """Refuse entity declarations in the prolog (bytes before the root element)."""
    m = _ROOT_START.search(head)
    prolog = head if m is None else head[: m.start()]
    if _ENTITY.search(prolog):
        raise InputError(path, "the XML declares entities (<!ENTITY ...>), which are refused "
                         "(XXE / entity-expansion protection)", where="DOCTYPE",
                         fix="remove the DOCTYPE internal subset")


def open_xml(path):
    """Binary file object of an XML file (``.gz`` decompressed), prolog checked.

    The caller closes it. Raises InputError for entity declarations or a broken
    gzip stream.
    """
    p = str(path)
    raw = open(p, "rb")
    try:
        magic = raw.read(2)
        raw.seek(0)
        f = gzip.GzipFile(fileobj=raw) if magic == b"\x1f\x8b" else raw
        head = f.read(_PROLOG_BYTES)
    except (OSError, EOFError) as exc:
        raw.close()
        raise InputError(p, f"cannot decompress ({exc})", fix="check that the .gz file is complete") from None
    check_prolog(head, p)
    if f is raw:
        raw.seek(0)
        return raw
    raw.seek(0)
    return _Closing(gzip.GzipFile(fileobj=raw), raw)


class _Closing(io.RawIOBase):
    """A gzip stream that closes its underlying file too."""

    def __init__(self, gz, raw):
        self._gz, self._raw = gz, raw

    def readable(self):
        return True

    def read(self, n=-1):
        return self._gz.read(n)

    def readinto(self, b):
        data = self._gz.read(len(b))
        b[: len(data)] = data
        return len(data)

    def close(self):
        self._gz.close()
        self._raw.close()
        super().close()
