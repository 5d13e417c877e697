"""The identification problem of a plan: its unknowns, their Jacobian, the noise.

The unknowns are those identification estimates (:func:`calibkit.core.identification.identify`): the
model parameters of the level (:func:`calibkit.core.identification.level_parameters`), one compliance per
joint for ``full+compliance``, the instrument frame (6) and the target offsets (3 per point),
reduced to the identifiable subset with
:func:`calibkit.core.observability.identifiable_subset` (instrument and target columns always
kept) — the same choice identification makes. Each pose contributes 3 rows per target point of
the residual Jacobian, weighted by 1/σ of the instrument's error model; the real noise adds
the robot's own (:class:`~calibkit.steps.collect.poses.robot_noise.RobotNoise`), so the covariance of a plan
is the sandwich form.

Shapes and units: Jacobians (N, K, 3, U) m per unit of each unknown (SI), whitened ones
(N, 3K, U); covariances in SI units.
"""

from __future__ import annotations

import numpy as np

from calibkit.core import observability
from calibkit.core.errors import CalibkitError
from calibkit.core.identification import (INSTRUMENT_PARAMS, LEVELS, describe_param, gravity_torques,
                               level_parameters)
from calibkit.core.kinematics import KinematicModel
from calibkit.steps.collect.poses.robot_noise import RobotNoise


def _cross_cols(W, lever):
    """ω × r for each column ω of W (N, 3, m) and lever r (N, K, 3) → (N, K, 3, m)."""
    wx, wy, wz = W[:, None, 0, :], W[:, None, 1, :], W[:, None, 2, :]
    rx, ry, rz = lever[..., 0, None], lever[..., 1, None], lever[..., 2, None]
    return np.stack([wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx], axis=2)


class IdentificationDesign:
    """The identification problem of a plan: unknowns, their Jacobian, the noise.

    The Jacobian is that of :func:`calibkit.core.identification.identify`'s residual
    ``e = tool2base(q)·target − instrument2base·p`` at the nominal model, the rough instrument
    frame and target offsets, with the instrument columns taken at the predicted points; the
    unknowns are ``level_parameters(model, level)`` (+ compliances) + instrument frame +
    target offsets, reduced by :meth:`fit_identifiable` exactly as identify reduces them.

    Parameters
    ----------
    model : KinematicModel
        Nominal model.
    level : str
        Identification level, one of :data:`calibkit.core.identification.LEVELS`.
    instrument : TrackerSetup or CameraSetup
    payload_kg : float
        Declared payload (compliance level), kg.
    payload_com : (3,) array_like
        Its centre of mass in the tool frame, m.
    robot_noise : RobotNoise, optional
        The robot's own noise (default none).
    """

    def __init__(self, model: KinematicModel, level: str, instrument, payload_kg: float = 0.0,
                 payload_com=(0.0, 0.0, 0.0), robot_noise: RobotNoise | None = None):
        if level not in LEVELS:
            raise CalibkitError(f"Unknown identification level {level!r}.",
                                fix=f"Use one of {list(LEVELS)}.")
        self.model, self.level, self.instrument = model, level, instrument
        self.payload_kg, self.payload_com = float(payload_kg), np.asarray(payload_com, float)
        self.robot_noise = robot_noise if robot_noise is not None else RobotNoise()
        self.model_names = level_parameters(model, level)
        idx = {nm: k for k, nm in enumerate(model.param_names)}
        self._model_idx = np.array([idx[nm] for nm in self.model_names], int)
        self.compliance = level == "full+compliance"
        K = len(instrument.target_offset)
        self.n_points = K
        comp = [f"{j}.compliance" for j in model.joint_names] if self.compliance else []
        targets = [f"target{k + 1}.{a}" for k in range(K) for a in "xyz"]
        self.all_names = self.model_names + comp + list(INSTRUMENT_PARAMS) + targets
        self.frames_mask = np.array([nm.startswith(("instrument.", "target"))
                                     for nm in self.all_names])
        self.keep = np.ones(len(self.all_names), bool)
        self.removed: dict = {}
        self.scale = np.ones(len(self.all_names))

    @property
    def names(self) -> list[str]:
        """Names of the kept unknowns (what identification will estimate)."""
        return [nm for nm, k in zip(self.all_names, self.keep) if k]

    def jacobian(self, q, kept: bool = True) -> np.ndarray:
        """Unweighted residual Jacobian, (N, K, 3, U) m per unit of each unknown."""
        m = self.model
        q = m._check_q(q)
        N, K = len(q), self.n_points
        T = m.fk(q)
        R, p0 = T[:, :3, :3], T[:, :3, 3]
        t = self.instrument.target_offset
        pts = np.einsum("nij,kj->nki", R, t) + p0[:, None]
        lever = pts - p0[:, None]
        cols = []
        if len(self._model_idx):
            Jp = m.identification_jacobian(q, kind="pose").reshape(N, 6, -1)[:, :, self._model_idx]
            cols.append(Jp[:, None, :3] + _cross_cols(Jp[:, 3:], lever))
        if self.compliance:
            tau = gravity_torques(m, q, self.payload_kg, self.payload_com)
            Jq = m.joint_jacobian(q)
            cols.append((Jq[:, None, :3] + _cross_cols(Jq[:, 3:], lever)) * tau[:, None, None, :])
        inst = self.instrument.instrument2base()
        R0, t0 = inst[:3, :3], inst[:3, 3]
        Ji = np.empty((N, K, 3, 6))
        Ji[..., :3] = -R0
        rel = pts - t0
        for k in range(3):  # d(inst · δ · p)/dδ at δ = 0, p at the prediction
            Ji[..., 3 + k] = -np.cross(R0[:, k], rel)
        cols.append(Ji)
        Jt = np.zeros((N, K, 3, 3 * K))
        for k in range(K):
            Jt[:, k, :, 3 * k:3 * k + 3] = R
        cols.append(Jt)
        J = np.concatenate(cols, axis=3)
        return J[..., self.keep] if kept else J

    def sigma_stated(self, q) -> np.ndarray:
        """σ per axis the instrument will state (identification's weights), (N, K) m."""
        T = self.model.fk(q)
        pts = (np.einsum("nij,kj->nki", T[:, :3, :3], self.instrument.target_offset)
               + T[:, None, :3, 3])
        return self.instrument.sigma(pts)

    def point_joint_jacobian(self, q) -> np.ndarray:
        """Jacobian of the target points w.r.t. the joints, (N, K, 3, n) m/rad."""
        q = self.model._check_q(q)
        T = self.model.fk(q)
        lever = np.einsum("nij,kj->nki", T[:, :3, :3], self.instrument.target_offset)
        Jq = self.model.joint_jacobian(q)
        return Jq[:, None, :3] + _cross_cols(Jq[:, 3:], lever)

    def noise_cov(self, q) -> np.ndarray:
        """Covariance of the real measurement error of each pose, (N, 3K, 3K) m²: the
        instrument's stated σ, the robot's isotropic point noise and its joint noise
        (common to all the pose's target points)."""
        q = self.model._check_q(q)
        N, K = len(q), self.n_points
        var = self.sigma_stated(q) ** 2 + float(self.robot_noise.point_std) ** 2  # (N, K)
        cov = np.zeros((N, 3 * K, 3 * K))
        idx = np.arange(3 * K)
        cov[:, idx, idx] = np.repeat(var, 3, axis=1)
        js = np.broadcast_to(np.asarray(self.robot_noise.joint_std, float), (self.model.n_joints,))
        if np.any(js > 0):
            Jq = self.point_joint_jacobian(q).reshape(N, 3 * K, -1) * js
            cov += Jq @ Jq.transpose(0, 2, 1)
        return cov

    def weighted(self, q, kept: bool = True) -> np.ndarray:
        """Jacobian whitened by the real noise (Σ^-1/2 J per pose): (N, 3K, U)."""
        q = self.model._check_q(q)
        J = self.jacobian(q, kept).reshape(len(q), 3 * self.n_points, -1)
        L = np.linalg.cholesky(self.noise_cov(q))
        return np.linalg.solve(L, J)

    def fit_identifiable(self, q, rtol: float = 1e-6, max_poses: int = 1000) -> dict:
        """Choose the identifiable unknowns over poses ``q`` (typically all candidates).

        Uses :func:`calibkit.core.observability.identifiable_subset` with identification's
        settings (instrument and target columns kept, compliance magnitude 1e-5 rad/(N·m)),
        on the Jacobian weighted by the stated σ as identification weights it (over at most
        ``max_poses`` evenly spread poses of ``q``). Also fixes the column scale used by the
        selection. Returns the removed unknowns with reasons.
        """
        q = self.model._check_q(q)
        J = self.jacobian(q, kept=False)
        w = 1.0 / self.sigma_stated(q)
        sub = np.linspace(0, len(q) - 1, min(len(q), max_poses)).astype(int)
        Jw = (J[sub] * w[sub, :, None, None]).reshape(-1, len(self.all_names))
        magnitude = np.array([1e-5 if nm.endswith(".compliance") else 1.0 for nm in self.all_names])
        keep, removed = observability.identifiable_subset(
            Jw, self.all_names, rtol=rtol, always_keep=self.frames_mask, describe=describe_param,
            magnitude=magnitude)
        self.keep, self.removed = keep, removed
        Jt = self.weighted(q[sub])
        s = np.sqrt(np.mean(np.sum(Jt ** 2, axis=1), axis=0))
        self.scale = np.where(s > 0, s, 1.0)
        return removed

    def scaled(self, q) -> np.ndarray:
        """Weighted Jacobian with the fixed column scale: (N, 3K, U), ~unit information/pose."""
        return self.weighted(q) / self.scale

    def covariance(self, q) -> np.ndarray:
        """Expected covariance of the kept unknowns from a plan q, (U, U) SI units.

        Identification weights by the stated σ (weights w); the real noise Σ is larger when
        the robot scatters too, so the covariance is the sandwich
        ``A⁻¹ B A⁻¹`` with ``A = Σ Jᵀ w J`` and ``B = Σ Jᵀ w Σ w J``.
        """
        q = self.model._check_q(q)
        N, r = len(q), 3 * self.n_points
        J = self.jacobian(q).reshape(N, r, -1) / self.scale
        w = np.repeat(1.0 / self.sigma_stated(q) ** 2, 3, axis=1)  # (N, r)
        wJ = J * w[:, :, None]
        A = np.einsum("nru,nrv->uv", J, wJ)
        B = np.einsum("nru,nrs,nsv->uv", wJ, self.noise_cov(q), wJ)
        Ainv = np.linalg.pinv(A, rcond=1e-12, hermitian=True)
        Cs = Ainv @ B @ Ainv
        return Cs / np.outer(self.scale, self.scale)

    def workspace_weight(self, q_ws) -> np.ndarray:
        """W with mean predicted variance = tr(W · Minv_scaled), (U, U) m²."""
        Jw = self.jacobian(q_ws)[:, 0] / self.scale  # point 1, unweighted, (W, 3, U)
        return np.einsum("wru,wrv->uv", Jw, Jw) / len(q_ws)
