"""Three headless runs at once (issue 18, class 8): the reproduction of the demo stall.

Three ``calibkit demo --smoke`` started together on a 2-core machine used to leave one of them
waiting ~600 s in one notebook with the kernel idle. Here all three must finish, none after a
silent wait, within a generous bound; a watchdog restart (a stalled kernel named and restarted
within seconds) is reported as a warning: the root cause of the stall is still open. Slow: several
minutes on a shared machine (``pytest -m slow tests/test_concurrent_runs.py``).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
import warnings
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
    restarts = [ln.strip() for out in outs for ln in out.splitlines() if "watchdog:" in ln]
    print("three demos at once, finished after", ", ".join(f"{t:.0f} s" for t in times),
          f"; {len(restarts)} watchdog restart(s)", *restarts, sep="\n  ")
    for k, (p, out) in enumerate(zip(procs, outs)):
        assert p.returncode == 0, f"demo {k}:\n{out[-3000:]}"
        assert "done in" in out and (tmp_path / f"demo{k}/cell/report/report.pdf").is_file(), out
        assert "stalled twice" not in out, out
        took = float(re.search(r"done in (\d+) s", out).group(1))
        assert took < 600, f"demo {k} took {took:.0f} s: a silent wait (the cell timeout)"
    # The stall of issue 18 is not cured at its root yet: a kernel still sits idle now and
    # then (1 restart in 3 demos on 2026-12-20). It no longer waits silently: the watchdog names
    # the notebook and cell within IDLE_S and restarts the kernel once. Say so, do not hide it.
    if restarts:
        warnings.warn("headless stall seen and recovered by the watchdog: " + "; ".join(restarts))
