"""The ``01_master`` step result, and the notebook helpers around it.

:func:`master_result` turns the checks and analyses into the summary, data and arrays of
:meth:`calibkit.cell.Cell.write_result`; the ``*_from_result`` functions read them back (the
stored sweeps are the baseline of the next :func:`~calibkit.steps.master.shifts.zero_shifts`, the
stored plan is repeated by :func:`~calibkit.steps.master.session.write_plan`). The other helpers
tell whether a result holds a baseline (:func:`has_sweeps`) and word the after-service check
(:func:`after_service_summary`).

Stored arrays: ``sweep_q`` (m, n) rad / m, ``sweep_points`` (m, 3) m in the tracker frame,
``sweep_std`` (m,) m, ``sweep_joint`` and ``sweep_rows`` (m,), ``plan_q`` (k, n) and
``plan_joint`` (k,).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from calibkit.core.errors import CalibkitError
from calibkit.steps.master.circle_point import AxisModel, CirclePointResult, circle_point_analysis
from calibkit.steps.master.marks import MasteringCheck
from calibkit.steps.master.nominal import NominalComparison
from calibkit.steps.master.shifts import ZeroShiftResult


def sweeps_to_arrays(cpa: CirclePointResult, prefix: str = "") -> dict:
    """The sweeps of an analysis as arrays for ``cell.write_result(arrays=...)`` (names
    prefixed with ``prefix``: ``"baseline_"`` for the sweeps a session was compared with)."""
    names = list(cpa.axis_model.joint_names)
    q, p, s, idx, rows = [], [], [], [], []
    for k, j in enumerate(names):
        d = cpa.sweeps[j]
        q.append(d["q"])
        p.append(d["points"])
        s.append(d["std"])
        idx.append(np.full(len(d["q"]), k))
        rows.append(d["rows"])
    out = {"sweep_q": np.vstack(q), "sweep_points": np.vstack(p),
           "sweep_std": np.concatenate(s), "sweep_joint": np.concatenate(idx),
           "sweep_rows": np.concatenate(rows).astype(float)}
    return {prefix + k: v for k, v in out.items()}


def sweeps_from_result(result, prefix: str = "") -> pd.DataFrame:
    """The sweep table stored in a ``01_master`` result (for :func:`zero_shifts`); with
    ``prefix="baseline_"`` the baseline that result was compared with."""
    a = {k[len(prefix):]: v for k, v in result.arrays.items() if k.startswith(prefix)}
    d = result.data.get(prefix + "circle_point") if prefix else result.data.get("circle_point")
    if not d or "sweep_q" not in a:
        raise CalibkitError("This 01_master result holds no circle-point sweeps.",
                            where=str(result.path),
                            fix="run the circle-point part of notebooks/01_master.ipynb.")
    names = d["axis_model"]["joint_names"]
    df = pd.DataFrame(a["sweep_q"], columns=names)
    df.insert(0, "sweep", [names[int(k)] for k in a["sweep_joint"]])
    df.insert(0, "pose", a["sweep_rows"].astype(int))
    P = a["sweep_points"]
    df["tracker_x"], df["tracker_y"], df["tracker_z"] = P[:, 0], P[:, 1], P[:, 2]
    df["tracker_std"] = a["sweep_std"]
    return df


def plan_from_result(result) -> pd.DataFrame | None:
    """The sweep plan stored in a ``01_master`` result, or None."""
    a = result.arrays
    if "plan_q" not in a:
        return None
    names = list(result.data["joint_names"])
    df = pd.DataFrame(a["plan_q"], columns=names)
    sweep = [names[int(k)] for k in a["plan_joint"]]
    df.insert(0, "index", pd.Series(sweep).groupby(sweep).cumcount().to_numpy())
    df.insert(0, "sweep", sweep)
    return df


def baseline_from_result(model, result, prefix: str = "") -> CirclePointResult:
    """The circle-point analysis of a stored ``01_master`` result, recomputed from its sweeps
    (the baseline of :func:`zero_shifts`; ``prefix="baseline_"``: the one it was compared
    with)."""
    return circle_point_analysis(model, sweeps_from_result(result, prefix),
                                 q_ref=axis_model_from_result(result, prefix).q_ref,
                                 source=f"{result.path} (stored sweeps)")


def axis_model_from_result(result, prefix: str = "") -> AxisModel:
    """The :class:`AxisModel` stored in a ``01_master`` result."""
    d = result.data.get(prefix + "circle_point")
    if not d:
        raise CalibkitError("This 01_master result holds no circle-point analysis.",
                            where=str(result.path),
                            fix="run the circle-point part of notebooks/01_master.ipynb.")
    return AxisModel.from_dict(d["axis_model"])


def _records(df: pd.DataFrame) -> list:
    out = []
    for idx, row in df.iterrows():
        rec = {df.index.name or "index": idx}
        for k, v in row.items():
            if isinstance(v, (np.floating, float)):
                v = float(v) if np.isfinite(v) else None
            elif isinstance(v, np.bool_):
                v = bool(v)
            elif isinstance(v, np.integer):
                v = int(v)
            rec[k] = v
        out.append(rec)
    return out


def master_result(model, marks: MasteringCheck | None = None,
                  after_correction: MasteringCheck | None = None,
                  cpa: CirclePointResult | None = None,
                  nominal: NominalComparison | None = None,
                  shifts: ZeroShiftResult | None = None,
                  after_service: dict | None = None, applied=None,
                  plan: pd.DataFrame | None = None,
                  baseline: CirclePointResult | None = None) -> tuple[dict, dict, dict]:
    """Summary, data and arrays of a ``01_master`` result.

    Parameters
    ----------
    model : KinematicModel
    marks : MasteringCheck, optional
        The check as found (before any correction).
    after_correction : MasteringCheck, optional
        The check repeated after the corrections were entered.
    cpa, nominal, shifts : optional
        Circle-point analysis, its comparison with the nominal model, zero shifts since the
        previous mastering.
    after_service : dict, optional
        What the after-service check found (joint, shift, detected by).
    applied : (n,) array_like, optional
        Corrections entered in the controller, rad / m (default none).
    plan : pandas.DataFrame, optional
        The sweep plan (:func:`plan_sweeps`), kept so the next mastering repeats it.
    baseline : CirclePointResult, optional
        The previous mastering the shifts were computed against (its sweeps are kept, so a
        re-analysis of the same files compares with the same baseline).

    Returns
    -------
    summary, data, arrays : dict
        For :meth:`calibkit.cell.Cell.write_result`.
    """
    summary, data, arrays = {}, {"joint_names": list(model.joint_names)}, {}
    if marks is not None:
        s = marks.summary()
        final = after_correction if after_correction is not None else marks
        summary["mastered"] = bool(final.ok)
        summary["max_zero_error_deg"] = s["max_zero_error_deg"]
        if after_correction is not None:
            summary["residual_zero_error_deg"] = after_correction.summary()["max_zero_error_deg"]
            data["marks_after_correction"] = _records(after_correction.table)
        summary["max_tool_effect_mm"] = s["max_tool_effect_mm"]
        summary["joints_out_of_tolerance"] = s["joints_out_of_tolerance"]
        applied = (np.zeros(model.n_joints) if applied is None
                   else np.asarray(applied, float).reshape(model.n_joints))
        summary["joints_corrected"] = int(np.count_nonzero(applied))
        data["marks"] = _records(marks.table)
        data["corrections_rad"] = applied.tolist()
        data["tol_deg"] = marks.tol_deg
    if cpa is not None:
        summary.update(cpa.summary())
        data["circle_point"] = {
            "axes": _records(cpa.axes), "consecutive": _records(cpa.consecutive)
            if len(cpa.consecutive) else [],
            "mdh": _records(cpa.mdh) if len(cpa.mdh) else [],
            "axis_model": cpa.axis_model.to_dict(), "noise_mm": cpa.noise_mm,
            "warnings": list(cpa.warnings)}
        arrays.update(sweeps_to_arrays(cpa))
    if plan is not None:
        names = list(model.joint_names)
        arrays["plan_q"] = plan[names].to_numpy(float)
        arrays["plan_joint"] = np.array([names.index(j) for j in plan["sweep"]], float)
    if nominal is not None:
        summary.update(nominal.summary())
        data["nominal_comparison"] = {
            "table": _records(nominal.table), "mdh": _records(nominal.mdh)
            if len(nominal.mdh) else [], "tracker2base": nominal.tracker2base.tolist(),
            "tol_axis_deg": nominal.tol_axis_deg, "tol_axis_mm": nominal.tol_axis_mm}
    if shifts is not None:
        summary.update(shifts.summary())
        data["zero_shifts"] = {"table": _records(shifts.table),
                               "residual_rms_mm": shifts.residual_rms_mm,
                               "expected_rms_mm": shifts.expected_rms_mm,
                               "consistent": shifts.consistent, "matched": shifts.matched}
    if after_service is not None:
        data["after_service"] = dict(after_service)
        if after_service.get("joint"):
            summary["after_service_joint"] = after_service["joint"]
    if baseline is not None:
        arrays.update(sweeps_to_arrays(baseline, prefix="baseline_"))
        data["baseline_circle_point"] = {"axis_model": baseline.axis_model.to_dict()}
    return summary, data, arrays


def has_sweeps(result, prefix: str = "") -> bool:
    """Whether a ``01_master`` result holds circle-point sweeps (a baseline)."""
    return result is not None and bool(result.data.get(prefix + "circle_point")) and \
        prefix + "sweep_q" in result.arrays


def after_service_summary(joint_replaced, found: MasteringCheck, shifts: ZeroShiftResult | None,
                          shift_rad=None) -> dict:
    """What the after-service check found, for ``master_result(after_service=...)``.

    Parameters
    ----------
    joint_replaced : str or None
        The joint serviced (known to the engineer), if any.
    found : MasteringCheck
        The reference-mark check after the service.
    shifts : ZeroShiftResult, optional
        Zero changes against the previous mastering.
    shift_rad : float, optional
        The simulated shift (virtual cell only), for the record.

    Returns
    -------
    dict
    """
    by_marks = found.failing
    by_cp = shifts.changed if shifts is not None else []
    parts = []
    if joint_replaced:
        parts.append(f"motor of {joint_replaced} replaced")
    parts.append("reference marks flag " + (", ".join(by_marks) or "no joint"))
    if shifts is not None:
        parts.append("circle-point against the previous mastering flags "
                     + (", ".join(by_cp) or "no joint"))
        if joint_replaced and joint_replaced in shifts.table.index:
            r = shifts.table.loc[joint_replaced]
            if r["type"] == "revolute":
                parts.append(f"{joint_replaced} zero changed by {r['shift_deg']:+.4f}° "
                             f"(±{math.degrees(r['std_rad']):.4f}°)")
    out = {"joint": joint_replaced, "detected_by_marks": by_marks,
           "detected_by_circle_point": by_cp, "text": "; ".join(parts) + "."}
    if joint_replaced and joint_replaced in found.table.index:
        out["mark_correction_rad"] = float(found.table.loc[joint_replaced, "correction_rad"])
    if shift_rad is not None:
        out["simulated_shift_rad"] = float(shift_rad)
    return out
