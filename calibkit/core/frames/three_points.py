"""The 3-point method for user / work-object frames.

:func:`frame_from_3_points` — origin, a point on +X, a point in the +XY plane, as taught on the
shop floor for user / work-object frames and for a base frame touched with a calibrated TCP;
the points' uncertainty is carried into the frame's covariance. :func:`frame_from_points_touched`
takes the three points as one (3, 3) array.

Units: points m (base frame); covariance 6×6 (right perturbation).
"""

from __future__ import annotations

import warnings

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.core.frames.estimate import FrameEstimate, FrameWarning
from calibkit.core.frames.lie import log6


def _frame_axes(o, x, y):
    ex = x - o
    ex = ex / np.linalg.norm(ex)
    ez = np.cross(ex, y - o)
    ez = ez / np.linalg.norm(ez)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([ex, np.cross(ez, ex), ez])
    T[:3, 3] = o
    return T


def frame_from_3_points(origin, x_point, xy_point, name: str = "wobj2base", *,
                        point_sigma: float | None = None, up=None,
                        ortho_tol_deg: float | None = None, min_distance: float = 0.02,
                        min_angle_deg: float = 10.0, point_cov=None) -> FrameEstimate:
    """The 3-point (user / work-object) frame: origin, a point on +X, a point in the +XY plane.

    X points from ``origin`` to ``x_point``; Z is normal to the plane of the three points, on the
    side that makes ``xy_point`` have positive y; Y = Z × X.

    Parameters
    ----------
    origin, x_point, xy_point : (3,) array_like
        The touched points in the parent frame (e.g. base), m.
    name : str
        ``child2parent``, e.g. ``"wobj2base"`` or ``"world2base"``.
    point_sigma : float, optional
        σ per axis of each touched point, m (touch accuracy ⊕ robot accuracy); gives the covariance.
    up : (3,) array_like, optional
        A direction in the parent frame that the frame's +Z must point to (e.g. the base's +Z for
        a fixture on a table). A frame whose Z comes out the other way is refused as left-handed
        with respect to what was intended (X and Y points swapped).
    ortho_tol_deg : float, optional
        When the third point is meant to lie on the +Y *axis* (marks at right angles), the angle
        between OX and OY must be 90° within this tolerance, else a warning (not square, or a
        mark touched wrongly).
    min_distance : float
        Shortest acceptable distance of the X and XY points from the origin, m.
    min_angle_deg : float
        Smallest acceptable angle between OX and O-XY (collinear points give no plane).
    point_cov : (9, 9) array_like, optional
        Full covariance of the 9 coordinates (instead of ``point_sigma``), m².

    Returns
    -------
    FrameEstimate
        ``info``: ``angle_xy_deg`` (angle between OX and O-XY), ``non_orthogonality_deg``,
        ``distances_mm``.

    Raises
    ------
    DataError
        Non-finite points, points too close together, collinear points, or a left-handed result
        with respect to ``up``.
    """
    pts = [np.asarray(v, float).reshape(3) for v in (origin, x_point, xy_point)]
    where = f"frame_from_3_points({name})"
    if not all(np.all(np.isfinite(v)) for v in pts):
        raise DataError("A point of the 3-point frame is not finite.", where=where,
                        fix="touch the three points again.")
    o, x, y = pts
    dx, dy = np.linalg.norm(x - o), np.linalg.norm(y - o)
    for label, d in (("+X", dx), ("XY-plane", dy)):
        if d < min_distance:
            raise DataError(f"The {label} point is only {d * 1e3:.2f} mm from the origin.",
                            where=where, fix=f"touch points at least {min_distance * 1e3:.0f} mm "
                            "apart (further apart gives a more accurate frame).")
    ang = float(np.degrees(np.arccos(np.clip((x - o) @ (y - o) / (dx * dy), -1, 1))))
    if min(ang, 180 - ang) < min_angle_deg:
        raise DataError(f"The three points are (nearly) collinear: the XY point is {ang:.2f}° from "
                        "the X axis, so the plane (and Z) is undetermined.", where=where,
                        fix="touch the third point well off the X line (ideally on the +Y axis).")
    T = _frame_axes(o, x, y)
    warn = []
    if up is not None:
        u = np.asarray(up, float).reshape(3)
        if T[:3, 2] @ u < 0:
            raise DataError("These three points give a frame whose +Z points away from the 'up' "
                            "direction: it is left-handed with respect to the intended frame "
                            "(the X and XY points are probably swapped).", where=where,
                            fix="touch the origin, then a point on +X, then a point on the +Y "
                                "side, as seen from above (or pass up=None).")
    non_ortho = ang - 90.0
    if ortho_tol_deg is not None and abs(non_ortho) > ortho_tol_deg:
        warn.append(f"{name}: the Y point is {ang:.3f}° from the X axis, {non_ortho:+.3f}° off "
                    f"square (tolerance {ortho_tol_deg}°): the marks are not at right angles, or "
                    "one was touched wrongly; the frame uses the plane, X exactly.")
    if point_cov is not None:
        C = np.asarray(point_cov, float)
    elif point_sigma is not None:
        C = float(point_sigma) ** 2 * np.eye(9)
    else:
        C = np.zeros((9, 9))
    J = np.zeros((6, 9))
    v0 = np.concatenate(pts)
    Tinv = se3.inverse(T)
    h = 1e-7
    for k in range(9):
        v = v0.copy()
        v[k] += h
        Tp = _frame_axes(v[:3], v[3:6], v[6:])
        v[k] -= 2 * h
        Tm = _frame_axes(v[:3], v[3:6], v[6:])
        J[:, k] = (log6(Tinv @ Tp) - log6(Tinv @ Tm)) / (2 * h)
    for w in warn:
        warnings.warn(w, FrameWarning, stacklevel=2)
    return FrameEstimate(name, T, J @ C @ J.T, method="3-point (origin, +X, +XY plane)",
                         residuals=None, warnings=warn,
                         info={"angle_xy_deg": ang, "non_orthogonality_deg": non_ortho,
                               "distances_mm": [dx * 1e3, dy * 1e3],
                               "point_sigma_m": point_sigma})


def frame_from_points_touched(points, name: str = "wobj2base", **kwargs) -> FrameEstimate:
    """:func:`frame_from_3_points` from a (3, 3) array of touched points (origin, +X, +XY)."""
    P = np.asarray(points, float)
    if P.shape != (3, 3):
        raise DataError(f"The 3-point method needs exactly 3 points, got shape {P.shape}.",
                        where=f"frame_from_points_touched({name})",
                        fix="touch the origin, a point on +X and a point in the +XY plane.")
    return frame_from_3_points(P[0], P[1], P[2], name, **kwargs)
