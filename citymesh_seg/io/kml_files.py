"""KML / KMZ linked files: which hrefs are read (confinement) and how KMZ members are read (limits).

Linked files (confinement)
--------------------------
The ``<Link><href>`` (or ``<Url>``) of a ``<Model>`` or ``<NetworkLink>`` is read only
when it names a file inside the input's folder (the folder of the .kml / .kmz
given; ``link_root=`` names another folder) or a member of a KMZ archive. In a
KMZ, a relative href names a member, else a file relative to the archive's
folder; an href starting with ``/`` names the member of that name, else a disk
path. The check is on the real path (``os.path.realpath``: a symbolic link in the
folder that points outside counts as outside), so ``..``, absolute paths
(``/etc/shadow``, ``/proc/self/environ``, ``file:///...``) and such links are
refused with one InputError, "href ... is outside the folder ...", that is the
same whether the target exists or not, before anything is read. Nothing is ever
fetched from the network: an href with a scheme other than ``file:`` (``http:``,
``https:``, ``ftp:``, ...) or a ``file:`` URL with a host is refused ("nothing is
fetched from the network"). Refusals do not depend on ``missing``.

Limits
------
KMZ members are decompressed in 1 MB chunks (never read whole first) and refused
with InputError "KMZ member X expands beyond N MB" once they pass the smaller of

* ``KMZ_MAX_MEMBER_MB`` = 256 MB (option ``max_member_mb``), and
* ``KMZ_MAX_EXPANSION_RATIO`` = 100 times the member's compressed size (option
  ``max_expansion_ratio``; real KML / COLLADA compress 3-20 times, a zip bomb
  about 1000 times); members up to ``KMZ_RATIO_FREE_MB`` = 1 MB are never
  refused for their ratio.

A size declared in the archive beyond the limit is refused before
decompressing. Only stored and deflate members are read (bzip2 / LZMA members,
which zipfile would decompress without a bound, are refused); a corrupt or
encrypted member is an InputError "cannot be read". Files on disk are read as
they are (their size is their real content).
"""

from __future__ import annotations

import io
import os
import posixpath
import re
import zipfile
import zlib
from dataclasses import dataclass
from urllib.parse import unquote, urlsplit

from ..errors import InputError

# ------------------------------------------------------------------- limits
#: absolute cap, in MB (2**20 bytes), on the expanded size of one KMZ member (the
#: KML or a .dae); reader option ``max_member_mb``
KMZ_MAX_MEMBER_MB = 256
#: cap on a KMZ member's expanded size as a multiple of its compressed size (real
#: KML and COLLADA compress 3-20 times; a zip bomb about 1000 times); reader option
#: ``max_expansion_ratio``. Members up to ``KMZ_RATIO_FREE_MB`` are never refused
#: for their ratio.
KMZ_MAX_EXPANSION_RATIO = 100
#: expanded size (MB) below which the expansion ratio is not checked
KMZ_RATIO_FREE_MB = 1
_MB = 1 << 20
_CHUNK = 1 << 20  # bytes decompressed per step
_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]+):")
_DRIVE = re.compile(r"^[A-Za-z]:/")
_METHODS = {zipfile.ZIP_BZIP2: "bzip2", zipfile.ZIP_LZMA: "LZMA", 9: "deflate64"}


# ---------------------------------------------------------------- locations
@dataclass(frozen=True)
class _Loc:
    """A file: on disk (``zip`` None, ``path`` absolute) or a member of a KMZ."""

    path: str
    zip: str | None = None

    @property
    def label(self) -> str:
        return f"{self.zip}!{self.path}" if self.zip else self.path

    def dirname(self):
        return posixpath.dirname(self.path) if self.zip else os.path.dirname(self.path)


def _mb(n: int) -> str:
    """``n`` bytes as MB (2**20 bytes) for messages: '256', '1.5'."""
    x = n / _MB
    return f"{x:.0f}" if x >= 10 else f"{x:.3g}"


def _inside(path: str, root: str) -> bool:
    """Whether ``path``, all symbolic links resolved, lies in the folder ``root`` (a real path)."""
    real = os.path.realpath(path)
    return real == root or real.startswith(root.rstrip(os.sep) + os.sep)


class _Files:
    """Reads disk files and KMZ members, keeping opened archives.

    Confinement: ``resolve`` gives only files whose real path (symbolic links
    resolved) is inside ``root``, or members of a KMZ archive that is; any other
    href raises one InputError that does not depend on whether the target exists.
    Archive members are decompressed in chunks, at most ``max_member`` bytes and
    ``max_ratio`` times their compressed size (above ``ratio_free`` bytes).
    """

    def __init__(self, root: str, *, max_member: int, max_ratio: float, ratio_free: int = KMZ_RATIO_FREE_MB * _MB):
        self.root = os.path.realpath(root)
        self.max_member = max_member
        self.max_ratio = max_ratio
        self.ratio_free = ratio_free
        self._zips: dict = {}
        self._names: dict = {}

    def zipfile(self, path) -> zipfile.ZipFile:
        if path not in self._zips:
            try:
                self._zips[path] = zipfile.ZipFile(path)
            except (zipfile.BadZipFile, OSError) as exc:
                raise InputError(
                    path,
                    f"not a readable KMZ (zip) archive ({exc})",
                    fix="a .kmz is a zip file holding doc.kml; check that it is complete",
                ) from None
            self._names[path] = set(self._zips[path].namelist())
        return self._zips[path]

    def names(self, path) -> set:
        """The member names of the archive ``path``."""
        self.zipfile(path)
        return self._names[path]

    def exists(self, loc: _Loc) -> bool:
        if loc.zip:
            return loc.path in self.names(loc.zip)
        return os.path.isfile(loc.path)

    def member_limit(self, archive: str, info: zipfile.ZipInfo) -> tuple:
        """(bytes the member ``info`` of ``archive`` may expand to, compressed bytes it counts from).

        The compressed size is the archive's claim, at most the archive's size.
        """
        compressed = min(info.compress_size, os.path.getsize(archive))
        by_ratio = max(self.max_ratio * compressed, self.ratio_free)
        return int(min(self.max_member, by_ratio)), compressed

    def _read_member(self, loc: _Loc) -> bytes:
        """A KMZ member's bytes, decompressed in chunks and refused past its limit."""
        z = self.zipfile(loc.zip)
        info = z.getinfo(loc.path)
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            method = _METHODS.get(info.compress_type, "an unknown method")
            raise InputError(
                loc.zip,
                f"KMZ member {loc.path} is compressed with {method} (method {info.compress_type}), not deflate",
                fix="KMZ archives use deflate (or no) compression; zip it again",
            )
        limit, compressed = self.member_limit(loc.zip, info)
        buf = io.BytesIO()  # (getvalue() hands over its buffer: no second copy)
        n = 0
        if info.file_size <= limit:  # else refused before decompressing anything
            with z.open(info) as f:  # the declared size is only a claim: count what comes out
                while n <= limit:
                    chunk = f.read(_CHUNK)
                    if not chunk:
                        break
                    n += buf.write(chunk)
        if info.file_size > limit or n > limit:
            ratio = (
                ""
                if limit == self.max_member
                else f", more than {self.max_ratio:g} times its {compressed} compressed bytes"
            )
            raise InputError(
                loc.zip,
                f"KMZ member {loc.path} expands beyond {_mb(limit)} MB{ratio}",
                fix="a genuine archive can be read with larger limits: max_member_mb= "
                f"(default {KMZ_MAX_MEMBER_MB}) and max_expansion_ratio= "
                f"(default {KMZ_MAX_EXPANSION_RATIO})",
            )
        return buf.getvalue()

    def read(self, loc: _Loc) -> bytes:
        try:
            if loc.zip:
                return self._read_member(loc)
            with open(loc.path, "rb") as f:
                return f.read()
        except (
            OSError,
            KeyError,
            EOFError,
            zlib.error,
            zipfile.BadZipFile,
            RuntimeError,
            NotImplementedError,
        ) as exc:  # unreadable, corrupt, encrypted
            raise InputError(loc.label, f"cannot be read ({exc})") from None

    def resolve(self, base: _Loc, href: str, element: str, where: str) -> _Loc:
        """The file ``href`` (relative to ``base``'s folder) names, confined to ``root``.

        In a KMZ, a relative href names a member of the archive, else a file
        relative to the archive's folder. Web addresses (any scheme but
        ``file:``), absolute paths, ``..`` and symbolic links that leave ``root``
        raise InputError naming ``base``, ``element`` and ``where``; the message
        is the same whether the target exists or not.
        """
        h = href.strip().replace("\\", "/")
        m = _SCHEME.match(h)
        if m and m.group(1).lower() == "file":
            u = urlsplit(h)
            if u.netloc not in ("", "localhost"):
                self._refuse_web(base, href, element, where, f"a file on the host {u.netloc!r}")
            h = u.path
        elif m:
            self._refuse_web(base, href, element, where, f"a {m.group(1).lower()}: address")
        h = unquote(h)
        absolute = h.startswith("/") or bool(_DRIVE.match(h))
        if base.zip and not absolute:
            member = posixpath.normpath(posixpath.join(base.dirname(), h))
            if not member.startswith("../") and member != ".." and member in self.names(base.zip):
                return _Loc(member, base.zip)
            # KMZ links may leave the archive: relative to the archive's folder
            disk = os.path.normpath(os.path.join(os.path.dirname(base.zip), member))
            if not _inside(disk, self.root):
                self._refuse_outside(base, href, element, where)
            return _Loc(disk) if os.path.isfile(disk) else _Loc(member, base.zip)
        if base.zip and absolute and h[1:] in self.names(base.zip):
            return _Loc(h[1:], base.zip)  # archive-rooted member
        disk = os.path.normpath(h if absolute else os.path.join(base.dirname(), h))
        if (_DRIVE.match(h) and not os.path.isabs(h)) or not _inside(disk, self.root):
            # a Windows drive path names no file here; any other path must stay inside root
            self._refuse_outside(base, href, element, where)
        return _Loc(disk)

    def _refuse_outside(self, base, href, element, where):
        raise InputError(
            base.label,
            f"{element} href {href!r} is outside the folder {self.root}: linked files "
            "are read only from inside the input's folder or its KMZ archive (symbolic links "
            "included), never elsewhere",
            where=where,
            fix="put the file in the input's folder and link it by a relative path, or read "
            "with link_root= a folder that holds both",
        )

    def _refuse_web(self, base, href, element, where, what):
        raise InputError(
            base.label,
            f"{element} href {href!r} is {what}: nothing is fetched from the network",
            where=where,
            fix="download the file into the input's folder and link it by a relative "
            "path" + (", or read with follow_network_links=False" if element == "<NetworkLink>" else ""),
        )

    def close(self):
        for z in self._zips.values():
            z.close()
        self._zips.clear()
        self._names.clear()


def _root_kml(files: _Files, path: str) -> _Loc:
    """The KML to start from: the file itself, or the main .kml of a KMZ."""
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic[:2] != b"PK":
        if path.lower().endswith(".kmz"):
            raise InputError(path, "not a KMZ (zip) archive", fix="a .kmz is a zip file holding doc.kml")
        return _Loc(os.path.abspath(path))
    names = files.zipfile(path).namelist()
    kmls = [n for n in names if n.lower().endswith(".kml")]
    if not kmls:
        raise InputError(path, "the KMZ archive holds no .kml file", fix="a .kmz must contain doc.kml")
    main = "doc.kml" if "doc.kml" in kmls else min(kmls, key=lambda n: (n.count("/"), n))
    return _Loc(main, os.path.abspath(path))
