"""Circle and line fits of one sweep's SMR positions.

A revolute sweep draws a circle (:func:`fit_circle`): its plane's normal is the axis direction
(sign: positive joint motion), its centre a point on the axis, its radius the SMR's distance
from the axis, and the SMR's angle on the circle against the joint reading gives the circle's
phase. The plane comes from an SVD and an algebraic (Kasa) circle in it is the start of a
geometric least-squares fit. A prismatic sweep draws a line (:func:`fit_line`, total least
squares): the direction of translation (its position is a convention — any parallel line
describes the same joint). Stone 1987; Mooring, Roth & Driels 1991.

Shapes and units: points (m, 3) m in the tracker frame, readings (m,) rad / m, residuals
(m, 3) m; attributes named ``*_mm`` / ``*_deg`` are in those units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from calibkit.core.errors import DataError
from calibkit.steps.master.geometry import _perp_basis, _unit

#: Fewest points on one sweep for a circle (or line) fit with residuals.
MIN_CIRCLE_POINTS = 5
#: Smallest arc of a revolute sweep, deg: below this the centre and radius are ill-determined.
MIN_ARC_DEG = 10.0
#: Smallest travel of a prismatic sweep, m.
MIN_TRAVEL_M = 0.01


@dataclass
class CircleFit:
    """Least-squares circle in 3-D through the SMR positions of a revolute sweep.

    Attributes
    ----------
    normal : (3,) array
        Unit normal of the plane = axis direction, signed so that a positive joint motion
        turns the SMR positively about it (right-hand rule).
    centre : (3,) array
        Circle centre (a point on the axis), m.
    radius : float
        m.
    phase : float
        Angle of the SMR on the circle at joint reading 0, in the circle's basis
        (``basis_u``, ``basis_v``), rad.
    basis_u, basis_v : (3,) arrays
        In-plane basis (``u × v = normal``).
    residuals : (m, 3) array
        Measured − fitted position of each point (the point on the circle at its joint
        reading), m.
    radial, axial : (m,) arrays
        Distance off the circle in the plane and off the plane, m.
    angle_residuals : (m,) array
        SMR angle on the circle − (reading + phase), rad.
    slope : float
        d(angle)/d(reading) of a free linear fit (1 for a rigid joint; gear-ratio or
        encoder-scale errors show here).
    arc_deg : float
        Swept arc, deg.
    normal_std_deg, centre_std_mm : float
        1σ of the axis direction (deg) and of the centre across the axis (mm).
    """

    normal: np.ndarray
    centre: np.ndarray
    radius: float
    phase: float
    basis_u: np.ndarray
    basis_v: np.ndarray
    residuals: np.ndarray
    radial: np.ndarray
    axial: np.ndarray
    angle_residuals: np.ndarray
    slope: float
    arc_deg: float
    normal_std_deg: float
    centre_std_mm: float

    @property
    def rms_mm(self) -> float:
        """RMS distance of the points from the fitted circle (in and off plane), mm."""
        return float(np.sqrt(np.mean(self.radial ** 2 + self.axial ** 2)) * 1e3)

    def point_at(self, q) -> np.ndarray:
        """Position on the circle at joint reading(s) ``q`` (rad), (m, 3) m."""
        a = np.asarray(q, float) + self.phase
        return (self.centre + self.radius * (np.cos(a)[:, None] * self.basis_u
                                             + np.sin(a)[:, None] * self.basis_v))


def _check_points(points, q, where):
    P = np.asarray(points, float)
    qq = np.asarray(q, float).ravel()
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] != qq.shape[0]:
        raise DataError(f"Points have shape {P.shape} for {qq.shape[0]} joint readings.",
                        where=where, fix="give (m, 3) positions, one per reading.")
    bad = np.flatnonzero(~(np.isfinite(P).all(axis=1) & np.isfinite(qq)))
    if bad.size:
        raise DataError("A position or joint reading is NaN or infinite.",
                        where=f"{where}, point {bad[0]}",
                        fix="drop drop-outs (visible=False) before fitting.")
    if P.shape[0] < MIN_CIRCLE_POINTS:
        raise DataError(f"{P.shape[0]} points are too few for a fit with residuals.",
                        where=where, fix=f"measure at least {MIN_CIRCLE_POINTS} points "
                                         "(20 is usual).")
    return P, qq


def fit_circle(points, q, weights=None, where: str = "sweep") -> CircleFit:
    """Fit a circle in 3-D to a revolute sweep (plane by SVD, then geometric least squares).

    Parameters
    ----------
    points : (m, 3) array_like
        SMR positions, m (tracker frame).
    q : (m,) array_like
        Readings of the swept joint, rad.
    weights : (m,) array_like, optional
        1/σ of each point (default equal).
    where : str
        Name of the sweep for messages.

    Returns
    -------
    CircleFit

    Raises
    ------
    DataError
        Too few points, NaN, an arc below :data:`MIN_ARC_DEG`, collinear or coincident points
        (SMR on the axis), an SMR angle that does not follow the reading.
    """
    P, qq = _check_points(points, q, where)
    m = len(P)
    arc = float(np.degrees(np.ptp(qq)))
    if arc < MIN_ARC_DEG:
        raise DataError(f"The sweep covers {arc:.3g}° of joint travel; a circle needs at least "
                        f"{MIN_ARC_DEG:g}°.", where=where,
                        fix="sweep the joint further (30° or more where the tracker allows).")
    w = np.ones(m) if weights is None else np.asarray(weights, float).ravel()
    c0 = P.mean(axis=0)
    _, s, Vt = np.linalg.svd(P - c0, full_matrices=False)
    if s[0] < 1e-4 * math.sqrt(m):
        raise DataError(f"The points hardly move ({s[0] / math.sqrt(m) * 1e3:.3g} mm RMS): the "
                        "SMR sits on the joint axis.", where=where,
                        fix="mount the SMR off the axis (50 mm or more).")
    if s[1] < 1e-3 * s[0] or s[1] < 2e-6 * math.sqrt(m):
        raise DataError("The points lie on a straight line: no circle (a prismatic joint, or "
                        "the wrong column as the swept joint?).", where=where,
                        fix="check the sweep's joint; fit a prismatic sweep with fit_line.")
    n0 = Vt[2]
    e1, e2 = _perp_basis(n0)
    # algebraic (Kasa) circle in the plane as the start
    x, y = (P - c0) @ e1, (P - c0) @ e2
    A = np.column_stack([2 * x, 2 * y, np.ones(m)])
    sol = np.linalg.lstsq(A, x * x + y * y, rcond=None)[0]
    cx, cy = sol[0], sol[1]
    r0 = math.sqrt(max(sol[2] + cx * cx + cy * cy, 1e-12))
    start = np.array([0.0, 0.0, cx, cy, 0.0, r0])

    def unpack(p):
        nrm = _unit(n0 + p[0] * e1 + p[1] * e2)
        ctr = c0 + p[2] * e1 + p[3] * e2 + p[4] * n0
        return nrm, ctr, p[5]

    def resid(p):
        nrm, ctr, r = unpack(p)
        d = P - ctr
        ax = d @ nrm
        inplane = d - np.outer(ax, nrm)
        rad = np.linalg.norm(inplane, axis=1) - r
        return np.concatenate([rad * w, ax * w])

    fit = least_squares(resid, start, method="lm", x_scale="jac")
    nrm, ctr, r = unpack(fit.x)
    r = abs(r)
    u, v = _perp_basis(nrm)
    d = P - ctr
    ang = np.unwrap(np.arctan2(d @ v, d @ u))
    slope = float(np.polyfit(qq, ang, 1)[0])
    if slope < 0:
        nrm, v = -nrm, -v
        ang = np.unwrap(np.arctan2(d @ v, d @ u))
        slope = -slope
    if abs(slope - 1.0) > 0.05:
        raise DataError(f"The SMR turns {slope:.3g}° per degree of the joint reading: this is "
                        "not a sweep of this joint alone.", where=where,
                        fix="check that the sweep column names the joint that moved.")
    phase = float(np.mean(ang - qq))
    phase = (phase + np.pi) % (2 * np.pi) - np.pi
    ang_res = ang - qq - phase
    ang_res = (ang_res + np.pi) % (2 * np.pi) - np.pi
    ax = d @ nrm
    rad = np.linalg.norm(d - np.outer(ax, nrm), axis=1) - r
    fitted = ctr + r * (np.cos(qq + phase)[:, None] * u + np.sin(qq + phase)[:, None] * v)
    # uncertainty from the Jacobian, σ from the residuals
    dof = max(2 * m - 6, 1)
    s2 = float(np.sum(fit.fun ** 2) / dof)
    try:
        cov = np.linalg.inv(fit.jac.T @ fit.jac) * s2
        n_std = math.degrees(math.sqrt(max(cov[0, 0] + cov[1, 1], 0.0) / 2))
        c_std = math.sqrt(max(cov[2, 2] + cov[3, 3], 0.0) / 2) * 1e3
    except np.linalg.LinAlgError:
        n_std = c_std = float("nan")
    return CircleFit(nrm, ctr, float(r), phase, u, v, P - fitted, rad, ax, ang_res, slope, arc,
                     n_std, c_std)


@dataclass
class LineFit:
    """Least-squares line through the SMR positions of a prismatic sweep.

    Attributes
    ----------
    direction : (3,) array
        Unit direction of translation (sign: positive joint motion).
    point : (3,) array
        Point on the line at joint reading 0, m (the line through the SMR; the position of a
        prismatic axis is a convention).
    residuals : (m, 3) array
        Measured − fitted (the point on the line at the reading), m.
    scale : float
        SMR travel per unit of reading (1 for a correct encoder scale).
    travel_m : float
    direction_std_deg : float
    """

    direction: np.ndarray
    point: np.ndarray
    residuals: np.ndarray
    scale: float
    travel_m: float
    direction_std_deg: float

    @property
    def rms_mm(self) -> float:
        """RMS distance of the points from the line, mm."""
        d = self.residuals - np.outer(self.residuals @ self.direction, self.direction)
        return float(np.sqrt(np.mean(np.sum(d * d, axis=1))) * 1e3)


def fit_line(points, q, where: str = "sweep") -> LineFit:
    """Fit the line of translation of a prismatic sweep (total least squares).

    Parameters
    ----------
    points : (m, 3) array_like
        SMR positions, m.
    q : (m,) array_like
        Readings of the prismatic joint, m.
    where : str

    Returns
    -------
    LineFit

    Raises
    ------
    DataError
        Too few points, NaN, travel below 10 mm, a travel that does not follow the reading.
    """
    P, qq = _check_points(points, q, where)
    travel = float(np.ptp(qq))
    if travel < MIN_TRAVEL_M:
        raise DataError(f"The sweep covers {travel * 1e3:.3g} mm of travel; a line needs at "
                        f"least {MIN_TRAVEL_M * 1e3:g} mm.", where=where,
                        fix="move the prismatic joint further.")
    c = P.mean(axis=0)
    _, s, Vt = np.linalg.svd(P - c, full_matrices=False)
    u = Vt[0]
    t = (P - c) @ u
    k = float(np.polyfit(qq, t, 1)[0])
    if k < 0:
        u, t, k = -u, -t, -k
    if abs(k - 1.0) > 0.05:
        raise DataError(f"The SMR moves {k:.3g} m per m of the joint reading: this is not a "
                        "sweep of this joint alone.", where=where,
                        fix="check that the sweep column names the joint that moved.")
    q_mean = qq.mean()
    point = c - u * q_mean  # line point at reading 0, travel 1:1 with the reading
    fitted = point + np.outer(qq, u)
    m = len(P)
    perp = (P - c) - np.outer(t, u)
    s2 = float(np.sum(perp ** 2) / max(2 * m - 4, 1))
    std = math.degrees(math.sqrt(s2 / max(np.sum(t ** 2), 1e-30)))
    return LineFit(u, point, P - fitted, k, travel, std)
