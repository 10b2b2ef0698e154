"""Build the installable plugin zip: ``python qgis_plugin/tools/make_zip.py [OUT_DIR]``.

The zip holds one folder, ``citymesh_seg_qgis/`` (what QGIS's "Install from ZIP"
and the plugin repository expect), with the plugin, its README.md (install notes) and a copy of the
pure-Python ``citymesh_seg`` package in ``citymesh_seg_qgis/vendor/`` (used
when QGIS's Python has no citymesh_seg installed; its dependencies still have
to be installed, the plugin says which and how). No ``__pycache__``, no
``.pyc``. Prints the path of the zip.

The plugin's version (metadata.txt) must equal the package's (pyproject.toml).
"""

from __future__ import annotations

import configparser
import os
import re
import sys
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
PLUGIN_ROOT = os.path.dirname(HERE)  # qgis_plugin/
REPO = os.path.dirname(PLUGIN_ROOT)
NAME = "citymesh_seg_qgis"
SKIP_DIRS = {"__pycache__", ".pytest_cache", "vendor"}
SKIP_SUFFIXES = (".pyc", ".pyo", ".orig", ".rej", "~")


def metadata(path=None) -> dict:
    path = path or os.path.join(PLUGIN_ROOT, NAME, "metadata.txt")
    cp = configparser.ConfigParser(interpolation=None)
    with open(path, encoding="utf-8") as f:
        cp.read_file(f)
    return dict(cp["general"])


def package_version() -> str:
    with open(os.path.join(REPO, "pyproject.toml"), encoding="utf-8") as f:
        m = re.search(r'^version\s*=\s*"([^"]+)"', f.read(), re.M)
    if not m:
        raise SystemExit("pyproject.toml has no version")
    return m.group(1)


def _files(top: str):
    for root, dirs, files in os.walk(top):
        dirs[:] = sorted(d for d in dirs if d not in SKIP_DIRS and not d.startswith("."))
        for f in sorted(files):
            if not f.endswith(SKIP_SUFFIXES) and not f.startswith("."):
                yield os.path.join(root, f)


def build(out_dir: str) -> str:
    meta = metadata()
    version = meta["version"]
    if version != package_version():
        raise SystemExit(f"metadata.txt version {version} != pyproject.toml version {package_version()}")
    os.makedirs(out_dir, exist_ok=True)
    out = os.path.join(out_dir, f"{NAME}-{version}.zip")
    tmp = out + ".part"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        src = os.path.join(PLUGIN_ROOT, NAME)
        for path in _files(src):
            z.write(path, os.path.join(NAME, os.path.relpath(path, src)))
        z.write(os.path.join(PLUGIN_ROOT, "README.md"), os.path.join(NAME, "README.md"))
        z.write(os.path.join(REPO, "LICENSE"), os.path.join(NAME, "LICENSE"))  # the plugin repository asks for one
        pkg = os.path.join(REPO, "citymesh_seg")
        for path in _files(pkg):
            if path.endswith(".py"):
                z.write(path, os.path.join(NAME, "vendor", "citymesh_seg", os.path.relpath(path, pkg)))
        z.write(os.path.join(REPO, "README.md"), os.path.join(NAME, "vendor", "citymesh_seg", "README.md"))
    os.replace(tmp, out)
    return out


if __name__ == "__main__":
    print(build(sys.argv[1] if len(sys.argv) > 1 else os.path.join(REPO, "build")))
