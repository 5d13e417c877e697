"""The drift table: its columns, the temperature units, and the checks before any fit.

A drift series is a table with ``t`` (s), ``pose`` (the reference pose's index),
``tracker_x/y/z`` (m, tracker frame) and optionally ``temperature_c`` — one or a few reference
poses measured again and again while the robot runs its warm-up program.
:func:`check_drift_table` refuses what cannot be fitted (missing columns, non-finite values,
fewer than :data:`MIN_SAMPLES` samples of a pose); :func:`temperature_celsius` converts °F / K
logs and refuses implausible values.

Units: SI (m, s, °C).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io.drift import temperature_celsius
from calibkit.io.readers import tracker_positions

#: Fewest samples of a drift series (3 parameters per first-order fit, and residuals).
MIN_SAMPLES = 6
AXES = ("x", "y", "z")
__all__ = ["MIN_SAMPLES", "AXES", "temperature_celsius", "check_drift_table"]


def check_drift_table(df: pd.DataFrame, temperature_unit: str = "C",
                      source: str = "drift table") -> pd.DataFrame:
    """Validate a drift series and return it with clean columns (drop-outs removed).

    Parameters
    ----------
    df : pandas.DataFrame
        ``t`` (s), ``tracker_x/y/z`` (m); optional ``pose`` (reference-pose index, default 0),
        ``visible``, ``tracker_std`` (m), ``temperature_c`` (in ``temperature_unit``).
    temperature_unit : {"C", "F", "K"}
    source : str

    Returns
    -------
    pandas.DataFrame
        ``pose``, ``t``, ``x``, ``y``, ``z`` (m), ``std`` (m or NaN), ``temperature_c`` (°C or
        NaN), ``row`` (row in the input), sorted by pose then time.

    Raises
    ------
    DataError
        Missing columns, NaN times, time going backwards (per pose, naming the row), a NaN
        position not marked as a drop-out, implausible temperatures, too few samples.
    """
    need = ["t", "tracker_x", "tracker_y", "tracker_z"]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise DataError(f"The drift table lacks the column(s) {missing}.", where=source,
                        fix="measure with drift_series, or give t (s) and tracker_x/y/z (m).")
    rows = np.arange(len(df))
    t = df["t"].to_numpy(float)
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError("Time is NaN or infinite.", where=f"{source}, row {bad[0]}",
                        fix="every sample needs its time in s.")
    pose = df["pose"].to_numpy() if "pose" in df.columns else np.zeros(len(df), int)
    for p in pd.unique(pose):
        idx = np.flatnonzero(pose == p)
        back = np.flatnonzero(np.diff(t[idx]) < 0)
        if back.size:
            r = idx[back[0] + 1]
            raise DataError(f"Time goes backwards ({t[idx[back[0]]]:.6g} s, then {t[r]:.6g} s) "
                            f"for reference pose {p}.", where=f"{source}, row {r}",
                            fix="keep the rows in time order (clock reset? merged logs?).")
    P, keep = tracker_positions(df, source)
    T = (temperature_celsius(df["temperature_c"].to_numpy(float), temperature_unit,
                             f"{source}, column temperature_c")
         if "temperature_c" in df.columns else np.full(len(df), np.nan))
    std = df["tracker_std"].to_numpy(float) if "tracker_std" in df.columns else \
        np.full(len(df), np.nan)
    out = pd.DataFrame({"pose": pose[keep], "t": t[keep], "x": P[keep, 0], "y": P[keep, 1],
                        "z": P[keep, 2], "std": std[keep], "temperature_c": T[keep],
                        "row": rows[keep]})
    for p, g in out.groupby("pose"):
        if len(g) < MIN_SAMPLES:
            raise DataError(f"Reference pose {p} has {len(g)} measured sample(s); a drift fit "
                            f"needs {MIN_SAMPLES}.", where=source,
                            fix="record the reference pose more often or for longer.")
    return out.sort_values(["pose", "t"], kind="stable").reset_index(drop=True)
