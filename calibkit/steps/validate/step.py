"""The 08_validate step for the notebook: plan and write the test programme, then validate the
stored logs.

:func:`plan` finds the test cube on the nominal model with the calibration's tracker frame (no
robot needed); :func:`write_programme` writes ``steps/08_validate/iso_test.csv`` and the
pose-test URScript that the controller runs; :func:`analyse` turns the logs in
``raw/08_validate/`` into the :class:`~calibkit.steps.validate.result.ValidationRun`.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.iso9283.conditions import RATED_LOAD_KG
from calibkit.steps.validate.cube import plan_test_cube
from calibkit.steps.validate.programs import write_iso_test

STEP = "08_validate"


def rated_load(cell, model) -> float:
    """100 % load, kg: ``tolerances``-free cell.yaml ``tool.rated_load_kg``, else the robot's
    data sheet (:data:`RATED_LOAD_KG`)."""
    tool = cell.config.get("tool") or {}
    return float(tool.get("rated_load_kg", RATED_LOAD_KG.get(model.name, 0.0)))


def plan(cell, source, workspace=None, target_normal=None):
    """The largest ISO test cube in the workspace of interest, facing the tracker (the
    calibration's registration), reachable on the nominal model (:func:`plan_test_cube`) with
    every target of its programme (the vAP via points too: shrunk by 10 % steps until they are).

    ``target_normal``: the SMR nest's axis on the tool (default: cell.yaml
    ``instruments.tracker.target_normal``, else the one the Collect step planned with, else
    tool z)."""
    normal = target_normal
    if normal is None:
        normal = (cell.instruments or {}).get("tracker", {}).get("target_normal")
    if normal is None and cell.has_result("03_collect"):
        plan03 = cell.read_result("03_collect").data.get("plan") or {}
        normal = (plan03.get("instrument") or {}).get("target_normal")
    if normal is None:
        normal = (0.0, 0.0, 1.0)
    res = source.result
    load = rated_load(cell, cell.model())
    return plan_test_cube(cell.model(), res.instrument2base, res.target2tool[0],
                          workspace=workspace, target_normal=np.asarray(normal, float),
                          verify=lambda p: _programme_reachable(p, res, load))


def _programme_reachable(plan_, result, load_kg: float) -> bool:
    """Whether the nominal inverse kinematics reaches every target of the programme (the vAP
    via points lie 100 mm outside the cube: on some cells out of reach of the largest cube)."""
    from calibkit.core.errors import CalibkitError
    from calibkit.steps.validate.programs import iso_test_table

    try:
        iso_test_table(plan_, result, load_kg)
    except CalibkitError as e:
        if "inverse kinematics failed" in e.what:
            return False
        raise
    return True


def write_programme(cell, plan_, source, n_cycles: int, n_samples: int = 60) -> list:
    """Write the test programme into ``steps/08_validate`` (:func:`write_iso_test`)."""
    return write_iso_test(cell.step_dir(STEP), plan_, source.result,
                          rated_load(cell, cell.model()), n_cycles, n_samples)


def analyse(cell, files, source):
    """The validation of the stored logs (:func:`calibkit.steps.validate.logs.validation_run`)."""
    from calibkit.steps.validate.logs import validation_run

    model = cell.model()
    return validation_run(files, source, model, rated_load(cell, model))


def result_tables(run) -> list:
    """The step's tables for the notebook, mm: before vs after per condition, AP/RP per pose
    (reference condition), vAP, stabilisation, paths, drift, the real-data cubes — each that
    was measured."""
    import pandas as pd

    from calibkit.steps.validate.tables import pose_test_table

    out = []
    if run.pose_tests:
        out.append(run.table().round(3))
        out.extend(pose_test_table(t).round(3) for t in run.reference)
    if run.vap:
        out.append(pd.DataFrame({w: {k: v["vAP_p"] * 1e3 for k, v in d.items()}
                                 for w, d in run.vap.items()}).rename_axis("vAP_p [mm]"))
    if run.settling:
        out.append(pd.DataFrame({k: {"stabilisation time s": s["stabilization_time_s"],
                                     "overshoot mm": s["overshoot_m"] * 1e3,
                                     "peak after in-position mm": s["peak_after_m"] * 1e3}
                                 for k, s in run.settling.items()}).T.round(4))
    if run.paths:
        out.append(pd.DataFrame({(n, w): {k + " [mm]": v * 1e3 for k, v in
                                          pt.characteristics().items() if k in ("AT_p", "RT_l")}
                                 for n, d in run.paths.items() for w, pt in d.items()}).T.round(3))
    if run.drift:
        out.append(pd.DataFrame({w: {"dAP_p mm": d["dAP_p"] * 1e3, "dRP_l mm": d["dRP_l"] * 1e3}
                                 for w, d in run.drift.items()}).round(4))
    if run.real_data:
        out.append(run.real_data["cubes"].describe().round(3))
        out.append(run.real_data["centres"].round(3))
        out.append(pd.Series(run.real_data["cannot"], name="these data cannot give"))
    return out


def result_figures(run) -> list:
    """The step's matplotlib figures of what was measured (before vs after, clusters,
    stabilisation, drift)."""
    from calibkit.steps.validate.figures import (plot_before_after, plot_clusters, plot_drift,
                                           plot_settling)

    out = []
    if run.pose_tests:
        out += [plot_before_after(run.table()), plot_clusters(run.reference, run.plan.cube)]
    if run.settling:
        out.append(plot_settling(run.settling))
    if run.drift:
        out.append(plot_drift({{"before": "nominal", "after": "calibrated"}[w]: d
                               for w, d in run.drift.items()}))
    return out


def attained_scene(run, model, magnify: float = 1000.0):
    """The calibrated clusters on the robot in 3D (error vectors × ``magnify``), or a note when
    no P1..P5 test was logged."""
    from IPython.display import Markdown

    from calibkit.steps.validate.figures import cube_scene

    if not run.pose_tests:
        return Markdown("No P1 … P5 pose test logged: no cube scene.")
    after = run.reference[1]
    return cube_scene(model, run.plan, attained=after.attained, commanded=after.commanded,
                      instrument2base=run.source.result.instrument2base,
                      magnify=magnify).show()


def verdict_line(run, cell) -> str:
    """One line: the verdict and the numbers it rests on."""
    v = run.summary(cell.tolerances)
    gap = run.gap()["message"] + "\n" if run.pose_tests else ""

    def mm(x, d=3):
        return "n/a" if x is None else f"{x:.{d}f} mm"

    return (f"{gap}verdict: {v['verdict'].upper()} (mean error after "
            f"{mm(v['mean_error_after_mm'])}, goal {v['accuracy_goal_mm']} mm; RP "
            f"{mm(v['rp_after_mm'], 4)}, goal {v['repeatability_goal_mm']} mm)")


def test_poses(run):
    """Joint targets of the test poses (for the "not used to fit" check), or None."""
    if run.plan is not None:
        return run.plan.q_nominal
    return run.real_data.get("q") if run.real_data else None
