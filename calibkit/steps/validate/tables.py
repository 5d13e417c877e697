"""Tables of the validation: AP / RP per pose, before vs after per condition, and the checks.

:func:`pose_test_table` lays out one pose test in the standard's form, :func:`before_after_table`
sets nominal against calibrated for every condition, :func:`validation_gap` flags a calibration
whose validation error is far above its fitting residual (over-fitting, or a cell that changed
since), and :func:`load_shift` says how far the poses moved between two loads.

Units: the tables in mm; :func:`load_shift` in m.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core import iso9283
from calibkit.steps.validate.measured import PoseTest


def pose_test_table(test: PoseTest) -> pd.DataFrame:
    """AP / RP of P1..P5 of one pose test in the standard's layout, mm."""
    tab = iso9283.pose_characteristics_table([test.attained[:, k] for k in range(5)],
                                             test.commanded)
    tab.insert(0, "condition", test.condition.label)
    tab.insert(1, "model", {"before": "nominal", "after": "calibrated"}[test.which])
    return tab


def before_after_table(tests) -> pd.DataFrame:
    """One row per condition: AP, RP, AD, RD and the per-visit error, before and after, mm.

    Parameters
    ----------
    tests : iterable of (PoseTest before, PoseTest after)

    Returns
    -------
    pandas.DataFrame
        Index: condition label; columns ``load_kg``, ``speed_pct``, then for ``before`` and
        ``after``: ``AP_max``, ``RP_max``, ``AD``, ``RD``, ``error_mean``, ``error_rms`` (mm),
        and ``AP_ratio`` (after / before).
    """
    rows = []
    for b, a in tests:
        cb, ca = b.characteristics(), a.characteristics()
        row = {"condition": b.condition.label, "load_kg": b.load_kg,
               "speed_pct": 100 * b.condition.speed_fraction}
        for tag, c in (("before", cb), ("after", ca)):
            row.update({f"AP_max_{tag}": c["AP_p_max"] * 1e3, f"RP_max_{tag}": c["RP_l_max"] * 1e3,
                        f"AD_{tag}": c["AD_p"] * 1e3, f"RD_{tag}": c["RD_p"] * 1e3,
                        f"error_mean_{tag}": c["error_mean"] * 1e3,
                        f"error_rms_{tag}": c["error_rms"] * 1e3})
        row["AP_ratio"] = row["AP_max_after"] / row["AP_max_before"]
        rows.append(row)
    return pd.DataFrame(rows).set_index("condition")


def validation_gap(validation_rms_mm: float, train_rms_mm: float | None,
                   factor: float = 2.0, nominal_rms_mm: float | None = None) -> dict:
    """Flag a calibration whose validation error is far above its fitting residual.

    A model that fits its own poses much better than new ones has over-fitted (too many
    parameters for the data), or the cell has changed since (a collision, a re-mounted tool,
    another load, another session). The expected ratio for a well-posed fit is
    √((1 + p/3N) / (1 − p/3N)), about 1.2 for 30 parameters on 50 poses. With
    ``nominal_rms_mm``, a calibration that does not beat the nominal model by 20 % on the
    validation poses is flagged too.

    Parameters
    ----------
    validation_rms_mm : float
        RMS position error on the validation poses, mm.
    train_rms_mm : float or None
        RMS residual of the fit, mm.
    factor : float
        Ratio above which the calibration is flagged.
    nominal_rms_mm : float, optional
        The nominal model's RMS on the same validation poses, mm.

    Returns
    -------
    dict
        ``ratio``, ``flagged`` (bool), ``message``.
    """
    if train_rms_mm is None or not train_rms_mm > 0:
        return {"ratio": None, "flagged": False,
                "message": "no fitting residual known: the gap cannot be checked"}
    r = float(validation_rms_mm / train_rms_mm)
    flagged = r > factor
    msg = (f"validation RMS {validation_rms_mm:.3f} mm is {r:.1f}× the fitting residual "
           f"{train_rms_mm:.3f} mm")
    msg += (f" — above {factor:g}×: over-fitting, or the cell changed since the identification"
            if flagged else f" (≤ {factor:g}×: consistent)")
    if nominal_rms_mm is not None and validation_rms_mm > 0.8 * nominal_rms_mm:
        flagged = True
        msg += (f"; and it is not 20 % better than the nominal model's {nominal_rms_mm:.3f} mm "
                "on the same poses")
    return {"ratio": r, "flagged": bool(flagged), "message": msg}


def load_shift(test_a: PoseTest, test_b: PoseTest) -> np.ndarray:
    """How far the barycentre of each pose moved between two pose tests (e.g. 100 % and 10 %
    load), (5,) m."""
    a = np.nanmean(test_a.attained, axis=0)
    b = np.nanmean(test_b.attained, axis=0)
    return np.linalg.norm(a - b, axis=1)
