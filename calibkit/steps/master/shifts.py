"""Zero changes since the previous mastering, from the same sweeps measured again.

With the tracker where it was, every joint's zero change is observable from the SMR
displacements at the same joint readings — the first joint's too, because the tracker then is
the fixed reference: the baseline's :class:`~calibkit.steps.master.circle_point.AxisModel`
predicts what a zero change does to each point, and :func:`zero_shifts` fits the changes by
least squares. If the tracker was moved, the fit's residual is far above the tracker noise and
the result says so (``consistent``).

Units: shifts in rad (m for a prismatic joint) with deg / mm columns; residuals in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from calibkit.core.errors import DataError
from calibkit.steps.master.circle_point import CirclePointResult
from calibkit.steps.master.geometry import _revolute_mask
from calibkit.steps.master.sweeps import split_sweeps


@dataclass
class ZeroShiftResult:
    """Outcome of :func:`zero_shifts`: the change of each joint's zero since the baseline.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per joint: ``shift_rad``, ``shift_deg`` (revolute) / ``shift_mm``
        (prismatic), ``std_rad`` / ``std_deg`` (1σ), ``lever_arm_m``, ``tool_effect_mm``,
        ``significant``
        (above the tolerance and 3σ), ``refit`` (estimated again with the unchanged joints
        held at zero; the others keep the all-joint estimate).
    shifts : (n,) array
        rad / m.
    residual_rms_mm : float
        RMS of what the shifts do not explain, mm.
    expected_rms_mm : float
        What tracker noise alone would leave, mm (√2 · σ · √3 per point).
    consistent : bool
        ``residual_rms_mm`` below 3× the expected: only zeros changed. If False, something
        else moved (the tracker, the SMR, the geometry) and the shifts are not reliable.
    matched : bool
        The new sweeps repeat the baseline's readings (the differences are then free of model
        error); otherwise the baseline's axis model predicts them.
    """

    table: pd.DataFrame
    shifts: np.ndarray
    residual_rms_mm: float
    expected_rms_mm: float
    consistent: bool
    matched: bool

    @property
    def changed(self) -> list[str]:
        return [j for j, s in self.table["significant"].items() if s]

    def summary(self) -> dict:
        rev = self.table["type"] == "revolute"
        return {"max_zero_shift_deg": float(self.table.loc[rev, "shift_deg"].abs().max())
                if rev.any() else 0.0,
                "joints_shifted": len(self.changed), "shift_fit_rms_mm": self.residual_rms_mm,
                "shift_fit_consistent": self.consistent}


def zero_shifts(baseline: CirclePointResult, sweeps: pd.DataFrame, tol_deg: float = 0.02,
                tol_mm: float = 0.01, source: str = "new sweeps") -> ZeroShiftResult:
    """Zero changes since a baseline mastering, from the same sweeps measured again.

    With the tracker where it was, a zero change ``δ`` of joint *j* moves the SMR at every
    sweep point by ``p(q + δ e_j) − p(q)``; the baseline's axis model supplies that function,
    and the new points minus the baseline points at the same readings give the data::

        p_new(q_k) − p_old(q'_k) ≈ P(q_k + δ) − P(q'_k)       (P: baseline AxisModel)

    (``q'_k`` the baseline reading of the same point, equal to ``q_k`` within a few encoder
    counts). Solved for ``δ`` (n unknowns, 3 per point) by least squares; the joints whose
    change is significant are then re-estimated with the others held at zero (``refit``), which
    uses every point for the few joints that changed.

    Parameters
    ----------
    baseline : CirclePointResult
        The previous mastering's analysis (with its sweeps).
    sweeps : pandas.DataFrame
        The new sweep table (same plan).
    tol_deg, tol_mm : float
        Shifts above these (and above 3σ) are significant.
    source : str

    Returns
    -------
    ZeroShiftResult
    """
    am = baseline.axis_model
    names, types = list(am.joint_names), list(am.joint_types)
    n = len(names)
    rev = _revolute_mask(types)
    new = split_sweeps(sweeps, names, types, source=source)
    q_new, p_new, q_old, p_old, sd = [], [], [], [], []
    matched = True
    for j in names:
        if j not in new or j not in baseline.sweeps:
            continue
        a, b = new[j], baseline.sweeps[j]
        if len(a["q"]) == len(b["q"]) and np.max(np.abs(a["q"] - b["q"])) < 1e-3:
            q_old.append(b["q"])
            p_old.append(b["points"])
        else:
            matched = False
            q_old.append(a["q"])
            p_old.append(am.predict(a["q"]))
        q_new.append(a["q"])
        p_new.append(a["points"])
        sd.append(a["std"])
    if not q_new:
        raise DataError("The new sweeps share no joint with the baseline.", where=source,
                        fix="repeat the baseline's sweep plan.")
    Qn, Pn, Qo, Po = map(np.vstack, (q_new, p_new, q_old, p_old))
    base = am.predict(Qo)

    def resid(d):
        return (Pn - Po - (am.predict(Qn + d) - base)).ravel()

    sol = least_squares(resid, np.zeros(n), method="lm", x_scale="jac")
    r = sol.fun.reshape(-1, 3)
    rms = float(np.sqrt(np.mean(np.sum(r * r, axis=1))) * 1e3)
    s = np.concatenate(sd)
    sigma = float(np.nanmedian(s)) if np.isfinite(s).any() else float(np.sqrt(np.mean(r * r)))
    if not matched:
        sigma = sigma / math.sqrt(2.0)  # only the new points are noisy
    expected = math.sqrt(2.0) * sigma * math.sqrt(3.0) * 1e3
    J = sol.jac
    try:
        cov = np.linalg.inv(J.T @ J) * (2.0 * sigma ** 2)
        std = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        std = np.full(n, np.nan)
    d = sol.x.copy()
    L = am.lever_arms()
    thr = np.where(rev, np.radians(tol_deg), tol_mm * 1e-3)
    sig = (np.abs(d) > thr) & (np.abs(d) > 3 * std)
    refit = np.zeros(n, bool)
    if 0 < sig.sum() < n:
        # the joints that did not change are held at zero: the changed ones are then estimated
        # from every point with fewer unknowns (their estimates are no longer diluted by the
        # correlations with the unchanged joints)
        free = np.flatnonzero(sig)

        def resid_r(x):
            full = np.zeros(n)
            full[free] = x
            return resid(full)

        sr = least_squares(resid_r, d[free], method="lm", x_scale="jac")
        rr = sr.fun.reshape(-1, 3)
        rms_r = float(np.sqrt(np.mean(np.sum(rr * rr, axis=1))) * 1e3)
        if rms_r < 3 * expected:
            d = np.zeros(n)
            d[free] = sr.x
            try:
                cov_r = np.linalg.inv(sr.jac.T @ sr.jac) * (2.0 * sigma ** 2)
                std = std.copy()
                std[free] = np.sqrt(np.clip(np.diag(cov_r), 0, None))
            except np.linalg.LinAlgError:
                pass
            d_full = sol.x
            d[~sig] = d_full[~sig]  # the evidence that they did not change
            refit[free] = True
            rms = rms_r
    table = pd.DataFrame({"type": types, "shift_rad": d,
                          "shift_deg": np.where(rev, np.degrees(d), np.nan),
                          "shift_mm": np.where(rev, np.nan, d * 1e3),
                          "std_rad": std, "std_deg": np.where(rev, np.degrees(std), np.nan),
                          "lever_arm_m": L,
                          "tool_effect_mm": np.abs(d) * L * 1e3, "significant": sig,
                          "refit": refit}, index=pd.Index(names, name="joint"))
    return ZeroShiftResult(table, d, rms, expected, bool(rms < 3 * expected), matched)
