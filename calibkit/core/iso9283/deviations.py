"""Orientation deviations and the input checks every characteristic shares.

**Orientation.** The standard writes orientations as angles a, b, c about the base x, y, z
axes. Here the orientation deviation of an attained pose from a reference is the rotation
vector of ``R_attained · R_referenceᵀ`` in base coordinates (:func:`orientation_deviations`),
whose components equal the a, b, c differences to first order and have no Euler-angle
singularity; means and standard deviations are taken over these components (valid for the
small deviations a robot has).

Shapes and units: attained positions (N, 3) m or poses (N, 4, 4); rotations (N, 3, 3);
deviations (N, 3) rad.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core.errors import DataError


def _split_poses(x, what: str):
    """(positions (N, 3), rotations (N, 3, 3) or None) of points (N, 3) or poses (N, 4, 4)."""
    a = np.asarray(x, float)
    if a.ndim >= 2 and a.shape[-2:] == (4, 4):
        a = a.reshape(-1, 4, 4)
        return a[:, :3, 3].copy(), a[:, :3, :3].copy()
    if a.ndim in (1, 2) and a.shape[-1] == 3:
        return a.reshape(-1, 3).copy(), None
    raise DataError(f"{what} has shape {a.shape}; expected (N, 3) positions or (N, 4, 4) poses.",
                    where=what, fix="Pass positions in m or homogeneous poses.")


def _finite(p, R, what):
    ok = np.isfinite(p).all(axis=1)
    if R is not None:
        ok &= np.isfinite(R).all(axis=(1, 2))
    return p[ok], (None if R is None else R[ok])


def orientation_deviations(rotations, reference=None) -> np.ndarray:
    """Orientation deviations (a, b, c) of rotations from a reference, rad, (N, 3).

    The rotation vector of ``R_j · R_refᵀ`` in base coordinates: rotations about the base x, y,
    z axes, equal to the standard's a, b, c differences to first order.

    Parameters
    ----------
    rotations : (N, 3, 3) array_like
    reference : (3, 3) array_like, optional
        Default: the chordal mean of ``rotations``.
    """
    R = np.asarray(rotations, float).reshape(-1, 3, 3)
    ref = (Rotation.from_matrix(R).mean().as_matrix() if reference is None
           else np.asarray(reference, float).reshape(3, 3))
    return Rotation.from_matrix(R @ ref.T).as_rotvec()


def _need(n, k, what):
    if n < k:
        raise DataError(f"{what} needs at least {k} attained poses, got {n}.", where=what,
                        fix="Measure more cycles (the standard uses 30), or check for drop-outs.")
