"""The pose test programmes: what the robot runs for the ISO 9283 pose test.

:func:`test_programs` writes the sequence P1 → P5 → P4 → P3 → P2 × n cycles as calibkit's ISO
programme CSV and a URScript programme (:mod:`calibkit.iso9283`'s exporter; the Collect step
has no URScript writer), with the nominal joint targets and, given the compensated ones, the
calibrated programme too; :func:`write_test_programs` also writes the Collect step's joint-plan
CSV (:func:`calibkit.poses.write_plan_csv`), so the tooling that runs a Collect plan on the
robot runs the ISO test too.

Units: joint targets rad / m, rated speed rad/s and acceleration rad/s², load kg.
"""

from __future__ import annotations

import numpy as np

from calibkit import iso9283
from calibkit.validate.conditions import RATED_JOINT_ACCEL, RATED_JOINT_SPEED, Condition
from calibkit.validate.cube import CubePlan


def test_programs(plan: CubePlan, joint_names, q_after=None, n_cycles: int = iso9283.POSE_CYCLES,
                  condition: Condition = Condition(), load_kg: float | None = None,
                  rated_speed: float = RATED_JOINT_SPEED, rated_accel: float = RATED_JOINT_ACCEL,
                  base2controller=None) -> dict[str, str]:
    """The pose test programme (P1 → P5 → P4 → P3 → P2 × n cycles) as CSV and URScript.

    Parameters
    ----------
    plan : CubePlan
    joint_names : list of str
    q_after : (5, n) array_like, optional
        Compensated joint targets (the calibrated programme); adds ``*_calibrated`` files.
    n_cycles : int
    condition : Condition
        Speed (and load, recorded) of the programme.
    load_kg : float, optional
    rated_speed, rated_accel : float
        rad/s, rad/s².
    base2controller : (4, 4) array_like, optional
        See :func:`calibkit.iso9283.program_urscript`.

    Returns
    -------
    dict
        File name → text: ``pose_test_nominal.csv``, ``pose_test_nominal.script`` and, with
        ``q_after``, ``pose_test_calibrated.csv``, ``pose_test_calibrated.script``.
    """
    seq = iso9283.pose_sequence(n_cycles)
    labels = [f"P{k + 1}" for k in seq[:, 1]]
    out = {}
    variants = [("nominal", plan.q_nominal)]
    if q_after is not None:
        variants.append(("calibrated", np.asarray(q_after, float)))
    for name, q5 in variants:
        tab = iso9283.program_table(plan.poses[seq[:, 1]], q5[seq[:, 1]], joint_names, labels,
                                    seq[:, 0], condition.speed_fraction, load_kg)
        out[f"pose_test_{name}.csv"] = iso9283.program_csv(
            tab, f"ISO 9283 pose test ({name} joint targets, {condition.label})")
        out[f"pose_test_{name}.script"] = iso9283.program_urscript(
            tab, joint_names, f"iso9283_pose_test_{name}", rated_speed, rated_accel,
            dwell_s=3.0, base2controller=base2controller,
            comment=f"ISO 9283 pose test, {name} joint targets, {condition.label}, "
                    f"{n_cycles} cycles")
    return out


def write_test_programs(directory, plan: CubePlan, joint_names, q_after=None,
                        n_cycles: int = iso9283.POSE_CYCLES, condition: Condition = Condition(),
                        load_kg: float | None = None, **kw) -> list:
    """Write the pose test programmes into ``directory`` (e.g. ``cell.step_dir("08_validate")``).

    Writes the files of :func:`test_programs` and, in the Collect step's joint-plan format
    (:func:`calibkit.poses.write_plan_csv`, role = the ISO point label), ``*_plan.csv``, so the
    tooling that runs a Collect plan on the robot runs the ISO test too.

    Returns
    -------
    list of Path
    """
    from pathlib import Path

    from calibkit.poses import write_plan_csv

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    out = []
    for name, text in test_programs(plan, joint_names, q_after, n_cycles, condition, load_kg,
                                    **kw).items():
        p = d / name
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(p)
        out.append(p)
    seq = iso9283.pose_sequence(n_cycles)
    labels = [f"P{k + 1}" for k in seq[:, 1]]
    variants = [("nominal", plan.q_nominal)] + ([("calibrated", np.asarray(q_after, float))]
                                                if q_after is not None else [])
    for name, q5 in variants:
        out.append(write_plan_csv(d / f"pose_test_{name}_plan.csv", q5[seq[:, 1]], joint_names,
                                  labels, meta={"test": "ISO 9283 pose test (P1 P5 P4 P3 P2)",
                                                "cycles": n_cycles,
                                                "condition": condition.label}))
    return out
