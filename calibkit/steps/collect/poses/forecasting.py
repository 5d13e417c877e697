"""The accuracy forecast of a plan, before measuring, and its comparison with what was achieved.

The expected parameter covariance of the plan (with identification's own weights, the sandwich
form when the robot's repeatability adds noise the instrument does not state) is propagated to
the position error of the calibrated model at workspace poses: a map of predicted RMS errors,
their RMS and 95th percentile, and the RMS a hold-out validation measured with the same
instrument should report (model error plus the validation's own measurement noise). After
identification, :meth:`Forecast.compare` sets the forecast against what was achieved.

Units: the map and its statistics in mm (target point 1), workspace poses (W, n) rad / m,
points (W, 3) m in the base frame, parameter σ in SI units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibkit.steps.collect.poses.design import IdentificationDesign


@dataclass
class Forecast:
    """Predicted position error of the calibrated model, before measuring.

    Attributes
    ----------
    workspace_q : (W, n) array
        Poses of the map, rad / m.
    points : (W, 3) array
        Where target point 1 is at those poses (nominal model, base frame), m — for drawing
        the map.
    map_mm : (W,) array
        Predicted RMS of the position-error norm of target point 1 at each pose, mm (the
        calibrated model's error caused by the plan's measurement noise).
    rms_mm, p95_mm : float
        RMS and 95th percentile of that error over the workspace (p95 of the error norm over
        poses and noise, by a fixed-seed sampling of the predicted Gaussians).
    validation_rms_mm, validation_p95_mm : float
        What a hold-out validation at these poses, measured with the same instrument, should
        report: the model error plus the validation's own measurement noise.
    robot_noise_rms_mm : float
        RMS of the robot's own noise at these poses (:class:`RobotNoise`): what even a
        perfect model misses, given the joint readings.
    param_std : dict
        Expected standard deviation of each estimated unknown (SI).
    covariance : (U, U) array
    names : list of str
    """

    workspace_q: np.ndarray
    points: np.ndarray
    map_mm: np.ndarray
    rms_mm: float
    p95_mm: float
    validation_rms_mm: float
    validation_p95_mm: float
    robot_noise_rms_mm: float
    param_std: dict
    covariance: np.ndarray
    names: list
    design: IdentificationDesign = field(repr=False)

    def at(self, q) -> "Forecast":
        """The same plan's forecast at other workspace poses ``q`` (W, n)."""
        return _forecast_from_cov(self.design, self.covariance, q)

    def compare(self, result, ms) -> dict:
        """Forecast vs achieved on a measured hold-out set.

        Parameters
        ----------
        result : calibkit.core.identification.IdentificationResult
        ms : MeasurementSet
            Hold-out poses (not used in the fit).

        Returns
        -------
        dict: ``forecast_rms_mm`` and ``forecast_p95_mm`` (validation forecast at the measured
        poses), ``achieved_rms_mm``, ``achieved_p95_mm``, ``ratio_rms`` (achieved/forecast),
        ``model_error_rms_mm`` (forecast without the validation noise).
        """
        f = self.at(ms.q)
        ev = result.evaluate(ms)
        return {"forecast_rms_mm": f.validation_rms_mm, "forecast_p95_mm": f.validation_p95_mm,
                "model_error_rms_mm": f.rms_mm, "achieved_rms_mm": ev["rms_mm"],
                "achieved_p95_mm": ev["p95_mm"],
                "ratio_rms": ev["rms_mm"] / f.validation_rms_mm if f.validation_rms_mm else np.nan}

    def summary(self) -> dict:
        return {"n_workspace_poses": int(len(self.workspace_q)), "rms_mm": self.rms_mm,
                "p95_mm": self.p95_mm, "max_mm": float(self.map_mm.max()),
                "validation_rms_mm": self.validation_rms_mm,
                "validation_p95_mm": self.validation_p95_mm,
                "robot_noise_rms_mm": self.robot_noise_rms_mm}


def _p95(cov3, draws=200):
    """95th percentile of |e| over poses for e ~ N(0, cov3[w]) (W, 3, 3), fixed-seed."""
    z = np.random.default_rng(20240917).standard_normal((len(cov3), draws, 3))
    lam, V = np.linalg.eigh(cov3)
    L = V * np.sqrt(np.clip(lam, 0, None))[:, None, :]
    e = np.einsum("wij,wdj->wdi", L, z)
    return float(np.percentile(np.linalg.norm(e, axis=2), 95))


def _forecast_from_cov(design, C, q_ws) -> Forecast:
    q_ws = design.model._check_q(q_ws)
    J = design.jacobian(q_ws)[:, 0]  # (W, 3, U), point 1 as evaluate() reports it
    cov3 = np.einsum("wru,uv,wsv->wrs", J, C, J)
    var = np.trace(cov3, axis1=1, axis2=2)
    noise = design.noise_cov(q_ws)[:, :3, :3]  # point 1: the hold-out's own measurement error
    cov_val = cov3 + noise
    inst_var = 3 * design.sigma_stated(q_ws)[:, 0] ** 2
    robot_var = np.clip(np.trace(noise, axis1=1, axis2=2) - inst_var, 0, None)
    sd = np.sqrt(np.clip(np.diag(C), 0, None))
    T = design.model.fk(q_ws)
    pts = T[:, :3, :3] @ design.instrument.target_offset[0] + T[:, :3, 3]
    return Forecast(
        workspace_q=q_ws, points=pts, map_mm=np.sqrt(var) * 1e3,
        rms_mm=float(np.sqrt(var.mean()) * 1e3),
        p95_mm=_p95(cov3) * 1e3,
        validation_rms_mm=float(np.sqrt(np.mean(np.trace(cov_val, axis1=1, axis2=2))) * 1e3),
        validation_p95_mm=_p95(cov_val) * 1e3,
        robot_noise_rms_mm=float(np.sqrt(robot_var.mean()) * 1e3),
        param_std=dict(zip(design.names, sd.tolist())), covariance=C, names=design.names,
        design=design)


def forecast(design: IdentificationDesign, q_plan, workspace_q) -> Forecast:
    """Accuracy forecast of a plan over workspace poses.

    Parameters
    ----------
    design : IdentificationDesign
    q_plan : (N, n) array
        The fitting plan, rad / m.
    workspace_q : (W, n) array
        Where the accuracy matters (e.g. the hold-out plan, or the production poses).

    Returns
    -------
    Forecast
    """
    return _forecast_from_cov(design, design.covariance(design.model._check_q(q_plan)),
                              workspace_q)
