"""The package never imports qgis; the plugin imports only the public citymesh_seg API;
CityGML, CityJSON and Collada work without open3d. (No QGIS needed to run these.)"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "citymesh_seg"
PLUGIN = ROOT / "qgis_plugin" / "citymesh_seg_qgis"
SAMPLE = ROOT / "sample_data"

BLOCKER = """
import sys, importlib.abc
class _Block(importlib.abc.MetaPathFinder):
    def __init__(self, names): self.names = set(names)
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in self.names:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked by the test)", name=name)
        return None
sys.meta_path.insert(0, _Block(BLOCKED))
"""


def run_blocked(blocked: list[str], code: str, tmp_path=None) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter where importing ``blocked`` fails."""
    src = f"BLOCKED = {blocked!r}\n" + BLOCKER + textwrap.dedent(code)
    return subprocess.run(
        [sys.executable, "-c", src], cwd=str(tmp_path or ROOT), capture_output=True, text=True, timeout=600, env=_env()
    )


def _env():
    import os

    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


IMPORT_QT = re.compile(r"^\s*(?:import|from)\s+(qgis|PyQt[56]?|sip|processing)\b", re.M)


def test_package_source_never_imports_qgis():
    offenders = [
        f"{p.relative_to(ROOT)}: {m.group(0).strip()}"
        for p in sorted(PACKAGE.rglob("*.py"))
        for m in IMPORT_QT.finditer(p.read_text())
    ]
    assert not offenders, offenders


def test_package_works_with_qgis_blocked():
    r = run_blocked(
        ["qgis", "PyQt5", "PyQt6", "processing"],
        f"""
        import citymesh_seg, citymesh_seg.api, citymesh_seg.cli
        from citymesh_seg.api import segment_files, to_layer
        results, failures = segment_files([{str(SAMPLE / "neighbourhood.gml")!r}])
        gdf = to_layer(results)
        assert len(results) == 15 and not failures and len(gdf) > 15, (len(results), failures, len(gdf))
        bad = sorted(m for m in sys.modules if m.split('.')[0] in ('qgis', 'PyQt5', 'PyQt6', 'processing'))
        assert not bad, bad
        print("ok", len(gdf))
    """,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.startswith("ok")


@pytest.mark.parametrize("name", ["neighbourhood.gml", "neighbourhood.city.json", "neighbourhood.dae"])
def test_model_formats_work_without_open3d(name):
    r = run_blocked(
        ["open3d"],
        f"""
        from citymesh_seg.api import segment_files, to_layer, save
        import tempfile, os
        results, failures = segment_files([{str(SAMPLE / name)!r}], method="kmeans++", k=4)
        assert len(results) == 15 and not failures, failures
        classes = set(to_layer(results)["class"])
        assert {{"RoofSurface", "WallSurface", "GroundSurface"}} <= classes, classes
        d = tempfile.mkdtemp()
        save(results, os.path.join(d, "x.gml")); save(results, os.path.join(d, "x.city.json"))
        assert "open3d" not in sys.modules
        print("ok")
    """,
    )
    assert r.returncode == 0, r.stderr[-3000:]


TETRA_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
TETRA_OFF = "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"


def test_obj_reads_without_open3d_and_ply_off_stl_name_it(tmp_path):
    """OBJ has the package's own reader; PLY/OFF/STL need open3d and say so (pip command included)."""
    (tmp_path / "t.obj").write_text(TETRA_OBJ)
    (tmp_path / "t.off").write_text(TETRA_OFF)
    r = run_blocked(
        ["open3d"],
        f"""
        import citymesh_seg as cms
        assert len(list(cms.read({str(tmp_path / "t.obj")!r}))) == 1
        try:
            list(cms.read({str(tmp_path / "t.off")!r}))
        except ImportError as exc:
            print("ImportError:", exc)
        else:
            raise SystemExit("read an OFF without open3d?")
        assert "open3d" not in sys.modules
    """,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    # the package's MissingDependencyError (an ImportError too) names the extra to install
    assert "open3d" in r.stdout and "pip install 'citymesh_seg[pointcloud]'" in r.stdout, r.stdout


# ------------------------------------------------------------- the plugin side
def _citymesh_imports(path: Path):
    """(module, names) of every import of citymesh_seg in a plugin file."""
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "citymesh_seg":
                    yield a.name, None
        elif (
            isinstance(node, ast.ImportFrom)
            and node.level == 0
            and node.module
            and node.module.split(".")[0] == "citymesh_seg"
        ):
            yield node.module, [a.name for a in node.names]


def _all_of(module: Path) -> set[str]:
    tree = ast.parse(module.read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in node.targets):
            return set(ast.literal_eval(node.value))
    raise AssertionError(f"{module} has no __all__")


def test_plugin_imports_only_public_api():
    public = {
        "citymesh_seg": _all_of(PACKAGE / "__init__.py") | {"__version__"},
        "citymesh_seg.api": _all_of(PACKAGE / "api.py"),
    }
    seen, bad = 0, []
    for path in sorted(PLUGIN.rglob("*.py")):
        if "vendor" in path.parts:
            continue
        for module, names in _citymesh_imports(path):
            seen += 1
            where = path.relative_to(PLUGIN)
            if module not in public:
                bad.append(f"{where}: imports {module} (use citymesh_seg or citymesh_seg.api)")
            elif names is None:
                bad.append(f"{where}: `import {module}` (import names from it)")
            else:
                bad += [f"{where}: {module}.{n} is not in its __all__" for n in names if n not in public[module]]
    assert seen, "the plugin imports nothing from citymesh_seg?"
    assert not bad, bad


def test_plugin_imports_citymesh_seg_only_lazily():
    """No module-level import of citymesh_seg (or its dependencies) in the plugin: it must start without them."""
    heavy = {
        "citymesh_seg",
        "numpy",
        "scipy",
        "pyproj",
        "shapely",
        "lxml",
        "geopandas",
        "pandas",
        "collada",
        "open3d",
        "mapbox_earcut",
    }
    bad = []
    for path in sorted(PLUGIN.rglob("*.py")):
        if "vendor" in path.parts:
            continue
        for node in ast.parse(path.read_text()).body:  # module level only
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            bad += [f"{path.relative_to(PLUGIN)}: {n}" for n in names if n.split(".")[0] in heavy]
    assert not bad, bad


def test_dependency_table_covers_pyproject():
    import tomllib

    sys.path.insert(0, str(PLUGIN.parent))
    try:
        from citymesh_seg_qgis import deps
    finally:
        sys.path.remove(str(PLUGIN.parent))
    deps_ = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {re.split(r"[<>=!~;\[ ]", d, maxsplit=1)[0].strip().lower().replace("_", "-") for d in deps_}
    known = {
        pip.lower().replace("_", "-")
        for imp, pip in (*deps.CORE, *deps.LAYERS, *deps.COLLADA, *deps.MESH, *deps.METHODS, *deps.NOT_NEEDED)
    }
    assert names <= known, f"dependencies the plugin's deps.py does not know: {sorted(names - known)}"
