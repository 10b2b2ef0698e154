"""COLLADA external references: the reader opens no file but the .dae it is given.

Images (``<init_from>`` of ``<library_images>`` and of effects) are never read:
pycollada gets only ``<asset>`` and the geometry library, from memory. Scene and
mesh urls must be local ``#id`` references. These tests guard that (they passed
before issue 11 too: nothing needed to change in the COLLADA reader) with an
audit hook that fails on any open() of the folder the hrefs point at.
"""

from __future__ import annotations

import zipfile

import pytest

from citymesh_seg.errors import InputError
from citymesh_seg.io import read
from tests.io.test_collada import NS15, dae, house

from ..support import audited_read


def image_libs(*hrefs, ns15=False) -> str:
    """``<library_images>`` and an effect that use each href as a texture."""
    init = (lambda h: f"<init_from><ref>{h}</ref></init_from>") if ns15 else (lambda h: f"<init_from>{h}</init_from>")
    images = "".join(f'<image id="img{i}" name="img{i}">{init(h)}</image>' for i, h in enumerate(hrefs))
    effect = (
        '<library_effects><effect id="fx"><profile_COMMON>'
        '<newparam sid="surf"><surface type="2D"><init_from>img0</init_from></surface></newparam>'
        '<newparam sid="samp"><sampler2D><source>surf</source></sampler2D></newparam>'
        '<technique sid="t"><lambert><diffuse><texture texture="samp" texcoord="UV"/></diffuse></lambert>'
        "</technique></profile_COMMON></effect></library_effects>"
        '<library_materials><material id="RoofSurface" name="RoofSurface">'
        '<instance_effect url="#fx"/></material></library_materials>'
    )
    return f"<library_images>{''.join(images)}</library_images>{effect}"


@pytest.fixture
def tree(in_and_out):
    """tmp/in (the input's folder) and tmp/out (outside it, with secret.jpg)."""
    inside, outside = in_and_out
    (outside / "secret.jpg").write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    return inside, outside


@pytest.mark.parametrize("ns15", [False, True], ids=["1.4.1", "1.5"])
def test_image_init_from_is_never_opened(tree, ns15):
    inside, outside = tree
    hrefs = [
        "../out/secret.jpg",
        str(outside / "secret.jpg"),
        (outside / "secret.jpg").as_uri(),
        "../../../../../../etc/shadow",
        "http://127.0.0.1:9/t.jpg",
    ]
    p, polys = house()
    kw = dict(ns=NS15, version="1.5.0") if ns15 else {}
    text = dae(p, polys, extra_libs=image_libs(*hrefs, ns15=ns15), **kw)
    path = inside / "textured.dae"
    path.write_text(text)
    (m,) = list(read(path))  # in process: reads, the textures do not matter
    n_faces = m.n_faces
    assert n_faces > 0
    log = audited_read(path, outside, under=inside.parent)
    assert log["opened"] == [] and log["network"] == [], log
    assert log["result"] == "read" and log["faces"] == n_faces, log
    assert log["under"] == [str(path)]  # the .dae and nothing else of the tree


def test_kmz_member_textures_are_never_opened(tree):
    """A .dae inside a KMZ whose image points out of the archive and its folder."""
    inside, outside = tree
    p, polys = house()
    kmz = inside / "t.kmz"
    with zipfile.ZipFile(kmz, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(
            "doc.kml",
            '<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><Model>'
            "<Location><longitude>8.4</longitude><latitude>49</latitude></Location>"
            "<Link><href>models/m.dae</href></Link></Model></Placemark></kml>",
        )
        z.writestr(
            "models/m.dae", dae(p, polys, extra_libs=image_libs("../../out/secret.jpg", str(outside / "secret.jpg")))
        )
    log = audited_read(kmz, outside, under=inside.parent)
    assert log["opened"] == [] and set(log["under"]) == {str(kmz)}, log  # (its magic, then the archive)
    assert log["result"] == "read" and log["faces"] > 0, log


@pytest.mark.parametrize(
    "what, old, new",
    [
        ("<instance_geometry>", 'url="#g"', 'url="{ref}#g"'),
        ("<instance_visual_scene>", 'url="#s"', 'url="{ref}#s"'),
        ("<instance_node>", '<instance_geometry url="#g"/>', '<instance_node url="{ref}#n"/>'),
    ],
)
def test_scene_urls_to_other_files_are_refused_unread(tree, what, old, new):
    """Whether the other file exists or not, the same message; the file is not opened."""
    inside, outside = tree
    p, polys = house()
    (outside / "other.dae").write_text(dae(p, polys))
    texts = set()
    for ref in (
        "../out/other.dae",
        "../out/nothing.dae",
        str(outside / "other.dae"),
        (outside / "other.dae").as_uri(),
        "http://127.0.0.1:9/x.dae",
    ):
        path = inside / "ext.dae"
        text = dae(p, polys)
        assert old in text
        path.write_text(text.replace(old, new.format(ref=ref), 1))
        with pytest.raises(InputError) as exc:
            list(read(path))
        msg = str(exc.value)
        assert f"{what} url" in msg and "is not a local '#id' reference" in msg, msg
        texts.add(msg.replace(ref, "REF"))
        log = audited_read(path, outside, under=inside.parent)
        assert log["opened"] == [] and log["network"] == [] and log["result"].startswith("package error"), log
    assert len(texts) == 1, texts


def test_mesh_input_source_in_another_file_is_refused(tree):
    inside, outside = tree
    p, polys = house()
    (outside / "other.dae").write_text(dae(p, polys))
    texts = set()
    for ref in ("../out/other.dae#g-p", "../out/nothing.dae#g-p"):
        path = inside / "src.dae"
        path.write_text(
            dae(p, polys).replace(
                '<input semantic="POSITION" source="#g-p"/>', f'<input semantic="POSITION" source="{ref}"/>'
            )
        )
        with pytest.raises(InputError) as exc:
            list(read(path))
        assert "which is not a <source> or <vertices> of its mesh" in str(exc.value)
        texts.add(str(exc.value).replace(ref, "REF"))
    assert len(texts) == 1


@pytest.mark.parametrize("data", [b"", b" \n\t\r\x0b\x0c" * (1 << 20)], ids=["0 bytes", "6 MB of whitespace"])
def test_whitespace_only_document_is_empty(tmp_path, data):
    """(parse_xml checks with bytes.isspace: a document that ends in a newline is not copied by strip())"""
    path = tmp_path / "blank.dae"
    path.write_bytes(data)
    with pytest.raises(InputError, match=r"blank.dae: the file is empty"):
        list(read(path))
