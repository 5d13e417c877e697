"""The robot's own non-repeatable error, and its estimate from a repeatability test.

Identification weights the data by the instrument's stated σ only; the selection and the
forecast also count the robot's own scatter (:class:`RobotNoise`: a joint σ the encoders do not
see, mapped through the joint Jacobian, and an isotropic point σ). The two estimators read an
ISO 9283 RP-style test (each pose visited several times, unidirectional approach, measured with
the instrument): :func:`point_repeatability_std` from the points alone,
:func:`joint_repeatability_std` from the points and the logged joint readings.

Shapes and units: repeated points (P, R, 3) m, readings (P, R, n) rad / m; σ in rad (joint)
and m per axis (point).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibkit.core.errors import DataError
from calibkit.core.kinematics import KinematicModel


@dataclass
class RobotNoise:
    """The robot's own non-repeatable error, which adds to the instrument's noise.

    Identification weights the data by the instrument's stated σ only; the forecast and the
    selection also count this noise (the plan should not favour poses where the robot itself
    scatters most, typically stretched-out ones).

    Parameters
    ----------
    joint_std : float or (n,) array_like
        σ of each joint's error that its encoder does not see (repeatability, quantisation),
        rad / m; mapped to the target through the joint Jacobian, so it grows with the reach.
        :func:`joint_repeatability_std` estimates it from a repeatability test.
    point_std : float
        An isotropic σ per axis at the target, m (e.g. from a data-sheet ISO 9283 RP:
        σ ≈ RP / (3 √3)).
    """

    joint_std: float | np.ndarray = 0.0
    point_std: float = 0.0

    def describe(self) -> dict:
        return {"joint_std_urad": (np.asarray(self.joint_std, float) * 1e6).tolist(),
                "point_std_mm": float(self.point_std) * 1e3}


def _repeat_arrays(points, stated_std):
    p = np.asarray(points, float)
    if p.ndim != 3 or p.shape[2] != 3:
        raise DataError(f"Repeated measurements must be (poses, repeats, 3), got {p.shape}.",
                        where="repeatability test",
                        fix="give the points as (poses, repeats, 3) in m.")
    ok = np.all(np.isfinite(p), axis=2)
    if np.sum(np.maximum(ok.sum(axis=1) - 1, 0)) < 2:
        raise DataError("Need at least two repeated measurements of a pose.",
                        where="repeatability test", fix="Visit each pose several times.")
    s = (np.zeros(ok.shape) if stated_std is None
         else np.broadcast_to(np.asarray(stated_std, float), ok.shape))
    return p, ok, s


def point_repeatability_std(points, stated_std=None) -> float:
    """The robot's own point scatter, σ per axis (m), from repeated visits of the same poses.

    An ISO 9283 RP-style test (e.g. 5 poses × 30 cycles, unidirectional approach) measured
    with the instrument: the pooled per-axis variance about each pose's mean, less the
    instrument's own stated variance. Use it as ``RobotNoise(point_std=...)`` when the joint
    readings of the test are not at hand (else prefer :func:`joint_repeatability_std`).

    Parameters
    ----------
    points : (P, R, 3) array_like
        R measurements of each of P poses, m (NaN rows — drop-outs — are ignored).
    stated_std : float or (P, R) array_like, optional
        The instrument's stated σ per axis of each measurement, m.

    Returns
    -------
    float, m (0 when the scatter is within the instrument's noise).
    """
    p, ok, s = _repeat_arrays(points, stated_std)
    num = den = 0.0
    for k in range(len(p)):
        x = p[k, ok[k]]
        if len(x) < 2:
            continue
        num += np.sum((x - x.mean(axis=0)) ** 2) - 3 * (len(x) - 1) * np.mean(s[k, ok[k]] ** 2)
        den += 3 * (len(x) - 1)
    return float(np.sqrt(max(num / den, 0.0)))


def joint_repeatability_std(model: KinematicModel, q, points, stated_std=None,
                            target_offset=(0.0, 0.0, 0.0),
                            encoder_resolution: float = 0.0) -> float:
    """σ of the joint error the encoders do not see (rad), from a repeatability test.

    At each pose the measured point scatters by
    ``tr S = 3 σ_inst² + tr(J S_q Jᵀ) + σ² tr(J Jᵀ)``
    (S the point covariance, S_q that of the logged joint readings, J the target's joint
    Jacobian on the nominal model): the readings' own variation is explained, the rest is the
    robot noise identification will see. σ is the pooled least-squares solution over the poses
    (one σ for every joint). The readings' quantisation hides part of it: give the encoder
    resolution (or the smallest step seen in the readings) to add it back (res²/12, twice).

    Parameters
    ----------
    model : KinematicModel
        Nominal model.
    q : (P, R, n) array_like
        Joint readings of every visit, rad / m.
    points : (P, R, 3) array_like
        Measured target positions, m (any instrument frame: only traces are used).
    stated_std : float or (P, R) array_like, optional
        The instrument's stated σ per axis, m.
    target_offset : (3,) array_like
        Rough target position in the tool frame, m.
    encoder_resolution : float
        rad.

    Returns
    -------
    float, rad — use as ``RobotNoise(joint_std=...)``.
    """
    p, ok, s = _repeat_arrays(points, stated_std)
    q = np.asarray(q, float)
    if q.shape[:2] != p.shape[:2] or q.shape[2] != model.n_joints:
        raise DataError(f"Joint readings of shape {q.shape} do not match the points "
                        f"{p.shape[:2]} × {model.n_joints} joints.", where="repeatability test",
                        fix="give one joint reading (rad) per repeated pose.")
    t = np.asarray(target_offset, float).reshape(3)
    num = den = 0.0
    for k in range(len(p)):
        x, qk = p[k, ok[k]], q[k, ok[k]]
        if len(x) < 2:
            continue
        qm = qk.mean(axis=0)[None]
        T = model.fk(qm)[0]
        Jq = model.joint_jacobian(qm)[0]
        J = Jq[:3] + np.cross(Jq[3:].T, T[:3, :3] @ t).T
        Sx = np.cov(x.T, ddof=1)
        Sq = np.atleast_2d(np.cov(qk.T, ddof=1))
        m = len(x) - 1
        num += m * (np.trace(Sx) - 3 * np.mean(s[k, ok[k]] ** 2) - np.trace(J @ Sq @ J.T))
        den += m * np.trace(J @ J.T)
    var = max(num / den, 0.0) + 2 * encoder_resolution ** 2 / 12.0
    return float(np.sqrt(var))
