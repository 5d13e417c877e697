"""Signal processing of the joint logs before the regression.

Positions are filtered (zero-phase Butterworth) and differentiated numerically; the torques go
through the same filter so that both sides of the regression see the same attenuation, then
everything is decimated so that residuals are close to white (:func:`filter_and_differentiate`,
:class:`FilteredSamples`). Samples near gaps, the log ends and torque saturation (at the
drive's limit, or on a plateau while the joint moves) are dropped. ``_align_shift`` pairs a
loaded and an unloaded run of the same trajectory (the sample shift between them).

Shapes and units: t (N,) s; q (N, n) rad / m; tau (N, n) N·m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibkit.core.errors import DataError
from calibkit.steps.payload.inertia import _warn


def _saturation_mask(tau, q, limits, run: int = 10) -> np.ndarray:
    """(N, n) samples at the drive's limit (``limits``, N·m), or — when the limit is not in
    the log — on a plateau: ``run`` or more identical values at the joint's largest
    magnitude while the joint is moving (a moving joint's torque is never constant)."""
    N, n = tau.shape
    sat = np.zeros((N, n), bool)
    if limits is not None:
        sat |= np.abs(tau) >= 0.999 * limits
        return sat
    for j in range(n):
        x = tau[:, j]
        big = np.abs(x).max()
        for ext in (x.max(), x.min()):
            if ext == 0 or abs(ext) < 0.5 * big:
                continue
            at = x == ext
            if at.sum() < run:
                continue
            edges = np.diff(np.concatenate([[0], at.astype(int), [0]]))
            for s, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
                if e - s >= run and np.ptp(q[s:e, j]) > 0:
                    sat[s:e, j] = True
    return sat


@dataclass
class FilteredSamples:
    """Filtered, differentiated and decimated samples of one joint log.

    Attributes
    ----------
    t : (K,) array
        s.
    grid : (K,) int array
        Index of each sample on the log's uniform time grid (for pairing two runs).
    q, qd, qdd, tau : (K, n) arrays
        Positions rad, velocities rad/s, accelerations rad/s², torques N·m (all low-passed).
    valid : (K, n) bool array
        Usable per joint (away from gaps, log ends and torque saturation).
    info : dict
        ``sample_rate_hz``, ``cutoff_hz``, ``decimation``, ``n_gaps``, ``dropped_fraction``,
        ``saturated_fraction`` (per joint).
    """

    t: np.ndarray
    grid: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    valid: np.ndarray
    info: dict


def filter_and_differentiate(t, q, tau, cutoff_hz: float = 5.0, order: int = 4,
                             decimate_hz: float | None = None, torque_limits=None,
                             where: str = "joint log", warn_list: list | None = None
                             ) -> FilteredSamples:
    """Zero-phase low-pass of positions and torques, numerical derivatives, decimation.

    Positions are quantised encoder readings, so velocities and accelerations come from
    differentiating a low-passed signal: a Butterworth filter of ``order`` run forwards and
    backwards (no phase lag; ``scipy.signal.sosfiltfilt``), then second-order central
    differences (``numpy.gradient``) on the real time stamps. The torques go through the *same*
    filter (parallel filtering: both sides of the regression are attenuated alike). The log is
    cut at gaps (dropped samples) and each piece filtered on its own; samples within ``3 /
    cutoff`` s of a piece's ends, and around saturated torques, are marked invalid. Finally one
    sample in ``round(rate / decimate_hz)`` is kept so that the residuals are close to white.

    Parameters
    ----------
    t : (N,) array
        s, increasing.
    q, tau : (N, n) arrays
        Joint readings (rad / m) and torques (N·m / N).
    cutoff_hz : float
        Low-pass cut-off, Hz; well above the trajectory's highest harmonic.
    order : int
    decimate_hz : float, optional
        Rate kept, Hz (default 4 × cutoff).
    torque_limits : (n,) array_like, optional
        Drive saturation, N·m; samples at it are excluded.

    Returns
    -------
    FilteredSamples

    Raises
    ------
    DataError
        Too many dropped samples (> 5 %) or saturated torques (> 20 % of a joint's samples),
        or a cut-off above the Nyquist frequency.
    """
    from scipy.signal import butter, sosfiltfilt

    t = np.asarray(t, float)
    q = np.atleast_2d(np.asarray(q, float))
    tau = np.atleast_2d(np.asarray(tau, float))
    N, n = q.shape
    dt = np.diff(t)
    dt0 = float(np.median(dt))
    fs = 1.0 / dt0
    if cutoff_hz >= 0.45 * fs:
        raise DataError(f"Filter cut-off {cutoff_hz} Hz is too close to the Nyquist frequency "
                        f"of the {fs:.4g} Hz log.", where=where,
                        fix="Lower cutoff_hz or log at a higher rate.")
    grid = np.round((t - t[0]) / dt0).astype(np.int64)
    gap_at = np.flatnonzero(dt > 1.5 * dt0)
    dropped = float((grid[-1] + 1 - N) / (grid[-1] + 1))
    info = {"sample_rate_hz": fs, "cutoff_hz": float(cutoff_hz), "n_gaps": int(gap_at.size),
            "dropped_fraction": dropped}
    if gap_at.size:
        if dropped > 0.05:
            raise DataError(f"The log has dropped {100 * dropped:.1f} % of its samples "
                            f"({gap_at.size} gaps, the first at t = {t[gap_at[0]]:.3f} s).",
                            where=where, fix="Record the trajectory again; check the logging "
                                             "rate the controller can sustain.")
        _warn(f"{where}: {gap_at.size} gap(s) of dropped samples (first at t = "
              f"{t[gap_at[0]]:.3f} s); the log is filtered piecewise and the samples near the "
              "gaps are not used.", warn_list)
    jitter = np.abs(dt[dt <= 1.5 * dt0] - dt0).max() / dt0 if N > 1 else 0.0
    if jitter > 0.1:
        _warn(f"{where}: sample times jitter by up to {100 * jitter:.0f} % of the period.",
              warn_list)
    sat = _saturation_mask(tau, q, None if torque_limits is None
                           else np.asarray(torque_limits, float))
    info["saturated_fraction"] = sat.mean(axis=0).tolist()
    if sat.any():
        worst = int(np.argmax(sat.mean(axis=0)))
        frac = float(sat.mean(axis=0)[worst])
        if frac > 0.2:
            raise DataError(f"Joint {worst + 1}'s torque is saturated in {100 * frac:.0f} % of "
                            "the samples.", where=f"{where}, joint {worst + 1}",
                            fix="Lower the trajectory's speed and acceleration, or the payload.")
        _warn(f"{where}: torques saturated in {int(sat.sum())} samples (joint "
              f"{worst + 1} the most); those samples are excluded.", warn_list)
    sos = butter(order, cutoff_hz, fs=fs, output="sos")
    edge = max(int(np.ceil(3.0 / cutoff_hz * fs)), 5)
    qf, qdf, qddf, tf = (np.full((N, n), np.nan) for _ in range(4))
    valid = np.zeros((N, n), bool)
    bounds = np.concatenate([[0], gap_at + 1, [N]])
    for s, e in zip(bounds[:-1], bounds[1:]):
        if e - s <= 2 * edge + 3 * order * 3:
            continue
        ts = t[s:e]
        qf[s:e] = sosfiltfilt(sos, q[s:e], axis=0)
        tf[s:e] = sosfiltfilt(sos, tau[s:e], axis=0)
        qdf[s:e] = np.gradient(qf[s:e], ts, axis=0)
        qddf[s:e] = np.gradient(qdf[s:e], ts, axis=0)
        valid[s + edge:e - edge] = True
    if sat.any():  # a saturated sample corrupts the filtered torque around it
        kernel = np.ones(2 * edge + 1)
        for j in range(n):
            if sat[:, j].any():
                near = np.convolve(sat[:, j].astype(float), kernel, mode="same") > 0
                valid[near, j] = False
    dec_hz = 4.0 * cutoff_hz if decimate_hz is None else float(decimate_hz)
    k = max(1, int(round(fs / dec_hz)))
    info["decimation"] = k
    keep = (grid % k == 0) & valid.any(axis=1)
    return FilteredSamples(t[keep], grid[keep], qf[keep], qdf[keep], qddf[keep], tf[keep],
                           valid[keep], info)


def _align_shift(tq_a, tq_b, max_shift_s: float = 2.0) -> tuple[int, float]:
    """Integer sample shift s with run b[k + s] ≈ run a[k], and the RMS difference, rad."""
    ta, qa = tq_a
    tb, qb = tq_b
    dt = float(np.median(np.diff(ta)))
    # compare on a coarse uniform grid through the readings (robust to a few gaps)
    step = max(1, int(round(0.02 / dt)))
    ga = np.round((ta - ta[0]) / dt).astype(int)
    gb = np.round((tb - tb[0]) / dt).astype(int)
    A = np.full((ga[-1] + 1, qa.shape[1]), np.nan)
    A[ga] = qa
    Bq = np.full((gb[-1] + 1, qb.shape[1]), np.nan)
    Bq[gb] = qb
    best = (0, np.inf)
    smax = int(round(max_shift_s / dt))
    motion = np.nanstd(A, axis=0) > 0
    for s in range(-smax, smax + 1, step):
        lo, hi = max(0, -s), min(A.shape[0], Bq.shape[0] - s)
        if hi - lo < 0.5 * A.shape[0]:
            continue
        d = A[lo:hi:step, motion] - Bq[lo + s:hi + s:step, motion]
        e = float(np.sqrt(np.nanmean(d ** 2)))
        if e < best[1]:
            best = (s, e)
    s0 = best[0]
    for s in range(s0 - step, s0 + step + 1):
        lo, hi = max(0, -s), min(A.shape[0], Bq.shape[0] - s)
        if hi - lo < 0.5 * A.shape[0]:
            continue
        d = A[lo:hi, motion] - Bq[lo + s:hi + s, motion]
        e = float(np.sqrt(np.nanmean(d ** 2)))
        if e < best[1]:
            best = (s, e)
    return best
