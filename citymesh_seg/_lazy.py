"""Names of a package imported on first use (PEP 562), so that importing it stays light.

    # at the end of a package's __init__.py
    __getattr__, __dir__ = lazy_names(__name__, {"BuildingMesh": "mesh", "read": "io"}, __all__)

``table`` maps a public name to the submodule (relative to the package) that
defines it: ``package.BuildingMesh`` and ``from package import BuildingMesh``
import ``package.mesh`` on first use and keep the object as a plain attribute
from then on. Any other submodule is imported when it is first used as an
attribute (``package.io``), as if the package had imported it. A name that is
also the name of its submodule (``citymesh_seg.normalize``, the function of
``citymesh_seg/normalize.py``) stays the name's object when that submodule is
imported (the import system would set the package's attribute to the module).
``dir(package)`` lists ``names`` and the table's names with what is loaded.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from collections.abc import Callable, Iterable


def lazy_names(package: str, table: dict[str, str], names: Iterable[str] = ()) -> tuple[Callable, Callable]:
    """The module ``__getattr__`` and ``__dir__`` of ``package`` (already in ``sys.modules``)
    for ``table`` (public name -> defining submodule); see the module docstring."""
    module = sys.modules[package]
    listed = sorted(set(names) | set(table))

    class LazyPackage(types.ModuleType):
        def __setattr__(self, name, value):
            if (
                table.get(name) == name
                and isinstance(value, types.ModuleType)
                and value.__name__ == f"{package}.{name}"
            ):
                value = getattr(value, name)  # the submodule's object of the same name, not the module
            super().__setattr__(name, value)

    def __getattr__(name: str):
        where = table.get(name)
        if where is not None:
            value = getattr(importlib.import_module(f"{package}.{where}"), name)
        elif (
            name.isidentifier()
            and not name.startswith("_")
            and importlib.util.find_spec(f"{package}.{name}") is not None
        ):
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        vars(module)[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(module)) | set(listed))

    module.__class__ = LazyPackage
    return __getattr__, __dir__
