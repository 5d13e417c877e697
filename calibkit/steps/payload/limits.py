"""Limits of an excitation or pose plan and the pose helpers shared by the torque and F/T
methods: :class:`ExcitationLimits` (joint range, speed, acceleration, floor clearance), the
floor-clearance points and a centre pose well inside the limits.

They sit in :mod:`calibkit.steps.payload` so that :mod:`calibkit.steps.payload.excitation` (which uses the payload
regressor) imports the payload package and never the other way round.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibkit.core.errors import DataError, ModelError

__all__ = ["ExcitationLimits"]


@dataclass(frozen=True)
class ExcitationLimits:
    """What the excitation trajectory must respect.

    Attributes
    ----------
    lower, upper : (n,) arrays
        Joint position limits, rad / m (already including any safety margin).
    max_velocity, max_acceleration : (n,) arrays
        rad/s (m/s), rad/s² (m/s²).
    z_min : float or None
        Minimum height above the base plane of the elbow, the wrist joints and the flange, m
        (frames 3 … n and the tool of ``model.joint_frames``); None: no floor check.
    """

    lower: np.ndarray
    upper: np.ndarray
    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    z_min: float | None = 0.15

    def __post_init__(self):
        for name in ("lower", "upper", "max_velocity", "max_acceleration"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), float).ravel().copy())
        n = self.lower.size
        if any(getattr(self, k).size != n for k in ("upper", "max_velocity", "max_acceleration")):
            raise ModelError("ExcitationLimits arrays must all have one value per joint.",
                             where="ExcitationLimits", fix="Give n values for each limit.")
        if np.any(self.upper <= self.lower) or np.any(self.max_velocity <= 0) or np.any(
                self.max_acceleration <= 0):
            raise ModelError("ExcitationLimits need lower < upper and positive velocity and "
                             "acceleration limits.", where="ExcitationLimits",
                             fix="Check the joint limits and the speed settings.")

    @classmethod
    def from_model(cls, model, max_velocity=None, max_acceleration=None, margin: float = 0.1,
                   z_min: float | None = 0.15) -> "ExcitationLimits":
        """Limits from a model's joint limits shrunk by ``margin`` (rad / m).

        Parameters
        ----------
        model : calibkit.core.kinematics.KinematicModel
        max_velocity, max_acceleration : float or (n,) array_like, optional
            rad/s (m/s), rad/s² (m/s²). Default: 1.2 rad/s and 3 rad/s² on the arm joints,
            2.5 rad/s and 10 rad/s² on the last three (wrist) joints, whose accelerations carry
            the payload's inertia into the torques and whose motion moves little mass;
            0.25 m/s and 1 m/s² on prismatic joints. A fenced cell (this is not a
            collaborative speed: check the cell's layout and lower them where needed).
        margin : float
            Distance kept from each joint limit.
        z_min : float or None
            Floor clearance, m.
        """
        n = model.n_joints
        lo = np.asarray(model.lower, float) + margin
        hi = np.asarray(model.upper, float) - margin
        wrist = np.arange(n) >= max(n - 3, 1)
        prism = np.array([t == "prismatic" for t in model.joint_types])
        v_def = np.where(prism, 0.25, np.where(wrist, 2.5, 1.2))
        a_def = np.where(prism, 1.0, np.where(wrist, 10.0, 3.0))
        v = v_def if max_velocity is None else np.broadcast_to(
            np.asarray(max_velocity, float), (n,))
        a = a_def if max_acceleration is None else np.broadcast_to(
            np.asarray(max_acceleration, float), (n,))
        return cls(lo, hi, v, a, z_min)

    def to_dict(self) -> dict:
        return {"lower": self.lower.tolist(), "upper": self.upper.tolist(),
                "max_velocity": self.max_velocity.tolist(),
                "max_acceleration": self.max_acceleration.tolist(), "z_min": self.z_min}


def _clearance_points(model, q) -> np.ndarray:
    """(N, K, 3) points whose height is checked: frame origins 3 … n and the tool."""
    F = model.joint_frames(np.atleast_2d(q))
    idx = list(range(min(3, F.shape[1] - 1), F.shape[1]))
    return F[:, idx][:, :, :3, 3]


def _center_pose(model, limits: ExcitationLimits, rng) -> np.ndarray:
    """A start pose inside the limits with the arm well above the floor."""
    lo, hi = limits.lower, limits.upper
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    cand = mid + rng.uniform(-0.6, 0.6, (4000, lo.size)) * half
    score = np.min(1.0 - np.abs(cand - mid) / half, axis=1)
    if limits.z_min is not None:
        z = _clearance_points(model, cand)[..., 2].min(axis=1) - limits.z_min
        score = np.where(z > 0.25, score + np.minimum(z, 0.6), -np.inf)
    if not np.isfinite(score.max()):
        raise DataError("No pose inside the joint limits keeps the arm above the floor "
                        "clearance.", where="design_excitation",
                        fix="Lower limits.z_min or widen the joint limits.")
    return cand[int(np.argmax(score))]
