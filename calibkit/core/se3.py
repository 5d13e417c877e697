"""Rigid-body transforms on numpy arrays (4x4 homogeneous matrices, batched).

Pure functions, no I/O. Batches have shape (N, 4, 4). Angles in rad, lengths in m.
The roll-pitch-yaw convention is URDF's: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

_AXES = {"x": 0, "y": 1, "z": 2}


def elementary(kind: str, value: np.ndarray) -> np.ndarray:
    """Batch of elementary transforms ``Rx, Ry, Rz`` (rotation) or ``Tx, Ty, Tz`` (translation).

    Parameters
    ----------
    kind : {"Rx", "Ry", "Rz", "Tx", "Ty", "Tz"}
    value : (N,) array
        Angles (rad) or displacements (m).

    Returns
    -------
    (N, 4, 4) array
    """
    value = np.asarray(value, dtype=float)
    n = value.shape[0]
    out = np.zeros((n, 4, 4))
    out[:, 0, 0] = out[:, 1, 1] = out[:, 2, 2] = out[:, 3, 3] = 1.0
    ax = _AXES[kind[1]]
    if kind[0] == "T":
        out[:, ax, 3] = value
        return out
    c, s = np.cos(value), np.sin(value)
    i, j = [(1, 2), (2, 0), (0, 1)][ax]
    out[:, i, i] = c
    out[:, j, j] = c
    out[:, i, j] = -s
    out[:, j, i] = s
    return out


def rot_x(a: float) -> np.ndarray:
    """4x4 rotation about x by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)  # scalar path: these are called in solver inner loops
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    """4x4 rotation about y by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s, 0], [0, 1.0, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def rot_z(a: float) -> np.ndarray:
    """4x4 rotation about z by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])


def trans(xyz) -> np.ndarray:
    """4x4 pure translation by ``xyz`` (m)."""
    out = np.eye(4)
    out[:3, 3] = xyz
    return out


def matrix_from_xyz_rpy(xyz, rpy) -> np.ndarray:
    """4x4 transform from a translation (m) and URDF roll-pitch-yaw (rad)."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic xyz == Rz Ry Rx
    out[:3, 3] = xyz
    return out


def xyz_rpy_from_matrix(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and URDF roll-pitch-yaw (rad) of a 4x4 transform."""
    T = np.asarray(T, dtype=float)
    r = T[:3, :3]
    # atan2 formulas keep full precision away from pitch = ±90°; scipy warns at gimbal lock
    pitch = np.arctan2(-r[2, 0], np.hypot(r[0, 0], r[1, 0]))
    if np.hypot(r[0, 0], r[1, 0]) < 1e-12:
        roll, yaw = np.arctan2(-r[1, 2], r[1, 1]), 0.0
    else:
        roll = np.arctan2(r[2, 1], r[2, 2])
        yaw = np.arctan2(r[1, 0], r[0, 0])
    return T[:3, 3].copy(), np.array([roll, pitch, yaw])


def inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a homogeneous transform or a batch (..., 4, 4)."""
    T = np.asarray(T, dtype=float)
    out = np.zeros_like(T)
    rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def rotvec_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis·angle, rad) of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    out = Rotation.from_matrix(flat).as_rotvec()
    return out.reshape(R.shape[:-2] + (3,))


def pose_error(T_meas: np.ndarray, T_pred: np.ndarray) -> np.ndarray:
    """Pose error ``[p_meas - p_pred, rotvec(R_meas R_predᵀ)]`` (m, rad), world-frame rotation.

    Parameters
    ----------
    T_meas, T_pred : (N, 4, 4) arrays

    Returns
    -------
    (N, 6) array
    """
    dp = T_meas[:, :3, 3] - T_pred[:, :3, 3]
    dr = rotvec_from_matrix(T_meas[:, :3, :3] @ np.swapaxes(T_pred[:, :3, :3], 1, 2))
    return np.hstack([dp, dr])


def is_rotation(R: np.ndarray, tol: float = 1e-6) -> bool:
    """True when ``R`` (3x3) is orthonormal with determinant +1 to ``tol``."""
    R = np.asarray(R, dtype=float)
    return bool(
        R.shape == (3, 3)
        and np.all(np.isfinite(R))
        and np.allclose(R @ R.T, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1.0) < tol
    )


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Rigid transform (no scale) that best maps ``src`` onto ``dst`` (Kabsch / Umeyama).

    Parameters
    ----------
    src, dst : (M, 3) arrays
        Corresponding points.

    Returns
    -------
    (4, 4) array
        T minimising ``sum ‖R src_i + t − dst_i‖²``.
    """
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    U, _, Vt = np.linalg.svd((src - cs).T @ (dst - cd))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    T = np.eye(4)
    T[:3, :3] = Vt.T @ D @ U.T
    T[:3, 3] = cd - T[:3, :3] @ cs
    return T
