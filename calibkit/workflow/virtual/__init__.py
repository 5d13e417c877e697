"""The virtual operator: on a virtual cell, does what the engineer does on a real one — runs the
step's programme on the (simulated) robot and instruments — and stores what they would export,
as files in ``raw/<step>/`` in exactly the formats a real cell's files have
(:mod:`calibkit.inputs`, ``docs/formats.md``). One module per step; each has
``produce(cell, **options) -> list[str]`` (the raw names it stored).

This is the only place where the steps' workflow meets :mod:`calibkit.sim`; the steps
themselves never import the simulator.
"""

from __future__ import annotations

import importlib

#: Step -> module of its virtual operator (``produce(cell, **options)``).
PRODUCERS: dict[str, str] = {
    "01_master": "calibkit.workflow.virtual.master", "02_warmup": "calibkit.workflow.virtual.warmup",
    "03_collect": "calibkit.workflow.virtual.collect",
    "05_tcp_frames": "calibkit.workflow.virtual.tcp_frames",
    "06_payload": "calibkit.workflow.virtual.payload",
    "07_handeye": "calibkit.workflow.virtual.handeye",
    "08_validate": "calibkit.workflow.virtual.validate",
}


def produce(cell, step: str, **options) -> list[str]:
    """Run the virtual operator of ``step`` on a virtual cell; the raw names it stored."""
    from calibkit.core.errors import CellError
    from calibkit.inputs import step_name

    step = step_name(step)
    if cell.virtual_seed is None:
        raise CellError(f"{step}: this is a real cell; there is no virtual robot to measure.",
                        where=str(cell.path), fix="import the files the cell exported "
                        "(`calibkit import CELL STEP FILE...`).")
    if step not in PRODUCERS:
        raise CellError(f"{step}: the virtual cell has no operator for this step.",
                        where=str(cell.path))
    return importlib.import_module(PRODUCERS[step]).produce(cell, **options)
