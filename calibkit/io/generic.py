"""The generic column-mapped CSV reader, :func:`read_generic_csv`: any CSV, given a mapping
of its columns (joints, points, rotations) with declared units.

The table loading (:func:`load_table`, :func:`peek`, :class:`Table`) is in
:mod:`calibkit.io.table` and the helpers every reader shares (:func:`report_non_finite`,
:func:`rotation_from_euler`, :func:`rotation_from_quaternion`, :func:`new_meta`) in
:mod:`calibkit.io.shared`; both are re-exported here (``from calibkit.io.generic import X``
as before).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io import units as U
from calibkit.io.shared import (new_meta, report_non_finite, rotation_from_euler,
                                rotation_from_quaternion)
from calibkit.io.table import _CONTROL_BYTES as _CONTROL_BYTES
from calibkit.io.table import _DECIMAL_COMMA as _DECIMAL_COMMA
from calibkit.io.table import _SAMPLE_BYTES as _SAMPLE_BYTES
from calibkit.io.table import _SEP_NAMES as _SEP_NAMES
from calibkit.io.table import _SEPARATORS as _SEPARATORS
from calibkit.io.table import Table, load_table
from calibkit.io.table import _check_binary as _check_binary
from calibkit.io.table import _check_long_rows as _check_long_rows
from calibkit.io.table import _check_short_rows as _check_short_rows
from calibkit.io.table import _decode_sample as _decode_sample
from calibkit.io.table import _fail as _fail
from calibkit.io.table import _Head as _Head
from calibkit.io.table import peek as peek
from calibkit.io.table import sniff_separator as sniff_separator
from calibkit.core.measurements import MeasurementSet

_MAPPING_KEYS = {"joints", "points", "units", "sep", "decimal", "joint_types", "rotation",
                 "quaternion", "point_std", "rotation_std", "temperature", "pose_id", "encoding",
                 "comment"}


def read_generic_csv(path, mapping: dict) -> tuple[pd.DataFrame, MeasurementSet]:
    """Read any CSV of joint readings and instrument points through a column mapping.

    Parameters
    ----------
    path : str or Path
    mapping : dict
        ``joints``: ``{joint_name: column}`` or a list of columns (joint names = columns);
        ``points``: list of ``[X, Y, Z]`` column triplets, one per target point;
        ``units``: ``{"length": "m"|"mm"|..., "angle": "rad"|"deg"}`` (default m, rad; lengths
        apply to points, point std and prismatic joints); ``sep`` (default sniffed),
        ``decimal`` (default sniffed). Optional: ``joint_types`` ``{joint: "prismatic"}``;
        ``rotation``: ``{"columns": [a, b, c], "convention": "XYZ", "unit": "deg"}`` (scipy
        Euler sequence, target2instrument); ``quaternion``: ``[qx, qy, qz, qw]`` columns;
        ``point_std``: a column (same σ for every point) or one per point, in the length unit;
        ``rotation_std`` column (angle unit); ``temperature`` column (°C); ``pose_id`` column
        (integers); ``encoding``; ``comment`` prefix of leading comment lines.

    Returns
    -------
    raw : pandas.DataFrame
        The table as parsed.
    ms : MeasurementSet
        SI units; ``ms.meta`` holds the mapping, units and warnings.

    Raises
    ------
    DataError
        Bad mapping, missing columns, text in numeric columns, values contradicting the
        declared units, or any of :func:`load_table`'s failures.
    """
    if not isinstance(mapping, dict):
        raise DataError("The column mapping is not a dict.", where=str(path),
                        fix="Pass e.g. {'joints': ['j1', ...], 'points': [['X', 'Y', 'Z']], "
                            "'units': {'length': 'mm', 'angle': 'deg'}}.")
    unknown = set(mapping) - _MAPPING_KEYS
    if unknown:
        raise DataError(f"Unknown mapping key(s) {sorted(unknown)}.", where="column mapping",
                        fix=f"Use only {sorted(_MAPPING_KEYS)}.")
    for key in ("joints", "points"):
        if key not in mapping:
            raise DataError(f"The column mapping has no {key!r}.", where="column mapping",
                            fix="Give 'joints' (dict or list of columns) and 'points' (list of "
                                "[X, Y, Z] column names).")
    joints = mapping["joints"]
    if isinstance(joints, dict):
        joint_names, joint_cols = [str(k) for k in joints], [str(v) for v in joints.values()]
    else:
        joint_names = joint_cols = [str(c) for c in joints]
    pts = mapping["points"]
    if isinstance(pts, (list, tuple)) and len(pts) == 3 and all(isinstance(c, str) for c in pts):
        pts = [pts]
    if not pts or any(not isinstance(p, (list, tuple)) or len(p) != 3 for p in pts):
        raise DataError("'points' must be a list of [X, Y, Z] column triplets.",
                        where="column mapping", fix="e.g. 'points': [['X', 'Y', 'Z']].")
    if not joint_cols:
        raise DataError("'joints' is empty.", where="column mapping",
                        fix="List the joint-reading columns.")
    units = dict(mapping.get("units") or {})
    bad_units = set(units) - {"length", "angle"}
    if bad_units:
        raise DataError(f"Unknown unit key(s) {sorted(bad_units)}.", where="column mapping",
                        fix="Use {'length': 'm'|'mm', 'angle': 'rad'|'deg'}.")
    lu, au = units.get("length", "m"), units.get("angle", "rad")
    lf, af = U.length_factor(lu, "mapping units.length"), U.angle_factor(au, "mapping units.angle")
    table = load_table(path, sep=mapping.get("sep"), decimal=mapping.get("decimal"),
                       comment=mapping.get("comment", "#"),
                       encoding=mapping.get("encoding", "utf-8"))
    where = str(table.path)
    point_cols = [[str(c) for c in p] for p in pts]
    needed = joint_cols + [c for p in point_cols for c in p]
    rot = mapping.get("rotation")
    quat = mapping.get("quaternion")
    if rot is not None:
        if not isinstance(rot, dict) or "columns" not in rot or len(rot["columns"]) != 3:
            raise DataError("'rotation' must be {'columns': [a, b, c], 'convention': 'XYZ', "
                            "'unit': 'deg'}.", where="column mapping",
                            fix=("write 'rotation' as {'columns': [a, b, c], 'convention': 'XYZ', "
                                 "'unit': 'deg'} in the mapping "
                                 "(docs/formats/03_collect.md#generic)."))
        needed += list(rot["columns"])
    if quat is not None:
        if len(quat) != 4:
            raise DataError("'quaternion' must list 4 columns [qx, qy, qz, qw].",
                            where="column mapping",
                            fix=("list the 4 quaternion columns [qx, qy, qz, qw] in the mapping "
                                 "(docs/formats/03_collect.md#generic)."))
        needed += list(quat)
    std = mapping.get("point_std")
    std_cols = None
    if std is not None:
        std_cols = [std] * len(point_cols) if isinstance(std, str) else list(std)
        if len(std_cols) != len(point_cols):
            raise DataError(f"'point_std' lists {len(std_cols)} columns for {len(point_cols)} "
                            "points.", where="column mapping",
                            fix="Give one column, or one per point.")
        needed += std_cols
    for key in ("rotation_std", "temperature", "pose_id"):
        if mapping.get(key) is not None:
            needed.append(mapping[key])
    table.require(list(dict.fromkeys(needed)), what="the column mapping",
                  fix="Correct the column mapping to the file's column names.")
    df = table.df
    meta = new_meta(table, "generic")
    meta["mapping"] = {k: v for k, v in mapping.items()}
    meta["units"] = {"length": f"{lu} → m", "angle": f"{au} → rad"}
    n = len(df)
    pose_ids = np.arange(n)
    if mapping.get("pose_id") is not None:
        pose_ids = _pose_ids(table, mapping["pose_id"])
    jt = {str(k): str(v) for k, v in (mapping.get("joint_types") or {}).items()}
    q = np.empty((n, len(joint_cols)))
    for k, (jn, col) in enumerate(zip(joint_names, joint_cols)):
        v = table.column(col)
        if jt.get(jn, "revolute") == "prismatic":
            U.check_lengths(v, lu, col, where, meta["warnings"], pose_ids)
            q[:, k] = v * lf
        else:
            U.check_angles(v, au, col, where, meta["warnings"], pose_ids)
            q[:, k] = v * af
        meta["columns"][jn] = col
    points = np.empty((n, len(point_cols), 3))
    for k, trip in enumerate(point_cols):
        for a, col in enumerate(trip):
            v = table.column(col)
            U.check_lengths(v, lu, col, where, meta["warnings"], pose_ids)
            points[:, k, a] = v * lf
            meta["columns"][f"p{k + 1}_{'xyz'[a]}"] = col
    rotations = None
    if rot is not None:
        conv, ru = rot.get("convention", "XYZ"), rot.get("unit", au)
        rotations = rotation_from_euler(table.columns(list(rot["columns"])), conv, ru, where)
        meta["conventions"]["rotations"] = (f"columns {list(rot['columns'])} are scipy {conv!r} "
                                            f"Euler angles ({ru}), target2instrument")
    elif quat is not None:
        rotations = rotation_from_quaternion(table.columns(list(quat)), where, meta["warnings"])
        meta["conventions"]["rotations"] = f"quaternion columns {list(quat)} (x, y, z, w), " \
                                           "target2instrument"
    point_std = None
    if std_cols is not None:
        point_std = np.column_stack([table.column(c) * lf for c in std_cols])
        meta["conventions"]["point_std"] = "isotropic σ per point, as given"
    rotation_std = None
    if mapping.get("rotation_std") is not None:
        rotation_std = table.column(mapping["rotation_std"]) * af
    temperature = None
    if mapping.get("temperature") is not None:
        temperature = table.column(mapping["temperature"])
    used = set(needed)
    meta["ignored_columns"] = {c: "not in the mapping" for c in df.columns if c not in used}
    report_non_finite({**{c: table.column(c) for c in joint_cols},
                       **{c: table.column(c) for p in point_cols for c in p}},
                      pose_ids, meta, where)
    ms = MeasurementSet(joint_names, q, points, rotations, point_std, rotation_std, temperature,
                        pose_ids, source=table.path.name, meta=meta)
    return df, ms


def _pose_ids(table: Table, col: str) -> np.ndarray:
    v = table.column(col)
    if not np.isfinite(v).all() or np.any(v != np.round(v)):
        bad = np.flatnonzero(~np.isfinite(v) | (v != np.round(v)))[0]
        raise DataError(f"Pose id column {col!r} has a non-integer value {v[bad]!r}.",
                        where=f"{table.path}, {table.row_text(bad)}, column {col!r}",
                        fix="Pose ids must be integers.")
    ids = v.astype(np.int64)
    u, c = np.unique(ids, return_counts=True)
    if (c > 1).any():
        dup = u[c > 1][0]
        rows = np.flatnonzero(ids == dup)
        raise DataError(f"Pose id {dup} appears {c[c > 1][0]} times in column {col!r} "
                        f"(rows {rows[:5].tolist()}).", where=f"{table.path}, column {col!r}",
                        fix="Pose ids must be unique; renumber them, or drop the repeated rows.")
    return ids
