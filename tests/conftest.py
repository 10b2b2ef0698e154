"""Shared fixtures: the real third-party data lives in ../shared/data (never copied)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("CITYMESH_SHARED", ROOT.parent / "shared")).resolve()
DATA = SHARED / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """../shared/data; the suite needs it (CI provides it beside the clone)."""
    if not DATA.is_dir():
        pytest.fail(f"shared data not found at {DATA}; set CITYMESH_SHARED to the shared folder")
    return DATA


@pytest.fixture(scope="session")
def sample_dir() -> Path:
    return ROOT / "sample_data"


@pytest.fixture(scope="session")
def citygml_schemas(data_dir, tmp_path_factory):
    """The official CityGML 2.0 / 3.0 building + generics schemas: ``{"2.0": XMLSchema, ...}``."""
    from .support import citygml_schemas as load

    return load(data_dir, tmp_path_factory.mktemp("xsd"))
