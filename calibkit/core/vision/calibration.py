"""Intrinsics calibration from detections (calibrateCameraExtended) and board poses (solvePnP)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from calibkit.core.errors import DataError

from calibkit.core.vision.board import CharucoBoardSpec
from calibkit.core.vision.camera import CameraIntrinsics
from calibkit.core.vision.detection import (BoardDetection, _check_wrong_dictionary,
                                            detection_table, image_coverage)


# --------------------------------------------------------------------------- calibration


@dataclass
class IntrinsicsResult:
    """Camera intrinsics from a set of board views (``cv2.calibrateCameraExtended``).

    Attributes
    ----------
    intrinsics : CameraIntrinsics
    rms_px : float
        Overall RMS reprojection error, px.
    per_view_rms_px : (N,) array
        RMS reprojection error of each image, px (NaN for images not used).
    used : (N,) bool array
        Images that entered the calibration.
    std : dict
        1-σ uncertainty of ``fx, fy, cx, cy`` (px) and ``k1, k2, p1, p2, k3``.
    loo_rms_px : (N,) array
        RMS of the *other* views when this one is left out (NaN if not computed).
    hurting : list of dict
        Views that hurt: ``index``, ``rms_px``, ``why``.
    coverage : dict
        See :func:`image_coverage`.
    target2cam : (N, 4, 4) array
        Board pose of each image from the calibration (NaN when not used).
    flags : int
        OpenCV calibration flags used.
    """

    intrinsics: CameraIntrinsics
    rms_px: float
    per_view_rms_px: np.ndarray
    used: np.ndarray
    std: dict
    loo_rms_px: np.ndarray
    hurting: list
    coverage: dict
    target2cam: np.ndarray
    flags: int = 0
    warnings: list = field(default_factory=list)

    def table(self):
        """Per image: ``used``, ``rms_px``, ``loo_rms_px`` (others' RMS without it), ``hurts``."""
        import pandas as pd

        hurt = {h["index"]: h["why"] for h in self.hurting}
        return pd.DataFrame({"used": self.used, "rms_px": self.per_view_rms_px,
                             "loo_rms_px": self.loo_rms_px,
                             "hurts": [hurt.get(i, "") for i in range(len(self.used))]}
                            ).rename_axis("image")

    def summary(self) -> dict:
        k = self.intrinsics
        return {"intrinsics_rms_px": self.rms_px, "fx_px": k.fx, "fy_px": k.fy, "cx_px": k.cx,
                "cy_px": k.cy, "fx_std_px": self.std.get("fx"), "n_views": int(self.used.sum()),
                "coverage_pct": 100 * self.coverage["grid_fraction"],
                "radial_coverage_pct": 100 * self.coverage["radial_fraction"],
                "hurting_views": [h["index"] for h in self.hurting]}


def _rt_to_matrix(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return T


_STD_NAMES = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]


def calibrate_intrinsics(detections: Sequence[BoardDetection], board: CharucoBoardSpec,
                         image_size=None, flags: int | None = None, min_views: int = 4,
                         leave_one_out: bool = True, initial: CameraIntrinsics | None = None
                         ) -> IntrinsicsResult:
    """Camera intrinsics from the ChArUco corners of several images.

    Parameters
    ----------
    detections : sequence of BoardDetection
        One per image, aligned with the robot poses (failed ones are skipped, not removed).
    board : CharucoBoardSpec
    image_size : (width, height), optional
        Default: from the detections.
    flags : int, optional
        OpenCV ``CALIB_*`` flags. Default ``CALIB_FIX_K3`` (k3 is poorly determined unless the
        corners reach the image corners; it is freed when they do).
    min_views : int
        Fewer usable views raise a DataError.
    leave_one_out : bool
        Recalibrate without each view to measure how much it hurts the others.
    initial : CameraIntrinsics, optional
        Starting guess (used with ``CALIB_USE_INTRINSIC_GUESS``).

    Returns
    -------
    IntrinsicsResult

    Raises
    ------
    DataError
        Too few usable views, a wrong dictionary in the board spec, inconsistent image sizes.
    """
    _check_wrong_dictionary(detections, board)
    sizes = {tuple(d.image_size) for d in detections if d.usable}
    if image_size is None:
        if len(sizes) > 1:
            raise DataError(f"Images of different sizes {sorted(sizes)} in one calibration.",
                            where="calibrate_intrinsics",
                            fix="calibrate each camera / resolution separately.")
        image_size = next(iter(sizes)) if sizes else None
    if image_size is None:
        raise DataError("No image shows the board.", where="calibrate_intrinsics",
                        fix="check the board is in view and the board spec matches the print.")
    image_size = (int(image_size[0]), int(image_size[1]))
    n = len(detections)
    idx = [i for i, d in enumerate(detections) if d.usable and d.n_corners >= 6]
    if len(idx) < min_views:
        bad = detection_table(detections)
        raise DataError(f"Only {len(idx)} of {n} images have a usable board detection "
                        f"(need {min_views}).", where="calibrate_intrinsics",
                        fix="take more images with the whole board in view; failures: "
                            + "; ".join(f"#{i}: {r}" for i, r in
                                        bad["reason"][bad["status"] == "failed"].items())[:400])
    cov = image_coverage(detections, image_size)
    if flags is None:
        flags = cv2.CALIB_FIX_K3 if cov["radial_fraction"] < 0.85 else 0
    K0 = None if initial is None else initial.camera_matrix.copy()
    d0 = None if initial is None else initial.dist_coeffs.copy()
    if initial is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS

    def run(sel):
        obj = [detections[i].object_points.astype(np.float32) for i in sel]
        img = [detections[i].image_points.astype(np.float32) for i in sel]
        K = np.eye(3) if K0 is None else K0.copy()
        d = np.zeros(5) if d0 is None else d0.copy()
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        return cv2.calibrateCameraExtended(obj, img, image_size, K, d, flags=flags, criteria=crit)

    try:
        rms, K, dist, rvecs, tvecs, std_int, _, per_view = run(idx)
    except cv2.error as e:
        raise DataError(f"OpenCV calibrateCamera failed: {str(e).strip().splitlines()[-1]}",
                        where="calibrate_intrinsics",
                        fix="check the detections (enough corners per view, views not all "
                            "parallel to the image plane).") from None
    intr = CameraIntrinsics(image_size[0], image_size[1], K, np.asarray(dist).ravel()[:5])
    per = np.full(n, np.nan)
    per[idx] = np.asarray(per_view).ravel()
    used = np.zeros(n, bool)
    used[idx] = True
    std = {name: float(v) for name, v in zip(_STD_NAMES, np.asarray(std_int).ravel()[:9])}
    T = np.full((n, 4, 4), np.nan)
    for k, i in enumerate(idx):
        T[i] = _rt_to_matrix(rvecs[k], tvecs[k])
    # leave one out: the RMS of the other views' points under a calibration without view i
    loo = np.full(n, np.nan)
    counts = np.array([detections[i].n_corners for i in idx], float)
    sq = np.asarray(per_view).ravel() ** 2 * counts
    base_rest = np.sqrt((sq.sum() - sq) / np.maximum(counts.sum() - counts, 1.0))
    if leave_one_out and len(idx) > min_views:
        for k, i in enumerate(idx):
            rest = [j for j in idx if j != i]
            try:
                r = run(rest)
            except cv2.error:
                continue
            loo[i] = float(r[0])
    hurting = []
    pv = np.asarray(per_view).ravel()
    med = float(np.median(pv))
    mad = float(np.median(np.abs(pv - med))) * 1.4826
    limit = max(2.0 * med, med + 4.0 * mad, 0.1)
    for k, i in enumerate(idx):
        why = []
        if pv[k] > limit:
            why.append(f"reprojection RMS {pv[k]:.3f} px vs median {med:.3f} px")
        if leave_one_out and np.isfinite(loo[i]):
            gain = base_rest[k] - loo[i]
            if gain > 0.15 * base_rest[k] and gain > 0.02:
                why.append(f"without it the other views fit {gain:.3f} px better")
        if why:
            hurting.append({"index": int(i), "rms_px": float(pv[k]), "why": "; ".join(why)})
    warn = []
    if cov["grid_fraction"] < 0.5:
        warn.append(f"corners cover only {100 * cov['grid_fraction']:.0f} % of the image "
                    f"(empty: {', '.join(cov['empty_regions']) or 'none of the 3x3 regions'}); "
                    "add views with the board near the image edges and corners")
    return IntrinsicsResult(intr, float(rms), per, used, std, loo, hurting, cov, T, int(flags),
                            warn)


# --------------------------------------------------------------------------- board poses


@dataclass
class BoardPoses:
    """Board pose of each image (``target2cam``) with its reprojection error.

    Attributes
    ----------
    target2cam : (N, 4, 4) array
        NaN for images without a usable detection.
    rms_px : (N,) array
        RMS reprojection error of the pose, px (NaN when missing).
    n_corners : (N,) int array
    valid : (N,) bool array
    status, reason : list of str
        From the detections (``"failed"`` images keep their reason).
    """

    target2cam: np.ndarray
    rms_px: np.ndarray
    n_corners: np.ndarray
    valid: np.ndarray
    status: list
    reason: list

    def table(self):
        """One row per image: ``status``, ``n_corners``, ``rms_px``, ``x_m``, ``y_m``,
        ``z_m`` (board origin in the camera), ``reason``."""
        import pandas as pd

        t = self.target2cam[:, :3, 3]
        return pd.DataFrame({"status": self.status, "n_corners": self.n_corners,
                             "rms_px": self.rms_px, "x_m": t[:, 0], "y_m": t[:, 1],
                             "z_m": t[:, 2], "reason": self.reason}).rename_axis("image")


def board_poses(detections: Sequence[BoardDetection], intrinsics: CameraIntrinsics,
                max_rms_px: float | None = None) -> BoardPoses:
    """``target2cam`` per image by solvePnP (IPPE for the planar board, then LM refinement).

    Parameters
    ----------
    detections : sequence of BoardDetection
    intrinsics : CameraIntrinsics
    max_rms_px : float, optional
        Poses whose reprojection RMS is larger are marked invalid (reason given); default:
        no limit.

    Returns
    -------
    BoardPoses
        Aligned with ``detections``.
    """
    n = len(detections)
    T = np.full((n, 4, 4), np.nan)
    rms = np.full(n, np.nan)
    valid = np.zeros(n, bool)
    status = [d.status for d in detections]
    reason = [d.reason for d in detections]
    K, dist = intrinsics.camera_matrix, intrinsics.dist_coeffs
    for i, d in enumerate(detections):
        if not d.usable or d.n_corners < 4:
            continue
        if tuple(d.image_size) != intrinsics.image_size:
            status[i], reason[i] = "failed", (f"image size {d.image_size} differs from the "
                                              f"calibrated {intrinsics.image_size}")
            continue
        obj = d.object_points.astype(np.float64)
        img = d.image_points.astype(np.float64)
        try:
            n_sol, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, K, dist,
                                                            flags=cv2.SOLVEPNP_IPPE)
            if not n_sol:
                raise cv2.error("no solution")
            k = int(np.argmin(np.asarray(errs).ravel()))
            rv, tv = cv2.solvePnPRefineLM(obj, img, K, dist, rvecs[k].copy(), tvecs[k].copy())
        except cv2.error as e:
            status[i], reason[i] = "failed", f"solvePnP failed ({str(e).strip()[:80]})"
            continue
        proj, _ = cv2.projectPoints(obj, rv, tv, K, dist)
        r = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
        Ti = _rt_to_matrix(rv, tv)
        if Ti[2, 3] <= 0:
            status[i], reason[i] = "failed", "pose behind the camera (mirror solution)"
            continue
        T[i], rms[i] = Ti, r
        if max_rms_px is not None and r > max_rms_px:
            reason[i] = f"pose reprojection RMS {r:.2f} px > {max_rms_px} px"
            status[i] = "failed"
            continue
        valid[i] = True
    return BoardPoses(T, rms, np.array([d.n_corners for d in detections], int), valid, status,
                      reason)
