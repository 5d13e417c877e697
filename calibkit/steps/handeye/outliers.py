"""Screw congruence: the poses whose motions A and B disagree are named and left out.

Each motion's rotation angle and its translation along the screw axis are invariants of
``A = X B X⁻¹``, whatever X is: A and B must agree (:func:`screw_congruence`).
:func:`reject_outliers` removes the poses that break it, one at a time, worst first, with the
reason for each.

Shapes and units: valid pose pairs (N, 4, 4), m; mismatches deg and mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibkit.steps.handeye.data import _screw, relative_motions


def screw_congruence(flange2base, target2cam, setup: str = "eye_in_hand", pairs: str = "all"):
    """Per motion, the screw invariants of A and B and their mismatch.

    For ``A = X B X⁻¹`` the rotation angle and the translation along the screw axis (the
    pitch times the angle) are the same for A and B, whatever X is.

    Returns
    -------
    pandas.DataFrame
        One row per motion: ``i``, ``j`` (pose indices), ``angle_A_deg``, ``angle_B_deg``,
        ``d_angle_deg``, ``along_A_mm``, ``along_B_mm``, ``d_along_mm`` (NaN for motions
        under 5°, whose axis is too uncertain).
    """
    import pandas as pd

    A, B, ij = relative_motions(flange2base, target2cam, setup, pairs)
    tha, _, da = _screw(A)
    thb, _, db = _screw(B)
    small = (tha < np.radians(5)) | (thb < np.radians(5))
    d_along = np.abs(da - db) * 1e3
    d_along[small] = np.nan
    return pd.DataFrame({"i": ij[:, 0], "j": ij[:, 1], "angle_A_deg": np.degrees(tha),
                         "angle_B_deg": np.degrees(thb),
                         "d_angle_deg": np.abs(np.degrees(tha - thb)),
                         "along_A_mm": da * 1e3, "along_B_mm": db * 1e3, "d_along_mm": d_along})


@dataclass
class OutlierReport:
    """Poses left out because their motions break screw congruence.

    Attributes
    ----------
    outlier_poses : list of int
        Indices (into the arrays given to :func:`reject_outliers`).
    reasons : dict int -> str
    motions : pandas.DataFrame
        The screw-congruence table with a ``flagged`` column.
    threshold_deg, threshold_mm : float
        Limits used for the angle and along-axis mismatches.
    """

    outlier_poses: list
    reasons: dict
    motions: object
    threshold_deg: float
    threshold_mm: float


def reject_outliers(flange2base, target2cam, setup: str = "eye_in_hand", k: float = 4.0,
                    min_deg: float = 0.05, min_mm: float = 0.5, max_fraction: float = 0.3
                    ) -> OutlierReport:
    """Find poses whose motions are not screw-congruent.

    A motion is flagged when its angle mismatch exceeds ``max(k σ̂, min_deg)`` or its
    along-axis mismatch ``max(k σ̂, min_mm)`` (σ̂ robust, from the median absolute mismatch).
    A bad pose spoils every motion it is part of, so poses are removed one at a time, worst
    first, while more than half of a pose's motions are flagged.

    Parameters
    ----------
    flange2base, target2cam : (N, 4, 4) arrays
        Valid pairs.
    setup : {"eye_in_hand", "eye_to_hand"}
    k : float
        Threshold in robust standard deviations.
    min_deg, min_mm : float
        Floors of the thresholds (noise-free data must not flag everything).
    max_fraction : float
        At most this share of the poses is removed.

    Returns
    -------
    OutlierReport
    """
    F = np.asarray(flange2base, float)
    C = np.asarray(target2cam, float)
    n = len(F)
    keep = np.ones(n, bool)
    reasons = {}
    tab_all = screw_congruence(F, C, setup)
    # robust scales from all motions (a few bad poses do not move the medians much)
    s_ang = 1.4826 * float(np.nanmedian(tab_all["d_angle_deg"]))  # |e| of a normal: σ = 1.48 med
    s_al = 1.4826 * float(np.nanmedian(tab_all["d_along_mm"])) if tab_all[
        "d_along_mm"].notna().any() else 0.0
    thr_deg = max(k * s_ang, min_deg)
    thr_mm = max(k * s_al, min_mm)
    while keep.sum() > 4 and (n - keep.sum()) < max_fraction * n:
        idx = np.flatnonzero(keep)
        tab = screw_congruence(F[idx], C[idx], setup)
        flag = (tab["d_angle_deg"] > thr_deg) | (tab["d_along_mm"].fillna(0) > thr_mm)
        frac = np.zeros(len(idx))
        for p in range(len(idx)):
            m = (tab["i"] == p) | (tab["j"] == p)
            frac[p] = float(flag[m].mean()) if m.any() else 0.0
        worst = int(np.argmax(frac))
        if frac[worst] <= 0.5:
            break
        m = (tab["i"] == worst) | (tab["j"] == worst)
        sub = tab[m]
        pose = int(idx[worst])
        reasons[pose] = (f"{int(flag[m].sum())}/{int(m.sum())} of its motions break screw "
                         f"congruence (median angle mismatch {sub['d_angle_deg'].median():.3f}°, "
                         f"along-axis {np.nanmedian(sub['d_along_mm']):.2f} mm; limits "
                         f"{thr_deg:.3f}°, {thr_mm:.2f} mm)")
        keep[pose] = False
    tab_all["flagged"] = (tab_all["d_angle_deg"] > thr_deg) | (
        tab_all["d_along_mm"].fillna(0) > thr_mm)
    tab_all["outlier_pose"] = ~keep[tab_all["i"]] | ~keep[tab_all["j"]]
    return OutlierReport(sorted(reasons), reasons, tab_all, thr_deg, thr_mm)
