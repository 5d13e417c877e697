"""What every measurement reader shares: reporting non-finite values, rotations from Euler
angles or quaternions (with their conventions), and the ``meta`` record of a reader."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core.errors import DataError
from calibkit.io import units as U
from calibkit.io.table import Table


def report_non_finite(arrays: dict, pose_ids, meta: dict, where: str, limit: int = 10) -> None:
    """Record non-finite values per column in ``meta["non_finite"]`` and a warning.

    Parameters
    ----------
    arrays : dict of str -> (N,) array
        Column name (as in the file) → values.
    pose_ids : (N,) array
    meta : dict
        Gets ``non_finite`` ({column: [pose ids]}) and a line in ``warnings``.
    """
    bad = {}
    rows = np.zeros(len(pose_ids), dtype=bool)
    for name, v in arrays.items():
        m = ~np.isfinite(np.asarray(v, dtype=float))
        if m.any():
            bad[name] = [int(i) for i in np.asarray(pose_ids)[m]]
            rows |= m
    if bad:
        meta["non_finite"] = bad
        ids = np.asarray(pose_ids)[rows]
        shown = ", ".join(str(int(i)) for i in ids[:limit]) + (" …" if ids.size > limit else "")
        meta["warnings"].append(
            f"{ids.size} row(s) have missing or non-finite values (poses {shown}; columns "
            f"{', '.join(list(bad)[:8])}); they are kept as read and clean() excludes them.")


def rotation_from_euler(angles, convention: str, unit: str, where: str) -> np.ndarray:
    """Rotation matrices from Euler angles.

    Parameters
    ----------
    angles : (N, 3) array
        In ``unit``; rows with NaN give NaN matrices.
    convention : str
        scipy sequence: upper case = intrinsic (``"XYZ"``: R = Rx·Ry·Rz about the moving
        axes), lower case = extrinsic (``"xyz"``: R = Rz·Ry·Rx, URDF roll-pitch-yaw).
    unit : {"rad", "deg"}

    Returns
    -------
    (N, 3, 3) array
    """
    angles = np.asarray(angles, dtype=float) * U.angle_factor(unit, where)
    out = np.full((angles.shape[0], 3, 3), np.nan)
    ok = np.isfinite(angles).all(axis=1)
    if ok.any():
        try:
            out[ok] = Rotation.from_euler(convention, angles[ok]).as_matrix()
        except ValueError as e:
            raise DataError(f"Bad Euler convention {convention!r}: {e}", where=where,
                            fix="Use a scipy sequence like 'XYZ' (intrinsic) or 'xyz' "
                                "(extrinsic).") from None
    return out


def rotation_from_quaternion(quat_xyzw, where: str, warnings: list,
                             tol: float = 1e-3) -> np.ndarray:
    """Rotation matrices from scalar-last quaternions (N, 4), normalised; NaN rows stay NaN."""
    qv = np.asarray(quat_xyzw, dtype=float)
    out = np.full((qv.shape[0], 3, 3), np.nan)
    ok = np.isfinite(qv).all(axis=1)
    norm = np.linalg.norm(qv, axis=1)
    zero = ok & (norm < 1e-9)
    if zero.any():
        raise DataError(f"Zero quaternion in rows {np.flatnonzero(zero)[:10].tolist()}.",
                        where=where, fix="Correct or delete those rows.")
    off = ok & (np.abs(norm - 1) > tol)
    if off.any():
        warnings.append(f"{int(off.sum())} quaternion(s) not of unit norm (largest deviation "
                        f"{np.abs(norm[off] - 1).max():.2g}); normalised.")
    if ok.any():
        out[ok] = Rotation.from_quat(qv[ok]).as_matrix()
    return out


def new_meta(table: Table, fmt: str) -> dict:
    """The meta dict every reader starts from."""
    return {"format": fmt, "file": table.path.name, "path": str(table.path), "sep": table.sep,
            "decimal": table.decimal, "rows": int(len(table.df)), "units": {},
            "conventions": {}, "columns": {}, "ignored_columns": {},
            "warnings": list(table.warnings)}
