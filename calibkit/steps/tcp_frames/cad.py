"""A CAD / drawing TCP value: entered as a checked ``tcp2flange`` and touch-checked.

:func:`tcp_from_cad` refuses non-finite values, millimetres where metres are expected and
rotations that are not proper; :func:`touch_check` asks whether the tips of a TCP value at the
touches meet in one point, and how far (in σ) it is from the TCP fitted from the same touches.

Shapes and units: xyz m, rpy rad (URDF roll-pitch-yaw); flange poses (N, 4, 4), m; the check
reports mm.
"""

from __future__ import annotations

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.core.frames import check_frame
from calibkit.steps.tcp_frames.position import TcpResult


def tcp_from_cad(xyz, rpy=(0.0, 0.0, 0.0), matrix=None) -> np.ndarray:
    """A CAD / drawing TCP value as a checked tcp2flange (4, 4).

    Parameters
    ----------
    xyz : (3,) array_like
        TCP position on the flange, m (convert mm from the drawing at the edge).
    rpy : (3,) array_like
        URDF roll-pitch-yaw, rad.
    matrix : (4, 4) array_like, optional
        Give the full matrix instead (checked: orthonormal, right-handed).

    Raises
    ------
    DataError
        Non-finite values, a TCP longer than 2 m (units: mm where m is expected?), a rotation that
        is not orthonormal or is left-handed.
    """
    if matrix is not None:
        return check_frame(matrix, "tcp_from_cad(matrix)")
    xyz = np.asarray(xyz, float).reshape(3)
    rpy = np.asarray(rpy, float).reshape(3)
    if not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(rpy))):
        raise DataError("The CAD TCP has non-finite values.", where="tcp_from_cad",
                        fix="enter x, y, z in m and roll, pitch, yaw in rad.")
    if np.linalg.norm(xyz) > 2.0:
        raise DataError(f"The CAD TCP is {np.linalg.norm(xyz):.4g} m from the flange: that looks "
                        "like millimetres where metres are expected.", where="tcp_from_cad",
                        fix="divide the drawing's mm values by 1000.")
    return se3.matrix_from_xyz_rpy(xyz, rpy)


def touch_check(tcp2flange, flange2base, *, fitted: TcpResult | None = None,
                tol: float = 0.3e-3) -> dict:
    """Check a TCP value (e.g. from CAD) against the touches: do its tips meet in one point?

    Parameters
    ----------
    tcp2flange : (4, 4) or (3,) array_like
        The TCP to check (its position is what the touches test).
    flange2base : (N, 4, 4) array_like
        Flange poses at the touches.
    fitted : TcpResult, optional
        The TCP fitted from the same touches: adds the offset between the two and how many σ it is.
    tol : float
        Largest acceptable distance of a tip from the mean tip, m.

    Returns
    -------
    dict
        ``spread_mm`` (largest distance of a touch's tip from the mean tip), ``rms_mm``,
        ``tips_mm`` (N, 3), ``ok`` (spread ≤ tol), and with ``fitted``: ``offset_mm`` (3,) and
        ``offset_norm_mm`` (CAD − fitted, flange frame), ``offset_sigma`` (Mahalanobis distance),
        ``fitted_spread_mm``.
    """
    t = np.asarray(tcp2flange, float)
    t = t[:3, 3] if t.shape == (4, 4) else t.reshape(3)
    F = np.asarray(flange2base, float).reshape(-1, 4, 4)
    tips = np.einsum("nij,j->ni", F[:, :3, :3], t) + F[:, :3, 3]
    d = np.linalg.norm(tips - tips.mean(axis=0), axis=1)
    out = {"spread_mm": float(d.max() * 1e3), "rms_mm": float(np.sqrt(np.mean(d ** 2)) * 1e3),
           "tips_mm": tips * 1e3, "ok": bool(d.max() <= tol), "tol_mm": tol * 1e3}
    if fitted is not None:
        off = t - fitted.xyz
        out["offset_mm"] = off * 1e3
        out["offset_norm_mm"] = float(np.linalg.norm(off) * 1e3)
        C = fitted.tcp_cov
        out["offset_sigma"] = float(np.sqrt(off @ np.linalg.pinv(C) @ off)) if np.trace(C) > 0 \
            else float("inf")
        tf = np.einsum("nij,j->ni", F[:, :3, :3], fitted.xyz) + F[:, :3, 3]
        out["fitted_spread_mm"] = float(np.linalg.norm(tf - tf.mean(axis=0), axis=1).max() * 1e3)
    return out
