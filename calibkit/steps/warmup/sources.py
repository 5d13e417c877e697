"""Where a drift series comes from, and the step's analysis of the files in ``raw/02_warmup/``.

A warm-up verdict needs a displacement series in time. Three kinds of input give one:

- a **drift table** (``drift``): reference poses measured again and again — the series itself;
- **streamed logs** (``joint_log`` + ``tracker_stream``): a robot joint log and a tracker log on
  their own clocks; the clocks are aligned on the motion (:func:`calibkit.io.streams.
  clock_offset_long`), the joint log is cut into static plateaus and the tracker averaged over
  each; plateaus at the same joint readings are visits of one reference pose
  (:func:`drift_table_from_streams`);
- a **measurement log** (``tracker_log``, e.g. a long IPA run without dedicated reference
  poses): configurations visited repeatedly over the log are used as reference poses; failing
  that, the residual of a frames-only registration is the series (each pose's geometric
  error is scatter around it, the drift is its trend: :func:`drift_table_from_log`).

Each returns the table and the list of what it assumed; :func:`analyse_inputs` picks the best
input stored and records both in the :class:`~calibkit.steps.warmup.analysis.WarmupAnalysis`.

Units: s, m, °C.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core.errors import CellError, DataError
from calibkit.steps.warmup.analysis import WarmupAnalysis, analyse_drift
from calibkit.steps.warmup.logs import log_times
from calibkit.steps.warmup.table import MIN_SAMPLES

__all__ = ["repeated_poses", "drift_table_from_log", "drift_table_from_streams", "analyse_log",
           "analyse_inputs", "early_look", "warm_tolerances"]


def warm_tolerances(cell) -> tuple[float, float]:
    """The cell's warm criteria: drift still to come (mm) and drift rate (mm/min)."""
    tol = cell.tolerances
    return (float(tol.get("warm_remaining_drift_mm", 0.5 * tol["repeatability_goal_mm"])),
            float(tol["warm_drift_mm_per_min"]))


def repeated_poses(q, tol: float = 2e-3, min_visits: int = MIN_SAMPLES) -> np.ndarray:
    """Label rows whose joint readings repeat (every joint within ``tol``) ≥ ``min_visits`` times.

    Parameters
    ----------
    q : (N, n) array, rad / m
    tol : float
    min_visits : int

    Returns
    -------
    (N,) int array
        Reference-pose index per row (0, 1, … in order of first visit), −1 for the others.
    """
    q = np.asarray(q, float)
    label = np.full(len(q), -1)
    centres, members = [], []
    for i, row in enumerate(q):
        for k, c in enumerate(centres):
            if np.all(np.abs(row - c) <= tol):
                members[k].append(i)
                break
        else:
            centres.append(row)
            members.append([i])
    n = 0
    for m in members:
        if len(m) >= min_visits:
            label[m] = n
            n += 1
    return label


def drift_table_from_log(ms, model, times=None, pose_tol: float = 2e-3):
    """A drift series from a measurement log without dedicated reference poses.

    Parameters
    ----------
    ms : MeasurementSet
        With ``temperature`` when logged.
    model : KinematicModel
        For the frames-only registration (fallback).
    times : (N,) array, optional
        s; default the reader's time stamps (``ms.meta["t_s"]``), else the row order.
    pose_tol : float
        Joint readings within this (rad / m) are the same configuration.

    Returns
    -------
    table : pandas.DataFrame
        ``t`` (s, or row index when there are no times), ``pose``, ``tracker_x/y/z`` (m),
        ``temperature_c``.
    assumptions : list of str
    time_unit : {"min", "row"}
    """
    ok = np.isfinite(ms.q).all(axis=1) & np.isfinite(ms.points[:, 0]).all(axis=1)
    tt = log_times(ms, times)
    ms = ms.subset(np.flatnonzero(ok))
    tt = None if tt is None else tt[ok]
    n = ms.n_poses
    assumptions = []
    if tt is None:
        t = np.arange(n, dtype=float)
        unit = "row"
        note = (ms.meta or {}).get("conventions", {}).get("timestamp", "no time stamps")
        assumptions.append(f"no usable time stamps ({note}): the row order is the time order, "
                           "one row per time step; τ and the time to warm are in rows and the "
                           "drift-rate criterion (mm/min) cannot be checked")
    else:
        t = tt - tt[0]
        unit = "min"
        gaps = np.diff(t)
        if gaps.size and gaps.max() > 5 * max(np.median(gaps), 1e-9):
            assumptions.append(f"real time stamps, uneven: longest gap {gaps.max() / 60:.0f} min "
                               f"(median step {np.median(gaps):.0f} s)")
    T = ms.temperature if ms.temperature is not None else np.full(n, np.nan)
    label = repeated_poses(ms.q, pose_tol)
    spans = [np.ptp(t[label == k]) for k in range(label.max() + 1)]
    good = [k for k, s in enumerate(spans) if s >= 0.3 * max(np.ptp(t), 1e-9)]
    if good:
        keep = np.isin(label, good)
        relabel = {k: i for i, k in enumerate(good)}
        P = ms.points[keep, 0]
        table = pd.DataFrame({"t": t[keep], "pose": [relabel[k] for k in label[keep]],
                              "tracker_x": P[:, 0], "tracker_y": P[:, 1], "tracker_z": P[:, 2],
                              "temperature_c": T[keep]})
        assumptions.append(f"{len(good)} joint configuration(s) visited ≥ {MIN_SAMPLES} times "
                           "across the log are the reference poses (same readings within "
                           f"{pose_tol * 1e3:g} mrad)")
        return table, assumptions, unit, "repeated configurations in the log"
    from calibkit.core.cleaning import register_frames

    reg = register_frames(ms, model)
    r = reg["residuals"][:, 0, :]
    table = pd.DataFrame({"t": t, "pose": 0, "tracker_x": r[:, 0], "tracker_y": r[:, 1],
                          "tracker_z": r[:, 2], "temperature_c": np.nan})
    assumptions.append(f"no configuration repeats across the log: the series is the residual of "
                       f"a frames-only registration ({reg['rms_mm']:.3f} mm RMS; each pose's "
                       "geometric error is scatter, the drift is its trend in time)")
    assumptions.append("the temperature is not a model of this series: the poses' geometric "
                       "errors can follow it by chance along the log (thermal.drift_from_log "
                       "tests a physical expansion against it instead)")
    return table, assumptions, unit, "frames-only registration residual"


def analyse_log(ms, model, drift_tol_mm: float = 0.025, rate_tol_mm_per_min: float = 0.002,
                times=None) -> WarmupAnalysis:
    """The warm verdict of a measurement log without reference poses (see the module).

    Returns
    -------
    WarmupAnalysis
        With ``method``, ``assumptions`` and ``time_unit`` (``"row"`` without time stamps).
    """
    table, assumptions, unit, method = drift_table_from_log(ms, model, times)
    rate = rate_tol_mm_per_min if unit == "min" else float("inf")
    a = analyse_drift(table, drift_tol_mm, rate, source=ms.source)
    a.method, a.assumptions, a.time_unit = method, assumptions, unit
    if unit == "row":
        a.rate_tol_mm_per_min = float(rate_tol_mm_per_min)
        u = 2 * a.remaining_std_mm if np.isfinite(a.remaining_std_mm) else 0.0
        a.warm = bool(np.isfinite(a.remaining_mm) and a.remaining_mm + u <= drift_tol_mm)
        a.warnings = [w for w in a.warnings if "poorly determined" not in w]
        if a.shared is not None and a.shared.tau_std_s > 0.3 * a.shared.tau_s:
            a.warnings.append(f"the time constant is poorly determined (τ = {a.shared.tau_s:.0f} "
                              f"± {a.shared.tau_std_s:.0f} rows)")
        if a.warm:
            a.recommendation = ("Warm at the end of the log, on the drift still to come only "
                                f"({a.remaining_mm:.4f} mm ≤ {drift_tol_mm} mm; the rate per "
                                "minute needs time stamps). Keep the time stamps intact next "
                                "time (export them as text, not through a spreadsheet).")
        else:
            a.recommendation = ("Not warm by the end of the log (drift still to come "
                                f"{a.remaining_mm:.4f} mm > {drift_tol_mm} mm, in row order). "
                                "Record a warm-up run with reference poses and time stamps.")
    return a


def drift_table_from_streams(joints: pd.DataFrame, tracker: pd.DataFrame, tol: float = 1e-3,
                             min_duration: float = 2.0, pose_tol: float = 2e-3,
                             offset: float | None = None):
    """A drift table from a streamed joint log and a streamed tracker log.

    Parameters
    ----------
    joints : pandas.DataFrame
        :func:`calibkit.io.streams.read_rtde_log`: ``t``, ``q0 … q5``, ``temperature_c``.
    tracker : pandas.DataFrame
        :func:`calibkit.io.streams.read_tracker_stream`: ``t``, ``x, y, z`` (m).
    tol, min_duration : float
        Static plateau: joints within ``tol`` (rad) for ``min_duration`` s.
    pose_tol : float
        Plateaus at the same readings (rad) are visits of one reference pose.
    offset : float, optional
        Tracker → robot clock offset, s (default: aligned on the motion).

    Returns
    -------
    table : pandas.DataFrame
        ``t`` (s, robot clock, from its first sample), ``pose``, ``tracker_x/y/z`` (m),
        ``temperature_c`` (°C), ``n_tracker`` (samples averaged).
    assumptions : list of str
    """
    from calibkit.io.streams import clock_offset_long, pair_plateaus, static_plateaus

    qcols = [c for c in joints.columns if c.startswith("q") and c[1:].isdigit()]
    tr, q = joints["t"].to_numpy(float), joints[qcols].to_numpy(float)
    tt, p = tracker["t"].to_numpy(float), tracker[["x", "y", "z"]].to_numpy(float)
    if offset is None:
        offset = clock_offset_long(tr, q, tt, p)
    pl = static_plateaus(tr, q, tol=tol, min_duration=min_duration)
    qm, pts, cnt = pair_plateaus(pl, tt, p, offset=offset, margin=0.2)
    ok = cnt > 0
    label = repeated_poses(qm[ok], pose_tol)
    if label.max() < 0:
        raise DataError(f"No joint configuration is held still ≥ {MIN_SAMPLES} times in the "
                        "joint log: there is no reference pose to follow.",
                        where=joints.attrs.get("meta", {}).get("source", "joint log"),
                        fix="have the warm-up programme stop at the reference pose(s) "
                            "regularly (docs/formats/02_warmup.md#joint-log).")
    mid = 0.5 * (pl["t_start"].to_numpy() + pl["t_end"].to_numpy())[ok]
    T = (np.interp(mid, tr, joints["temperature_c"].to_numpy(float))
         if "temperature_c" in joints else np.full(mid.size, np.nan))
    sel = label >= 0
    P = pts[ok][sel]
    table = pd.DataFrame({"t": mid[sel] - tr[0], "pose": label[sel], "tracker_x": P[:, 0],
                          "tracker_y": P[:, 1], "tracker_z": P[:, 2], "temperature_c": T[sel],
                          "n_tracker": cnt[ok][sel]})
    assumptions = [f"tracker clock + {offset:.2f} s = robot clock (aligned on the motion)",
                   f"{len(pl)} static plateaus (joints within {tol * 1e3:g} mrad for ≥ "
                   f"{min_duration:g} s); {int(label.max()) + 1} configuration(s) held ≥ "
                   f"{MIN_SAMPLES} times are the reference poses",
                   "temperature: the joint log's mean joint temperature at mid-plateau"]
    return table, assumptions


def analyse_inputs(files, model, drift_tol_mm: float = 0.025,
                   rate_tol_mm_per_min: float = 0.002) -> WarmupAnalysis:
    """The step's analysis of its stored files (:class:`calibkit.workflow.acquire.StepFiles`).

    The latest drift table when there is one; else the latest joint log + tracker stream;
    else the latest measurement log.

    Raises
    ------
    CellError
        None of these is stored (or a joint log without its tracker stream).
    """
    from calibkit.io.drift import read_drift_table
    from calibkit.io.streams import read_rtde_log, read_tracker_stream

    cell = files.cell
    rel = lambda p: str(p.relative_to(cell.path / "raw"))  # noqa: E731
    drift, jl, ts, log = (files.latest(k) for k in ("drift", "joint_log", "tracker_stream",
                                                     "tracker_log"))
    if drift is not None:
        a = analyse_drift(read_drift_table(drift), drift_tol_mm, rate_tol_mm_per_min,
                          source=drift.name)
        a.inputs = [rel(drift)]
        return a
    if jl is not None and ts is not None:
        table, assumptions = drift_table_from_streams(read_rtde_log(jl), read_tracker_stream(ts))
        a = analyse_drift(table, drift_tol_mm, rate_tol_mm_per_min, source=jl.name)
        a.method, a.assumptions, a.inputs = "streamed logs", assumptions, [rel(jl), rel(ts)]
        return a
    if log is not None:
        from calibkit.io.readers import read_measurements

        _, ms = read_measurements(log)
        a = analyse_log(ms, model, drift_tol_mm, rate_tol_mm_per_min)
        a.inputs = [rel(log)]
        return a
    from calibkit.inputs import import_hint, kind

    raise CellError("02_warmup has no drift table, no pair of streamed logs (joint_log and "
                    "tracker_stream) and no measurement log to analyse.", where=str(cell.path),
                    fix="import one: " + import_hint(cell, "02_warmup", kind("02_warmup",
                                                                              "drift")) + ".")


def early_look(a: WarmupAnalysis, minutes: float) -> WarmupAnalysis:
    """The same analysis on the first ``minutes`` of the series (what stopping early says)."""
    d = a.data
    first = d[d["t"] <= d["t"].min() + minutes * 60.0]
    table = pd.DataFrame({"t": first["t"], "pose": first["pose"], "tracker_x": first["x"],
                          "tracker_y": first["y"], "tracker_z": first["z"],
                          "temperature_c": first["temperature_c"],
                          "tracker_std": first["std"]})
    out = analyse_drift(table, a.drift_tol_mm, a.rate_tol_mm_per_min,
                        source=f"first {minutes:g} min")
    out.method, out.assumptions, out.inputs = a.method, a.assumptions, a.inputs
    return out
