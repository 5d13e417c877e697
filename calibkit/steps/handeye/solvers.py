"""The closed-form hand-eye solvers (OpenCV), each checked and scored by the loop's consistency.

OpenCV's ``calibrateHandEye`` (TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS) solves ``A X = X B``;
``calibrateRobotWorldHandEye`` (SHAH, LI) solves ``A X = Y B`` for X and Y at once
(:func:`solve_opencv`, with calibkit's transform names). OpenCV gives no warning when the
motions cannot determine X, or when TSAI silently drops every motion and returns the identity:
:func:`closed_form` checks every answer (NaN, identity, not a rotation) and scores it by the
scatter of the board's pose implied by each view (:func:`loop_residuals`) and, with the
detected corners, by the reprojection RMS.

Shapes and units: valid pose pairs (N, 4, 4), m; X and Y (4, 4); scatter mm and deg,
reprojection px.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.steps.handeye.data import _check_setup, _mean_pose, transform_error

#: OpenCV ``calibrateHandEye`` methods (AX = XB).
HAND_EYE_METHODS = {"TSAI": cv2.CALIB_HAND_EYE_TSAI, "PARK": cv2.CALIB_HAND_EYE_PARK,
                    "HORAUD": cv2.CALIB_HAND_EYE_HORAUD, "ANDREFF": cv2.CALIB_HAND_EYE_ANDREFF,
                    "DANIILIDIS": cv2.CALIB_HAND_EYE_DANIILIDIS}
#: OpenCV ``calibrateRobotWorldHandEye`` methods (AX = YB).
ROBOT_WORLD_METHODS = {"SHAH": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH,
                       "LI": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
ALL_METHODS = tuple(HAND_EYE_METHODS) + tuple(ROBOT_WORLD_METHODS)


def solve_opencv(flange2base, target2cam, setup: str = "eye_in_hand", method: str = "TSAI"
                 ) -> tuple[np.ndarray, np.ndarray | None]:
    """One OpenCV closed form, with calibkit's transform names.

    Parameters
    ----------
    flange2base, target2cam : (N, 4, 4) arrays
        Valid pairs, m.
    setup : {"eye_in_hand", "eye_to_hand"}
    method : str
        One of :data:`ALL_METHODS`.

    Returns
    -------
    X : (4, 4) array
        ``cam2flange`` (eye-in-hand) or ``cam2base`` (eye-to-hand), as OpenCV returned it
        (may be NaN or the identity: see :func:`closed_form` for the checks).
    Y : (4, 4) array or None
        ``target2base`` / ``target2flange`` from the AX = YB methods; None for AX = XB.
    """
    _check_setup(setup)
    F = np.asarray(flange2base, float)
    C = np.asarray(target2cam, float)
    Finv = se3.inverse(F)

    def mat(R, t):
        T = np.eye(4)
        T[:3, :3] = np.asarray(R, float)
        T[:3, 3] = np.asarray(t, float).ravel()
        return T

    if method in HAND_EYE_METHODS:
        G = F if setup == "eye_in_hand" else Finv  # OpenCV's gripper2base / base2gripper
        R, t = cv2.calibrateHandEye(list(G[:, :3, :3]), list(G[:, :3, 3]),
                                    list(C[:, :3, :3]), list(C[:, :3, 3]),
                                    method=HAND_EYE_METHODS[method])
        return mat(R, t), None
    if method in ROBOT_WORLD_METHODS:
        W = C if setup == "eye_in_hand" else se3.inverse(C)  # OpenCV's world2cam
        Rbw, tbw, Rgc, tgc = cv2.calibrateRobotWorldHandEye(
            list(W[:, :3, :3]), list(W[:, :3, 3:4]), list(Finv[:, :3, :3]),
            list(Finv[:, :3, 3:4]), method=ROBOT_WORLD_METHODS[method])
        base2world, gripper2cam = mat(Rbw, tbw), mat(Rgc, tgc)
        if setup == "eye_in_hand":
            return se3.inverse(gripper2cam), se3.inverse(base2world)
        return se3.inverse(base2world), se3.inverse(gripper2cam)
    raise DataError(f"Unknown hand-eye method {method!r}.", where="solve_opencv",
                    fix=f"use one of {', '.join(ALL_METHODS)}.")


def loop_residuals(flange2base, target2cam, X, Y=None, setup: str = "eye_in_hand",
                   point=None) -> dict:
    """How well X (and Y) close the loop: the board's pose implied by each view.

    Parameters
    ----------
    flange2base, target2cam : (N, 4, 4) arrays
    X : (4, 4) array
    Y : (4, 4) array, optional
        Default: the mean of the per-view estimates of Y.
    point : (3,) array, optional
        Point of the board whose scatter is measured (default the board origin), m.

    Returns
    -------
    dict
        ``Y`` (4, 4); ``Y_i`` (N, 4, 4) per-view estimates; ``position_mm`` (N,) and
        ``rotation_deg`` (N,) distance of each from Y; ``position_rms_mm``,
        ``rotation_rms_deg``.
    """
    F = np.asarray(flange2base, float)
    C = np.asarray(target2cam, float)
    if setup == "eye_in_hand":
        Yi = F @ X @ C
    else:
        Yi = se3.inverse(F) @ X @ C
    Ym = _mean_pose(Yi) if Y is None else np.asarray(Y, float)
    if point is not None and Y is None:
        # the mean of the board point, not of the origin, for a fair scatter
        p = np.asarray(point, float)
        Ym[:3, 3] = np.mean(Yi[:, :3, :3] @ p + Yi[:, :3, 3], axis=0) - Ym[:3, :3] @ p
    rot, pos = transform_error(Yi, np.broadcast_to(Ym, Yi.shape), point)
    return {"Y": Ym, "Y_i": Yi, "position_mm": pos, "rotation_deg": rot,
            "position_rms_mm": float(np.sqrt(np.mean(pos ** 2))),
            "rotation_rms_deg": float(np.sqrt(np.mean(rot ** 2)))}


@dataclass
class MethodResult:
    """One solver's answer and how good it is.

    Attributes
    ----------
    name : str
        OpenCV method or ``"calibkit refined"``.
    kind : str
        ``"AX=XB"``, ``"AX=YB"`` or ``"refined"``.
    X, Y : (4, 4) arrays
    ok : bool
    problem : str
        Why the result is rejected ('' when ok).
    position_rms_mm, rotation_rms_deg : float
        Scatter of the board pose implied by each view (loop consistency).
    reprojection_rms_px : float
        Corner reprojection RMS with this X, Y and the robot poses as measured (NaN without
        images).
    seconds : float
    """

    name: str
    kind: str
    X: np.ndarray
    Y: np.ndarray
    ok: bool
    problem: str
    position_rms_mm: float
    rotation_rms_deg: float
    reprojection_rms_px: float = np.nan
    seconds: float = 0.0


def _check_result(X: np.ndarray, method: str) -> str:
    if not np.all(np.isfinite(X)):
        return "returned NaN (not enough informative motions)"
    if not se3.is_rotation(X[:3, :3], tol=1e-6):
        return "returned a matrix that is not a rotation"
    if np.allclose(X, np.eye(4), atol=1e-12):
        return ("returned exactly the identity: it dropped every motion (rotations too small "
                "or all about one axis)" if method == "TSAI" else "returned the identity")
    return ""


def closed_form(flange2base, target2cam, setup: str = "eye_in_hand",
                methods: Sequence[str] = ALL_METHODS, point=None, views=None,
                intrinsics=None) -> list[MethodResult]:
    """Run the OpenCV closed forms and check each answer.

    Parameters
    ----------
    flange2base, target2cam : (N, 4, 4) arrays
        Valid pairs.
    setup : {"eye_in_hand", "eye_to_hand"}
    methods : sequence of str
    point : (3,) array, optional
        Board point for the loop scatter (the board centre is a good choice), m.
    views : list of (object_points (K, 3), image_points (K, 2)), optional
        The detected corners of each view, to report the reprojection RMS of each method.
    intrinsics : CameraIntrinsics, optional
        Needed with ``views``.

    Returns
    -------
    list of MethodResult
        In the order of ``methods``.
    """
    out = []
    for m in methods:
        t0 = time.perf_counter()
        try:
            X, Y = solve_opencv(flange2base, target2cam, setup, m)
            problem = _check_result(X, m)
        except cv2.error as e:
            X, Y, problem = np.full((4, 4), np.nan), None, f"OpenCV error: {str(e).strip()[:120]}"
        dt = time.perf_counter() - t0
        if problem:
            out.append(MethodResult(m, "AX=XB" if m in HAND_EYE_METHODS else "AX=YB", X,
                                    np.full((4, 4), np.nan) if Y is None else Y, False, problem,
                                    np.nan, np.nan, np.nan, dt))
            continue
        lr = loop_residuals(flange2base, target2cam, X, Y, setup, point)
        rp = np.nan
        if views is not None and intrinsics is not None:
            rp = _reprojection_rms(flange2base, X, lr["Y"], setup, views, intrinsics)
        out.append(MethodResult(m, "AX=XB" if m in HAND_EYE_METHODS else "AX=YB", X, lr["Y"],
                                True, "", lr["position_rms_mm"], lr["rotation_rms_deg"], rp, dt))
    return out


def _predict_target2cam(F, X, Y, setup):
    if setup == "eye_in_hand":
        return se3.inverse(X) @ se3.inverse(F) @ Y
    return se3.inverse(X) @ F @ Y


def _reprojection_rms(F, X, Y, setup, views, intrinsics) -> float:
    from calibkit.core.vision import project_points

    A = _predict_target2cam(np.asarray(F, float), X, Y, setup)
    sq, n = 0.0, 0
    for Ai, (obj, img) in zip(A, views):
        pc = obj @ Ai[:3, :3].T + Ai[:3, 3]
        uv = project_points(pc, intrinsics.camera_matrix, intrinsics.dist_coeffs)
        sq += float(np.sum((uv - img) ** 2))
        n += len(img)
    return float(np.sqrt(sq / max(n, 1)))


def _best_closed_form(results: list[MethodResult]) -> MethodResult:
    ok = [r for r in results if r.ok]
    if not ok:
        raise DataError("Every closed-form hand-eye method failed: " + "; ".join(
            f"{r.name} {r.problem}" for r in results), where="closed_form",
            fix="check the motion diagnostics and the transform directions.")
    if all(np.isfinite(r.reprojection_rms_px) for r in ok):
        return min(ok, key=lambda r: r.reprojection_rms_px)
    p0 = min(r.position_rms_mm for r in ok) or 1e-9
    r0 = min(r.rotation_rms_deg for r in ok) or 1e-9
    return min(ok, key=lambda r: r.position_rms_mm / p0 + r.rotation_rms_deg / r0)
