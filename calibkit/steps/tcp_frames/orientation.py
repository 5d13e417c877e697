"""TCP orientation: the ABB-style XYZ+Z and XYZ+X+Z methods, or a direct 6-DoF target measurement.

:func:`tcp_orientation`: jog, without reorienting, from the reference point to "elongator"
points that put the fixed point on the tool's desired +Z / +X axis; the covariance follows from
the jog accuracy. :func:`tcp_from_6dof`: a 6-DoF target (a tracker's T-Probe / T-Mac) on the
tool gives the whole ``tcp2flange`` per pose, averaged on SE(3), with the tracker frame's own
uncertainty carried into the covariance.

Shapes and units: flange poses (4, 4) or (N, 4, 4), m; rotation covariance (3, 3) rad² (right
perturbation, TCP-frame axes).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.core.frames import FrameEstimate, adjoint, check_frame, log6
from calibkit.steps.tcp_frames.position import TcpResult, TcpWarning


@dataclass
class OrientationResult:
    """Orientation of the TCP frame in the flange frame.

    Attributes
    ----------
    R : (3, 3) array
        Rotation of tcp2flange.
    cov : (3, 3) array
        Covariance of its right perturbation (rad², TCP-frame axes).
    method : str
        ``"xyz+z"``, ``"xyz+x+z"``, ``"6dof"`` or ``"cad"``.
    warnings : list of str
    info : dict
        ``non_orthogonality_deg``, ``reorientation_deg`` (orientation change between the
        reference and the elongator poses), distances.
    """

    R: np.ndarray
    cov: np.ndarray
    method: str
    warnings: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def rpy_deg(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R
        return np.degrees(se3.xyz_rpy_from_matrix(T)[1])

    @property
    def std_deg(self) -> float:
        return float(np.degrees(np.sqrt(max(np.trace(self.cov), 0.0))))


def _orient_from_points(pr, pz, px, Rf):
    z = pr - pz
    z = z / np.linalg.norm(z)
    if px is None:
        x = Rf[:, 0] - (Rf[:, 0] @ z) * z  # XYZ+Z: x follows the flange's x
        if np.linalg.norm(x) < 0.1:
            x = Rf[:, 1] - (Rf[:, 1] @ z) * z
    else:
        x = pr - px
        x = x / np.linalg.norm(x)
        x = x - (x @ z) * z
    x = x / np.linalg.norm(x)
    Rb = np.column_stack([x, np.cross(z, x), z])  # TCP axes in base
    return Rf.T @ Rb


def tcp_orientation(tcp: TcpResult | np.ndarray, flange_ref, flange_z, flange_x=None, *,
                    jog_sigma: float | None = None, ortho_tol_deg: float = 1.0,
                    max_reorientation_deg: float = 0.5, min_distance: float = 0.05):
    """TCP orientation by the XYZ+Z or XYZ+X+Z method.

    From the reference pose (the TCP on the fixed point), the robot is jogged *without
    reorienting* to an elongator pose where the fixed point lies on the desired **+Z** axis of the
    tool (so the tool moved along −Z), and for XYZ+X+Z to one where it lies on the desired **+X**
    axis. In base, ``z = unit(p_ref − p_z)``, ``x = unit(p_ref − p_x)`` made orthogonal to z, and
    ``y = z × x``; with XYZ+Z only, x is the flange's x projected orthogonal to z.

    Parameters
    ----------
    tcp : TcpResult or (3,) array_like
        The TCP position in the flange frame (m).
    flange_ref, flange_z, flange_x : (4, 4) array_like
        Flange poses (model FK of the readings) at the reference and elongator points.
    jog_sigma : float, optional
        Jog accuracy σ per axis at each point, m (default: the TCP fit's σ̂): gives the covariance.
    ortho_tol_deg : float
        Warn when the jogged X and Z directions are further than this from 90°.
    max_reorientation_deg : float
        Refuse when the flange orientation changed more than this between the poses.
    min_distance : float
        Refuse elongator points closer than this to the reference, m (100–200 mm is usual).

    Returns
    -------
    OrientationResult

    Raises
    ------
    DataError
        The tool was reoriented between the poses, or an elongator point is too close.
    """
    t = tcp.xyz if isinstance(tcp, TcpResult) else np.asarray(tcp, float).reshape(3)
    if jog_sigma is None:
        jog_sigma = tcp.sigma if isinstance(tcp, TcpResult) else 0.0
    Fs = {"reference": np.asarray(flange_ref, float), "elongator Z": np.asarray(flange_z, float)}
    if flange_x is not None:
        Fs["elongator X"] = np.asarray(flange_x, float)
    for nm, T in Fs.items():
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise DataError(f"The {nm} flange pose is not a finite 4x4 matrix.",
                            where="tcp_orientation", fix="pass model.fk(q)[0] of its readings.")
    Rf = Fs["reference"][:3, :3]
    reo = {}
    for nm, T in Fs.items():
        ang = float(np.degrees(np.linalg.norm(Rotation.from_matrix(Rf.T @ T[:3, :3]).as_rotvec())))
        reo[nm] = ang
        if ang > max_reorientation_deg:
            raise DataError(f"The tool was reoriented by {ang:.2f}° between the reference and the "
                            f"{nm} pose.", where="tcp_orientation",
                            fix="jog linearly (base or tool frame) without rotating, from the "
                                "reference point to the elongator point.")
    p = {nm: T[:3, :3] @ t + T[:3, 3] for nm, T in Fs.items()}
    dists = {nm: float(np.linalg.norm(p["reference"] - v)) for nm, v in p.items()
             if nm != "reference"}
    for nm, d in dists.items():
        if d < min_distance:
            raise DataError(f"The {nm} point is only {d * 1e3:.1f} mm from the reference point.",
                            where="tcp_orientation", fix=f"jog at least {min_distance * 1e3:.0f} "
                            "mm along the axis (the angle error is jog error / distance).")
    px = p.get("elongator X")
    R = _orient_from_points(p["reference"], p["elongator Z"], px, Rf)
    warn, info = [], {"reorientation_deg": reo, "distances_mm": {k: v * 1e3 for k, v in
                                                                 dists.items()}}
    if px is not None:
        zb = p["reference"] - p["elongator Z"]
        xb = p["reference"] - px
        ang = float(np.degrees(np.arccos(np.clip(zb @ xb / np.linalg.norm(zb) / np.linalg.norm(xb),
                                                 -1, 1))))
        info["non_orthogonality_deg"] = ang - 90.0
        if abs(ang - 90.0) > ortho_tol_deg:
            warn.append(f"The jogged X and Z directions are {ang:.2f}° apart, {ang - 90:+.2f}° "
                        f"off square (tolerance {ortho_tol_deg}°): Z is kept and X is squared to "
                        "it; check the elongator X point.")
    # covariance: numerical Jacobian of the orientation w.r.t. the three jogged points
    keys = list(p)
    v0 = np.concatenate([p[k] for k in keys])
    J = np.zeros((3, v0.size))
    h = 1e-7

    def orient(v):
        pts = {k: v[3 * i: 3 * i + 3] for i, k in enumerate(keys)}
        return _orient_from_points(pts["reference"], pts["elongator Z"], pts.get("elongator X"), Rf)

    for k in range(v0.size):
        vp, vm = v0.copy(), v0.copy()
        vp[k] += h
        vm[k] -= h
        J[:, k] = (Rotation.from_matrix(R.T @ orient(vp)).as_rotvec()
                   - Rotation.from_matrix(R.T @ orient(vm)).as_rotvec()) / (2 * h)
    cov = jog_sigma ** 2 * J @ J.T
    for msg in warn:
        warnings.warn(msg, TcpWarning, stacklevel=2)
    method = "xyz+x+z" if px is not None else "xyz+z"
    info["jog_sigma_m"] = jog_sigma
    return OrientationResult(R, cov, method, warn, info)


def tcp_from_6dof(flange2base, target2tracker, tracker2base, target2tcp=None, *,
                  tracker2base_cov=None):
    """TCP pose from a 6-DoF target (e.g. a tracker's T-Probe/T-Mac) on the tool.

    Each pose gives ``tcp2flange_k = flange2base_k⁻¹ · tracker2base · target2tracker_k ·
    target2tcp⁻¹``; the estimate is their mean on SE(3) and its covariance the scatter over the
    number of poses (plus the tracker frame's own uncertainty, if given).

    Parameters
    ----------
    flange2base : (N, 4, 4) array_like
        Flange poses from the robot model.
    target2tracker : (N, 4, 4) array_like
        Measured target poses in the tracker frame.
    tracker2base : (4, 4) array_like or FrameEstimate
        The tracker frame (e.g. from :func:`calibkit.core.frames.base_from_tracker`).
    target2tcp : (4, 4) array_like, optional
        The target's pose on the tool relative to the TCP (the probe adapter's calibration);
        default identity (target frame = TCP frame).
    tracker2base_cov : (6, 6) array_like, optional
        Covariance of tracker2base (taken from the FrameEstimate when one is given).

    Returns
    -------
    FrameEstimate
        ``tcp2flange`` with covariance; ``info``: ``scatter_mm``, ``scatter_deg`` (RMS of the
        per-pose estimates about the mean) and ``n_poses``.
    """
    if isinstance(tracker2base, FrameEstimate):
        tracker2base_cov = tracker2base.cov if tracker2base_cov is None else tracker2base_cov
        tracker2base = tracker2base.T
    F = np.asarray(flange2base, float).reshape(-1, 4, 4)
    M = np.asarray(target2tracker, float).reshape(-1, 4, 4)
    if len(F) != len(M) or len(F) < 2:
        raise DataError(f"{len(F)} flange poses and {len(M)} target poses; need at least 2 "
                        "pairs.", where="tcp_from_6dof", fix="measure the target at 3+ poses.")
    ok = np.all(np.isfinite(M.reshape(len(M), -1)), axis=1)
    if not ok.all():
        raise DataError(f"Target poses {np.flatnonzero(~ok).tolist()} are not finite "
                        "(drop-outs).", where="tcp_from_6dof", fix="remove those poses.")
    G = np.eye(4) if target2tcp is None else check_frame(target2tcp, "target2tcp")
    B = np.asarray(tracker2base, float)
    X = se3.inverse(F) @ B @ M @ se3.inverse(G)
    rot = Rotation.from_matrix(X[:, :3, :3]).mean()
    T = np.eye(4)
    T[:3, :3] = rot.as_matrix()
    T[:3, 3] = X[:, :3, 3].mean(axis=0)
    xi = np.array([log6(se3.inverse(T) @ x) for x in X])
    n = len(X)
    cov = np.cov(xi.T, ddof=1) / n if n > 1 else np.zeros((6, 6))
    if tracker2base_cov is not None:
        # B·exp(ξ)·Y = B·Y·exp(Ad(Y⁻¹) ξ), Y = tcp2tracker: a tracker-frame error moves every
        # per-pose estimate by Ad(tracker2tcp_k) ξ; the mean by their average
        A = np.mean([adjoint(se3.inverse(M[k] @ se3.inverse(G))) for k in range(n)], axis=0)
        cov = cov + A @ np.asarray(tracker2base_cov, float) @ A.T
    info = {"scatter_mm": float(np.sqrt(np.mean(np.sum(xi[:, :3] ** 2, axis=1))) * 1e3),
            "scatter_deg": float(np.degrees(np.sqrt(np.mean(np.sum(xi[:, 3:] ** 2, axis=1))))),
            "n_poses": n}
    return FrameEstimate("tcp2flange", T, cov, method="6-DoF target", residuals=None, info=info)
