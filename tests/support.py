"""Helpers shared by the tests: the official CityGML schemas, a reader run in a
child process with a bounded address space."""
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
            f'schemaLocation="{(base / "generics.xsd").as_uri()}"/></xs:schema>')
        out[v] = etree.XMLSchema(etree.parse(str(wrapper)))
    return out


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
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", _CHILD, str(path), str(int(extra_bytes)), json.dumps(options)],
                       capture_output=True, text=True, env=env, timeout=600, cwd=str(ROOT))
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])
