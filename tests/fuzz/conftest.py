"""Fixtures of the fuzz tests, and the summary they print.

Settings profiles (``profiles.py``; applied to the fuzz tests only):

* ``ci`` (default, what ``make test`` runs): ``CI_EXAMPLES`` examples per seed,
  ``derandomize=True`` (the same examples every run), no example database, no
  shrinking (a failure is reported as found, with its description);
* ``fuzz`` (chosen by ``CITYMESH_FUZZ_EXAMPLES=N``, ``make fuzz``): N examples per
  seed, random, shrunk to a small failing mutant, ``print_blob`` so that it can
  be replayed with ``@reproduce_failure``; no database either (nothing is written
  into the project). ``CITYMESH_FUZZ_PROFILE`` names a profile explicitly.

Other environment variables: ``CITYMESH_FUZZ_TIMEOUT`` (seconds a case may take,
default ``CASE_TIMEOUT``), ``CITYMESH_FUZZ_MEM_MB`` (MiB of address space a case
may use beyond the imports, default ``run_case.DEFAULT_MEM_MB``),
``CITYMESH_FUZZ_SAVE`` (folder that failing mutants are copied to; default a
pytest temporary folder, printed with each failure).
"""

from __future__ import annotations

import os

import pytest

from .profiles import CASE_TIMEOUT, profile_name
from .run_case import DEFAULT_MEM_MB
from .seeds import load_seeds
from .worker import FINDINGS, SLOWEST, STATS, Worker


@pytest.fixture(scope="session")
def fuzz_seeds(data_dir):
    return load_seeds(data_dir)


@pytest.fixture(scope="session")
def fuzz_tmp(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="session")
def fuzz_worker(fuzz_tmp):
    w = Worker(
        fuzz_tmp / "worker",
        timeout=float(os.environ.get("CITYMESH_FUZZ_TIMEOUT") or CASE_TIMEOUT),
        mem_mb=int(os.environ.get("CITYMESH_FUZZ_MEM_MB") or DEFAULT_MEM_MB),
    )
    yield w
    w.stop()


def pytest_terminal_summary(terminalreporter):
    if not STATS:
        return
    tr = terminalreporter
    tr.section(f"fuzz ({profile_name()} profile): outcomes per seed")
    for seed in sorted(STATS):
        c = STATS[seed]
        parts = ", ".join(f"{k} {v}" for k, v in c.most_common())
        tr.write_line(f"{seed:12s} {sum(c.values()):5d} cases, slowest {SLOWEST[seed][0]:.2f} s: {parts}")
    tr.write_line("slowest case per seed:")
    for seed in sorted(STATS):
        tr.write_line(f"  {SLOWEST[seed][0]:6.2f} s  {SLOWEST[seed][1][:200]}")
    if FINDINGS:
        kinds = {}
        for seed, desc, res in FINDINGS:
            key = (seed, res["outcome"], res.get("type"))
            kinds.setdefault(key, desc)
        tr.write_line(f"{len(FINDINGS)} cases broke the properties ({len(kinds)} kinds):")
        for (seed, out, typ), desc in sorted(kinds.items(), key=str):
            tr.write_line(f"  {seed}: {out} {typ or ''} (e.g. {desc[:150]})")
