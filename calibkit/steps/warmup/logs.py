"""Drift in a real measurement log without a repeated pose.

:func:`drift_from_log`: after a frames-only registration the residuals mix the geometric error
of each pose with the drift, so only what correlates with temperature or with time along the
log (a uniform thermal expansion of the arm, a slow trend of the residuals) can be separated;
the function reports what it finds or why nothing can be (:class:`LogDrift`). An expansion
coefficient above :data:`MAX_PLAUSIBLE_EXPANSION` is not believed.

Units: m, °C, 1/K; the table adds µm for reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.steps.warmup.fits import SharedFirstOrderFit, fit_first_order_shared
from calibkit.steps.warmup.table import temperature_celsius


@dataclass
class LogDrift:
    """Outcome of :func:`drift_from_log`.

    Attributes
    ----------
    registration_rms_mm : float
        RMS residual of the frames-only registration, mm.
    expansion_per_K : float
        Fitted uniform expansion of the arm per kelvin (residual ≈ k ΔT · p(q), with p the
        nominal target position in the base frame), 1/K, and its 1σ ``expansion_std_per_K``.
    expansion_std_per_K : float
    temperature_span_C : float
    trend : SharedFirstOrderFit or None
        First-order fit of the residual axes along the log's row order (time proxy): τ in
        rows, amplitudes in m.
    correlation_T : (3,) array
        Correlation of each residual axis with the temperature.
    found : bool
        Whether a drift stands out of the residual scatter (≥ 3σ).
    message : str
        What was found, or why nothing can be.
    table : pandas.DataFrame
        Per pose: ``row``, ``temperature_c``, residual ``rx ry rz`` (mm), ``r_mm``.
    """

    registration_rms_mm: float
    expansion_per_K: float
    expansion_std_per_K: float
    temperature_span_C: float
    trend: SharedFirstOrderFit | None
    correlation_T: np.ndarray
    found: bool
    message: str
    table: pd.DataFrame


#: Largest plausible uniform expansion of a robot arm, 1/K (5× aluminium's 2.3e-5/K).
MAX_PLAUSIBLE_EXPANSION = 1e-4


def log_times(ms, times=None):
    """Times (s) of the poses of a log: ``times``, else the reader's ``meta["t_s"]`` (indexed
    by ``pose_ids``), else None (no usable time stamps)."""
    if times is not None:
        t = np.asarray(times, float)
        if t.shape != (ms.n_poses,):
            raise DataError(f"{t.size} times for {ms.n_poses} poses.", where=ms.source,
                            fix="give one time (s) per pose.")
        return t
    ts = (ms.meta or {}).get("t_s")
    if ts is None:
        return None
    t = np.asarray(ts, float)[np.asarray(ms.pose_ids, int)]
    return t if np.isfinite(t).all() else None


def drift_from_log(ms, model, min_span_C: float = 0.5,
                   seconds_per_row: float | None = None, level: str = "frames",
                   times=None) -> LogDrift:
    """Drift in a long measurement log without a repeated pose (real data).

    After a frames-only registration (:func:`calibkit.core.cleaning.register_frames`), each
    residual holds the pose's own geometric error plus any drift. Two drifts can be told
    apart from the geometric scatter: (1) a uniform thermal expansion of the arm, which moves a
    target at ``p(q)`` (base frame) by ``k ΔT · p(q)`` — fitted as one coefficient ``k``
    against the temperature column; (2) a slow trend of the residuals along the log (row order
    as the time proxy when the timestamps are unusable), fitted by a first-order model in rows.

    Parameters
    ----------
    ms : MeasurementSet
        With ``temperature`` (°C); finite readings only.
    model : KinematicModel
    min_span_C : float
        Below this temperature span no expansion can be told from the scatter (reported).
    seconds_per_row : float, optional
        Mean time between rows, s, when known: the trend's τ is then given in minutes.
    level : str
        ``"frames"`` (default): frames-only registration, the geometry stays nominal; or an
        identification level of :func:`calibkit.core.identification.identify` (``"full"``...) that
        absorbs the geometric errors first, so that the residuals are closer to noise + drift.
    times : (N,) array, optional
        Time of each pose, s. Default: the reader's time stamps (``ms.meta["t_s"]``, e.g.
        :func:`calibkit.io.ipa.read_ipa` with intact stamps); the trend is then fitted against
        the real times (uneven spacing and gaps included), otherwise against the row order.

    Returns
    -------
    LogDrift
    """
    from calibkit.core.cleaning import register_frames

    if ms.temperature is None:
        raise DataError("The log has no temperature column.", where=ms.source,
                        fix="read a log with temperatures, or use analyse_drift on a "
                            "repeated reference pose.")
    T = temperature_celsius(ms.temperature, "C", f"{ms.source}, temperature")
    tt = log_times(ms, times)
    ok = np.isfinite(T) & np.isfinite(ms.q).all(axis=1) & np.isfinite(ms.points).all(axis=(1, 2))
    ms = ms.subset(np.flatnonzero(ok))
    T = T[ok]
    tt = None if tt is None else tt[ok]
    if level == "frames":
        reg = register_frames(ms, model)
        r = reg["residuals"][:, 0, :]  # (N, 3) m, base frame
        Tb = model.fk(ms.q)
        t2t = reg["target2tool"][0]
        rms = reg["rms_mm"]
    else:
        from calibkit.core.identification import identify

        res = identify(model, ms, level=level)
        r = res.residuals[:, 0, :]
        Tb = res.model.fk(ms.q)
        t2t = res.target2tool[0]
        rms = float(np.sqrt(np.mean(np.sum(r * r, axis=1))) * 1e3)
    p = np.einsum("nij,j->ni", Tb[:, :3, :3], t2t) + Tb[:, :3, 3]
    dT = T - T.mean()
    x = (dT[:, None] * p).ravel()
    y = r.ravel()
    denom = float(x @ x)
    span = float(np.ptp(T))
    if denom > 0:
        k = float(x @ y) / denom
        res = y - k * x
        s2 = float(res @ res) / max(len(y) - 1, 1)
        k_std = math.sqrt(s2 / denom)
    else:
        k, k_std = float("nan"), float("inf")
    corr = np.array([np.corrcoef(dT, r[:, a])[0, 1] if np.ptp(T) > 0 else np.nan
                     for a in range(3)])
    rows = np.arange(len(r), dtype=float) if tt is None else tt - tt[0]
    rn = np.linalg.norm(r, axis=1)
    trend = None
    try:
        trend = fit_first_order_shared([rows] * 3, [r[:, a] for a in range(3)])
        step = 1.0 if tt is None else float(np.median(np.diff(rows))) if len(rows) > 1 else 1.0
        if not (np.isfinite(trend.tau_s) and step <= trend.tau_s <= 100 * max(np.ptp(rows), 1)):
            trend = None
    except (DataError, ValueError, np.linalg.LinAlgError):
        trend = None
    plausible = bool(np.isfinite(k) and abs(k) <= MAX_PLAUSIBLE_EXPANSION)
    found = bool(np.isfinite(k) and abs(k) > 3 * k_std and span >= min_span_C and plausible)
    lever = float(np.sqrt(np.mean(np.sum(p * p, axis=1))))
    if span < min_span_C:
        msg = (f"temperature spans only {span:.2f} °C: a uniform expansion of "
               f"{abs(k) if np.isfinite(k) else 0:.2e}/K ± {k_std:.1e}/K would move the targets "
               f"by ~{abs(k_std) * span * lever * 1e3:.4f} mm (1σ) over the log, invisible in "
               f"the {rms:.3f} mm RMS of the registration residuals")
    elif not plausible:
        msg = (f"the fitted expansion {k:.2e}/K ± {k_std:.1e}/K over {span:.2f} °C is not "
               f"physical (an arm expands ~1–2e-5/K): the {rms:.3f} mm RMS residuals are "
               "geometric errors of the poses that happen to correlate with the temperature, "
               "not drift")
    elif found:
        msg = (f"uniform expansion {k:.2e}/K ± {k_std:.1e}/K (aluminium 2.3e-5/K, steel "
               f"1.2e-5/K) over {span:.2f} °C: {abs(k) * span * lever * 1e3:.4f} mm at the "
               "tool")
    else:
        msg = (f"no expansion stands out: {k:.2e}/K ± {k_std:.1e}/K over {span:.2f} °C, within "
               f"the scatter of the {rms:.3f} mm RMS registration residuals (geometric errors "
               "of the poses, not drift)")
    if trend is not None:
        A = float(np.linalg.norm(trend.amplitudes)) * 1e3
        idx = [1, 3, 5]
        A_sd = float(math.sqrt(max(np.sum(np.diag(trend.cov)[idx]), 0.0))) * 1e3
        unit = "rows"
        tau, tau_sd = trend.tau_s, trend.tau_std_s
        if tt is not None:
            unit, tau, tau_sd = "min", tau / 60, tau_sd / 60
        elif seconds_per_row:
            unit, tau, tau_sd = "min", tau * seconds_per_row / 60, tau_sd * seconds_per_row / 60
        msg += (f"; along the log the residuals drift by {A:.3f} ± {A_sd:.3f} mm with τ "
                f"{tau:.0f} ± {tau_sd:.0f} {unit}"
                + (" (real time stamps)" if tt is not None else
                   "" if seconds_per_row else " (no usable timestamps: no time constant in "
                   "minutes)")
                + (" — the poses are not in random order, so part of it may be geometry"
                   if abs(np.corrcoef(rows, rn)[0, 1]) > 0.5 else ""))
    else:
        msg += "; no first-order trend along the log"
    table = pd.DataFrame({"row": np.asarray(ms.pose_ids), "t_s": rows if tt is not None
                          else np.full(len(rows), np.nan), "temperature_c": T,
                          "rx": r[:, 0] * 1e3, "ry": r[:, 1] * 1e3, "rz": r[:, 2] * 1e3,
                          "r_mm": rn * 1e3})
    return LogDrift(rms, k, k_std, span, trend, corr, found, msg, table)
