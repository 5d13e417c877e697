"""The touches: orientations to touch one point from, and joint readings exported by a controller.

:func:`touch_orientations` spreads N tool orientations (tilted around, spun about the tool
axis) for a well-conditioned N-point fit; :func:`read_joint_readings` reads a controller's CSV
of touches with checks (missing columns, non-numbers, degrees where radians are expected).

Shapes and units: orientations (n, 3, 3) in base; joint readings (N, n) rad / m.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core.errors import DataError


def touch_orientations(n: int, tilt_deg: float = 45.0, spin_deg: float = 90.0,
                       approach=(0.0, 0.0, -1.0), first_vertical: bool = True,
                       rng: np.random.Generator | None = None) -> np.ndarray:
    """TCP orientations for N touches on one point: tilted around, spun about the tool axis.

    The tool z axis points along ``approach`` (down onto the point) for the first touch, and is
    tilted by ``tilt_deg`` at evenly spread azimuths for the others, each spun about the tool
    axis by alternately ±``spin_deg``/2 (a little random jitter with ``rng``).

    Returns
    -------
    (n, 3, 3) array
        TCP orientations in base.
    """
    a = np.asarray(approach, float)
    a = a / np.linalg.norm(a)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x0 = ref - (ref @ a) * a
    x0 /= np.linalg.norm(x0)
    R0 = np.column_stack([x0, np.cross(a, x0), a])
    out = []
    m = n - 1 if first_vertical else n
    for k in range(n):
        if first_vertical and k == 0:
            out.append(R0)
            continue
        i = k - 1 if first_vertical else k
        az = 2 * np.pi * i / max(m, 1) + (rng.uniform(-0.1, 0.1) if rng is not None else 0.0)
        spin = (spin_deg / 2) * (1 if i % 2 == 0 else -1)
        if rng is not None:
            spin += rng.uniform(-5, 5)
        tilt_axis = np.array([np.cos(az), np.sin(az), 0.0])
        Rt = Rotation.from_rotvec(np.radians(tilt_deg) * (R0 @ tilt_axis)).as_matrix()
        Rs = Rotation.from_euler("z", spin, degrees=True).as_matrix()
        out.append(Rt @ R0 @ Rs)
    return np.array(out)


def read_joint_readings(path, joint_names, angle_unit: str = "rad"):
    """Joint readings of touches exported from a controller: a CSV with one column per joint.

    Parameters
    ----------
    path : path-like
        CSV file with a header naming the joints (extra columns, e.g. ``label``, are kept as
        labels when named ``label`` or ``touch``).
    joint_names : list of str
        The model's joint names, in order.
    angle_unit : {"rad", "deg"}
        Unit of the revolute joints in the file (converted to rad).

    Returns
    -------
    q : (N, n) array, rad / m
    labels : list of str

    Raises
    ------
    DataError
        Missing joint columns, non-numeric or non-finite values, or radians that look like
        degrees (|q| > 2π).
    """
    import pandas as pd

    try:
        df = pd.read_csv(path)
    except (OSError, ValueError) as e:
        raise DataError(f"Cannot read the touches file ({e}).", where=str(path),
                        fix="export the joint readings as CSV with a header row.") from None
    missing = [j for j in joint_names if j not in df.columns]
    if missing:
        raise DataError(f"Joint columns {missing} are missing (found {list(df.columns)}).",
                        where=str(path), fix="name one column per joint as in the robot model.")
    try:
        q = df[list(joint_names)].to_numpy(float)
    except ValueError:
        raise DataError("A joint reading is not a number.", where=str(path),
                        fix="check the export's decimal separator.") from None
    bad = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
    if bad.size:
        raise DataError(f"Rows {(bad + 2).tolist()} have missing or non-finite readings.",
                        where=str(path), fix="re-record those touches.")
    if angle_unit == "deg":
        q = np.radians(q)
    elif np.max(np.abs(q), initial=0.0) > 2 * np.pi + 1e-6:
        raise DataError(f"Joint readings up to {np.max(np.abs(q)):.4g}: degrees where radians are "
                        "expected?", where=str(path), fix="pass angle_unit='deg'.")
    col = next((c for c in ("label", "touch") if c in df.columns), None)
    labels = ([str(v) for v in df[col]] if col else [f"T{k + 1}" for k in range(len(q))])
    return q, labels
