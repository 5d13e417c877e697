"""Cleaning of measurement sets, and the frames-only registration it uses.

:func:`clean` never modifies its input: it returns a new :class:`MeasurementSet` without the
excluded poses and a report with one row per excluded pose and an explicit reason:

- ``"NaN in p1_x (column measurement_x)"`` — missing or non-finite joint/point/rotation value;
- ``"tracker drop-out"`` — no point measured at all (every coordinate missing), or flagged by
  the source (the virtual cell's ``visible = False``);
- ``"duplicate of pose 12"`` — identical joint readings *and* instrument readings as an earlier
  pose (a re-logged row; a repeated measurement of the same joints gives a different reading
  and is kept);
- ``"joint wrist_2_joint outside limits [-3.14, 3.14] by 0.2 rad"`` — with a model;
- ``"outlier: residual 4.1 mm after frames-only registration (> 5 × median)"`` — with a model:
  :func:`register_frames` (instrument2base + target offsets, nominal kinematics) and a pose
  whose residual exceeds ``outlier_factor`` × the median (or ``registration_residual_mm``).

:func:`register_frames` is the frames-only registration (6 + 3K unknowns) reused by
identification as its starting point.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.core.measurements import MeasurementSet

_AX = "xyz"


# ---------------------------------------------------------------------------- registration
def _model_q(ms: MeasurementSet, model) -> np.ndarray:
    names = list(ms.joint_names)
    missing = [j for j in model.joint_names if j not in names]
    if missing:
        raise DataError(f"The measurements have no reading for model joint(s) {missing}.",
                        where=f"{ms.source or 'measurement set'} (joints {names})",
                        fix="Read the file with the model's joint names, or load the model "
                            "with the measured joints (load_model(..., joints=[...])).")
    return ms.q[:, [names.index(j) for j in model.joint_names]]


def register_frames(ms: MeasurementSet, model, loss: str = "linear") -> dict:
    """Frames-only registration: instrument2base and the target offsets on the tool.

    Fits, with the model's nominal kinematics held fixed, ::

        instrument2base · p_ik  ≈  tool2base(q_i) · t_k

    for the 6 parameters of ``instrument2base`` and the 3 coordinates of each target offset
    ``t_k`` (target k in the tool frame): 6 + 3K unknowns — the ``frames`` level of
    :func:`calibkit.core.identification.identify` (closed-form start, then Levenberg–Marquardt).

    Parameters
    ----------
    ms : MeasurementSet
        Finite readings only (run :func:`clean` first); at least 3 poses. Joints are matched
        to ``model.joint_names`` by name.
    model : KinematicModel
        Provides ``fk(q)`` (N, 4, 4) tool2base.
    loss : str, optional
        ``"linear"``, or ``"soft_l1"`` / ``"huber"`` for a robust fit.

    Returns
    -------
    dict
        ``instrument2base`` (4, 4); ``target2tool`` (K, 3) m; ``residuals`` (N, K, 3) m,
        measured − predicted in the base frame; ``residual_norm`` (N, K) m; ``rms_mm`` (RMS of
        the residual norms over all poses and points, mm); ``pose_ids`` (N,); ``success``,
        ``nfev``.

    Raises
    ------
    DataError
        Fewer than 3 poses, non-finite readings, joints missing.
    """
    where = ms.source or "measurement set"
    q = _model_q(ms, model)
    P = np.asarray(ms.points, dtype=float)
    N = P.shape[0]
    if N < 3:
        raise DataError(f"Frames-only registration needs at least 3 poses, got {N}.",
                        where=where, fix="Measure more poses.")
    bad = ~(np.isfinite(q).all(axis=1) & np.isfinite(P).all(axis=(1, 2)))
    if bad.any():
        raise DataError(f"{int(bad.sum())} pose(s) have missing or non-finite readings "
                        f"(poses {np.asarray(ms.pose_ids)[bad][:10].tolist()}).", where=where,
                        fix="Run calibkit.core.cleaning.clean(ms) first.")
    from calibkit.core.identification import identify

    ms_m = MeasurementSet(list(model.joint_names), q, P, pose_ids=ms.pose_ids, source=ms.source)
    res = identify(model, ms_m, level="frames", robust=None if loss == "linear" else loss,
                   weighting="uniform", check=False)  # finds the outliers: they are expected
    r = -res.residuals  # identify's residual is predicted − measured
    norm = np.linalg.norm(r, axis=2)
    return {"instrument2base": res.instrument2base, "target2tool": res.target2tool,
            "residuals": r, "residual_norm": norm,
            "rms_mm": float(np.sqrt(np.mean(norm ** 2)) * 1e3),
            "pose_ids": np.asarray(ms.pose_ids).copy(), "success": "ftol" in res.stop_reason
            or "xtol" in res.stop_reason or "gtol" in res.stop_reason, "nfev": res.iterations}


# ---------------------------------------------------------------------------- cleaning
def _field_names(ms: MeasurementSet) -> tuple[list, list]:
    cols = ms.meta.get("columns", {}) if isinstance(ms.meta, dict) else {}
    jn = [f"{j}" + (f" (column {cols[j]})" if cols.get(j, j) != j else "") for j in ms.joint_names]
    pn = []
    for k in range(ms.n_points):
        for a in _AX:
            name = f"p{k + 1}_{a}"
            pn.append(name + (f" (column {cols[name]})" if name in cols and cols[name] != name
                              else ""))
    return jn, pn


def _kind(v: float) -> str:
    return "NaN" if np.isnan(v) else "inf"


def clean(ms: MeasurementSet, model=None, registration_residual_mm: float | None = None,
          outlier_factor: float = 5.0, limit_tol: float = 1e-3,
          min_poses_for_outliers: int = 10) -> tuple[MeasurementSet, pd.DataFrame]:
    """Exclude unusable poses, each with an explicit reason; the input is never modified.

    Checks, in order (a pose failing several gets all its reasons, joined by ``"; "``):

    1. missing / non-finite joint readings, points or rotations → ``"NaN in p1_x"``; every
       point coordinate missing → ``"tracker drop-out"``; poses flagged by the source
       (``ms.meta["pose_flags"]``) → that flag;
    2. exact duplicates (same joint readings and instrument readings as an earlier pose)
       → ``"duplicate of pose 12"``;
    3. with ``model``: joint readings outside ``[lower − limit_tol, upper + limit_tol]`` →
       ``"joint wrist_2_joint outside limits [-3.14, 3.14] by 0.2 rad"``;
    4. with ``model`` and at least ``min_poses_for_outliers`` poses left: frames-only
       registration (:func:`register_frames`) and poses whose largest point residual exceeds
       ``registration_residual_mm`` (if given) or ``outlier_factor`` × the median →
       ``"outlier: residual 4.1 mm after frames-only registration (> 5 × median)"``. The fit
       is repeated without the outliers until the set of outliers is stable (≤ 5 rounds), so
       one gross error cannot hide others.

    Parameters
    ----------
    ms : MeasurementSet
    model : KinematicModel, optional
        Enables the joint-limit and registration checks.
    registration_residual_mm : float, optional
        Absolute outlier threshold, mm (default: relative, ``outlier_factor`` × median).
    outlier_factor : float, optional
    limit_tol : float, optional
        Readings within this of a limit (rad / m) count as inside (an encoder at the stop).
    min_poses_for_outliers : int, optional

    Returns
    -------
    cleaned : MeasurementSet
        A new set without the excluded poses (arrays copied). ``cleaned.meta["cleaning"]``
        summarises the run (counts per check, registration RMS and threshold); non-finite
        or non-positive ``point_std`` of kept poses are replaced by the median, with a warning.
    report : pandas.DataFrame
        One row per excluded pose: ``pose_id``, ``reason``, ``check`` (``"non-finite"``,
        ``"drop-out"``, ``"duplicate"``, ``"joint limit"``, ``"outlier"``).

    Raises
    ------
    DataError
        The model has joints the measurements lack.
    """
    N = ms.n_poses
    ids = np.asarray(ms.pose_ids)
    reasons: dict[int, list] = {}

    def add(i, check, text):
        reasons.setdefault(int(i), []).append((check, text))

    jn, pn = _field_names(ms)
    q = ms.q
    P = ms.points.reshape(N, -1)
    qbad = ~np.isfinite(q)
    pbad = ~np.isfinite(P)
    rbad = (~np.isfinite(ms.rotations).all(axis=(1, 2)) if ms.rotations is not None
            else np.zeros(N, dtype=bool))
    dropout = pbad.all(axis=1)
    flags = ms.meta.get("pose_flags", {}) if isinstance(ms.meta, dict) else {}
    flag_of = {}
    if flags:
        pos = {int(p): k for k, p in enumerate(ids)}
        flag_of = {pos[int(p)]: str(t) for p, t in flags.items() if int(p) in pos}
    for i in np.flatnonzero(qbad.any(axis=1) | pbad.any(axis=1) | rbad):
        if qbad[i].any():
            c = int(np.flatnonzero(qbad[i])[0])
            more = f" and {int(qbad[i].sum()) - 1} more" if qbad[i].sum() > 1 else ""
            add(i, "non-finite", f"{_kind(q[i, c])} in {jn[c]}{more}")
        if dropout[i]:
            add(i, "drop-out", flag_of.pop(int(i), "tracker drop-out (no point measured)"))
        elif pbad[i].any():
            c = int(np.flatnonzero(pbad[i])[0])
            more = f" and {int(pbad[i].sum()) - 1} more" if pbad[i].sum() > 1 else ""
            add(i, "non-finite", f"{_kind(P[i, c])} in {pn[c]}{more}")
        if rbad[i] and not dropout[i]:
            add(i, "non-finite", "NaN in the rotation")
    for k, text in flag_of.items():  # flagged by the source although values are present
        add(k, "drop-out", text)
    flagged = np.zeros(N, dtype=bool)
    flagged[list(flag_of)] = True
    finite = np.flatnonzero(~(qbad.any(axis=1) | pbad.any(axis=1) | rbad | flagged))
    # Exact duplicates among the finite poses.
    if finite.size > 1:
        parts = [q[finite], P[finite]]
        if ms.rotations is not None:
            parts.append(ms.rotations[finite].reshape(finite.size, -1))
        key = pd.DataFrame(np.hstack(parts))
        dup = key.duplicated(keep="first").to_numpy()
        if dup.any():
            group = key.groupby(list(key.columns), sort=False).ngroup().to_numpy()
            first = {}
            for k, g in enumerate(group):
                first.setdefault(g, k)
            for k in np.flatnonzero(dup):
                add(finite[k], "duplicate", f"duplicate of pose {ids[finite[first[group[k]]]]}")
    summary = {"n_in": int(N)}
    if model is not None:
        qm = _model_q(ms, model)
        lo, hi = np.asarray(model.lower), np.asarray(model.upper)
        types = list(getattr(model, "joint_types", ["revolute"] * len(lo)))
        fin = np.isfinite(qm)
        with np.errstate(invalid="ignore"):
            below, above = fin & (qm < lo - limit_tol), fin & (qm > hi + limit_tol)
        for i, c in zip(*np.nonzero(below | above)):
            by = lo[c] - qm[i, c] if below[i, c] else qm[i, c] - hi[c]
            unit = "m" if types[c] == "prismatic" else "rad"
            add(i, "joint limit", f"joint {model.joint_names[c]} outside limits "
                                  f"[{lo[c]:.2f}, {hi[c]:.2f}] by {by:.2g} {unit}")
        candidates = np.array([i for i in finite if int(i) not in reasons], dtype=int)
        if candidates.size >= min_poses_for_outliers:
            out, reg, thr = _outliers(ms, model, candidates, registration_residual_mm,
                                      outlier_factor)
            rule = (f"> {registration_residual_mm:g} mm" if registration_residual_mm is not None
                    else f"> {outlier_factor:g} × median")
            for i, (k, r) in out.items():
                where = f"point {k + 1} " if ms.n_points > 1 else ""
                add(i, "outlier", f"outlier: {where}residual {r * 1e3:.2g} mm after frames-only "
                                  f"registration ({rule})")
            summary.update(registration_rms_mm=reg["rms_mm"], outlier_threshold_mm=thr * 1e3,
                           instrument2base=reg["instrument2base"].tolist(),
                           target2tool=reg["target2tool"].tolist())
    excluded = sorted(reasons)
    report = pd.DataFrame({"pose_id": [ids[i].item() for i in excluded],
                           "reason": ["; ".join(t for _, t in reasons[i]) for i in excluded],
                           "check": [reasons[i][0][0] for i in excluded]},
                          columns=["pose_id", "reason", "check"])
    keep = np.setdiff1d(np.arange(N), np.array(excluded, dtype=int))
    cleaned = ms.subset(keep)
    cleaned.meta = dict(ms.meta)
    cleaned.meta["warnings"] = list(ms.meta.get("warnings", []))
    if cleaned.point_std is not None and cleaned.n_poses:
        s = np.array(cleaned.point_std, dtype=float)
        bad = ~np.isfinite(s) | (s <= 0)
        if bad.any():
            good = s[~bad]
            fill = float(np.median(good)) if good.size else float("nan")
            s[bad] = fill
            cleaned.point_std = s
            cleaned.meta["warnings"].append(
                f"{int(bad.sum())} missing or non-positive point_std value(s) of kept poses "
                f"replaced by the median {fill:.3g} m")
    counts = report["check"].value_counts().to_dict() if len(report) else {}
    summary.update(n_kept=int(cleaned.n_poses), n_excluded=len(excluded),
                   excluded_by_check={str(k): int(v) for k, v in counts.items()})
    cleaned.meta["cleaning"] = summary
    return cleaned, report


def _outliers(ms, model, candidates, abs_mm, factor):
    """Iterated frames-only registration; returns ({index: (point, residual m)}, reg, thr m)."""
    inliers = candidates
    flagged: dict = {}
    reg = thr = None
    for _ in range(5):
        sub = ms.subset(inliers)
        reg = register_frames(sub, model)
        # Residuals of every candidate against the fit on the current inliers.
        allset = ms.subset(candidates)
        qa = _model_q(allset, model)
        T = model.fk(qa)
        meas = np.einsum("ij,nkj->nki", reg["instrument2base"][:3, :3], allset.points) \
            + reg["instrument2base"][:3, 3]
        pred = np.einsum("nij,kj->nki", T[:, :3, :3], reg["target2tool"]) + T[:, None, :3, 3]
        norm = np.linalg.norm(meas - pred, axis=2)
        worst = norm.max(axis=1)
        in_mask = np.isin(candidates, inliers)
        thr = abs_mm * 1e-3 if abs_mm is not None else factor * float(np.median(worst[in_mask]))
        bad = worst > thr
        new = {int(candidates[j]): (int(np.argmax(norm[j])), float(worst[j]))
               for j in np.flatnonzero(bad)}
        if set(new) == set(flagged):
            flagged = new
            break
        flagged = new
        inliers = candidates[~bad]
        if inliers.size < 3:
            break
    return flagged, reg, thr
