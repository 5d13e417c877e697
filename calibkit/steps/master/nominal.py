"""Comparison of the measured axes with the nominal model at the same joint readings.

After a best-fit registration of the measured axis lines onto the nominal ones
(:func:`compare_with_nominal`), what is left is the direction and position error of each axis
and the θ-offset error of the middle rows, with their effect at the tool. The first joint's
zero is absorbed by the registration and the last joint's moves no axis: both are reported as
not observable here (see :mod:`~calibkit.steps.master.circle_point`). Uncertainties come from axis
models drawn from the circle-point fit's covariance; a joint is flagged when its error exceeds
the tolerance by more than twice its uncertainty (ISO 14253-1).

Units: deg and mm in the tables (tolerances ``mastering_axis_tol_deg`` /
``mastering_axis_tol_mm`` of the cell, defaults below); ``tracker2base`` (4, 4), m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError, ModelError
from calibkit.steps.master.circle_point import AxisModel, CirclePointResult, _axes_mdh, _mdh_table
from calibkit.steps.master.geometry import _revolute_mask

#: Default axis tolerances of the nominal comparison (cell.yaml ``tolerances`` may override
#: them with ``mastering_axis_tol_deg`` / ``mastering_axis_tol_mm``).
DEFAULT_AXIS_TOL_DEG = 0.1
DEFAULT_AXIS_TOL_MM = 1.0


def _register_lines(dirs_a, pts_a, dirs_b, pts_b, revolute):
    """Rigid transform a→b best aligning lines a onto lines b (directions, then positions)."""
    H = dirs_a.T @ dirs_b
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for i in np.flatnonzero(revolute):
        Pm = np.eye(3) - np.outer(dirs_b[i], dirs_b[i])
        A += Pm
        b += Pm @ (pts_b[i] - R @ pts_a[i])
    t = np.linalg.lstsq(A, b, rcond=None)[0]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


@dataclass
class NominalComparison:
    """Outcome of :func:`compare_with_nominal`.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per joint: ``axis_direction_error_deg``, ``axis_position_error_mm`` (distance
        of the measured axis from the nominal one at the foot of the tool point),
        ``theta_error_deg`` (measured − nominal θ offset: zero error plus link geometry; NaN
        where not observable from the axes: the first and last joint), ``lever_arm_m``,
        ``zero_effect_mm`` (``|θ error| · L``), ``axis_effect_mm_per_rad`` (tool displacement
        per radian of travel away from ``q_ref`` caused by the axis error), ``flag`` (text,
        empty when within tolerance).
    mdh : pandas.DataFrame
        Measured and nominal MDH entries side by side (same conventions), with differences.
    tracker2base : (4, 4) array
        Best-fit registration of the measured axes onto the nominal ones.
    tol_deg, tol_axis_deg, tol_axis_mm : float
    """

    table: pd.DataFrame
    mdh: pd.DataFrame
    tracker2base: np.ndarray
    tol_deg: float
    tol_axis_deg: float
    tol_axis_mm: float

    @property
    def flagged(self) -> list[str]:
        """Joints with an error proven out of tolerance."""
        return [j for j, f in self.table["flag"].items() if f and any(
            w in f for w in ("θ off", "axis tilted", "axis offset"))]

    def summary(self) -> dict:
        t = self.table
        return {"max_axis_error_deg": float(t["axis_direction_error_deg"].max()),
                "max_axis_offset_mm": float(t["axis_position_error_mm"].max()),
                "max_theta_error_deg": float(t["theta_error_deg"].abs().max())
                if t["theta_error_deg"].notna().any() else None,
                "joints_flagged": len(self.flagged)}


def _nominal_errors(model, am: AxisModel):
    """Registration and per-joint errors of one axis model against the nominal model."""
    names, types = list(model.joint_names), list(model.joint_types)
    n = len(names)
    rev = _revolute_mask(types)
    F = model.joint_frames(am.q_ref[None, :])[0]
    nd = F[1:n + 1, :3, 2].copy()
    npnt = F[1:n + 1, :3, 3].copy()
    T = _register_lines(am.directions, am.points, nd, npnt, rev)
    reg = am.transformed(T)
    dir_err = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", reg.directions, nd), -1, 1)))
    pos_err = np.full(n, np.nan)
    for i in np.flatnonzero(rev):
        foot = npnt[i] + nd[i] * ((reg.p_ref - npnt[i]) @ nd[i])
        off = foot - reg.points[i]
        off -= reg.directions[i] * (off @ reg.directions[i])
        pos_err[i] = float(np.linalg.norm(off)) * 1e3
    hay = list(model.hayati_joints)
    mj, _ = _axes_mdh(names, types, reg.directions, reg.points, reg.p_ref, am.q_ref,
                      model.lower, model.upper, hay)
    nj, _ = _axes_mdh(names, types, nd, npnt, reg.p_ref, am.q_ref, model.lower, model.upper,
                      hay)
    mt, nt = _mdh_table(mj), _mdh_table(nj)
    mdh = mt.drop(columns="intrinsic").add_suffix("_measured").join(
        nt.drop(columns="intrinsic").add_suffix("_nominal"))
    for c in ("alpha_deg", "a_mm", "beta_deg", "theta_deg", "d_mm"):
        diff = mdh[f"{c}_measured"] - mdh[f"{c}_nominal"]
        if c.endswith("deg"):
            diff = (diff + 180.0) % 360.0 - 180.0
        keep = [c.split("_")[0] in str(x).split() for x in mt["intrinsic"]]
        mdh[f"{c}_change"] = diff.where(keep)
    mdh["intrinsic"] = mt["intrinsic"]
    theta = np.array([mdh["theta_deg_change"].iloc[i] if (0 < i < n - 1 and rev[i]) else np.nan
                      for i in range(n)], float)
    return T, reg, dir_err, pos_err, theta, mdh


def compare_with_nominal(model, cpa: CirclePointResult, tol_deg: float = 0.02,
                         tol_axis_deg: float = DEFAULT_AXIS_TOL_DEG,
                         tol_axis_mm: float = DEFAULT_AXIS_TOL_MM, n_samples: int = 64,
                         rng: np.random.Generator | None = None) -> NominalComparison:
    """Compare the measured axes with the nominal model at the same joint readings.

    The measured axes (tracker frame) are registered onto the nominal axes at ``q_ref`` (base
    frame) by the rigid transform that best aligns their directions and lines; what is left
    is the axis error of each joint. Both sets of axes are turned into MDH tables by the same
    conversion, so the θ entries of the middle joints compare directly: their difference is
    the joint's zero error plus whatever the link geometry adds (the reference marks separate
    the two). The first joint's zero is a rotation about axis 1, which the registration
    absorbs; the last joint's moves no axis: both are reported as not observable here.

    Uncertainties (``*_std``) come from axis models drawn from the circle-point fit's
    covariance. A joint is flagged when its error exceeds the tolerance by more than twice
    its uncertainty (non-conformance proven, ISO 14253-1); ``(uncertain)`` when the tolerance
    lies within ±2σ of the error.

    Parameters
    ----------
    model : KinematicModel
        Nominal model.
    cpa : CirclePointResult
    tol_deg : float
        Tolerance on the θ error, deg (``mastering_tol_deg``).
    tol_axis_deg, tol_axis_mm : float
        Tolerances on the axis direction (deg) and position (mm).
    n_samples : int
        Axis models drawn for the uncertainties (0: none).
    rng : numpy.random.Generator, optional

    Returns
    -------
    NominalComparison
    """
    names, types = list(model.joint_names), list(model.joint_types)
    n = len(names)
    rev = _revolute_mask(types)
    try:
        T, reg, dir_err, pos_err, theta, mdh = _nominal_errors(model, cpa.axis_model)
    except ModelError as e:
        raise DataError(f"The measured axes cannot be compared with the nominal model "
                        f"({e.what}).", where="compare_with_nominal",
                        fix="check that every joint was swept and the model matches the robot."
                        ) from None
    samples = []
    for am in cpa.sample_axis_models(n_samples, rng):
        try:
            _, _, de, pe, th, _ = _nominal_errors(model, am)
            samples.append(np.concatenate([de, pe, th]))
        except ModelError:
            continue
    if len(samples) >= 8:
        S = np.array(samples)
        sd = np.full(S.shape[1], np.nan)
        ok = np.isfinite(S).sum(axis=0) >= 2
        sd[ok] = np.nanstd(S[:, ok], axis=0)
        dir_std, pos_std, th_std = sd[:n], sd[n:2 * n], sd[2 * n:]
    else:
        dir_std = pos_std = th_std = np.full(n, np.nan)
    L = reg.lever_arms()
    table = pd.DataFrame({
        "type": types, "axis_direction_error_deg": dir_err, "axis_direction_std_deg": dir_std,
        "axis_position_error_mm": pos_err, "axis_position_std_mm": pos_std,
        "theta_error_deg": theta, "theta_std_deg": th_std, "lever_arm_m": L},
        index=pd.Index(names, name="joint"))
    table["zero_effect_mm"] = np.abs(np.radians(theta)) * L * 1e3
    table["axis_effect_mm_per_rad"] = (np.radians(dir_err) * L * 1e3
                                       + np.nan_to_num(pos_err))

    def judge(value, std, tol):
        if not np.isfinite(value):
            return ""
        u = 2 * std if np.isfinite(std) else 0.0
        if abs(value) - u > tol:
            return "off"
        if abs(value) + u > tol:
            return "uncertain"
        return ""

    def pm(std, fmt_):
        return f" ± {std:{fmt_}}" if np.isfinite(std) else ""

    flags = []
    for i, j in enumerate(names):
        f = []
        v = judge(theta[i], th_std[i], tol_deg)
        if v:
            unc = f" ± {th_std[i]:.4f}°" if np.isfinite(th_std[i]) else ""
            f.append(f"θ {'off' if v == 'off' else 'possibly off'} by {theta[i]:+.4f}°{unc} "
                     f"({table['zero_effect_mm'].iloc[i]:.3f} mm at the tool)")
        v = judge(dir_err[i], dir_std[i], tol_axis_deg)
        if v:
            f.append(f"axis {'tilted' if v == 'off' else 'possibly tilted'} {dir_err[i]:.3f}°"
                     f"{pm(dir_std[i], '.3f')}")
        v = judge(pos_err[i], pos_std[i], tol_axis_mm)
        if v:
            f.append(f"axis {'offset' if v == 'off' else 'possibly offset'} "
                     f"{pos_err[i]:.2f}{pm(pos_std[i], '.2f')} mm")
        flags.append("; ".join(f))
    table["flag"] = flags
    table["observable_zero"] = [bool(0 < i < n - 1 and rev[i]) for i in range(n)]
    return NominalComparison(table, mdh, T, tol_deg, tol_axis_deg, tol_axis_mm)
