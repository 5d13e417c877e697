"""The Identify step over a cell folder: fit the levels, choose one honestly, export, record.

The level is chosen on the *training* data only, by k-fold cross-validation (the simplest
level within 5 % of the best cross-validated RMS: parsimony), and then reported on the
hold-out set, which played no part in the choice — choosing by the hold-out RMS and reporting
that same RMS would flatter the calibration.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from calibkit import seal
from calibkit.collect import collected_sets
from calibkit.identify import LEVELS, cross_validate, identify_and_evaluate, not_selected

STEP = "04_identify"
MODEL_URDF = "calibrated.urdf"
MODEL_MDH = "calibrated_mdh.yaml"


def run(cell, levels=LEVELS, level: str | None = None, payload_kg: float | None = None,
        folds: int = 5) -> dict:
    """Identify every level on the collected training set and evaluate it on the hold-out set.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    levels : sequence of str
    level : str, optional
        Force the chosen level (default: cross-validated choice).
    payload_kg : float, optional
        Declared payload during the measurements (default: the one the Collect step recorded).
    folds : int
        Cross-validation folds for the choice.

    Returns
    -------
    dict: ``results`` {level: IdentificationResult}, ``reports`` {level: report dict},
    ``table`` (DataFrame, mm), ``chosen`` (str), ``cv`` {level: dict}, ``sets``.
    """
    model = cell.model()
    collect = cell.require("03_collect", for_step=STEP)
    declared = collect.provenance.get("parameters", {})
    if payload_kg is None:
        payload_kg = float(declared.get("payload_kg", 0.0))
    payload_com = tuple(declared.get("payload_com", (0.0, 0.0, 0.0)))
    sets = collected_sets(cell, model)
    train, val = sets["train"], sets.get("validation")
    evals = {"validation": val} if val is not None else {}
    results, reports, cv, rows = {}, {}, {}, []
    for lv in levels:
        res, rep = identify_and_evaluate(model, train, evals, level=lv, payload_kg=payload_kg,
                                         payload_com=payload_com)
        results[lv], reports[lv] = res, rep
        if train.n_poses >= 4 * folds:
            cv[lv] = cross_validate(model, train, lv, k=folds, payload_kg=payload_kg,
                                    payload_com=payload_com)
        v = rep["sets"].get("validation", {})
        rows.append({"level": lv, "params": len(res.estimated),
                     "removed": len(res.removed), "condition": res.condition_number,
                     "train_rms_mm": res.train["rms_mm"],
                     "cv_rms_mm": cv.get(lv, {}).get("rms_mm", np.nan),
                     "validation_rms_mm": v.get("rms_mm", np.nan),
                     "validation_max_mm": v.get("max_mm", np.nan),
                     "solve_ms": res.solve_seconds * 1e3})
    table = pd.DataFrame(rows).set_index("level")
    chosen = level or _choose(table)
    return {"results": results, "reports": reports, "table": table, "chosen": chosen, "cv": cv,
            "sets": sets, "payload_kg": payload_kg}


def _choose(table: pd.DataFrame) -> str:
    score = table["cv_rms_mm"] if table["cv_rms_mm"].notna().all() else table["train_rms_mm"]
    best = score.min()
    for lv in table.index:  # LEVELS order: simplest first
        if score[lv] <= 1.05 * best:
            return lv
    return score.idxmin()


def write(cell, run_out: dict) -> Path:
    """Export the chosen calibration (URDF + MDH table) and write the step's result."""
    lv = run_out["chosen"]
    res = run_out["results"][lv]
    rep = run_out["reports"][lv]
    # the exports are committed together with result.json (calibkit.seal: all or none)
    exports = seal.render({MODEL_URDF: res.model.to_urdf, MODEL_MDH: res.model.to_mdh})
    val = rep["sets"].get("validation", {})
    nominal_val = rep["nominal_sets"].get("validation", {})
    goal = float(cell.tolerances.get("accuracy_goal_mm", 0.2))
    forecast = cell.read_result("03_collect").summary.get("forecast_validation_rms_mm")
    summary = {
        "level": lv, "n_params": len(res.estimated), "condition_number": res.condition_number,
        "train_rms_mm": res.train["rms_mm"], "validation_rms_mm": val.get("rms_mm"),
        "validation_mean_mm": val.get("mean_mm"), "validation_max_mm": val.get("max_mm"),
        "nominal_validation_rms_mm": nominal_val.get("rms_mm"),
        "nominal_validation_mean_mm": nominal_val.get("mean_mm"),
        "forecast_validation_rms_mm": forecast,
        "accuracy_goal_mm": goal,
        "meets_goal": bool(val.get("mean_mm", np.inf) <= goal),
    }
    data = {
        "train": res.train, "validation": val, "nominal_validation": nominal_val,
        "level": lv, "removed": res.removed, "params": rep["params"], "std": rep["std"],
        "condition_number": res.condition_number, "observability": res.indices,
        "correlated": rep["correlated"], "warnings": rep["warnings"], "outliers": rep["outliers"],
        "levels": run_out["table"].reset_index().to_dict(orient="records"),
        "cv": run_out["cv"], "payload_kg": run_out["payload_kg"],
        "payload_com": [float(v) for v in res.payload_com],
        "compliance": None if res.compliance is None else [float(c) for c in res.compliance],
        "target2tool": res.target2tool.tolist(), "instrument2base": res.instrument2base.tolist(),
        "target_rotation": None if res.target_rotation is None else res.target_rotation.tolist(),
        "files": {"urdf": MODEL_URDF, "mdh": MODEL_MDH},
    }
    return cell.write_result(STEP, summary, data=data,
                             arrays={"residuals_m": res.residuals}, exports=exports,
                             parameters={"level": lv, "payload_kg": run_out["payload_kg"]})


def calibration(cell):
    """The cell's calibration for the downstream steps: an IdentificationResult rebuilt from
    ``steps/04_identify`` (calibrated model from its MDH export, compliance, frames)."""
    from calibkit.identify import IdentificationResult
    from calibkit.kinematics import load_model

    res = cell.require(STEP)
    d = res.data
    model = load_model(cell.step_dir(STEP) / d["files"]["mdh"])
    nominal = cell.model()
    return IdentificationResult(
        level=d["level"], nominal=nominal, model=model, params=model.nominal_params,
        estimated=list(d["params"]), values=dict(d["params"]), std=dict(d["std"]),
        removed=dict(d["removed"]), correlated=d["correlated"],
        condition_number=float(d["condition_number"]), singular_values=np.array([]),
        indices=d["observability"], instrument2base=np.array(d["instrument2base"]),
        target2tool=np.array(d["target2tool"]),
        compliance=None if d["compliance"] is None else np.array(d["compliance"]),
        payload_kg=float(d["payload_kg"]), payload_com=np.array(d["payload_com"]),
        target_rotation=None if d.get("target_rotation") is None else np.array(d["target_rotation"]),
        iterations=0, stop_reason="loaded from the cell", solve_seconds=0.0, train=d["train"],
        sigma2=float("nan"), residuals=np.zeros((0, 1, 3)))


# ---------------------------------------------------------------------- views for the notebook
def observability_table(res) -> pd.DataFrame:
    """Condition number, observability indices and extreme singular values of a result."""
    n_press = len(not_selected(res.removed))
    rows = {"parameters estimated": len(res.estimated),
            "removed (unobservable)": len(res.removed) - n_press,
            "not fitted (PRESS selection)": n_press,
            "condition number": res.condition_number,
            "largest singular value": float(res.singular_values.max()),
            "smallest singular value": float(res.singular_values.min())}
    rows.update({f"observability {k}": v for k, v in res.indices.items()})
    return pd.DataFrame({"value": rows})


def removed_table(res) -> pd.DataFrame:
    """Parameters not identified, with the reason of each."""
    return pd.DataFrame({"reason": res.removed}).rename_axis("parameter")


def selection_figure(res):
    """The PRESS forward path: leave-one-pose-out error as parameters are added, the chosen
    set marked (None when the fit did not select, e.g. many poses or ``select=None``)."""
    if not res.selection:
        return None
    from calibkit.plots import pyplot

    plt = pyplot()
    names = [nm for nm, _ in res.selection]
    press = np.array([v for _, v in res.selection])
    n_kept = len(res.estimated) - sum(1 for nm in res.estimated
                                      if nm.startswith(("instrument.", "target")))
    k_best = int(np.argmin(press))
    fig, ax = plt.subplots(figsize=(10, 3.6))
    ax.plot(np.arange(len(press)), press / press[0], "o-", ms=4)
    ax.axvline(k_best, color="tab:green", ls="--", label=f"chosen: {k_best} parameters")
    ax.set_xticks(np.arange(len(press)))
    ax.set_xticklabels(["frames only"] + names[1:], rotation=70, ha="right", fontsize=7)
    ax.set_ylabel("leave-one-pose-out error\n(relative to frames only)")
    ax.set_title(f"Parameter selection by PRESS on the training poses ({n_kept} model "
                 f"parameters fitted)")
    ax.legend()
    fig.tight_layout()
    plt.close(fig)
    return fig


def parameter_table(res) -> pd.DataFrame:
    """Identified model parameters: nominal, identified, change (mm / mrad) and σ."""
    nominal = res.nominal.params_dict()
    rows = []
    for name in res.estimated:
        if name not in nominal:
            continue
        angle = name.rsplit(".", 1)[1] in ("alpha", "beta", "theta")
        scale, unit = (1e3, "mrad") if angle else (1e3, "mm")
        rows.append({"parameter": name, "nominal": nominal[name], "identified": res.values[name],
                     "change": (res.values[name] - nominal[name]) * scale,
                     "std": res.std[name] * scale, "unit": unit})
    if res.compliance is not None:
        for j, c in zip(res.model.joint_names, res.compliance):
            rows.append({"parameter": f"{j}.compliance", "nominal": 0.0, "identified": c,
                         "change": c * 1e6, "std": res.std.get(f"{j}.compliance", np.nan) * 1e6,
                         "unit": "µrad/(N·m)"})
    return pd.DataFrame(rows).set_index("parameter")


def _validation_errors(run_out, level):
    res = run_out["results"][level]
    val = run_out["sets"].get("validation") or run_out["sets"]["train"]
    return val, res.predict_points(val.q)[:, 0] - val.points[:, 0]


def error_figure(run_out):
    """Histogram of hold-out errors (nominal vs chosen level) and the per-axis errors, mm."""
    from calibkit.plots import pyplot

    plt = pyplot()
    lv = run_out["chosen"]
    _, e_nom = _validation_errors(run_out, "frames")
    _, e_cal = _validation_errors(run_out, lv)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    n_nom, n_cal = np.linalg.norm(e_nom, axis=1) * 1e3, np.linalg.norm(e_cal, axis=1) * 1e3
    # log-spaced bins: after calibration the errors are often 10-100x smaller than before,
    # and on one linear axis they would collapse into the first bin
    lo = max(min(n_nom.min(), n_cal.min()), 1e-4)
    bins = np.geomspace(lo * 0.9, max(n_nom.max(), n_cal.max()) * 1.1, 40)
    ax[0].hist(n_nom, bins=bins, alpha=0.6, label="nominal")
    ax[0].hist(n_cal, bins=bins, alpha=0.8, label=f"calibrated ({lv})")
    ax[0].set_xscale("log")
    ax[0].set_xlabel("position error on hold-out poses (mm, log scale)")
    ax[0].set_ylabel("poses")
    ax[0].legend()
    for k, a in enumerate("xyz"):
        ax[1].plot(e_cal[:, k] * 1e3, ".", label=a)
    ax[1].set_xlabel("hold-out pose")
    ax[1].set_ylabel(f"error per axis, {lv} (mm)")
    ax[1].legend()
    fig.tight_layout()
    plt.close(fig)
    return fig


def error_scene(run_out, magnify: float = 200.0):
    """meshcat view: the robot, measured hold-out points and their errors (×``magnify``)."""
    from calibkit import viz

    lv = run_out["chosen"]
    res = run_out["results"][lv]
    val, err = _validation_errors(run_out, lv)
    inst = res.instrument2base
    meas = val.points[:, 0] @ inst[:3, :3].T + inst[:3, 3]
    pred = meas + err @ inst[:3, :3].T
    scene = viz.robot_scene(res.model, val.q[0])
    viz.add_points(scene, "measured", meas, color=0x2060ff)
    viz.add_error_vectors(scene, "errors", meas, pred, magnify=magnify)
    return scene
