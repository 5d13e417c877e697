"""Kinematic identification, :func:`identify`: the stages of a
:class:`~calibkit.core.identification.problem._Problem` in order (checks, unknowns, start, frames pre-fit,
weights, rank test, PRESS selection, solve, re-weighting at the solution, result)."""

from __future__ import annotations

import time

import numpy as np

from calibkit.core.errors import CalibkitError, DataError
from calibkit.core.identification.checks import _check_data
from calibkit.core.identification.levels import _model_unknowns
from calibkit.core.identification.plausibility import check_plausible
from calibkit.core.identification.priors import EVIDENCE_SCALES, from_prior_std, resolve_priors
from calibkit.core.identification.problem import _Problem
from calibkit.core.identification.result import IdentificationResult
from calibkit.core.kinematics import KinematicModel
from calibkit.core.measurements import MeasurementSet
from calibkit.core.threads import small_problem


@small_problem
def identify(model: KinematicModel, ms: MeasurementSet, level: str = "full", *,
             robust: str | None = None, rtol: float = 1e-6, max_nfev: int = 200,
             payload_kg: float = 0.0, payload_com=(0.0, 0.0, 0.0), compliance=None, outlier_sigma: float = 4.0,
             prior_std=None, priors=None, weighting: str = "auto", orientation: bool | None = None,
             instrument2base=None, params=None, select: str | None = "auto",
             check: bool = True, _nominal_for_gravity=None) -> IdentificationResult:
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
        Observability threshold of :func:`calibkit.core.observability.identifiable_subset`.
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
    priors : None, "off", "default", dict or path, optional
        Tolerance priors (maximum a posteriori): each model parameter gets a Gaussian prior
        around its nominal value, σ from manufacturing tolerances
        (:data:`calibkit.core.identification.priors.DEFAULT_PRIORS`: ±1 mm lengths, ±0.1° angles, ±0.5°
        joint zeros), as extra residual rows. What the poses do not excite stays at the
        nominal; ``result.data_share`` says per parameter how much came from the data. See
        :func:`calibkit.core.identification.priors.resolve_priors` for the forms. None / "off": plain
        least squares.
    prior_std : dict, optional
        The older form of ``priors``: ``{"length": m, "angle": rad}`` (joint zeros take the
        angle).
    instrument2base : (4, 4) array, optional
        Starting instrument frame (default: Kabsch on the nominal model's flange positions).
    params : sequence of str, optional
        The model parameters to estimate instead of the level's own list (e.g. a subset chosen
        by :func:`select_parameters`); each must be one the level estimates. The observability
        test still removes the unidentifiable ones.
    select : {"auto", "press", None}
        ``"press"``: of the identifiable parameters, fit only those that lower the
        leave-one-pose-out prediction error on the training poses
        (:func:`calibkit.core.observability.select_by_press`) — for small pose sets, where fitting
        every identifiable parameter fits noise and unmodelled error. None: fit them all.
        ``"auto"`` (default): PRESS when there are fewer than 20 poses per candidate
        parameter and no ``prior_std``; with more, every identifiable parameter is estimated
        well and the selection would only cost time.
    check : bool
        Plausibility gates at the end (:mod:`calibkit.core.identification.plausibility`): a residual far
        above or below the instrument's σ, a workspace in the wrong unit, parameters moved by
        centimetres or degrees raise a :class:`~calibkit.core.errors.DataError` naming the likely
        cause; False: recorded in ``result.warnings`` instead.

    Returns
    -------
    IdentificationResult
    """
    t_start = time.perf_counter()
    _check_data(model, ms)
    if not (np.isfinite(payload_kg) and payload_kg >= 0):
        raise DataError(f"The declared payload {payload_kg} kg is not a mass.",
                        where="payload_kg", fix="Give the payload in kg, 0 or more.")
    nominal = _nominal_for_gravity or model
    if prior_std is not None and priors is not None:
        raise CalibkitError("Both priors and prior_std given.", fix="Give priors only.")
    tol = from_prior_std(prior_std) if prior_std is not None else resolve_priors(priors)
    if tol is not None and tol.get("scale") == "evidence" and level == "frames":
        tol = dict(tol, scale=1.0)  # no model parameter: nothing for the prior to hold
    if tol is not None and tol.get("scale") == "evidence":  # the tolerances' size from the data
        kw = dict(robust=robust, rtol=rtol, max_nfev=max_nfev, payload_kg=payload_kg,
                  payload_com=payload_com, compliance=compliance, outlier_sigma=outlier_sigma,
                  weighting=weighting, orientation=orientation, instrument2base=instrument2base,
                  params=params, select=select, check=check,
                  _nominal_for_gravity=_nominal_for_gravity)
        fits = {sc: identify(model, ms, level, priors=dict(tol, scale=sc), **kw)
                for sc in EVIDENCE_SCALES}
        ok = [sc for sc in fits if np.isfinite(fits[sc].log_evidence)]
        best = max(ok, key=lambda sc: fits[sc].log_evidence) if ok else 1.0
        res = fits[best]
        res.priors = dict(tol, scale=best, scale_chosen_by="evidence",
                          evidence={str(sc): f.log_evidence for sc, f in fits.items()})
        res.solve_seconds = time.perf_counter() - t_start
        return res
    moved = np.ptp(ms.q, axis=0)
    warnings = [f"joint {j} never moved (range {mv:.2e}): its parameters are unobservable "
                "and are removed" for j, mv in zip(model.joint_names, moved) if mv < 1e-4]
    model_names, never = _model_unknowns(model, level, params, moved)
    # the unknowns, the weights from the stated σ and the closed-form start of the frames
    pb = _Problem(model, ms, level, model_names, nominal, compliance, payload_kg, payload_com,
                  orientation, weighting, instrument2base)
    if not pb.frames_only:  # frames-only first so that the offsets start sensible
        pb.prefit_frames(max_nfev)
    # Variance components ("auto" weighting): the residual holds the instrument noise AND what
    # the model cannot explain (σ0, the same for every point). Weighting by the instrument's σ
    # alone is right only when σ0 is negligible; otherwise it over-trusts the "quiet" points.
    # with priors always: the weights' scale (stated σ or a default) sets data : prior
    auto_w = weighting == "auto" and ((ms.point_std is not None and
                                       np.ptp(pb.std) > 0.1 * pb.std.mean()) or tol is not None)
    if auto_w:  # σ0 from the frames-only fit (for the frames level: its closed-form start)
        pb.reweight_at_start()
    if select == "auto":  # PRESS where poses are few for the candidates (it then matters);
        # a prior already tames small data sets, and PRESS's linear path ignores it
        n_candidates = len(pb.names) - int(pb.frames_mask.sum())
        select = "press" if (tol is None and ms.n_poses < 20 * max(n_candidates, 1)) \
            else None
    if select not in (None, "press"):
        raise CalibkitError(f"Unknown parameter selection {select!r}.",
                            fix="Use 'auto', 'press' or None.")
    # observability at the start point: what these poses cannot tell apart is removed
    keep, removed, J0 = pb.identifiable(rtol)
    removed = {**never, **removed}
    pb.set_prior(tol)
    selection = []
    if select == "press" and (keep & ~pb.frames_mask).any():
        keep, x, nfev, status, at_sol, selection = pb.select_press(keep, J0, removed, robust,
                                                                   max_nfev)
    else:
        x, nfev, status, at_sol = pb.solve(keep, pb.x0, robust, max_nfev)
    # σ0 again, at the solution: what the fitted model leaves unexplained. The start's σ0 holds
    # the nominal model's errors; where the fit explains them (down to the instrument noise)
    # the weights go back to the instrument's, and the fit is redone once from here. With
    # priors, a few rounds: the start's σ0 (the nominal model's error) makes the data look weak
    # against the prior, so the MAP fit stays near nominal and its σ0 is still inflated; the
    # weights and the fit are iterated until the weights settle (variance components)
    for _ in range(6 if tol is not None else 1):
        round_warnings = []
        if not (auto_w and pb.reweight_at(x, keep, at_sol, round_warnings)):
            warnings += round_warnings
            break
        x, nf, status, at_sol = pb.solve(keep, x, robust, max_nfev)
        nfev += nf
    else:
        warnings += round_warnings
    result = pb.result(x, keep, at_sol, level=level, nominal=nominal, removed=removed,
                       outlier_sigma=outlier_sigma, payload_kg=payload_kg,
                       payload_com=payload_com, nfev=nfev, status=status, warnings=warnings,
                       selection=selection, priors=tol)
    check_plausible(model, ms, result, check)
    result.solve_seconds = time.perf_counter() - t_start
    return result
