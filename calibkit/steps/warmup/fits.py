"""The drift models: first order in time, linear in temperature, and their comparison.

The displacement of each pose from its first sample, per tracker axis, is fitted by:

- a **first-order** (exponential) model in time, ``d(t) = c + A (1 − exp(−(t − t0)/τ))``:
  per axis with its own τ (:func:`fit_first_order`, reported with uncertainties), and jointly
  with one τ shared by every axis and pose (:func:`fit_first_order_shared`: the arm has one
  dominant thermal time constant; this fit is the one used for the verdict);
- a model **linear in temperature**, ``d = c + k (T − T0)`` (:func:`fit_linear_temperature`),
  when temperatures are logged; its future needs the temperature's own first-order fit;
- a **constant** (no significant drift).

The model is chosen by residuals (Akaike's criterion, ``N ln(RSS/N) + 2k``, which charges each
extra parameter: ``_aic``). Covariances are the least-squares ones scaled by the residual
variance.

Units: t s, d m, T °C, τ s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from calibkit.core.errors import DataError
from calibkit.steps.warmup.table import MIN_SAMPLES


def _first_order(t, c, A, tau, t0):
    return c + A * (1.0 - np.exp(-(t - t0) / tau))


def _tau_start(t, y):
    """Rough τ: the time to reach 63 % of the total change (bounded to the data span)."""
    span = max(t[-1] - t[0], 1e-9)
    y0, y1 = np.median(y[:max(2, len(y) // 10)]), np.median(y[-max(2, len(y) // 10):])
    if abs(y1 - y0) < 1e-15:
        return span / 3
    frac = (y - y0) / (y1 - y0)
    k = np.flatnonzero(frac >= 0.63)
    tau = (t[k[0]] - t[0]) if k.size else span
    return float(np.clip(tau, span / 50, 5 * span))


def _cov(sol, dof):
    s2 = float(np.sum(sol.fun ** 2) / max(dof, 1))
    try:
        return np.linalg.inv(sol.jac.T @ sol.jac) * s2, s2
    except np.linalg.LinAlgError:
        return np.full((sol.x.size, sol.x.size), np.nan), s2


@dataclass
class FirstOrderFit:
    """``y(t) = offset + amplitude · (1 − exp(−(t − t0)/τ))`` fitted to one series.

    Attributes
    ----------
    offset, amplitude : float
        Same unit as ``y`` (m for positions).
    tau_s : float
        Time constant, s.
    t0 : float
        Time origin (the first sample), s.
    cov : (3, 3) array
        Covariance of (offset, amplitude, τ).
    residuals : (N,) array
    rss : float
    n : int
    """

    offset: float
    amplitude: float
    tau_s: float
    t0: float
    cov: np.ndarray
    residuals: np.ndarray
    rss: float
    n: int

    @property
    def std(self) -> np.ndarray:
        """1σ of (offset, amplitude, τ)."""
        return np.sqrt(np.clip(np.diag(self.cov), 0, None))

    def predict(self, t) -> np.ndarray:
        return _first_order(np.asarray(t, float), self.offset, self.amplitude, self.tau_s,
                            self.t0)


def fit_first_order(t, y, sigma=None, tau0: float | None = None) -> FirstOrderFit:
    """Least-squares first-order fit ``y = c + A (1 − exp(−(t − t0)/τ))`` of one series.

    Parameters
    ----------
    t : (N,) array_like
        s, increasing.
    y : (N,) array_like
    sigma : float or (N,) array_like, optional
        σ of ``y`` (weights; the covariance is scaled by the residuals anyway).
    tau0 : float, optional
        Starting τ, s.

    Returns
    -------
    FirstOrderFit

    Raises
    ------
    DataError
        Fewer than :data:`MIN_SAMPLES` samples, NaN.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.shape != y.shape or t.ndim != 1 or len(t) < MIN_SAMPLES:
        raise DataError(f"A first-order fit needs {MIN_SAMPLES}+ samples (got {len(t)}).",
                        where="fit_first_order", fix="record a longer series.")
    if not (np.isfinite(t).all() and np.isfinite(y).all()):
        raise DataError("Series contains NaN or inf.", where="fit_first_order",
                        fix="remove the NaN or infinite samples before fitting.")
    w = np.ones_like(t) if sigma is None else 1.0 / np.broadcast_to(np.asarray(sigma, float),
                                                                     t.shape)
    t0 = float(t[0])
    tau0 = _tau_start(t, y) if tau0 is None else tau0
    A0 = float(y[-1] - y[0]) / max(1 - math.exp(-(t[-1] - t0) / tau0), 1e-6)

    def resid(p):
        return (_first_order(t, p[0], p[1], math.exp(p[2]), t0) - y) * w

    sol = least_squares(resid, [float(y[0]), A0, math.log(tau0)], method="lm", x_scale="jac")
    c, A, ltau = sol.x
    tau = math.exp(ltau)
    cov, _ = _cov(sol, len(t) - 3)
    Jt = np.diag([1.0, 1.0, tau])  # d(c, A, τ)/d(c, A, log τ)
    cov = Jt @ cov @ Jt
    r = _first_order(t, c, A, tau, t0) - y
    return FirstOrderFit(float(c), float(A), tau, t0, cov, r, float(np.sum(r * r)), len(t))


@dataclass
class SharedFirstOrderFit:
    """First-order fit of several series (axes × poses) with one common time constant.

    Attributes
    ----------
    offsets, amplitudes : (S,) arrays
        Per series, unit of the data (m).
    tau_s, tau_std_s : float
    t0 : float
    cov : (2S + 1, 2S + 1) array
        Covariance of (offsets, amplitudes, τ).
    residuals : list of (N_s,) arrays
    rss : float
    n : int
        Number of samples (all series).
    """

    offsets: np.ndarray
    amplitudes: np.ndarray
    tau_s: float
    tau_std_s: float
    t0: float
    cov: np.ndarray
    residuals: list
    rss: float
    n: int

    def predict(self, s: int, t) -> np.ndarray:
        return _first_order(np.asarray(t, float), self.offsets[s], self.amplitudes[s],
                            self.tau_s, self.t0)


def fit_first_order_shared(ts, ys, sigmas=None) -> SharedFirstOrderFit:
    """First-order fit of several series sharing one time constant.

    Parameters
    ----------
    ts, ys : lists of (N_s,) arrays
        Times (s) and values of each series; the time origin is the earliest sample.
    sigmas : list of floats or arrays, optional

    Returns
    -------
    SharedFirstOrderFit
    """
    S = len(ts)
    t0 = float(min(np.min(t) for t in ts))
    ws = [np.ones_like(t) if sigmas is None or sigmas[s] is None else
          1.0 / np.broadcast_to(np.asarray(sigmas[s], float), np.shape(t)) for s, t in
          enumerate(ts)]
    # start: τ from the series with the largest change
    k = int(np.argmax([abs(y[-1] - y[0]) for y in ys]))
    tau0 = _tau_start(np.asarray(ts[k]), np.asarray(ys[k]))
    x0 = []
    for t, y in zip(ts, ys):
        x0 += [float(y[0]), float(y[-1] - y[0]) / max(1 - math.exp(-(t[-1] - t0) / tau0), 1e-6)]
    x0.append(math.log(tau0))

    def resid(p):
        tau = math.exp(p[-1])
        return np.concatenate([(_first_order(t, p[2 * s], p[2 * s + 1], tau, t0) - y) * ws[s]
                               for s, (t, y) in enumerate(zip(ts, ys))])

    sol = least_squares(resid, np.array(x0), method="lm", x_scale="jac")
    n = int(sum(len(t) for t in ts))
    cov, _ = _cov(sol, n - (2 * S + 1))
    tau = math.exp(sol.x[-1])
    J = np.eye(2 * S + 1)
    J[-1, -1] = tau
    cov = J @ cov @ J
    offs, amps = sol.x[0:2 * S:2], sol.x[1:2 * S:2]
    res = [_first_order(t, offs[s], amps[s], tau, t0) - y for s, (t, y) in enumerate(zip(ts, ys))]
    rss = float(sum(np.sum(r * r) for r in res))
    return SharedFirstOrderFit(np.asarray(offs), np.asarray(amps), tau,
                               float(math.sqrt(max(cov[-1, -1], 0.0))), t0, cov, res, rss, n)


@dataclass
class LinearTemperatureFit:
    """``y = offset + slope · (T − T0)`` per series.

    Attributes
    ----------
    offsets, slopes : (S,) arrays
        m and m/K.
    slopes_std : (S,) array
    T0 : float
        Reference temperature (first sample), °C.
    residuals : list of arrays
    rss : float
    n : int
    """

    offsets: np.ndarray
    slopes: np.ndarray
    slopes_std: np.ndarray
    T0: float
    residuals: list
    rss: float
    n: int


def fit_linear_temperature(Ts, ys) -> LinearTemperatureFit:
    """Linear-in-temperature fit of each series (ordinary least squares).

    Parameters
    ----------
    Ts, ys : lists of (N_s,) arrays
        Temperatures (°C) and values.

    Returns
    -------
    LinearTemperatureFit

    Raises
    ------
    DataError
        NaN temperatures, or a temperature that does not change.
    """
    T0 = float(Ts[0][0])
    offs, slopes, sstd, res = [], [], [], []
    for T, y in zip(Ts, ys):
        T = np.asarray(T, float)
        if not np.isfinite(T).all():
            raise DataError("A temperature is missing (NaN).", where="fit_linear_temperature",
                            fix="log the temperature at every sample, or drop the model.")
        if np.ptp(T) <= 0:
            raise DataError("The temperature never changes: no linear-in-temperature model.",
                            where="fit_linear_temperature",
                            fix=("log a temperature that changes during the warm-up, or leave it "
                                 "out."))
        A = np.column_stack([np.ones_like(T), T - T0])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        r = A @ coef - y
        s2 = float(r @ r) / max(len(y) - 2, 1)
        cov = np.linalg.inv(A.T @ A) * s2
        offs.append(coef[0])
        slopes.append(coef[1])
        sstd.append(math.sqrt(cov[1, 1]))
        res.append(r)
    return LinearTemperatureFit(np.array(offs), np.array(slopes), np.array(sstd), T0, res,
                                float(sum(np.sum(r * r) for r in res)),
                                int(sum(len(r) for r in res)))


def _aic(rss, n, k):
    return float(n * math.log(max(rss, 1e-300) / n) + 2 * k)
