"""The package's own error types.

Every error about bad input names the file, the element (gml:id, JSON path or
line) and, where there is one, the fix::

    InputError("b.gml", "posList has 10 numbers, not a multiple of srsDimension=3",
               where="gml:Polygon 'P1' (line 42)", fix="check srsDimension")
"""

from __future__ import annotations


class CityMeshError(Exception):
    """Base class of every error raised by citymesh_seg."""


class InputError(CityMeshError, ValueError):
    """An input file cannot be read as it is.

    Attributes
    ----------
    path : str | None   the file
    where : str | None  the element, JSON path or line
    fix : str | None    what the user can do about it
    """

    def __init__(self, path, what: str, where: str | None = None, fix: str | None = None):
        self.path = None if path is None else str(path)
        self.what = what
        self.where = where
        self.fix = fix
        parts = [p for p in (self.path, where) if p]
        msg = ": ".join(parts + [what]) if parts else what
        if fix:
            msg += f" ({fix})"
        super().__init__(msg)


class UnknownFormatError(InputError):
    """No reader or writer is registered for a file's suffix."""


class CRSError(InputError):
    """A coordinate reference system name cannot be understood."""


class GeometryError(InputError):
    """Coordinates are missing, odd in number, or not finite."""


class NotACityModelError(InputError):
    """A file with a city-model suffix (``.xml``, ``.json``) whose content is not a
    city model (metadata, codelists, schema catalogues of a delivery). A folder
    run skips such files with a notice instead of reporting a failure."""


class MissingDependencyError(CityMeshError, ImportError):
    """An optional part of the package is used without its extra installed; the
    message gives the pip command (``pip install 'citymesh_seg[pointcloud]'``)."""


def require(module: str, extra: str, what: str):
    """Import ``module`` or raise MissingDependencyError naming ``what`` needs it and the pip command."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingDependencyError(
            f"{what} needs {module.split('.')[0]}, which is not installed: pip install 'citymesh_seg[{extra}]'"
        ) from None
