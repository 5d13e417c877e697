"""Elementary transforms of the chain: the closed-form MDH row constant, the 6-vector frame
correction δ and a fast row-wise cross product."""

from __future__ import annotations

import math

import numpy as np


def _cross(u, v) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (np.cross is slow on small batches)."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    out[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    out[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    out[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return out


def _row_constant(alpha, a, beta, theta) -> np.ndarray:
    """``Rx(alpha)·Tx(a)·Ry(beta)·Rz(theta)`` in closed form (the hot path of the chain)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    ct, st = math.cos(theta), math.sin(theta)
    return np.array([
        [cb * ct, -cb * st, sb, a],
        [sa * sb * ct + ca * st, -sa * sb * st + ca * ct, -sa * cb, 0.0],
        [-ca * sb * ct + sa * st, ca * sb * st + sa * ct, ca * cb, 0.0],
        [0.0, 0.0, 0.0, 1.0]])


def delta_transform(v) -> np.ndarray:
    """4x4 ``Tx(x)·Ty(y)·Tz(z)·Rx(rx)·Ry(ry)·Rz(rz)`` of a 6-vector (m, rad): a frame correction."""
    x, y, z, rx, ry, rz = v
    T = _row_constant(rx, 0.0, ry, rz)
    T[:3, 3] = (x, y, z)
    return T
