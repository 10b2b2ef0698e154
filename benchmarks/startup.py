"""Start-up time of the command: ``--help``, ``segment --help`` and ``info`` of a small file.

    .venv/bin/python benchmarks/startup.py [--repeat 5] [FILE]

Each command is run ``--repeat`` times in a child process (the console script
``citymesh-seg`` beside this Python, the ``[project.scripts]`` entry point, or
``python -m citymesh_seg.cli`` where it is not installed); printed is the best
wall time (seconds) of each, next to that of ``python -c pass`` in the same run
(the interpreter's own start-up, which no change to the package can remove).
Compiled modules are kept (``PYTHONPYCACHEPREFIX``, a temporary folder, filled by
one untimed run of each command) even where ``PYTHONDONTWRITEBYTECODE`` is set, as
an installed package has them: else every run compiles the package again.
FILE (default: the FZK-Haus LoD2 CityGML of the shared data, 14 kB) is the input
of ``info``. Target (issue 13): every ``--help`` under 0.3 s; ``info`` imports no
GIS writer, plotting, point-cloud or cluster library before reading.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("CITYMESH_SHARED", ROOT.parent / "shared")) / "data"
SMALL = DATA / "citygml/fzk/FZK-Haus-LoD2-KIT-IAI-KHH-B36-V1__v3.gml"


def command() -> list[str]:
    """The ``citymesh-seg`` entry point of this interpreter's environment."""
    script = Path(sys.executable).parent / "citymesh-seg"
    return [str(script)] if script.exists() else [sys.executable, "-m", "citymesh_seg.cli"]


def best_time(cmd: list[str], repeat: int, env: dict) -> float:
    """The shortest wall time (s) of ``repeat`` runs of ``cmd`` (each must exit 0),
    after one untimed run (which compiles the modules into ``env``'s pycache)."""
    best = float("inf")
    for i in range(repeat + 1):
        t0 = time.perf_counter()
        done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
        took = time.perf_counter() - t0
        if done.returncode != 0:
            sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
        best = min(best, took) if i else best
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", nargs="?", default=str(SMALL), help="input of `info` (default: %(default)s)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per command; the best is printed")
    a = ap.parse_args()
    exe = command()
    rows = [
        ("python -c pass", [sys.executable, "-c", "pass"]),
        ("citymesh-seg --help", exe + ["--help"]),
        ("citymesh-seg segment --help", exe + ["segment", "--help"]),
        (f"citymesh-seg info {Path(a.file).name}", exe + ["info", a.file]),
    ]
    width = max(len(name) for name, _ in rows)
    print(f"{'command':<{width}}  best of {a.repeat} (s)")
    with tempfile.TemporaryDirectory() as pycache:
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        env["PYTHONPYCACHEPREFIX"] = pycache
        for name, cmd in rows:
            print(f"{name:<{width}}  {best_time(cmd, a.repeat, env):.3f}", flush=True)


if __name__ == "__main__":
    main()
