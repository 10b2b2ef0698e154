"""Valid, unique XML ids (xs:ID / NCName) for the documents the writers produce.

One rule for every writer (CityGML ``gml:id``, COLLADA ``id``): characters other
than ASCII letters, digits, ``_ - .`` become ``_``; ``id_`` is put before an id
that does not start with a letter or ``_`` (an empty one becomes ``id_``). Ids
must be unique in a document, and two different inputs can give the same id
(``"a b"`` and ``"a_b"``, a building given twice): ``XmlIds.take`` gives a later
one the suffix ``_2``, ``_3``, ... as ``io.results.unique_ids`` does for building ids.
"""

from __future__ import annotations

import re

_NOT_NAME = re.compile(r"[^A-Za-z0-9_.\-]")
_NAME_START = re.compile(r"[A-Za-z_]")


def xml_id(s) -> str:
    """A valid xs:ID / NCName from any value (``str(s)``; see the module docstring); not made unique."""
    t = _NOT_NAME.sub("_", str(s))
    return t if _NAME_START.match(t) else "id_" + t


class XmlIds:
    """The ids of one document: ``take`` makes each new one valid and unique.

    ``reserved``: ids the document uses for itself (taken ones avoid them).
    """

    def __init__(self, reserved=()):
        self.used: set = set(reserved)

    def reserve(self, *ids) -> None:
        """Mark ids (already valid) as used."""
        self.used.update(ids)

    def take(self, s) -> str:
        """``xml_id(s)``, or with the first suffix ``_2``, ``_3``, ... that is not used yet; now used."""
        base = xml_id(s)
        t, n = base, 1
        while t in self.used:
            n += 1
            t = f"{base}_{n}"
        self.used.add(t)
        return t
