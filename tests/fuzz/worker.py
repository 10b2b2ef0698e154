"""The test side of the fuzz worker (``run_case.py --serve``): one persistent
process that reads cases, restarted when it dies or overruns its time.

``Worker.run(case)`` sends one case and waits at most ``timeout`` seconds for its
answer. A worker that does not answer in time is killed (by its pid) and the
case reported as ``{"outcome": "timeout"}``; one that exits without answering
(killed by a signal, aborted by ``std::bad_alloc``, ...) as ``{"outcome": "died",
"returncode": ..., "stderr": last lines it wrote}``. The next case starts a new
worker. Every answer is also counted in ``STATS`` (printed at the end of the run
by ``conftest.py``).
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

RUN_CASE = Path(__file__).with_name("run_case.py")
#: seconds a worker may take to import the package and say it is ready
START_TIMEOUT = 180.0

#: what ``Worker._readline`` returns when the worker closed its stdout (it died)
EOF = b"<end of file>"
#: seed name -> Counter of outcomes ("ok", "error InputError", "bug ...", "timeout", "died")
STATS: dict[str, Counter] = defaultdict(Counter)
#: seed name -> (seconds, description) of its slowest case
SLOWEST: dict[str, tuple] = defaultdict(lambda: (0.0, ""))
#: (seed, description, result) of every case that was not "ok" / "error"
FINDINGS: list = []


class Worker:
    def __init__(self, log_dir: Path, timeout: float, mem_mb: int):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.timeout = timeout
        self.mem_mb = mem_mb
        self.proc: subprocess.Popen | None = None
        self.log_path: Path | None = None
        self.starts = 0
        self.info: dict = {}
        self._buf = b""

    # ------------------------------------------------------------ process
    def start(self) -> None:
        self.starts += 1
        self.log_path = self.log_dir / f"worker-{os.getpid()}-{self.starts}.log"
        env = dict(
            os.environ,
            PYTHONUNBUFFERED="1",
            OMP_NUM_THREADS="1",
            OPENBLAS_NUM_THREADS="1",
            MKL_NUM_THREADS="1",
            MALLOC_ARENA_MAX="2",
        )
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(
                [sys.executable, str(RUN_CASE), "--serve", "--mem-mb", str(self.mem_mb)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=log,
                env=env,
                cwd=str(self.log_dir),
            )
        self._buf = b""
        line = self._readline(START_TIMEOUT)
        if line is None or line is EOF:
            tail = self.stderr_tail()
            self.stop()
            raise RuntimeError(f"the fuzz worker did not start: {tail}")
        self.info = json.loads(line)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        """Close the worker: end of input, then kill it (by pid) if it does not exit."""
        p, self.proc = self.proc, None
        if p is None:
            return
        try:
            if p.stdin:
                p.stdin.close()
            p.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            p.kill()
            p.wait()
        finally:
            if p.stdout:
                p.stdout.close()

    def _kill(self) -> int:
        p, self.proc = self.proc, None
        p.kill()
        rc = p.wait()
        for f in (p.stdin, p.stdout):
            try:
                f.close()
            except OSError:
                pass
        return rc

    def stderr_tail(self, n: int = 25) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])

    def _readline(self, timeout: float) -> bytes | None:
        """One line from the worker; None on timeout, ``EOF`` when the worker closed its end."""
        deadline = time.monotonic() + timeout
        fd = self.proc.stdout.fileno()
        while b"\n" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([fd], [], [], left)
            if not ready:
                return None
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                return EOF
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return line

    # ------------------------------------------------------------ cases
    def run(self, case: dict) -> dict:
        if not self.alive():
            self.stop()
            self.start()
        t0 = time.monotonic()
        try:
            self.proc.stdin.write((json.dumps(case) + "\n").encode())
            self.proc.stdin.flush()
        except BrokenPipeError:
            rc = self._kill()
            return {
                "outcome": "died",
                "returncode": rc,
                "stderr": self.stderr_tail(),
                "seconds": round(time.monotonic() - t0, 3),
            }
        line = self._readline(self.timeout)
        if line is None or line is EOF:
            timed_out = line is None
            rc = self._kill()
            res = {
                "outcome": "timeout" if timed_out else "died",
                "returncode": rc,
                "stderr": self.stderr_tail(),
                "seconds": round(time.monotonic() - t0, 3),
            }
            if timed_out:
                res["timeout"] = self.timeout
            return res
        res = json.loads(line)
        if res.get("type") == "builtins.MemoryError":
            self.stop()  # it exits after a MemoryError
        return res


def record(seed: str, description: str, res: dict) -> None:
    """Count ``res`` in ``STATS``; keep it in ``FINDINGS`` if it is not ok / error."""
    out = res["outcome"]
    key = out if out in ("ok", "timeout", "died") else f"{out} {res.get('type')}"
    STATS[seed][key] += 1
    seconds = float(res.get("seconds") or 0.0)
    if seconds > SLOWEST[seed][0]:
        SLOWEST[seed] = (seconds, description)
    if out not in ("ok", "error"):
        FINDINGS.append((seed, description, res))


def explain(res: dict) -> str:
    """The text a failing example shows: outcome, exception, traceback or stderr."""
    out = res["outcome"]
    if out == "bug":
        return f"{res.get('type')}: {res.get('message')}\n{res.get('traceback', '')}"
    if out == "timeout":
        return f"no answer within {res.get('timeout')} s (killed)\nworker stderr:\n{res.get('stderr', '')}"
    if out == "died":
        rc = res.get("returncode")
        how = f"killed by {signal.Signals(-rc).name}" if isinstance(rc, int) and rc < 0 else f"exit status {rc}"
        return f"the worker died ({how}, returncode {rc})\nworker stderr:\n{res.get('stderr', '')}"
    return json.dumps(res)
