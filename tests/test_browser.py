"""The real-browser test: notebook 04 in JupyterLab, in Debian's Chromium, driven by Playwright.

What the headless notebook tests cannot see: that the widgets (checklist, Accept) really render
in JupyterLab and answer clicks, and that the meshcat view draws something in a WebGL canvas.
The test builds a fresh virtual cell through notebooks 00..03 headless (``conftest.
NotebookRunner``), starts JupyterLab on loopback (random port and token, temporary root,
settings and runtime folders) with ``CALIBKIT_CELL`` pointing at that cell, opens a copy of
``04_identify.ipynb`` in Chromium, runs all cells from the Run menu, then checks: no cell
failed, every code cell ran, the checklist and Accept widgets are there, ticking the manual
items enables Accept and clicking it writes the step's result, and the meshcat canvas is not
blank (its screenshot against the same page with the drawn objects deleted: same camera,
background and grid). Screenshots are
kept in the test's temporary folder (printed; see them with ``pytest -s``).

Chromium is Debian's (``/usr/bin/chromium``, installed by ``.ci/run``); Playwright's own browser
download is not used. Without Chromium the test skips, except in CI (``CI=true``) where it fails.
Every wait has a timeout and the server, its kernel and the browser are shut down at the end.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = Path(os.environ.get("CALIBKIT_CHROMIUM", "/usr/bin/chromium"))
# Headless as root on a machine with no GPU and only loopback: no sandbox, no background
# connections (refused, and slow to fail), WebGL through SwiftShader (software).
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--use-gl=angle", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader"]
NOTEBOOK = "04_identify.ipynb"
STEP = "04_identify"
SERVER_START_S = 90       # JupyterLab answering /api/status
RUN_ALL_S = 240          # Run All Cells until every code cell has its execution count
ACTION_MS = 30_000        # any single browser action or wait
RENDER_S = 20             # the meshcat canvas drawing something
VIEWPORT = {"width": 1400, "height": 1000}
# The canvas is "not blank" when this fraction of its pixels differs from the same view with
# nothing drawn (the robot alone covers several percent of it).
MIN_CHANGED_FRACTION = 0.003  # the robot alone covers ~0.9 % of the default view


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def _unavailable(reason: str):
    """Skip with the reason; in CI the browser test must run, so fail instead."""
    if _in_ci():
        pytest.fail(f"{reason} — CI=true, so the browser test must run (.ci/run installs "
                    "chromium with apt-get).", pytrace=False)
    pytest.skip(reason)


@pytest.fixture
def chromium() -> Path:
    """Debian's Chromium and the playwright package, or a skip (a failure in CI)."""
    if not (CHROMIUM.is_file() and os.access(CHROMIUM, os.X_OK)):
        how = ("`apt-get update && apt-get install -y chromium`" if shutil.which("apt-get")
               else "your system's chromium package")
        if hasattr(os, "geteuid") and os.geteuid() != 0:
            how += " as root"
        _unavailable(f"Chromium not found at {CHROMIUM}: install it with {how} "
                     "(or set CALIBKIT_CHROMIUM)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError as exc:
        _unavailable(f"the playwright package is not importable ({exc}): "
                     "`.venv/bin/pip install -r environment.txt`")
    return CHROMIUM


# ------------------------------------------------------------------------------ the server


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux /proc), e.g. the server's kernels."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
        except (OSError, IndexError, ValueError):
            continue
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


class LabServer:
    """JupyterLab on 127.0.0.1 over ``root``, its state in ``work`` (config, settings,
    workspaces, runtime), the kernels seeing ``env``. Use as a context manager."""

    def __init__(self, root: Path, work: Path, env: dict[str, str]):
        self.root, self.work = root, work
        self.port = _free_port()
        self.token = secrets.token_hex(16)
        self.base = f"http://127.0.0.1:{self.port}"
        self.log_path = work / "jupyterlab.log"
        self.env = dict(os.environ)
        self.env.update(env)
        for var, sub in [("JUPYTER_CONFIG_DIR", "config"), ("JUPYTER_DATA_DIR", "data"),
                         ("JUPYTER_RUNTIME_DIR", "runtime"), ("IPYTHONDIR", "ipython"),
                         ("JUPYTERLAB_SETTINGS_DIR", "settings"),
                         ("JUPYTERLAB_WORKSPACES_DIR", "workspaces")]:
            self.env[var] = str(work / sub)
            (work / sub).mkdir(parents=True, exist_ok=True)
        settings = work / "settings" / "@jupyterlab"
        # Every cell attached to the DOM (no windowing: all outputs are there to check), and
        # no news or update checks (no network; no toast over the notebook).
        self._setting(settings / "notebook-extension" / "tracker.jupyterlab-settings",
                      {"windowingMode": "none"})
        self._setting(settings / "apputils-extension" / "notification.jupyterlab-settings",
                      {"fetchNews": "false", "checkForUpdates": False})
        self.proc: subprocess.Popen | None = None
        self._log = None

    @staticmethod
    def _setting(path: Path, value: dict) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(value), encoding="utf-8")

    def _api(self, method: str, path: str, timeout: float = 5.0, body: dict | None = None):
        req = urllib.request.Request(self.base + path, method=method,
                                     data=None if body is None else json.dumps(body).encode(),
                                     headers={"Authorization": f"token {self.token}",
                                              "Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=timeout) as resp:
            body = resp.read()
        return json.loads(body) if body else None

    def start_kernel(self, notebook: str) -> str:
        """Start the session (a python3 kernel) of ``notebook`` before the page opens it, so the
        page attaches to it instead of racing to start one of its own."""
        session = self._api("POST", "/api/sessions", timeout=60.0, body={
            "path": notebook, "name": notebook, "type": "notebook",
            "kernel": {"name": "python3"}})
        return session["kernel"]["id"]

    def log_tail(self, n: int = 4000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-n:]
        except OSError:
            return "(no server log)"

    def __enter__(self) -> "LabServer":
        cmd = [sys.executable, "-m", "jupyterlab", "--no-browser",
               "--ServerApp.open_browser=False", "--ServerApp.ip=127.0.0.1",
               f"--ServerApp.port={self.port}", "--ServerApp.port_retries=0",
               f"--IdentityProvider.token={self.token}", f"--ServerApp.root_dir={self.root}"]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            cmd.append("--allow-root")
        self._log = open(self.log_path, "wb")
        # Its own process group, so the whole tree can be ended whatever happens.
        self.proc = subprocess.Popen(cmd, cwd=self.root, env=self.env, stdin=subprocess.DEVNULL,
                                     stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        deadline = time.monotonic() + SERVER_START_S
        while True:
            if self.proc.poll() is not None:
                self.__exit__(None, None, None)
                pytest.fail(f"JupyterLab exited with {self.proc.returncode}:\n{self.log_tail()}")
            try:
                self._api("GET", "/api/status", timeout=2.0)
                return self
            except OSError:
                pass
            if time.monotonic() > deadline:
                self.__exit__(None, None, None)
                pytest.fail(f"JupyterLab did not answer within {SERVER_START_S} s:\n"
                            f"{self.log_tail()}")
            time.sleep(0.5)

    def __exit__(self, *exc) -> None:
        if self.proc is None:
            return
        # Kernels run in sessions of their own: note them before the server goes.
        kernels = [p for p in _descendants(self.proc.pid) if _is_kernel(p)]
        if self.proc.poll() is None:
            try:
                self._api("POST", "/api/shutdown", timeout=10.0)  # shuts the kernels down too
            except OSError:
                pass
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                for sig, wait in ((signal.SIGTERM, 10), (signal.SIGKILL, 10)):
                    try:
                        os.killpg(self.proc.pid, sig)
                        self.proc.wait(timeout=wait)
                        break
                    except (ProcessLookupError, subprocess.TimeoutExpired):
                        continue
        for pid in kernels:
            if _is_kernel(pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        if self._log is not None:
            self._log.close()
        self.proc = None


def _is_kernel(pid: int) -> bool:
    try:
        return b"ipykernel" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


# ------------------------------------------------------------------------------ the page

# The run is over when the kernel is idle and nothing is queued, and either every code cell
# has its execution count or some output holds a traceback (Run All stops there).
_RUN_STATE_JS = """() => {
  const cells = [...document.querySelectorAll('.jp-Notebook .jp-CodeCell')];
  const prompts = cells.map(c => (c.querySelector('.jp-InputPrompt') || {}).textContent || '');
  const status = (document.querySelector('.jp-Notebook-ExecutionIndicator') || {dataset: {}})
                   .dataset.status;
  const failed = [...document.querySelectorAll(
      '.jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"]')]
      .some(e => /Traceback|[A-Za-z]+Error:/.test(e.textContent));
  if (status !== 'idle' || prompts.some(p => p.includes('*'))) return null;
  if (failed) return 'failed';
  return cells.length && prompts.every(p => /\\[\\d+\\]/.test(p)) ? 'done' : null;
}"""


def _pixels(png: bytes) -> np.ndarray:
    import io

    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _changed_fraction(img: np.ndarray, empty: np.ndarray) -> float:
    """Fraction of pixels that differ (any channel by more than 24/255) from the empty scene
    under every alignment within ±1 px: the two screenshots can be a pixel apart (481 vs 480
    rows), which shifts the grid lines; only what was drawn differs under every shift."""
    h, w = min(img.shape[0], empty.shape[0]) - 2, min(img.shape[1], empty.shape[1]) - 2
    core = img[1:h + 1, 1:w + 1]
    diff = np.min([np.abs(core - empty[dy:dy + h, dx:dx + w]).max(axis=2)
                   for dy in range(3) for dx in range(3)], axis=0)
    return float((diff > 24).mean())


def _emptied_scene_png(browser, srcdoc: str, size: dict) -> bytes:
    """The same meshcat page (camera, background, grid, legend) at the same size, with
    everything calibkit drew under ``/meshcat`` deleted: what a blank view would look like."""
    page = browser.new_page(viewport={"width": round(size["width"]),
                                      "height": round(size["height"])})
    try:
        page.set_default_timeout(ACTION_MS)
        page.set_content(srcdoc, wait_until="load")
        canvas = page.locator("canvas").first
        canvas.wait_for(state="visible")
        page.evaluate("() => { viewer.handle_command({type: 'delete', path: '/meshcat'}); "
                      "viewer.set_dirty(); }")
        page.wait_for_timeout(1000)  # a few animation frames
        return canvas.screenshot()
    finally:
        page.close()


def test_notebook_04_in_jupyterlab_in_chromium(chromium, virtual_cell_factory, notebook_runner,
                                               repo_root, tmp_path, record_property):
    """Notebook 04 runs in JupyterLab in Chromium: no errors, widgets rendered and live
    (tick, Accept writes the result), the meshcat canvas shows the robot."""
    from playwright.sync_api import expect, sync_playwright

    expect.set_options(timeout=ACTION_MS)  # the widgets answer through the kernel
    t_start = time.perf_counter()
    cell = virtual_cell_factory("browser_cell")
    runner = notebook_runner(cell)
    before = [p for p in runner.notebooks if p.name < NOTEBOOK]
    assert before and before[-1].name.startswith("03_"), [p.name for p in before]
    runner.run_through(before[-1])      # 00..03 headless: 04's prerequisites
    t_cell = time.perf_counter()

    root, shots = tmp_path / "lab_root", tmp_path / "screenshots"
    root.mkdir()
    shots.mkdir()
    shutil.copy(repo_root / "notebooks" / NOTEBOOK, root / NOTEBOOK)
    print(f"\nbrowser test screenshots: {shots}")
    record_property("screenshots", str(shots))
    # Smoke sizes; no auto-accept, so the checklist waits for the clicks below.
    env = {"CALIBKIT_CELL": str(cell.path), "CALIBKIT_SMOKE": "1", "CALIBKIT_AUTO_ACCEPT": "0",
           "PYTHONPATH": str(repo_root)}  # the kernel imports this checkout's calibkit

    with LabServer(root, tmp_path / "lab", env) as lab, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(chromium), headless=True,
                                     args=CHROMIUM_ARGS, timeout=ACTION_MS)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.set_default_timeout(ACTION_MS)
            page_errors: list[str] = []
            page.on("pageerror", lambda e: page_errors.append(str(e)))
            lab.start_kernel(NOTEBOOK)
            page.goto(f"{lab.base}/lab/tree/{NOTEBOOK}?reset&token={lab.token}",
                      wait_until="domcontentloaded")
            page.locator(".jp-NotebookPanel .jp-CodeCell").first.wait_for(state="visible")
            # The page attached to the kernel (the status bar says so) and it is idle.
            page.get_by_text("Python 3 (ipykernel) | Idle").wait_for(state="visible",
                                                                   timeout=60_000)
            page.locator('.jp-Notebook-ExecutionIndicator[data-status="idle"]').wait_for(
                state="attached")

            # Run > Run All Cells, as a user does; then the first cell is queued or done.
            page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
            page.locator(".lm-Menu-itemLabel").get_by_text("Run All Cells", exact=True).click()
            t_run = time.perf_counter()
            page.locator(".jp-CodeCell .jp-InputPrompt").first.filter(
                has_text=re.compile(r"\[(\*|\d+)\]")).wait_for(state="attached")
            state = page.wait_for_function(_RUN_STATE_JS, timeout=RUN_ALL_S * 1000,
                                           polling=500).json_value()
            t_ran = time.perf_counter()
            page.screenshot(path=str(shots / "lab_after_run_all.png"))

            # No cell failed (the DOM), and every code cell ran (the saved file).
            tracebacks = [t for t in page.locator('.jp-OutputArea-output[data-mime-type='
                                                  '"application/vnd.jupyter.stderr"]')
                          .all_inner_texts() if re.search(r"Traceback|[A-Za-z]+Error:", t)]
            assert state == "done" and not tracebacks, (state, tracebacks, lab.log_tail())
            page.keyboard.press("Control+s")
            saved = root / NOTEBOOK
            deadline = time.monotonic() + ACTION_MS / 1000
            while True:
                nb = json.loads(saved.read_text(encoding="utf-8"))
                code = [c for c in nb["cells"] if c["cell_type"] == "code"]
                if all(c.get("execution_count") for c in code) or time.monotonic() > deadline:
                    break
                time.sleep(0.5)
            assert all(c.get("execution_count") for c in code), "saved notebook: cells not run"
            errors = [o for c in code for o in c.get("outputs", []) if o["output_type"] == "error"]
            assert not errors, [f"{o['ename']}: {o['evalue']}" for o in errors]

            # The widgets rendered: the checklist's boxes and the (still closed) Accept gate.
            assert page.locator(".jupyter-widgets").count() > 5
            boxes = page.locator(".widget-checkbox input[type=checkbox]")
            n_boxes = boxes.count()
            assert n_boxes >= 3, n_boxes
            accept = page.locator("button.widget-button", has_text="Accept")
            expect(accept).to_have_count(1)
            expect(accept).to_be_visible()
            expect(accept).to_be_disabled()
            status = {s.step: s.state for s in cell.status()}
            assert status[STEP] == "not run", status  # nothing written before the click
            page.locator(".widget-checkbox").first.scroll_into_view_if_needed()
            page.locator(".jp-OutputArea-output", has=page.locator(".widget-checkbox")).first \
                .screenshot(path=str(shots / "checklist.png"))

            # The meshcat view: an iframe whose WebGL canvas shows more than an empty scene.
            frame_el = page.locator(".jp-OutputArea-output iframe[srcdoc]").first
            frame_el.scroll_into_view_if_needed()
            canvas = page.frame_locator(".jp-OutputArea-output iframe[srcdoc]").first \
                .locator("canvas").first
            canvas.wait_for(state="visible")
            box = canvas.bounding_box()
            assert box and box["width"] > 100 and box["height"] > 100, box
            empty_png = _emptied_scene_png(browser, frame_el.get_attribute("srcdoc"), box)
            (shots / "meshcat_emptied.png").write_bytes(empty_png)
            empty = _pixels(empty_png)
            deadline = time.monotonic() + RENDER_S
            while True:
                png = canvas.screenshot(path=str(shots / "meshcat_canvas.png"))
                changed = _changed_fraction(_pixels(png), empty)
                if changed > MIN_CHANGED_FRACTION or time.monotonic() > deadline:
                    break
                page.wait_for_timeout(500)
            record_property("meshcat_changed_fraction", round(changed, 4))
            print(f"meshcat canvas {box['width']:.0f}x{box['height']:.0f} px: "
                  f"{changed:.1%} of pixels differ from the same view with nothing drawn")
            assert changed > MIN_CHANGED_FRACTION, (
                f"meshcat canvas looks empty: {changed:.2%} of pixels differ from the same "
                f"scene with nothing drawn; see {shots / 'meshcat_canvas.png'}")
            # And not one flat colour (a canvas whose WebGL context failed).
            assert len(np.unique(_pixels(png).reshape(-1, 3), axis=0)) > 50

            # The widgets answer: tick the manual items, Accept opens, its click writes.
            manual = page.locator(".widget-checkbox input[type=checkbox]:not([disabled])")
            n_manual = manual.count()
            assert 0 < n_manual < n_boxes, (n_manual, n_boxes)
            for k in range(n_manual):
                manual.nth(k).check()
            expect(accept).to_be_enabled()
            accept.click()
            expect(page.get_by_text("accepted: result written")).to_be_visible()
            page.screenshot(path=str(shots / "lab_after_accept.png"))
            assert not page_errors, page_errors
        except BaseException:
            try:  # what the page showed when it failed, for the human reading the log
                page.screenshot(path=str(shots / "failure.png"))
                print(f"failure screenshot: {shots / 'failure.png'}")
            except Exception:
                pass
            raise
        finally:
            browser.close()

    status = {s.step: s.state for s in cell.status()}
    assert status[STEP] == "done", status
    result = cell.read_result(STEP)
    assert result.summary
    checklist = json.loads((cell.step_dir(STEP) / "checklist.json").read_text(encoding="utf-8"))
    assert checklist["accepted"] and checklist["accepted"]["headless"] is False, checklist
    assert all(checklist["accepted"]["items"].values()), checklist["accepted"]["items"]
    print(f"browser test: cell 00..03 {t_cell - t_start:.1f} s, run all {t_ran - t_run:.1f} s, "
          f"total {time.perf_counter() - t_start:.1f} s")
