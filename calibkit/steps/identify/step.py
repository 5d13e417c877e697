"""The Identify step over a cell folder: fit the levels, choose one honestly, export, record.

The level is chosen on the *training* data by k-fold cross-validation, with the estimate's own
margin shown: the lowest cross-validated error, each other level's difference with its standard
error (:func:`calibkit.core.identification.choice.choose_level`). The hold-out set does not pick the level
(choosing by the hold-out RMS and reporting that same RMS would flatter the calibration), but it
vetoes: a level worse than the frames-only (nominal) model on the hold-out poses — or, without
hold-out, in cross-validation — is never chosen, and the verdict says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.cell_config import accuracy_goal_mm
from calibkit import seal
from calibkit.collected import collected_sets
from calibkit.core.identification import LEVELS, cross_validate, identify_and_evaluate, not_selected
from calibkit.core.identification.choice import CONDITION_MAX, choose_level, describe_choice
from calibkit.core.identification.compliance import gravity_model
from calibkit.core.identification.priors import resolve_priors

STEP = "04_identify"
MODEL_URDF = "calibrated.urdf"
MODEL_MDH = "calibrated_mdh.yaml"
MODEL_CORRECTIONS = "calibrated_corrections.yaml"  # the URDF write-back, for a URDF model


def run(cell, levels=LEVELS, level: str | None = None, payload_kg: float | None = None,
        folds: int = 5, priors=None) -> dict:
    """Identify every level on the collected training set and evaluate it on the hold-out set.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    levels : sequence of str
    level : str, optional
        Force the chosen level (default: cross-validated choice).
    payload_kg : float, optional
        Declared payload during the measurements (default: the one the Collect step recorded,
        else cell.yaml's ``tool: {mass_kg, com_mm}``, else none). Without link masses in the
        model, ``full+compliance`` uses the lumped gravity model
        (:mod:`calibkit.core.identification.compliance`).
    folds : int
        Cross-validation folds for the choice.
    priors : "off", "default", dict or path, optional
        Tolerance priors (MAP identification, :mod:`calibkit.core.identification.priors`); default: the
        cell's ``identify: {priors: ...}`` in cell.yaml, else none.

    Returns
    -------
    dict: ``results`` {level: IdentificationResult}, ``reports`` {level: report dict},
    ``table`` (DataFrame, mm), ``chosen`` (str), ``choice`` (the rule, margin and excluded
    levels: :func:`~calibkit.core.identification.choice.choose_level`, plus ``forced``), ``cv``
    {level: dict}, ``sets``.
    """
    model = cell.model()
    collect = cell.require("03_collect", for_step=STEP)
    declared = collect.provenance.get("parameters", {})
    tool = cell.config.get("tool") or {}  # cell.yaml's declared payload, when Collect has none
    if payload_kg is None:
        payload_kg = float(declared.get("payload_kg", tool.get("mass_kg") or 0.0))
    payload_com = tuple(declared.get("payload_com", [v * 1e-3 for v in tool.get("com_mm")]
                                     if tool.get("com_mm") else (0.0, 0.0, 0.0)))
    if priors is None:
        priors = (cell.config.get("identify") or {}).get("priors")
    priors = resolve_priors(priors, where=f"{cell.path / 'cell.yaml'}: identify: priors")
    sets = collected_sets(cell, model)
    train, val = sets["train"], sets.get("validation")
    evals = {"validation": val} if val is not None else {}
    results, reports, cv, rows = {}, {}, {}, []
    for lv in levels:
        res, rep = identify_and_evaluate(model, train, evals, level=lv, payload_kg=payload_kg,
                                         payload_com=payload_com, priors=priors)
        results[lv], reports[lv] = res, rep
        if train.n_poses >= 4 * folds:
            cv[lv] = cross_validate(model, train, lv, k=folds, payload_kg=payload_kg,
                                    payload_com=payload_com, priors=priors)
        v = rep["sets"].get("validation", {})
        rows.append({"level": lv, "params": len(res.estimated),
                     "removed": len(res.removed), "condition": res.condition_number,
                     "train_rms_mm": res.train["rms_mm"],
                     "cv_rms_mm": cv.get(lv, {}).get("rms_mm", np.nan),
                     "validation_rms_mm": v.get("rms_mm", np.nan),
                     "validation_max_mm": v.get("max_mm", np.nan),
                     "solve_ms": res.solve_seconds * 1e3})
    table = pd.DataFrame(rows).set_index("level")
    choice = choose_level(list(levels), cv, holdout=table["validation_rms_mm"].to_dict()
                          if val is not None else None, train=table["train_rms_mm"].to_dict(),
                          condition=table["condition"].to_dict(), condition_max=CONDITION_MAX)
    choice["forced"] = level
    table["chosen"] = [lv == (level or choice["chosen"]) for lv in table.index]
    table["not_chosen_because"] = [choice["excluded"].get(lv, "") for lv in table.index]
    return {"results": results, "reports": reports, "table": table,
            "chosen": level or choice["chosen"], "choice": choice, "cv": cv,
            "sets": sets, "payload_kg": payload_kg, "priors": priors}


def choice_text(run_out: dict) -> str:
    """The level choice in words (rule, margin, excluded levels; a forced level flagged)."""
    choice = run_out.get("choice")
    if not choice:
        return f"chosen level: {run_out['chosen']}"
    lines = describe_choice(choice)
    if choice.get("forced") and choice["forced"] != choice["chosen"]:
        why = choice["excluded"].get(choice["forced"])
        lines.insert(0, f"level {choice['forced']} forced by the user (the rule would choose "
                        f"{choice['chosen']})" + (f"; it is {why}" if why else ""))
    return "\n".join(lines)


def write(cell, run_out: dict) -> Path:
    """Export the chosen calibration (URDF + MDH table) and write the step's result.

    For a model loaded from the user's URDF, ``calibrated.urdf`` is that URDF with the
    calibrated joint origins (same names, branches, inertials; frame ``calibkit_target`` at the
    fitted target) and ``calibrated_corrections.yaml`` lists the changes; otherwise it is
    calibkit's chain URDF (``base_link`` → ``tool``)."""
    lv = run_out["chosen"]
    res = run_out["results"][lv]
    rep = run_out["reports"][lv]
    # a model from the user's URDF: the calibrated values written back into a copy of it;
    # the exports are committed together with result.json (calibkit.seal: all or none)
    own = bool((getattr(res.model, "urdf_origin", None) or {}).get("source"))
    writers = {MODEL_URDF: lambda p: res.model.to_urdf(p, target2tool=res.target2tool[0] if own
                                                        else None),
               MODEL_MDH: res.model.to_mdh}
    files = {"urdf": MODEL_URDF, "mdh": MODEL_MDH}
    if own:
        writers[MODEL_CORRECTIONS] = res.model.to_corrections_yaml
        files["corrections"] = MODEL_CORRECTIONS
    exports = seal.render(writers)
    val = rep["sets"].get("validation", {})
    nominal_val = rep["nominal_sets"].get("validation", {})
    goal = accuracy_goal_mm(cell)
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
        "choice": choice_text(run_out),
        "priors": "off" if not run_out.get("priors") else ", ".join(
            f"{k} {v:g}" for k, v in run_out["priors"].items() if isinstance(v, (int, float))),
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
        "files": files,
        "choice": {k: v for k, v in (run_out.get("choice") or {}).items()},
        "validity_region": res.validity,
        "gravity_model": gravity_model(res.nominal) if res.compliance is not None else None,
        "priors": run_out.get("priors"), "prior_std": rep.get("prior_std", {}),
        "data_share": rep.get("data_share", {}),
    }
    return cell.write_result(STEP, summary, data=data,
                             arrays={"residuals_m": res.residuals}, exports=exports,
                             parameters={"level": lv, "payload_kg": run_out["payload_kg"],
                                         "priors": run_out.get("priors")})


def calibration(cell):
    """The cell's calibration for the downstream steps: an IdentificationResult rebuilt from
    ``steps/04_identify`` (calibrated model from its MDH export, compliance, frames)."""
    from calibkit.core.identification import IdentificationResult
    from calibkit.core.kinematics import load_model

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
    from calibkit.plots import legend_beside

    legend_beside(ax)
    fig.tight_layout()
    plt.close(fig)
    from calibkit.plots import for_a4

    return for_a4(fig)


def parameter_table(res) -> pd.DataFrame:
    """Identified model parameters: nominal, identified, change (mm / mrad) and σ; with
    tolerance priors also the prior σ and the data share (1 − σ²_post/σ²_prior: 1 = from the
    poses, 0 = the prior alone)."""
    nominal = res.nominal.params_dict()
    rows = []
    priors = getattr(res, "prior_std", None) or {}
    shares = getattr(res, "data_share", None) or {}
    for name in res.estimated:
        if name not in nominal:
            continue
        angle = name.rsplit(".", 1)[1] in ("alpha", "beta", "theta")
        scale, unit = (1e3, "mrad") if angle else (1e3, "mm")
        row = {"parameter": name, "nominal": nominal[name], "identified": res.values[name],
               "change": (res.values[name] - nominal[name]) * scale,
               "std": res.std[name] * scale, "unit": unit}
        if priors:
            row["prior_std"] = priors.get(name, np.nan) * scale
            row["data_share"] = shares.get(name, np.nan)
        rows.append(row)
    if res.compliance is not None:
        for j, c in zip(res.model.joint_names, res.compliance):
            rows.append({"parameter": f"{j}.compliance", "nominal": 0.0, "identified": c,
                         "change": c * 1e6, "std": res.std.get(f"{j}.compliance", np.nan) * 1e6,
                         "unit": "µrad/(N·m)"})
    # frames-only (the nominal model): no model parameter changed, an empty table
    cols = ["parameter", "nominal", "identified", "change", "std", "unit"]
    if priors:
        cols += ["prior_std", "data_share"]
    return pd.DataFrame(rows, columns=cols).set_index("parameter")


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
    from calibkit.plots import legend_beside

    legend_beside(ax[0], "below")
    for k, a in enumerate("xyz"):
        ax[1].plot(e_cal[:, k] * 1e3, ".", label=a)
    ax[1].set_xlabel("hold-out pose")
    ax[1].set_ylabel(f"error per axis, {lv} (mm)")
    legend_beside(ax[1])
    fig.tight_layout()
    plt.close(fig)
    from calibkit.plots import for_a4

    return for_a4(fig)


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
