"""Units at the edge: conversion factors and plausibility checks of measured columns.

Everything inside calibkit is SI (m, rad). Readers convert declared units with
:func:`length_factor` / :func:`angle_factor` and run :func:`check_lengths` /
:func:`check_angles` on every column *in the declared unit, before conversion*, so that a file
whose values contradict the declared unit stops with a :class:`~calibkit.core.errors.DataError`
naming the column and the unit to declare, instead of fitting a robot that is 1000× too big.

The thresholds are for a robot cell: target coordinates within tens of metres of the
instrument, joint angles within a few turns.

- Declared **m** and median \\|value\\| > 20 → "looks like mm" (error); 5 < median ≤ 20 → warning.
- Declared **mm** and median \\|value\\| < 5 (with the largest below 20) → "looks like m"
  (error); 5 ≤ median < 20 → warning.
- Declared **rad** and max \\|value\\| > 2π·1.1 → "looks like degrees" (error); 2π < max ≤ 2π·1.1
  → warning. Declared **deg** and every \\|value\\| ≤ 2π·1.1 with a spread over 0.5 → warning
  (radians?).
- **Mixed units** in one column (most rows plausible, a few 1000× / 57× larger) → error listing
  the rows.
"""

from __future__ import annotations

import math

import numpy as np

from calibkit.core.errors import DataError

LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "um": 1e-6, "µm": 1e-6, "in": 0.0254}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0, "mrad": 1e-3}

#: Largest plausible |coordinate| of a target in a robot cell, m.
MAX_CELL_LENGTH_M = 20.0
#: Largest plausible |joint angle|, rad (a little over one turn).
MAX_JOINT_ANGLE_RAD = 2.0 * math.pi * 1.1


def length_factor(unit: str, where: str = "units") -> float:
    """Factor that converts a length in ``unit`` to metres.

    Parameters
    ----------
    unit : {"m", "mm", "cm", "um", "in"}
    where : str
        Where the unit was declared (for the error message).

    Returns
    -------
    float
    """
    u = str(unit).strip().lower()
    if u not in LENGTH_UNITS:
        raise DataError(f"Unknown length unit {unit!r}.", where=where,
                        fix=f"Declare one of {sorted(LENGTH_UNITS)}.")
    return LENGTH_UNITS[u]


def angle_factor(unit: str, where: str = "units") -> float:
    """Factor that converts an angle in ``unit`` to radians.

    Parameters
    ----------
    unit : {"rad", "deg", "mrad"}
    where : str

    Returns
    -------
    float
    """
    u = str(unit).strip().lower()
    if u in ("degree", "degrees", "°"):
        u = "deg"
    if u in ("radian", "radians"):
        u = "rad"
    if u not in ANGLE_UNITS:
        raise DataError(f"Unknown angle unit {unit!r}.", where=where,
                        fix=f"Declare one of {sorted(ANGLE_UNITS)}.")
    return ANGLE_UNITS[u]


def _finite_abs(values) -> np.ndarray:
    v = np.abs(np.asarray(values, dtype=float).ravel())
    return v[np.isfinite(v)]


def _rows_text(rows, pose_ids=None, limit: int = 8) -> str:
    rows = np.asarray(rows)
    ids = rows if pose_ids is None else np.asarray(pose_ids)[rows]
    shown = ", ".join(str(int(i)) for i in ids[:limit])
    more = f" and {len(ids) - limit} more" if len(ids) > limit else ""
    return shown + more


def check_lengths(values, unit: str, column: str, where: str, warnings: list | None = None,
                  pose_ids=None) -> None:
    """Check that a length column is plausible in its declared unit.

    Parameters
    ----------
    values : (N,) array
        The column as read, in ``unit`` (NaN allowed, ignored).
    unit : str
        Declared unit (``"m"``, ``"mm"``, ...).
    column : str
        Column name, for messages.
    where : str
        The file, for messages.
    warnings : list of str, optional
        Near-ambiguous cases are appended here.
    pose_ids : (N,) array, optional
        Row identifiers used in messages (default: 0-based data row).

    Raises
    ------
    DataError
        The values contradict the declared unit, or mix units.
    """
    v = _finite_abs(values)
    if v.size == 0:
        return
    metres = v * length_factor(unit, where)
    med = float(np.median(metres))
    # Mixed units: a few values far beyond a cell while the bulk is plausible.
    if med <= MAX_CELL_LENGTH_M / 4:
        raw = np.abs(np.asarray(values, dtype=float).ravel())
        too_far = raw * length_factor(unit, where) > MAX_CELL_LENGTH_M
        bad = np.flatnonzero(np.isfinite(raw) & too_far)
        if bad.size:
            raise DataError(
                f"Column {column!r} mixes units: rows {_rows_text(bad, pose_ids)} are over "
                f"{MAX_CELL_LENGTH_M:g} m while the median is {med:.3g} m.",
                where=f"{where}, column {column!r}",
                fix="Convert those rows to the same unit as the rest (or remove them), "
                    f"and declare units: {unit}.")
    if unit == "m" and med > MAX_CELL_LENGTH_M:
        raise DataError(
            f"Column {column!r} is declared in m but its median |value| is {med:.4g}, "
            "implausible for a robot cell: it looks like millimetres.",
            where=f"{where}, column {column!r}", fix="declare units: mm (length).")
    if unit in ("mm", "um", "µm") and med < 5e-3 and metres.max() < MAX_CELL_LENGTH_M * 1e-3:
        raise DataError(
            f"Column {column!r} is declared in {unit} but its median |value| is "
            f"{float(np.median(v)):.4g} {unit} ({med * 1e3:.3g} mm): it looks like metres.",
            where=f"{where}, column {column!r}", fix="declare units: m (length).")
    if warnings is not None:
        if unit == "m" and med > MAX_CELL_LENGTH_M / 4:
            warnings.append(f"Column {column!r}: median |value| {med:.3g} m is unusually large "
                            "for metres; if these are millimetres, declare units: mm.")
        if unit == "mm" and med < 20e-3 and v.size >= 3:
            warnings.append(f"Column {column!r}: median |value| {float(np.median(v)):.3g} mm is "
                            "unusually small for millimetres; if these are metres, declare "
                            "units: m.")


def check_angles(values, unit: str, column: str, where: str, warnings: list | None = None,
                 pose_ids=None) -> None:
    """Check that a joint-angle column is plausible in its declared unit.

    Parameters
    ----------
    values : (N,) array
        The column as read, in ``unit`` (NaN allowed, ignored).
    unit : {"rad", "deg", "mrad"}
    column, where : str
        For messages.
    warnings : list of str, optional
        Near-ambiguous cases are appended here.
    pose_ids : (N,) array, optional

    Raises
    ------
    DataError
        Radians declared but values in degrees, or a column mixing the two.
    """
    v = _finite_abs(values)
    if v.size == 0:
        return
    rad = v * angle_factor(unit, where)
    med = float(np.median(rad))
    if unit == "rad" and rad.max() > MAX_JOINT_ANGLE_RAD:
        raw = np.abs(np.asarray(values, dtype=float).ravel())
        bad = np.flatnonzero(np.isfinite(raw) & (raw > MAX_JOINT_ANGLE_RAD))
        if med < math.pi and bad.size < 0.5 * v.size:
            raise DataError(
                f"Column {column!r} mixes units: rows {_rows_text(bad, pose_ids)} exceed "
                f"2π·1.1 rad ({MAX_JOINT_ANGLE_RAD:.2f}) while the median is {med:.3g} rad.",
                where=f"{where}, column {column!r}",
                fix="Convert those rows to radians (or remove them), and declare units: rad.")
        raise DataError(
            f"Column {column!r} is declared in rad but reaches {rad.max():.4g} "
            f"(> 2π·1.1 = {MAX_JOINT_ANGLE_RAD:.2f}): it looks like degrees.",
            where=f"{where}, column {column!r}", fix="declare units: deg (angle).")
    if rad.max() > MAX_JOINT_ANGLE_RAD:
        raw = np.abs(np.asarray(values, dtype=float).ravel()) * angle_factor(unit, where)
        bad = np.flatnonzero(np.isfinite(raw) & (raw > MAX_JOINT_ANGLE_RAD))
        raise DataError(
            f"Column {column!r} reaches {rad.max() / angle_factor(unit, where):.4g} {unit} "
            f"({rad.max():.4g} rad > 2π·1.1): not a joint angle.",
            where=f"{where}, column {column!r}, rows {_rows_text(bad, pose_ids)}",
            fix="correct those rows (a typo, or another column's values?).")
    if warnings is None:
        return
    if unit == "rad" and rad.max() > 2 * math.pi:
        warnings.append(f"Column {column!r}: |value| up to {rad.max():.4g} rad, beyond one turn; "
                        "check that these are radians.")
    if unit == "deg" and v.size >= 5 and v.max() <= MAX_JOINT_ANGLE_RAD and np.ptp(v) > 0.5:
        warnings.append(f"Column {column!r}: every |value| is below {MAX_JOINT_ANGLE_RAD:.2f} "
                        "although declared in degrees; if these are radians, declare units: rad.")
