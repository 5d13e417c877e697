"""The hand-eye step: :func:`calibrate_handeye` runs it all and returns a :class:`HandEyeResult`.

In order: :func:`~calibkit.steps.handeye.data.check_inputs` (shapes, rotations, units, alignment),
:func:`~calibkit.steps.handeye.diagnostics.diagnose_motions` (rotation diversity, degenerate sets),
:func:`~calibkit.steps.handeye.conventions.check_conventions` (transform directions, image shift),
:func:`~calibkit.steps.handeye.outliers.reject_outliers` (screw congruence),
:func:`~calibkit.steps.handeye.solvers.closed_form` (every OpenCV method, checked and scored) and
:func:`~calibkit.steps.handeye.refinement.refine` (least squares with the robot's pose errors,
covariance of X). The result holds every method side by side, the status of each input pose,
tables and the record the cell stores.

Shapes and units: poses (N, 4, 4), m (NaN rows for missing poses); X, Y (4, 4); tables and
summaries in mm / deg (the key or column says which).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.steps.handeye.conventions import ConventionCheck, check_conventions
from calibkit.steps.handeye.data import _NAMES, _check_setup, check_inputs, transform_error
from calibkit.steps.handeye.diagnostics import MotionDiagnostics, diagnose_motions, require_observable
from calibkit.steps.handeye.holdout import kfold_loop_error
from calibkit.steps.handeye.outliers import OutlierReport, reject_outliers, screw_congruence
from calibkit.steps.handeye.refinement import INTRINSIC_NAMES, RefineResult, refine
from calibkit.steps.handeye.robot_errors import kinematic_prior
from calibkit.steps.handeye.solvers import (ALL_METHODS, MethodResult, _best_closed_form,
                                      _reprojection_rms, closed_form, loop_residuals)


@dataclass
class HandEyeResult:
    """Everything the hand-eye step found (see :func:`calibrate_handeye`).

    Attributes
    ----------
    setup : str
    X_name, Y_name : str
        ``"cam2flange"``/``"target2base"`` or ``"cam2base"``/``"target2flange"``.
    X, Y : (4, 4) arrays
        The answer (refined).
    X_std : (6,) array
        1-σ of X: rotation deg (x, y, z), translation mm (x, y, z).
    methods : list of MethodResult
        Every closed form and the refined result, side by side.
    start : str
        Closed form the refinement started from.
    refined : RefineResult
    diagnostics : MotionDiagnostics
    conventions : ConventionCheck
    outliers : OutlierReport
    pose_status : list of str
        Per input pose: ``"used"``, or why it was not.
    used : (N,) bool array
    intrinsics : IntrinsicsResult or None
    detections : list of BoardDetection or None
    board_poses : BoardPoses or None
    warnings : list of str
    """

    setup: str
    X_name: str
    Y_name: str
    X: np.ndarray
    Y: np.ndarray
    X_std: np.ndarray
    methods: list
    start: str
    refined: RefineResult
    diagnostics: MotionDiagnostics
    conventions: ConventionCheck
    outliers: OutlierReport
    pose_status: list
    used: np.ndarray
    loop: dict
    intrinsics: object = None
    detections: list | None = None
    board_poses: object = None
    warnings: list = field(default_factory=list)
    model_used: str = ""
    holdout: object = None

    def holdout_table(self):
        """k-fold hold-out loop error per method (median and RMS over the held-out views: the
        board point in mm, the rotation in deg), calibkit last; ``ratio_*`` columns relate
        each to the best closed form on the same folds."""
        import pandas as pd

        if self.holdout is None:
            return pd.DataFrame()
        h = self.holdout
        t = h.table.copy()
        t["ratio_position"] = t["position_median_mm"] / t.loc[h.best_position,
                                                               "position_median_mm"]
        t["ratio_rotation"] = t["rotation_median_deg"] / t.loc[h.best_rotation,
                                                                "rotation_median_deg"]
        return t.rename_axis(f"{h.k}-fold hold-out")

    def methods_table(self, reference=None):
        """Methods side by side: scatter of the board pose (mm, deg), reprojection RMS, and
        the difference to ``reference`` (4x4 X, e.g. the truth in a benchmark; default the
        refined X)."""
        import pandas as pd

        ref = self.X if reference is None else np.asarray(reference, float)
        rows = []
        for m in self.methods:
            if m.ok:
                rot, tr = transform_error(m.X, ref)
            else:
                rot, tr = np.nan, np.nan
            rows.append({"method": m.name, "kind": m.kind, "ok": m.ok,
                         "position_scatter_mm": m.position_rms_mm,
                         "rotation_scatter_deg": m.rotation_rms_deg,
                         "reprojection_rms_px": m.reprojection_rms_px,
                         ("vs_reference_deg" if reference is not None else "vs_refined_deg"):
                             float(rot),
                         ("vs_reference_mm" if reference is not None else "vs_refined_mm"):
                             float(tr),
                         "problem": m.problem})
        return pd.DataFrame(rows).set_index("method")

    def X_table(self):
        """X as translation (mm) and roll-pitch-yaw (deg) with 1-σ."""
        import pandas as pd

        xyz, rpy = se3.xyz_rpy_from_matrix(self.X)
        return pd.DataFrame({"value": np.concatenate([xyz * 1e3, np.degrees(rpy)]),
                             "std": np.concatenate([self.X_std[3:], self.X_std[:3]]),
                             "unit": ["mm"] * 3 + ["deg"] * 3},
                            index=["x", "y", "z", "roll", "pitch", "yaw"]).rename_axis(
            self.X_name)

    def pose_table(self):
        """Per input pose: status, corners, PnP RMS (px), refined residual, estimated robot
        pose error (mm, deg)."""
        import pandas as pd

        n = len(self.pose_status)
        per = np.full(n, np.nan)
        dmm = np.full(n, np.nan)
        ddeg = np.full(n, np.nan)
        idx = np.flatnonzero(self.used)
        per[idx] = self.refined.per_view_rms
        dmm[idx] = np.linalg.norm(self.refined.robot_delta[:, 3:], axis=1) * 1e3
        ddeg[idx] = np.degrees(np.linalg.norm(self.refined.robot_delta[:, :3], axis=1))
        df = pd.DataFrame({"status": self.pose_status,
                           ("refined_rms_px" if self.refined.kind == "reprojection"
                            else "refined_rms_sigma"): per,
                           "robot_error_mm": dmm, "robot_error_deg": ddeg})
        if self.board_poses is not None:
            df.insert(1, "n_corners", self.board_poses.n_corners)
            df.insert(2, "pnp_rms_px", self.board_poses.rms_px)
        return df.rename_axis("pose")

    def summary(self) -> dict:
        """Headline numbers (units in the key suffixes): loop residuals first, then the
        uncertainty of X (largest axis), then counts and diagnostics."""
        s = {"position_scatter_mm": self.loop["position_rms_mm"],
             "rotation_scatter_deg": self.loop["rotation_rms_deg"],
             "translation_std_mm": float(self.X_std[3:].max()),
             "rotation_std_deg": float(self.X_std[:3].max()),
             "setup": self.setup, "method": f"calibkit refined ({self.refined.kind})",
             "start_method": self.start,
             "n_poses": len(self.pose_status), "n_used": int(self.used.sum()),
             "n_outliers": len(self.outliers.outlier_poses),
             "n_failed_images": int(sum(1 for s in self.pose_status
                                        if s.startswith("no board"))),
             "min_motion_deg": self.diagnostics.min_angle_deg,
             "max_motion_deg": self.diagnostics.max_angle_deg,
             "max_axis_angle_deg": self.diagnostics.max_axis_angle_deg}
        if self.refined.kind == "reprojection":
            s["refined_reprojection_rms_px"] = self.refined.rms
        if self.holdout is not None:
            s.update(self.holdout.summary())
        if self.intrinsics is not None:
            s["intrinsics_rms_px"] = self.intrinsics.rms_px
        return s

    def to_record(self, board=None, tolerances=None, next_views=None, truth=None
                  ) -> tuple[dict, dict, dict]:
        """(summary, data, arrays) for :meth:`calibkit.cell.Cell.write_result`.

        Parameters
        ----------
        board : CharucoBoardSpec, optional
        tolerances : dict, optional
            ``handeye_tol_mm`` / ``handeye_tol_deg`` (the cell's); adds ``data["verdicts"]``.
        next_views : pandas.DataFrame, optional
            From :func:`recommend_views`.
        truth : dict, optional
            Virtual cell only: ``{"X": (4, 4)}``; the error of X against it is recorded in
            ``data["virtual_truth"]`` (never in the summary).
        """
        xyz, rpy = se3.xyz_rpy_from_matrix(self.X)
        yxyz, yrpy = se3.xyz_rpy_from_matrix(self.Y)
        data = {
            "setup": self.setup, "X_name": self.X_name, "Y_name": self.Y_name,
            self.X_name: {"matrix": self.X.tolist(), "xyz_m": xyz.tolist(),
                          "rpy_rad": rpy.tolist(),
                          "std_rot_deg": self.X_std[:3].tolist(),
                          "std_trans_mm": self.X_std[3:].tolist()},
            self.Y_name: {"matrix": self.Y.tolist(), "xyz_m": yxyz.tolist(),
                          "rpy_rad": yrpy.tolist(),
                          "std_rot_deg": self.refined.Y_std[:3].tolist(),
                          "std_trans_mm": self.refined.Y_std[3:].tolist()},
            "methods": [{"method": m.name, "kind": m.kind, "ok": m.ok, "problem": m.problem,
                         "position_scatter_mm": m.position_rms_mm,
                         "rotation_scatter_deg": m.rotation_rms_deg,
                         "reprojection_rms_px": m.reprojection_rms_px,
                         "vs_refined_deg": float(transform_error(m.X, self.X)[0])
                         if m.ok else None,
                         "vs_refined_mm": float(transform_error(m.X, self.X)[1])
                         if m.ok else None} for m in self.methods],
            "outliers": [{"pose": int(p), "why": self.outliers.reasons[p]}
                         for p in self.outliers.outlier_poses],
            "pose_status": list(self.pose_status),
            "diagnostics": {**self.diagnostics.summary(),
                            "unobservable": self.diagnostics.unobservable,
                            "warnings": list(self.diagnostics.warnings)},
            "conventions": {"best": self.conventions.best, "given_ok": self.conventions.given_ok,
                            "message": self.conventions.message,
                            "axis_residual_deg": {k: float(v) for k, v in self.conventions.table[
                                "axis_residual_deg"].items()}},
            "refine": {"kind": self.refined.kind, "sigma_px": self.refined.sigma_px,
                       "sigma_cam": (None if self.refined.sigma_cam is None else
                                     [float(v) for v in self.refined.sigma_cam]),
                       "solver": self.refined.solver, "seconds": self.refined.seconds,
                       "rms": self.refined.rms, "nfev": self.refined.nfev,
                       "robot_errors": ("kinematic parameters + white rest"
                                        if getattr(self.refined, "kinematic_names", None)
                                        else "white per view"),
                       "kinematic_errors": ({n: float(v) for n, v in zip(
                           self.refined.kinematic_names, self.refined.kinematic_theta)}
                           if getattr(self.refined, "kinematic_names", None) else None),
                       "robot_sigma_mm": self.refined.robot_sigma[0] * 1e3,
                       "robot_sigma_deg": float(np.degrees(self.refined.robot_sigma[1]))},
            "warnings": list(self.warnings), "model": self.model_used,
        }
        if self.holdout is not None:
            data["holdout"] = self.holdout.to_dict()
        if self.intrinsics is not None:
            it = self.intrinsics
            data["intrinsics"] = {**it.intrinsics.to_dict(), "rms_px": it.rms_px,
                                  "std": it.std, "hurting": it.hurting,
                                  "coverage_pct": 100 * it.coverage["grid_fraction"],
                                  "radial_coverage_pct": 100 * it.coverage["radial_fraction"],
                                  "empty_regions": it.coverage["empty_regions"],
                                  "warnings": it.warnings}
        if board is not None:
            data["board"] = {**board.to_dict(), "description": board.describe()}
        if tolerances is not None:
            tol = {k: float(tolerances[k]) for k in ("handeye_tol_mm", "handeye_tol_deg")
                   if k in tolerances}
            data["tolerances"] = tol
            data["verdicts"] = {}
            if "handeye_tol_mm" in tol:
                data["verdicts"]["position"] = bool(self.loop["position_rms_mm"]
                                                    <= tol["handeye_tol_mm"])
            if "handeye_tol_deg" in tol:
                data["verdicts"]["rotation"] = bool(self.loop["rotation_rms_deg"]
                                                    <= tol["handeye_tol_deg"])
        if next_views is not None:
            data["next_views"] = [{k: (v.item() if hasattr(v, "item") else v)
                                   for k, v in row.items()}
                                  for row in next_views.to_dict(orient="records")]
        if truth is not None and "X" in truth:
            rot, tr = transform_error(self.X, np.asarray(truth["X"], float))
            data["virtual_truth"] = {"X_error_deg": float(rot), "X_error_mm": float(tr),
                                     "methods": {m.name: dict(zip(
                                         ("error_deg", "error_mm"),
                                         map(float, transform_error(m.X, truth["X"]))))
                                         for m in self.methods if m.ok}}
        if self.detections is not None:
            data["detections"] = [{"image": d.index, "status": d.status,
                                   "n_corners": d.n_corners, "reason": d.reason}
                                  for d in self.detections]
        arrays = {"X": self.X, "Y": self.Y, "X_std": self.X_std,
                  "covariance": self.refined.covariance, "used": self.used.astype(np.int8),
                  "robot_delta": self.refined.robot_delta,
                  "per_view_rms": self.refined.per_view_rms,
                  "motion_angles_deg": self.diagnostics.angles_deg}
        if self.board_poses is not None:
            arrays["target2cam"] = self.board_poses.target2cam
            arrays["pnp_rms_px"] = self.board_poses.rms_px
        return self.summary(), data, arrays


def calibrate_handeye(flange2base, target2cam=None, setup: str = "eye_in_hand",
                      detections=None, intrinsics=None, board=None,
                      methods: Sequence[str] = ALL_METHODS,
                      robot_sigma=(1e-4, np.radians(0.01)), reject: bool = True,
                      on_inconsistent: str = "raise", refine_intrinsics=True,
                      intrinsics_result=None, model_used: str = "",
                      holdout_folds: int = 4, joints=None, model=None,
                      model_calibrated: bool = False, model_accuracy_mm=None,
                      model_param_std=None) -> HandEyeResult:
    """The hand-eye step from robot poses and board poses (and, better, the detections).

    Parameters
    ----------
    flange2base : (N, 4, 4) array
        Robot flange poses, m (NaN rows for missing poses).
    target2cam : (N, 4, 4) array, optional
        Board poses; default from ``detections`` and ``intrinsics`` (solvePnP).
    setup : {"eye_in_hand", "eye_to_hand"}
    detections : list of BoardDetection, optional
        Aligned with the robot poses; enables the reprojection refinement.
    intrinsics : CameraIntrinsics, optional
    board : CharucoBoardSpec, optional
        For the board centre (scatter point); default the origin of the target frame.
    methods : sequence of str
        Closed forms to run (all by default).
    robot_sigma : (float, float)
        Robot pose noise per axis: translation m, rotation rad (0.1 mm, 0.01°).
    reject : bool
        Leave out the poses that break screw congruence.
    on_inconsistent : {"raise", "warn", "fix"}
        When the transform directions look wrong: raise a DataError (default), warn and
        solve as given, or invert the input as the check suggests (recorded in warnings).
    refine_intrinsics : bool or sequence of str
        Let the reprojection refinement adjust the intrinsics too (default: fx, fy, cx, cy,
        k1, k2, p1, p2, and k3 when the intrinsic calibration freed it).
    intrinsics_result : IntrinsicsResult, optional
        Kept in the result for the report.
    model_used : str
        Which kinematic model gave flange2base (for the record).
    holdout_folds : int
        k of the k-fold hold-out loop error of the refinement and of every closed form on
        the same folds (:func:`calibkit.steps.handeye.holdout.kfold_loop_error`); 0: skip it.
    joints : (N, n) array, optional
        The joint readings that gave ``flange2base = model.fk(joints)``; with ``model`` the
        refinement also estimates the robot's kinematic errors (its systematic pose error,
        :func:`calibkit.steps.handeye.robot_errors.kinematic_prior`) and the hold-out predicts
        through the corrected robot poses.
    model : KinematicModel, optional
    model_calibrated : bool
        The model is 04_identify's (a tighter prior on its kinematic errors).
    model_accuracy_mm : float, optional
        Its validation RMS, mm (scales that prior).
    model_param_std : dict, optional
        The identification's 1-σ per estimated parameter (name → rad / m): their prior σ.

    Returns
    -------
    HandEyeResult

    Raises
    ------
    DataError
        Bad inputs (see :func:`check_inputs`), degenerate motions, inconsistent directions,
        every closed form failing.
    """
    from calibkit.core.vision import board_poses as _board_poses

    _check_setup(setup)
    warns = []
    bp = None
    if target2cam is None:
        if detections is None or intrinsics is None:
            raise DataError("Give target2cam, or detections and intrinsics.",
                            where="calibrate_handeye",
                            fix=("pass target2cam= (board poses) or detections= together with "
                                 "intrinsics=."))
        bp = _board_poses(detections, intrinsics)
        target2cam = bp.target2cam
    F, C, valid, notes = check_inputs(flange2base, target2cam)
    n = len(F)
    status = ["used"] * n
    for i in range(n):
        if not np.all(np.isfinite(F[i])):
            status[i] = "robot pose missing"
        elif not valid[i]:
            reason = bp.reason[i] if bp is not None else "no board pose"
            status[i] = f"no board pose: {reason}"
    if detections is not None and len(detections) != n:
        raise DataError(f"{len(detections)} detections for {n} robot poses.",
                        where="calibrate_handeye", fix="pass one detection per robot pose.")
    idx = np.flatnonzero(valid)
    point = board.center if board is not None else None
    diag = diagnose_motions(F[idx], setup)
    require_observable(diag)
    conv = check_conventions(F[idx], C[idx], setup)
    if conv.message:
        if on_inconsistent == "raise" and (not conv.given_ok):
            raise DataError(conv.message, where=f"{len(idx)} pose pairs ({setup})",
                            fix="invert the input named, fix the pairing, or pass "
                                "on_inconsistent='fix' to let calibkit invert it.")
        if on_inconsistent == "fix" and not conv.given_ok and not conv.shift:
            if conv.invert_target2cam:
                C = np.where(np.isfinite(C), se3.inverse(np.nan_to_num(C)), np.nan)
                warns.append("target2cam was inverted (the data are cam2target)")
            if conv.invert_flange2base:
                F = se3.inverse(F)
                warns.append("flange2base was inverted (the data are base2flange)")
        else:
            warns.append(conv.message)
    warns += [f"motions: {w}" for w in diag.warnings]
    if reject:
        out = reject_outliers(F[idx], C[idx], setup)
        outl = OutlierReport([int(idx[p]) for p in out.outlier_poses],
                             {int(idx[p]): r for p, r in out.reasons.items()}, out.motions,
                             out.threshold_deg, out.threshold_mm)
        for p, r in outl.reasons.items():
            status[p] = f"outlier: {r}"
    else:
        outl = OutlierReport([], {}, screw_congruence(F[idx], C[idx], setup), np.nan, np.nan)
    used = np.array([s == "used" for s in status])
    idx = np.flatnonzero(used)
    if len(idx) < 3:
        raise DataError(f"Only {len(idx)} usable pose pairs.", where="calibrate_handeye",
                        fix="take more views; see the pose status for why poses were dropped.")
    Fu, Cu = F[idx], C[idx]
    views = None
    if detections is not None and intrinsics is not None:
        views = [(detections[i].object_points, detections[i].image_points) for i in idx]
    results = closed_form(Fu, Cu, setup, methods, point, views, intrinsics)
    best = _best_closed_form(results)
    free = refine_intrinsics
    if refine_intrinsics is True:
        free = [n for n in INTRINSIC_NAMES if n != "k3" or (
            intrinsics_result is not None and not intrinsics_result.flags & cv2.CALIB_FIX_K3)]
    kin = {}
    if joints is not None and model is not None:
        Jk, sk, kin_names = kinematic_prior(model, np.asarray(joints, float)[idx],
                                            model_calibrated, model_accuracy_mm,
                                            model_param_std)
        kin = {"kin_jacobian": Jk, "kin_sigma": sk}
    ref = refine(Fu, best.X, best.Y, setup, views=views, intrinsics=intrinsics,
                 target2cam=Cu, robot_sigma=robot_sigma, point=point,
                 refine_intrinsics=free if views is not None else False, **kin)
    if kin:
        ref.kinematic_names = kin_names
    lr = loop_residuals(Fu, Cu, ref.X, None, setup, point)
    rp = (_reprojection_rms(Fu, ref.X, ref.Y, setup, views, ref.intrinsics or intrinsics)
          if views is not None else np.nan)
    results.append(MethodResult("calibkit refined", "refined", ref.X, ref.Y, True, "",
                                lr["position_rms_mm"], lr["rotation_rms_deg"], rp, ref.seconds))
    hold = None
    if holdout_folds and len(idx) >= 8:
        hold = kfold_loop_error(Fu, Cu, setup, holdout_folds, point, views, intrinsics, methods,
                                {"robot_sigma": robot_sigma,
                                 "refine_intrinsics": free if views is not None else False},
                                kin.get("kin_jacobian"), kin.get("kin_sigma"))
    return HandEyeResult(setup, _NAMES[setup][0], _NAMES[setup][1], ref.X, ref.Y, ref.X_std,
                         results, best.name, ref, diag, conv, outl, status, used, lr,
                         intrinsics_result, detections, bp, warns + notes, model_used, hold)
