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
        self._last: dict = {}  # base id -> its last suffix taken (the ones below are all used)

    def reserve(self, *ids) -> None:
        """Mark ids (already valid) as used."""
        self.used.update(ids)

    def take(self, s) -> str:
        """``xml_id(s)``, or with the first suffix ``_2``, ``_3``, ... that is not used yet; now used.

        The suffixes below the last one taken for the same id are used already and are
        not tried again, so n copies of one id cost n steps, not n² / 2."""
        base = xml_id(s)
        n = self._last.get(base, 1)
        t = base if n == 1 else f"{base}_{n}"
        while t in self.used:
            n += 1
            t = f"{base}_{n}"
        self.used.add(t)
        if n > 1:
            self._last[base] = n
        return t
