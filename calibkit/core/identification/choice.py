"""Choosing an identification level honestly: never worse than nominal, with the estimate's own
uncertainty, and the warnings a hold-out comparison needs (conditioning, extrapolation).

The rule (:func:`choose_level`):

1. **Never worse than nominal.** The frames-only fit (the nominal robot, only the instrument
   frame and target registered) is the reference. A level whose hold-out RMS is above the
   frames-only one is not eligible; without a hold-out set, a level whose cross-validated
   RMS is above frames-only's is not eligible. The hold-out set only *vetoes*: it never picks
   the best level, so the reported hold-out figure is not the one that chose.
2. **The lowest cross-validated error** among the eligible levels is chosen, and each other
   level's difference is shown with its standard error (so the margin of the choice is
   visible). The standard error is that of the
   *paired* per-pose difference of squared errors over the same held-out poses (each pose is
   held out once, in its fold, by both levels), so that folds of different difficulty do not
   inflate it.

The validity region of a calibration is the box of joint values its training poses cover
(:func:`validity_region`); :func:`extrapolation` says which fraction of other poses lie outside
it, per joint.
"""

from __future__ import annotations

import numpy as np

#: Condition number of the scaled identification Jacobian above which a warning is given: the
#: weakest parameter combination is then determined > 1000x worse than the best one.
CONDITION_WARN = 1000.0
#: Fraction of evaluation poses outside a joint's training range that raises a warning.
EXTRAPOLATION_WARN = 0.10
#: Tolerance on a joint's training range, as a fraction of the range (0.05 = 5 %).
RANGE_TOLERANCE = 0.05


#: Largest condition number of the scaled identification Jacobian a level may have to be
#: chosen (and ticked in the Identify checklist): above it, noise turns into parameters.
CONDITION_MAX = 100.0


def validity_region(q: np.ndarray, joint_names) -> dict:
    """Per-joint training range ``{joint: [min, max]}`` (rad or m) of the poses ``q`` (N, n)."""
    q = np.atleast_2d(np.asarray(q, float))
    return {j: [float(lo), float(hi)] for j, lo, hi in zip(joint_names, q.min(0), q.max(0))}


def extrapolation(region: dict, q: np.ndarray, joint_names) -> dict:
    """Per joint, the fraction of poses ``q`` (N, n) outside the training range ``region``
    (widened by :data:`RANGE_TOLERANCE` of the range, at least 1e-3 rad or m)."""
    q = np.atleast_2d(np.asarray(q, float))
    out = {}
    for k, j in enumerate(joint_names):
        lo, hi = region[j]
        tol = max(RANGE_TOLERANCE * (hi - lo), 1e-3)
        out[j] = float(np.mean((q[:, k] < lo - tol) | (q[:, k] > hi + tol)))
    return out


def extrapolation_warning(name: str, region: dict, q, joint_names) -> str | None:
    """A warning with numbers when a set's poses lie outside the training ranges, else None."""
    frac = extrapolation(region, q, joint_names)
    bad = {j: f for j, f in frac.items() if f >= EXTRAPOLATION_WARN}
    if not bad:
        return None
    parts = ", ".join(f"{j} {100 * f:.0f} % (trained {region[j][0]:.3g}…{region[j][1]:.3g})"
                      for j, f in sorted(bad.items(), key=lambda kv: -kv[1]))
    return (f"set {name!r} lies outside the joint ranges the training poses cover — fraction of "
            f"its poses outside, per joint: {parts}. The calibration is extrapolated there and "
            "may be worse than nominal: add training poses that move these joints over the "
            "workspace")


def condition_warning(cond: float) -> str | None:
    """A warning when the condition number is above :data:`CONDITION_WARN`, else None."""
    if not np.isfinite(cond) or cond > CONDITION_WARN:
        return (f"condition number {cond:,.0f} > {CONDITION_WARN:,.0f}: some parameter "
                "combinations are barely determined by these poses (they fit noise and "
                "unmodelled error); spread the training poses over every joint's range, or use "
                "a lower level")
    return None


def choose_level(levels, cv: dict, holdout: dict | None = None, train: dict | None = None,
                 reference: str = "frames", condition: dict | None = None,
                 condition_max: float | None = None) -> dict:
    """Choose a level: never worse than ``reference`` (frames only), one-SE rule over CV.

    Parameters
    ----------
    levels : sequence of str
        Candidate levels, simplest first.
    cv : dict level -> dict
        :func:`~calibkit.core.identification.cross_validate` outputs (``rms_mm`` and ``pose_err_mm``);
        empty when the training set is too small for cross-validation.
    holdout : dict level -> float, optional
        Hold-out RMS, mm (only vetoes).
    train : dict level -> float, optional
        Training RMS, mm: the fall-back score without CV (then the simplest level within 5 %).
    reference : str
        The nominal level every level is compared with.
    condition : dict level -> float, optional
        Condition number of each level's scaled identification Jacobian; with
        ``condition_max``, a level above it is not chosen (its fit turns noise into parameters,
        and the Identify checklist would refuse it anyway).

    Returns
    -------
    dict: ``chosen``, ``best`` (lowest CV among the eligible), ``rule`` (words),
    ``threshold_mm2`` (the best's CV MSE + 1 SE, mm²), ``se_mm2`` {level: SE of the paired MSE
    difference to the best}, ``excluded`` {level: reason}, ``margin`` (words),
    ``reference``.
    """
    levels = list(levels)
    holdout = {k: v for k, v in (holdout or {}).items() if v is not None and np.isfinite(v)}
    have_cv = bool(cv) and all(lv in cv for lv in levels)
    excluded = {}
    ref = reference if reference in levels else None
    for lv in levels:
        if ref is None or lv == ref:
            continue
        kappa = (condition or {}).get(lv)
        if condition_max is not None and kappa is not None and np.isfinite(kappa) \
                and kappa > condition_max:
            excluded[lv] = (f"ill-conditioned: condition number {kappa:.1f} > {condition_max:g} "
                            "(noise would move its parameters)")
        elif ref in holdout and lv in holdout and holdout[lv] > holdout[ref]:
            excluded[lv] = (f"worse than {ref}-only on the hold-out poses "
                            f"({holdout[lv]:.3f} vs {holdout[ref]:.3f} mm RMS)")
        elif not holdout and have_cv and cv[lv]["rms_mm"] > cv[ref]["rms_mm"]:
            excluded[lv] = (f"worse than {ref}-only in cross-validation "
                            f"({cv[lv]['rms_mm']:.3f} vs {cv[ref]['rms_mm']:.3f} mm RMS)")
    eligible = [lv for lv in levels if lv not in excluded] or levels[:1]
    out = {"reference": ref, "excluded": excluded, "se_mm2": {}, "threshold_mm2": None}
    if not have_cv:
        score = {lv: (train or {}).get(lv, np.inf) for lv in eligible}
        best = min(eligible, key=lambda lv: score[lv])
        chosen = next(lv for lv in eligible if score[lv] <= 1.05 * score[best])
        out.update(chosen=chosen, best=best,
                   rule="too few training poses for cross-validation: the simplest eligible "
                        "level within 5 % of the best training RMS",
                   margin=f"{chosen}: training RMS {score[chosen]:.3f} mm, best {best} "
                          f"{score[best]:.3f} mm")
        return out
    err = {lv: np.asarray(cv[lv]["pose_err_mm"], float) for lv in levels}
    mse = {lv: float(np.mean(err[lv] ** 2)) for lv in levels}
    best = min(eligible, key=lambda lv: mse[lv])
    n = len(err[best])
    for lv in eligible:
        d = err[lv] ** 2 - err[best] ** 2
        out["se_mm2"][lv] = float(np.std(d, ddof=1) / np.sqrt(n)) if n > 1 else 0.0
    # The lowest cross-validated error among the eligible levels, shown with each other level's
    # one-SE margin. (The one-SE rule's "simplest within 1 SE" was tried: on TIAGo's 37 poses
    # every level is within 1 SE of the best, so it chose frames-only — no calibration —
    # where offsets / full validate 16 % / 32 % better on another day.)
    chosen = best
    threshold = mse[best] + out["se_mm2"][chosen]
    rms = {lv: np.sqrt(mse[lv]) for lv in levels}
    if chosen == best:
        simpler = eligible[:eligible.index(best)]
        others = [lv for lv in eligible if lv != best and lv not in simpler]
        margin = f"{chosen}: lowest cross-validated RMS, {rms[chosen]:.3f} mm"

        def gaps(lvs):
            return ", ".join(f"{lv} +{mse[lv] - mse[best]:.2f} mm² (1 SE {out['se_mm2'][lv]:.2f})"
                             for lv in lvs)
        if simpler:
            margin += f"; simpler eligible levels are more than one SE worse: {gaps(simpler)}"
        if others:
            margin += f"; richer levels are worse in cross-validation: {gaps(others)}"
    else:
        margin = (f"{chosen}: cross-validated RMS {rms[chosen]:.3f} mm vs {rms[best]:.3f} mm for "
                  f"{best}, a mean squared error {mse[chosen] - mse[best]:.2f} mm² higher, "
                  f"within one standard error ({out['se_mm2'][chosen]:.2f} mm²): the simpler "
                  "level is chosen")
    out.update(chosen=chosen, best=best, threshold_mm2=float(threshold), margin=margin,
               rule="the level with the lowest cross-validated error among those not worse "
                    "than frames-only (differences shown with their standard error, paired over "
                    "the held-out poses)")
    return out


def describe_choice(choice: dict) -> list[str]:
    """The choice in words: the rule, the margin, every excluded level with its reason."""
    lines = [f"chosen level: {choice['chosen']} — {choice['margin']}",
             f"rule: {choice['rule']}"]
    lines += [f"not chosen: {lv} is {why}" for lv, why in choice["excluded"].items()]
    return lines
