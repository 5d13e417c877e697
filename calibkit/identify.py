"""Kinematic identification: Levenberg–Marquardt on the analytic identification Jacobian.

The unknowns are the model parameters of the chosen level, the instrument frame
(``instrument2base``, 6 DoF, started from a closed-form Kabsch registration) and the target
points' offsets on the tool (3 per point). Measurement residuals are, per pose and point::

    e = tool2base(q) · target_k  −  instrument2base · p_measured        (m, base frame)

weighted by the instrument's stated standard deviation. Parameters that these poses cannot
tell apart are removed first (:func:`calibkit.observability.identifiable_subset`), with a
reason each. scipy's ``least_squares`` does the iterations (MINPACK LM, or trust-region with a
robust loss); calibkit supplies the residual and the analytic Jacobian.

Levels
------
``frames``   instrument frame + target offsets only (registration; the nominal model's accuracy)
``offsets``  + joint zero offsets (θ of revolute joints, d of prismatic ones)
``full``     + every MDH / Hayati parameter
``full+compliance`` + one compliance per joint: the joint deflects by c_i · τ_i, τ the gravity
             torque of the arm and the declared payload (pinocchio RNEA on the nominal model)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from calibkit import observability, se3
from calibkit.errors import CalibkitError, DataError
from calibkit.kinematics import KinematicModel, _cross, delta_transform
from calibkit.measurements import MeasurementSet
from calibkit.threads import small_problem

LEVELS = ("frames", "offsets", "full", "full+compliance")
INSTRUMENT_PARAMS = tuple(f"instrument.{p}" for p in ("x", "y", "z", "rx", "ry", "rz"))
TARGET_ROTATION_PARAMS = ("target_frame.rx", "target_frame.ry", "target_frame.rz")
DEFAULT_POINT_STD = 1e-4  # m, used when the data states none (mocap-grade); trackers state theirs
DEFAULT_ROT_STD = 1e-4  # rad, likewise for a 6-DoF probe's orientation


# ---------------------------------------------------------------------- statistics
def position_error_stats(err: np.ndarray) -> dict[str, float]:
    """Statistics of position errors.

    Parameters
    ----------
    err : (N, 3) array, m

    Returns
    -------
    dict: ``n``, ``rms_mm``, ``mean_mm``, ``std_mm``, ``max_mm``, ``p95_mm`` of the error norm,
    and ``rms_x_mm``, ``rms_y_mm``, ``rms_z_mm`` per axis.
    """
    err = np.asarray(err, float).reshape(-1, 3)
    norm = np.linalg.norm(err, axis=1) * 1e3
    if norm.size == 0:
        return {"n": 0}
    out = {"n": int(norm.size), "rms_mm": float(np.sqrt(np.mean(norm ** 2))),
           "mean_mm": float(norm.mean()), "std_mm": float(norm.std(ddof=1) if norm.size > 1 else 0),
           "max_mm": float(norm.max()), "p95_mm": float(np.percentile(norm, 95))}
    for k, ax in enumerate("xyz"):
        out[f"rms_{ax}_mm"] = float(np.sqrt(np.mean((err[:, k] * 1e3) ** 2)))
    return out


def orientation_error_stats(rotvec: np.ndarray) -> dict[str, float]:
    """RMS / mean / max of orientation errors given as rotation vectors (N, 3) rad, in degrees."""
    ang = np.degrees(np.linalg.norm(np.asarray(rotvec, float).reshape(-1, 3), axis=1))
    return {"rot_rms_deg": float(np.sqrt(np.mean(ang ** 2))), "rot_mean_deg": float(ang.mean()),
            "rot_max_deg": float(ang.max())}


#: Why a parameter that the rank test kept is not fitted (``select="press"``).
NOT_SELECTED_REASON = ("identifiable, but fitting it does not lower the leave-one-pose-out "
                       "prediction error (PRESS) on these poses")


def not_selected(removed: dict) -> list[str]:
    """The parameters of a result's ``removed`` that the PRESS selection left out (the others
    are unobservable)."""
    return [nm for nm, why in removed.items() if why.endswith(NOT_SELECTED_REASON)]


def describe_param(name: str) -> str:
    """Human-readable name of a parameter (for observability reasons and reports)."""
    head, _, p = name.rpartition(".")
    if head == "instrument":
        return {"x": "instrument frame x", "y": "instrument frame y", "z": "instrument frame z",
                "rx": "instrument frame rotation about x", "ry": "instrument frame rotation about y",
                "rz": "instrument frame rotation about z"}[p]
    if head == "target_frame":
        return f"target orientation about {p[1]}"
    if head.startswith("target"):
        return f"{head.replace('target', 'target point ')} offset {p}"
    if head in ("base", "tool"):
        return f"{head} frame {p}"
    if p == "compliance":
        return f"compliance of joint {head}"
    sym = {"alpha": "α", "a": "a", "beta": "Hayati β", "theta": "θ-offset", "d": "d"}.get(p, p)
    return f"{sym} of joint {head}"


# ---------------------------------------------------------------------- gravity torques
def gravity_torques(model: KinematicModel, q: np.ndarray, payload_kg: float = 0.0,
                    payload_com=(0.0, 0.0, 0.0), gravity=(0.0, 0.0, -9.81)) -> np.ndarray:
    """Joint torques (N·m; N for prismatic) that gravity puts on the joints, (N, n).

    Uses pinocchio's RNEA (``computeGeneralizedGravity``, which returns the torque the motors
    must apply, g(q)) on the model's URDF, with the payload as a point mass at ``payload_com``
    in the tool frame; gravity's own torque is −g(q), so a joint of compliance c (rad/(N·m))
    sags by c·τ. ``gravity`` is in the base frame.
    """
    import pinocchio as pin

    from calibkit.urdf import PinocchioChain

    if model.link_inertials is None and payload_kg == 0:
        raise CalibkitError(f"Model {model.name!r} has no link masses, so gravity torques are "
                            "unknown.", fix="Add mass/com per joint to the MDH table, or use a "
                            "URDF with inertials, or choose level 'full'.")
    key = (float(payload_kg), tuple(np.asarray(payload_com, float)), tuple(gravity))
    cache = model.__dict__.setdefault("_gravity_models", {})  # models are never mutated
    if key not in cache:
        chain = PinocchioChain(model.to_urdf_string(), tool_frame="tool")
        m = chain.model
        m.gravity = pin.Motion(np.asarray(gravity, float), np.zeros(3))
        if payload_kg > 0:
            f = m.frames[chain.tool_fid]
            placement = f.placement * pin.SE3(np.eye(3), np.asarray(payload_com, float))
            m.appendBodyToJoint(f.parentJoint,
                                pin.Inertia(payload_kg, np.zeros(3), np.zeros((3, 3))), placement)
        cache[key] = (chain, m, m.createData())
    chain, m, d = cache[key]
    q = np.atleast_2d(q)
    out = np.empty_like(q)
    for k, qa in enumerate(q):
        tau = pin.computeGeneralizedGravity(m, d, chain.configuration(qa))
        out[k] = [-tau[m.idx_vs[j]] for j in chain.joint_ids]
    return out


# ---------------------------------------------------------------------- result
@dataclass
class IdentificationResult:
    """Outcome of :func:`identify`. All lengths m, angles rad unless the key says ``_mm``."""

    level: str
    nominal: KinematicModel
    model: KinematicModel  # calibrated (nominal with identified parameters folded in)
    params: np.ndarray  # active model parameters (model.param_names order)
    estimated: list  # names of the estimated unknowns (model + compliance + frames)
    values: dict  # name -> value for every estimated unknown
    std: dict  # name -> standard deviation
    removed: dict  # name -> reason
    correlated: list  # (a, b, rho) with |rho| > 0.9
    condition_number: float
    singular_values: np.ndarray
    indices: dict
    instrument2base: np.ndarray
    target2tool: np.ndarray  # (K, 3)
    compliance: np.ndarray | None  # (n,) rad/(N·m)
    payload_kg: float
    payload_com: np.ndarray
    target_rotation: np.ndarray | None  # (3, 3) target2tool rotation when orientations were fitted
    iterations: int
    stop_reason: str
    solve_seconds: float
    train: dict
    sigma2: float
    residuals: np.ndarray  # (N, K, 3) m, base frame
    outliers: list = field(default_factory=list)  # (pose_id, residual_mm)
    warnings: list = field(default_factory=list)
    selection: list = field(default_factory=list)  # (name, PRESS) forward path when select="press"

    def predict_points(self, q: np.ndarray) -> np.ndarray:
        """Predicted target points in the instrument frame, (N, K, 3) m, with compliance."""
        q_eff = self._q_eff(q)
        T = self.model.fk(q_eff)
        pts = np.einsum("nij,kj->nki", T[:, :3, :3], self.target2tool) + T[:, None, :3, 3]
        inv = se3.inverse(self.instrument2base)
        return pts @ inv[:3, :3].T + inv[:3, 3]

    def predict_rotations(self, q: np.ndarray) -> np.ndarray:
        """Predicted target2instrument rotations (N, 3, 3), when orientations were fitted."""
        if self.target_rotation is None:
            raise CalibkitError("This identification did not fit orientations.",
                                fix="Identify with a 6-DoF data set (orientation=True).")
        R = self.model.fk(self._q_eff(q))[:, :3, :3] @ self.target_rotation
        return self.instrument2base[:3, :3].T @ R

    def _q_eff(self, q):
        q = np.atleast_2d(np.asarray(q, float))
        if self.compliance is None:
            return q
        return q + self.compliance * gravity_torques(self.nominal, q, self.payload_kg,
                                                   self.payload_com)

    def evaluate(self, ms: MeasurementSet, reregister: bool = False) -> dict:
        """Position-error statistics of this calibration on another measurement set.

        Parameters
        ----------
        ms : MeasurementSet
            Poses not used in the fit (hold-out).
        reregister : bool
            Refit only the instrument frame and target offsets on ``ms`` (for data taken with a
            re-placed instrument); the kinematic parameters stay as identified.

        Returns
        -------
        dict: statistics of point 1 (see :func:`position_error_stats`) plus
        ``rms_mm_all_points`` when ``ms`` has several points.
        """
        _check_joint_names(self.model, ms)
        res = self
        if reregister:
            res = identify(self.model, ms, level="frames", compliance=self.compliance,
                           payload_kg=self.payload_kg, payload_com=self.payload_com,
                           _nominal_for_gravity=self.nominal)
        err = res.predict_points(ms.q) - ms.points
        out = position_error_stats(err[:, 0])
        if ms.n_points > 1:
            out["rms_mm_all_points"] = position_error_stats(err.reshape(-1, 3))["rms_mm"]
        if res.target_rotation is not None and ms.rotations is not None:
            Rerr = res.predict_rotations(ms.q) @ np.swapaxes(ms.rotations, 1, 2)
            out.update(orientation_error_stats(se3.rotvec_from_matrix(Rerr)))
        return out

    def summary(self) -> dict:
        """JSON-ready headline: level, parameters, removed, condition number, train stats."""
        return {
            "level": self.level, "n_params": len(self.estimated),
            "params": {k: float(v) for k, v in self.values.items()},
            "std": {k: float(v) for k, v in self.std.items()},
            "removed": dict(self.removed), "condition_number": float(self.condition_number),
            "observability": self.indices, "iterations": self.iterations,
            "stop_reason": self.stop_reason, "solve_seconds": self.solve_seconds,
            "train": self.train, "sigma2": self.sigma2,
            "correlated": [list(c) for c in self.correlated],
            "outliers": [{"pose": int(p), "residual_mm": float(r)} for p, r in self.outliers],
            "warnings": list(self.warnings),
            "selection": [[nm, float(v)] for nm, v in self.selection],
        }


# ---------------------------------------------------------------------- the solver
def _check_joint_names(model, ms):
    if list(ms.joint_names) != list(model.joint_names):
        missing = [j for j in model.joint_names if j not in ms.joint_names]
        raise DataError(
            f"The measurements' joints {list(ms.joint_names)} do not match the model's "
            f"{model.joint_names}" + (f" (missing: {missing})" if missing else "") + ".",
            where=ms.source or "measurement set",
            fix="Name the joint columns as in the model (or pass joints= when loading a URDF).")


def _check_data(model, ms):
    _check_joint_names(model, ms)
    where = ms.source or "measurement set"
    bad = ~np.isfinite(ms.q).all(axis=1) | ~np.isfinite(ms.points).all(axis=(1, 2))
    if bad.any():
        raise DataError(f"{int(bad.sum())} poses have NaN or infinite values "
                        f"(pose ids {ms.pose_ids[bad][:10].tolist()}).", where=where,
                        fix="Clean the set first (calibkit.cleaning.clean) — it lists and "
                        "excludes such poses with a reason.")
    if ms.n_poses < 3:
        raise DataError(f"Only {ms.n_poses} poses; identification needs many more.", where=where)
    p = ms.points[:, 0]
    spread = np.ptp(p, axis=0).max()
    if spread > 100:
        raise DataError(f"Measured points span {spread:.0f} units; they look like millimetres "
                        "where metres are expected.", where=where,
                        fix="Convert the instrument readings to metres (the readers do it).")
    if spread < 1e-3:
        raise DataError("All measured points are within 1 mm of each other: the poses are "
                        "(nearly) all the same.", where=where, fix="Measure a spread of poses.")


def closed_form_registration(tool2base: np.ndarray, points: np.ndarray, max_iter: int = 50):
    """Closed-form start of the frames: instrument2base and target offsets, nominal kinematics.

    ``R·m_ik + p = R_i·t_k + p_i`` is linear in the entries of R (as a general 3×3 matrix), p
    and the offsets t_k: one linear least-squares solve, R projected onto SO(3), then
    alternating Kabsch (measured points onto the predicted target points) and the linear
    least-squares offsets until the cost settles (a few rounds; measured points on a plane or
    a line leave the general matrix undetermined, and the alternation then starts from
    offsets at 0, the flange origin).

    Parameters
    ----------
    tool2base : (N, 4, 4) array
    points : (N, K, 3) array, instrument frame
    max_iter : int
        Alternation rounds at most.

    Returns
    -------
    instrument2base : (4, 4) array
    target2tool : (K, 3) array
    """
    Rt, pt = tool2base[:, :3, :3], tool2base[:, :3, 3]
    N, K = points.shape[:2]
    t_k = np.zeros((K, 3))
    # rows (i, k, axis a): Σ_b m_ikb R_ab + p_a − (R_i t_k)_a = p_ia
    A = np.zeros((N, K, 3, 12 + 3 * K))
    for a in range(3):
        A[:, :, a, 3 * a:3 * a + 3] = points
        A[:, :, a, 9 + a] = 1.0
    for k in range(K):
        A[:, k, :, 12 + 3 * k:15 + 3 * k] = -Rt
    A = A.reshape(3 * N * K, -1)
    b = np.broadcast_to(pt[:, None, :], (N, K, 3)).reshape(-1)
    scale = np.linalg.norm(A, axis=0) + 1e-300
    sol, _, rank, sv = np.linalg.lstsq(A / scale, b, rcond=None)
    if rank == A.shape[1] and sv[-1] > 1e-8 * sv[0]:
        t_k = (sol / scale)[12:].reshape(K, 3)
    src = points.reshape(-1, 3)
    prev = np.inf
    for _ in range(max(1, max_iter)):
        dst = (np.einsum("nij,kj->nki", Rt, t_k) + pt[:, None, :]).reshape(-1, 3)
        T = se3.kabsch(src, dst)
        meas_b = points @ T[:3, :3].T + T[:3, 3]
        t_k = np.einsum("nji,nkj->kni", Rt, meas_b - pt[:, None, :]).mean(axis=1)
        r = meas_b - (np.einsum("nij,kj->nki", Rt, t_k) + pt[:, None, :])
        cost = float(np.sum(r * r))
        if prev - cost <= 1e-9 * max(cost, 1e-30) + 1e-18:
            break
        prev = cost
    return T, t_k


def _delta_and_jac(T0, delta, p, want_jac=True):
    """``T0 · δ · p`` for points p (M, 3) and its derivative w.r.t. δ (M, 3, 6).

    δ = Tx Ty Tz Rx Ry Rz, as in :mod:`calibkit.kinematics`.
    """
    x, y, z, a, b, c = delta
    Rx, Ry, Rz = se3.rot_x(a)[:3, :3], se3.rot_y(b)[:3, :3], se3.rot_z(c)[:3, :3]
    R = Rx @ Ry @ Rz
    Rp = p @ R.T
    out = (Rp + [x, y, z]) @ T0[:3, :3].T + T0[:3, 3]
    if not want_jac:
        return out, None
    J = np.empty(p.shape + (6,))
    J[:, :, 0:3] = T0[:3, :3]
    ex, ey, ez = np.eye(3)
    axes = np.stack([ex, Rx @ ey, Rx @ Ry @ ez])  # (3, 3)
    J[:, :, 3:] = np.swapaxes(_cross(axes[None, :, :], Rp[:, None, :]) @ T0[:3, :3].T, 1, 2)
    return out, J


def _default_rot_std(ms):
    if ms.rotation_std is not None:
        r = np.where(np.isfinite(ms.rotation_std) & (ms.rotation_std > 0), ms.rotation_std, np.nan)
        fill = np.nanmedian(r) if np.isfinite(r).any() else DEFAULT_ROT_STD
        return np.where(np.isfinite(r), r, fill)
    return np.full(ms.n_poses, DEFAULT_ROT_STD)


def _default_std(ms):
    if ms.point_std is not None:
        std = np.where(np.isfinite(ms.point_std) & (ms.point_std > 0), ms.point_std, np.nan)
        fill = np.nanmedian(std) if np.isfinite(std).any() else DEFAULT_POINT_STD
        return np.where(np.isfinite(std), std, fill)
    return np.full((ms.n_poses, ms.n_points), DEFAULT_POINT_STD)


def level_parameters(model: KinematicModel, level: str) -> list[str]:
    """Model parameters a level estimates (before observability removal)."""
    if level not in LEVELS:
        raise CalibkitError(f"Unknown identification level {level!r}.",
                            fix=f"Use one of {list(LEVELS)}.")
    if level == "frames":
        return []
    names = set(model.param_names)
    if level == "offsets":
        out = []
        for j in model.joints:
            key = f"{j.name}.theta" if j.type == "revolute" else f"{j.name}.d"
            if key in names:
                out.append(key)
        return out
    # full: every joint parameter; base/tool are the instrument frame and target offsets here
    return [n for n in model.param_names if not n.startswith(("base.", "tool."))]


class _Problem:
    """One identification problem: the unknowns, the weighted residual and its Jacobian, the stages.

    Holds the model, the measurements, the weights (mutated in place when the variance
    components are re-estimated), the instrument start ``T0``, the frozen chain (while only the
    frames are fitted) and the index maps of the unknown vector
    ``x = [model params, compliances, instrument δ (6), target offsets (3K), target rotation (3)]``.
    """

    def __init__(self, model, ms, level, model_names, nominal, compliance, payload_kg,
                 payload_com, orientation, weighting, instrument2base):
        self.model, self.ms = model, ms
        self.n, self.K = n, K = ms.n_poses, ms.n_points
        self.model_names = model_names
        self.use_compliance = use_compliance = level == "full+compliance"
        self.tau = None
        if use_compliance or compliance is not None:
            self.tau = gravity_torques(nominal, ms.q, payload_kg, payload_com)
        self.comp_fixed = None if compliance is None else np.asarray(compliance, float)
        index = {nm: k for k, nm in enumerate(model.param_names)}
        self.model_idx = np.array([index[nm] for nm in model_names], dtype=int)
        target_names = [f"target{k + 1}.{a}" for k in range(K) for a in "xyz"]
        self.comp_names = [f"{j}.compliance" for j in model.joint_names] if use_compliance else []
        self.use_rot = use_rot = ms.rotations is not None if orientation is None else bool(orientation)
        if use_rot and ms.rotations is None:
            raise DataError("orientation=True but the measurements have no orientations.",
                            where=ms.source or "measurement set",
                            fix="Use a 6-DoF probe's data, or orientation=False.")
        rot_names = list(TARGET_ROTATION_PARAMS) if use_rot else []
        self.names = (model_names + self.comp_names + list(INSTRUMENT_PARAMS) + target_names
                      + rot_names)
        self.frames_mask = np.array([nm.startswith(("instrument.", "target"))
                                     for nm in self.names])
        self.frames_only = not (len(model_names) or use_compliance)

        if weighting not in ("auto", "instrument", "uniform"):
            raise CalibkitError(f"Unknown weighting {weighting!r}.",
                                fix="Use 'auto', 'instrument' or 'uniform'.")
        self.std = _default_std(ms) if weighting != "uniform" else np.full((n, K), DEFAULT_POINT_STD)
        self.w = (1.0 / self.std)[:, :, None] * np.ones(3)  # (N, K, 3)
        self.n_pos = n * K * 3
        self.rstd = self.w_rot = None
        if use_rot:
            self.rstd = _default_rot_std(ms) if weighting != "uniform" else \
                np.full(n, DEFAULT_ROT_STD)
            self.w_rot = (1.0 / self.rstd)[:, None] * np.ones(3)  # (N, 3)

        # closed-form start: flange positions (nominal) vs measured point 1
        t_start0 = np.zeros(3 * K)
        self.T_nominal = model.fk(self.q_eff(np.zeros(model.n_joints)))  # no deflection
        if instrument2base is None:  # a start: LM converges from it. When nothing else is
            # fitted before the final solve, σ0 is estimated from it: its residual is within a
            # few % of the optimum's, less than σ0's own sampling error (≈ 1/√(2·dof), 7 % for
            # 100 residuals)
            self.T0, t_off = closed_form_registration(self.T_nominal, ms.points, max_iter=2)
            t_start0 = t_off.ravel()
        else:
            self.T0 = np.asarray(instrument2base, float)
        self.p_all = model.nominal_params.copy()
        self.R_t0 = np.eye(3)
        if use_rot:  # start: chordal mean of the target's rotation in the tool frame
            M = np.einsum("nji,jk,nkl->il", self.T_nominal[:, :3, :3], self.T0[:3, :3],
                          ms.rotations)
            U, _, Vt = np.linalg.svd(M)
            self.R_t0 = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
        # the chain the residuals use instead of the model's while the model is held fixed
        self.frozen = self.T_nominal if self.frames_only else None
        self.x0 = np.concatenate([self.p_all[self.model_idx], np.zeros(len(self.comp_names)),
                                  np.zeros(6), t_start0, np.zeros(len(rot_names))])
        self.prior_full = np.zeros(len(self.names))
        # the instrument's own weights, for the variance components at the solution
        self.w_instr = self.w.copy()
        self.w_rot_instr = self.w_rot.copy() if use_rot else None

    # ------------------------------------------------------------------ residuals
    def q_eff(self, c):
        """Joint values with the gravity deflection of compliances ``c`` (or the fixed ones)."""
        if self.tau is None:
            return self.ms.q
        cc = self.comp_fixed if self.comp_fixed is not None else c
        return self.ms.q + cc * self.tau

    def unpack(self, x):
        """x → model parameters p (all), compliances c, instrument δ, offsets t (K, 3), rotation dt."""
        nm = len(self.model_idx)
        p = self.p_all.copy()
        p[self.model_idx] = x[:nm]
        k = nm
        c = x[k:k + len(self.comp_names)] if self.use_compliance else np.zeros(self.model.n_joints)
        k += len(self.comp_names)
        delta = x[k:k + 6]
        t = x[k + 6:k + 6 + 3 * self.K].reshape(self.K, 3)
        dt = x[k + 6 + 3 * self.K:]
        return p, c, delta, t, dt

    def residuals(self, x, want_jac=True, at_prediction=False):
        """Weighted residuals (N·K·3 [+ N·3],) and Jacobian. ``at_prediction`` evaluates the
        instrument columns at the predicted points, so exact redundancies stay exact for the
        rank test (otherwise they are blurred by the current residuals)."""
        n, K, w = self.n, self.K, self.w
        p, c, delta, t, dt = self.unpack(x)
        qe = self.q_eff(c)
        needs_pose_jac = want_jac and (len(self.model_idx) or self.use_rot)
        if self.frozen is not None:  # frames only: the robot's kinematics do not change
            T = self.frozen
            # the model columns are not used while the model is held fixed
            Jpose = np.zeros((n, 6, len(self.p_all))) if needs_pose_jac else None
        elif needs_pose_jac:
            T, Jpose = self.model.fk_and_jacobian(qe, p, kind="pose")
            Jpose = Jpose.reshape(n, 6, -1)
        else:
            T = self.model.fk(qe, p)
        R = T[:, :3, :3]
        pts = np.einsum("nij,kj->nki", R, t) + T[:, None, :3, 3]  # (N, K, 3)
        meas, Jd = _delta_and_jac(self.T0, delta, self.ms.points.reshape(-1, 3), want_jac)
        e = (pts - meas.reshape(n, K, 3)) * w
        if at_prediction and want_jac:
            inst_inv = se3.inverse(self.T0 @ delta_transform(delta))
            p_inst = pts.reshape(-1, 3) @ inst_inv[:3, :3].T + inst_inv[:3, 3]
            Jd = _delta_and_jac(self.T0, delta, p_inst)[1]
        if self.use_rot:
            e_rot = self._rotation_residual(R, delta, dt)
        if not want_jac:
            return (np.concatenate([e.ravel(), e_rot.ravel()]) if self.use_rot else e.ravel()), None
        J = self._position_jacobian(qe, p, T, Jpose, R, pts, Jd)
        if not self.use_rot:
            return e.ravel(), J
        Jr = self._rotation_jacobian(qe, p, R, Jpose, delta, dt, e_rot, at_prediction)
        return np.concatenate([e.ravel(), e_rot.ravel()]), np.vstack([J, Jr])

    def _rotation_residual(self, R, delta, dt):
        """Weighted rotation vectors log(R_pred · R_measᵀ) in the base frame, (N, 3)."""
        Rt = self.R_t0 @ delta_transform([0, 0, 0, *dt])[:3, :3]
        Rinst = self.T0[:3, :3] @ delta_transform([0, 0, 0, *delta[3:]])[:3, :3]
        Rpred = R @ Rt
        Rerr = Rpred @ np.swapaxes(Rinst @ self.ms.rotations, 1, 2)
        return se3.rotvec_from_matrix(Rerr) * self.w_rot

    def _position_jacobian(self, qe, p, T, Jpose, R, pts, Jd):
        """Weighted Jacobian of the position residuals, (N·K·3, unknowns)."""
        n, K, w = self.n, self.K, self.w
        cols = []
        lever = pts - T[:, None, :3, 3]  # (N, K, 3)
        if len(self.model_idx):
            Jv = Jpose[:, :3, self.model_idx]  # (N, 3, m)
            Jw = Jpose[:, 3:, self.model_idx]
            cols.append(Jv[:, None] + _cross_columns(Jw, lever))
        if self.use_compliance:
            Jq = self.model.joint_jacobian(qe, p)  # (N, 6, n)
            Jc = Jq[:, None, :3] + _cross_columns(Jq[:, 3:], lever)
            cols.append(Jc * self.tau[:, None, None, :])
        cols.append(-Jd.reshape(n, K, 3, 6))
        Jt = np.zeros((n, K, 3, 3 * K))
        for k in range(K):
            Jt[:, k, :, 3 * k:3 * k + 3] = R
        cols.append(Jt)
        if self.use_rot:
            cols.append(np.zeros((n, K, 3, 3)))
        return (np.concatenate(cols, axis=3) * w[..., None]).reshape(self.n_pos, -1)

    def _rotation_jacobian(self, qe, p, R, Jpose, delta, dt, e_rot, at_prediction):
        """Weighted Jacobian of the orientation residuals, (N·3, unknowns).

        φ = log(R_pred · R_measᵀ); a rotation ω of R_pred (left) changes φ by J_l⁻¹(φ)·ω, a
        rotation ω of the measured frame by −J_r⁻¹(φ)·ω (SO(3) Jacobians).
        """
        n, K, w_rot = self.n, self.K, self.w_rot
        phi = np.zeros_like(e_rot) if at_prediction else e_rot / w_rot  # rank test: exact
        Jl_inv, Jr_inv = _so3_inverse_jacobians(phi)
        rcols = []
        if len(self.model_idx):
            rcols.append(Jl_inv @ Jpose[:, 3:, self.model_idx])
        if self.use_compliance:
            rcols.append(Jl_inv @ (self.model.joint_jacobian(qe, p)[:, 3:] * self.tau[:, None, :]))
        ex, ey, ez = np.eye(3)
        Rx_i = se3.rot_x(delta[3])[:3, :3]
        Ry_i = se3.rot_y(delta[4])[:3, :3]
        a_inst = self.T0[:3, :3] @ np.stack([ex, Rx_i @ ey, Rx_i @ Ry_i @ ez], axis=1)
        Jinst = np.zeros((n, 3, 6))
        Jinst[:, :, 3:] = -Jr_inv @ a_inst
        rcols.append(Jinst)
        rcols.append(np.zeros((n, 3, 3 * K)))
        Rx_t = se3.rot_x(dt[0])[:3, :3]
        Ry_t = se3.rot_y(dt[1])[:3, :3]
        a_t = self.R_t0 @ np.stack([ex, Rx_t @ ey, Rx_t @ Ry_t @ ez], axis=1)
        rcols.append(Jl_inv @ (R @ a_t))
        return (np.concatenate(rcols, axis=2) * w_rot[..., None]).reshape(n * 3, -1)

    # ------------------------------------------------------------------ stages
    def prefit_frames(self, max_nfev):
        """Fit the frames alone with the model held at nominal: x0's frames from here."""
        x0, m = self.x0, self.frames_mask
        self.frozen = self.T_nominal  # model held fixed
        xf = _solve(lambda x: self.residuals(_embed(x, x0, m), False)[0],
                    lambda x: self.residuals(_embed(x, x0, m))[1][:, m],
                    x0[m], None, max_nfev, tol=1e-6)[0]
        self.frozen = None
        self.x0 = _embed(xf, x0, m)

    def reweight_at_start(self):
        """Weights from the variance components of the residual at x0 (no warning: it is the
        nominal model's residual)."""
        e0 = self.residuals(self.x0, False)[0]
        n_pos = self.n_pos
        self.w[:] = _combined_weights(e0[:n_pos], self.w, self.std, int(self.frames_mask.sum()), [])
        if self.use_rot:
            self.w_rot[:] = _combined_weights(e0[n_pos:], self.w_rot, self.rstd, 3, [],
                                              "orientation", "mrad")

    def identifiable(self, rtol):
        """Rank test at x0: keep mask and removal reasons; J0 (at the prediction) for PRESS."""
        if self.frames_only:  # nothing to choose: the frames are always estimated
            return np.ones(len(self.names), bool), {}, None
        _, J0 = self.residuals(self.x0, at_prediction=True)
        magnitude = np.array([1e-5 if nm.endswith(".compliance") else 1.0 for nm in self.names])
        keep, removed = observability.identifiable_subset(J0, self.names, rtol=rtol,
                                                          always_keep=self.frames_mask,
                                                          describe=describe_param,
                                                          magnitude=magnitude)
        return keep, removed, J0

    def set_prior(self, prior_std):
        """Prior weights 1/σ of the model parameters (MAP), 0 elsewhere."""
        if prior_std is not None:
            for k, nm in enumerate(self.model_names):
                kind = "angle" if nm.rsplit(".", 1)[1] in ("alpha", "beta", "theta") else "length"
                self.prior_full[k] = 1.0 / prior_std[kind]

    def solve(self, mask, x_start, robust, max_nfev):
        """LM on the unknowns in ``mask`` (the others at x0) → x, nfev, status, (e, J) at x."""
        x0 = self.x0
        prior_w, x_nom = self.prior_full[mask], x0[mask]
        has_prior = bool(np.any(prior_w))
        # MINPACK asks for the Jacobian at the point it has just evaluated: computing both in
        # one pass along the chain (and keeping J for that call) is cheaper than two passes
        last = {"x": None, "e": None, "J": None}

        def fun(xk):
            e, J = self.residuals(_embed(xk, x0, mask))
            last.update(x=xk.copy(), e=e, J=J)
            return np.concatenate([e, prior_w * (xk - x_nom)]) if has_prior else e

        def jac(xk):
            J = last["J"] if last["x"] is not None and np.array_equal(xk, last["x"]) else \
                self.residuals(_embed(xk, x0, mask))[1]
            J = J[:, mask]
            return np.vstack([J, np.diag(prior_w)]) if has_prior else J

        sol, nfev, status = _solve(fun, jac, x_start[mask], robust, max_nfev)
        at_sol = (last["e"], last["J"]) if np.array_equal(sol, last["x"]) else None
        return _embed(sol, x0, mask), nfev, status, at_sol

    def select_press(self, keep, J0, removed, robust, max_nfev):
        """PRESS selection among the identifiable parameters, and the chosen fit.

        Selection on the problem linearised at the start. Where that linearisation was rough
        (large nominal errors: the fit's residual differs from the linear prediction by more
        than 5 %), it is repeated at the chosen fit's solution, at most three times. Adds a
        reason to ``removed`` for each identifiable parameter left out.

        Returns
        -------
        keep, x, nfev, status, (e, J) at x, selection (the forward path)
        """
        n, K, x0, fr = self.n, self.K, self.x0, self.frames_mask
        rows = np.concatenate([np.repeat(np.arange(n), 3 * K),
                               np.repeat(np.arange(n), 3) if self.use_rot else np.zeros(0, int)])
        fitted = ~fr
        x_lin, J_lin, chosen, nfev = x0, J0, None, 0
        e_lin = self.residuals(x0, False)[0]
        for _round in range(3):
            e_start = e_lin - J_lin[:, fitted] @ (x_lin[fitted] - x0[fitted])  # frames only
            new, selection, _ = observability.select_by_press(J_lin, e_start, rows, keep, fr,
                                                              self.names)
            if chosen is not None and np.array_equal(new, chosen):
                break
            chosen = new
            Jc = J_lin[:, chosen]
            predicted = np.linalg.norm(e_start - Jc @ np.linalg.lstsq(Jc, e_start, rcond=None)[0])
            x, nf, status, at_sol = self.solve(chosen, np.where(chosen, x_lin, x0), robust,
                                               max_nfev)
            nfev += nf
            x_lin = x
            e_lin, J_lin = at_sol if at_sol is not None else self.residuals(x)
            if abs(np.linalg.norm(e_lin) - predicted) <= 0.05 * predicted:
                break
        names = self.names
        for k in np.flatnonzero(keep & ~chosen):
            removed[names[k]] = f"{describe_param(names[k])}: {NOT_SELECTED_REASON}"
        return chosen, x, nfev, status, (e_lin, J_lin), selection

    def reweight_at(self, x, keep, at_sol, warnings):
        """σ0 again, at the solution x: new weights in place; did they change (beyond scale)?"""
        e_f = at_sol[0] if at_sol is not None else self.residuals(x, False)[0]
        n_fit, n_pos = int(keep.sum()), self.n_pos
        r_pos = e_f[:n_pos] / self.w.ravel() * self.w_instr.ravel()  # in instrument weights
        w_new = _combined_weights(r_pos, self.w_instr, self.std, n_fit, warnings)
        changed = _weights_differ(w_new, self.w)
        if self.use_rot:
            r_rot = e_f[n_pos:] / self.w_rot.ravel() * self.w_rot_instr.ravel()
            w_rot_new = _combined_weights(r_rot, self.w_rot_instr, self.rstd, n_fit, warnings,
                                          "orientation", "mrad")
            changed = changed or _weights_differ(w_rot_new, self.w_rot)
        if changed:
            self.w[:] = w_new
            if self.use_rot:
                self.w_rot[:] = w_rot_new
        return changed

    def result(self, x, keep, at_sol, *, level, nominal, removed, outlier_sigma, payload_kg,
               payload_com, nfev, status, warnings, selection):
        """Covariance, conditioning, outliers and training statistics at the solution x."""
        n, K, n_pos, model = self.n, self.K, self.n_pos, self.model
        names, w = self.names, self.w
        prior_w, x_nom = self.prior_full[keep], self.x0[keep]
        has_prior = bool(np.any(prior_w))
        e, J = at_sol if at_sol is not None else self.residuals(x)
        Jk = J[:, keep]
        if has_prior:  # covariance and conditioning of the MAP problem
            Jk = np.vstack([Jk, np.diag(prior_w)])
            e_cov = np.concatenate([e, prior_w * (x[keep] - x_nom)])
        else:
            e_cov = e
        s = np.linalg.svd(observability.scale_columns(Jk)[0], compute_uv=False)
        cov, sigma2 = observability.covariance(Jk, e_cov)
        est_names = [nm for nm, k in zip(names, keep) if k]
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
        p, c, delta, t, dt = self.unpack(x)
        inst = self.T0 @ delta_transform(delta)
        res_m = (e[:n_pos].reshape(n, K, 3) / w)
        pose_res = np.linalg.norm(res_m, axis=2).max(axis=1)
        mad = 1.4826 * np.median(np.abs(pose_res - np.median(pose_res))) + 1e-12
        thr = np.median(pose_res) + outlier_sigma * mad
        outliers = [(int(pid), float(r * 1e3)) for pid, r in zip(self.ms.pose_ids, pose_res)
                    if r > thr]
        comp = c if self.use_compliance else self.comp_fixed
        result = IdentificationResult(
            level=level, nominal=nominal,
            model=model.with_params(p) if len(self.model_idx) else model, params=p,
            estimated=est_names, values=dict(zip(est_names, x[keep].tolist())),
            std=dict(zip(est_names, sd.tolist())), removed=removed,
            correlated=observability.correlated_pairs(cov, est_names),
            condition_number=float(s[0] / s[-1]) if s[-1] > 0 else float("inf"),
            singular_values=s, indices=observability.observability_indices(s, n),
            instrument2base=inst, target2tool=t.copy(), compliance=comp, payload_kg=payload_kg,
            payload_com=np.asarray(payload_com, float),
            target_rotation=(self.R_t0 @ delta_transform([0, 0, 0, *dt])[:3, :3])
            if self.use_rot else None,
            iterations=int(nfev), stop_reason=status, solve_seconds=0.0,
            train={}, sigma2=sigma2, residuals=res_m, outliers=outliers, warnings=warnings,
            selection=selection)
        # the result's model already holds p; keep the compliance for predictions
        result.train = position_error_stats(res_m[:, 0])
        if K > 1:
            result.train["rms_mm_all_points"] = position_error_stats(res_m.reshape(-1, 3))["rms_mm"]
        if self.use_rot:
            result.train.update(orientation_error_stats(e[n_pos:].reshape(n, 3) / self.w_rot))
        return result


def _model_unknowns(model, level, params, moved):
    """The level's model parameters (or the chosen ``params``) less the zero offsets of joints
    that never moved → names, {removed name: reason}."""
    model_names = level_parameters(model, level)
    if params is not None:
        unknown = [nm for nm in params if nm not in model_names]
        if unknown:
            raise CalibkitError(f"Parameters {unknown} are not estimated at level {level!r}.",
                                fix=f"Choose among the level's parameters: {model_names}.")
        model_names = [nm for nm in model_names if nm in set(params)]
    never = {}  # a joint that never moved: its zero offset is certainly unobservable
    for j, mv in zip(model.joints, moved):
        key = f"{j.name}.theta" if j.type == "revolute" else f"{j.name}.d"
        if mv < 1e-4 and key in model_names:
            model_names.remove(key)
            never[key] = f"{describe_param(key)}: joint {j.name} never moved, so its offset is " \
                         "unobservable"
    return model_names, never


@small_problem
def identify(model: KinematicModel, ms: MeasurementSet, level: str = "full", *,
             robust: str | None = None, rtol: float = 1e-6, max_nfev: int = 200,
             payload_kg: float = 0.0, payload_com=(0.0, 0.0, 0.0), compliance=None, outlier_sigma: float = 4.0,
             prior_std=None, weighting: str = "auto", orientation: bool | None = None,
             instrument2base=None, params=None, select: str | None = "auto",
             _nominal_for_gravity=None) -> IdentificationResult:
    """Identify a calibrated kinematic model from measured static poses.

    Parameters
    ----------
    model : KinematicModel
        Nominal model (its nominal parameters are the starting point).
    ms : MeasurementSet
        Training poses (cleaned).
    level : {"frames", "offsets", "full", "full+compliance"}
    robust : {None, "huber", "soft_l1"}
        Robust loss (trust-region solver); poses with large residuals are reported.
    rtol : float
        Observability threshold of :func:`calibkit.observability.identifiable_subset`.
    max_nfev : int
        Maximum residual evaluations.
    payload_kg : float
        Declared payload for the compliance model, kg.
    payload_com : (3,) array_like
        Its centre of mass in the tool frame, m.
    compliance : (n,) array, optional
        Fixed known joint compliances (rad/(N·m)) to apply (e.g. re-registration).
    outlier_sigma : float
        Poses whose residual exceeds this many robust standard deviations are reported.
    orientation : bool, optional
        Fit the measured target orientations too (6-DoF probe); default: when the set has them.
        Adds the target's orientation on the tool (3 unknowns) and one residual rotation
        vector per pose, weighted by the stated orientation σ.
    weighting : {"auto", "instrument", "uniform"}
        ``instrument``: weights 1/σ from the stated per-point std; ``uniform``: equal weights;
        ``auto`` (default): the stated σ combined with the model's own residual level σ0
        (estimated from the fit, variance-component style), so that unmodelled errors larger
        than the instrument noise do not make the fit trust some points blindly.
    prior_std : dict, optional
        A prior on the model parameters' deviation from nominal (maximum a posteriori):
        ``{"length": m, "angle": rad}``, e.g. ``{"length": 1e-3, "angle": 1e-3}`` for a
        machined arm. Stabilises small data sets (few poses for many parameters); None = plain
        least squares.
    instrument2base : (4, 4) array, optional
        Starting instrument frame (default: Kabsch on the nominal model's flange positions).
    params : sequence of str, optional
        The model parameters to estimate instead of the level's own list (e.g. a subset chosen
        by :func:`select_parameters`); each must be one the level estimates. The observability
        test still removes the unidentifiable ones.
    select : {"auto", "press", None}
        ``"press"``: of the identifiable parameters, fit only those that lower the
        leave-one-pose-out prediction error on the training poses
        (:func:`calibkit.observability.select_by_press`) — for small pose sets, where fitting
        every identifiable parameter fits noise and unmodelled error. None: fit them all.
        ``"auto"`` (default): PRESS when there are fewer than 20 poses per candidate
        parameter and no ``prior_std``; with more, every identifiable parameter is estimated
        well and the selection would only cost time.

    Returns
    -------
    IdentificationResult
    """
    t_start = time.perf_counter()
    _check_data(model, ms)
    nominal = _nominal_for_gravity or model
    moved = np.ptp(ms.q, axis=0)
    warnings = [f"joint {j.name} never moved (range {mv:.2e}): its parameters are unobservable "
                "and are removed" for j, mv in zip(model.joints, moved) if mv < 1e-4]
    model_names, never = _model_unknowns(model, level, params, moved)
    # the unknowns, the weights from the stated σ and the closed-form start of the frames
    pb = _Problem(model, ms, level, model_names, nominal, compliance, payload_kg, payload_com,
                  orientation, weighting, instrument2base)
    if not pb.frames_only:  # frames-only first so that the offsets start sensible
        pb.prefit_frames(max_nfev)
    # Variance components ("auto" weighting): the residual holds the instrument noise AND what
    # the model cannot explain (σ0, the same for every point). Weighting by the instrument's σ
    # alone is right only when σ0 is negligible; otherwise it over-trusts the "quiet" points.
    auto_w = weighting == "auto" and ms.point_std is not None and \
        np.ptp(pb.std) > 0.1 * pb.std.mean()
    if auto_w:  # σ0 from the frames-only fit (for the frames level: its closed-form start)
        pb.reweight_at_start()
    if select == "auto":  # PRESS where poses are few for the candidates (it then matters);
        # a prior already tames small data sets, and PRESS's linear path ignores it
        n_candidates = len(pb.names) - int(pb.frames_mask.sum())
        select = "press" if (prior_std is None and ms.n_poses < 20 * max(n_candidates, 1)) \
            else None
    if select not in (None, "press"):
        raise CalibkitError(f"Unknown parameter selection {select!r}.",
                            fix="Use 'auto', 'press' or None.")
    # observability at the start point: what these poses cannot tell apart is removed
    keep, removed, J0 = pb.identifiable(rtol)
    removed = {**never, **removed}
    pb.set_prior(prior_std)
    selection = []
    if select == "press" and (keep & ~pb.frames_mask).any():
        keep, x, nfev, status, at_sol, selection = pb.select_press(keep, J0, removed, robust,
                                                                   max_nfev)
    else:
        x, nfev, status, at_sol = pb.solve(keep, pb.x0, robust, max_nfev)
    # σ0 again, at the solution: what the fitted model leaves unexplained. The start's σ0 holds
    # the nominal model's errors; where the fit explains them (down to the instrument noise)
    # the weights go back to the instrument's, and the fit is redone once from here
    if auto_w and pb.reweight_at(x, keep, at_sol, warnings):
        x, nf, status, at_sol = pb.solve(keep, x, robust, max_nfev)
        nfev += nf
    result = pb.result(x, keep, at_sol, level=level, nominal=nominal, removed=removed,
                       outlier_sigma=outlier_sigma, payload_kg=payload_kg,
                       payload_com=payload_com, nfev=nfev, status=status, warnings=warnings,
                       selection=selection)
    result.solve_seconds = time.perf_counter() - t_start
    return result


def _so3_inverse_jacobians(phi: np.ndarray):
    """Inverse left and right Jacobians of SO(3) at rotation vectors ``phi`` (N, 3) → (N, 3, 3)."""
    th = np.linalg.norm(phi, axis=1)
    W = np.zeros((phi.shape[0], 3, 3))
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0,
                 1.0 / ths ** 2 - (1 + np.cos(ths)) / (2 * ths * np.sin(np.where(small, 1.0, ths))))
    W2 = W @ W
    eye = np.eye(3)
    return eye - 0.5 * W + c[:, None, None] * W2, eye + 0.5 * W + c[:, None, None] * W2


def _combined_weights(e, w, std, n_params, warnings, what="position", unit="mm"):
    """Weights 1/√(σ_i² + σ0²) with σ0² the residual variance the instrument does not explain.

    With several target points (w of shape (N, K, 3)), each point gets its own σ0: markers on
    one rigid body differ in how well they are seen and how firmly they sit.
    """
    r = e.reshape(w.shape) / w
    groups = [np.s_[:, k] for k in range(w.shape[1])] if w.ndim == 3 and w.shape[1] > 1 \
        else [np.s_[...]]
    s0_2 = np.zeros(std.shape)
    for g in groups:
        dof = max(r[g].size - n_params / len(groups), 1)
        s0_2[g] = max(0.0, float(np.sum(r[g] ** 2)) / dof - float(np.mean(std[g] ** 2)))
    if np.all(s0_2 <= 0.25 * float(np.mean(std ** 2))):
        return w
    s0 = np.sqrt(np.unique(s0_2)) * 1e3
    warnings.append(f"model {what} residual σ0 = {', '.join(f'{v:.3f}' for v in s0)} {unit} per "
                    "axis exceeds the instrument's stated noise: weights combine both")
    return np.broadcast_to((1.0 / np.sqrt(std ** 2 + s0_2))[..., None], w.shape).copy()


def _weights_differ(a, b, rtol: float = 0.1) -> bool:
    """Do two weightings differ in more than their overall scale (which does not change a fit)?"""
    ra, rb = a / a.mean(), b / b.mean()
    return bool(np.max(np.abs(ra / rb - 1.0)) > rtol)


def _is_prismatic(model, name):
    j = name.rsplit(".", 1)[0]
    return model.joint_types[model.joint_names.index(j)] == "prismatic"


def _cross_columns(W, lever):
    """ω × r for each column ω of W (N, 3, m) and each lever r (N, K, 3) → (N, K, 3, m)."""
    wx, wy, wz = W[:, None, 0, :], W[:, None, 1, :], W[:, None, 2, :]
    rx, ry, rz = lever[..., 0, None], lever[..., 1, None], lever[..., 2, None]
    return np.stack([wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx], axis=2)


def _embed(xs, x_full, mask):
    x = x_full.copy()
    x[mask] = xs
    return x


def _solve(fun, jac, x0, robust, max_nfev, tol=1e-10):
    if robust is None:
        r = scipy.optimize.least_squares(fun, x0, jac=jac, method="lm", x_scale="jac",
                                         max_nfev=max_nfev, xtol=tol, ftol=tol, gtol=tol)
    else:
        if robust not in ("huber", "soft_l1", "cauchy"):
            raise CalibkitError(f"Unknown robust loss {robust!r}.", fix="Use 'huber' or 'soft_l1'.")
        r = scipy.optimize.least_squares(fun, x0, jac=jac, method="trf", x_scale="jac",
                                         loss=robust, f_scale=3.0, max_nfev=max_nfev,
                                         xtol=1e-12, ftol=1e-12, gtol=1e-12)
    return r.x, int(r.nfev), str(r.message)



# ---------------------------------------------------------------------- a whole run
def identify_and_evaluate(model: KinematicModel, train: MeasurementSet,
                          evals: dict | None = None, level: str = "full",
                          reregister_eval: bool = False, **kw) -> tuple[IdentificationResult, dict]:
    """Identify on ``train`` and evaluate on each hold-out set: the table of the Identify step.

    Parameters
    ----------
    model : KinematicModel
    train : MeasurementSet
    evals : dict name -> MeasurementSet, optional
        Hold-out sets (poses not used to fit).
    level : str
    reregister_eval : bool
        Refit only the instrument frame and target offsets on each evaluation set.
    **kw
        Passed to :func:`identify`.

    Returns
    -------
    result : IdentificationResult
    report : dict
        JSON-ready: ``level``, ``n_params``, ``params``, ``removed``, ``condition_number``,
        ``solve_seconds``, ``sets`` {name: {n, rms_mm, mean_mm, max_mm[, rms_mm_all_points]}}
        (training set under its own name), ``nominal_sets`` (the same with the nominal model,
        frames-only registration on the training set), ``warnings``, ``outliers``.
    """
    res = identify(model, train, level, **kw)
    nominal = identify(model, train, "frames", **{k: v for k, v in kw.items()
                                                 if k in ("payload_kg", "payload_com", "weighting")})
    out = res.summary()
    name = train.source or "train"
    out["sets"] = {name: dict(res.train, role="train")}
    out["nominal_sets"] = {name: dict(nominal.train, role="train")}
    for ename, ms in (evals or {}).items():
        out["sets"][ename] = dict(res.evaluate(ms, reregister=reregister_eval), role="validation")
        out["nominal_sets"][ename] = dict(nominal.evaluate(ms, reregister=reregister_eval),
                                          role="validation")
    gap = [s["rms_mm"] / res.train["rms_mm"] for s in out["sets"].values()
           if s["role"] == "validation" and res.train.get("rms_mm")]
    if gap and max(gap) > 2.0:
        out["warnings"].append(
            f"validation RMS is {max(gap):.1f}x the training RMS: the model over-fits the "
            "training poses (too many parameters for the data) or the validation conditions "
            "differ (instrument moved: try --reregister-eval, temperature, payload)")
    return res, out


def format_table(report: dict) -> str:
    """Plain-text table of :func:`identify_and_evaluate`'s report (mm)."""
    n_press = len(not_selected(report["removed"]))
    lines = [f"level {report['level']}: {report['n_params']} parameters estimated, "
             f"{len(report['removed']) - n_press} removed as unobservable, "
             + (f"{n_press} not worth fitting (PRESS), " if n_press else "")
             + f"condition number "
             f"{report['condition_number']:.1f}, solve {report['solve_seconds'] * 1e3:.1f} ms "
             f"({report['iterations']} evaluations)"]
    lines.append(f"{'set':<44}{'role':<12}{'n':>5}{'nominal rms':>13}{'rms':>9}{'mean':>9}"
                 f"{'max':>9}")
    for name, s in report["sets"].items():
        nom = report.get("nominal_sets", {}).get(name, {})
        lines.append(f"{name[-44:]:<44}{s['role']:<12}{s['n']:>5}{nom.get('rms_mm', float('nan')):>13.3f}"
                     f"{s['rms_mm']:>9.3f}{s['mean_mm']:>9.3f}{s['max_mm']:>9.3f}")
        if "rms_mm_all_points" in s:
            lines.append(f"{'':<44}{'all points':<12}{'':>5}"
                         f"{nom.get('rms_mm_all_points', float('nan')):>13.3f}"
                         f"{s['rms_mm_all_points']:>9.3f}")
    for w in report.get("warnings", []):
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def format_summary(reports: dict) -> str:
    """One line per level of several :func:`identify_and_evaluate` reports: parameters, RMS of
    every set (mm) and solve time, side by side."""
    first = next(iter(reports.values()))
    sets = list(first["sets"])
    wd = min(max(len(nm) for nm in sets) + 2, 42)
    head = f"{'level':<17}{'params':>7}" + "".join(f"{nm[-(wd - 2):]:>{wd}}" for nm in sets) + \
        f"{'solve ms':>10}"
    lines = [head]
    nominal = first.get("nominal_sets", {})
    lines.append(f"{'nominal':<17}{'':>7}" + "".join(
        f"{nominal.get(nm, {}).get('rms_mm', float('nan')):>{wd}.3f}" for nm in sets))
    for level, rep in reports.items():
        lines.append(f"{level:<17}{rep['n_params']:>7d}" + "".join(
            f"{rep['sets'][nm]['rms_mm']:>{wd}.3f}" for nm in sets)
            + f"{rep['solve_seconds'] * 1e3:>10.1f}")
    return "\n".join(lines)


@small_problem
def cross_validate(model: KinematicModel, ms: MeasurementSet, level: str, k: int = 5,
                   seed: int = 0, **kw) -> dict:
    """k-fold cross-validation of a level on one measurement set (when no hold-out set exists).

    Returns
    -------
    dict: ``rms_mm`` (RMS over all held-out folds of the point-1 error), ``fold_rms_mm`` (k,),
    ``k``.
    """
    if ms.n_poses < 2 * k:
        raise DataError(f"{ms.n_poses} poses are too few for {k}-fold cross-validation.",
                        where=ms.source or "measurement set", fix="Use fewer folds.")
    folds = np.array_split(np.random.default_rng(seed).permutation(ms.n_poses), k)
    errs, per = [], []
    for f in folds:
        mask = np.ones(ms.n_poses, bool)
        mask[f] = False
        res = identify(model, ms.subset(mask), level, **kw)
        held = ms.subset(f)
        e = np.linalg.norm(res.predict_points(held.q)[:, 0] - held.points[:, 0], axis=1)
        errs.append(e)
        per.append(float(np.sqrt(np.mean(e ** 2)) * 1e3))
    allerr = np.concatenate(errs)
    return {"rms_mm": float(np.sqrt(np.mean(allerr ** 2)) * 1e3), "fold_rms_mm": per, "k": k}
