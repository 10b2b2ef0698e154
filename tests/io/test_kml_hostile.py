"""KML / KMZ hostile input: zip bombs, links that leave the input's folder, the network.

Before issue 11 a 2 MB KMZ whose .dae expands to 2 GiB took 4.3 GB of memory (the
member was read whole), and a ``<Link><href>`` was resolved to any local file
(``..``, absolute paths, symbolic links), with an error that told whether it existed.
"""

from __future__ import annotations

import bz2
import os
import struct
import sys
import zipfile
from pathlib import Path

import pytest

from citymesh_seg.errors import InputError
from citymesh_seg.io import kml as kml_mod
from citymesh_seg.io import open_stream, read

from ..support import audited_read, read_limited

KML_NS = "http://www.opengis.net/kml/2.2"


def model_kml(*hrefs, network=()) -> str:
    """A KML with one Placemark/Model per href (all at one place) and one NetworkLink per ``network`` href."""
    pms = "".join(
        f'<Placemark id="m{i}"><Model><altitudeMode>relativeToGround</altitudeMode>'
        f"<Location><longitude>8.4</longitude><latitude>49.0</latitude><altitude>0</altitude></Location>"
        f"<Link><href>{h}</href></Link></Model></Placemark>"
        for i, h in enumerate(hrefs)
    )
    nls = "".join(f"<NetworkLink><Link><href>{h}</href></Link></NetworkLink>" for h in network)
    return f'<kml xmlns="{KML_NS}"><Document>{pms}{nls}</Document></kml>'


@pytest.fixture
def box_dae(data_dir) -> bytes:
    """A small real COLLADA model (gazebo house_1.dae)."""
    return (data_dir / "collada/gazebo/house_1.dae").read_bytes()


@pytest.fixture
def tree(in_and_out, box_dae):
    """tmp/in (the input's folder, with in.dae) and tmp/out (outside it, with secret.dae and other.kml)."""
    inside, outside = in_and_out
    (inside / "in.dae").write_bytes(box_dae)
    (outside / "secret.dae").write_bytes(box_dae)
    (outside / "other.kml").write_text(model_kml("secret.dae"))
    return inside, outside


def refusal(path, **options) -> str:
    """The message of the InputError reading ``path`` raises (no building may come out first)."""
    out = []
    with pytest.raises(InputError) as exc:
        for m in read(path, **options):
            out.append(m)
    assert out == []
    return str(exc.value)


# ----------------------------------------------------------------- confinement
def outside_hrefs(outside: Path) -> dict:
    """name -> href that leaves tmp/in; the *_x ones name files that do not exist."""
    return {
        "dotdot": "../out/secret.dae",
        "dotdot_x": "../out/nothing.dae",
        "abs": str(outside / "secret.dae"),
        "abs_x": str(outside / "nothing.dae"),
        "file_url": (outside / "secret.dae").as_uri(),
        "file_url_x": (outside / "nothing.dae").as_uri(),
        "backslash": "..\\out\\secret.dae",
        "percent": "%2e%2e/out/secret.dae",
        "deep": "sub/../../out/secret.dae",
        "shadow": "/etc/shadow",
        "environ": "/proc/self/environ",
        "passwd_x": "/etc/no-such-passwd",
        "drive": "C:/Windows/win.ini",
    }


def test_model_hrefs_outside_the_folder_are_refused_with_one_message(tree):
    inside, outside = tree
    messages = {}
    for name, href in outside_hrefs(outside).items():
        p = inside / f"{name}.kml"
        p.write_text(model_kml("in.dae", href))
        for missing in ("raise", "skip"):  # refusals do not depend on missing=
            msg = refusal(p, missing=missing)
            assert f"{p}: <Model> of Placemark m1" in msg and "is outside the folder" in msg
            messages[name, missing] = msg.replace(repr(href), "HREF").replace(str(p), "KML")
    # the same text for existing and missing targets, for /etc/shadow and for /proc/self/environ
    assert len(set(messages.values())) == 1, set(messages.values())
    assert str(inside.resolve()) in next(iter(messages.values()))


def test_network_link_outside_the_folder_is_refused_with_one_message(tree):
    inside, outside = tree
    texts = set()
    for href in ("../out/other.kml", "../out/nothing.kml", str(outside / "other.kml"), "/etc/passwd"):
        p = inside / "nl.kml"
        p.write_text(model_kml("in.dae", network=[href]))
        msg = refusal(p)
        assert "<NetworkLink> href" in msg and "is outside the folder" in msg
        texts.add(msg.replace(repr(href), "HREF"))
    assert len(texts) == 1
    # not followed at all: the file reads when links are not followed
    assert len(list(read(inside / "nl.kml", follow_network_links=False))) == 1


@pytest.mark.parametrize(
    "href, what",
    [
        ("http://example.invalid/m.dae", "a http: address"),
        ("https://example.invalid/m.dae", "a https: address"),
        ("ftp://example.invalid/m.dae", "a ftp: address"),
        ("HTTP://example.invalid/m.dae", "a http: address"),
        ("file://fileserver/share/m.dae", "a file on the host 'fileserver'"),
    ],
)
def test_web_hrefs_are_refused_never_fetched(tree, href, what):
    inside, _ = tree
    for kind, text in (("<Model>", model_kml("in.dae", href)), ("<NetworkLink>", model_kml("in.dae", network=[href]))):
        p = inside / "web.kml"
        p.write_text(text)
        msg = refusal(p, missing="skip")
        assert f"{kind} href {href!r} is {what}: nothing is fetched from the network" in msg
        assert ("follow_network_links=False" in msg) == (kind == "<NetworkLink>")


def test_symlinks_leaving_the_folder_count_as_outside(tree, box_dae):
    inside, outside = tree
    os.symlink(outside / "secret.dae", inside / "link.dae")  # file link to outside
    os.symlink(outside, inside / "sub")  # folder link to outside
    os.symlink(outside / "nothing.dae", inside / "dangling.dae")  # link to a missing file outside
    os.symlink(outside / "other.kml", inside / "other.kml")  # a NetworkLink target
    (inside / "mine").mkdir()
    (inside / "mine" / "real.dae").write_bytes(box_dae)
    os.symlink(inside / "mine" / "real.dae", inside / "alias.dae")  # a link that stays inside: fine
    texts = set()
    for href in ("link.dae", "sub/secret.dae", "dangling.dae", "sub/nothing.dae"):
        p = inside / "ln.kml"
        p.write_text(model_kml(href))
        msg = refusal(p)
        assert "is outside the folder" in msg
        texts.add(msg.replace(repr(href), "HREF"))
    assert len(texts) == 1
    p.write_text(model_kml("in.dae", network=["other.kml"]))
    assert "<NetworkLink> href 'other.kml' is outside the folder" in refusal(p)
    p.write_text(model_kml("alias.dae", "mine/real.dae"))
    a, b = list(read(p))
    assert a.n_faces == b.n_faces > 0


def test_missing_inside_is_still_skipped(tree):
    inside, _ = tree
    p = inside / "some.kml"
    p.write_text(model_kml("in.dae", "geometry/absent.dae", "in.dae"))
    with pytest.raises(InputError, match=r"1 of 3 models .* missing.*'geometry/absent.dae'"):
        list(read(p))
    s = open_stream(p, missing="skip")
    assert [m.id for m in s] == ["m0", "m2"] and s.meta["missing"] == ["geometry/absent.dae"]


def test_link_root_widens_the_folder(tree):
    inside, outside = tree
    p = inside / "up.kml"
    p.write_text(model_kml("../out/secret.dae"))
    assert "is outside the folder" in refusal(p)
    (m,) = list(read(p, link_root=inside.parent))
    assert m.attributes["dae"] == str(outside / "secret.dae")
    # a wider folder still has an edge
    p.write_text(model_kml("../../secret.dae"))
    msg = refusal(p, link_root=inside.parent)
    assert f"is outside the folder {inside.parent.resolve()}:" in msg
    with pytest.raises(ValueError, match="link_root"):
        list(read(p, link_root=inside / "no-such-folder"))


def test_kmz_links_stay_in_the_archive_or_its_folder(tree, box_dae):
    inside, outside = tree
    (inside / "beside.dae").write_bytes(box_dae)

    def kmz(*hrefs):
        p = inside / "t.kmz"
        with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("doc.kml", model_kml(*hrefs))
            z.writestr("models/m.dae", box_dae)
        return p

    # a member, an archive-rooted member, a file beside the archive: all read
    s = open_stream(kmz("models/m.dae", "/models/m.dae", "beside.dae"))
    ms = list(s)
    assert [m.attributes["dae"] for m in ms] == [f"{inside / 't.kmz'}!models/m.dae"] * 2 + [str(inside / "beside.dae")]
    texts = set()
    for href in (
        "../out/secret.dae",
        "../out/nothing.dae",
        str(outside / "secret.dae"),
        "/etc/shadow",
        "models/../../out/secret.dae",
        (outside / "secret.dae").as_uri(),
    ):
        msg = refusal(kmz("models/m.dae", href))
        assert msg.startswith(f"{inside / 't.kmz'}!doc.kml: <Model> of Placemark m1") and "outside the folder" in msg
        texts.add(msg.replace(repr(href), "HREF"))
    assert len(texts) == 1


def test_refused_targets_are_never_opened(tree):
    """In a child process an audit hook fails on any open() of tmp/out and on any socket."""
    inside, outside = tree
    cases = [
        model_kml("in.dae", "../out/secret.dae"),
        model_kml("in.dae", str(outside / "secret.dae")),
        model_kml("in.dae", network=["../out/other.kml"]),
        model_kml("in.dae", "http://127.0.0.1:9/m.dae"),
        model_kml("in.dae", network=["https://127.0.0.1:9/x.kml"]),
    ]
    os.symlink(outside / "secret.dae", inside / "link.dae")
    cases.append(model_kml("in.dae", "link.dae"))
    for i, text in enumerate(cases):
        p = inside / f"a{i}.kml"
        p.write_text(text)
        log = audited_read(p, outside, missing="skip")
        assert log["opened"] == [] and log["network"] == [], log
        assert log["result"].startswith("package error: ") and (
            "outside the folder" in log["result"] or "nothing is fetched" in log["result"]
        ), log
    # control: the hook does see a read of tmp/out when the folder allows it
    (outside / "ok.kml").write_text(model_kml("secret.dae"))
    log = audited_read(outside / "ok.kml", outside / "secret", missing="skip")
    assert log["opened"] == [str(outside / "secret.dae")] and log["result"].startswith("opened")


# ------------------------------------------------------------------ zip bombs
def bomb_kmz(path: Path, n_bytes: int, *, member="bomb.dae", level=9, doc=None) -> Path:
    """A KMZ whose ``member`` is ``n_bytes`` spaces (deflate compresses them ~1000 times)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=level) as z:
        if member != "doc.kml":
            z.writestr("doc.kml", doc or model_kml(member))
        with z.open(member, "w", force_zip64=n_bytes > 2**31) as f:
            chunk = b" " * (1 << 24)
            for k in range(0, n_bytes, len(chunk)):
                f.write(chunk[: n_bytes - k])
    return path


def run_limited(path, extra_mb=800):
    """Read ``path`` in a child whose address space may grow by ``extra_mb`` MB (about 1 GB in all)."""
    return read_limited(path, extra_mb << 20)


def test_kmz_bomb_is_refused_at_the_default_ratio_in_bounded_memory(tmp_path):
    """1.25 GiB of spaces in a 1.3 MB KMZ: refused at 100 x its compressed size, not a MemoryError (was 4.3 GB)."""
    p = bomb_kmz(tmp_path / "bomb.kmz", 5 * 2**28)
    info = zipfile.ZipFile(p).getinfo("bomb.dae")
    assert info.file_size == 5 * 2**28 and info.compress_size < 2 * 2**20
    out = run_limited(p)
    assert out["result"] == "package error", out
    limit_mb = kml_mod.KMZ_MAX_EXPANSION_RATIO * info.compress_size / 2**20
    assert out["message"].startswith(
        f"{p}: KMZ member bomb.dae expands beyond {limit_mb:.0f} MB, "
        f"more than 100 times its {info.compress_size} compressed bytes"
    ), out
    assert "max_member_mb=" in out["message"] and "max_expansion_ratio=" in out["message"]
    # bounded by the cap, not by the member's 1.25 GiB: the chunks read (at most the cap,
    # joined once) plus the imports (~250 MB with Open3D); 4.3 GB before
    assert out["maxrss_mb"] < 3 * limit_mb + 300, out


def test_kmz_member_past_the_absolute_cap(tmp_path):
    p = bomb_kmz(tmp_path / "big.kmz", 3 * 2**20)
    msg = refusal(p, max_member_mb=1, max_expansion_ratio=10**6)
    assert msg.startswith(f"{p}: KMZ member bomb.dae expands beyond 1 MB (")
    # the KML itself is a member too
    p = bomb_kmz(tmp_path / "doc.kmz", 3 * 2**20, member="doc.kml")
    assert refusal(p, max_member_mb=2, max_expansion_ratio=10**6).startswith(
        f"{p}: KMZ member doc.kml expands beyond 2 MB ("
    )
    # the absolute cap applies whatever the ratio allows
    assert kml_mod.KMZ_MAX_MEMBER_MB == 256
    assert refusal(p, max_member_mb=0.5, max_expansion_ratio=10**9).startswith(
        f"{p}: KMZ member doc.kml expands beyond 0.5 MB ("
    )


def test_kmz_member_that_lies_about_its_size(tmp_path):
    """A header that declares 1000 bytes for 64 MB: zipfile stops at the declared size, the CRC tells."""
    p = bomb_kmz(tmp_path / "liar.kmz", 64 * 2**20)
    data = bytearray(p.read_bytes())
    info = zipfile.ZipFile(p).getinfo("bomb.dae")
    for sig, off in ((b"PK\x01\x02", 24), (b"PK\x03\x04", 22)):
        start = 0
        while (i := data.find(sig, start)) >= 0:
            if struct.unpack_from("<I", data, i + off)[0] == info.file_size:
                struct.pack_into("<I", data, i + off, 1000)
            start = i + 4
    p.write_bytes(bytes(data))
    assert zipfile.ZipFile(p).getinfo("bomb.dae").file_size == 1000
    msg = refusal(p, max_member_mb=1, max_expansion_ratio=10**6)
    assert msg.startswith(f"{p}!bomb.dae: cannot be read (Bad CRC-32")


def test_kmz_member_not_deflate_is_refused(tmp_path, box_dae):
    """bzip2 would be decompressed by zipfile without a bound on one read: refused."""
    p = tmp_path / "bz.kmz"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("doc.kml", model_kml("m.dae"))
        z.writestr("m.dae", box_dae, compress_type=zipfile.ZIP_BZIP2)
    assert bz2.decompress(bz2.compress(box_dae)) == box_dae
    assert refusal(p).startswith(f"{p}: KMZ member m.dae is compressed with bzip2 (method 12), not deflate")


def test_kmz_member_corrupt_or_encrypted(tmp_path, box_dae):
    """Flipped bytes in the deflate stream, or an encrypted member: the package's error naming the member."""
    p = tmp_path / "bad.kmz"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("doc.kml", model_kml("m.dae"))
        z.writestr("m.dae", box_dae)
    info = zipfile.ZipFile(p).getinfo("m.dae")
    data = bytearray(p.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    data[start : start + 40] = b"\xff" * 40  # invalid block type
    p.write_bytes(bytes(data))
    assert refusal(p).startswith(f"{p}!m.dae: cannot be read (Error -3 while decompressing data")  # zlib.error
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("doc.kml", model_kml("m.dae"))
        z.writestr("m.dae", box_dae)
    data = bytearray(p.read_bytes())
    for sig, off in ((b"PK\x01\x02", 8), (b"PK\x03\x04", 6)):  # set the "encrypted" flag bit of m.dae
        i = data.rfind(sig)
        struct.pack_into("<H", data, i + off, struct.unpack_from("<H", data, i + off)[0] | 1)
    p.write_bytes(bytes(data))
    assert "encrypted" in refusal(p)


def test_genuine_member_padded_past_the_ratio_reads_with_a_larger_ratio(tmp_path, box_dae):
    """A real model followed by 16 MB of whitespace: refused by default, read with max_expansion_ratio=2000."""
    p = tmp_path / "padded.kmz"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        z.writestr("doc.kml", model_kml("m.dae"))
        z.writestr("m.dae", box_dae + b" " * (16 << 20))
    info = zipfile.ZipFile(p).getinfo("m.dae")
    assert info.file_size > 100 * info.compress_size
    assert "KMZ member m.dae expands beyond" in refusal(p)
    (m,) = list(read(p, max_expansion_ratio=2000))
    (ref,) = list(read(bomb_free(tmp_path, box_dae)))
    assert m.n_faces == ref.n_faces > 0


def bomb_free(tmp_path, box_dae):
    d = tmp_path / "plain"
    d.mkdir()
    (d / "m.dae").write_bytes(box_dae)
    (d / "m.kml").write_text(model_kml("m.dae"))
    return d / "m.kml"


@pytest.mark.parametrize("bad", [0, -1, True, "10", float("nan")])
def test_limit_options_are_checked(tmp_path, bad, box_dae):
    p = bomb_free(tmp_path, box_dae)
    for name in ("max_member_mb", "max_expansion_ratio"):
        with pytest.raises(ValueError, match=name):
            list(read(p, **{name: bad}))


def test_a_long_chain_of_network_links_does_not_recurse(tmp_path, box_dae):
    """3000 KML files each linking the next (beyond Python's recursion limit), a model in the last."""
    (tmp_path / "m.dae").write_bytes(box_dae)
    n = 3000
    assert n > sys.getrecursionlimit()
    for i in range(n - 1):
        (tmp_path / f"k{i}.kml").write_text(model_kml(network=[f"k{i + 1}.kml", "k0.kml"]))
    (tmp_path / f"k{n - 1}.kml").write_text(model_kml("m.dae", network=["k0.kml"]))
    s = open_stream(tmp_path / "k0.kml")
    (m,) = list(s)
    assert s.meta["n_models"] == 1 and m.attributes["kml"] == str(tmp_path / f"k{n - 1}.kml")
