"""Three headless runs at once (issue 18, class 8): the reproduction of the demo stall.

Three ``calibkit demo --smoke`` started together on a 2-core machine used to leave one of them
waiting ~600 s in one notebook with the kernel idle. Here all three must finish, none with a
watchdog message (a stalled kernel named and restarted), within a generous bound. Slow: several
minutes on a shared machine (``pytest -m slow tests/test_concurrent_runs.py``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BOUND_S = 1200.0  # a stall waits 600 s per notebook; three smoke demos take ~3-6 min together


@pytest.mark.slow
def test_three_headless_demos_at_once(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("CALIBKIT_AUTO_ACCEPT", None)
    procs, logs = [], []
    t0 = time.monotonic()
    for k in range(3):
        log = open(tmp_path / f"demo{k}.log", "w")
        logs.append(log)
        procs.append(subprocess.Popen([sys.executable, "-m", "calibkit", "demo", "--smoke",
                                       "--out", str(tmp_path / f"demo{k}")], cwd=REPO,
                                      env=env, stdout=log, stderr=subprocess.STDOUT))
    times = []
    for p in procs:
        try:
            p.wait(timeout=max(1.0, BOUND_S - (time.monotonic() - t0)))
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            pytest.fail(f"not finished within {BOUND_S:.0f} s")
        times.append(time.monotonic() - t0)
    for log in logs:
        log.close()
    outs = [(tmp_path / f"demo{k}.log").read_text() for k in range(3)]
    print("three demos at once, finished after", ", ".join(f"{t:.0f} s" for t in times))
    for k, (p, out) in enumerate(zip(procs, outs)):
        assert p.returncode == 0, f"demo {k}:\n{out[-3000:]}"
        assert "watchdog" not in out, f"demo {k}:\n{out[-3000:]}"
        assert "done in" in out and (tmp_path / f"demo{k}/report/report.pdf").is_file(), out
