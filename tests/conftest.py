"""Shared fixtures: the real third-party data lives in ../shared/data (never copied)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("CITYMESH_SHARED", ROOT.parent / "shared")).resolve()
DATA = SHARED / "data"


#: CI (``.ci/run`` sets CI=1) requires the shared data; a plain clone skips what needs it
DATA_REQUIRED = bool(os.environ.get("CI"))
NO_DATA = (
    f"the shared test data is expected at {DATA} (make test SHARED=/path/to/shared, "
    f"or CITYMESH_SHARED=/path/to/shared for pytest)"
)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """../shared/data: required in CI; elsewhere the tests that need it are skipped."""
    if not DATA.is_dir():
        if DATA_REQUIRED:
            pytest.fail(NO_DATA)
        pytest.skip(NO_DATA)
    return DATA


@pytest.fixture(scope="session")
def sample_dir() -> Path:
    return ROOT / "sample_data"


@pytest.fixture
def in_and_out(tmp_path) -> tuple[Path, Path]:
    """Two empty folders for link confinement tests: tmp/in (the input's folder) and
    tmp/out (beside it, where no link may reach)."""
    inside, outside = tmp_path / "in", tmp_path / "out"
    inside.mkdir()
    outside.mkdir()
    return inside, outside


@pytest.fixture(scope="session")
def citygml_schemas(data_dir, tmp_path_factory):
    """The official CityGML 2.0 / 3.0 building + generics schemas: ``{"2.0": XMLSchema, ...}``."""
    from .support import citygml_schemas as load

    return load(data_dir, tmp_path_factory.mktemp("xsd"))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Every test skipped for want of the shared data is reported on one line (one location)."""
    outcome = yield
    rep = outcome.get_result()
    if rep.skipped and isinstance(rep.longrepr, tuple) and len(rep.longrepr) == 3 and rep.longrepr[2].endswith(NO_DATA):
        rep.longrepr = (__file__, 0, rep.longrepr[2])
