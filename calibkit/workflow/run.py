"""``calibkit run``: execute a cell's notebooks headless, real or virtual, and build its report.

The notebooks are the procedure (one code path each, real or virtual cell); this runs them in
checklist order with nbclient, as a commissioning engineer would in JupyterLab, and stops at the
first step that cannot go on, naming it and the missing input. Manual checklist items are
ticked by the script and recorded as such; on a real cell the *safety* items
(:data:`calibkit.workflow.ui.SAFETY_ITEMS`) are ticked only when the operator confirms them
(``--confirm ITEM,...`` or ``--confirm all``, recorded with ``--operator``'s name).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Iterable

from calibkit.cell import STEPS, Cell
from calibkit.core.errors import CalibkitError
from calibkit.inputs import step_name

__all__ = ["run_cell", "select_steps"]


def select_steps(step: str | None = None, from_step: str | None = None,
                 skip: Iterable[str] = ()) -> list[str]:
    """The steps a run executes, in checklist order: one (``step``), those from ``from_step``
    on, or all; minus ``skip``."""
    if step is not None and from_step is not None:
        raise CalibkitError("Give --step or --from, not both.",
                            fix="--step S runs one step, --from S that step and the later ones.")
    skipped = {step_name(s) for s in skip}
    if step is not None:
        out = [step_name(step)]
    elif from_step is not None:
        out = STEPS[STEPS.index(step_name(from_step)):]
    else:
        out = list(STEPS)
    return [s for s in out if s not in skipped]


def run_cell(cell: Cell | str | os.PathLike, steps: Iterable[str] | None = None,
             smoke: bool = False, confirm: Iterable[str] = (), operator: str | None = None,
             report: bool = True, out_dir: str | os.PathLike | None = None,
             echo=print) -> dict:
    """Execute the notebooks of ``steps`` on a cell, headless, then build the report.

    Parameters
    ----------
    cell : Cell or path-like
    steps : iterable of str, optional
        Steps to run, in checklist order (default all; see :func:`select_steps`).
    smoke : bool
        Small, fast sizes (the notebooks' smoke mode).
    confirm : iterable of str
        Manual safety items the operator confirms (``"all"`` for every one).
    operator : str, optional
        Who confirms them (recorded with each tick; default ``cell.yaml``'s ``site.operator``).
    report : bool
        Build ``CELL/report/report.pdf`` at the end.
    out_dir : path-like, optional
        Where the executed notebooks go (default ``CELL/report/notebooks``).
    echo : callable
        Progress lines (default ``print``).

    Returns
    -------
    dict
        ``executed`` (list of Path), ``timings`` ({step: s}), ``report`` (Path or None).

    Raises
    ------
    CalibkitError
        The first step that failed, with its notebook's error (a missing input names the
        ``calibkit import`` command to run).
    """
    from calibkit.workflow.demo import execute_notebook, list_notebooks

    cell = cell if isinstance(cell, Cell) else Cell.open(cell)
    steps = list(steps) if steps is not None else list(STEPS)
    nbs = {p.stem: p for p in list_notebooks()}
    out_dir = Path(out_dir) if out_dir is not None else cell.path / "report" / "notebooks"
    out_dir.mkdir(parents=True, exist_ok=True)
    confirm = [c.strip() for c in confirm if c and c.strip()]
    site_operator = (cell.config.get("site") or {}).get("operator")
    env = {"CALIBKIT_CELL": str(cell.path.resolve()), "CALIBKIT_SMOKE": "1" if smoke else "0",
           "CALIBKIT_AUTO_ACCEPT": "1", "CALIBKIT_CONFIRM": ",".join(confirm),
           "CALIBKIT_OPERATOR": operator or site_operator or ""}
    executed, timings = [], {}
    kind = "virtual" if cell.virtual_seed is not None else "real"
    echo(f"calibkit run: {kind} cell {cell.name} at {cell.path} "
         f"({'smoke' if smoke else 'full'} mode): {', '.join(steps)}")
    for step in steps:
        if step not in nbs:
            raise CalibkitError(f"No notebook for step {step}.", where=str(cell.path),
                                fix="use a step that has a notebook: calibkit.cell.STEPS.")
        t0 = time.perf_counter()
        echo(f"  {step} ...", end="", flush=True) if echo is print else echo(f"  {step} ...")
        out = out_dir / f"{step}.ipynb"
        try:
            execute_notebook(nbs[step], out, env=env)
        except CalibkitError as e:
            if echo is print:
                print(" failed")
            raise CalibkitError(f"Step {step} did not complete. {e.what}",
                                where="; ".join(w for w in (e.where, str(out)) if w),
                                fix=e.fix or f"open {out} to see the failing cell.") from e
        timings[step] = time.perf_counter() - t0
        executed.append(out)
        if echo is print:
            print(f" done ({timings[step]:.0f} s)", flush=True)
        else:
            echo(f"  {step} done ({timings[step]:.0f} s)")
    pdf = None
    if report:
        from calibkit.workflow.report_builder import build_report

        pdf = build_report(cell)
        from calibkit.report.check import page_count

        echo(f"report: {pdf} ({page_count(pdf)} pages)")
    return {"executed": executed, "timings": timings, "report": pdf}
