"""The virtual operator of Collect (03): runs the plan the step wrote on the virtual robot and
stores what the laser tracker software exports with the robot's joint log.

What a real engineer does: load ``steps/03_collect/plan.csv`` (or ``plan.script``) on the
controller, warm the robot up, run the fitting poses then the hold-out poses with the tracker
following the SMR, export. Here the virtual cell (:mod:`calibkit.sim`) does it, with the tool's
true payload mounted; the export is calibkit's measurement CSV (kind ``measurements``, roles
``train`` and ``validation``, ``docs/formats/03_collect.md#measurements``).
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import CellError
from calibkit.inputs import store_input

__all__ = ["virtual_cell", "measure", "produce", "write_sample"]

STEP = "03_collect"
WARM_UP_S = 2 * 3600.0


def virtual_cell(cell, **kw):
    """The virtual cell as the earlier steps left it, with the tool's true payload mounted
    (:func:`calibkit.sim.tool.true_tool`; ``payload_kg=`` etc. override)."""
    from calibkit.workflow.scenarios import open_virtual_cell
    from calibkit.sim.tool import true_tool

    tool = true_tool(cell.virtual_seed)
    kw.setdefault("payload_kg", float(tool["mass_kg"]))
    kw.setdefault("payload_com", tuple(np.asarray(tool["com"], float)))
    kw.setdefault("payload_inertia", np.asarray(tool["inertia"], float))
    return open_virtual_cell(cell, **kw)


def measure(cell, plans: dict, *, warm_up_s: float = WARM_UP_S, vcell=None,
            progress: bool = False, leak_validation_poses: int = 0) -> dict:
    """Run joint targets on the virtual cell; store each role's export in ``raw/03_collect/``.

    Parameters
    ----------
    plans : dict role -> (N, n) array
        Joint targets per role (``"train"``, ``"validation"``), rad / m.
    warm_up_s : float
        Warm-up before measuring, s.
    vcell : calibkit.sim.VirtualCell, optional
        Reuse a virtual cell (its clock and thermal state carry on).
    leak_validation_poses : int
        The training scenario ``validation_leak``: the ``train`` export also holds the first
        this many ``validation`` rows (the operator exported the session into one file).

    Returns
    -------
    dict role -> raw name
    """
    if vcell is None:
        from calibkit.workflow.scenarios import apply_to_vcell

        vc = apply_to_vcell(cell, virtual_cell(cell), session=STEP)  # a bump during the session
    else:
        vc = vcell
    if warm_up_s > 0:
        vc.warm_up(warm_up_s)
    import pandas as pd

    names, dfs = {}, {}
    for role, q in plans.items():
        dfs[role] = vc.measure_poses(np.asarray(q, float), unidirectional=True, progress=progress)
    if leak_validation_poses and {"train", "validation"} <= set(dfs):
        tr, va = dfs["train"], dfs["validation"]
        leaked = va[va["pose"].isin(va["pose"].unique()[:leak_validation_poses])].copy()
        leaked["pose"] = leaked["pose"] - leaked["pose"].min() + tr["pose"].max() + 1
        dfs["train"] = pd.concat([tr, leaked], ignore_index=True)
    for role, df in dfs.items():
        tmp = cell.path / "raw" / f".collect_{role}.export"
        try:
            vc.to_csv(df, tmp)
            names[role] = store_input(cell, STEP, "measurements", tmp.read_bytes(),
                                      f"tracker_{role}.csv", role=role,
                                      source="virtual cell (laser tracker + robot joint log)")
        finally:
            tmp.unlink(missing_ok=True)
    return names


def produce(cell, warm_up_s: float = WARM_UP_S, progress: bool = False, **_) -> list[str]:
    """Run ``steps/03_collect/plan.csv`` (fit poses -> ``train``, hold-out -> ``validation``)."""
    from calibkit.io.plan_csv import read_plan_csv

    path = cell.step_dir(STEP) / "plan.csv"
    if not path.is_file():
        raise CellError("The virtual robot has no plan to run.", where=str(path),
                        fix="plan the poses first (notebook 03's plan cell, "
                            "calibkit.steps.collect.step.plan).")
    p = read_plan_csv(path)
    role = np.asarray(p["role"])
    plans = {"train": p["q"][role == "fit"], "validation": p["q"][role == "holdout"]}
    from calibkit.workflow import scenarios

    leak = int(scenarios.notebook_parameters(cell, STEP).get("leak_validation_poses", 0))
    names = measure(cell, {k: v for k, v in plans.items() if len(v)}, warm_up_s=warm_up_s,
                    progress=progress, leak_validation_poses=leak)
    return list(names.values())


def write_sample(out_dir, seed: int = 7) -> dict:
    """The recorded session of ``sample_data/03_collect/`` (:func:`calibkit.workflow.sample.
    write_sample_data`): file name -> sha256."""
    from calibkit.workflow.sample import write_sample_data

    return write_sample_data(out_dir, seed=seed)


def open_plain(cell, **kw):
    """The virtual cell as the earlier steps left it, nothing mounted unless given (what
    ``calibkit.steps.collect.step.virtual_cell`` gave notebooks 06 and 08 before the file boundary)."""
    from calibkit.workflow.scenarios import open_virtual_cell

    if cell.virtual_seed is None:
        raise CellError("This is a real cell: there is no virtual cell to measure with.",
                        where=str(cell.path), fix="import the cell's files instead "
                        "(`calibkit import CELL STEP FILE...`).")
    return open_virtual_cell(cell, **kw)
