"""Streamed logs: static plateaus of a robot joint log, and clock alignment with a tracker log.

A robot controller and a tracker usually log continuously on their own clocks. Calibration
needs one (joints, point) pair per static pose: the joints must be still (within a tolerance
for a minimum time — how the TIAGo data set was produced), and the two clocks must be put on
one time base. The clocks are aligned by their *motion profiles*: the robot's joint speed and the
tracker target's speed rise and fall together, so the offset is where their cross-correlation
peaks (refined to sub-sample by a parabola through the peak).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError


def _check_stream(t, x, what):
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    if x.ndim == 1:
        x = x[:, None]
    if t.ndim != 1 or x.shape[0] != t.size:
        raise DataError(f"The {what} log has {t.size} times for {x.shape[0]} samples.",
                        where=what, fix="Give one time stamp per sample.")
    if t.size < 3:
        raise DataError(f"The {what} log has only {t.size} samples.", where=what,
                        fix="record a longer log (3 samples or more).")
    bad = ~np.isfinite(t) | ~np.isfinite(x).all(axis=1)
    if bad.any():
        raise DataError(f"The {what} log has {int(bad.sum())} samples with NaN or infinite "
                        f"values (first at sample {int(np.flatnonzero(bad)[0])}).", where=what,
                        fix="Drop or repair those samples before extracting plateaus.")
    if np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise DataError(f"Time stamps of the {what} log do not increase (sample {k}).",
                        where=what, fix="Sort the log by time and remove repeated stamps.")
    return t, x


def static_plateaus(t, q, tol: float = 1e-3, min_duration: float = 0.5) -> pd.DataFrame:
    """Intervals where every joint stays within ``tol`` of the interval's mean for ≥ ``min_duration``.

    Parameters
    ----------
    t : (M,) array
        Time stamps, s, increasing.
    q : (M, n) array
        Joint readings, rad / m.
    tol : float
        Largest deviation of any joint from its plateau mean, rad / m (TIAGo data: 1 mrad).
    min_duration : float
        Shortest plateau kept, s.

    Returns
    -------
    pandas.DataFrame
        One row per plateau: ``t_start``, ``t_end`` (s), ``n_samples``, ``q_mean`` (array),
        ``q_spread`` (largest deviation, rad / m).
    """
    t, q = _check_stream(t, q, "robot joint")
    rows, i, M = [], 0, t.size
    while i < M:
        j = i + 1
        lo, hi = q[i].copy(), q[i].copy()
        while j < M:
            lo2, hi2 = np.minimum(lo, q[j]), np.maximum(hi, q[j])
            if np.any(hi2 - lo2 > 2 * tol):  # a window whose range exceeds 2·tol cannot be still
                break
            lo, hi = lo2, hi2
            j += 1
        seg = q[i:j]
        mean = seg.mean(axis=0)
        spread = float(np.abs(seg - mean).max())
        if t[j - 1] - t[i] >= min_duration and spread <= tol:
            rows.append({"t_start": float(t[i]), "t_end": float(t[j - 1]), "n_samples": j - i,
                         "q_mean": mean, "q_spread": spread})
            i = j
        else:
            i += 1
    return pd.DataFrame(rows, columns=["t_start", "t_end", "n_samples", "q_mean", "q_spread"])


def _speed(t, x, grid):
    v = np.linalg.norm(np.gradient(x, t, axis=0), axis=1)
    return np.interp(grid, t, v)


def clock_offset(t_robot, q_robot, t_tracker, p_tracker, max_offset: float = 30.0,
                 dt: float = 0.01) -> float:
    """Offset (s) to add to the tracker's clock to put it on the robot's clock.

    Cross-correlation of the robot's joint-speed norm and the tracker target's speed (each
    standardised over its whole log) for offsets within ±``max_offset``, on a grid of step
    ``dt``; the overlap must cover at least half of the shorter log.

    Parameters
    ----------
    t_robot : (M,) array, s
    q_robot : (M, n) array, rad / m
    t_tracker : (L,) array, s (its own clock)
    p_tracker : (L, 3) array, m
    max_offset : float, s
    dt : float, s

    Returns
    -------
    float
        ``offset`` such that ``t_tracker + offset`` is robot time.

    Raises
    ------
    DataError
        Logs that do not overlap, or no motion to align on.
    """
    tr, q = _check_stream(t_robot, q_robot, "robot joint")
    tt, p = _check_stream(t_tracker, p_tracker, "tracker")
    grid_r = np.arange(tr[0], tr[-1], dt)
    vr = _speed(tr, q, grid_r)
    if vr.std() == 0:
        raise DataError("The robot never moves in its log: there is no motion to align on.",
                        where="robot joint log",
                        fix="record the joint log while the robot runs its programme.")
    vr = (vr - vr.mean()) / vr.std()
    grid_t = np.arange(tt[0], tt[-1], dt)
    vt_all = _speed(tt, p, grid_t)
    if vt_all.std() == 0:
        raise DataError("The tracker target never moves in its log: nothing to align on.",
                        where="tracker log",
                        fix="record the tracker while the robot moves its target.")
    mu, sd = vt_all.mean(), vt_all.std()
    best, best_c, cs = 0.0, -np.inf, []
    offsets = np.arange(-max_offset, max_offset + dt / 2, dt)
    for off in offsets:
        g = grid_r - off  # robot time -> tracker time
        inside = (g >= tt[0]) & (g <= tt[-1])
        if inside.sum() < 0.5 * min(grid_r.size, grid_t.size):
            cs.append(-np.inf)
            continue
        vt = (np.interp(g[inside], grid_t, vt_all) - mu) / sd
        # cross-correlation of the globally standardised profiles: a short overlap cannot
        # score high by chance, as a correlation coefficient on it could
        c = float(np.sum(vr[inside] * vt) / grid_r.size)
        cs.append(c)
        if c > best_c:
            best, best_c = off, c
    if not np.isfinite(best_c):
        raise DataError("The robot and tracker logs do not overlap within ±"
                        f"{max_offset:g} s (or the tracker target never moves).",
                        where="clock alignment", fix="Check the logs cover the same session, "
                        "or widen max_offset.")
    k = int(np.argmax(cs))
    if 0 < k < len(cs) - 1 and np.isfinite(cs[k - 1]) and np.isfinite(cs[k + 1]):
        a, b, c = cs[k - 1], cs[k], cs[k + 1]
        den = a - 2 * b + c
        if den < 0:
            best += 0.5 * (a - c) / den * dt
    return float(best)


def pair_plateaus(plateaus: pd.DataFrame, t_tracker, p_tracker, offset: float = 0.0,
                  margin: float = 0.1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean tracker point over each plateau (shrunk by ``margin`` s at both ends).

    Returns
    -------
    q : (P, n) array of plateau joint means
    points : (P, 3) array, m (NaN where the tracker has no sample inside the plateau)
    n_points : (P,) array of tracker samples averaged
    """
    tt, p = _check_stream(np.asarray(t_tracker, float) + offset, p_tracker, "tracker")
    if plateaus.empty:
        raise DataError("No static plateau to pair.", where="robot joint log",
                        fix="Loosen tol / min_duration, or check the robot stops at each pose.")
    q = np.stack(plateaus["q_mean"].to_numpy())
    pts = np.full((len(plateaus), 3), np.nan)
    cnt = np.zeros(len(plateaus), int)
    for k, (a, b) in enumerate(zip(plateaus["t_start"], plateaus["t_end"])):
        sel = (tt >= a + margin) & (tt <= b - margin)
        cnt[k] = int(sel.sum())
        if cnt[k]:
            pts[k] = p[sel].mean(axis=0)
    return q, pts, cnt


# ---------------------------------------------------------------------- long logs, files
def _on_grid(t, x, grid, max_gap):
    """Speed of ``x`` on ``grid``, 0 where the log has a gap longer than ``max_gap``."""
    v = np.linalg.norm(np.gradient(x, t, axis=0), axis=1)
    out = np.interp(grid, t, v)
    k = np.clip(np.searchsorted(t, grid), 1, t.size - 1)
    gap = (t[k] - t[k - 1]) > max_gap
    out[gap | (grid < t[0]) | (grid > t[-1])] = 0.0
    return out


def clock_offset_long(t_robot, q_robot, t_tracker, p_tracker, dt: float = 0.1,
                      max_gap: float = 5.0) -> float:
    """Clock offset of two long logs (hours, gaps, clocks far apart): FFT cross-correlation.

    Like :func:`clock_offset` but at every lag at once (``scipy.signal.correlate``), so the
    offset may be anything (a controller's seconds since boot against a tracker's wall clock);
    a gap longer than ``max_gap`` s counts as no motion. Refined by a parabola through the peak.

    Parameters
    ----------
    t_robot : (M,) array, s;  q_robot : (M, n) array, rad / m
    t_tracker : (L,) array, s (its own clock);  p_tracker : (L, 3) array, m
    dt : float
        Grid step, s (the result is refined below it).
    max_gap : float, s

    Returns
    -------
    float
        ``offset`` such that ``t_tracker + offset`` is robot time.

    Raises
    ------
    DataError
        Bad logs (:func:`clock_offset`'s checks), no motion in either log.
    """
    from scipy.signal import correlate, correlation_lags

    tr, q = _check_stream(t_robot, q_robot, "robot joint")
    tt, p = _check_stream(t_tracker, p_tracker, "tracker")
    gr = np.arange(tr[0], tr[-1], dt)
    gt = np.arange(tt[0], tt[-1], dt)
    vr, vt = _on_grid(tr, q, gr, max_gap), _on_grid(tt, p, gt, max_gap)
    for v, what in ((vr, "robot joint"), (vt, "tracker")):
        if v.std() == 0:
            raise DataError(f"The {what} log shows no motion: there is nothing to align on.",
                            where=f"{what} log", fix="log the warm-up cycle's motion too.")
    vr, vt = vr - vr.mean(), vt - vt.mean()
    c = correlate(vr, vt, mode="full", method="fft")
    lags = correlation_lags(vr.size, vt.size, mode="full")
    k = int(np.argmax(c))
    frac = 0.0
    if 0 < k < c.size - 1:
        den = c[k - 1] - 2 * c[k] + c[k + 1]
        if den < 0:
            frac = 0.5 * (c[k - 1] - c[k + 1]) / den
    return float(gr[0] - gt[0] + (lags[k] + frac) * dt)


#: UR RTDE recording (``record.py`` of UR's RTDE client): the columns read.
RTDE_JOINTS = [f"actual_q_{i}" for i in range(6)]
RTDE_TEMPS = [f"joint_temperatures_{i}" for i in range(6)]


def read_rtde_log(path) -> pd.DataFrame:
    """Read a UR RTDE recording (controller joint log) with its real time stamps.

    Parameters
    ----------
    path : path-like
        Text written by UR's RTDE ``record.py`` (space-separated, ``,`` and ``;`` accepted):
        ``timestamp`` (s, controller clock), ``actual_q_0 … actual_q_5`` (rad), optional
        ``joint_temperatures_0 … _5`` (°C) and any other RTDE outputs.

    Returns
    -------
    pandas.DataFrame
        ``t`` (s, controller clock as logged), ``q0 … q5`` (rad), ``temperature_j1_c …
        temperature_j6_c`` (°C, when logged) and ``temperature_c`` (their mean).
        ``attrs["meta"]``: source, gaps (longer than 10× the median step).

    Raises
    ------
    DataError
        Missing columns, text in numbers, NaN, time not increasing, angles not in rad.
    """
    from calibkit.io import units as U
    from calibkit.io.drift import temperature_celsius
    from calibkit.io.generic import load_table, peek

    head = peek(path, what="RTDE joint log")
    sep = ";" if ";" in head.header else "," if "," in head.header else " "
    table = load_table(path, sep=sep, what="RTDE joint log",
                       format_hint="an RTDE recording has timestamp actual_q_0 … actual_q_5")
    where = str(table.path)
    table.require(["timestamp"] + RTDE_JOINTS, what="a UR RTDE recording",
                  fix="record with UR's RTDE record.py and the outputs timestamp, actual_q, "
                      "joint_temperatures (docs/formats/02_warmup.md#joint-log).")
    t = table.column("timestamp")
    q = table.columns(RTDE_JOINTS)
    bad = np.flatnonzero(~np.isfinite(t) | ~np.isfinite(q).all(axis=1))
    if bad.size:
        raise DataError("Empty or non-finite value in a time or joint column.",
                        where=f"{where}, {table.row_text(bad[0])}",
                        fix="repair or delete that row of the log.")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        raise DataError("The time stamps do not increase.",
                        where=f"{where}, {table.row_text(back[0] + 1)}",
                        fix="one log per controller run, in time order.")
    meta = {"source": table.path.name, "format": "UR RTDE recording", "warnings": []}
    ids = np.arange(len(t))
    for k, c in enumerate(RTDE_JOINTS):
        U.check_angles(q[:, k], "rad", c, where, meta["warnings"], ids)
    out = pd.DataFrame({"t": t, **{f"q{k}": q[:, k] for k in range(6)}})
    if all(c in table.df.columns for c in RTDE_TEMPS):
        T = np.column_stack([temperature_celsius(table.column(c), "C", f"{where}, column {c!r}")
                             for c in RTDE_TEMPS])
        for k in range(6):
            out[f"temperature_j{k + 1}_c"] = T[:, k]
        out["temperature_c"] = T.mean(axis=1)
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    gaps = np.flatnonzero(np.diff(t) > 10 * step) if step > 0 else np.array([], int)
    meta["gaps"] = [(float(t[g]), float(t[g + 1])) for g in gaps]
    out.attrs["meta"] = meta
    return out


def read_tracker_stream(path) -> pd.DataFrame:
    """Read a streamed tracker export: one row per tracker sample with its time.

    Parameters
    ----------
    path : path-like
        CSV with ``timestamp`` (ISO 8601, YYYYmmddHHMMSS[.fff] or s) or ``t_s`` (s), and
        ``x_mm, y_mm, z_mm`` (or ``x_m …``) of the SMR in the tracker frame; empty or
        ``visible`` = 0 on a drop-out (beam broken); optional ``std_mm``.

    Returns
    -------
    pandas.DataFrame
        ``t`` (s since the first sample, tracker clock), ``x, y, z`` (m; drop-outs removed),
        ``std`` (m or NaN). ``attrs["meta"]``: source, time note and start, drop-outs.

    Raises
    ------
    DataError
        As :func:`calibkit.io.drift.read_drift_table` (which reads the same columns).
    """
    from calibkit.io.drift import read_drift_table

    d = read_drift_table(path)
    keep = d["visible"].to_numpy(bool)
    out = pd.DataFrame({"t": d["t"].to_numpy(float)[keep],
                        "x": d["tracker_x"].to_numpy(float)[keep],
                        "y": d["tracker_y"].to_numpy(float)[keep],
                        "z": d["tracker_z"].to_numpy(float)[keep],
                        "std": d["tracker_std"].to_numpy(float)[keep]})
    meta = dict(d.attrs["meta"])
    meta["format"] = "tracker stream"
    meta["drop_outs"] = int((~keep).sum())
    dup = np.flatnonzero(np.diff(out["t"].to_numpy()) <= 0)
    if dup.size:
        raise DataError("The time stamps do not increase.", where=f"{path}, sample {dup[0] + 1}",
                        fix="one row per sample, in time order.")
    out.attrs["meta"] = meta
    return out
