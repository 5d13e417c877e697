"""Speed-dependent settling: a documented virtual-cell scenario for stabilisation and overshoot.

Each joint i is the sim's joint spring (stiffness k_i of the true robot) carrying the joint-space
inertia M_ii(q) of the true model with its payload (pinocchio CRBA), with damping ratio ζ
(default 0.05, a typical structural damping; an assumption). The motor follows a synchronous
trapezoidal profile of speed ``s·v_rated`` and acceleration ``s²·a_rated`` (a speed override
scales time); the link deflection e = q_link − q_motor obeys ``ë + 2ζω ė + ω² e = −ü_motor``,
``ω = √(k/M_ii)``, solved in closed form (sum of step responses). The link angles are the
settled true angles of the virtual cell (offsets, backlash, gravity) plus the dynamic part, and
the tracker measures them at ``rate_hz`` (:func:`settling_record`). Joints are uncoupled (the
off-diagonal inertia is ignored): a simplification.

Units: time s, joint angles rad, tracker points m in the tracker frame, frequencies Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calibkit.core.errors import CalibkitError
from calibkit.core.iso9283.conditions import RATED_JOINT_ACCEL, RATED_JOINT_SPEED


@dataclass(frozen=True)
class SettlingModel:
    """Parameters of the virtual-cell settling scenario (see the module docstring).

    Attributes
    ----------
    damping_ratio : float
        ζ of every joint's elastic mode (assumption).
    rate_hz : float
        Tracker sampling rate of the time series, Hz.
    before_s, after_s : float
        Recorded time before and after the motor reaches the target, s.
    """

    damping_ratio: float = 0.05
    rate_hz: float = 1000.0
    before_s: float = 0.3
    after_s: float = 1.0


def _trapezoid(D, v, a):
    """Switch times and accelerations of a trapezoidal profile of distance D (>0)."""
    if D > v * v / a:
        t1 = v / a
        T = D / v + t1
        return T, [(0.0, a), (t1, -a), (T - t1, -a), (T, a)]
    t1 = math.sqrt(D / a)
    return 2 * t1, [(0.0, a), (t1, -2 * a), (2 * t1, a)]


def _profile(t, D, switches):
    """Position along the profile at times t (piecewise quadratic from the switches)."""
    s = np.zeros_like(t)
    for tk, ak in switches:
        tau = np.clip(t - tk, 0.0, None)
        s += 0.5 * ak * tau ** 2
    return np.clip(s, 0.0, D)


def _step_response(tau, w, z):
    """Deflection response to a unit step of motor acceleration (input −1), at tau ≥ 0."""
    wd = w * math.sqrt(1 - z * z)
    tau = np.clip(tau, 0.0, None)
    env = np.exp(-z * w * tau)
    return -(1.0 - env * (np.cos(wd * tau) + z * w / wd * np.sin(wd * tau))) / w ** 2


def _joint_inertia(robot, q) -> np.ndarray:
    import pinocchio as pin

    m = robot.model
    qp = pin.neutral(m)
    idx_q = [m.joints[m.getJointId(nm)].idx_q for nm in robot.joint_names]
    idx_v = [m.joints[m.getJointId(nm)].idx_v for nm in robot.joint_names]
    qp[idx_q] = q
    M = pin.crba(m, m.createData(), qp)
    return np.diag(M)[idx_v]


def settling_record(vcell, q_from, q_to, speed_fraction: float = 1.0,
                    rated_speed: float = RATED_JOINT_SPEED, rated_accel: float = RATED_JOINT_ACCEL,
                    model: SettlingModel = SettlingModel()) -> dict:
    """A tracker time series of a joint move ending at ``q_to`` (virtual-cell scenario).

    The robot is moved to ``q_from`` (and measured there, as any pose), then to ``q_to`` at
    ``speed_fraction`` of the rated speed; the tracker samples the SMR from ``before_s`` before
    the motor reaches the target to ``after_s`` after. See the module docstring for the model.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    q_from, q_to : (n,) array_like
        Joint commands (readings), rad / m.
    speed_fraction : float
        Fraction of rated speed (acceleration scales with its square).
    rated_speed, rated_accel : float
        rad/s, rad/s².
    model : SettlingModel

    Returns
    -------
    dict
        ``t`` (M,) s from the start of the move, ``points`` (M, 3) SMR in the tracker frame, m
        (NaN on drop-outs), ``t_attained`` (s, the motor reaches the target — the controller's
        "in position"), ``natural_hz`` (n,) of the joints, ``peak_accel`` (n,) rad/s².
    """
    if not 0 < speed_fraction <= 1.5:
        raise CalibkitError(f"speed_fraction {speed_fraction!r} is not in (0, 1.5].",
                            where="settling_record", fix="Give a fraction of rated speed.")
    robot, tracker = vcell.robot, vcell.tracker
    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    vcell.measure_poses(q_from[None], unidirectional=False)
    dq = q_to - q_from
    D = float(np.max(np.abs(dq)))
    if D < 1e-9:
        raise CalibkitError("q_from and q_to are the same: no move to settle from.",
                            where="settling_record")
    v, a = rated_speed * speed_fraction, rated_accel * speed_fraction ** 2
    T_move, switches = _trapezoid(D, v, a)
    vcell.wait(T_move)
    q_static = robot.move_to(q_to)  # the settled truth (offsets, backlash, gravity)
    k = np.asarray(robot.stiffness, float)
    w = np.sqrt(k / np.maximum(_joint_inertia(robot, q_static), 1e-9))
    z = float(model.damping_ratio)
    t = np.arange(max(0.0, T_move - model.before_s), T_move + model.after_s, 1.0 / model.rate_hz)
    share = dq / D
    s = _profile(t, D, switches)
    u_dev = (s - D)[:, None] * share  # motor position minus its target, (M, n)
    e = np.zeros_like(u_dev)
    for tk, ak in switches:
        mask = t >= tk
        for j in range(len(w)):
            e[mask, j] += share[j] * ak * _step_response(t[mask] - tk, w[j], z)
    q_t = q_static + u_dev + e
    pts = np.full((len(t), 3), np.nan)
    for i, qi in enumerate(q_t):
        tool2base, origins = robot.true_frames(qi)
        m = tracker.measure(tool2base @ tracker.target2tool, origins, vcell.joint_names)
        pts[i] = m.position
    vcell.wait(model.after_s)
    return {"t": t, "points": pts, "t_attained": float(T_move), "natural_hz": w / (2 * np.pi),
            "peak_accel": np.abs(share) * a, "move_s": float(T_move)}
