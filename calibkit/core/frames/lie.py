"""SE(3) helpers of the frame covariances: hat, adjoint, exponential and logarithm.

The covariance of a frame ``T`` is that of the **right (body) perturbation** ξ = (ρ, φ),
``T_true = T · exp(ξ^)``, ρ in m and φ in rad, both in the frame's *own* axes (the axes of
frame a for ``a2b``). :func:`exp6` / :func:`log6` map ξ (6,) to and from a 4×4 frame (with
SE(3)'s left Jacobian for the translation), :func:`adjoint` is the 6×6 ``Ad(T)`` that moves a
perturbation between frames, :func:`hat` the 3×3 cross-product matrix ``[v]×``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def hat(v) -> np.ndarray:
    """Skew matrix ``[v]×`` of a 3-vector (``hat(a) @ b == cross(a, b)``)."""
    x, y, z = np.asarray(v, float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def adjoint(T) -> np.ndarray:
    """Adjoint (6, 6) of a transform for twists ordered (ρ, φ): ``[[R, [t]× R], [0, R]]``."""
    T = np.asarray(T, float)
    R, t = T[:3, :3], T[:3, 3]
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = R
    out[:3, 3:] = hat(t) @ R
    return out


def _left_jacobian(phi: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(phi))
    K = hat(phi)
    if th < 1e-8:
        return np.eye(3) + 0.5 * K
    return (np.eye(3) + (1 - np.cos(th)) / th ** 2 * K + (th - np.sin(th)) / th ** 3 * K @ K)


def exp6(xi) -> np.ndarray:
    """Exponential map of a twist ξ = (ρ, φ) (m, rad) to a 4×4 transform."""
    xi = np.asarray(xi, float).reshape(6)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(xi[3:]).as_matrix()
    T[:3, 3] = _left_jacobian(xi[3:]) @ xi[:3]
    return T


def log6(T) -> np.ndarray:
    """Logarithm of a 4×4 transform: the twist (ρ, φ) with ``exp6(ξ) == T``."""
    T = np.asarray(T, float)
    phi = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    return np.concatenate([np.linalg.solve(_left_jacobian(phi), T[:3, 3]), phi])
