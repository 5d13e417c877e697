"""Path velocity characteristics: accuracy AV, repeatability RV and fluctuation FV (§8.6).

**Path velocity repeatability** RV uses the spread of the per-cycle mean velocities (``S_v``
over cycles); the fluctuation FV is the largest max − min within one cycle.
:func:`path_speeds` turns a sampled path into speeds.

Shapes and units: times (N,) s; positions (N, 3) m; speeds m/s; AV and RV in % of the command
speed, FV m/s.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import DataError


def path_speeds(t, positions) -> np.ndarray:
    """Path speed along a sampled path, |Δp| / Δt at the segment mid-points, m/s, (m − 1,)."""
    t = np.asarray(t, float).reshape(-1)
    p = np.asarray(positions, float).reshape(-1, 3)
    if len(t) != len(p) or len(t) < 2 or np.any(np.diff(t) <= 0):
        raise DataError("Path speeds need increasing times and one position per time.",
                        where="path_speeds", fix="Pass t (m,) s and positions (m, 3) m.")
    return np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)


def path_velocity_characteristics(speeds_by_cycle, v_command: float) -> dict:
    """Path velocity accuracy AV, repeatability RV and fluctuation FV (ISO 9283:1998 §8.6).

    With v_ij the i-th speed sample of cycle j over the measured section::

        v̄_j = mean_i v_ij,  v̄ = mean_j v̄_j
        AV = (v̄ − v_c) / v_c · 100 %                           (§8.6.2)
        RV = ±3·S_v / v_c · 100 %,  S_v = std_j(v̄_j), n − 1      (§8.6.3)
        FV = max_j (max_i v_ij − min_i v_ij)                     (§8.6.4)

    Parameters
    ----------
    speeds_by_cycle : sequence of (m_j,) array_like
        Path speeds of each cycle over the constant-speed section, m/s.
    v_command : float
        The command path speed, m/s.

    Returns
    -------
    dict
        ``AV_pct``, ``RV_pct`` (the ± value), ``FV`` (m/s), ``v_mean`` (m/s), ``n``.
    """
    if not v_command > 0:
        raise DataError(f"The command speed must be positive, got {v_command!r} m/s.",
                        where="path_velocity_characteristics",
                        fix="give the programmed path speed in m/s (> 0).")
    cycles = [np.asarray(v, float).reshape(-1) for v in speeds_by_cycle]
    cycles = [v[np.isfinite(v)] for v in cycles]
    if not cycles or any(len(v) == 0 for v in cycles):
        raise DataError("Each cycle needs speed samples.", where="path_velocity_characteristics",
                        fix="log the speed along the path for every cycle.")
    means = np.array([v.mean() for v in cycles])
    vbar = float(means.mean())
    rv = float(3 * means.std(ddof=1) / v_command * 100) if len(means) > 1 else None
    return {"AV_pct": (vbar - v_command) / v_command * 100.0, "RV_pct": rv,
            "FV": float(max(v.max() - v.min() for v in cycles)), "v_mean": vbar,
            "n": int(len(cycles))}
