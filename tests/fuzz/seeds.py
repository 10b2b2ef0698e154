"""The seed files the fuzzer mutates: one small real file per format.

Every seed comes from ``../shared/data`` (read, never copied into the project);
formats the data has no small file of are derived from real ones in memory:

* ``citygml_gz``: the CityGML 2.0 seed gzipped;
* ``cityjsonseq``: the header line and the first three features of a real
  CityJSONSeq file;
* ``kml``: a real KML with its one Placemark whose .dae is absent removed, written
  beside its real .dae (a side file); ``kmz``: the same two zipped;
* ``ply`` / ``ply_ascii`` / ``stl`` / ``stl_ascii``: the first ``SUBSET_FACES``
  triangles of a Princeton benchmark OFF mesh, written in those formats.

A seed's ``kind`` says which structure-aware mutations apply (see ``mutate``).
"""

from __future__ import annotations

import gzip
import io
import struct
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from lxml import etree

#: triangles of the OFF mesh kept for the PLY / STL seeds
SUBSET_FACES = 120


@dataclass(frozen=True)
class Seed:
    """One file to mutate.

    name : test id ("citygml2")
    kind : "xml", "json", "jsonl", "text" (OFF / OBJ / ASCII PLY / ASCII STL),
        "binary" (binary PLY / STL), "gzip-xml", "kmz"
    filename : the name the mutant is written under (its suffix picks the reader)
    data : the file's bytes (for "kmz": the zip; ``members`` holds its members)
    source : where it comes from (relative to the data folder), for messages
    side_files : relative path -> bytes, written beside the mutant unmutated
    members : for "kmz", member name -> bytes (doc.kml first)
    options : reader options
    """

    name: str
    kind: str
    filename: str
    data: bytes
    source: str
    side_files: dict = field(default_factory=dict)
    members: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)


#: seed name -> (kind, file in the data folder, name the mutant gets)
REAL = {
    "citygml1": ("xml", "citygml/citygml4j/LOD2_Building_v100.gml", "building.gml"),
    "citygml2": ("xml", "citygml/sig3d/v2/Building_LOD2-EPSG25832.gml", "building.gml"),
    "citygml3": ("xml", "citygml/fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml", "building.gml"),
    "cityjson": ("json", "cityjson/denhaag/DH_01_subs.city.json", "buildings.city.json"),
    "collada": ("xml", "collada/railway/Tiles/0/0/85/GMLID_BUI100628_817_8083.dae", "building.dae"),
    "off": ("text", "psb/off/341.off", "mesh.off"),
    "obj": ("text", "pointcloud/city3d/001_footprint.obj", "footprint.obj"),
}
CITYJSONSEQ = "cityjson/citygml4j/lod2_buildings_as_CityJSON_features.jsonl"
KML = "collada/kml-samples/shared-textures/shared-textures.kml"
KML_DAE = "collada/kml-samples/shared-textures/geometry/bldg.dae"
KML_ABSENT_PLACEMARK = "wall"  # its geometry/wall.dae is not in the data
OFF_FOR_MESHES = "psb/off/341.off"

NAMES = (
    "citygml1",
    "citygml2",
    "citygml3",
    "citygml_gz",
    "cityjson",
    "cityjsonseq",
    "collada",
    "kml",
    "kmz",
    "off",
    "ply",
    "ply_ascii",
    "obj",
    "stl",
    "stl_ascii",
)


def _off_subset(text: bytes, n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """vertices (n, 3) float64 and faces (m, 3) int64 of the first ``n_faces``
    triangles of an OFF file, the vertices they use renumbered in order."""
    lines = [ln for ln in text.decode("ascii").splitlines() if ln.strip() and not ln.startswith("#")]
    assert lines[0].strip() == "OFF", lines[0]
    nv, nf, _ = (int(x) for x in lines[1].split())
    verts = np.array([[float(x) for x in ln.split()[:3]] for ln in lines[2 : 2 + nv]])
    faces = np.array([[int(x) for x in ln.split()[1:4]] for ln in lines[2 + nv : 2 + nv + nf]])[:n_faces]
    used, inverse = np.unique(faces, return_inverse=True)
    return verts[used], inverse.reshape(faces.shape).astype(np.int64)


def ply_binary(v: np.ndarray, f: np.ndarray) -> bytes:
    """binary little-endian PLY: float x, y, z; uchar-counted int vertex_indices."""
    head = (
        f"ply\nformat binary_little_endian 1.0\ncomment citymesh_seg fuzz seed\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    vb = v.astype("<f4").tobytes()
    fb = b"".join(struct.pack("<B3i", 3, *map(int, t)) for t in f)
    return head + vb + fb


def ply_ascii(v: np.ndarray, f: np.ndarray) -> bytes:
    head = (
        f"ply\nformat ascii 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\n"
        f"property float z\nelement face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    body = "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in v) + "".join(f"3 {a} {b} {c}\n" for a, b, c in f)
    return (head + body).encode()


def _normals(v, f):
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def stl_binary(v: np.ndarray, f: np.ndarray) -> bytes:
    """80-byte header, uint32 count, 50 bytes per triangle."""
    out = [b"citymesh_seg fuzz seed".ljust(80, b" "), struct.pack("<I", len(f))]
    for n, t in zip(_normals(v, f), f):
        out.append(struct.pack("<12fH", *n, *v[t[0]], *v[t[1]], *v[t[2]], 0))
    return b"".join(out)


def stl_ascii(v: np.ndarray, f: np.ndarray) -> bytes:
    out = ["solid seed"]
    for n, t in zip(_normals(v, f), f):
        out.append(f"  facet normal {n[0]:.6e} {n[1]:.6e} {n[2]:.6e}\n    outer loop")
        out += [f"      vertex {x:.6e} {y:.6e} {z:.6e}" for x, y, z in v[t]]
        out.append("    endloop\n  endfacet")
    out.append("endsolid seed\n")
    return "\n".join(out).encode()


def _kml_without_absent(raw: bytes) -> bytes:
    root = etree.fromstring(raw, etree.XMLParser(resolve_entities=False, no_network=True))
    for pm in root.iter("{*}Placemark"):
        if pm.get("id") == KML_ABSENT_PLACEMARK:
            pm.getparent().remove(pm)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8")


def zip_members(members: dict, compression=zipfile.ZIP_DEFLATED) -> bytes:
    """A zip of ``members`` (name -> bytes, in order) with fixed timestamps."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in members.items():
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
            info.compress_type = compression
            z.writestr(info, data)
    return buf.getvalue()


def gzip_bytes(data: bytes) -> bytes:
    return gzip.compress(data, compresslevel=6, mtime=0)


def load_seeds(data_dir: Path) -> dict[str, Seed]:
    """Every seed of ``NAMES``, read from ``data_dir`` (``../shared/data``)."""
    seeds = {}
    for name, (kind, rel, filename) in REAL.items():
        seeds[name] = Seed(name, kind, filename, (data_dir / rel).read_bytes(), rel)
    g2 = seeds["citygml2"]
    seeds["citygml_gz"] = Seed(
        "citygml_gz",
        "gzip-xml",
        "building.gml.gz",
        gzip_bytes(g2.data),
        g2.source + " (gzipped)",
        members={"building.gml": g2.data},
    )
    lines = (data_dir / CITYJSONSEQ).read_bytes().splitlines(keepends=True)[:4]
    seeds["cityjsonseq"] = Seed(
        "cityjsonseq", "jsonl", "features.city.jsonl", b"".join(lines), CITYJSONSEQ + " (header and 3 features)"
    )
    kml = _kml_without_absent((data_dir / KML).read_bytes())
    dae = (data_dir / KML_DAE).read_bytes()
    seeds["kml"] = Seed(
        "kml",
        "xml",
        "models.kml",
        kml,
        KML + f" (without Placemark {KML_ABSENT_PLACEMARK!r})",
        side_files={"geometry/bldg.dae": dae},
    )
    members = {"doc.kml": kml, "geometry/bldg.dae": dae}
    seeds["kmz"] = Seed(
        "kmz", "kmz", "models.kmz", zip_members(members), KML + " + " + KML_DAE + " (zipped)", members=members
    )
    v, f = _off_subset((data_dir / OFF_FOR_MESHES).read_bytes(), SUBSET_FACES)
    src = f"{OFF_FOR_MESHES} (first {SUBSET_FACES} triangles)"
    seeds["ply"] = Seed("ply", "binary", "mesh.ply", ply_binary(v, f), src + " as binary PLY")
    seeds["ply_ascii"] = Seed("ply_ascii", "text", "mesh.ply", ply_ascii(v, f), src + " as ASCII PLY")
    seeds["stl"] = Seed("stl", "binary", "mesh.stl", stl_binary(v, f), src + " as binary STL")
    seeds["stl_ascii"] = Seed("stl_ascii", "text", "mesh.stl", stl_ascii(v, f), src + " as ASCII STL")
    assert set(seeds) == set(NAMES)
    return seeds
