"""calibkit's own measurement CSV, and :func:`read_measurements`, which sniffs the format.

calibkit measurement CSV, v1 (what :func:`write_calibkit_csv` writes)::

    # calibkit measurements v1; units: m, rad
    pose,<joint 1>,…,<joint n>,p1_x,p1_y,p1_z[,p2_x,…][,R00,…,R22][,p1_std,…][,rot_std]
        [,temperature_c]

``pose`` is the integer pose id; joint readings in rad (revolute) or m (prismatic); points in
m in the instrument frame; ``R00…R22`` the row-major target2instrument rotation; ``p<k>_std``
the isotropic σ of point k (m); ``rot_std`` (rad); ``temperature_c`` (°C). Floats are written
with ``repr`` precision, so a write/read round trip is exact; missing values are empty cells.
Joint columns are every column that is not one of these reserved names, in file order.

:func:`read_calibkit_csv` also reads the virtual cell's export
(:func:`calibkit.sim.measurements_to_csv`: same first line, ``# joints:`` header,
``tracker_x/y/z``, ``tracker_std``, ``visible``, ``reason`` columns).
"""

from __future__ import annotations

import inspect
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io import units as U
from calibkit.io.figaroh import read_figaroh
from calibkit.io.generic import load_table, new_meta, peek, read_generic_csv, report_non_finite
from calibkit.io.generic import _pose_ids, rotation_from_quaternion
from calibkit.io.ipa import read_ipa
from calibkit.core.measurements import MeasurementSet

MAGIC = "calibkit measurements v1"
HEADER_LINE = f"# {MAGIC}; units: m, rad"
_RESERVED = re.compile(r"^(pose|p\d+_[xyz]|p\d+_std|R[0-2][0-2]|rot_std|temperature_c)$")
_SIM_RESERVED = {"pose", "t", "tracker_x", "tracker_y", "tracker_z", "tracker_std", "visible",
                 "reason", "temperature_c", "tracker_qw", "tracker_qx", "tracker_qy",
                 "tracker_qz"}


def write_calibkit_csv(ms: MeasurementSet, path) -> Path:
    """Write a measurement set as calibkit's measurement CSV (v1), atomically.

    Parameters
    ----------
    ms : MeasurementSet
    path : str or Path

    Returns
    -------
    Path

    Raises
    ------
    DataError
        A joint name collides with a reserved column name.
    """
    path = Path(path)
    clash = [j for j in ms.joint_names if _RESERVED.match(str(j)) or "," in str(j)]
    if clash:
        raise DataError(f"Joint name(s) {clash} collide with calibkit CSV column names.",
                        where=str(path), fix="Rename the joints (e.g. 'j_pose').")
    try:
        cols = {"pose": np.asarray(ms.pose_ids).astype(np.int64)}
    except (TypeError, ValueError):
        raise DataError("Pose ids are not integers.", where=str(path),
                        fix="Give the measurement set integer pose_ids.") from None
    for k, j in enumerate(ms.joint_names):
        cols[str(j)] = ms.q[:, k]
    for k in range(ms.n_points):
        for a, ax in enumerate("xyz"):
            cols[f"p{k + 1}_{ax}"] = ms.points[:, k, a]
    if ms.rotations is not None:
        for i in range(3):
            for j in range(3):
                cols[f"R{i}{j}"] = ms.rotations[:, i, j]
    if ms.point_std is not None:
        std = np.asarray(ms.point_std, dtype=float).reshape(ms.n_poses, -1)
        for k in range(std.shape[1]):
            cols[f"p{k + 1}_std"] = std[:, k]
    if ms.rotation_std is not None:
        cols["rot_std"] = ms.rotation_std
    if ms.temperature is not None:
        cols["temperature_c"] = ms.temperature
    df = pd.DataFrame(cols)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            f.write(HEADER_LINE + "\n")
            df.to_csv(f, index=False, lineterminator="\n")  # floats as repr: exact round trip
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise DataError(f"Cannot write the measurement file: {e.strerror or e}.",
                        where=str(path), fix="Check the folder exists and is writable.") from None
    return path


def _parse_header(comments, where) -> dict:
    if not comments or not comments[0].lower().startswith(MAGIC):
        first = comments[0] if comments else "(no comment line)"
        raise DataError(f"Not a calibkit measurement file: the first line is {first[:60]!r}, "
                        f"not '# {MAGIC}'.", where=where,
                        fix="Use read_measurements(path) to detect the format, or "
                            "read_generic_csv with a column mapping.")
    info = {}
    rest = comments[0][len(MAGIC):].strip(" ;")
    if rest:
        for part in rest.split(";"):
            if ":" in part:
                k, v = part.split(":", 1)
                info[k.strip().lower()] = v.strip()
    for line in comments[1:]:
        if ":" in line:
            k, v = line.split(":", 1)
            info.setdefault(k.strip().lower(), v.strip())
    return info


def read_calibkit_csv(path, joint_names=None,
                      encoding: str = "utf-8") -> tuple[pd.DataFrame, MeasurementSet]:
    """Read calibkit's measurement CSV (v1, or the virtual cell's export).

    Parameters
    ----------
    path : str or Path
    joint_names : list of str, optional
        Joint columns to read, in this order (a DataError lists missing ones). Default: the
        ``# joints:`` header line, else every non-reserved column in file order.
    encoding : str, optional

    Returns
    -------
    raw : pandas.DataFrame
        The table as parsed.
    ms : MeasurementSet
        SI units; ``pose_ids`` from the ``pose`` column. For the virtual cell's export,
        ``meta["pose_flags"]`` maps pose id → reason for rows the tracker did not see.

    Raises
    ------
    DataError
        No ``# calibkit measurements v1`` first line, units other than m/rad declared,
        missing/duplicated pose ids, incomplete point or rotation columns, text in numeric
        cells, values contradicting the units.
    """
    table = load_table(path, sep=",", decimal=".", comment="#", encoding=encoding,
                       format_hint="read_calibkit_csv expects ','-separated calibkit CSV")
    where = str(table.path)
    info = _parse_header(table.comments, where)
    if joint_names is not None:
        joint_names = [str(j) for j in joint_names]
        table.require(joint_names, what="the joint_names given",
                      fix="Pass the joint names as they appear in the header.")
    if "tracker_x" in table.df.columns:
        return _read_sim_variant(table, info, joint_names)
    df = table.df
    meta = new_meta(table, "calibkit-v1")
    units = info.get("units", "m, rad")
    parts = [u.strip() for u in units.split(",")]
    if parts != ["m", "rad"]:
        raise DataError(f"The header declares units {units!r}; calibkit CSV is in 'm, rad'.",
                        where=f"{where}, line 1",
                        fix="Convert the file to m and rad, or read it with read_generic_csv "
                            "and a 'units' mapping.")
    table.require(["pose", "p1_x", "p1_y", "p1_z"], what="calibkit CSV v1")
    pose_ids = _pose_ids(table, "pose")
    cols = list(df.columns)
    joints = [c for c in cols if not _RESERVED.match(c)]
    if joint_names is not None:
        joints = joint_names
    elif "joints" in info:
        listed = [j.strip() for j in info["joints"].split(",") if j.strip()]
        table.require(listed, what="the '# joints:' header line")
        joints = listed
    if not joints:
        raise DataError("No joint columns.", where=where,
                        fix="Add one column per joint between 'pose' and 'p1_x'.")
    types = _types_for(joints, info)
    q = table.columns(joints)
    for k, j in enumerate(joints):
        if types[k] == "prismatic":
            U.check_lengths(q[:, k], "m", j, where, meta["warnings"], pose_ids)
        else:
            U.check_angles(q[:, k], "rad", j, where, meta["warnings"], pose_ids)
        meta["columns"][j] = j
    K = 0
    while f"p{K + 1}_x" in cols:
        K += 1
    point_cols = [[f"p{k}_{a}" for a in "xyz"] for k in range(1, K + 1)]
    table.require([c for t in point_cols for c in t], what="calibkit CSV v1 (point triplets)")
    points = np.stack([table.columns(t) for t in point_cols], axis=1)
    for k, t in enumerate(point_cols):
        for a, c in enumerate(t):
            U.check_lengths(points[:, k, a], "m", c, where, meta["warnings"], pose_ids)
            meta["columns"][c] = c
    rcols = [f"R{i}{j}" for i in range(3) for j in range(3)]
    rotations = None
    have = [c for c in rcols if c in cols]
    if have:
        table.require(rcols, what="calibkit CSV v1 (all nine R00…R22)")
        rotations = table.columns(rcols).reshape(-1, 3, 3)
        ok = np.isfinite(rotations).all(axis=(1, 2))
        err = np.abs(np.einsum("nji,njk->nik", rotations[ok], rotations[ok]) - np.eye(3))
        bad = np.flatnonzero(ok)[err.max(axis=(1, 2)) > 1e-5] if ok.any() else []
        if len(bad):
            raise DataError("R00…R22 is not a rotation matrix.",
                            where=f"{where}, {table.row_text(bad[0])}",
                            fix="Write orthonormal rotation matrices (row-major).")
        meta["conventions"]["rotations"] = "R00…R22: row-major target2instrument rotation"
    std_cols = [f"p{k}_std" for k in range(1, K + 1)]
    point_std = None
    if any(c in cols for c in std_cols):
        table.require(std_cols, what="calibkit CSV v1 (one p<k>_std per point)")
        point_std = table.columns(std_cols)
        meta["conventions"]["point_std"] = "p<k>_std: isotropic σ of point k, m"
    rotation_std = table.column("rot_std") if "rot_std" in cols else None
    temperature = table.column("temperature_c") if "temperature_c" in cols else None
    meta["units"] = {"joints": "rad (revolute) / m (prismatic)", "points": "m",
                     "point_std": "m", "rot_std": "rad", "temperature_c": "°C"}
    for c in cols:
        if c not in joints and not _RESERVED.match(c):
            meta["ignored_columns"][c] = "not a joint listed in '# joints:'"
    report_non_finite({**{j: q[:, k] for k, j in enumerate(joints)},
                       **{c: points[:, k, a] for k, t in enumerate(point_cols)
                          for a, c in enumerate(t)}}, pose_ids, meta, where)
    ms = MeasurementSet(joints, q, points, rotations, point_std, rotation_std, temperature,
                        pose_ids, source=table.path.name, meta=meta)
    return df, ms


def _read_sim_variant(table, info, joint_names=None) -> tuple[pd.DataFrame, MeasurementSet]:
    """The virtual cell's export (calibkit.sim.measurements_to_csv)."""
    df, where = table.df, str(table.path)
    meta = new_meta(table, "calibkit-v1 (virtual cell export)")
    cols = list(df.columns)
    if joint_names is not None:
        joints = joint_names
    elif "joints" in info:
        joints = [j.strip() for j in info["joints"].split(",") if j.strip()]
        table.require(joints, what="the '# joints:' header line")
    else:
        joints = [c for c in cols if c not in _SIM_RESERVED]
    table.require(["pose", "tracker_x", "tracker_y", "tracker_z"], what="the virtual cell export")
    pose_ids = _pose_ids(table, "pose")
    types = _types_for(joints, info)
    q = table.columns(joints)
    for k, j in enumerate(joints):
        check = U.check_lengths if types[k] == "prismatic" else U.check_angles
        check(q[:, k], "m" if types[k] == "prismatic" else "rad", j, where, meta["warnings"],
              pose_ids)
        meta["columns"][j] = j
    pcols = ["tracker_x", "tracker_y", "tracker_z"]
    points = table.columns(pcols)
    for a, c in enumerate(pcols):
        U.check_lengths(points[:, a], "m", c, where, meta["warnings"], pose_ids)
        meta["columns"][f"p1_{'xyz'[a]}"] = c
    point_std = table.column("tracker_std")[:, None] if "tracker_std" in cols else None
    rotations = None
    qcols = ["tracker_qx", "tracker_qy", "tracker_qz", "tracker_qw"]
    if all(c in cols for c in qcols):
        rotations = rotation_from_quaternion(table.columns(qcols), where, meta["warnings"])
        meta["conventions"]["rotations"] = "tracker_qw…qz: target2tracker quaternion"
    temperature = table.column("temperature_c") if "temperature_c" in cols else None
    if "visible" in cols:
        vis = df["visible"].astype("string").str.strip().str.lower()
        hidden = np.flatnonzero(vis.isin(["false", "0"]).to_numpy(dtype=bool))
        reasons = df["reason"].astype("string") if "reason" in cols else None
        meta["pose_flags"] = {int(pose_ids[i]): "tracker drop-out"
                              + (f" ({reasons.iloc[i]})" if reasons is not None else "")
                              for i in hidden}
    meta["robot"] = info.get("robot")
    meta["units"] = {"t": "s (raw only)", "joints": "rad (revolute) / m (prismatic)",
                     "tracker_*": "m", "temperature_c": "°C"}
    meta["conventions"]["instrument"] = info.get("frame", "tracker")
    meta["conventions"]["point_std"] = "tracker_std: σ per axis, m (isotropic)"
    for c in cols:
        if c not in joints and c not in _SIM_RESERVED - {"t"}:
            meta["ignored_columns"][c] = "time, raw only" if c == "t" else "unknown column"
    report_non_finite({**{j: q[:, k] for k, j in enumerate(joints)},
                       **{c: points[:, a] for a, c in enumerate(pcols)}}, pose_ids, meta, where)
    ms = MeasurementSet(joints, q, points[:, None, :], rotations, point_std, None, temperature,
                        pose_ids, source=table.path.name, meta=meta)
    return df, ms


def _types_for(joints, info) -> list:
    """Joint types from a '# joints:' / '# joint_types:' header pair, by name (else revolute)."""
    listed = [j.strip() for j in info.get("joints", "").split(",") if j.strip()]
    types = [t.strip() for t in info.get("joint_types", "").split(",") if t.strip()]
    by_name = dict(zip(listed, types)) if len(listed) == len(types) else {}
    return [by_name.get(j, "revolute") for j in joints]


def sniff_format(path, encoding: str = "utf-8") -> str:
    """Which reader a file needs: ``"calibkit"``, ``"ipa"``, ``"ipa-handeye"``, ``"figaroh"``,
    ``"transform"`` or ``"unknown"`` (from the first comment line, separator and header).

    Raises
    ------
    DataError
        Missing, empty, binary or undecodable file.
    """
    head = peek(path, encoding=encoding, comment="#")
    if head.comments and head.comments[0].lower().startswith(MAGIC):
        return "calibkit"
    header = head.header
    names = [c.strip() for c in re.split(r"[;,\t]", header)]
    if ";" in header and "flange_qx" in names:
        return "ipa-handeye"
    if ";" in header and "measurement_x" in names and "shoulder_pan_joint" in names:
        return "ipa"
    if "," in header and {"x1", "y1", "z1"} <= set(names):
        return "figaroh"
    lines = [ln.split() for ln in head.text.splitlines() if ln.strip()]
    if len(lines) == 4 and all(len(ln) == 4 for ln in lines):
        return "transform"
    return "unknown"


def read_measurements(path, **kw) -> tuple[pd.DataFrame, MeasurementSet]:
    """Read a measurement file of any supported format (sniffed from its first lines).

    Parameters
    ----------
    path : str or Path
    **kw
        Passed to the reader: ``joint_names``/``joint_types`` (FIGAROH), ``encoding``;
        ``mapping=`` forces :func:`~calibkit.io.read_generic_csv`.

    Returns
    -------
    raw : pandas.DataFrame
    ms : MeasurementSet

    Raises
    ------
    DataError
        Unknown format (with the header it saw and what to do), or the reader's errors.
    """
    if "mapping" in kw:
        return read_generic_csv(path, kw.pop("mapping"))
    fmt = sniff_format(path, encoding=kw.get("encoding", "utf-8"))
    reader = {"calibkit": read_calibkit_csv, "ipa": read_ipa, "figaroh": read_figaroh}.get(fmt)
    if reader is not None:
        accepted = set(inspect.signature(reader).parameters) - {"path"}
        ignored = sorted(set(kw) - accepted)
        raw, ms = reader(path, **{k: v for k, v in kw.items() if k in accepted})
        if ignored:
            ms.meta["warnings"].append(f"{reader.__name__} ignored argument(s) {ignored}: "
                                       "this format fixes them")
        return raw, ms
    if fmt == "ipa-handeye":
        raise DataError("This is an IPA hand-eye calibration file (flange and tracker poses), "
                        "not a measurement file.", where=str(path),
                        fix="Read it with calibkit.io.read_ipa_handeye(path).")
    if fmt == "transform":
        raise DataError("This looks like a 4×4 transform, not a measurement file.",
                        where=str(path), fix="Read it with calibkit.io.read_ipa_transform(path).")
    head = peek(path, encoding=kw.get("encoding", "utf-8"))
    raise DataError(f"Unknown measurement format; header line: {head.header[:120]!r}.",
                    where=str(path),
                    fix="Known formats: calibkit CSV ('# calibkit measurements v1' first line), "
                        "IPA UR10 (';'-separated, measurement_x…), FIGAROH (x1,y1,z1,…). For "
                        "anything else use read_generic_csv(path, mapping) or "
                        "read_measurements(path, mapping={...}).")


def tracker_positions(df: pd.DataFrame, where: str, rows=None) -> tuple[np.ndarray, np.ndarray]:
    """Tracker positions of a sweep / drift table and which rows hold a measurement.

    A drop-out (no line of sight) is a row with ``visible`` False; its position may be NaN. A
    NaN position on a row not marked so is an export error, not a drop-out.

    Parameters
    ----------
    df : pandas.DataFrame
        With ``tracker_x``, ``tracker_y``, ``tracker_z`` (m) and optionally ``visible``.
    where : str
        File (and part) for the error message.
    rows : (len(df),) array_like, optional
        Row numbers to name in the message (default: 0 … len(df) − 1).

    Returns
    -------
    P : (N, 3) array, m
    keep : (N,) bool array — visible and finite
    """
    P = df[["tracker_x", "tracker_y", "tracker_z"]].to_numpy(float)
    vis = df["visible"].to_numpy(bool) if "visible" in df.columns else np.ones(len(df), bool)
    nan_pts = ~np.isfinite(P).all(axis=1)
    unflagged = np.flatnonzero(nan_pts & vis)
    if unflagged.size:
        row = unflagged[0] if rows is None else np.asarray(rows)[unflagged[0]]
        raise DataError("Tracker position is NaN but the row is not marked as a drop-out.",
                        where=f"{where}, row {row}", fix="drop the row, or set visible=False for it.")
    return P, vis & ~nan_pts

