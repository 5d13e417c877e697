"""Reader of FIGAROH-style calibration CSVs (LAAS-CNRS ``figaroh-examples``).

Columns: ``x1, y1, z1[, x2, y2, z2 …]`` — target points (m) in the instrument frame (a
motion-capture body fixed to the robot base for TIAGo; the camera for the UR10e hand-eye
file) — optionally ``phix1, phiy1, phiz1`` (rad, roll-pitch-yaw of the pose whose translation
is ``x1, y1, z1``), then one column per joint (rad / m), plus bookkeeping columns.

Joint columns are the ``joint_names`` given, or else every column that is neither a point
column (``x<k> y<k> z<k>``), nor an orientation column (``phi[xyz]<k>``), nor a known extra:
``t_start_robot, t_end_robot, marker_std_mm, shipped_row, t, time, timestamp, stamp, index,
pose, sample`` (case-insensitive) — in file order.

On the UR10e hand-eye file (``figaroh-ur10/calibration.csv``) the source leaves the pose
direction undocumented; the reader stores it as given and says so in ``meta``. Evidence from the
data (tests/test_io.py): taken as given — a tool-fixed frame seen from a world-fixed frame —
it fits a frames-only registration to ≈3.5 mm and ≈0.5° RMS on the nominal UR10e, while the
inverted poses do not fit at all (≈950 mm).
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io import units as U
from calibkit.io.generic import load_table, new_meta, report_non_finite, rotation_from_euler
from calibkit.core.measurements import MeasurementSet

KNOWN_EXTRAS = {"t_start_robot": "robot plateau start time (s), not used",
                "t_end_robot": "robot plateau end time (s), not used",
                "marker_std_mm": "used as point_std (mm → m)",
                "shipped_row": "bookkeeping (row in the source's shipped file, -1 = none), "
                               "not used",
                "t": "time, not used", "time": "time, not used", "timestamp": "time, not used",
                "stamp": "time, not used", "index": "row index, not used",
                "pose": "pose index, not used", "sample": "sample index, not used",
                "unnamed: 0": "row index written by pandas, not used"}
_POINT = re.compile(r"^([xyz])(\d+)$")
_PHI = re.compile(r"^phi([xyz])(\d+)$")
_HINT = "read_figaroh expects a ','-separated FIGAROH CSV with x1,y1,z1 columns"


def read_figaroh(path, joint_names=None, joint_types=None,
                 encoding: str = "utf-8") -> tuple[pd.DataFrame, MeasurementSet]:
    """Read a FIGAROH-style calibration CSV.

    Parameters
    ----------
    path : str or Path
    joint_names : list of str, optional
        Joint columns to read, in this order (a DataError lists any that are missing). Default:
        every column that is not a point, orientation or known extra column (see module doc).
    joint_types : list of str or dict, optional
        ``"revolute"`` / ``"prismatic"`` per joint (list in ``joint_names`` order, or a dict);
        only used for the unit checks (prismatic joints are checked as metres).
    encoding : str, optional

    Returns
    -------
    raw : pandas.DataFrame
        The table as parsed.
    ms : MeasurementSet
        ``q`` (N, n) rad / m; ``points`` (N, K, 3) m in the instrument frame; ``rotations``
        (N, 3, 3) from ``phix1, phiy1, phiz1`` when present; ``point_std`` (N, K) m from
        ``marker_std_mm`` when present (same σ for every point); ``pose_ids`` = 0-based data
        row. ``meta`` records units, conventions, ignored columns and warnings.

    Raises
    ------
    DataError
        Wrong separator, incomplete point triplets, missing joint columns, no joint columns,
        text in numeric cells, values contradicting the units.
    """
    table = load_table(path, sep=",", decimal=".", encoding=encoding, format_hint=_HINT)
    df, where = table.df, str(table.path)
    meta = new_meta(table, "figaroh")
    cols = list(df.columns)
    pts, phis = {}, {}
    for c in cols:
        m = _POINT.match(c)
        if m:
            pts.setdefault(int(m.group(2)), {})[m.group(1)] = c
        m = _PHI.match(c)
        if m:
            phis.setdefault(int(m.group(2)), {})[m.group(1)] = c
    if not pts:
        raise DataError("No point columns (x1, y1, z1, ...) in the header.",
                        where=f"{where} (columns: {cols[:20]})",
                        fix="A FIGAROH file starts with x1,y1,z1; for other layouts use "
                            "read_generic_csv with a column mapping.")
    for k, axes in sorted(pts.items()):
        if set(axes) != {"x", "y", "z"}:
            missing = [f"{a}{k}" for a in "xyz" if a not in axes]
            raise DataError(f"Point {k} is incomplete: no column(s) {missing}.", where=where,
                            fix=f"Give x{k}, y{k}, z{k} together (or none).")
    for k, axes in sorted(phis.items()):
        if set(axes) != {"x", "y", "z"}:
            missing = [f"phi{a}{k}" for a in "xyz" if a not in axes]
            raise DataError(f"Orientation {k} is incomplete: no column(s) {missing}.",
                            where=where, fix=f"Give phix{k}, phiy{k}, phiz{k} together.")
    point_cols = [[pts[k][a] for a in "xyz"] for k in sorted(pts)]
    phi_cols = {k: [phis[k][a] for a in "xyz"] for k in sorted(phis)}
    taken = {c for t in point_cols for c in t} | {c for t in phi_cols.values() for c in t}
    extras = [c for c in cols if c.lower() in KNOWN_EXTRAS and c not in taken]
    if joint_names is None:
        joint_names = [c for c in cols if c not in taken and c not in extras]
        meta["conventions"]["joints"] = ("auto: every column that is not a point, orientation "
                                         "or known extra column, in file order")
        if not joint_names:
            raise DataError("No joint columns found: every column is a point, orientation or "
                            "bookkeeping column.", where=f"{where} (columns: {cols})",
                            fix="Add the joint readings, one column per joint.")
    else:
        joint_names = [str(j) for j in joint_names]
        missing = [j for j in joint_names if j not in cols]
        if missing:
            others = [c for c in cols if c not in taken and c not in extras]
            raise DataError(f"Joint column(s) {missing} not in the file.",
                            where=f"{where} (candidate joint columns: {others})",
                            fix="Pass the joint names as they appear in the header, or rename "
                                "the columns.")
    types = _joint_types(joint_names, joint_types, where)
    n = len(df)
    pose_ids = np.arange(n)
    q = table.columns(joint_names)
    for k, j in enumerate(joint_names):
        if types[k] == "prismatic":
            U.check_lengths(q[:, k], "m", j, where, meta["warnings"], pose_ids)
        else:
            U.check_angles(q[:, k], "rad", j, where, meta["warnings"], pose_ids)
        meta["columns"][j] = j
    points = np.empty((n, len(point_cols), 3))
    for k, trip in enumerate(point_cols):
        points[:, k, :] = table.columns(trip)
        for a, c in enumerate(trip):
            U.check_lengths(points[:, k, a], "m", c, where, meta["warnings"], pose_ids)
            meta["columns"][f"p{k + 1}_{'xyz'[a]}"] = c
    rotations = None
    if phi_cols:
        first = min(phi_cols)
        ang = table.columns(phi_cols[first])
        for a, c in enumerate(phi_cols[first]):
            U.check_angles(ang[:, a], "rad", c, where, meta["warnings"], pose_ids)
        rotations = rotation_from_euler(ang, "xyz", "rad", where)
        meta["conventions"]["rotations"] = (
            f"{', '.join(phi_cols[first])} read as URDF roll-pitch-yaw (rad): "
            "R = Rz(phiz)·Ry(phiy)·Rx(phix) (scipy 'xyz' extrinsic, pinocchio's rpy as FIGAROH "
            f"uses); with x{first}, y{first}, z{first} it is one pose per row")
        meta["conventions"]["pose_direction"] = (
            "unknown: the source does not say whether the pose is camera→board (board2camera) "
            "or board→camera; it is stored as given (rotations as target2instrument)")
        meta["warnings"].append("orientation columns present: the direction of the pose "
                                "(camera→board or board→camera) is unknown; stored as given")
        for k in phi_cols:
            if k != first:
                meta["ignored_columns"].update({c: "only one orientation per pose is kept"
                                                for c in phi_cols[k]})
    point_std = None
    std_col = next((c for c in extras if c.lower() == "marker_std_mm"), None)
    if std_col is not None:
        s = table.column(std_col)
        if np.any(s[np.isfinite(s)] < 0):
            bad = np.flatnonzero(s < 0)[0]
            raise DataError(f"Negative {std_col}.", where=f"{where}, {table.row_text(bad)}",
                            fix="A standard deviation cannot be negative.")
        point_std = np.repeat((s * 1e-3)[:, None], len(point_cols), axis=1)
        meta["conventions"]["point_std"] = (f"{std_col} (mm → m), the spread of the averaged "
                                            "markers, used as the isotropic σ of every point")
    for c in cols:
        if c in extras:
            meta["ignored_columns"][c] = KNOWN_EXTRAS[c.lower()]
        elif c not in taken and c not in joint_names:
            meta["ignored_columns"][c] = "not a joint given in joint_names"
    meta["units"] = {"points": "m", "joints": "rad (revolute) / m (prismatic)"}
    if phi_cols:
        meta["units"]["phi"] = "rad"
    meta["conventions"]["instrument"] = ("the frame the points are expressed in (TIAGo files: "
                                         "a motion-capture body fixed to the robot base; "
                                         "UR10e hand-eye file: camera or board, see "
                                         "pose_direction)")
    report_non_finite({**{j: q[:, k] for k, j in enumerate(joint_names)},
                       **{c: points[:, k, a] for k, t in enumerate(point_cols)
                          for a, c in enumerate(t)}}, pose_ids, meta, where)
    ms = MeasurementSet(list(joint_names), q, points, rotations, point_std, None, None, pose_ids,
                        source=table.path.name, meta=meta)
    return df, ms


def _joint_types(names, joint_types, where) -> list:
    if joint_types is None:
        return ["revolute"] * len(names)
    if isinstance(joint_types, dict):
        types = [str(joint_types.get(j, "revolute")) for j in names]
    else:
        types = [str(t) for t in joint_types]
        if len(types) != len(names):
            raise DataError(f"{len(types)} joint types for {len(names)} joints.", where=where,
                            fix="Give one type per joint, or a dict {joint: type}.")
    bad = [t for t in types if t not in ("revolute", "prismatic")]
    if bad:
        raise DataError(f"Unknown joint type(s) {bad}.", where=where,
                        fix="Use 'revolute' or 'prismatic'.")
    return types
