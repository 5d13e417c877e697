"""The hand-eye data and its conventions: setups, input checks, relative motions, SE(3) tools.

Frames and directions (every name is ``a2b``: maps coordinates in a to b)
------------------------------------------------------------------------
``flange2base``  robot flange in the robot base, from the robot (joint readings through the
                 kinematic model, calibrated when step 04 ran).
``target2cam``   the board in the camera, from the images (:func:`calibkit.core.vision.board_poses`).

=============  ====================  ===================  ==================================
setup          unknown X             unknown Y            closes the loop
=============  ====================  ===================  ==================================
eye_in_hand    ``cam2flange``        ``target2base``      ``flange2base · X · target2cam = Y``
eye_to_hand    ``cam2base``          ``target2flange``    ``flange2base · Y = X · target2cam``
=============  ====================  ===================  ==================================

Relative motions between poses i and j give ``A X = X B``: eye-in-hand
``A = flange2base_j⁻¹ flange2base_i``, eye-to-hand ``A = flange2base_j flange2base_i⁻¹``, and
``B = target2cam_j target2cam_i⁻¹`` (:func:`relative_motions`). :func:`check_inputs` checks
shapes, rotations, units (mm where m are expected) and alignment: failed detections stay as NaN
rows, never shift the poses.

Shapes and units: poses (N, 4, 4), m; motions (K, 4, 4) with their pose indices (K, 2);
:func:`rotation_angle_deg` and :func:`transform_error` report deg and mm.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core import se3
from calibkit.core.errors import DataError

SETUPS = ("eye_in_hand", "eye_to_hand")

_NAMES = {"eye_in_hand": ("cam2flange", "target2base", "flange", "base"),
          "eye_to_hand": ("cam2base", "target2flange", "base", "flange")}


def _check_setup(setup: str) -> str:
    if setup not in SETUPS:
        raise DataError(f"Unknown hand-eye setup {setup!r}.", where="calibkit.steps.handeye",
                        fix="use 'eye_in_hand' (camera on the flange: X = cam2flange) or "
                            "'eye_to_hand' (camera fixed in the cell: X = cam2base).")
    return setup


def _exp(xi: np.ndarray) -> np.ndarray:
    """(..., 6) ``[rotation vector (rad), translation (m)]`` -> (..., 4, 4)."""
    xi = np.asarray(xi, dtype=float)
    shape = xi.shape[:-1]
    flat = xi.reshape(-1, 6)
    out = np.zeros((flat.shape[0], 4, 4))
    out[:, :3, :3] = Rotation.from_rotvec(flat[:, :3]).as_matrix()
    out[:, :3, 3] = flat[:, 3:]
    out[:, 3, 3] = 1.0
    return out.reshape(shape + (4, 4))


def rotation_angle_deg(R) -> np.ndarray:
    """Rotation angle of rotation matrices (..., 3, 3), deg (robust near 0 and 180°)."""
    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    ok = np.all(np.isfinite(flat), axis=(1, 2))
    ok[ok] = np.linalg.det(flat[ok]) > 0.5  # not a rotation (an OpenCV failure): NaN
    out = np.full(flat.shape[0], np.nan)
    if ok.any():
        out[ok] = np.degrees(np.linalg.norm(Rotation.from_matrix(flat[ok]).as_rotvec(), axis=1))
    return out.reshape(R.shape[:-2])


def transform_error(T_est, T_ref, point=None) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (deg) and translation (mm) differences between transforms (..., 4, 4).

    ``point`` (3,) in the source frame: compare where that point lands instead of the origin.
    """
    T_est, T_ref = np.asarray(T_est, float), np.asarray(T_ref, float)
    rot = rotation_angle_deg(T_est[..., :3, :3] @ np.swapaxes(T_ref[..., :3, :3], -1, -2))
    if point is None:
        dt = T_est[..., :3, 3] - T_ref[..., :3, 3]
    else:
        p = np.asarray(point, float)
        dt = (T_est[..., :3, :3] @ p + T_est[..., :3, 3]) - (T_ref[..., :3, :3] @ p
                                                             + T_ref[..., :3, 3])
    return rot, np.linalg.norm(dt, axis=-1) * 1e3


def _mean_pose(T: np.ndarray) -> np.ndarray:
    """Chordal mean rotation and mean translation of (N, 4, 4) poses."""
    M = np.sum(T[:, :3, :3], axis=0)
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    out = np.eye(4)
    out[:3, :3] = U @ D @ Vt
    out[:3, 3] = np.mean(T[:, :3, 3], axis=0)
    return out


def _screw(T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Angle (rad), unit axis and translation along the axis (m) of (K, 4, 4) motions."""
    rv = Rotation.from_matrix(T[:, :3, :3]).as_rotvec()
    th = np.linalg.norm(rv, axis=1)
    axis = rv / np.maximum(th, 1e-12)[:, None]
    d = np.einsum("ki,ki->k", axis, T[:, :3, 3])
    return th, axis, d


def _check_batch(T, name: str, where: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.ndim == 2 and T.shape == (4, 4):
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise DataError(f"{name} must be an (N, 4, 4) array of homogeneous transforms, got "
                        f"shape {T.shape}.", where=where,
                        fix="pass one 4x4 matrix per pose (m, rotation matrix in the upper left).")
    return T


def check_inputs(flange2base, target2cam, where: str = "hand-eye data",
                 length_limit: float = 20.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """Validate the pose pairs and say which can be used.

    Parameters
    ----------
    flange2base : (N, 4, 4) array
        Robot flange poses, m.
    target2cam : (N, 4, 4) array
        Board poses in the camera, m; NaN rows for images without a detection (they keep
        their place so that image i stays with robot pose i).
    where : str
        Name of the data for messages.
    length_limit : float
        A translation longer than this (m) is taken as millimetres given for metres.

    Returns
    -------
    flange2base, target2cam : (N, 4, 4) arrays
    valid : (N,) bool array
        Both poses finite.
    notes : list of str
        Why rows are not valid.

    Raises
    ------
    DataError
        Different numbers of robot poses and images, a matrix that is not a rigid transform,
        millimetres (or mixed units) where metres are expected.
    """
    F = _check_batch(flange2base, "flange2base", where)
    C = _check_batch(target2cam, "target2cam", where)
    if len(F) != len(C):
        raise DataError(f"{len(F)} robot poses but {len(C)} board poses / images.", where=where,
                        fix="give exactly one image per robot pose, in the same order (use None "
                            "or NaN for an image that failed, never drop it).")
    notes = []
    okF = np.all(np.isfinite(F), axis=(1, 2))
    okC = np.all(np.isfinite(C), axis=(1, 2))
    for name, T, ok in (("flange2base", F, okF), ("target2cam", C, okC)):
        for i in np.flatnonzero(ok):
            if not se3.is_rotation(T[i, :3, :3], tol=1e-4) or not np.allclose(
                    T[i, 3], [0, 0, 0, 1], atol=1e-9):
                raise DataError(f"{name} of pose {i} is not a rigid transform (rotation part "
                                "not orthonormal with det +1, or last row not 0 0 0 1).",
                                where=f"{where}, pose {i}",
                                fix="check the conversion from the robot's / camera's pose "
                                    "format (Euler convention, quaternion order).")
        norms = np.linalg.norm(T[ok, :3, 3], axis=1)
        if norms.size:
            big = np.flatnonzero(ok)[norms > length_limit]
            if big.size == norms.size:
                raise DataError(f"Every {name} translation is longer than {length_limit:g} m "
                                f"(median {np.median(norms):.4g}): millimetres given where "
                                "metres are expected?", where=where,
                                fix=f"convert {name} translations to metres (divide by 1000).")
            if big.size:
                raise DataError(f"Mixed units in {name}: poses {big[:10].tolist()} have "
                                f"translations of {norms[norms > length_limit][:3].round(1)} "
                                f"while the median is {np.median(norms):.3g}.",
                                where=f"{where}, poses {big[:10].tolist()}",
                                fix="convert every translation to metres (these look like mm).")
    for i in np.flatnonzero(~okF):
        notes.append(f"pose {i}: robot pose missing")
    for i in np.flatnonzero(okF & ~okC):
        notes.append(f"pose {i}: no board pose (image failed)")
    return F, C, okF & okC, notes


def relative_motions(flange2base, target2cam, setup: str = "eye_in_hand", pairs: str = "all"):
    """Relative motions ``A`` (robot) and ``B`` (camera) with ``A X = X B``.

    Parameters
    ----------
    flange2base, target2cam : (N, 4, 4) arrays
        Valid pose pairs only (no NaN).
    setup : {"eye_in_hand", "eye_to_hand"}
    pairs : {"all", "consecutive"}
        Every pair i < j, or (i, i + 1).

    Returns
    -------
    A, B : (K, 4, 4) arrays
    ij : (K, 2) int array
        Pose indices of each motion (into the arrays given).
    """
    _check_setup(setup)
    F, C = np.asarray(flange2base, float), np.asarray(target2cam, float)
    n = len(F)
    if pairs == "consecutive":
        ij = np.array([(i, i + 1) for i in range(n - 1)], int).reshape(-1, 2)
    else:
        ij = np.array([(i, j) for i in range(n) for j in range(i + 1, n)], int).reshape(-1, 2)
    i, j = ij[:, 0], ij[:, 1]
    if setup == "eye_in_hand":
        A = se3.inverse(F[j]) @ F[i]
    else:
        A = F[j] @ se3.inverse(F[i])
    B = C[j] @ se3.inverse(C[i])
    return A, B, ij
