"""The warm-up verdict: is the robot warm, and when will it be?

"A calibration is valid at the temperature it was taken." An arm grows as its motors and
gearboxes warm up — tenths of a millimetre at the tool over the first hour — so the guide's
order is *warm up, then calibrate warm* (or, failing that, model the drift).
:func:`analyse_drift` fits the models of :mod:`calibkit.steps.warmup.fits` and chooses one; the
robot is **warm** when the predicted remaining drift is below ``drift_tol_mm`` *and* the drift
rate is below ``rate_tol_mm_per_min`` (the cell's ``warm_drift_mm_per_min``); the time to warm
from the first sample (a cold start, if the series begins at switch-on) follows from the fitted
τ. :class:`WarmupAnalysis` holds the outcome and the recommendation.

Units: SI inside (m, s, °C); tables add mm, µm, min for reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.steps.warmup.fits import (FirstOrderFit, LinearTemperatureFit, SharedFirstOrderFit, _aic,
                                   fit_first_order, fit_first_order_shared, fit_linear_temperature)
from calibkit.steps.warmup.table import AXES, MIN_SAMPLES, check_drift_table


@dataclass
class WarmupAnalysis:
    """Outcome of :func:`analyse_drift`.

    Attributes
    ----------
    data : pandas.DataFrame
        The cleaned series (:func:`check_drift_table`) with the displacement ``dx dy dz`` from
        each pose's first sample, m.
    per_axis : pandas.DataFrame
        First-order fit of each pose and axis with its own τ: ``offset_mm``, ``amplitude_mm``,
        ``amplitude_std_mm``, ``tau_min``, ``tau_std_min``, ``rms_um``.
    shared : SharedFirstOrderFit
        Common-τ fit over every pose and axis (series ordered pose-major, then x, y, z).
    linear : LinearTemperatureFit or None
    temperature_fit : FirstOrderFit or None
        First-order fit of the temperature in time (for the linear-in-T model's future).
    models : pandas.DataFrame
        One row per candidate model: ``n_params``, ``rms_um``, ``aic``, ``chosen``.
    model : str
        ``"first_order"``, ``"linear_temperature"`` or ``"constant"``.
    t_end_s : float
        Time of the last sample, s.
    remaining_mm, remaining_std_mm : float
        Predicted drift still to come after the last sample (largest over the poses), mm.
    rate_mm_per_min : float
        Drift rate at the last sample, mm/min.
    time_to_warm_min, time_to_warm_std_min : float
        From the first sample until both criteria hold (NaN when the model never settles).
    warm : bool
    drift_tol_mm, rate_tol_mm_per_min : float
    recommendation : str
    warnings : list of str
    """

    data: pd.DataFrame
    per_axis: pd.DataFrame
    shared: SharedFirstOrderFit | None
    linear: LinearTemperatureFit | None
    temperature_fit: FirstOrderFit | None
    models: pd.DataFrame
    model: str
    t_end_s: float
    t_start_s: float
    remaining_mm: float
    remaining_std_mm: float
    rate_mm_per_min: float
    time_to_warm_min: float
    time_to_warm_std_min: float
    warm: bool
    drift_tol_mm: float
    rate_tol_mm_per_min: float
    recommendation: str
    total_drift_mm: float
    noise_um: float
    observed_rate_mm_per_min: float = float("nan")
    observed_rate_std_mm_per_min: float = float("nan")
    warnings: list = field(default_factory=list)
    #: How the drift series was obtained and what that assumed (:mod:`calibkit.steps.warmup.sources`).
    method: str = "reference poses"
    assumptions: list = field(default_factory=list)
    #: Raw names of the files analysed.
    inputs: list = field(default_factory=list)
    #: ``"min"``; ``"row"`` when a log had no usable time stamps (row order as time: τ and the
    #: time to warm are then in rows, the rate criterion is not checked).
    time_unit: str = "min"

    @property
    def tau_min(self) -> float:
        if self.time_unit != "min":
            return float("nan")
        return self.shared.tau_s / 60.0 if self.shared is not None else float("nan")

    @property
    def tau_std_min(self) -> float:
        if self.time_unit != "min":
            return float("nan")
        return self.shared.tau_std_s / 60.0 if self.shared is not None else float("nan")

    def text(self) -> str:
        """The verdict, the recommendation, the notes and the assumptions, for printing."""
        lines = [f"{'WARM' if self.warm else 'NOT WARM'} ({self.method}): {self.recommendation}"]
        lines += [f"note: {w}" for w in self.warnings]
        lines += [f"assumed: {a}" for a in self.assumptions]
        return "\n".join(lines)

    def summary(self) -> dict:
        """Headline numbers (units in the keys)."""
        if self.time_unit != "min":
            rows = {"time_to_warm_min": float("nan"), "drift_rate_per_min_mm": float("nan"),
                    "observed_rate_per_min_mm": float("nan"), "series_length_min": float("nan"),
                    "temperature_time_constant_min": None,
                    "time_constant_rows": (self.shared.tau_s if self.shared is not None
                                           else float("nan")),
                    "time_to_warm_rows": self.time_to_warm_min * 60.0,
                    "series_length_rows": self.t_end_s - self.t_start_s}
        else:
            rows = {}
        return {**self._summary(), **rows, "method": self.method, "time_unit": self.time_unit}

    def _summary(self) -> dict:
        return {"warm": self.warm, "time_to_warm_min": self.time_to_warm_min,
                "remaining_drift_mm": self.remaining_mm,
                "time_constant_min": self.tau_min, "time_constant_std_min": self.tau_std_min,
                "drift_rate_per_min_mm": self.rate_mm_per_min, "model": self.model,
                "observed_rate_per_min_mm": self.observed_rate_mm_per_min,
                "temperature_time_constant_min": (self.temperature_fit.tau_s / 60.0
                                                  if self.temperature_fit is not None
                                                  else None),
                "total_drift_mm": self.total_drift_mm,
                "series_length_min": (self.t_end_s - self.t_start_s) / 60.0}


def _settle_time(A, tau, drift_tol, rate_tol):
    """Time after t0 at which |A| e^{-t/τ} < drift_tol and |A|/τ e^{-t/τ} < rate_tol."""
    A = abs(A)
    if A <= 0:
        return 0.0
    need = max(A / drift_tol, A / (tau * rate_tol), 1.0)
    return tau * math.log(need)


def analyse_drift(df: pd.DataFrame, drift_tol_mm: float = 0.025,
                  rate_tol_mm_per_min: float = 0.002, temperature_unit: str = "C",
                  source: str = "drift table") -> WarmupAnalysis:
    """Fit the drift of the reference poses, choose a model, and give the warm verdict.

    Parameters
    ----------
    df : pandas.DataFrame
        A drift series (:func:`drift_series`; columns in :func:`check_drift_table`).
    drift_tol_mm : float
        Largest drift still to come for the robot to count as warm, mm.
    rate_tol_mm_per_min : float
        Largest drift rate for the robot to count as warm, mm/min (``warm_drift_mm_per_min``).
    temperature_unit : {"C", "F", "K"}
        Unit of ``temperature_c`` in ``df``.
    source : str

    Returns
    -------
    WarmupAnalysis
    """
    d = check_drift_table(df, temperature_unit, source)
    poses = list(pd.unique(d["pose"]))
    ts, ys, sig, Ts, labels = [], [], [], [], []
    disp = np.zeros((len(d), 3))
    for p in poses:
        m = (d["pose"] == p).to_numpy()
        g = d[m]
        P = g[["x", "y", "z"]].to_numpy(float)
        D = P - P[0]
        disp[m] = D
        s = g["std"].to_numpy(float)
        s = s if np.isfinite(s).all() and (s > 0).all() else None
        for k, a in enumerate(AXES):
            ts.append(g["t"].to_numpy(float))
            ys.append(D[:, k])
            sig.append(s)
            Ts.append(g["temperature_c"].to_numpy(float))
            labels.append((p, a))
    d = d.assign(dx=disp[:, 0], dy=disp[:, 1], dz=disp[:, 2])
    t_start, t_end = float(d["t"].min()), float(d["t"].max())
    span = t_end - t_start
    warnings = []
    noise = float(np.nanmedian(d["std"])) if np.isfinite(d["std"]).any() else float("nan")
    # per-axis fits, each with its own τ
    rows = []
    for (p, a), t, y, s in zip(labels, ts, ys, sig):
        try:
            f = fit_first_order(t, y, s)
            sd = f.std
            resolved = (np.isfinite(sd[2]) and t[1] - t[0] <= f.tau_s <= 100 * max(span, 1.0))
            rows.append({"pose": p, "axis": a, "offset_mm": f.offset * 1e3,
                         "amplitude_mm": f.amplitude * 1e3, "amplitude_std_mm": sd[1] * 1e3,
                         "tau_min": f.tau_s / 60 if resolved else np.nan,
                         "tau_std_min": sd[2] / 60 if resolved else np.nan,
                         "rms_um": math.sqrt(f.rss / f.n) * 1e6})
        except (DataError, ValueError, np.linalg.LinAlgError):
            rows.append({"pose": p, "axis": a, "offset_mm": np.nan, "amplitude_mm": np.nan,
                         "amplitude_std_mm": np.nan, "tau_min": np.nan, "tau_std_min": np.nan,
                         "rms_um": np.nan})
    per_axis = pd.DataFrame(rows)
    # candidate models
    n = int(sum(len(t) for t in ts))
    S = len(ts)
    cands = []
    rss_const = float(sum(np.sum((y - y.mean()) ** 2) for y in ys))
    cands.append(("constant", S, rss_const))
    shared = None
    no_tau = False
    try:
        shared = fit_first_order_shared(ts, ys, sig)
        dt = float(np.median(np.diff(np.sort(np.unique(d["t"]))))) if len(d) > 1 else 1.0
        if not np.isfinite(shared.tau_s) or shared.tau_s > 100 * max(span, 1.0) \
                or shared.tau_s < dt:
            raise ValueError("no time constant in the sampled range")
        cands.append(("first_order", 2 * S + 1, shared.rss))
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        shared = None
        no_tau = True
    linear = tfit = None
    if all(np.isfinite(T).all() for T in Ts):
        try:
            linear = fit_linear_temperature(Ts, ys)
            if not np.any(np.abs(linear.slopes) > 3 * linear.slopes_std):
                raise DataError("no displacement follows the temperature (every slope is "
                                "within 3σ of zero)", where=source,
                                fix=("log the temperature where the robot warms (or leave "
                                     "the column out): the drift is then fitted in time "
                                     "alone."))
            cands.append(("linear_temperature", 2 * S, linear.rss))
            tt = d.groupby("t")["temperature_c"].mean()
            tfit = fit_first_order(tt.index.to_numpy(float), tt.to_numpy(float))
        except DataError as e:
            warnings.append(f"no linear-in-temperature model: {e.what}")
            linear = tfit = None
    models = pd.DataFrame([{"model": m, "n_params": k, "rms_um": math.sqrt(r / n) * 1e6,
                            "aic": _aic(r, n, k)} for m, k, r in cands]).set_index("model")
    chosen = str(models["aic"].idxmin())
    models["chosen"] = models.index == chosen
    # the drift rate actually observed at the end of the series (model-free evidence)
    obs, obs_sd = [], []
    for p in poses:
        g = d[d["pose"] == p]
        m = len(g) if chosen == "constant" else max(MIN_SAMPLES, len(g) // 3)
        tail = g.iloc[-m:]
        tm = (tail["t"].to_numpy() - tail["t"].mean()) / 60.0
        if np.ptp(tm) <= 0:
            continue
        D = tail[["x", "y", "z"]].to_numpy() * 1e3
        A = np.column_stack([np.ones_like(tm), tm])
        coef, *_ = np.linalg.lstsq(A, D, rcond=None)
        r = D - A @ coef
        s2 = np.sum(r * r, axis=0) / max(len(tm) - 2, 1)
        sd = np.sqrt(s2 / np.sum(tm * tm))
        obs.append(float(np.linalg.norm(coef[1])))
        obs_sd.append(float(np.linalg.norm(sd)))
    k_obs = int(np.argmax(obs)) if obs else 0
    rate_obs = obs[k_obs] if obs else float("nan")
    rate_obs_sd = obs_sd[k_obs] if obs else float("nan")
    # the verdict, from the chosen model
    rate_tol = rate_tol_mm_per_min
    amp = np.zeros(len(poses))
    remaining = rate = t_warm = t_warm_std = rem_std = float("nan")
    if chosen == "first_order":
        tau = shared.tau_s
        A = shared.amplitudes.reshape(len(poses), 3)
        amp = np.linalg.norm(A, axis=1) * 1e3  # mm, per pose
        decay = math.exp(-(t_end - shared.t0) / tau)
        remaining = float(np.max(amp) * decay)
        rate = float(np.max(amp) * decay / (tau / 60.0))
        t_warm = _settle_time(np.max(amp), tau / 60.0, drift_tol_mm, rate_tol) \
            + (shared.t0 - t_start) / 60.0
        # uncertainties by the delta method on (amplitudes of the worst pose, τ)
        pw = int(np.argmax(amp))
        idx = [2 * (3 * pw + k) + 1 for k in range(3)] + [2 * S]
        C = shared.cov[np.ix_(idx, idx)]
        a = A[pw] * 1e3
        an = np.linalg.norm(a)
        g_rem = np.concatenate([a / an * decay, [an * decay * (t_end - shared.t0) / tau ** 2]])
        Cm = C.copy()
        Cm[:3, :3] *= 1e6
        Cm[:3, 3] *= 1e3
        Cm[3, :3] *= 1e3
        rem_std = float(math.sqrt(max(g_rem @ Cm @ g_rem, 0.0)))
        h = 1e-6
        def tw(av, tv):
            return _settle_time(np.linalg.norm(av), tv / 60.0, drift_tol_mm, rate_tol)
        g_tw = np.array([(tw(a + h * e, tau) - tw(a - h * e, tau)) / (2 * h) for e in np.eye(3)]
                        + [(tw(a, tau * (1 + h)) - tw(a, tau * (1 - h))) / (2 * h * tau)])
        t_warm_std = float(math.sqrt(max(g_tw @ Cm @ g_tw, 0.0)))
    elif chosen == "linear_temperature":
        k = linear.slopes.reshape(len(poses), 3)  # m/K
        kn = np.linalg.norm(k, axis=1) * 1e3  # mm/K
        T_inf = tfit.offset + tfit.amplitude
        T_end = float(tfit.predict([t_end])[0])
        dT_left = abs(T_inf - T_end)
        remaining = float(np.max(kn) * dT_left)
        tau_T = tfit.tau_s / 60.0
        rate = float(remaining / tau_T)
        amp = kn * abs(tfit.amplitude)
        t_warm = _settle_time(np.max(amp), tau_T, drift_tol_mm, rate_tol) \
            + (tfit.t0 - t_start) / 60.0
        rem_std = float(np.max(linear.slopes_std.reshape(len(poses), 3).sum(axis=1)) * 1e3
                        * dT_left)
        t_warm_std = float(tfit.std[2] / 60.0 * math.log(max(np.max(amp) / drift_tol_mm, 1.0)))
    else:  # constant: no significant drift; the rate is the observed one
        remaining, rem_std = 0.0, float("nan")
        rate = rate_obs
        t_warm, t_warm_std = 0.0, float("nan")
    determined = not ((chosen == "first_order" and shared.tau_std_s > 0.3 * shared.tau_s)
                      or (chosen == "linear_temperature"
                          and not tfit.std[2] <= 0.3 * tfit.tau_s))
    if chosen == "constant":
        warm = bool(np.isfinite(rate_obs) and rate_obs + rate_obs_sd <= rate_tol)
    else:
        u = 2 * rem_std if np.isfinite(rem_std) else 0.0
        warm = bool(determined and np.isfinite(remaining) and remaining + u <= drift_tol_mm
                    and rate <= rate_tol)
    total = float(np.max(np.linalg.norm(
        np.vstack([d.loc[d["pose"] == p, ["dx", "dy", "dz"]].to_numpy()[-1:] for p in poses]),
        axis=1)) * 1e3)
    if chosen == "first_order" and shared.tau_std_s > 0.3 * shared.tau_s:
        warnings.append(f"the time constant is poorly determined (τ = {tau / 60:.0f} ± "
                        f"{shared.tau_std_s / 60:.0f} min): record for longer (≥ 2 τ)")
    if chosen == "first_order" and span < shared.tau_s:
        warnings.append("the series is shorter than one time constant: the remaining drift is "
                        "an extrapolation")
    if no_tau and chosen != "constant":
        warnings.append("no time constant can be fitted: over this series the drift is still "
                        "a straight line in time (record for longer, ≥ 2 τ)")
    if chosen == "constant":
        warnings.append(f"no significant drift over the series (observed rate "
                        f"{rate_obs:.5f} ± {rate_obs_sd:.5f} mm/min)")
    rec = _recommendation(warm, chosen, t_warm, (t_end - t_start) / 60.0, remaining,
                          drift_tol_mm, linear, determined)
    return WarmupAnalysis(d, per_axis, shared, linear, tfit, models, chosen, t_end, t_start,
                          remaining, rem_std, rate, float(t_warm), float(t_warm_std), warm,
                          float(drift_tol_mm), float(rate_tol), rec, total, noise * 1e6,
                          rate_obs, rate_obs_sd, warnings)


def _recommendation(warm, model, t_warm, t_len, remaining, tol, linear,
                    determined: bool = True) -> str:
    """The guide's order: warm up, calibrate warm, or a thermal model."""
    if warm and model == "constant":
        return ("Warm: no significant drift, calibrate now. (The series started warm, so it "
                "does not tell how long a cold start takes: record one from switch-on.)")
    if model == "constant":
        return ("No exponential drift is seen, but the drift rate is above the tolerance: "
                "record a longer series.")
    if warm:
        when = (f"about {t_warm:.0f} min" if np.isfinite(t_warm) and t_warm > 0
                else "a few minutes")
        return (f"Warm: calibrate now, at this thermal state. Before every measurement session "
                f"run the warm-up program for {when} from a cold start.")
    if not determined:
        return ("Not warm, and the series is too short to tell when it will be: keep running "
                "the warm-up program and recording the reference poses (at least two time "
                "constants, typically 1–2 h), then decide.")
    if np.isfinite(t_warm) and t_warm <= 4 * 60:
        left = max(t_warm - t_len, 0.0)
        return (f"Not warm yet: keep running the warm-up program for about {left:.0f} more min "
                f"({t_warm:.0f} min from a cold start), then calibrate warm.")
    extra = ""
    if linear is not None:
        k = float(np.max(np.abs(linear.slopes)) * 1e3)
        extra = f" (up to {k:.3f} mm/K per axis)"
    return ("The drift does not settle within a few hours: calibrate with a thermal model "
            f"(compensate the drift against temperature{extra}) or stabilise the cell's "
            "temperature.")
