"""A watchdog for headless notebook runs: a kernel that sits idle on a cell that should be
running is noticed within seconds, named, and killed (the caller restarts once or fails).

Issue 18, class 8: on a busy machine a notebook could wait the whole cell timeout (600 s)
with the kernel idle — no message on iopub, no CPU — and the client waiting. The
:class:`WatchedClient` records the time of the last kernel message and the cell being run;
:class:`Watchdog` (a thread) checks every second: no iopub message *and* no kernel CPU
(psutil, the kernel and its children) for :data:`IDLE_S` while a cell is pending (or while the
kernel starts) is a stall. It then kills the kernel process, so that nbclient's own liveness
poll ends ``execute`` with a ``DeadKernelError``; :attr:`Watchdog.message` names the notebook
and cell. It also prints a progress line every :data:`PROGRESS_S` of a long cell, so a run
never sits silently.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

from nbclient import NotebookClient

IDLE_S = 30.0  # no iopub message and no kernel CPU for this long while a cell runs: a stall
STARTUP_S = 90.0  # a kernel that has not started its first cell after this long, idle
PROGRESS_S = 60.0  # a "still running" line this often during a long cell


class WatchedClient(NotebookClient):
    """nbclient's client, recording the cell being run and the time of the last message."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.last_msg = time.monotonic()
        self.cell_index: int | None = None
        self.cell_source = ""
        self.cell_started = 0.0
        self.on_cell_execute = self._cell_execute
        # nbclient's on_cell_complete fires when the request is *sent*; on_cell_executed on reply
        self.on_cell_executed = self._cell_complete

    def _cell_execute(self, cell, cell_index, **_):
        self.cell_index, self.cell_source = cell_index, cell.get("source", "")
        self.cell_started = self.last_msg = time.monotonic()

    def _cell_complete(self, cell, cell_index, **_):
        self.cell_index = None
        self.last_msg = time.monotonic()

    def nb_finished(self) -> bool:
        """Every code cell has run: nothing is pending."""
        return all(c.get("execution_count") is not None for c in self.nb.cells
                   if c.get("cell_type") == "code")

    def process_message(self, msg, cell, cell_index):
        self.last_msg = time.monotonic()
        return super().process_message(msg, cell, cell_index)


def _kernel_pid(client) -> int | None:
    km = getattr(client, "km", None)
    prov = getattr(km, "provisioner", None)
    pid = getattr(prov, "pid", None) or getattr(getattr(prov, "process", None), "pid", None)
    return pid or getattr(getattr(km, "kernel", None), "pid", None)


def _cpu_seconds(pid: int | None) -> float | None:
    if pid is None:
        return None
    try:
        import psutil

        p = psutil.Process(pid)
        procs = [p] + p.children(recursive=True)
        return sum(sum(q.cpu_times()[:2]) for q in procs)
    except Exception:  # noqa: BLE001 - no psutil, or the process is gone
        return None


class Watchdog(threading.Thread):
    """Watch a :class:`WatchedClient` while it executes (use as a context manager).

    Parameters
    ----------
    client : WatchedClient
    name : str
        The notebook's name, for messages.
    idle_s, startup_s, progress_s : float
    out : file
        Where progress lines go (default stderr).
    """

    def __init__(self, client, name: str, idle_s: float | None = None,
                 startup_s: float | None = None, progress_s: float | None = None, out=None):
        super().__init__(daemon=True, name=f"calibkit-watchdog-{name}")
        self.client, self.nb_name = client, name
        self.idle_s = IDLE_S if idle_s is None else idle_s  # module values read now (tests)
        self.startup_s = STARTUP_S if startup_s is None else startup_s
        self.progress_s = PROGRESS_S if progress_s is None else progress_s
        self.out = out or sys.stderr
        self.stop = threading.Event()
        self.fired = False
        self.message = ""

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.join(timeout=5)
        return False

    def run(self):
        c = self.client
        t0 = time.monotonic()
        cpu_mark, cpu_last, progress_last = t0, None, t0
        while not self.stop.wait(1.0):
            now = time.monotonic()
            cpu = _cpu_seconds(_kernel_pid(c))
            if cpu is not None and (cpu_last is None or cpu - cpu_last > 0.05):
                cpu_mark = now
            cpu_last = cpu if cpu is not None else cpu_last
            idle = min(now - c.last_msg, now - cpu_mark if cpu is not None else now - c.last_msg)
            if c.cell_index is not None:
                where = f"cell {c.cell_index}: {_head(c.cell_source)}"
                if idle > self.idle_s:
                    return self._fire(f"the kernel sat idle for {idle:.0f} s (no message, no CPU) "
                                      f"on {where}")
                if now - c.cell_started > self.progress_s and now - progress_last > self.progress_s:
                    print(f"    … {self.nb_name} still running {where} "
                          f"({now - c.cell_started:.0f} s)", file=self.out, flush=True)
                    progress_last = now
            elif now - t0 > self.startup_s and idle > self.idle_s and not c.nb_finished():
                return self._fire(f"the kernel has not run a cell {now - t0:.0f} s after start, idle")

    def _fire(self, why: str):
        self.message = f"notebook {self.nb_name}: {why}"
        self.fired = True
        pid = _kernel_pid(self.client)
        if pid is not None:
            try:
                os.kill(pid, signal.SIGKILL)  # nbclient's liveness poll then ends execute()
            except OSError:
                pass


def _head(source: str) -> str:
    lines = [ln.strip() for ln in str(source).splitlines() if ln.strip()]
    text = lines[0] if lines else ""
    return text if len(text) <= 80 else text[:77] + "..."

