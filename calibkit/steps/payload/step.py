"""Step 06 (notebook 06_payload): the model it uses, the analysis of the logs in
``raw/06_payload/`` and the record it writes.

:func:`model_for_step` takes the calibrated model of step 04 when it has run (payload inertia
is sensitive to kinematic errors of a milliradian, :mod:`calibkit.calibrated`) and its
identified compliance; :func:`declaration` is what the controller has been given now;
:func:`run` reads the logs through the step's readers (:mod:`calibkit.steps.payload.files`) and
identifies the payload along **the trajectory in the logs** (whatever programme produced
them); :func:`step_record` builds ``(summary, data, arrays)`` for ``cell.write_result``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core.errors import CalibkitError, CellError
from calibkit.steps.payload.deflection import deflection_effect, typical_compliance
from calibkit.steps.payload.files import (STEP, check_currents, read_ft, read_log, static_wrenches,
                                    torque_constants)
from calibkit.steps.payload.formats import controller_formats
from calibkit.steps.payload.ft import FTPayloadResult, identify_payload_ft
from calibkit.steps.payload.inertia import InertialParameters
from calibkit.steps.payload.torque import PayloadResult, identify_payload

__all__ = ["model_for_step", "declaration", "run", "record", "verdicts", "logged_trajectory", "step_record",
           "consistency_table", "formats_table"]


def model_for_step(cell) -> dict:
    """The kinematic model step 06 should use, from the cell.

    The calibrated model of step 04 when it has run (:func:`calibkit.calibrated.calibration`)
    — payload inertia is sensitive to kinematic errors of a milliradian — else the nominal
    model. The joint compliance identified in step 04 when it has one, else
    :func:`typical_compliance`.

    Returns
    -------
    dict
        ``model``, ``source`` (text), ``compliance`` (n,), ``compliance_source`` (text).
    """
    from calibkit.calibrated import calibration

    model = cell.model()
    out = {"model": model, "source": "nominal model",
           "compliance": typical_compliance(model),
           "compliance_source": "typical values for a 10 kg-class arm"}
    try:
        cal = calibration(cell)
    except (CalibkitError, KeyError, TypeError, ValueError, OSError):
        # an unreadable upstream result is reported by `calibkit status`; fall back to nominal
        out["source"] = "nominal model (the 04_identify result could not be read)"
        return out
    if cal is not None and list(cal.model.joint_names) == list(model.joint_names):
        out["model"] = cal.model
        out["source"] = f"calibrated in step 04 (level {cal.level})"
        if cal.compliance is not None and np.all(np.isfinite(cal.compliance)):
            out["compliance"] = np.asarray(cal.compliance, float)
            out["compliance_source"] = "identified in step 04"
    return out


def declaration(cell, mass_kg=None, com_mm=None) -> dict:
    """The payload the controller has been given now (kg, mm): the arguments, a training
    scenario's declaration, else cell.yaml ``tool:`` (a virtual cell: its data sheet).

    Returns
    -------
    dict
        ``mass_kg``, ``com_mm``, ``source``, ``params`` (:class:`InertialParameters`, no
        inertia).
    """
    from calibkit.workflow import scenarios

    over = scenarios.notebook_parameters(cell, STEP)
    mass_kg = over.get("declared_mass_kg", mass_kg)
    com_mm = over.get("declared_com_mm", com_mm)
    source = f"training scenario {cell.scenario}" if over else "notebook parameters"
    if mass_kg is None or com_mm is None:
        try:
            d = cell.declared_tool(["mass_kg", "com_mm"])
        except CellError:  # nothing declared: show what declaring nothing (0 kg) costs
            d = {"mass_kg": 0.0, "com_mm": [0.0, 0.0, 0.0],
                 "source": "none in cell.yaml `tool:` (shown for 0 kg)"}
        mass_kg = d["mass_kg"] if mass_kg is None else mass_kg
        com_mm = d["com_mm"] if com_mm is None else com_mm
        source = d["source"]
    com_mm = [float(v) for v in com_mm]
    return {"mass_kg": float(mass_kg), "com_mm": com_mm, "source": source,
            "params": InertialParameters(float(mass_kg), np.asarray(com_mm) / 1e3,
                                         np.zeros((3, 3)))}


def logged_trajectory(df: pd.DataFrame, joint_names, cutoff_hz: float = 5.0,
                      rate_hz: float = 50.0):
    """The trajectory actually run, from a joint log's readings: zero-phase low-passed
    (Butterworth, ``cutoff_hz``) and resampled at ``rate_hz``, as a
    :class:`calibkit.io.trajectory.SampledTrajectory` (t from the log's first row)."""
    from scipy.signal import butter, sosfiltfilt

    from calibkit.io.trajectory import SampledTrajectory

    t = df["t"].to_numpy(float)
    q = df[list(joint_names)].to_numpy(float)
    fs = 1.0 / float(np.median(np.diff(t)))
    if cutoff_hz < 0.45 * fs and len(t) > 30:
        q = sosfiltfilt(butter(4, cutoff_hz, fs=fs, output="sos"), q, axis=0)
    step = max(1, int(round(fs / rate_hz)))
    idx = np.r_[np.arange(0, len(t), step), len(t) - 1] if (len(t) - 1) % step else np.arange(
        0, len(t), step)
    return SampledTrajectory(t[idx] - t[0], q[idx], list(joint_names))


def _poses(traj, n: int = 8) -> np.ndarray:
    return traj.evaluate(np.linspace(0.0, traj.duration_s, n + 2)[1:-1])[0]


def run(cell, files, step: dict, method: str = "auto", declared: dict | None = None,
        cutoff_hz: float = 5.0) -> dict:
    """Identify the payload from the step's files.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    files : calibkit.workflow.acquire.StepFiles
        ``acquire(cell, "06_payload")``: the latest ``loaded_log`` (and ``unloaded_log``,
        ``ft_log``, ``drives``) are used.
    step : dict
        :func:`model_for_step`.
    method : {"auto", "difference", "known"}
        ``"auto"``: ``"difference"`` when an unloaded log is stored, else ``"known"``.
    declared : dict, optional
        :func:`declaration`, for the cost of the current declaration.

    Returns
    -------
    dict
        ``result`` (:class:`PayloadResult`), ``ft`` (:class:`FTPayloadResult` or None),
        ``wrenches`` (per-pose table or None), ``loaded``, ``unloaded`` (joint logs),
        ``trajectory`` (the logged one), ``effect`` (deflection or None), ``method``,
        ``torque_constants_source``, ``inputs`` (the raw names used), ``excitation`` (dict).
    """
    from calibkit import inputs

    model = step["model"]
    names = list(model.joint_names)
    used = {}
    for k in ("loaded_log", "unloaded_log", "ft_log", "drives"):
        n = inputs.inputs(cell, STEP, k)
        if n:
            used[k] = n[-1]
    loaded = read_log(files.latest("loaded_log"), names)
    unloaded = (read_log(files.latest("unloaded_log"), names)
                if files.latest("unloaded_log") is not None else None)
    kt, kt_source = torque_constants(cell, files, names)
    for df in (loaded, unloaded):
        if df is not None:
            check_currents(df, kt, cell)
    if kt is None and loaded.attrs.get("torque_constants"):
        kt_source = "the joint log's header"
    if not any(c.startswith("cur_") for c in loaded.columns):
        kt_source = "not needed (the logs hold torques)"
    if method == "auto":
        method = "difference" if unloaded is not None else "known"
    if method == "difference" and unloaded is None:
        from calibkit.inputs import import_hint, kind

        raise CellError("method 'difference' needs the same programme run without the payload: "
                        "no unloaded_log stored.", where=str(cell.path),
                        fix="record it and run " + import_hint(cell, STEP, kind(STEP,
                                                                                "unloaded_log"))
                            + ", or use method = \"known\".")
    result = identify_payload(model, loaded, unloaded if method == "difference" else None,
                              method=method, torque_constants=kt, cutoff_hz=cutoff_hz)
    ft, wrenches = None, None
    if files.latest("ft_log") is not None:
        wrenches = static_wrenches(read_ft(files.latest("ft_log"), names), names)
        ft = identify_payload_ft(model, wrenches)
    traj = logged_trajectory(loaded, names, cutoff_hz)
    effect = None
    if declared is not None:
        effect = deflection_effect(model, _poses(traj), result.params, declared["params"],
                                   step["compliance"])
    qd = np.abs(traj.evaluate(traj.t)[1]).max(axis=0)
    excitation = {"source": "the loaded log's joint readings",
                  "duration_s": float(loaded["t"].iloc[-1] - loaded["t"].iloc[0]),
                  "sample_rate_hz": float(result.info["loaded"]["sample_rate_hz"]),
                  "condition_number": float(result.condition_number),
                  "max_velocity_rad_s": qd.tolist(), "format": loaded.attrs.get("format", "")}
    return {"result": result, "ft": ft, "wrenches": wrenches, "loaded": loaded,
            "unloaded": unloaded, "trajectory": traj, "effect": effect, "method": method,
            "torque_constants_source": kt_source, "inputs": list(used.values()),
            "excitation": excitation, "declared": declared, "step": step}


def consistency_table(run: dict) -> pd.DataFrame:
    """Physical consistency of the log-Cholesky estimate and of plain least squares."""
    r = run["result"]
    return pd.DataFrame({"log-Cholesky solve": r.params.consistency(),
                         "unconstrained least squares": r.unconstrained_consistency})


def formats_table(run: dict) -> pd.DataFrame:
    """The identified payload in the controllers' formats, with the F/T cross-check."""
    r, ft = run["result"], run["ft"]
    col = {k: (v["text"] if isinstance(v, dict) else v) for k, v in r.formats().items()}
    out = pd.Series(col, name="declaration").to_frame()
    if ft is not None:
        out.loc["F/T sensor: mass, CoM (mm)"] = (f"{ft.params.mass:.4f} kg, "
                                                 f"{np.round(ft.params.com * 1e3, 2).tolist()}")
    return out


def step_record(result: PayloadResult | None, ft: FTPayloadResult | None = None,
                design=None, deflection: dict | None = None, model_source: str = "",
                declared: InertialParameters | None = None,
                compliance_source: str = "", excitation: dict | None = None
                ) -> tuple[dict, dict, dict]:
    """``(summary, data, arrays)`` for ``cell.write_result("06_payload", ...)``.

    Parameters
    ----------
    result : PayloadResult or None
        The joint-torque identification (None: F/T only).
    ft : FTPayloadResult, optional
    design : calibkit.steps.payload.excitation.ExcitationDesign, optional
        The designed programme (kept as ``data["programme"]``).
    deflection : dict, optional
        :func:`deflection_effect` output for ``declared``.
    model_source, compliance_source : str
    declared : InertialParameters, optional
    excitation : dict, optional
        The trajectory in the logs (``run(...)["excitation"]``): what the report shows.
    """
    summary, data, arrays = {}, {"model_source": model_source}, {}
    if result is not None:
        summary.update(result.summary())
        data.update(result.to_data())
        arrays.update(result.arrays())
    elif ft is not None:
        summary.update({"mass_kg": ft.params.mass, "com_mm": (ft.params.com * 1e3).tolist(),
                        "mass_std_kg": ft.mass_std,
                        "com_std_mm": (ft.com_std * 1e3).tolist(), "method": "ft"})
        data.update({"params": ft.params.to_dict(), "formats": controller_formats(ft.params)})
    if design is not None:
        data["programme"] = {"trajectory": design.trajectory.to_dict(),
                             "summary": design.summary(), "limits": design.limits.to_dict()}
    if excitation is not None:
        summary["trajectory_s"] = excitation["duration_s"]
        data["trajectory_summary"] = dict(excitation)
    if ft is not None:
        summary.update({"ft_mass_kg": ft.params.mass,
                        "ft_com_mm": (ft.params.com * 1e3).tolist()})
        data["ft"] = ft.to_data()
    if deflection is not None and declared is not None:
        data["deflection"] = {"declared_mass_kg": declared.mass,
                              "declared_com_mm": (declared.com * 1e3).tolist(),
                              "max_error_mm": float(np.max(deflection["error_mm"])),
                              "error_mm": np.asarray(deflection["error_mm"]).tolist(),
                              "deflection_mm": np.asarray(deflection["deflection_mm"]).tolist(),
                              "compliance_source": compliance_source}
        summary["wrong_payload_error_mm"] = float(np.max(deflection["error_mm"]))
    return summary, data, arrays


def verdicts(summary: dict) -> dict:
    """The step's own verdicts for the Accept button."""
    return {"physically consistent": bool(summary.get("physically_consistent")),
            "every parameter excited": not summary.get("not_excited")}


def record(run: dict, programme=None) -> tuple[dict, dict, dict]:
    """:func:`step_record` of a :func:`run` (and the programme the step designed, if any)."""
    st, dec = run["step"], run["declared"]
    summary, data, arrays = step_record(
        run["result"], run["ft"], programme, run["effect"], st["source"],
        dec["params"] if dec is not None else None, st["compliance_source"], run["excitation"])
    data["torque_constants_source"] = run["torque_constants_source"]
    if dec is not None:
        data["declared_source"] = dec["source"]
    return summary, data, arrays
