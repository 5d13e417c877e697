"""The outcome of an identification: :class:`IdentificationResult` (predictions, evaluation on
other poses, summary), and the stage of :class:`~calibkit.core.identification.problem._Problem` that builds
it at the solution (covariance, conditioning, outliers, training statistics)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibkit.core import observability
from calibkit.core import se3
from calibkit.core.errors import CalibkitError, DataError
from calibkit.core.identification.checks import _check_joint_names
from calibkit.core.identification.choice import validity_region
from calibkit.core.identification.compliance import gravity_torques
from calibkit.core.identification.priors import data_share, log_evidence
from calibkit.core.identification.stats import orientation_error_stats, position_error_stats
from calibkit.core.kinematics import KinematicModel, delta_transform
from calibkit.core.measurements import MeasurementSet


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
    validity: dict = field(default_factory=dict)  # joint -> [min, max] of the training poses
    priors: dict | None = None  # the tolerance priors used (drawing units), None = none
    prior_std: dict = field(default_factory=dict)  # name -> prior σ (m, rad) of each estimated
    data_share: dict = field(default_factory=dict)  # name -> 1 − σ²_post/σ²_prior (prior'd only)
    log_evidence: float = float("nan")  # Laplace log marginal likelihood (with priors), nats

    def predict_points(self, q: np.ndarray, points=None) -> np.ndarray:
        """Predicted target points in the instrument frame, (N, K, 3) m, with compliance.

        ``points`` (K, 3), m in the tool frame: other known points instead of the fitted
        targets (an evaluation set measured with another probe point)."""
        q_eff = self._q_eff(q)
        T = self.model.fk(q_eff)
        t2t = self.target2tool if points is None else np.atleast_2d(np.asarray(points, float))
        pts = np.einsum("nij,kj->nki", T[:, :3, :3], t2t) + T[:, None, :3, 3]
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

    def evaluate(self, ms: MeasurementSet, reregister: bool = False, points=None) -> dict:
        """Position-error statistics of this calibration on another measurement set.

        Parameters
        ----------
        ms : MeasurementSet
            Poses not used in the fit (hold-out).
        reregister : bool
            Refit only the instrument frame and target offsets on ``ms`` (for data taken with a
            re-placed instrument); the kinematic parameters stay as identified.
        points : (K, 3) array_like, optional
            The set's own target point(s), known in the tool frame, m (one per measured point
            of ``ms``), instead of the training targets: an evaluation set measured with
            another probe point. The instrument frame stays the training one.

        Returns
        -------
        dict: statistics of point 1 (see :func:`position_error_stats`) plus
        ``rms_mm_all_points`` when ``ms`` has several points.
        """
        from calibkit.core.identification.api import identify  # api builds results: imported when used

        _check_joint_names(self.model, ms)
        res = self
        if points is not None:
            points = np.atleast_2d(np.asarray(points, float))
            if points.shape != (ms.n_points, 3) or not np.all(np.isfinite(points)):
                raise DataError(f"Evaluation points of shape {points.shape} for a set with "
                                f"{ms.n_points} measured point(s).", where=ms.source or "eval set",
                                fix="Give one finite (x, y, z) in the tool frame (m) per "
                                    "measured point.")
            if reregister:
                raise CalibkitError("Known evaluation points and re-registration exclude each "
                                    "other (re-registration refits the target offsets).",
                                    fix="Use one of them.")
        if reregister:
            res = identify(self.model, ms, level="frames", compliance=self.compliance,
                           payload_kg=self.payload_kg, payload_com=self.payload_com,
                           check=False, _nominal_for_gravity=self.nominal)
        err = res.predict_points(ms.q, points) - ms.points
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
            "validity_region": dict(self.validity),
            "priors": self.priors,
            "prior_std": {k: float(v) for k, v in self.prior_std.items()},
            "data_share": {k: float(v) for k, v in self.data_share.items()},
            "log_evidence": self.log_evidence,
        }


class _ResultStage:
    """The last stage of :class:`~calibkit.core.identification.problem._Problem` (a mixin)."""

    def result(self, x, keep, at_sol, *, level, nominal, removed, outlier_sigma, payload_kg,
               payload_com, nfev, status, warnings, selection, priors=None):
        """Covariance, conditioning, outliers and training statistics at the solution x."""
        n, K, n_pos, model = self.n, self.K, self.n_pos, self.model
        names, w = self.names, self.w
        prior_w, x_nom = self.prior_full[keep], self.x0[keep]
        has_prior = bool(np.any(prior_w))
        e, J = at_sol if at_sol is not None else self.residuals(x)
        Jk = J[:, keep]
        est_names = [nm for nm, k in zip(names, keep) if k]
        shares, prior_sd = {}, {}
        log_ev = float("nan")
        if has_prior:  # how much of each estimate came from the data, how much from the prior
            share = data_share(Jk, prior_w)[1]
            for nm, pw, sh in zip(est_names, prior_w, share):
                if pw > 0:
                    shares[nm], prior_sd[nm] = float(sh), float(1.0 / pw)
            log_ev = log_evidence(e, Jk, prior_w, x[keep] - x_nom, self.weight_vector())
        if has_prior:  # covariance and conditioning of the MAP problem
            Jk = np.vstack([Jk, np.diag(prior_w)])
            e_cov = np.concatenate([e, prior_w * (x[keep] - x_nom)])
        else:
            e_cov = e
        s = np.linalg.svd(observability.scale_columns(Jk)[0], compute_uv=False)
        cov, sigma2 = observability.covariance(Jk, e_cov)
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
            selection=selection, validity=validity_region(self.ms.q, model.joint_names),
            priors=priors, prior_std=prior_sd, data_share=shares, log_evidence=log_ev)
        # the result's model already holds p; keep the compliance for predictions
        result.train = position_error_stats(res_m[:, 0])
        if K > 1:
            result.train["rms_mm_all_points"] = position_error_stats(res_m.reshape(-1, 3))["rms_mm"]
        if self.use_rot:
            result.train.update(orientation_error_stats(e[n_pos:].reshape(n, 3) / self.w_rot))
        return result
