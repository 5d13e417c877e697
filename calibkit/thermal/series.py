"""A drift series from the virtual cell: reference poses measured during a warm-up program.

:func:`drift_series`: every ``interval_s`` the virtual robot visits the reference poses and the
tracker measures them; in between it runs the warm-up cycle. The clock is the virtual cell's
(an hour of cell time takes about a second). The table is the one
:mod:`calibkit.thermal.table` checks.

Units: s, m, °C; poses (P, n) rad / m.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from calibkit.errors import DataError


def drift_series(vcell, q_refs, duration_s: float = 2 * 3600.0, interval_s: float = 60.0,
                 cycle=None, progress: bool = False) -> pd.DataFrame:
    """Record the drift of reference poses while the virtual robot runs a warm-up program.

    Every ``interval_s`` the robot visits the reference poses and the tracker measures them;
    in between it runs the warm-up cycle (moving through ``cycle`` poses until the interval has
    elapsed). The clock is the virtual cell's: an hour of cell time takes about a second.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    q_refs : (P, n) array_like
        Reference poses (joint readings), rad / m.
    duration_s : float
        Length of the series, s of cell time.
    interval_s : float
        Time between two visits of the reference poses, s.
    cycle : (C, n) array_like, optional
        The warm-up program's poses (default: the reference poses themselves).
    progress : bool

    Returns
    -------
    pandas.DataFrame
        The :meth:`~calibkit.sim.VirtualCell.measure_poses` table of every visit (``t``,
        joint readings, ``tracker_x/y/z``, ``tracker_std``, ``visible``, ``temperature_c``)
        with ``pose`` = index of the reference pose and ``sample`` = visit number.
    """
    Q = np.atleast_2d(np.asarray(q_refs, float))
    C = Q if cycle is None else np.atleast_2d(np.asarray(cycle, float))
    if not (np.isfinite(duration_s) and np.isfinite(interval_s)) or interval_s <= 0 \
            or duration_s < interval_s:
        raise DataError(f"Duration {duration_s!r} s / interval {interval_s!r} s make no series.",
                        where="drift_series", fix="give duration ≥ interval > 0, in s.")
    t_start = vcell.time_s
    frames, k = [], 0
    n_samples = int(math.floor(duration_s / interval_s)) + 1
    per_pose = 5.0  # s per cycle pose, refined as the program runs
    ci = 0
    for k in range(n_samples):
        t_visit = t_start + k * interval_s
        while vcell.time_s < t_visit - 1e-9:  # the warm-up program
            left = t_visit - vcell.time_s
            m = int(left // per_pose)
            if m < 1:  # too short for another move: idle
                vcell.wait(left)
                break
            idx = (ci + np.arange(m)) % len(C)
            t0 = vcell.time_s
            vcell.measure_poses(C[idx], settle_s=0.5)
            per_pose = max(0.5 * per_pose + 0.5 * (vcell.time_s - t0) / m, 0.5)
            ci += m
        df = vcell.measure_poses(Q)
        df["sample"] = k
        frames.append(df)
        if progress and (k + 1 == n_samples or (k + 1) % max(1, n_samples // 10) == 0):
            import sys
            print(f"\rdrift series: {k + 1}/{n_samples} visits", end="\n" if k + 1 == n_samples
                  else "", file=sys.stderr, flush=True)
    out = pd.concat(frames, ignore_index=True)
    out.attrs.update(frames[0].attrs)
    return out
