"""The pose test programmes: what the robot runs for the ISO 9283 pose test.

:func:`test_programs` writes the sequence P1 → P5 → P4 → P3 → P2 × n cycles as calibkit's ISO
programme CSV and a URScript programme (:mod:`calibkit.core.iso9283`'s exporter; the Collect step
has no URScript writer), with the nominal joint targets and, given the compensated ones, the
calibrated programme too; :func:`write_test_programs` also writes the Collect step's joint-plan
CSV (:func:`calibkit.steps.collect.poses.write_plan_csv`), so the tooling that runs a Collect plan on the
robot runs the ISO test too.

Units: joint targets rad / m, rated speed rad/s and acceleration rad/s², load kg.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core import iso9283
from calibkit.core.iso9283.conditions import RATED_JOINT_ACCEL, RATED_JOINT_SPEED, Condition
from calibkit.steps.validate.cube import CubePlan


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
        See :func:`calibkit.core.iso9283.program_urscript`.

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
    (:func:`calibkit.steps.collect.poses.write_plan_csv`, role = the ISO point label), ``*_plan.csv``, so the
    tooling that runs a Collect plan on the robot runs the ISO test too.

    Returns
    -------
    list of Path
    """
    from pathlib import Path

    from calibkit.io.plan_csv import write_plan_csv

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


# ---------------------------------------------------------------------- the step's programme file
ISO_TEST = "iso_test.csv"
ISO_MAGIC = "calibkit iso9283 programme v1"
VAP_OFFSET_M = 0.1
LOAD_COM = (0.0, 0.0, 0.05)


def joint_targets(plan: CubePlan, result, tool2base, which: str, load_kg: float,
                  q_seed=None, load_com=LOAD_COM) -> np.ndarray:
    """Joint targets of tool poses: nominal inverse kinematics (``"before"``, what the controller
    does by itself) or the calibration's compensated solution with ``load_kg`` declared
    (``"after"``, :func:`calibkit.core.compensate.compensate_targets`), (M, n) rad / m."""
    import dataclasses

    from calibkit.core.compensate import compensate_targets, inverse_kinematics
    from calibkit.core.errors import CalibkitError

    T = np.asarray(tool2base, float).reshape(-1, 4, 4)
    if q_seed is None:
        q_seed = np.tile(plan.reach.q_ref, (len(T), 1))
    if which == "before":
        q, ok = inverse_kinematics(plan.reach.model, T, q_seed)
        if not ok.all():
            raise CalibkitError(f"Nominal inverse kinematics failed for {int((~ok).sum())} "
                                "targets.", where="joint_targets", fix="Plan a smaller cube.")
        return q
    res = dataclasses.replace(result, payload_kg=float(load_kg),
                              payload_com=np.asarray(load_com, float))
    return compensate_targets(res, T, q_seed)["q"]


def iso_test_table(plan: CubePlan, result, rated_load_kg: float, n_samples: int = 60,
                   load_pcts=(100.0, 10.0)) -> pd.DataFrame:
    """Every target of the ISO 9283 test, with its nominal and compensated joint targets.

    Rows: ``test`` = ``pose`` (P1 … P5, at each load of ``load_pcts``), ``vap`` (the via
    points 100 mm from P1, P2, P4 along base x, y, z, and the point itself, §7.3), ``line``,
    ``circle_large``, ``circle_small`` (the test paths, ``n_samples`` each, §8). Columns:
    ``test, target, point, approach, load_pct, x, y, z`` (tool pose, m), ``rx, ry, rz``
    (rotation vector, rad), ``smr_x, smr_y, smr_z`` (the commanded target position, m), then
    ``nominal_<joint>`` and ``calibrated_<joint>`` (rad / m).
    """
    cube, t_smr = plan.cube, np.asarray(result.target2tool, float)[0]
    blocks = []

    def add(test, names, T, load_pct, q_seed, point=None, approach=None):
        load = rated_load_kg * load_pct / 100.0
        qb = joint_targets(plan, result, T, "before", load, q_seed)
        qa = joint_targets(plan, result, T, "after", load, q_seed)
        tab = iso9283.program_table(T)
        df = pd.DataFrame({"test": test, "target": names,
                           "point": point if point is not None else names,
                           "approach": approach if approach is not None else "",
                           "load_pct": load_pct})
        for c in ("x", "y", "z", "rx", "ry", "rz"):
            df[c] = tab[c].to_numpy()
        smr = np.einsum("mij,j->mi", T[:, :3, :3], t_smr) + T[:, :3, 3]
        for k, c in enumerate("xyz"):
            df[f"smr_{c}"] = smr[:, k]
        for k, j in enumerate(plan.reach.model.joint_names):
            df[f"nominal_{j}"] = qb[:, k]
        for k, j in enumerate(plan.reach.model.joint_names):
            df[f"calibrated_{j}"] = qa[:, k]
        blocks.append(df)

    names = [f"P{k + 1}" for k in range(5)]
    for lp in load_pcts:
        add("pose", names, plan.poses, lp, plan.q_nominal)
    for k in (0, 1, 3):
        T = plan.poses[k]
        vias = []
        for h in range(3):
            via = T.copy()
            via[h, 3] += VAP_OFFSET_M
            vias.append(via)
        add("vap", [f"P{k + 1}_via_{a}" for a in "xyz"], np.array(vias), 100.0,
            np.tile(plan.q_nominal[k], (3, 1)), point=f"P{k + 1}", approach=list("xyz"))
    for name in ("line", "circle_large", "circle_small"):
        pts, _ = (cube.line_path(n_samples) if name == "line"
                  else cube.circle_path(name == "circle_large", n_samples))
        T = cube._poses(pts)
        q_seed, ok = plan.reach.ik(T)
        add(name, [f"{name}_{i:03d}" for i in range(len(T))], T, 100.0, q_seed)
    return pd.concat(blocks, ignore_index=True)


def write_iso_test(directory, plan: CubePlan, result, rated_load_kg: float, n_cycles: int,
                   n_samples: int = 60, **kw) -> list:
    """Write the step's test programme into ``directory`` (``steps/08_validate``).

    ``iso_test.csv`` (:func:`iso_test_table`, with a ``#`` header: cube centre, side, rotation
    and axes, rated load, load centre of mass) — what the engineer, or the virtual operator,
    runs — and the pose-test programmes of :func:`write_test_programs` (URScript, CSV, plan CSV)
    with the nominal and the compensated targets at rated load.

    Returns
    -------
    list of Path
    """
    import json
    from pathlib import Path

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    tab = iso_test_table(plan, result, rated_load_kg, n_samples)
    c = plan.cube
    head = {"centre_m": c.centre.tolist(), "side_m": c.side, "rotation": c.rotation.tolist(),
            "axes": c.axes.tolist(), "rated_load_kg": rated_load_kg,
            "load_com_m": list(LOAD_COM), "n_cycles": int(n_cycles),
            "target2tool_m": np.asarray(result.target2tool, float)[0].tolist(),
            "workspace_m": plan.workspace.tolist()}
    text = (f"# {ISO_MAGIC}; units: m, rad\n# cube: {json.dumps(head)}\n"
            + tab.to_csv(index=False, float_format="%.12g", lineterminator="\n"))
    p = d / ISO_TEST
    p.write_text(text, encoding="utf-8")
    q100 = tab[(tab.test == "pose") & (tab.load_pct == 100.0)]
    q_after = q100[[f"calibrated_{j}" for j in plan.reach.model.joint_names]].to_numpy(float)
    return [p] + write_test_programs(d, plan, plan.reach.model.joint_names, q_after, n_cycles,
                                     load_kg=rated_load_kg, **kw)


def read_iso_test(path) -> tuple[dict, pd.DataFrame]:
    """Read ``iso_test.csv``: (header dict of :func:`write_iso_test`, the targets table)."""
    import json
    from pathlib import Path

    from calibkit.core.errors import DataError

    lines = Path(path).read_text(encoding="utf-8").splitlines()
    if not lines or ISO_MAGIC not in lines[0] or not lines[1].startswith("# cube: "):
        raise DataError("Not an ISO 9283 test programme written by calibkit.", where=str(path),
                        fix="Write it with the 08_validate notebook.")
    head = json.loads(lines[1][len("# cube: "):])
    import io

    tab = pd.read_csv(io.StringIO("\n".join(lines[2:])), keep_default_na=False,
                      na_values=[""])
    tab["approach"] = tab["approach"].fillna("").astype(str)
    return head, tab
