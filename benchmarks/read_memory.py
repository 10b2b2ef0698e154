"""Peak resident memory of `citymesh-seg info` on a synthetic CityGML of >= 200 MB.

The file is made by repeating the real buildings of the Berlin sample (new gml:ids
per copy) in a temporary folder. The reader streams (lxml iterparse, elements
cleared after use), so peak memory should follow the largest building, not the
file; target: below 300 MB.

    .venv/bin/python benchmarks/read_memory.py [--mb 200] [--shared ../shared]
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def make_big_citygml(src: Path, dst: Path, target_mb: float) -> int:
    text = src.read_text(encoding="utf-8")
    start = text.index("<cityObjectMember>")
    end = text.rindex("</cityObjectMember>") + len("</cityObjectMember>")
    head, members, tail = text[:start], text[start:end], text[end:]
    ids = re.compile(r'(gml:id="|xlink:href="#)([^"]+)"')
    copies = 0
    with open(dst, "w", encoding="utf-8") as f:
        f.write(head)
        while f.tell() < target_mb * 1e6:
            f.write(ids.sub(lambda m, c=copies: f'{m.group(1)}{m.group(2)}_c{c}"', members))
            copies += 1
        f.write(tail)
    return copies


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=200.0)
    ap.add_argument("--shared", default=os.environ.get("CITYMESH_SHARED", str(ROOT.parent / "shared")))
    args = ap.parse_args(argv)
    src = Path(args.shared) / "data/citygml/berlin/berlin_open_data_sample_data.citygml"
    exe = Path(sys.executable).with_name("citymesh-seg")
    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / "big.gml"
        copies = make_big_citygml(src, big, args.mb)
        size = big.stat().st_size / 1e6
        t = time.perf_counter()
        out = subprocess.run([str(exe), "info", "--json", str(big)], capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        small = subprocess.run([str(exe), "info", "--json", str(src)], capture_output=True, text=True, check=True)
    import json

    info = json.loads(out.stdout)
    print(
        f"file: {size:.0f} MB ({copies} copies of the Berlin sample), {info['buildings']} buildings, "
        f"{info['polygons']} polygons, {info['triangles']} triangles"
    )
    print(f"citymesh-seg info: {wall:.1f} s, peak resident memory {peak_mb:.0f} MB (target < 300 MB)")
    print(f"ratio peak memory / file size: {peak_mb / size:.2f}")
    assert json.loads(small.stdout)["polygons"] * copies == info["polygons"], "polygon count does not scale"
    return 0 if peak_mb < 300 else 1


if __name__ == "__main__":
    sys.exit(main())
