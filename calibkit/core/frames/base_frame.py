"""The robot base in the tracker frame: tracker2base from an SMR on the flange.

:func:`base_from_tracker` — the tracker measures an SMR on the flange at several robot poses;
tracker2base and the SMR offset on the flange (``smr2flange``) are estimated jointly, with the
covariance of the frame.

Shapes and units: flange poses (N, 4, 4), tracker points (N, 3), m; covariance 6×6 (right
perturbation, :mod:`calibkit.core.frames.estimate`).
"""

from __future__ import annotations

import warnings

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.core.frames.estimate import FrameEstimate, FrameWarning
from calibkit.core.frames.lie import adjoint, exp6, hat
from calibkit.core.frames.registration import _check_pairs, umeyama, unit_hint


def base_from_tracker(flange2base, p_tracker, smr2flange=None, *, sigma: float | None = None,
                      scale_tol: float = 5e-4, max_iter: int = 50) -> FrameEstimate:
    """tracker2base from an SMR on the flange measured by the tracker at several robot poses.

    Solves ``flange2base_k · s = tracker2base · p_k`` for the tracker frame and (unless given)
    the SMR's position ``s`` on the flange: a closed-form Umeyama start, alternation, then
    Gauss–Newton on all 9 unknowns. The scale of the registration is checked as in
    :func:`register_points`.

    Parameters
    ----------
    flange2base : (N, 4, 4) array
        Flange poses from the robot model at the measured joints.
    p_tracker : (N, 3) array
        SMR centre measured in the tracker frame, m.
    smr2flange : (3,) array_like, optional
        SMR position on the flange if known (a calibrated nest), m; estimated otherwise.
    sigma : float, optional
        Stated σ per axis of the points (tracker + robot accuracy), m.

    Returns
    -------
    FrameEstimate
        ``tracker2base``; ``info`` has ``smr2flange_m``, ``scale``, ``sigma_hat_m``.

    Raises
    ------
    DataError
        Fewer than 4 poses, collinear SMR positions, a unit mistake (scale far from 1), or no
        convergence.
    """
    F = np.asarray(flange2base, float)
    p = np.asarray(p_tracker, float)
    if F.ndim != 3 or F.shape[1:] != (4, 4) or p.shape != (len(F), 3):
        raise DataError(f"flange2base has shape {F.shape} and p_tracker {p.shape}; expected "
                        "(N, 4, 4) and (N, 3).", where="base_from_tracker",
                        fix="pass one flange pose and one tracker point per robot pose.")
    est_smr = smr2flange is None
    if len(F) < (4 if est_smr else 3):
        raise DataError(f"{len(F)} poses; tracker2base with the SMR offset needs at least 4 "
                        "(8 or more spread over the workspace are usual).",
                        where="base_from_tracker", fix="measure more robot poses.")
    s_off = np.zeros(3) if est_smr else np.asarray(smr2flange, float).reshape(3)
    q_base = F[:, :3, 3] + np.einsum("nij,j->ni", F[:, :3, :3], s_off)
    _check_pairs(p, q_base, "base_from_tracker")
    _, _, scale0 = umeyama(p, q_base, with_scale=True)
    hint = unit_hint(scale0, "the tracker points", "the robot's flange positions")
    if hint is not None or not (0.5 < scale0 < 2.0):
        raise DataError(f"The tracker points and the robot's flange positions differ in scale by "
                        f"a factor {scale0:.6g}: "
                        f"{hint or 'they are not in the same units, or not paired'}.",
                        where="base_from_tracker",
                        fix="convert the tracker export to metres at the reader, and check the "
                            "rows pair with the joint readings.")
    # alternation: tracker2base by Kabsch, then the SMR offset by linear least squares
    R, t, _ = umeyama(p, q_base, with_scale=False)
    if est_smr:
        A = F[:, :3, :3].reshape(-1, 3)
        for _ in range(10):
            rhs = (p @ R.T + t - F[:, :3, 3]).reshape(-1)
            s_off = np.linalg.lstsq(A, rhs, rcond=None)[0]
            q_base = F[:, :3, 3] + np.einsum("nij,j->ni", F[:, :3, :3], s_off)
            R, t, _ = umeyama(p, q_base, with_scale=False)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t

    def residual(T, s_off):
        return F[:, :3, 3] + np.einsum("nij,j->ni", F[:, :3, :3], s_off) - (p @ T[:3, :3].T
                                                                           + T[:3, 3])

    converged = False
    for _ in range(max_iter):
        r = residual(T, s_off)
        qk = p @ T[:3, :3].T + T[:3, 3]
        # r = F s + f − (exp(ξ) T p): ∂/∂ρ = −I, ∂/∂φ = [q]×, ∂/∂s = R_k
        J = np.concatenate([np.broadcast_to(-np.eye(3), (len(F), 3, 3)),
                            np.array([hat(x) for x in qk]),
                            F[:, :3, :3] if est_smr else np.zeros((len(F), 3, 0))], axis=2)
        Jm = J.reshape(-1, J.shape[2])
        dx = -np.linalg.lstsq(Jm, r.reshape(-1), rcond=None)[0]
        T = exp6(dx[:6]) @ T
        if est_smr:
            s_off = s_off + dx[6:9]
        if np.linalg.norm(dx) < 1e-12:
            converged = True
            break
    if not converged and np.linalg.norm(dx) > 1e-9:
        raise DataError("The tracker-to-base registration did not converge.",
                        where="base_from_tracker",
                        fix="check the tracker points pair with the joint readings (same order, "
                            "no drop-outs) and the poses spread over the workspace.")
    r = residual(T, s_off)
    n_unk = 9 if est_smr else 6
    dof = 3 * len(F) - n_unk
    sig_hat = float(np.sqrt(np.sum(r ** 2) / dof)) if dof > 0 else float("nan")
    sig = max(sigma or 0.0, sig_hat if np.isfinite(sig_hat) else 0.0)
    cov_left = sig ** 2 * np.linalg.pinv(Jm.T @ Jm)
    Adi = adjoint(se3.inverse(T))
    cov = Adi @ cov_left[:6, :6] @ Adi.T
    q_fit = F[:, :3, 3] + np.einsum("nij,j->ni", F[:, :3, :3], s_off)
    _, _, scale = umeyama(p, q_fit, with_scale=True)
    warn = []
    if abs(scale - 1.0) > scale_tol:
        warn.append(f"tracker2base: tracker and robot differ in scale by {(scale - 1) * 1e6:+.0f} "
                    "ppm: check the tracker's weather compensation, or the robot model (a "
                    "calibrated model absorbs the arm's thermal growth).")
    for w in warn:
        warnings.warn(w, FrameWarning, stacklevel=2)
    info = {"scale": scale, "scale_ppm": (scale - 1) * 1e6, "sigma_hat_m": sig_hat,
            "smr2flange_m": s_off, "smr_estimated": est_smr, "n_points": len(F),
            "max_residual_mm": float(np.max(np.linalg.norm(r, axis=1)) * 1e3)}
    if est_smr:
        info["smr2flange_std_m"] = np.sqrt(np.diag(cov_left[6:9, 6:9]))
    return FrameEstimate("tracker2base", T, cov, method="tracker, SMR on the flange",
                         residuals=r, warnings=warn, info=info)
