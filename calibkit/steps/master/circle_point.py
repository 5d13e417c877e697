"""Circle-point analysis: the measured axes of every joint, as one model of the arm.

Stone 1987; Mooring, Roth & Driels 1991; Abderrahim & Whittaker 2000; the NIST circle-point
work on S, L, U, R axes. The fits of :mod:`~calibkit.steps.master.fits` give each joint's axis
line. All axes are measured at the same configuration ``q_ref``, in the tracker frame, so
together they are a product-of-exponentials model of the arm (:class:`AxisModel`), refined
jointly on every sweep point, from which follow the angle between consecutive axes, their
common normals, and a measured MDH table (α, a, β of every row; θ and d of the rows between two
axes; through :func:`calibkit.core.kinematics.mdh_from_axes`).

What an axis line can and cannot tell
-------------------------------------
A pure zero-offset change of joint *j* does **not** move axis *j*: the joint turns about the
same line. It moves every *later* axis (rotated about axis *j*), and it shifts the phase of
circle *j* and the SMR position at ``q_ref``. Hence:

- against the nominal model (:mod:`~calibkit.steps.master.nominal`), a zero error of a *middle*
  joint shows as a θ-offset error (the angle between the common normals on both sides of the
  axis); the zero of the first joint is indistinguishable from a rotation of the tracker about
  axis 1 (absorbed by the registration) and the zero of the last joint moves no axis at all
  (only the SMR, whose position on the flange is unknown) — both need the reference mark, or a
  fixed reference in the cell;
- against the previous mastering (:mod:`~calibkit.steps.master.shifts`, same tracker placement),
  every joint's zero change is observable from the SMR displacements at the same joint
  readings, the first joint's too, because the tracker then is the fixed reference. If the
  tracker was moved, the fit's residual is far above the tracker noise and the result says so.

Units: SI inside (m, rad), tracker frame; tables add mm / deg columns for reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from calibkit.core.errors import DataError, ModelError
from calibkit.steps.master.fits import CircleFit, fit_circle, fit_line
from calibkit.steps.master.geometry import _perp_basis, _revolute_mask, _rotate_about_line, _unit
from calibkit.steps.master.sweeps import split_sweeps


@dataclass
class AxisModel:
    """Product-of-exponentials model of the arm from its measured axes (tracker frame).

    ``p(q) = exp(ξ_1 Δq_1) ··· exp(ξ_n Δq_n) · p_ref`` with ``Δq = q − q_ref``: joint *i*
    turns about (or slides along) its axis line as measured at ``q_ref``.

    Attributes
    ----------
    joint_names, joint_types : list of str
    directions : (n, 3) array
        Unit axis directions (positive joint motion), tracker frame.
    points : (n, 3) array
        A point on each axis line, m (for a prismatic joint, on the SMR's line).
    q_ref : (n,) array
        Readings at which the axes hold, rad / m.
    p_ref : (3,) array
        SMR position at ``q_ref``, m.
    """

    joint_names: list
    joint_types: list
    directions: np.ndarray
    points: np.ndarray
    q_ref: np.ndarray
    p_ref: np.ndarray

    def predict(self, q) -> np.ndarray:
        """SMR positions at readings ``q`` (N, n), (N, 3) m in the tracker frame."""
        q = np.atleast_2d(np.asarray(q, float))
        dq = q - self.q_ref
        p = np.tile(self.p_ref, (len(q), 1))
        for i in range(len(self.joint_names) - 1, -1, -1):
            if self.joint_types[i] == "revolute":
                p = _rotate_about_line(p, self.directions[i], self.points[i], dq[:, i])
            else:
                p = p + np.outer(dq[:, i], self.directions[i])
        return p

    def jacobian(self, q, h: float = 1e-6) -> np.ndarray:
        """d p / d q at readings ``q``, (N, 3, n) (central differences of :meth:`predict`)."""
        q = np.atleast_2d(np.asarray(q, float))
        n = len(self.joint_names)
        J = np.empty((len(q), 3, n))
        for i in range(n):
            e = np.zeros(n)
            e[i] = h
            J[:, :, i] = (self.predict(q + e) - self.predict(q - e)) / (2 * h)
        return J

    def lever_arms(self) -> np.ndarray:
        """Distance of ``p_ref`` from each revolute axis (1 for prismatic), m, (n,)."""
        out = np.ones(len(self.joint_names))
        for i, t in enumerate(self.joint_types):
            if t == "revolute":
                out[i] = float(np.linalg.norm(np.cross(self.directions[i],
                                                       self.p_ref - self.points[i])))
        return out

    def transformed(self, T) -> "AxisModel":
        """The same model in another frame: ``T`` maps tracker coordinates to that frame."""
        T = np.asarray(T, float)
        R, t = T[:3, :3], T[:3, 3]
        return AxisModel(list(self.joint_names), list(self.joint_types), self.directions @ R.T,
                         self.points @ R.T + t, self.q_ref.copy(), R @ self.p_ref + t)

    def to_dict(self) -> dict:
        return {"joint_names": list(self.joint_names), "joint_types": list(self.joint_types),
                "directions": self.directions.tolist(), "points": self.points.tolist(),
                "q_ref": self.q_ref.tolist(), "p_ref": self.p_ref.tolist()}

    @classmethod
    def from_dict(cls, d) -> "AxisModel":
        return cls(list(d["joint_names"]), list(d["joint_types"]),
                   np.asarray(d["directions"], float), np.asarray(d["points"], float),
                   np.asarray(d["q_ref"], float), np.asarray(d["p_ref"], float))


def _refine_axis_model(model0: AxisModel, sets: list, weights: list) -> tuple[AxisModel, object]:
    """Joint least-squares refinement of all axis lines and p_ref on every sweep point."""
    n = len(model0.joint_names)
    rev = _revolute_mask(model0.joint_types)
    bases = [_perp_basis(d) for d in model0.directions]
    Q = np.vstack([s[0] for s in sets])
    P = np.vstack([s[1] for s in sets])
    W = np.concatenate(weights)

    def unpack(x):
        dirs, pts = np.empty((n, 3)), np.empty((n, 3))
        k = 0
        for i in range(n):
            e1, e2 = bases[i]
            dirs[i] = _unit(model0.directions[i] + x[k] * e1 + x[k + 1] * e2)
            k += 2
            if rev[i]:
                pts[i] = model0.points[i] + x[k] * e1 + x[k + 1] * e2
                k += 2
            else:
                pts[i] = model0.points[i]
        return AxisModel(model0.joint_names, model0.joint_types, dirs, pts, model0.q_ref,
                         model0.p_ref + x[k:k + 3])

    n_par = 2 * n + 2 * int(rev.sum()) + 3

    def resid(x):
        return ((unpack(x).predict(Q) - P) * W[:, None]).ravel()

    sol = least_squares(resid, np.zeros(n_par), method="lm", x_scale="jac")
    dof = max(sol.fun.size - n_par, 1)
    s2 = float(np.sum(sol.fun ** 2) / dof)
    try:
        cov = np.linalg.pinv(sol.jac.T @ sol.jac) * s2
    except np.linalg.LinAlgError:
        cov = None
    return unpack(sol.x), (unpack, sol.x, cov)


@dataclass
class CirclePointResult:
    """Outcome of :func:`circle_point_analysis`.

    Attributes
    ----------
    axes : pandas.DataFrame
        One row per swept joint (index: joint): ``type``, direction ``dx dy dz`` and point
        ``px py pz`` (m) in the tracker frame, ``radius_mm`` (revolute), ``rms_mm`` (circle /
        line residual), ``arc_deg`` or ``travel_mm``, ``n_points``, ``dropped``,
        ``direction_std_deg``, ``centre_std_mm``, ``slope`` (reading scale).
    consecutive : pandas.DataFrame
        One row per pair of consecutive axes: ``angle_deg`` between them, ``common_normal_mm``
        (length; the distance between the lines), ``parallel`` (within 1°: the common normal's
        position along the axes is undefined), feet of the common normal ``foot_a``/``foot_b``.
    mdh : pandas.DataFrame
        Measured MDH/Hayati table (rows = joints): ``alpha_deg a_mm beta_deg theta_deg d_mm``
        (θ as an offset from the reading) and ``intrinsic`` (which entries do not depend on
        the choice of base and tool frames).
    axis_model : AxisModel
        Refined product-of-exponentials model (tracker frame).
    fits : dict
        :class:`CircleFit` / :class:`LineFit` per joint.
    sweeps : dict
        :func:`split_sweeps` output.
    poe_rms_mm : float
        RMS of the refined model's residual over every sweep point, mm.
    noise_mm : float
        Median stated tracker σ per axis, mm (NaN if not given).
    warnings : list of str
    """

    axes: pd.DataFrame
    consecutive: pd.DataFrame
    mdh: pd.DataFrame
    axis_model: AxisModel
    fits: dict
    sweeps: dict
    poe_rms_mm: float
    noise_mm: float
    measured_model: object = None
    warnings: list = field(default_factory=list)
    _posterior: tuple | None = None

    def sample_axis_models(self, k: int = 64, rng: np.random.Generator | None = None) -> list:
        """``k`` axis models drawn from the refinement's covariance (for uncertainties).

        The axis points are moved to the same readable point as :attr:`axis_model`'s.
        """
        if self._posterior is None or self._posterior[2] is None:
            return []
        unpack, x, cov = self._posterior
        rng = np.random.default_rng(0) if rng is None else rng
        w, V = np.linalg.eigh((cov + cov.T) / 2)
        Lc = V * np.sqrt(np.clip(w, 0, None))
        out = []
        for _ in range(k):
            am = unpack(x + Lc @ rng.normal(size=x.size))
            _readable_points(am)
            out.append(am)
        return out

    def summary(self) -> dict:
        rev = self.axes["type"] == "revolute"
        return {"circle_rms_mm": float(self.axes["rms_mm"].max()),
                "poe_rms_mm": self.poe_rms_mm,
                "min_radius_mm": float(self.axes.loc[rev, "radius_mm"].min())
                if rev.any() else None,
                "n_sweeps": len(self.axes)}


def _readable_points(am: AxisModel) -> None:
    """Move each revolute axis point to the foot of the SMR (at q_ref) on the axis."""
    for i, t in enumerate(am.joint_types):
        if t == "revolute":
            d = am.directions[i]
            am.points[i] = am.points[i] + d * ((am.p_ref - am.points[i]) @ d)


def _common_normal(p1, d1, p2, d2, parallel_tol=np.deg2rad(1.0)):
    """Feet of the common normal of two lines, its length, the angle between the lines."""
    c = float(np.clip(d1 @ d2, -1.0, 1.0))
    angle = math.acos(c)
    w = p1 - p2
    if min(angle, math.pi - angle) < parallel_tol:
        # parallel: distance between the lines, feet at p1's projection
        foot_a = p1
        foot_b = p2 + d2 * ((p1 - p2) @ d2)
        return foot_a, foot_b, float(np.linalg.norm(foot_a - foot_b)), angle, True
    b = c
    dd, e = d1 @ w, d2 @ w
    den = 1 - b * b
    s = (b * e - dd) / den
    t = (e - b * dd) / den
    fa, fb = p1 + s * d1, p2 + t * d2
    return fa, fb, float(np.linalg.norm(fa - fb)), angle, False


def _axes_mdh(names, types, dirs, pts, p_ref, q_ref, lower, upper, hayati):
    """Measured MDH table from axis lines at q_ref (via kinematics.mdh_from_axes)."""
    from calibkit.core.kinematics import KinematicModel, mdh_from_axes

    tool = np.eye(4)
    tool[:3, 3] = p_ref
    joints, base, toolT, _ = mdh_from_axes(names, types, pts, dirs, tool, lower, upper,
                                           hayati=hayati)
    for j, qr in zip(joints, q_ref):
        if j.type == "revolute":
            j.theta -= qr
        else:
            j.d -= qr
    model = KinematicModel("measured axes", joints, base, toolT)
    return joints, model


def _mdh_table(joints) -> pd.DataFrame:
    n = len(joints)
    rows = []
    for i, j in enumerate(joints):
        next_h = i + 1 < n and joints[i + 1].hayati
        rows.append({"joint": j.name, "alpha_deg": math.degrees(j.alpha), "a_mm": j.a * 1e3,
                     "beta_deg": math.degrees(j.beta) if j.hayati else np.nan,
                     "theta_deg": math.degrees(j.theta) if j.type == "revolute" else np.nan,
                     "d_mm": (np.nan if next_h else j.d * 1e3),
                     # rows 2..n: alpha, a, beta relate two measured axes; theta, d of the
                     # joints between two axes do too; row 1's theta/d and the last row's depend
                     # on the base and tool frames.
                     "intrinsic": ("alpha a beta theta d" if 0 < i < n - 1 else
                                   "alpha a beta" if i == n - 1 and n > 1 else "")})
    return pd.DataFrame(rows).set_index("joint")


def circle_point_analysis(model, sweeps: pd.DataFrame, q_ref=None, hayati=None,
                          source: str = "sweep table") -> CirclePointResult:
    """Circle-point analysis of single-joint sweeps measured by a tracker.

    Parameters
    ----------
    model : KinematicModel
        Nominal model: joint names, types and limits (its geometry is not used).
    sweeps : pandas.DataFrame
        One sweep per joint (see :func:`split_sweeps` for the columns); every joint of the
        model must be swept for the common normals and the MDH table.
    q_ref : (n,) array_like, optional
        Reference configuration, rad / m (default: the median reading of each joint over the
        sweeps of the *other* joints).
    hayati : list of str, optional
        Rows that use Hayati's β in the measured table (default: the nominal model's).
    source : str
        Name of the data for messages.

    Returns
    -------
    CirclePointResult

    Raises
    ------
    DataError
        See :func:`split_sweeps`, :func:`fit_circle`, :func:`fit_line`; a joint not swept.
    """
    names, types = list(model.joint_names), list(model.joint_types)
    n = len(names)
    sets = split_sweeps(sweeps, names, types, source=source)
    missing = [j for j in names if j not in sets]
    if missing:
        raise DataError(f"Joint(s) {missing} were not swept.", where=source,
                        fix="sweep every joint once (plan_sweeps does).")
    if q_ref is None:
        q_ref = np.empty(n)
        for i, j in enumerate(names):
            others = [sets[k]["q"][:, i] for k in names if k != j]
            q_ref[i] = np.median(np.concatenate(others) if others else sets[j]["q"][:, i])
    q_ref = np.asarray(q_ref, float)
    fits, rows, warnings = {}, [], []
    dirs, pts = np.empty((n, 3)), np.empty((n, 3))
    stds = []
    for i, j in enumerate(names):
        s = sets[j]
        std = s["std"]
        stds.append(std)
        w = 1.0 / std if np.all(np.isfinite(std)) and np.all(std > 0) else None
        where = f"{source}, sweep {j}"
        if types[i] == "revolute":
            f = fit_circle(s["points"], s["q"][:, i], weights=w, where=where)
            dirs[i], pts[i] = f.normal, f.centre
            rows.append({"joint": j, "type": "revolute", "radius_mm": f.radius * 1e3,
                         "rms_mm": f.rms_mm, "arc_deg": f.arc_deg, "travel_mm": np.nan,
                         "direction_std_deg": f.normal_std_deg, "centre_std_mm": f.centre_std_mm,
                         "slope": f.slope})
            if f.radius < 0.05:
                warnings.append(f"sweep {j}: the SMR is only {f.radius * 1e3:.0f} mm from the "
                                "axis; its zero is measured with a short lever (mount the SMR "
                                "further off the axis for a better estimate)")
        else:
            f = fit_line(s["points"], s["q"][:, i], where=where)
            dirs[i], pts[i] = f.direction, f.point + f.direction * q_ref[i]
            rows.append({"joint": j, "type": "prismatic", "radius_mm": np.nan,
                         "rms_mm": f.rms_mm, "arc_deg": np.nan, "travel_mm": f.travel_m * 1e3,
                         "direction_std_deg": f.direction_std_deg, "centre_std_mm": np.nan,
                         "slope": f.scale})
        rows[-1].update({"n_points": len(s["q"]), "dropped": s["dropped"]})
        fits[j] = f
        if s["dropped"]:
            warnings.append(f"sweep {j}: {s['dropped']} drop-out(s) skipped")
    # SMR at q_ref: each sweep's fit at the reference reading, averaged
    p_refs = []
    for i, j in enumerate(names):
        f = fits[j]
        if isinstance(f, CircleFit):
            p_refs.append(f.point_at([q_ref[i]])[0])
        else:
            p_refs.append(f.point + f.direction * q_ref[i])
    model0 = AxisModel(names, types, dirs, pts, q_ref, np.mean(p_refs, axis=0))
    wts = []
    for i, j in enumerate(names):
        sd = sets[j]["std"]
        wts.append(1.0 / sd if np.all(np.isfinite(sd)) and np.all(sd > 0) else
                   np.full(len(sd), 1e5))
    refined, posterior = _refine_axis_model(
        model0, [(sets[j]["q"], sets[j]["points"]) for j in names], wts)
    allQ = np.vstack([sets[j]["q"] for j in names])
    allP = np.vstack([sets[j]["points"] for j in names])
    poe_rms = float(np.sqrt(np.mean(np.sum((refined.predict(allQ) - allP) ** 2, axis=1))) * 1e3)
    _readable_points(refined)
    axes = pd.DataFrame(rows).set_index("joint")
    for k, c in enumerate("xyz"):
        axes[f"d{c}"] = refined.directions[:, k]
        axes[f"p{c}"] = refined.points[:, k]
    cons = []
    for i in range(n - 1):
        fa, fb, length, ang, par = _common_normal(refined.points[i], refined.directions[i],
                                                  refined.points[i + 1],
                                                  refined.directions[i + 1])
        cons.append({"pair": f"{names[i]} → {names[i + 1]}", "angle_deg": math.degrees(ang),
                     "common_normal_mm": length * 1e3, "parallel": par,
                     "foot_a": fa.tolist(), "foot_b": fb.tolist()})
    consecutive = pd.DataFrame(cons).set_index("pair") if cons else pd.DataFrame()
    hay = list(model.hayati_joints) if hayati is None else list(hayati)
    try:
        joints, measured = _axes_mdh(names, types, refined.directions, refined.points,
                                     refined.p_ref, q_ref, model.lower, model.upper, hay)
        mdh = _mdh_table(joints)
    except ModelError as e:
        warnings.append(f"no measured MDH table: {e.what}")
        mdh, measured = pd.DataFrame(), None
    all_std = np.concatenate(stds)
    noise = float(np.nanmedian(all_std) * 1e3) if np.isfinite(all_std).any() else float("nan")
    return CirclePointResult(axes, consecutive, mdh, refined, fits, sets, poe_rms, noise,
                             measured, warnings, posterior)
