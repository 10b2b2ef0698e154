"""Fuzzing the readers (issue 11): mutants of one small real file per format.

Properties, for every mutant (``mutate.py`` lists the mutations):

* reading it (``list(citymesh_seg.io.read(path))``; one in ``SEGMENT_ONE_IN``
  also through ``citymesh_seg.api.segment_files``) ends normally or with one of the
  package's errors (``CityMeshError`` subclasses), never with another exception;
* every building it yields has finite real coordinates;
* it takes less than ``CASE_TIMEOUT`` seconds (a hang is killed and reported);
* it stays within ``DEFAULT_MEM_MB`` MiB of address space over the imports
  (``RLIMIT_AS`` in the worker process: a ``MemoryError`` or a crash is reported).

Each case runs in a persistent worker process (``run_case.py --serve``, restarted
when it dies). A failure shows the mutant's description, the exception and its
traceback, and where the mutant was saved; replay it with
``.venv/bin/python tests/fuzz/run_case.py SAVED_FILE``. With ``CITYMESH_FUZZ_COLLECT=1``
findings are saved and listed at the end instead of failing the test, so that every
seed is fuzzed for its whole budget.

Running: ``make test`` runs the ``ci`` profile (``profiles.CI_EXAMPLES`` fixed examples
per seed); ``CITYMESH_FUZZ_EXAMPLES=2000 .venv/bin/python -m pytest -q tests/fuzz``
(``make fuzz``) runs 2000 random examples per seed and shrinks a failure to a small
mutant. Each finding becomes its smallest input in ``test_fuzz_regressions.py``
(``xfail(strict=True)`` until the reader is fixed); until then the seeds that hit it
may fail here too.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
from pathlib import Path

import pytest
from hypothesis import given, note
from hypothesis import strategies as st

from .mutate import mutate, ops_for
from .profiles import FUZZ_SETTINGS, SEGMENT_ONE_IN
from .seeds import NAMES
from .worker import explain, record

pytestmark = pytest.mark.filterwarnings("ignore:Generating overly large repr")

#: CITYMESH_FUZZ_COLLECT=1: findings are counted, saved and listed at the end, but do not
#: fail the test (a campaign that explores every seed for its whole budget)
COLLECT = os.environ.get("CITYMESH_FUZZ_COLLECT", "") not in ("", "0")

#: the segmentation run on the examples that are segmented: (method, k)
SEGMENTERS = (("kmeans++", 3), ("planar", None))


def _write_case(seed, folder: Path, data: bytes) -> Path:
    """The mutant written as ``seed.filename`` in an emptied ``folder`` with the seed's side files."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for rel, content in seed.side_files.items():
        p = folder / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(content)
    path = folder / seed.filename
    path.write_bytes(data)
    return path


def _save_finding(seed, data: bytes, text: str, fuzz_tmp: Path) -> Path:
    out = Path(os.environ.get("CITYMESH_FUZZ_SAVE") or fuzz_tmp / "findings")
    out.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha1(data).hexdigest()[:12]
    folder = out / f"{seed.name}-{digest}"
    path = _write_case(seed, folder, data)
    (folder / "finding.txt").write_text(text)
    return path


_FINDING_TYPES: dict[str, type] = {}


def finding_key(res: dict) -> str:
    """What tells findings apart: the exception type and the innermost function of the
    package (a bug), the return code (a crash), or "timeout"."""
    if res["outcome"] == "bug":
        frames = re.findall(r'File "[^"]*/(citymesh_seg/[^"]+)", line \d+, in (\w+)', res.get("traceback") or "")
        where = f" in {frames[-1][0]}:{frames[-1][1]}" if frames else ""
        return f"{res.get('type')}{where}"
    if res["outcome"] == "died":
        return f"worker died, returncode {res.get('returncode')}"
    return res["outcome"]


def finding_error(key: str) -> type:
    """An AssertionError subclass per finding key, so that hypothesis keeps the
    distinct findings of one seed apart (reports and shrinks each)."""
    if key not in _FINDING_TYPES:
        name = "Finding_" + re.sub(r"\W+", "_", key).strip("_")[:80]
        _FINDING_TYPES[key] = type(name, (AssertionError,), {"__module__": __name__})
    return _FINDING_TYPES[key]


@pytest.mark.parametrize("name", NAMES)
def test_seed_reads(name, fuzz_seeds, fuzz_worker, fuzz_tmp):
    """Every unmutated seed is read whole and segmented: the mutants start from real content."""
    seed = fuzz_seeds[name]
    path = _write_case(seed, fuzz_tmp / "seed" / name, seed.data)
    res = fuzz_worker.run({"path": str(path), "options": seed.options, "segment": True, "method": "kmeans++", "k": 3})
    assert res["outcome"] == "ok", explain(res)
    assert res["buildings"] >= 1
    assert res["segmented"] == res["buildings"] and res["failures"] == 0


def test_every_format_has_its_mutations(fuzz_seeds):
    """Structure-aware mutations exist for each seed's kind, beside byte damage."""
    kinds = {s.kind for s in fuzz_seeds.values()}
    assert kinds == {"xml", "gzip-xml", "kmz", "json", "jsonl", "text", "binary"}
    for kind in kinds:
        assert "truncate" in ops_for(kind) and len(ops_for(kind)) > 8


@pytest.mark.parametrize("name", NAMES)
@FUZZ_SETTINGS
@given(data=st.data())
def test_fuzz_reader(name, fuzz_seeds, fuzz_worker, fuzz_tmp, data):
    seed = fuzz_seeds[name]
    mutant = mutate(data, seed)
    description = f"{name} ({seed.source}): {mutant.describe()}"
    note(f"mutant: {description}")
    segment = data.draw(st.integers(0, SEGMENT_ONE_IN - 1), label="segment") == 0
    method, k = data.draw(st.sampled_from(SEGMENTERS), label="segmenter") if segment else (None, None)
    path = _write_case(seed, fuzz_tmp / "case" / name, mutant.data)
    case = {"path": str(path), "options": seed.options, "segment": segment, "method": method, "k": k}
    res = fuzz_worker.run(case)
    record(name, description, res)
    if res["outcome"] not in ("ok", "error"):
        text = f"mutant: {description}\nsegment: {segment} ({method}, k={k})\noutcome: {res['outcome']}\n{explain(res)}"
        saved = _save_finding(seed, mutant.data, text, fuzz_tmp)
        if COLLECT:
            return
        key = finding_key(res)
        raise finding_error(key)(
            f"{key}\n{text}\nsaved: {saved}\nreplay: .venv/bin/python tests/fuzz/run_case.py "
            f"{saved}{' --segment' if segment else ''}"
        )
