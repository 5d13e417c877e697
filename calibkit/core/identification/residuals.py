"""The weighted residuals of an identification problem and their analytic Jacobian.

:class:`_Residuals` is the part of :class:`~calibkit.core.identification.problem._Problem` that maps the
unknown vector to positions (and, with a 6-DoF probe, rotation vectors) and differentiates them:
model parameters through the identification Jacobian, compliances through the joint Jacobian,
the instrument frame δ, the target offsets and the target's orientation.
"""

from __future__ import annotations

import numpy as np

from calibkit.core import se3
from calibkit.core.kinematics import _cross, delta_transform


class _Residuals:
    """Residuals and Jacobian of :class:`~calibkit.core.identification.problem._Problem` (a mixin: the
    attributes are set by its ``__init__``)."""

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


def _delta_and_jac(T0, delta, p, want_jac=True):
    """``T0 · δ · p`` for points p (M, 3) and its derivative w.r.t. δ (M, 3, 6).

    δ = Tx Ty Tz Rx Ry Rz, as in :mod:`calibkit.core.kinematics`.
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


def _cross_columns(W, lever):
    """ω × r for each column ω of W (N, 3, m) and each lever r (N, K, 3) → (N, K, 3, m)."""
    wx, wy, wz = W[:, None, 0, :], W[:, None, 1, :], W[:, None, 2, :]
    rx, ry, rz = lever[..., 0, None], lever[..., 1, None], lever[..., 2, None]
    return np.stack([wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx], axis=2)
