"""The findings record of a step: what looked wrong, the suspected cause, the action taken.

The record a commissioning engineer writes on a real job, kept with the step's result in
``steps/<step>/findings.json`` (beside ``checklist.json``; the result itself is not rewritten,
so adding findings does not make later steps stale). It names the result it was written for
(``result_sha256``): a finding written before the step was re-run is shown as such.

Written from a notebook (``checklist.accept(save, ..., findings=findings)``, the ``findings``
parameter of each step notebook), or from the command line::

    calibkit findings CELL 01_master --saw "elbow off 0.2 deg at the marks" \\
        --cause joint_zero --action "entered the correction, marks re-checked"

``cause`` is one of :data:`CAUSES` (so that a course can be graded); the text fields are free.
"""

from __future__ import annotations

import datetime as _dt
import json
from typing import Mapping

from calibkit.core.errors import DataError

__all__ = ["CAUSES", "SCHEMA", "parse", "record", "read", "all_findings"]

SCHEMA = "calibkit.findings/1"

#: Causes a finding can name (key: what it means).
CAUSES: dict[str, str] = {
    "none": "nothing wrong found in this step",
    "joint_zero": "a joint's zero (mastering) is wrong",
    "not_warm": "the robot was not warm (thermal drift)",
    "tcp_declared": "the declared TCP (tool drawing) is wrong",
    "payload_declared": "the declared payload (mass, centre of mass) is wrong",
    "handeye_views": "the hand-eye views do not rotate about two axes",
    "tracker_moved": "the instrument moved during the session",
    "target_moved": "the target (SMR) moved on the tool during the session",
    "validation_leak": "hold-out poses were used to fit",
    "collision": "the robot changed after the calibration (collision, bent arm)",
    "other": "something else (say what in --saw)",
}


def parse(findings) -> dict:
    """A findings record from a dict (``saw``, ``cause``, ``action``) or a string
    ``"what looked wrong; cause; action"``; DataError naming the causes for an unknown one."""
    if isinstance(findings, str):
        parts = [p.strip() for p in findings.split(";")]
        if len(parts) != 3:
            raise DataError(f"Findings {findings!r} are not 'what looked wrong; cause; action'.",
                            where="findings", fix="give three parts separated by ';', e.g. "
                            "'elbow 0.2 deg off; joint_zero; entered the correction'.")
        findings = dict(zip(("saw", "cause", "action"), parts))
    if not isinstance(findings, Mapping):
        raise DataError(f"Findings must be a dict or a string, not {type(findings).__name__}.",
                        where="findings", fix="give {'saw': ..., 'cause': ..., 'action': ...}.")
    extra = set(findings) - {"saw", "cause", "action"}
    if extra:
        raise DataError(f"Unknown findings fields {sorted(extra)}.", where="findings",
                        fix="use saw, cause and action.")
    cause = str(findings.get("cause") or "none").strip()
    if cause not in CAUSES:
        raise DataError(f"Unknown cause {cause!r} in the findings.", where="findings",
                        fix="use one of: " + "; ".join(f"{k} ({v})" for k, v in CAUSES.items()))
    return {"saw": str(findings.get("saw") or "").strip(), "cause": cause,
            "action": str(findings.get("action") or "").strip()}


def record(cell, step: str, findings, by: str | None = None) -> dict:
    """Write the findings of ``step`` (replacing earlier ones) and return the record.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    step : str
        A step name (``01_master`` or ``master``).
    findings : dict or str
        See :func:`parse`.
    by : str, optional
        Who wrote them (default cell.yaml ``site.operator``).
    """
    from calibkit.cell import atomic_write_json
    from calibkit.inputs import step_name

    step = step_name(step)
    rec = {"schema": SCHEMA, "step": step, **parse(findings),
           "by": by or (cell.config.get("site") or {}).get("operator") or "",
           "time": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
           "result_sha256": cell._result_sha(step)}
    atomic_write_json(cell.step_dir(step) / "findings.json", rec)
    return rec


def read(cell, step: str) -> dict | None:
    """The findings of ``step`` (with ``current``: written for the step's present result), or
    None."""
    p = cell.path / "steps" / step / "findings.json"
    if not p.is_file():
        return None
    try:
        rec = json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError):
        raise DataError("The findings file is unreadable.", where=str(p),
                        fix="write them again (`calibkit findings CELL STEP ...`).") from None
    rec["current"] = rec.get("result_sha256") == cell._result_sha(step)
    return rec


def all_findings(cell) -> dict[str, dict]:
    """Every step's findings, in checklist order ({step: record})."""
    from calibkit.cell import STEPS

    out = {}
    for s in STEPS:
        r = read(cell, s)
        if r is not None:
            out[s] = r
    return out
