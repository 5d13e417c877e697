"""Pose stabilisation time (§7.5) and pose overshoot (§7.6) from a measured time series.

- **Stabilisation time** is counted from the "attained pose" signal when it is given (the
  controller's in-position instant), else from the first entry into the limit band, to the
  last exit from the band (interpolated between samples). The attained pose is the mean of
  the last 10 % of the record unless given.
- **Overshoot** is the largest distance from the attained pose after the path first reached it
  (crossed the plane through the attained pose normal to the approach direction), reported only
  if it exceeds the band (else 0). Counting from the first entry into the band instead would
  read instrument noise at the band's edge as overshoot.

Known answer the tests check: a second-order response of damping ratio ζ overshoots by
``A·exp(−πζ/√(1 − ζ²))``.

Shapes and units: times (N,) s; positions (N, 3) m; band m.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import DataError


def _time_series(t, positions, final):
    t = np.asarray(t, float).reshape(-1)
    p = np.asarray(positions, float).reshape(-1, 3)
    if len(t) != len(p) or len(t) < 3:
        raise DataError(f"The time series has {len(t)} times and {len(p)} positions (need the "
                        "same number, at least 3).", where="pose stabilisation",
                        fix="Pass one time per sample, s, and positions (M, 3), m.")
    if np.any(np.diff(t) <= 0) or not np.isfinite(t).all():
        raise DataError("The sample times are not strictly increasing.",
                        where="pose stabilisation", fix="Sort the samples by time.")
    ok = np.isfinite(p).all(axis=1)
    if not ok.all():
        t, p = t[ok], p[ok]
    if final is None:
        tail = max(3, len(p) // 10)
        final = p[-tail:].mean(axis=0)
    d = np.linalg.norm(p - np.asarray(final, float).reshape(3), axis=1)
    return t, p, d, np.asarray(final, float).reshape(3)


def _crossing(t, d, k, band):
    """Time between samples k and k+1 where d crosses band (linear interpolation)."""
    if k + 1 >= len(t) or d[k] == d[k + 1]:
        return float(t[k])
    f = (d[k] - band) / (d[k] - d[k + 1])
    return float(t[k] + np.clip(f, 0.0, 1.0) * (t[k + 1] - t[k]))


def pose_stabilization_time(t, positions, band: float, t_attained: float | None = None,
                            final=None) -> dict:
    """Pose stabilisation time (ISO 9283:1998 §7.5).

    The time from the "attained pose" instant until the position stays within the limit band
    (radius ``band`` around the attained pose) for the rest of the record.

    Parameters
    ----------
    t : (M,) array_like
        Sample times, s, strictly increasing.
    positions : (M, 3) array_like
        Measured positions, m (NaN samples are dropped).
    band : float
        Radius of the limit band, m (the standard: specified by the manufacturer).
    t_attained : float, optional
        The controller's "attained pose" (in-position) instant, s. Default: the first entry
        into the band.
    final : (3,) array_like, optional
        The attained pose. Default: mean of the last 10 % of the samples.

    Returns
    -------
    dict
        ``time_s`` (stabilisation time), ``t_start_s`` (the instant it is counted from),
        ``t_settled_s`` (last exit from the band, interpolated), ``final`` (3,) m, ``band_m``.

    Raises
    ------
    DataError
        When the record never enters the band or ends outside it (record too short).
    """
    if not band > 0:
        raise DataError(f"The limit band must be positive, got {band!r} m.",
                        where="pose_stabilization_time", fix="Give the band radius in m.")
    t, p, d, final = _time_series(t, positions, final)
    inside = d <= band
    if not inside.any():
        raise DataError("The position never comes within the limit band.",
                        where="pose_stabilization_time",
                        fix="Record longer, or check the band and the attained pose.")
    if not inside[-1]:
        raise DataError("The record ends outside the limit band: the robot had not stabilised.",
                        where="pose_stabilization_time", fix="Record longer after the move.")
    k_enter = int(np.argmax(inside))
    t_enter = _crossing(t, d, k_enter - 1, band) if k_enter > 0 else float(t[0])
    t0 = t_enter if t_attained is None else float(t_attained)
    out_idx = np.flatnonzero(~inside)
    t_settled = _crossing(t, d, int(out_idx[-1]), band) if out_idx.size else float(t[0])
    return {"time_s": float(max(0.0, t_settled - t0)), "t_start_s": t0,
            "t_settled_s": float(max(t_settled, t0)), "final": final, "band_m": float(band)}


def pose_overshoot(t, positions, band: float, final=None) -> dict:
    """Pose overshoot OV (ISO 9283:1998 §7.6).

    The largest distance from the attained pose after the path has first reached it, reported
    when it exceeds the limit band (else 0: an approach without overshoot). "Reached" is the
    first crossing of the plane through the attained pose normal to the approach direction
    (from the first sample to the attained pose), which keeps instrument noise at the band's
    edge from being read as overshoot.

    A second-order response of damping ratio ζ to a step of size A overshoots by
    ``A·exp(−πζ/√(1 − ζ²))``.

    Parameters
    ----------
    t : (M,) array_like
        Sample times, s.
    positions : (M, 3) array_like
        Measured positions, m; the record must start outside the band (on the approach).
    band : float
        Radius of the limit band, m.
    final : (3,) array_like, optional
        The attained pose (default: mean of the last 10 % of the samples).

    Returns
    -------
    dict
        ``OV`` (m), ``t_peak_s`` (time of the largest excursion, None if OV = 0),
        ``t_reached_s``, ``band_m``.
    """
    if not band > 0:
        raise DataError(f"The limit band must be positive, got {band!r} m.",
                        where="pose_overshoot", fix="Give the band radius in m.")
    t, p, d, final = _time_series(t, positions, final)
    if d[0] <= band:
        raise DataError("The record starts inside the limit band: the approach is missing.",
                        where="pose_overshoot", fix="Start the record before the robot arrives.")
    u = (final - p[0]) / np.linalg.norm(final - p[0])
    s = (p - final) @ u
    k = int(np.argmax(s >= 0.0))
    if s[k] < 0.0:  # never reached the attained pose's plane
        return {"OV": 0.0, "t_peak_s": None, "t_reached_s": None, "band_m": float(band)}
    j = k + int(np.argmax(d[k:]))
    ov = float(d[j])
    out = {"OV": ov, "t_peak_s": float(t[j]), "t_reached_s": float(t[k]), "band_m": float(band)}
    if ov <= band:
        out.update(OV=0.0, t_peak_s=None)
    return out
