"""Evaluating identification levels: identify on the training poses and evaluate on hold-out
sets (the Identify step's table, with the nominal model beside it), k-fold cross-validation."""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import DataError
from calibkit.core.identification.api import identify
from calibkit.core.identification.choice import condition_warning, extrapolation_warning
from calibkit.core.identification.result import IdentificationResult
from calibkit.core.kinematics import KinematicModel
from calibkit.core.measurements import MeasurementSet
from calibkit.core.threads import small_problem


def identify_and_evaluate(model: KinematicModel, train: MeasurementSet,
                          evals: dict | None = None, level: str = "full",
                          reregister_eval: bool = False, eval_points: dict | None = None,
                          **kw) -> tuple[IdentificationResult, dict]:
    """Identify on ``train`` and evaluate on each hold-out set: the table of the Identify step.

    Parameters
    ----------
    model : KinematicModel
    train : MeasurementSet
    evals : dict name -> MeasurementSet, optional
        Hold-out sets (poses not used to fit).
    level : str
    reregister_eval : bool
        Refit only the instrument frame and target offsets on each evaluation set.
    eval_points : dict name -> (K, 3) array, or (K, 3) array, optional
        Per evaluation set, its own target point(s) known in the tool frame (m), separate from
        the training targets (a test set measured with another probe point); one array applies
        to every set. Sets without one use the fitted training targets.
    **kw
        Passed to :func:`identify`.

    Returns
    -------
    result : IdentificationResult
    report : dict
        JSON-ready: ``level``, ``n_params``, ``params``, ``removed``, ``condition_number``,
        ``solve_seconds``, ``sets`` {name: {n, rms_mm, mean_mm, max_mm[, rms_mm_all_points]}}
        (training set under its own name), ``nominal_sets`` (the same with the nominal model,
        frames-only registration on the training set), ``warnings``, ``outliers``.
    """
    res = identify(model, train, level, **kw)
    nominal = identify(model, train, "frames", check=False, **{
        k: v for k, v in kw.items() if k in ("payload_kg", "payload_com", "weighting")})
    out = res.summary()
    name = train.source or "train"
    out["sets"] = {name: dict(res.train, role="train")}
    out["nominal_sets"] = {name: dict(nominal.train, role="train")}
    if eval_points is not None and not isinstance(eval_points, dict):
        eval_points = {ename: eval_points for ename in (evals or {})}
    for ename, ms in (evals or {}).items():
        pts = (eval_points or {}).get(ename)
        out["sets"][ename] = dict(res.evaluate(ms, reregister=reregister_eval, points=pts),
                                  role="validation")
        out["nominal_sets"][ename] = dict(nominal.evaluate(ms, reregister=reregister_eval,
                                                           points=pts), role="validation")
        if pts is not None:
            out["sets"][ename]["eval_points_m"] = np.atleast_2d(pts).tolist()
    gap = [s["rms_mm"] / res.train["rms_mm"] for s in out["sets"].values()
           if s["role"] == "validation" and res.train.get("rms_mm")]
    if gap and max(gap) > 2.0:
        out["warnings"].append(
            f"validation RMS is {max(gap):.1f}x the training RMS: the model over-fits the "
            "training poses (too many parameters for the data) or the validation conditions "
            "differ (instrument moved: try --reregister-eval, temperature, payload)")
    out["validity_region"] = res.validity
    for ename, ms in (evals or {}).items():
        w = extrapolation_warning(ename, res.validity, ms.q, model.joint_names)
        if w:
            out["warnings"].append(w)
    if res.level != "frames":
        w = condition_warning(res.condition_number)
        if w:
            out["warnings"].append(w)
    return res, out


@small_problem
def cross_validate(model: KinematicModel, ms: MeasurementSet, level: str, k: int = 5,
                   seed: int = 0, **kw) -> dict:
    """k-fold cross-validation of a level on one measurement set (when no hold-out set exists).

    Returns
    -------
    dict: ``rms_mm`` (RMS over all held-out folds of the point-1 error), ``fold_rms_mm`` (k,),
    ``pose_err_mm`` (N,) the held-out error of each pose (in ``ms`` order, for paired
    comparisons of levels on the same folds), ``k``.
    """
    if ms.n_poses < 2 * k:
        raise DataError(f"{ms.n_poses} poses are too few for {k}-fold cross-validation.",
                        where=ms.source or "measurement set", fix="Use fewer folds.")
    folds = np.array_split(np.random.default_rng(seed).permutation(ms.n_poses), k)
    errs, per = [], []
    pose_err = np.empty(ms.n_poses)
    for f in folds:
        mask = np.ones(ms.n_poses, bool)
        mask[f] = False
        res = identify(model, ms.subset(mask), level, **kw)
        held = ms.subset(f)
        e = np.linalg.norm(res.predict_points(held.q)[:, 0] - held.points[:, 0], axis=1)
        errs.append(e)
        pose_err[f] = e * 1e3
        per.append(float(np.sqrt(np.mean(e ** 2)) * 1e3))
    allerr = np.concatenate(errs)
    return {"rms_mm": float(np.sqrt(np.mean(allerr ** 2)) * 1e3), "fold_rms_mm": per,
            "pose_err_mm": pose_err.tolist(), "k": k}
