"""The end-to-end demo: a virtual cell taken through every notebook, then the report.

``calibkit demo --out demo_out`` (and ``make demo``) call :func:`run_demo`; the tests call
:func:`execute_notebook` on each notebook over a temporary cell. This is a feature of a
repository checkout: the notebooks are found in ``notebooks/`` beside the package.

The notebooks run headless with nbclient in a fresh ``python3`` kernel each (the
interpreter running this code), in the ``notebooks/`` folder, with ``CALIBKIT_CELL`` and
``CALIBKIT_SMOKE`` set (see :mod:`calibkit.workflow.notebook` for the conventions). A notebook
that fails stops the run with a :class:`~calibkit.core.errors.CalibkitError` naming the
notebook and the failing cell; the partly executed copy is still written for reading.
"""

from __future__ import annotations

import os
import re
import sys
import time
from pathlib import Path
from typing import Mapping

from calibkit.core.errors import CalibkitError

__all__ = ["NOTEBOOK_PATTERN", "notebooks_dir", "list_notebooks", "execute_notebook", "run_demo"]

#: Notebooks taken by the demo and the tests: ``NN_name.ipynb`` in ``notebooks/``.
NOTEBOOK_PATTERN = re.compile(r"^(\d\d)_[A-Za-z0-9_\-]+\.ipynb$")

#: Seconds a single notebook cell may run before the run is declared hung.
CELL_TIMEOUT_S = 600


def notebooks_dir() -> Path:
    """``notebooks/`` of the repository checkout this package is imported from."""
    nb_dir = Path(__file__).resolve().parents[2] / "notebooks"
    if not nb_dir.is_dir():
        raise CalibkitError(
            "The notebooks folder was not found: the demo runs from a repository checkout.",
            where=str(nb_dir),
            fix="clone the calibkit repository and install it editable (`make demo` does).")
    return nb_dir


def list_notebooks(nb_dir: str | os.PathLike | None = None) -> list[Path]:
    """The ordered notebooks (``NN_*.ipynb``, sorted by name) in ``nb_dir``."""
    d = Path(nb_dir) if nb_dir is not None else notebooks_dir()
    return sorted(p for p in d.iterdir() if p.is_file() and NOTEBOOK_PATTERN.match(p.name))


def _source_head(source: str, lines: int = 3) -> str:
    head = [ln for ln in source.strip().splitlines() if ln.strip()][:lines]
    text = " | ".join(ln.strip() for ln in head)
    return text if len(text) <= 240 else text[:237] + "..."


def _failing_cell(nb) -> tuple[int, dict] | None:
    """(index, cell) of the first code cell whose outputs hold an error."""
    for k, cell in enumerate(nb.cells):
        if cell.get("cell_type") != "code":
            continue
        for out in cell.get("outputs", []):
            if out.get("output_type") == "error":
                return k, cell
    return None


def execute_notebook(path: str | os.PathLike, out_path: str | os.PathLike | None = None,
                     env: Mapping[str, str] | None = None, timeout: int = CELL_TIMEOUT_S,
                     cwd: str | os.PathLike | None = None):
    """Execute one notebook headless, top to bottom.

    Parameters
    ----------
    path : path-like
        The notebook (``.ipynb``).
    out_path : path-like, optional
        Where to write the executed copy (also written when a cell fails).
    env : mapping, optional
        Extra environment variables for the kernel (on top of this process's), e.g.
        ``{"CALIBKIT_CELL": "/tmp/cell", "CALIBKIT_SMOKE": "1"}``.
    timeout : int
        Seconds one cell may run.
    cwd : path-like, optional
        Working directory of the kernel (default: the notebook's folder).

    Returns
    -------
    nbformat.NotebookNode
        The executed notebook.

    Raises
    ------
    CalibkitError
        A cell raised, timed out or killed the kernel; the message names the notebook,
        the cell (index and first lines of its source) and the error.
    """
    import nbformat
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    path = Path(path)
    try:
        nb = nbformat.read(path, as_version=4)
    except Exception as exc:
        raise CalibkitError(f"Cannot read notebook: {exc}", where=str(path),
                            fix="restore it from git (`git checkout -- FILE`).") from exc
    run_dir = Path(cwd) if cwd is not None else path.parent
    kernel_env = dict(os.environ)
    kernel_env.update({k: str(v) for k, v in (env or {}).items()})
    # the kernel imports the same calibkit as this process (a checkout run from elsewhere,
    # another copy installed in the environment)
    here = str(Path(__file__).resolve().parents[2])
    paths = [p for p in kernel_env.get("PYTHONPATH", "").split(os.pathsep) if p]
    kernel_env["PYTHONPATH"] = os.pathsep.join([here] + [p for p in paths if p != here])
    # Headless: no GUI backend; the kernel's inline backend is unaffected.
    kernel_env.setdefault("MPLBACKEND", "Agg")
    config = None
    try:
        import zmq
        from traitlets.config import Config

        if zmq.has("curve"):  # encrypt the kernel's local TCP sockets (CurveZMQ) when possible
            config = Config({"KernelManager": {"transport_encryption": "auto"}})
    except ImportError:  # pragma: no cover
        pass
    from calibkit.workflow.watchdog import Watchdog, WatchedClient

    def _client(nb):
        return WatchedClient(nb, timeout=timeout, kernel_name="python3",
                             resources={"metadata": {"path": str(run_dir)}},
                             allow_errors=False, record_timing=True,
                             # every cell has replied by then: a graceful shutdown only
                             # interrupts an idle kernel ("KeyboardInterrupt caught in kernel")
                             shutdown_kernel="immediate",
                             **({"config": config} if config is not None else {}))

    def _write():
        if out_path is not None:
            out = Path(out_path)
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = out.with_name(out.name + ".tmp")
            nbformat.write(nb, tmp)
            os.replace(tmp, out)

    def _fail(exc, dog):
        _write()
        found = _failing_cell(nb)
        if dog.fired:
            err = f"stalled twice ({dog.message})"
        elif isinstance(exc, CellExecutionError):
            err = f"{exc.ename}: {exc.evalue}"
        elif isinstance(exc, CellTimeoutError):
            err = f"a cell ran longer than {timeout} s"
        else:
            err = "the kernel died (out of memory or a crash in compiled code?)"
        if found is not None:
            index, cell = found
            where = f"{path.name}, cell {index}: {_source_head(cell.get('source', ''))}"
        else:
            where = path.name
        fix = (f"open {path} in Jupyter (`make lab`) and run it to see the full traceback"
               + (f"; the executed copy is {out_path}" if out_path is not None else "") + ".")
        raise CalibkitError(f"Notebook {path.name} failed: {err}", where=where, fix=fix) from exc

    for attempt in (1, 2):  # a stalled kernel (watchdog) is restarted once
        client = _client(nb)
        dog = Watchdog(client, path.name)
        try:
            with dog:
                client.execute(env=kernel_env, cwd=str(run_dir))
            break
        except (CellExecutionError, CellTimeoutError, DeadKernelError) as exc:
            if dog.fired and attempt == 1:
                print(f"\n  watchdog: {dog.message}; restarting the kernel once", file=sys.stderr,
                      flush=True)
                nb = nbformat.read(path, as_version=4)
                continue
            _fail(exc, dog)
    _write()
    return nb


def run_demo(out_dir: str | os.PathLike = "demo_out", smoke: bool = False,
             notebooks: list[str | os.PathLike] | None = None, report: bool = True) -> dict:
    """Create a virtual cell, run every notebook on it in order, build the report.

    Parameters
    ----------
    out_dir : path-like
        Output folder: ``cell/`` (the cell folder, replaced if it exists),
        ``executed/`` (the executed notebooks) and the PDF inside the cell.
    smoke : bool
        Small, fast sizes (what the tests run).
    notebooks : list of path-like, optional
        Run only these notebooks (default: all ``notebooks/NN_*.ipynb`` in order).
    report : bool
        Build the PDF report at the end.

    Returns
    -------
    dict
        ``cell`` (Path), ``executed`` (list of Path), ``report`` (Path or None),
        ``timings`` ({notebook name: seconds}), ``smoke`` (bool).
    """
    from calibkit.cell import Cell

    out_dir = Path(out_dir).resolve()
    nb_paths = [Path(p) for p in notebooks] if notebooks is not None else list_notebooks()
    if not nb_paths:
        raise CalibkitError("No notebooks to run.", where=str(notebooks_dir()),
                            fix="check the checkout: notebooks/NN_*.ipynb are part of it.")
    cell_dir = out_dir / "cell"
    exec_dir = out_dir / "executed"
    exec_dir.mkdir(parents=True, exist_ok=True)
    for old in exec_dir.glob("*.ipynb"):
        old.unlink()
    Cell.create(cell_dir, robot="ur10e", virtual_seed=7, overwrite=True)
    env = {"CALIBKIT_CELL": str(cell_dir), "CALIBKIT_SMOKE": "1" if smoke else "0",
           "CALIBKIT_AUTO_ACCEPT": "1"}  # headless: checklists tick themselves, noted as such
    print(f"calibkit demo: virtual ur10e cell at {cell_dir} "
          f"({'smoke' if smoke else 'full'} mode, {len(nb_paths)} notebooks)", flush=True)
    executed, timings = [], {}
    t_all = time.perf_counter()
    for nb_path in nb_paths:
        out = exec_dir / nb_path.name
        t0 = time.perf_counter()
        print(f"  running {nb_path.name} ...", end="", flush=True)
        try:
            execute_notebook(nb_path, out, env=env)
        except CalibkitError:
            print(" FAILED", flush=True)
            raise
        timings[nb_path.name] = round(time.perf_counter() - t0, 2)
        print(f" {timings[nb_path.name]:.1f} s", flush=True)
        executed.append(out)
    pdf = None
    if report:
        from calibkit.workflow.report_builder import build_report

        pdf = Path(build_report(Cell.open(cell_dir)))
    total = time.perf_counter() - t_all
    print(f"done in {total:.0f} s", flush=True)
    print(f"  cell folder:        {cell_dir}", flush=True)
    print(f"  executed notebooks: {exec_dir}", flush=True)
    if pdf is not None:
        from calibkit.report.check import page_count

        print(f"  report:             {pdf} ({page_count(pdf)} pages; full hashes in "
              f"{pdf.with_name('provenance.json').name})", flush=True)
    return {"cell": cell_dir, "executed": executed, "report": pdf, "timings": timings,
            "smoke": bool(smoke)}


if __name__ == "__main__":  # pragma: no cover - `python -m calibkit.workflow.demo [OUT] [--smoke]`
    argv = sys.argv[1:]
    run_demo(next((a for a in argv if not a.startswith("-")), "demo_out"),
             smoke="--smoke" in argv)
