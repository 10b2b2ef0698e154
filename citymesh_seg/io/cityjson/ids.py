"""Building ids made unique over one streamed output, one building at a time.

The incremental form of ``io.results.unique_ids`` (same rule, same warning) for
``CityJSONStream``, which sees the buildings of a run in several ``write()`` calls:
the first occurrence of ``(source file, id)`` keeps its id, a later one becomes
``<id>_2``, ``<id>_3``, ... (the original in ``attributes["source_id"]``). A part's
``parent`` follows the copy it belongs to: the k-th occurrence of a part hangs
under the k-th occurrence of its parent written before it (the last one when there
are fewer); a parent that is no mesh (yet) gets one id per copy of its parts, taken
when the part comes. ``children`` are resolved to the copies known at that point;
the writer keeps only the children that name the object as parent (the rest are
found when they are written, see ``stream``).

Only ids are kept: O(number of buildings) small strings.

Difference to the one-shot rule: there a parent mesh that comes *after* its parts
in the run still claims its plain id first; here the parts came first, so their
parent was taken as a parent without geometry, and the later mesh of that id gets
``<id>_2``. The readers yield a parent before its parts.
"""

from __future__ import annotations

import logging

from ..results import IdClaims, warn_renamed, with_mesh

log = logging.getLogger(__package__)


class RunIds:
    """The ids of one output so far; ``take(item)`` returns the item with its ids made unique."""

    def __init__(self):
        self.ids = IdClaims()
        self.used, self.claims = self.ids.used, self.ids.claims
        self._claim, self._resolve = self.ids.claim, self.ids.resolve
        self.meshes: set = set()  # (source, original id) of the meshes taken
        self.renamed = 0
        self.first_renamed = None

    def take(self, item):
        """``item`` (BuildingMesh / Segmentation) with its id, ``parent`` and ``children`` resolved."""
        m = getattr(item, "mesh", item)
        src = m.attributes.get("source_path")
        key = (src, str(m.id))
        k = len(self.claims.get(key, ()))
        new = self._claim(key)
        self.meshes.add(key)
        parent = m.attributes.get("parent")
        if parent is not None:
            pkey = (src, str(parent))
            while pkey not in self.meshes and len(self.claims.get(pkey, ())) <= k:
                self._claim(pkey)  # a parent that is no mesh: one id per copy of its parts
        attrs = None
        if new != m.id:
            self.renamed += 1
            self.first_renamed = self.first_renamed or m.id
            attrs = dict(m.attributes, source_id=m.id)
        if parent is not None and self._resolve(src, parent, k) != parent:
            attrs = dict(attrs or m.attributes, parent=self._resolve(src, parent, k))
        kids = m.attributes.get("children")
        if kids:
            ch = [self._resolve(src, c, k) for c in kids]
            if ch != list(kids):
                attrs = dict(attrs or m.attributes, children=ch)
        if attrs is None:
            return item
        return with_mesh(item, m.replace(id=new, attributes=attrs))

    def warn(self) -> None:
        """The one warning per output of ``io.results.unique_ids``, when ids were renamed."""
        warn_renamed(log, self.renamed, self.first_renamed)
