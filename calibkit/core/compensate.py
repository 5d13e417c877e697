"""Offline compensation: what to send a controller that runs the nominal model.

Abderrahim, Khamis, Garrido & Moreno, "Accuracy and calibration issues of industrial
manipulators" (2006), §4.4: for a desired Cartesian target, solve the inverse kinematics on the
*calibrated* model (the real robot), then run the *nominal* forward kinematics on that joint
solution. Sent to a controller that inverts the nominal model, the compensated target makes the
controller command exactly that joint solution, so the real robot lands on the desired pose.

The inverse kinematics is a damped Gauss–Newton on calibkit's analytic joint Jacobian, batched
over targets and seeded by the caller (the controller's own configuration: same branch).
"""

from __future__ import annotations

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import CalibkitError
from calibkit.core.kinematics import KinematicModel


def inverse_kinematics(model: KinematicModel, tool2base: np.ndarray, q_seed: np.ndarray,
                       params=None, deflection=None, position_only: bool = False,
                       tol: float = 1e-14, max_iter: int = 100, damping: float = 1e-6):
    """Joint positions that put the model's tool at ``tool2base``.

    Parameters
    ----------
    model : KinematicModel
    tool2base : (N, 4, 4) array
        Desired tool poses.
    q_seed : (N, n) array
        Starting joints (choose the configuration branch), rad / m.
    params : (P,) array, optional
        Model parameters (default nominal).
    deflection : callable(q) -> (N, n) array, optional
        Joint deflection added before the kinematics (compliance under gravity): the robot's
        joints really sit at ``q + deflection(q)``.
    position_only : bool
        Match the position only (3 rows), for redundant or 5-DoF cases.
    tol : float
        Stop when the squared step norm falls below this.

    Returns
    -------
    q : (N, n) array
    converged : (N,) bool array (position error < 1 µm and rotation < 1 µrad)
    """
    T_des = np.asarray(tool2base, float).reshape(-1, 4, 4)
    q = np.array(q_seed, dtype=float).reshape(T_des.shape[0], -1)
    rows = slice(0, 3) if position_only else slice(0, 6)
    n = model.n_joints

    def error(qq):
        qe = qq if deflection is None else qq + deflection(qq)
        return qe, se3.pose_error(T_des, model.fk(qe, params))[:, rows]

    qe, e = error(q)
    cost = np.sum(e ** 2, axis=1)
    lam = np.full(q.shape[0], damping)  # per-target Levenberg–Marquardt damping
    for _ in range(max_iter):
        J = model.joint_jacobian(qe, params)[:, rows, :]  # (N, 3|6, n)
        JtJ = np.einsum("nri,nrj->nij", J, J)
        g = np.einsum("nri,nr->ni", J, e)
        A = JtJ + lam[:, None, None] * (np.eye(n) + np.eye(n) * JtJ)
        step = np.linalg.solve(A, g[..., None])[..., 0]
        q_try = q + step
        qe_try, e_try = error(q_try)
        cost_try = np.sum(e_try ** 2, axis=1)
        better = cost_try <= cost
        q[better], qe[better], e[better], cost[better] = (q_try[better], qe_try[better],
                                                          e_try[better], cost_try[better])
        lam = np.where(better, np.maximum(lam / 10, 1e-12), lam * 10)
        if np.max(np.sum(step[better] ** 2, axis=1), initial=0.0) < tol and np.all(better):
            break
    qe = q if deflection is None else q + deflection(q)
    err = se3.pose_error(T_des, model.fk(qe, params))
    ok = np.linalg.norm(err[:, :3], axis=1) < 1e-6
    if not position_only:
        ok &= np.linalg.norm(err[:, 3:], axis=1) < 1e-6
    return q, ok


def compensate_targets(result, tool2base_desired: np.ndarray, q_seed: np.ndarray,
                       position_only: bool = False, strict: bool = True) -> dict:
    """Compensated Cartesian targets for a controller running the nominal model.

    Parameters
    ----------
    result : calibkit.core.identification.IdentificationResult
        The identification (calibrated model, compliance, nominal model).
    tool2base_desired : (N, 4, 4) array
        Where the tool should really be (base frame of the identification).
    q_seed : (N, n) array
        Joint seeds, e.g. the nominal inverse kinematics of the desired targets.
    strict : bool
        Raise when a target cannot be reached exactly by the calibrated robot (e.g. at the
        edge of reach, where the real arm is shorter than the nominal one); False returns
        them flagged in ``converged``.

    Returns
    -------
    dict
        ``targets`` (N, 4, 4): poses to send (nominal FK of the joint solution);
        ``q`` (N, n): the joint solution (what the controller will command);
        ``correction_mm`` (N,): how far each target was moved; ``converged`` (N,) bool.

    Raises
    ------
    CalibkitError
        When the inverse kinematics does not converge for some target (out of reach).
    """
    from calibkit.core.identification import gravity_torques

    deflection = None
    if result.compliance is not None:
        def deflection(q):
            return result.compliance * gravity_torques(result.nominal, q, result.payload_kg,
                                                       result.payload_com)
    q, ok = inverse_kinematics(result.model, tool2base_desired, q_seed, deflection=deflection,
                               position_only=position_only)
    if strict and not ok.all():
        bad = np.flatnonzero(~ok)
        raise CalibkitError(f"Inverse kinematics did not converge for {bad.size} targets "
                            f"(indices {bad[:10].tolist()}).", where="compensate_targets",
                            fix="Check the targets are reachable and the seeds are on the "
                            "intended configuration branch.")
    sent = result.nominal.fk(q)
    corr = np.linalg.norm(sent[:, :3, 3] - np.asarray(tool2base_desired)[:, :3, 3], axis=1)
    return {"targets": sent, "q": q, "correction_mm": corr * 1e3, "converged": ok}
