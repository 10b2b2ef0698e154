"""Helpers shared by the tests: the official CityGML schemas, per-class sums over
buildings, and a reader run in a child process (with a bounded address space, or
under an audit hook that records the files it opens)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def citygml_schemas(data_dir, folder) -> dict:
    """``{"2.0": XMLSchema, "3.0": XMLSchema}``: the official building and generics
    schemas of ../shared/schemas (offline), through a wrapper written in ``folder``."""
    from lxml import etree

    out = {}
    for v in ("2.0", "3.0"):
        base = (Path(data_dir).parent / f"schemas/citygml/{v}").resolve()
        wrapper = Path(folder) / f"wrapper-{v}.xsd"
        wrapper.write_text(
            '<xs:schema xmlns:xs="http://www.w3.org/2001/XMLSchema" targetNamespace="urn:w">'
            f'<xs:import namespace="http://www.opengis.net/citygml/building/{v}" '
            f'schemaLocation="{(base / "building.xsd").as_uri()}"/>'
            f'<xs:import namespace="http://www.opengis.net/citygml/generics/{v}" '
            f'schemaLocation="{(base / "generics.xsd").as_uri()}"/></xs:schema>'
        )
        out[v] = etree.XMLSchema(etree.parse(str(wrapper)))
    return out


def summed(dicts) -> dict:
    """Per-key sums over an iterable of ``{key: number}`` dicts (keys in first-seen order)."""
    out: dict = {}
    for d in dicts:
        for k, v in d.items():
            out[k] = out.get(k, 0) + v
    return out


def class_areas(segmentations) -> dict:
    """``{class: area}`` summed over segmentations (``Segmentation.class_areas()``), in the
    square units of the coordinates."""
    return summed(s.class_areas() for s in segmentations)


def polygon_classes(meshes) -> dict:
    """``{class: number of source polygons}`` summed over meshes (``truth_polygon_counts()``)."""
    return summed(m.truth_polygon_counts() for m in meshes)


_CHILD = r"""
import json, resource, sys
import open3d, citymesh_seg as cms          # imports happen before the limit
import citymesh_seg.io.kml, citymesh_seg.io.collada
from citymesh_seg.errors import CityMeshError
vm = [int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith("VmSize:")][0]
limit = vm + int(sys.argv[2])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
out = {}
try:
    list(cms.read(sys.argv[1], **json.loads(sys.argv[3])))
    out["result"] = "read"
except CityMeshError as e:
    out["result"], out["type"], out["message"] = "package error", type(e).__name__, str(e)
except MemoryError as e:
    out["result"], out["message"] = "MemoryError", str(e)
# the peak of this process's own memory: VmHWM belongs to the address space, which exec
# made new (ru_maxrss is carried over from the parent across fork + exec, so it would
# report the test runner's size)
out["maxrss_mb"] = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")][0] / 1024
print(json.dumps(out))
"""


def read_limited(path, extra_bytes: int = 1 << 30, **options) -> dict:
    """Read ``path`` in a child process whose address space may grow by ``extra_bytes``
    over its imports. Returns ``{"result": "read" | "package error" | "MemoryError",
    "type", "message", "maxrss_mb"}``."""
    return _child(_CHILD, path, int(extra_bytes), json.dumps(options), timeout=600)


_AUDITED = r"""
import json, os, sys
import citymesh_seg as cms
from citymesh_seg.errors import CityMeshError
marker, path, under, options = sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4])
log = {"opened": [], "under": [], "network": []}

class Opened(BaseException):
    pass

def hook(event, args):
    if event == "open" and args and isinstance(args[0], (str, bytes)):
        p = os.fsdecode(args[0])
        if under and p.startswith(under):
            log["under"].append(p)
        if marker in p:
            log["opened"].append(p)
            raise Opened(p)   # not an Exception: nothing in the reader may swallow it
    elif event.startswith(("socket.", "urllib.")):
        log["network"].append(event)
        raise Opened(event)

sys.addaudithook(hook)
try:
    meshes = list(cms.read(path, **options))
    log["result"], log["models"], log["faces"] = "read", len(meshes), sum(m.n_faces for m in meshes)
except CityMeshError as e:
    log["result"] = "package error: " + str(e)
except Opened as e:
    log["result"] = "opened " + str(e)
print(json.dumps(log))
"""


def audited_read(path, marker, under=None, **options) -> dict:
    """``cms.read(path, **options)`` in a child process under an audit hook that stops
    the read at the first open() of a path containing ``marker`` and at any socket or
    urllib event. Returns ``{"opened": [paths containing marker], "network": [events],
    "under": [every path opened below the folder ``under``, if given], "result": "read"
    | "package error: <message>" | "opened <path or event>"}``, and after a read
    ``"models"`` (buildings read) and ``"faces"`` (their triangles)."""
    return _child(_AUDITED, marker, path, under or "", json.dumps(options), timeout=120)


def _child(script: str, *args, timeout: float) -> dict:
    """Run ``script`` in a fresh Python (``sys.argv[1:]`` = ``args`` as strings) from the
    repository root; the JSON object of the last line it prints."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run(
        [sys.executable, "-c", script, *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        cwd=str(ROOT),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])
