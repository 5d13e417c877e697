"""Payload identification from a wrist force/torque sensor at ≥ 4 static poses (the UR way).

Mass, centre of mass and the sensor's force and torque offsets from a linear fit
(:func:`identify_payload_ft`, :class:`FTPayloadResult`; a static method cannot see the
inertia), with the condition of the pose set reported; :func:`ft_pose_plan` picks static poses
that tilt the sensor in well-spread directions (D-optimal).

Units: N, N·m, kg, m; the CoM in the flange frame, the offsets in the sensor's frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.steps.payload.formats import ur_payload
from calibkit.steps.payload.inertia import DEFAULT_GRAVITY, InertialParameters, _skew, _warn


@dataclass
class FTPayloadResult:
    """Outcome of :func:`identify_payload_ft` (static poses; no inertia).

    Attributes
    ----------
    params : InertialParameters
        Mass and CoM (flange frame); the inertia is zero (a static method cannot see it).
    mass_std : float
        kg.
    com_std : (3,) array
        m, flange frame.
    force_offset, torque_offset : (3,) arrays
        The sensor's offsets in its own frame, N and N·m.
    force_offset_std, torque_offset_std : (3,) arrays
    condition_force, condition_torque : float
        Condition numbers of the column-equilibrated force and torque regressors of the pose
        set (1 is ideal; a pose set that does not tilt the sensor enough gives a large value).
    gravity_spread_deg : float
        Smallest angle the gravity directions span: the smallest singular value of the
        centred unit gravity directions, as an angle (0 means all poses hang the tool the same
        way).
    residual_force_rms, residual_torque_rms : float
        N, N·m.
    n_poses : int
    warnings : list of str
    """

    params: InertialParameters
    mass_std: float
    com_std: np.ndarray
    force_offset: np.ndarray
    torque_offset: np.ndarray
    force_offset_std: np.ndarray
    torque_offset_std: np.ndarray
    condition_force: float
    condition_torque: float
    gravity_spread_deg: float
    residual_force_rms: float
    residual_torque_rms: float
    n_poses: int
    warnings: list = field(default_factory=list)

    def summary(self) -> dict:
        return {"ft_mass_kg": self.params.mass, "ft_com_mm": (self.params.com * 1e3).tolist(),
                "ft_mass_std_kg": self.mass_std, "ft_com_std_mm": (self.com_std * 1e3).tolist(),
                "ft_condition_force": self.condition_force,
                "ft_condition_torque": self.condition_torque,
                "ft_gravity_spread_deg": self.gravity_spread_deg, "ft_n_poses": self.n_poses}

    def to_data(self) -> dict:
        return {**self.summary(), "force_offset_N": self.force_offset.tolist(),
                "torque_offset_Nm": self.torque_offset.tolist(),
                "force_offset_std_N": self.force_offset_std.tolist(),
                "torque_offset_std_Nm": self.torque_offset_std.tolist(),
                "residual_force_rms_N": self.residual_force_rms,
                "residual_torque_rms_Nm": self.residual_torque_rms,
                "ur": ur_payload(self.params), "warnings": list(self.warnings)}


def _ft_matrices(g_s: np.ndarray):
    """Force rows [g_s, I] (unknowns m, f0) and torque rows [−S(g_s), I] (unknowns h, τ0)."""
    N = g_s.shape[0]
    Af = np.zeros((N, 3, 4))
    Af[:, :, 0] = g_s
    Af[:, :, 1:] = np.eye(3)
    At = np.zeros((N, 3, 6))
    for k in range(N):
        At[k, :, :3] = -_skew(g_s[k])
    At[:, :, 3:] = np.eye(3)
    return Af.reshape(3 * N, 4), At.reshape(3 * N, 6)


def _equilibrated_cond(M) -> float:
    cn = np.linalg.norm(M, axis=0)
    s = np.linalg.svd(M / np.where(cn > 0, cn, 1.0), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def identify_payload_ft(model, wrenches, q=None, sensor2flange=None, params=None,
                        gravity=DEFAULT_GRAVITY, unresolvable: str = "raise",
                        rotations=None) -> FTPayloadResult:
    """Mass, centre of mass and sensor offsets from a wrist F/T sensor at ≥ 4 static poses.

    At pose k the sensor (frame s) reads the payload's weight in its own frame plus constant
    offsets::

        f_k = m · g_s,k + f0,        τ_k = c_s × (m g_s,k) + τ0 = −[g_s,k]× h + τ0,

    with ``g_s,k = R_s2b,kᵀ g`` from the model's forward kinematics at the joint readings and
    ``h = m c_s``. Both are linear: m, f0 from the forces, h, τ0 from the torques (exact on
    noise-free data), then ``c_s = h / m`` moved to the flange frame.

    Parameters
    ----------
    model : KinematicModel
        Nominal or calibrated; the sensor is mounted on its tool frame (the flange).
    wrenches : pandas.DataFrame or (N, 6) array_like
        The static F/T table (docs/formats/06_payload.md: joint columns and
        ``fx fy fz tx ty tz``), or an array of ``[fx, fy, fz, tx, ty, tz]`` (N, N·m) with ``q``.
    q : (N, n) array_like, optional
        Joint readings, with an array ``wrenches``.
    sensor2flange : (4, 4) array_like, optional
        Sensor mounting on the flange (default identity).
    params : (P,) array_like, optional
        Model parameters (default nominal).
    gravity : (3,) array_like
        Base frame, m/s².
    unresolvable : {"raise", "warn"}
    rotations : (N, 3, 3) array_like, optional
        Flange orientations in the base frame per pose, instead of joint readings (a log of
        flange poses); default ``wrenches.attrs["rotations"]`` when the table has no joints.

    Returns
    -------
    FTPayloadResult

    Raises
    ------
    DataError
        Fewer than 4 poses, missing columns or values, a degenerate pose set (gravity seen
        from fewer than 2 independent directions), or a payload below the sensor's noise.
    """
    warn_list: list = []
    if rotations is None and isinstance(wrenches, pd.DataFrame) and any(
            j not in wrenches.columns for j in model.joint_names):
        rotations = wrenches.attrs.get("rotations")
    if rotations is not None:
        rotations = np.asarray(rotations, float).reshape(-1, 3, 3)
        W = (wrenches[["fx", "fy", "fz", "tx", "ty", "tz"]].to_numpy(float)
             if isinstance(wrenches, pd.DataFrame) else np.atleast_2d(np.asarray(wrenches, float)))
        q = np.zeros((W.shape[0], model.n_joints))
        if rotations.shape[0] != W.shape[0]:
            raise DataError(f"{rotations.shape[0]} flange orientations for {W.shape[0]} "
                            "wrenches.", where="identify_payload_ft(rotations=...)",
                            fix="Give one orientation per pose.")
    elif isinstance(wrenches, pd.DataFrame):
        axes = ["fx", "fy", "fz", "tx", "ty", "tz"]
        missing = [c for c in [*model.joint_names, *axes] if c not in wrenches.columns]
        if missing:
            raise DataError(f"The wrench table lacks column(s) {missing}.",
                            where="identify_payload_ft",
                            fix="Give joint readings and fx, fy, fz, tx, ty, tz per pose.")
        q = wrenches[list(model.joint_names)].to_numpy(float)
        W = wrenches[axes].to_numpy(float)
    else:
        if q is None:
            raise DataError("Joint readings q are needed with a wrench array.",
                            where="identify_payload_ft(q=...)",
                            fix="Pass q (N, n) with wrenches (N, 6).")
        W = np.atleast_2d(np.asarray(wrenches, float))
        q = np.atleast_2d(np.asarray(q, float))
    if W.ndim != 2 or W.shape[1] != 6 or q.shape != (W.shape[0], model.n_joints):
        raise DataError(f"Wrenches {W.shape} and joint readings {q.shape} do not match.",
                        where="identify_payload_ft",
                        fix=f"Give (N, 6) wrenches and (N, {model.n_joints}) joint readings.")
    if W.shape[0] < 4:
        raise DataError(f"Only {W.shape[0]} static poses; the F/T method needs at least 4.",
                        where="identify_payload_ft",
                        fix="Measure 4-8 poses that tilt the tool in different directions "
                            "(ft_pose_plan).")
    bad = ~np.isfinite(W).all(axis=1) | ~np.isfinite(q).all(axis=1)
    if bad.any():
        raise DataError("A pose has a missing or non-finite reading.",
                        where=f"pose {int(np.flatnonzero(bad)[0])}", fix="Remeasure it.")
    S = np.eye(4) if sensor2flange is None else np.asarray(sensor2flange, float)
    g = np.asarray(gravity, float).reshape(3)
    T = model.fk(q, params) @ S
    if rotations is not None:
        T[:, :3, :3] = rotations @ S[:3, :3]
    g_s = np.einsum("nji,j->ni", T[:, :3, :3], g)  # R_s2bᵀ g
    Af, At = _ft_matrices(g_s)
    cf, ct = _equilibrated_cond(Af), _equilibrated_cond(At)
    u = g_s / np.linalg.norm(g_s, axis=1, keepdims=True)
    sv = np.linalg.svd(u - u.mean(axis=0), compute_uv=False)
    spread = float(np.degrees(np.arcsin(min(1.0, sv[1] / np.sqrt(len(u)) * np.sqrt(2)))))
    if not (np.isfinite(cf) and np.isfinite(ct)) or max(cf, ct) > 1e3:
        raise DataError(f"The pose set is degenerate (condition numbers {cf:.3g} for the forces "
                        f"and {ct:.3g} for the torques): gravity is seen from too few "
                        "directions.", where="identify_payload_ft",
                        fix="Tilt the tool about two different axes (ft_pose_plan).")
    if max(cf, ct) > 30:
        _warn(f"The F/T pose set is poorly conditioned (forces {cf:.3g}, torques {ct:.3g}); "
              "tilt the tool further about two axes.", warn_list)
    yf, yt = W[:, :3].ravel(), W[:, 3:].ravel()
    xf, *_ = np.linalg.lstsq(Af, yf, rcond=None)
    xt, *_ = np.linalg.lstsq(At, yt, rcond=None)
    rf, rt = yf - Af @ xf, yt - At @ xt
    dof_f, dof_t = max(len(yf) - 4, 1), max(len(yt) - 6, 1)
    s2f, s2t = float(rf @ rf / dof_f), float(rt @ rt / dof_t)
    Cf = s2f * np.linalg.inv(Af.T @ Af)
    Ct = s2t * np.linalg.inv(At.T @ At)
    m, f0 = float(xf[0]), xf[1:]
    h, t0 = xt[:3], xt[3:]
    m_std = float(np.sqrt(Cf[0, 0]))
    if not m > 3 * m_std or m <= 0:
        msg = (f"The payload is lighter than the F/T sensor can resolve: {m:.3g} ± "
               f"{m_std:.2g} kg.")
        if unresolvable == "raise":
            raise DataError(msg, where="identify_payload_ft",
                            fix="Average more readings per pose, or declare the payload as "
                                "negligible.")
        _warn(msg, warn_list)
        m = max(m, 1e-6)
    c_s = h / m
    # CoM covariance by the delta method (h and m come from independent fits)
    Jh = np.eye(3) / m
    Jm = -h[:, None] / m ** 2
    Cc = Jh @ Ct[:3, :3] @ Jh.T + Jm @ Jm.T * Cf[0, 0]
    R, p = S[:3, :3], S[:3, 3]
    com = R @ c_s + p
    com_std = np.sqrt(np.maximum(np.diag(R @ Cc @ R.T), 0.0))
    return FTPayloadResult(
        InertialParameters(m, com, np.zeros((3, 3))), m_std, com_std, f0, t0,
        np.sqrt(np.diag(Cf)[1:]), np.sqrt(np.diag(Ct)[3:]), cf, ct, spread,
        float(np.sqrt(np.mean(rf ** 2))), float(np.sqrt(np.mean(rt ** 2))), W.shape[0],
        warn_list)


def ft_pose_plan(model, n: int = 6, center=None, seed: int = 0, spread: float = 1.2,
                 z_min: float | None = 0.15, margin: float = 0.1, n_candidates: int = 3000
                 ) -> np.ndarray:
    """Static poses for the F/T method that tilt the sensor in well-spread directions.

    Candidates keep the arm joints near ``center`` and turn the wrist joints (the last three)
    by up to ±``spread`` rad; poses are added greedily to maximise the determinant of the
    (force and torque) information matrix (D-optimal), inside the joint limits and above the
    floor.

    Parameters
    ----------
    model : KinematicModel
    n : int
        Poses (≥ 4).
    center : (n_joints,) array_like, optional
        Arm pose (default: a pose well inside the limits with the flange above the floor).
    seed : int
    spread : float
        Largest wrist rotation away from ``center``, rad.
    z_min : float or None
        Floor clearance of the elbow, wrist and flange, m.

    Returns
    -------
    (n, n_joints) array
        Joint readings, rad / m.
    """
    from calibkit.steps.payload.limits import ExcitationLimits, _center_pose, _clearance_points

    if n < 4:
        raise DataError(f"{n} poses are too few for the F/T method.", where="ft_pose_plan",
                        fix="Ask for at least 4 (6 is a good default).")
    rng = np.random.default_rng(seed)
    nj = model.n_joints
    lim = ExcitationLimits.from_model(model, margin=margin, z_min=z_min)
    c = _center_pose(model, lim, rng) if center is None else np.asarray(center, float)
    wrist = np.arange(nj) >= max(nj - 3, 0)
    cand = np.tile(c, (n_candidates, 1))
    cand[:, wrist] += rng.uniform(-spread, spread, (n_candidates, int(wrist.sum())))
    cand[:, ~wrist] += rng.uniform(-0.15, 0.15, (n_candidates, int((~wrist).sum())))
    ok = np.all((cand >= lim.lower) & (cand <= lim.upper), axis=1)
    if z_min is not None:
        ok &= _clearance_points(model, cand)[..., 2].min(axis=1) >= z_min
    cand = cand[ok]
    if len(cand) < n:
        raise DataError("Too few reachable F/T poses around the centre pose.",
                        where="ft_pose_plan", fix="Give another center or lower z_min.")
    g = np.array(DEFAULT_GRAVITY)
    T = model.fk(cand)
    g_s = np.einsum("nji,j->ni", T[:, :3, :3], g) / 9.81
    blocks = []
    for k in range(len(cand)):
        Af, At = _ft_matrices(g_s[k:k + 1])
        M = np.zeros((6, 10))
        M[:3, :4], M[3:, 4:] = Af, At
        blocks.append(M.T @ M)
    chosen = []
    info = 1e-6 * np.eye(10)
    for _ in range(n):
        best, best_val = None, -np.inf
        for k in range(len(cand)):
            if k in chosen:
                continue
            val = np.linalg.slogdet(info + blocks[k])[1]
            if val > best_val:
                best, best_val = k, val
        chosen.append(best)
        info = info + blocks[best]
    return cand[chosen]
