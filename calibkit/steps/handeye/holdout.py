"""Honest validation of a hand-eye result: the k-fold hold-out loop error, for calibkit's
refinement and for every closed form on the same folds.

In-sample residuals flatter every estimator (the refinement most: it spends its robot pose
errors on the very views it is scored on). Here the views are split into k interleaved folds
(view i in fold i mod k, so that a session recorded in order is spread over all folds); each
fold is predicted from X and Y solved on the others: the board pose of a held-out view through
the robot pose, ``target2cam = X⁻¹ · flange2base⁻¹ · Y`` (eye-in-hand; ``X⁻¹ · flange2base · Y``
eye-to-hand), against the board pose measured in that view (solvePnP with the intrinsics the method uses —
the refinement's own when it refined them — or the pose file). The
loop error is the distance of the board point (its centre) in mm and the rotation angle in
degrees; the figures are the median (and RMS) over all held-out views.

Shapes and units: pose pairs (N, 4, 4), m; errors mm and deg.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from calibkit.core.errors import CalibkitError
from calibkit.steps.handeye.data import _exp, transform_error
from calibkit.steps.handeye.solvers import ALL_METHODS, _best_closed_form, _predict_target2cam, closed_form

CALIBKIT = "calibkit refined"


@dataclass
class HoldoutResult:
    """k-fold hold-out loop error per method (see :func:`kfold_loop_error`).

    Attributes
    ----------
    k : int
        Number of folds.
    table : pandas.DataFrame
        Index: method (every closed form, then ``"calibkit refined"``); columns
        ``position_median_mm``, ``rotation_median_deg``, ``position_rms_mm``,
        ``rotation_rms_deg``, ``n_predicted`` (held-out views the method could predict).
    per_view : pandas.DataFrame
        One row per held-out view and method: ``view``, ``fold``, ``method``,
        ``position_mm``, ``rotation_deg``.
    best_position, best_rotation : str
        The closed form with the lowest median hold-out error in translation / rotation
        (chosen on these folds, so in favour of the closed forms).
    seconds : float
        Time of the whole loop (k solves of every method).
    """

    k: int
    table: object
    per_view: object
    best_position: str
    best_rotation: str
    seconds: float

    def ratios(self) -> tuple[float, float]:
        """calibkit's median hold-out error over the best closed form's (translation,
        rotation)."""
        t = self.table
        return (float(t.loc[CALIBKIT, "position_median_mm"]
                      / t.loc[self.best_position, "position_median_mm"]),
                float(t.loc[CALIBKIT, "rotation_median_deg"]
                      / t.loc[self.best_rotation, "rotation_median_deg"]))

    def summary(self) -> dict:
        """Headline numbers for the step's summary (units in the keys)."""
        t = self.table
        rp, rr = self.ratios()
        return {"holdout_folds": self.k,
                "holdout_position_mm": float(t.loc[CALIBKIT, "position_median_mm"]),
                "holdout_rotation_deg": float(t.loc[CALIBKIT, "rotation_median_deg"]),
                "holdout_best_closed_form_position_mm": float(
                    t.loc[self.best_position, "position_median_mm"]),
                "holdout_best_closed_form_rotation_deg": float(
                    t.loc[self.best_rotation, "rotation_median_deg"]),
                "holdout_best_closed_form": (self.best_position if self.best_position ==
                                             self.best_rotation else
                                             f"{self.best_position} / {self.best_rotation}"),
                "holdout_ratio_position": rp, "holdout_ratio_rotation": rr}

    def to_dict(self) -> dict:
        """For the result's data (JSON)."""
        return {"k": self.k, "best_position": self.best_position,
                "best_rotation": self.best_rotation, "seconds": self.seconds,
                "methods": {m: {c: (float(v) if c != "n_predicted" else int(v))
                                for c, v in row.items()}
                            for m, row in self.table.iterrows()}}


def folds(n: int, k: int = 4) -> list[np.ndarray]:
    """Interleaved folds of ``n`` views: view i in fold ``i mod k`` (k capped so that every
    training set keeps at least 6 views)."""
    k = int(max(2, min(k, n, n // 3 if n >= 9 else 2)))
    return [np.arange(f, n, k) for f in range(k)]


def _pnp(views, intrinsics, start):
    """Board poses of ``views`` with ``intrinsics`` (solvePnP's LM from ``start``)."""
    import cv2

    out = np.array(start, float)
    K, d = intrinsics.camera_matrix, intrinsics.dist_coeffs
    for k, (obj, img) in enumerate(views):
        rv0 = cv2.Rodrigues(out[k, :3, :3])[0]
        rv, tv = cv2.solvePnPRefineLM(np.asarray(obj, float), np.asarray(img, float), K, d,
                                      rv0, out[k, :3, 3].reshape(3, 1).copy())
        out[k, :3, :3] = cv2.Rodrigues(rv)[0]
        out[k, :3, 3] = tv.ravel()
    return out


def kfold_loop_error(flange2base, target2cam, setup: str = "eye_in_hand", k: int = 4,
                     point=None, views=None, intrinsics=None, methods=ALL_METHODS,
                     refine_kwargs: dict | None = None, kin_jacobian=None,
                     kin_sigma=None) -> HoldoutResult:
    """k-fold hold-out loop error of calibkit's refinement and of every closed form.

    Parameters
    ----------
    flange2base, target2cam : (N, 4, 4) arrays
        The views used (valid, outliers removed), m.
    setup : {"eye_in_hand", "eye_to_hand"}
    k : int
        Folds (capped by :func:`folds`).
    point : (3,) array, optional
        Board point whose distance is the translation error (the board centre), m.
    views : list of (object_points, image_points), optional
        The corners of each view: the refinement is then the reprojection bundle adjustment.
    intrinsics : CameraIntrinsics, optional
        With ``views``.
    methods : sequence of str
        Closed forms to compare.
    refine_kwargs : dict, optional
        Passed to :func:`calibkit.steps.handeye.refinement.refine` (robot_sigma, refine_intrinsics …).
    kin_jacobian : (N, 6, P) array, optional
        With ``kin_sigma``: the refinement also estimates the robot's kinematic errors
        (:func:`calibkit.steps.handeye.robot_errors.kinematic_prior`) on the training views and
        predicts the held-out views through the corrected robot poses.

    Returns
    -------
    HoldoutResult
    """
    import pandas as pd

    from calibkit.steps.handeye.refinement import refine

    t0 = time.perf_counter()
    F = np.asarray(flange2base, float)
    C = np.asarray(target2cam, float)
    n = len(F)
    rows = []
    for f, test in enumerate(folds(n, k)):
        train = np.setdiff1d(np.arange(n), test)
        vt = [views[i] for i in train] if views is not None else None
        results = closed_form(F[train], C[train], setup, methods, point, vt, intrinsics)
        sols = [(m.name, m.X, m.Y) for m in results if m.ok]
        ref = None
        try:
            best = _best_closed_form(results)
            kin = {} if kin_jacobian is None else {"kin_jacobian": kin_jacobian[train],
                                                    "kin_sigma": kin_sigma}
            ref = refine(F[train], best.X, best.Y, setup, views=vt, intrinsics=intrinsics,
                         target2cam=C[train], point=point, **(refine_kwargs or {}), **kin)
            sols.append((CALIBKIT, ref.X, ref.Y))
        except (CalibkitError, np.linalg.LinAlgError):  # a fold that cannot be solved: NaN
            sols.append((CALIBKIT, np.full((4, 4), np.nan), np.full((4, 4), np.nan)))
        for name, X, Y in sols:
            Ft = F[test]
            if name == CALIBKIT and kin_jacobian is not None and ref is not None:
                Ft = Ft @ _exp(kin_jacobian[test] @ ref.kinematic_theta)  # corrected robot
            pred = _predict_target2cam(Ft, X, Y, setup)
            Cm = C[test]
            if name == CALIBKIT and views is not None and ref is not None and ref.intrinsics:
                # measured with the camera model this method uses (the refined intrinsics)
                Cm = _pnp([views[i] for i in test], ref.intrinsics, Cm)
            rot, pos = transform_error(pred, Cm, point)
            for i, a, b in zip(test, pos, rot):
                rows.append({"view": int(i), "fold": f, "method": name, "position_mm": float(a),
                             "rotation_deg": float(b)})
    per = pd.DataFrame(rows)
    order = [m for m in methods if m in set(per["method"])] + [CALIBKIT]
    g = per.groupby("method")
    table = pd.DataFrame({
        "position_median_mm": g["position_mm"].median(),
        "rotation_median_deg": g["rotation_deg"].median(),
        "position_rms_mm": g["position_mm"].apply(lambda v: float(np.sqrt(np.nanmean(v ** 2)))),
        "rotation_rms_deg": g["rotation_deg"].apply(lambda v: float(np.sqrt(np.nanmean(v ** 2)))),
        "n_predicted": g["position_mm"].apply(lambda v: int(np.isfinite(v).sum()))}).reindex(order)
    cf = table.drop(index=CALIBKIT)
    cf = cf[cf["n_predicted"] == cf["n_predicted"].max()]  # methods that failed a fold are out
    return HoldoutResult(len(folds(n, k)), table, per,
                         str(cf["position_median_mm"].idxmin()),
                         str(cf["rotation_median_deg"].idxmin()), time.perf_counter() - t0)
