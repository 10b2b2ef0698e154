"""Which Python packages the algorithms need, which are missing, and how to install them.

QGIS ships its own Python without open3d, pycollada, geopandas, ... The plugin
must start anyway: nothing here imports citymesh_seg or its dependencies; we
only ask ``importlib.util.find_spec`` whether they could be imported.

Every entry is ``(import name, pip name)``.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import sys

#: the package itself
PACKAGE = ("citymesh_seg", "citymesh_seg")

#: needed to read CityGML / CityJSON and to segment
CORE = (
    ("numpy", "numpy"),
    ("scipy", "scipy"),
    ("pyproj", "pyproj"),
    ("shapely", "shapely"),
    ("lxml", "lxml"),
    ("mapbox_earcut", "mapbox-earcut"),
)

#: needed to build the output layer (citymesh_seg.io.vector.to_geodataframe)
LAYERS = (
    ("geopandas", "geopandas"),
    ("pandas", "pandas"),
)

#: extra packages per input suffix (CityGML, CityJSON and OBJ need none: OBJ has
#: the package's own reader, PLY/OFF/STL are read through open3d)
COLLADA = (("collada", "pycollada"),)
MESH = (("open3d", "open3d"),)
#: point clouds: normals through open3d, LAS / LAZ through laspy (lazrs decodes LAZ)
LAS = (("open3d", "open3d"), ("laspy", "laspy"), ("lazrs", "lazrs"))
BY_SUFFIX = {
    ".dae": COLLADA,
    ".kml": COLLADA,
    ".kmz": COLLADA,
    ".ply": MESH,
    ".off": MESH,
    ".stl": MESH,
    ".pcd": MESH,
    ".xyz": MESH,
    ".las": LAS,
    ".laz": LAS,
}

#: used by some segmentation methods, imported when they run (a missing one is
#: reported by the run, through the ImportError it raises)
METHODS = (("pyamg", "pyamg"), ("threadpoolctl", "threadpoolctl"))

#: dependencies of citymesh_seg the plugin does not need (it writes through QGIS)
NOT_NEEDED = (("matplotlib", "matplotlib"), ("pyogrio", "pyogrio"))

#: packages built against GEOS / PROJ: on Linux their wheels bundle their own copy
#: of the C library, which clashes with the one QGIS links (crashes, wrong results)
NATIVE_GEO = ("shapely", "pyproj")


def is_available(module: str) -> bool:
    """True when ``module`` can be found (without importing it)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def suffix_of(path: str) -> str:
    name = os.path.basename(str(path)).lower()
    if name.endswith(".gz"):
        name = name[:-3]
    return os.path.splitext(name)[1]


def requirements(paths=(), layers: bool = True) -> list[tuple[str, str]]:
    """(import name, pip name) needed to process ``paths``: core, per-format, output layer."""
    need = [PACKAGE, *CORE]
    if layers:
        need += LAYERS
    for p in paths or ():
        need += BY_SUFFIX.get(suffix_of(p), ())
    out, seen = [], set()
    for item in need:
        if item[0] not in seen:
            seen.add(item[0])
            out.append(item)
    return out


def missing(paths=(), layers: bool = True) -> list[tuple[str, str]]:
    """The requirements of ``paths`` that QGIS's Python cannot import."""
    return [r for r in requirements(paths, layers) if not is_available(r[0])]


def qgis_python() -> str:
    """The interpreter of QGIS's Python (``sys.executable`` inside QGIS is QGIS itself
    or whatever ``python3`` is on PATH, so it is rebuilt from the prefix)."""
    v = f"{sys.version_info.major}.{sys.version_info.minor}"
    prefix = getattr(sys, "base_exec_prefix", sys.exec_prefix)
    if platform.system() == "Windows":
        cand = [os.path.join(prefix, "python.exe"), os.path.join(prefix, "python3.exe")]
    else:
        cand = [os.path.join(prefix, "bin", f"python{v}"), os.path.join(prefix, "bin", "python3")]
    for c in cand:
        if os.path.isfile(c):
            return c
    return "python3"


def numpy_pin() -> str | None:
    """``numpy<2`` when QGIS's own numpy is 1.x: QGIS's compiled bindings (e.g.
    ``osgeo.gdal_array``) are built against numpy 1.x and fail to import under 2.x."""
    try:
        spec = importlib.util.find_spec("numpy")
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        return None
    try:
        from importlib.metadata import version

        major = int(version("numpy").split(".")[0])
    except Exception:
        return None
    return "numpy<2" if major < 2 else None


def externally_managed() -> bool:
    """True when the Python is marked EXTERNALLY-MANAGED (PEP 668; Debian 12, Ubuntu 23.04+):
    pip then refuses ``--user`` installs unless told ``--break-system-packages``."""
    import sysconfig

    try:
        return os.path.isfile(os.path.join(sysconfig.get_path("stdlib"), "EXTERNALLY-MANAGED"))
    except (KeyError, TypeError):
        return False


def pip_flags() -> str:
    """``install`` options for QGIS's Python: ``--user`` (not on Windows), and
    ``--break-system-packages`` where the system Python is externally managed (the
    packages still go to the user's site-packages, not the system's)."""
    if platform.system() == "Windows":
        return ""
    return " --user" + (" --break-system-packages" if externally_managed() else "")


def pip_command(pip_names) -> str:
    """The command that installs ``pip_names`` into QGIS's Python."""
    names = list(dict.fromkeys(pip_names))
    pin = numpy_pin()
    args = ([f'"{pin}"'] if pin else []) + names
    return f"{qgis_python()} -m pip install{pip_flags()} {' '.join(args)}"


def qgis_proj_version() -> tuple[int, int] | None:
    """(major, minor) of the PROJ QGIS links, when running inside QGIS."""
    try:
        from qgis.core import QgsProjUtils
    except ImportError:
        return None
    return QgsProjUtils.projVersionMajor(), QgsProjUtils.projVersionMinor()


def native_geo_commands() -> list[str]:
    """Linux: rebuild shapely and pyproj against QGIS's own GEOS and PROJ."""
    py, flags = qgis_python(), pip_flags()
    proj = qgis_proj_version()
    pin = ",<3.7" if proj is not None and proj < (9, 2) else ""  # pyproj 3.7 needs PROJ >= 9.2
    return [
        f"{py} -m pip install{flags} --no-binary shapely --no-deps --force-reinstall shapely",
        "echo 'cython<3.1' > /tmp/cython-constraint.txt",
        f"PIP_CONSTRAINT=/tmp/cython-constraint.txt PROJ_DIR=/usr {py} -m pip install{flags} "
        f'--no-binary pyproj --no-deps --force-reinstall "pyproj>=3.5{pin}"',
    ]


_HERE = os.path.dirname(os.path.abspath(__file__))
#: install notes: in the plugin folder of the zip, beside it in the repository
README = next(
    (
        p
        for p in (os.path.join(_HERE, "README.md"), os.path.join(os.path.dirname(_HERE), "README.md"))
        if os.path.isfile(p)
    ),
    None,
)


def message(items) -> str:
    """What is missing and the pip command, in one text (empty when nothing is missing)."""
    items = list(items)
    if not items:
        return ""
    mods = ", ".join(f"'{imp}'" + (f" (pip package '{pip}')" if pip != imp else "") for imp, pip in items)
    text = (
        f"CityMesh Seg needs the Python package{'s' if len(items) > 1 else ''} {mods}, "
        f"which QGIS's Python ({sys.version.split()[0]}) cannot import. "
        f"Install {'them' if len(items) > 1 else 'it'} with:\n    {pip_command([p for _, p in items])}\n"
    )
    if platform.system() == "Linux" and any(imp in NATIVE_GEO for imp, _ in items):
        text += (
            "then, on Linux, build shapely and pyproj against QGIS's own GEOS and PROJ (their wheels "
            "bundle other copies, which clash with QGIS's and can crash it; needs libgeos-dev, "
            "libproj-dev and python3-dev):\n    " + "\n    ".join(native_geo_commands()) + "\n"
        )
    text += "and restart QGIS."
    if README:
        text += f" Details: {README}"
    return text


def check(paths=(), layers: bool = True) -> str:
    """``message(missing(paths, layers))``: empty when everything is there."""
    return message(missing(paths, layers))


def import_error_message(exc: ImportError) -> str:
    """A missing-package message for an ImportError raised while running."""
    name = getattr(exc, "name", None)
    if name:
        top = name.split(".")[0]
        known = {imp: pip for imp, pip in (PACKAGE, *CORE, *LAYERS, *COLLADA, *MESH, *METHODS, *NOT_NEEDED)}
        return message([(top, known.get(top, top))]) + f"\n({exc})"
    return f"CityMesh Seg could not import a package it needs: {exc}"
