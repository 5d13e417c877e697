"""The robot's own dynamics and the per-joint nuisance regressors of the torque fit.

:class:`RobotDynamics`: pinocchio dynamics of a calibkit model (built from its URDF, nominal or
calibrated) with a payload slot at the flange (tool frame); it gives the payload's torque
regressor ``τ_payload = J_flange(q)ᵀ · Y_body(v, a − g) · φ`` (``Y_body`` pinocchio's
``frameBodyRegressor``, ``J_flange`` the flange Jacobian in the flange frame) and, in
``method="known"``, the robot's own inverse dynamics. :func:`friction_regressor`: viscous and
Coulomb friction, a torque offset and the reflected rotor inertia, per joint.

Shapes and units: joint arrays (N, n), rad, rad/s, rad/s²; torques N·m; regressors
(N, n, columns).
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import DataError, ModelError
from calibkit.steps.payload.inertia import DEFAULT_GRAVITY


class RobotDynamics:
    """Pinocchio dynamics of a calibkit model, with a payload slot at the flange (tool frame).

    Built from :meth:`KinematicModel.to_urdf_string` (nominal, or calibrated if the model is
    the calibrated one); link inertials come from the model if it has them.

    Parameters
    ----------
    model : calibkit.core.kinematics.KinematicModel
    gravity : (3,) array_like
        Gravity in the base frame, m/s².
    """

    def __init__(self, model, gravity=DEFAULT_GRAVITY):
        import pinocchio as pin

        self.kinematic_model = model
        self.n = model.n_joints
        self.joint_names = list(model.joint_names)
        self.revolute = np.array([t == "revolute" for t in model.joint_types])
        self.has_inertials = model.link_inertials is not None
        try:
            self.model = pin.buildModelFromXML(model.to_urdf_string())
        except Exception as e:  # pinocchio raises RuntimeError / ValueError
            raise ModelError(f"pinocchio cannot build the model's URDF: {e}",
                             where=f"model {model.name}", fix="Check the robot model.") from None
        self.gravity = np.asarray(gravity, float).reshape(3)
        self.model.gravity = pin.Motion(self.gravity, np.zeros(3))
        self.data = self.model.createData()
        self._iq = [self.model.joints[self.model.getJointId(j)].idx_q for j in self.joint_names]
        self._iv = [self.model.joints[self.model.getJointId(j)].idx_v for j in self.joint_names]
        self.tool_fid = self.model.getFrameId("tool")

    def _full(self, x: np.ndarray) -> np.ndarray:
        """(N, n) joint values in model.joint_names order -> (N, nq) pinocchio vectors."""
        out = np.zeros((x.shape[0], self.model.nq))
        out[:, self._iq] = x
        return out

    def _check(self, q, qd=None, qdd=None):
        q = np.atleast_2d(np.asarray(q, float))
        qd = np.zeros_like(q) if qd is None else np.atleast_2d(np.asarray(qd, float))
        qdd = np.zeros_like(q) if qdd is None else np.atleast_2d(np.asarray(qdd, float))
        if q.shape[1] != self.n or qd.shape != q.shape or qdd.shape != q.shape:
            raise DataError(f"Joint arrays have shapes {q.shape}, {qd.shape}, {qdd.shape}; "
                            f"expected (N, {self.n}) each.", where=f"joints {self.joint_names}",
                            fix="Pass one column per joint, in model.joint_names order.")
        return q, qd, qdd

    def payload_regressor(self, q, qd=None, qdd=None) -> np.ndarray:
        """Joint torques per unit of each payload parameter.

        ``τ_payload = Y @ φ`` with φ the payload's 10 dynamic parameters in the flange frame
        (:attr:`InertialParameters.phi`), from pinocchio's ``frameBodyRegressor`` after RNEA
        and the flange Jacobian (``LOCAL``).

        Parameters
        ----------
        q, qd, qdd : (N, n) array_like
            Joint positions (rad / m), velocities and accelerations (default zero: static).

        Returns
        -------
        (N, n, 10) array
            N·m (N) per parameter unit.
        """
        import pinocchio as pin

        q, qd, qdd = self._check(q, qd, qdd)
        m, d, fid = self.model, self.data, self.tool_fid
        out = np.empty((q.shape[0], self.n, 10))
        Q, V, A = self._full(q), self._full(qd), self._full(qdd)
        for k in range(q.shape[0]):
            qk = Q[k]
            pin.rnea(m, d, qk, V[k], A[k])
            Y = pin.frameBodyRegressor(m, d, fid)
            J = pin.computeFrameJacobian(m, d, qk, fid, pin.LOCAL)
            out[k] = (J.T @ Y)[self._iv]
        return out

    def robot_torques(self, q, qd=None, qdd=None) -> np.ndarray:
        """Rigid-body inverse dynamics of the robot alone (no payload, no friction), (N, n).

        Raises
        ------
        ModelError
            The model has no link inertials (use the loaded-minus-unloaded method).
        """
        import pinocchio as pin

        if not self.has_inertials:
            raise ModelError(f"Model {self.kinematic_model.name!r} has no link inertials, so "
                             "its own dynamics are unknown.", where="RobotDynamics",
                             fix="Record an unloaded run of the same trajectory and use "
                                 "method='difference', or add masses to the model.")
        q, qd, qdd = self._check(q, qd, qdd)
        out = np.empty_like(q)
        Q, V, A = self._full(q), self._full(qd), self._full(qdd)
        for k in range(q.shape[0]):
            out[k] = pin.rnea(self.model, self.data, Q[k], V[k], A[k])[self._iv]
        return out


def friction_regressor(qd, qdd=None, terms=("viscous", "coulomb", "offset"),
                       coulomb_velocity: float = 0.0) -> np.ndarray:
    """Per-joint nuisance regressor: viscous, Coulomb friction, torque offset, rotor inertia.

    Parameters
    ----------
    qd : (N, n) array
        Joint velocities, rad/s.
    qdd : (N, n) array, optional
        Joint accelerations (needed for the ``"armature"`` term), rad/s².
    terms : sequence of {"viscous", "coulomb", "offset", "armature"}
    coulomb_velocity : float
        0 for ``sign(q̇)``; else ``tanh(q̇ / coulomb_velocity)`` (smooth, for trajectory design).

    Returns
    -------
    (N, n, n * len(terms)) array
        Column ``j * len(terms) + t`` acts on joint j only.
    """
    qd = np.atleast_2d(qd)
    N, n = qd.shape
    cols = []
    for t in terms:
        if t == "viscous":
            cols.append(qd)
        elif t == "coulomb":
            cols.append(np.sign(qd) if coulomb_velocity <= 0 else np.tanh(qd / coulomb_velocity))
        elif t == "offset":
            cols.append(np.ones_like(qd))
        elif t == "armature":
            if qdd is None:
                raise ValueError("the armature term needs qdd")
            cols.append(np.atleast_2d(qdd))
        else:
            raise ValueError(f"unknown friction term {t!r}")
    T = len(terms)
    out = np.zeros((N, n, n * T))
    for j in range(n):
        for ti, c in enumerate(cols):
            out[:, j, j * T + ti] = c[:, j]
    return out
