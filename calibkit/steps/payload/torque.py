"""Payload identification from joint torques along an excitation trajectory.

The route of KUKA *Load Data Determination* and ABB *LoadIdentify*: the payload's 10 inertial
parameters enter the joint torques linearly (:mod:`calibkit.steps.payload.dynamics`). The robot's own
dynamics are either taken from its nominal model (``method="known"``) or removed by
subtracting an unloaded run of the same trajectory (``method="difference"``). Per-joint viscous
and Coulomb friction and a torque offset (and, in ``"known"``, the reflected rotor inertia) are
estimated alongside; the logs go through :mod:`calibkit.steps.payload.signals` and the solve is
:mod:`calibkit.steps.payload.solve`. :class:`PayloadResult` holds the outcome.

The σ cover the measurement noise, not kinematic model errors — which is why the calibrated
model of step 04 should be used: with the nominal one the inertias move by several times their
σ. SI units (kg, m, kg·m², N·m, s); frames: the flange.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.steps.payload.dynamics import RobotDynamics, friction_regressor
from calibkit.steps.payload.formats import controller_formats
from calibkit.steps.payload.inertia import (DEFAULT_GRAVITY, PARAMETER_NAMES, PARAMETER_UNITS,
                                      InertialParameters, _phi_consistency, _warn)
from calibkit.steps.payload.joint_logs import _log_arrays
from calibkit.steps.payload.signals import _align_shift, filter_and_differentiate
from calibkit.steps.payload.solve import _solve_payload, _status_and_std


@dataclass
class PayloadResult:
    """Outcome of :func:`identify_payload` (SI units; frames: the flange).

    Attributes
    ----------
    method : {"known", "difference"}
    params : InertialParameters
        The physically consistent estimate (log-Cholesky solve).
    phi : (10,) array
        Its dynamic parameters.
    cov_phi : (10, 10) array
        Covariance of φ on the excited subspace (kg, kg·m, kg·m² units), NaN-free.
    std : dict
        :data:`PARAMETER_NAMES` → standard deviation, None where not excited.
    status : dict
        :data:`PARAMETER_NAMES` → ``"identified"``, ``"poorly excited"`` or ``"not excited"``
        (then the value is the prior's: a CoM from the excited part, a 5 cm sphere inertia).
    unconstrained_phi : (10,) array
        Plain weighted least squares on the same data (the baseline).
    unconstrained_consistency : dict
        :meth:`InertialParameters.consistency` of it (often violated on poor data).
    nuisance : pandas.DataFrame
        Per joint: viscous (N·m·s/rad), coulomb (N·m), offset (N·m) [, armature kg·m²] and their
        ``*_std``. In ``"difference"`` they are the loaded-minus-unloaded changes.
    sigma : (n,) array
        Per-joint residual torque noise of the filtered, decimated samples, N·m.
    condition_number : float
        Of the weighted, column-equilibrated regressor on its excited subspace.
    n_rows : int
        Equations used (sample × joint).
    fit : dict
        ``t`` (K,), ``measured`` and ``predicted`` (K, n) regressed torques (NaN where unused),
        ``payload`` (K, n) the payload's part of the prediction.
    info : dict
        Filtering and data facts (rates, gaps, saturation, alignment shift).
    warnings : list of str
    solve_seconds : float
    """

    method: str
    params: InertialParameters
    phi: np.ndarray
    cov_phi: np.ndarray
    std: dict
    status: dict
    unconstrained_phi: np.ndarray
    unconstrained_consistency: dict
    nuisance: pd.DataFrame
    sigma: np.ndarray
    condition_number: float
    n_rows: int
    fit: dict
    info: dict
    joint_names: list
    warnings: list = field(default_factory=list)
    solve_seconds: float = 0.0

    @property
    def not_excited(self) -> list:
        return [k for k, v in self.status.items() if v == "not excited"]

    @property
    def poorly_excited(self) -> list:
        return [k for k, v in self.status.items() if v == "poorly excited"]

    def table(self) -> pd.DataFrame:
        """Parameters with uncertainties: value, std (1σ) in SI and in mm / kg·m², status."""
        rows = []
        for name, v in zip(PARAMETER_NAMES, self.params.values):
            s = self.std.get(name)
            scale = 1e3 if name.startswith("com") else 1.0
            unit = "mm" if name.startswith("com") else PARAMETER_UNITS[name]
            rows.append({"parameter": name, "value": v * scale,
                         "std": None if s is None else s * scale, "unit": unit,
                         "status": self.status[name]})
        return pd.DataFrame(rows).set_index("parameter")

    def formats(self) -> dict:
        """:func:`controller_formats` of :attr:`params`."""
        return controller_formats(self.params)

    def summary(self) -> dict:
        """Headline numbers for ``steps/06_payload/result.json``."""
        p = self.params
        moments, _ = p.principal_axes()
        std_com = [self.std.get(k) for k in ("com_x", "com_y", "com_z")]
        return {
            "mass_kg": p.mass, "com_mm": (p.com * 1e3).tolist(),
            "mass_std_kg": self.std.get("mass"),
            "com_std_mm": [None if s is None else s * 1e3 for s in std_com],
            "principal_inertia_kgm2": moments.tolist(),
            "physically_consistent": p.is_physically_consistent,
            "unconstrained_consistent": bool(self.unconstrained_consistency["consistent"]),
            "method": self.method, "condition_number": self.condition_number,
            "not_excited": self.not_excited, "poorly_excited": self.poorly_excited,
            "residual_rms_Nm": float(np.sqrt(np.mean(self.sigma ** 2))),
            "n_rows": self.n_rows, "solve_s": self.solve_seconds,
        }

    def to_data(self) -> dict:
        """Everything JSON-able (for ``cell.write_result(data=...)``)."""
        return {"params": self.params.to_dict(), "phi": self.phi.tolist(),
                "cov_phi": self.cov_phi.tolist(), "std": self.std, "status": self.status,
                "unconstrained_phi": self.unconstrained_phi.tolist(),
                "unconstrained_consistency": self.unconstrained_consistency,
                "consistency": self.params.consistency(),
                "nuisance": self.nuisance.reset_index().to_dict(orient="records"),
                "sigma_Nm": self.sigma.tolist(), "info": self.info,
                "formats": self.formats(), "warnings": list(self.warnings),
                "joint_names": list(self.joint_names)}

    def arrays(self) -> dict:
        """The torque fit as arrays (``fit_t``, ``fit_measured``, ``fit_predicted``,
        ``fit_payload``) for ``cell.write_result(arrays=...)``."""
        return {f"fit_{k}": np.asarray(v, float) for k, v in self.fit.items()}


def _samples_for(df, dyn, torque_constants, cutoff_hz, decimate_hz, where, warn_list):
    t, q, tau, limits = _log_arrays(df, dyn.joint_names, torque_constants, where)
    fs = filter_and_differentiate(t, q, tau, cutoff_hz=cutoff_hz, decimate_hz=decimate_hz,
                                  torque_limits=limits, where=where, warn_list=warn_list)
    return fs, (t, q)

def identify_payload(model, loaded, unloaded=None, method: str = "auto", *,
                     cutoff_hz: float = 5.0, decimate_hz: float | None = None,
                     min_velocity: float = 0.05, friction: bool = True, torque_constants=None,
                     gravity=DEFAULT_GRAVITY, unresolvable: str = "raise") -> PayloadResult:
    """The payload's 10 inertial parameters from joint torques along an excitation trajectory.

    Parameters
    ----------
    model : calibkit.core.kinematics.KinematicModel
        The robot (nominal, or calibrated from step 04); the payload is expressed in its tool
        frame (the flange for the built-in models).
    loaded : pandas.DataFrame or (positions, torques) tuple
        Joint log with the payload mounted (:func:`read_joint_log` format: ``t``, joint
        readings, ``tau_<joint>`` N·m or ``cur_<joint>`` A).
    unloaded : same, optional
        The same trajectory run without the payload.
    method : {"auto", "known", "difference"}
        ``"known"``: subtract the nominal model's rigid-body dynamics (needs link inertials);
        ``"difference"``: subtract the unloaded run (robot dynamics cancel; only the small
        tracking difference between the runs is corrected with the nominal model when it has
        inertials). ``"auto"``: ``"difference"`` if ``unloaded`` is given.
    cutoff_hz, decimate_hz : float
        See :func:`filter_and_differentiate`.
    min_velocity : float
        A joint's equation at a sample is used only when that joint moves faster than this,
        rad/s (Coulomb friction is undetermined near zero velocity).
    friction : bool
        Estimate per-joint viscous and Coulomb friction and a torque offset (and, with
        ``"known"``, the reflected rotor inertia) alongside the payload.
    torque_constants : (n,) array_like or dict, optional
        N·m per A at the joint, for logs of motor currents.
    gravity : (3,) array_like
        In the base frame, m/s².
    unresolvable : {"raise", "warn"}
        What to do when the payload is lighter than the noise can resolve.

    Returns
    -------
    PayloadResult

    Raises
    ------
    DataError
        Malformed logs, logs of different trajectories or sample rates, too many dropped or
        saturated samples, too little motion, or a payload the data cannot resolve.
    ModelError
        ``method="known"`` on a model without link inertials.
    """
    t_start = time.perf_counter()
    if method == "auto":
        method = "difference" if unloaded is not None else "known"
    if method not in ("known", "difference"):
        raise DataError(f"Unknown payload method {method!r}.", where="identify_payload",
                        fix="Use 'known', 'difference' or 'auto'.")
    if method == "difference" and unloaded is None:
        raise DataError("method='difference' needs the unloaded run of the same trajectory.",
                        where="identify_payload(unloaded=...)",
                        fix="Record the trajectory without the payload too, or use 'known'.")
    if unresolvable not in ("raise", "warn"):
        raise DataError(f"unresolvable must be 'raise' or 'warn', not {unresolvable!r}.",
                        where="identify_payload",
                        fix="pass unresolvable='raise' or unresolvable='warn'.")
    dyn = RobotDynamics(model, gravity)
    if method == "known" and not dyn.has_inertials:
        dyn.robot_torques(np.zeros((1, dyn.n)))  # raises the explanatory ModelError
    n = dyn.n
    warn_list: list = []
    fL, tqL = _samples_for(loaded, dyn, torque_constants, cutoff_hz, decimate_hz,
                           "loaded log", warn_list)
    info = {"loaded": fL.info}
    if method == "difference":
        fU, tqU = _samples_for(unloaded, dyn, torque_constants, cutoff_hz, decimate_hz,
                               "unloaded log", warn_list)
        info["unloaded"] = fU.info
        if abs(fL.info["sample_rate_hz"] - fU.info["sample_rate_hz"]) > 1e-3 * fL.info[
                "sample_rate_hz"]:
            raise DataError(f"The loaded log is sampled at {fL.info['sample_rate_hz']:.4g} Hz "
                            f"and the unloaded one at {fU.info['sample_rate_hz']:.4g} Hz.",
                            where="identify_payload", fix="Record both runs at the same rate.")
        shift, rms = _align_shift(tqL, tqU)
        info["alignment_shift_samples"], info["alignment_rms_rad"] = shift, rms
        if not rms < 5e-3:
            raise DataError(f"The loaded and unloaded logs are not the same trajectory (joint "
                            f"readings differ by {rms:.3g} rad RMS at the best alignment).",
                            where="identify_payload(loaded, unloaded)",
                            fix="Run exactly the same program with and without the payload.")
        # pair decimated samples by their grid index on the loaded run's time base
        gL = fL.grid
        gU = fU.grid - shift
        common, iL, iU = np.intersect1d(gL, gU, return_indices=True)
        if common.size < 20:
            raise DataError("The loaded and unloaded logs hardly overlap in time.",
                            where="identify_payload", fix="Log both runs completely.")
        S = {k: getattr(fL, k)[iL] for k in ("t", "q", "qd", "qdd", "tau")}
        valid = fL.valid[iL] & fU.valid[iU]
        y = S["tau"] - fU.tau[iU]
        if dyn.has_inertials:
            y = y - (dyn.robot_torques(S["q"], S["qd"], S["qdd"])
                     - dyn.robot_torques(fU.q[iU], fU.qd[iU], fU.qdd[iU]))
        terms = ("viscous", "coulomb", "offset")
    else:
        S = {k: getattr(fL, k) for k in ("t", "q", "qd", "qdd", "tau")}
        valid = fL.valid.copy()
        y = S["tau"] - dyn.robot_torques(S["q"], S["qd"], S["qdd"])
        terms = ("viscous", "coulomb", "offset", "armature")
    if not friction:
        terms = ("offset",)
    moving = np.abs(S["qd"]) > min_velocity
    use = valid & moving
    if use.sum() < 30:
        raise DataError(f"Only {int(use.sum())} usable samples: the joints hardly move faster "
                        f"than {min_velocity} rad/s.", where="identify_payload",
                        fix="Run an excitation trajectory (design_excitation) and log all of it.")
    for j in np.flatnonzero(use.sum(axis=0) == 0):
        _warn(f"Joint {dyn.joint_names[j]} never moves in the usable samples; its equations "
              "are not used.", warn_list)
    Yp = dyn.payload_regressor(S["q"], S["qd"], S["qdd"])
    Yf = friction_regressor(S["qd"], S["qdd"], terms)
    kk, jj = np.nonzero(use)
    A, B, yy = Yp[kk, jj], Yf[kk, jj], y[kk, jj]
    sol = _solve_payload(A, B, yy, jj, n)
    phi = sol["phi"]
    params = InertialParameters.from_phi(phi)
    cov_phi = sol["cov"][:10, :10]
    null_phi = sol["null"][:10] if sol["null"].size else np.zeros((10, 0))
    std, status = _status_and_std(phi, cov_phi, null_phi, sol["scale"])
    # ---- can the data resolve the payload at all?
    m_std = std.get("mass")
    if m_std is None or not (sol["phi_u"][0] > 3 * m_std):
        sd = m_std if m_std is not None else float("nan")
        msg = (f"The payload is lighter than the torque noise can resolve: unconstrained "
               f"estimate {sol['phi_u'][0]:.3g} kg ± {sd:.2g} kg.")
        if unresolvable == "raise":
            raise DataError(msg, where="identify_payload",
                            fix="Use the F/T sensor method, a longer or faster trajectory, or "
                                "declare the payload as negligible.")
        _warn(msg, warn_list)
    elif m_std > 0.1 * params.mass:
        _warn(f"The payload mass is known only to ±{100 * m_std / params.mass:.0f} %.", warn_list)
    nex = [k for k, v in status.items() if v == "not excited"]
    if nex:
        _warn(f"The trajectory cannot excite {', '.join(nex)}: those values are the prior's "
              "(CoM from the excited part, a 5 cm sphere's inertia), not measurements.",
              warn_list)
    # ---- nuisance table
    T = len(terms)
    nu, nu_std = sol["nuisance"], np.sqrt(np.maximum(np.diag(sol["cov"])[10:], 0.0))
    rows = []
    for j, name in enumerate(dyn.joint_names):
        row = {"joint": name}
        for ti, term in enumerate(terms):
            row[term] = float(nu[j * T + ti])
            row[term + "_std"] = float(nu_std[j * T + ti])
        rows.append(row)
    nuisance = pd.DataFrame(rows).set_index("joint")
    # ---- fit for plots
    pred = np.einsum("knp,p->kn", Yp, phi) + np.einsum("knp,p->kn", Yf, nu)
    meas = np.where(use, y, np.nan)
    fit = {"t": S["t"] - S["t"][0], "measured": meas, "predicted": np.where(use, pred, np.nan),
           "payload": np.einsum("knp,p->kn", Yp, phi)}
    info.update({"terms": list(terms), "min_velocity": min_velocity, "rank": sol["rank"],
                 "n_params": sol["n_params"], "nfev": sol["nfev"]})
    return PayloadResult(method, params, phi, cov_phi, std, status, sol["phi_u"],
                         _phi_consistency(sol["phi_u"]), nuisance, sol["sigma"], sol["cond"],
                         int(use.sum()), fit, info, list(dyn.joint_names), warn_list,
                         time.perf_counter() - t_start)
