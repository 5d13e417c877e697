"""Error statistics of identification results: position (mm) and orientation (deg)."""

from __future__ import annotations

import numpy as np


def position_error_stats(err: np.ndarray) -> dict[str, float]:
    """Statistics of position errors.

    Parameters
    ----------
    err : (N, 3) array, m

    Returns
    -------
    dict: ``n``, ``rms_mm``, ``mean_mm``, ``std_mm``, ``max_mm``, ``p95_mm`` of the error norm,
    and ``rms_x_mm``, ``rms_y_mm``, ``rms_z_mm`` per axis.
    """
    err = np.asarray(err, float).reshape(-1, 3)
    norm = np.linalg.norm(err, axis=1) * 1e3
    if norm.size == 0:
        return {"n": 0}
    out = {"n": int(norm.size), "rms_mm": float(np.sqrt(np.mean(norm ** 2))),
           "mean_mm": float(norm.mean()), "std_mm": float(norm.std(ddof=1) if norm.size > 1 else 0),
           "max_mm": float(norm.max()), "p95_mm": float(np.percentile(norm, 95))}
    for k, ax in enumerate("xyz"):
        out[f"rms_{ax}_mm"] = float(np.sqrt(np.mean((err[:, k] * 1e3) ** 2)))
    return out


def orientation_error_stats(rotvec: np.ndarray) -> dict[str, float]:
    """RMS / mean / max of orientation errors given as rotation vectors (N, 3) rad, in degrees."""
    ang = np.degrees(np.linalg.norm(np.asarray(rotvec, float).reshape(-1, 3), axis=1))
    return {"rot_rms_deg": float(np.sqrt(np.mean(ang ** 2))), "rot_mean_deg": float(ang.mean()),
            "rot_max_deg": float(ang.max())}
