"""Readers of the Fraunhofer IPA UR10 laser-tracker series (``ipa-robot-accuracy``).

Files (see ``sample_data/public/README.md``): ``measurements_*.csv`` (one row per static pose),
``calibration_handeye_*.csv`` (flange poses with tracker poses) and ``Trafo_TM_F_*.txt``
(4×4 T-Mac ↔ flange transforms in mm). All are ``;``-separated with a **decimal comma**
except the 4×4 text files.

Conventions, as assumed here and recorded in ``ms.meta``:

- ``measurement_rx/ry/rz`` (deg) are scipy ``"XYZ"`` Euler angles, upper case = **intrinsic**:
  ``R = Rx(rx) · Ry(ry) · Rz(rz)`` (rotate about x, then about the new y, then the new z;
  the same matrix as scipy ``"zyx"`` = extrinsic, about the fixed axes, with the angles
  ``(rz, ry, rx)``; *not* URDF roll-pitch-yaw). This is what the source's loader
  (``dataset.py``, ``Rotation.from_euler('XYZ', ..., degrees=True)``) does, and the data
  agree: on series B, C and D a constant tracker2base and probe2flange explain the measured
  orientations to ≈0.1° RMS with ``"XYZ"``, against 1.5–7° for ``"xyz"``, ``"ZYX"``, ``"zyx"``.
  The matrix is the T-Mac probe's orientation in the tracker frame: **target2instrument**.
- ``measurement_x/y/z`` and their std are mm in the tracker frame; converted to m.
- ``point_std`` is the isotropic equivalent of the per-axis σ: ‖(σx, σy, σz)‖ / √3, m (the
  RMS of the three; equal to σ for an isotropic error). ``rotation_std`` likewise from
  ``measurement_std_rx/ry/rz``, rad.
- ``Timestamp``: parsed when intact (full-digit ``20201104153012``, ISO 8601 or seconds:
  ``ms.meta["t_s"]``, s since the first row, indexed by ``pose_ids``; ``meta["t_start"]``).
  In the public series B/C/D a spreadsheet rounded them into ``2,02011E+13`` (no day, no
  time): only such stamps are declared unusable (``meta["t_s"]`` None; row order is the time
  order). See :func:`calibkit.io.timestamps.parse_times`.
- ``Goal x/y/z/roll/pitch/yaw`` (commanded pose, m and URDF rpy in rad) are kept in the raw
  table only. On series B/C/D they equal ``Rz(π) · FK_DH(q) · Rz(90°) · Tz(0.109 m)`` of UR's
  nominal DH to < 0.5 mm and 0.05°: the commanded pose of the probe (TCP), in the controller's base
  frame, which is UR's DH frame 0 turned by π about z.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from calibkit.core.errors import DataError
from calibkit.io import units as U
from calibkit.io.generic import (load_table, new_meta, report_non_finite, rotation_from_euler,
                                 rotation_from_quaternion)
from calibkit.io.timestamps import Times, parse_times
from calibkit.core.measurements import MeasurementSet

UR_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
             "wrist_2_joint", "wrist_3_joint"]
POINT_COLS = ["measurement_x", "measurement_y", "measurement_z"]
POINT_STD_COLS = ["measurement_std_x", "measurement_std_y", "measurement_std_z"]
ROT_COLS = ["measurement_rx", "measurement_ry", "measurement_rz"]
ROT_STD_COLS = ["measurement_std_rx", "measurement_std_ry", "measurement_std_rz"]
GOAL_COLS = ["Goal x", "Goal y", "Goal z", "Goal roll", "Goal pitch", "Goal yaw"]
FLANGE_COLS = ["flange_x", "flange_y", "flange_z", "flange_qx", "flange_qy", "flange_qz",
               "flange_qw"]
EULER_CONVENTION = "XYZ"

_HINT = "read_ipa expects the Fraunhofer IPA ';'-separated, decimal-comma format"
_ROT_NOTE = ("measurement_rx/ry/rz (deg) read as scipy 'XYZ' Euler angles — upper case = "
             "intrinsic: R = Rx(rx)·Ry(ry)·Rz(rz), rotations about the moving axes — as the "
             "source's loader does; R is the T-Mac's orientation in the tracker frame "
             "(target2instrument). On series B/C/D this convention fits a constant "
             "tracker2base and probe2flange to ~0.1° RMS (others: 1.5–7°).")
_STD_NOTE = ("point_std = ‖(σx, σy, σz)‖/√3 of measurement_std_x/y/z (mm → m): the isotropic "
             "equivalent (RMS) of the per-axis σ")


def _isotropic(table, cols, factor) -> np.ndarray:
    s = table.columns(cols)
    neg = np.flatnonzero((s < 0).any(axis=1))
    if neg.size:
        raise DataError(f"Negative standard deviation in row {int(neg[0])}.",
                        where=f"{table.path}, {table.row_text(neg[0])}, columns {cols}",
                        fix="A standard deviation cannot be negative: correct that row.")
    return np.linalg.norm(s, axis=1) / np.sqrt(3.0) * factor


def _check_rotations_deg(rot_deg, where) -> None:
    """Orientations in rad where deg is expected: every angle of a varied pose set within ±π
    (a real set's degrees reach tens of degrees; radians never pass π)."""
    a = np.abs(rot_deg[np.isfinite(rot_deg).all(axis=1)])
    if len(a) >= 10 and a.max() <= np.pi + 1e-6 and np.ptp(rot_deg[np.isfinite(rot_deg)]) > 0.5:
        raise DataError(
            f"Every orientation angle of {ROT_COLS} is within ±π ({a.max():.4g} at most) over "
            f"{len(a)} poses: they look like radians, while the IPA format has degrees (fitted "
            "as degrees they wreck the position fit).",
            where=f"{where}, columns {ROT_COLS}",
            fix="Convert the three columns to degrees (× 180/π) before importing the file.")


def _timestamps(table) -> Times:
    if "Timestamp" not in table.df.columns:
        return Times(None, None, "unusable", "no Timestamp column; pose order is the row order")
    return parse_times(table.df["Timestamp"].tolist(), f"{table.path.name}, column Timestamp")


def read_ipa(path, encoding: str = "utf-8") -> tuple[pd.DataFrame, MeasurementSet]:
    """Read an IPA UR10 laser-tracker measurement file (``measurements_*.csv``).

    Parameters
    ----------
    path : str or Path
        ``;``-separated, decimal-comma CSV with the six UR joint columns
        (``shoulder_pan_joint`` … ``wrist_3_joint``, rad), ``measurement_x/y/z`` (mm, tracker
        frame), ``measurement_rx/ry/rz`` (deg) and optionally their ``measurement_std_*``,
        ``measurement_temperature`` (°C), ``Timestamp`` and ``Goal *`` columns.
    encoding : str, optional

    Returns
    -------
    raw : pandas.DataFrame
        The table as parsed (file units).
    ms : MeasurementSet
        ``q`` (N, 6) rad; ``points`` (N, 1, 3) m, T-Mac origin in the tracker frame;
        ``rotations`` (N, 3, 3) target2instrument; ``point_std`` (N, 1) m;
        ``rotation_std`` (N,) rad; ``temperature`` (N,) °C; ``pose_ids`` = 0-based data row.
        ``meta`` records units, conventions, ignored columns and warnings.

    Raises
    ------
    DataError
        Not this format (says which separator it looks like, or that it is a hand-eye file),
        missing columns, text in numeric cells, values contradicting the units.
    """
    table = load_table(path, sep=";", comment=None, encoding=encoding, format_hint=_HINT)
    df, where = table.df, str(table.path)
    if "flange_qx" in df.columns:
        raise DataError("This is an IPA hand-eye calibration file, not a measurement file.",
                        where=where, fix="Read it with read_ipa_handeye(path).")
    table.require(UR_JOINTS + POINT_COLS + ROT_COLS, what="the IPA measurement format")
    meta = new_meta(table, "ipa-ur10")
    if table.decimal != ",":
        meta["warnings"].append("numbers use a decimal point; the IPA series use a decimal comma")
    n = len(df)
    pose_ids = np.arange(n)
    q = table.columns(UR_JOINTS)
    for k, j in enumerate(UR_JOINTS):
        U.check_angles(q[:, k], "rad", j, where, meta["warnings"], pose_ids)
        meta["columns"][j] = j
    pts_mm = table.columns(POINT_COLS)
    for k, c in enumerate(POINT_COLS):
        U.check_lengths(pts_mm[:, k], "mm", c, where, meta["warnings"], pose_ids)
        meta["columns"][f"p1_{'xyz'[k]}"] = c
    points = (pts_mm * 1e-3)[:, None, :]
    rot_deg = table.columns(ROT_COLS)
    big = np.flatnonzero(np.nanmax(np.abs(rot_deg), axis=1) > 360.0 + 1e-6)
    if big.size:
        raise DataError(f"Orientation angle {np.nanmax(np.abs(rot_deg[big[0]])):.6g}° is "
                        "beyond ±360°.", where=f"{where}, {table.row_text(big[0])}, "
                        f"columns {ROT_COLS}", fix="Correct that row; angles are in degrees.")
    _check_rotations_deg(rot_deg, where)
    rotations = rotation_from_euler(rot_deg, EULER_CONVENTION, "deg", where)
    point_std = rotation_std = temperature = None
    if all(c in df.columns for c in POINT_STD_COLS):
        point_std = _isotropic(table, POINT_STD_COLS, 1e-3)[:, None]
        meta["conventions"]["point_std"] = _STD_NOTE
    else:
        meta["warnings"].append("no measurement_std_x/y/z columns: point_std not set")
    if all(c in df.columns for c in ROT_STD_COLS):
        rotation_std = _isotropic(table, ROT_STD_COLS, np.pi / 180.0)
        meta["conventions"]["rotation_std"] = ("‖(σrx, σry, σrz)‖/√3 of measurement_std_rx/"
                                               "ry/rz (deg → rad)")
    if "measurement_temperature" in df.columns:
        temperature = table.column("measurement_temperature")
        t = temperature[np.isfinite(temperature)]
        if t.size and (t.min() < -30 or t.max() > 80):
            meta["warnings"].append(f"measurement_temperature spans {t.min():.4g}–{t.max():.4g}, "
                                    "implausible for °C")
    times = _timestamps(table)
    meta["t_s"] = None if times.t_s is None else times.t_s.tolist()
    meta["t_start"] = None if times.start is None else times.start.isoformat()
    if times.usable:
        back = np.flatnonzero(np.diff(times.t_s) < 0)
        if back.size:
            meta["warnings"].append(f"Timestamp goes backwards at {table.row_text(back[0] + 1)}")
    meta["units"] = {"joints": "rad", "measurement_x/y/z": "mm → m",
                     "measurement_std_x/y/z": "mm → m", "measurement_rx/ry/rz": "deg → rad",
                     "measurement_temperature": "°C", "Goal x/y/z": "m (raw only)",
                     "Goal roll/pitch/yaw": "rad (raw only)"}
    meta["conventions"].update({
        "rotations": _ROT_NOTE,
        "instrument": "Leica laser tracker frame (not the robot base: tracker2base is an "
                      "unknown of the fit)",
        "target": "T-Mac 6-DoF probe: K = 1 point (its origin) and its orientation",
        "timestamp": times.note,
        "goal": "Goal x/y/z/roll/pitch/yaw (commanded probe pose, controller base frame) kept "
                "in the raw table only; not used",
    })
    used = set(UR_JOINTS + POINT_COLS + ROT_COLS + POINT_STD_COLS + ROT_STD_COLS
               + ["measurement_temperature"])
    for c in df.columns:
        if c not in used:
            if c == "Timestamp" and times.usable:
                continue
            meta["ignored_columns"][c] = (times.note if c == "Timestamp" else
                                          "commanded pose, raw only" if c in GOAL_COLS else
                                          "unknown column")
    report_non_finite({c: table.column(c) for c in UR_JOINTS + POINT_COLS + ROT_COLS},
                      pose_ids, meta, where)
    ms = MeasurementSet(list(UR_JOINTS), q, points, rotations, point_std, rotation_std,
                        temperature, pose_ids, source=table.path.name, meta=meta)
    return df, ms


def read_ipa_handeye(path, encoding: str = "utf-8") -> pd.DataFrame:
    """Read an IPA hand-eye calibration file (``calibration_handeye_*.csv``) into SI units.

    Parameters
    ----------
    path : str or Path
        ``;``-separated, decimal-comma CSV: ``flange_x/y/z`` (m), ``flange_qx/qy/qz/qw``
        (scalar-last quaternion, flange orientation in the robot base frame),
        ``measurement_x/y/z`` (mm), ``measurement_rx/ry/rz`` (deg, scipy ``"XYZ"``), and in
        some series ``measurement_std_*`` and ``measurement_temperature``. Trailing NUL bytes
        (series D ends every line with one) are removed.
    encoding : str, optional

    Returns
    -------
    pandas.DataFrame
        One row per pose: ``flange_x, flange_y, flange_z`` (m), ``flange_qx … flange_qw``
        (normalised), ``tracker_x, tracker_y, tracker_z`` (m, T-Mac in the tracker frame),
        ``tracker_qx … tracker_qw`` (target2tracker), and when present ``tracker_std`` (m,
        isotropic equivalent), ``tracker_rot_std`` (rad), ``temperature_c`` (°C).
        ``df.attrs["meta"]`` holds the conventions and warnings. Use
        :func:`handeye_transforms` for (N, 4, 4) arrays.

    Raises
    ------
    DataError
        Missing columns, text in numeric cells, bad quaternions, wrong units.
    """
    table = load_table(path, sep=";", comment=None, encoding=encoding,
                       format_hint="read_ipa_handeye expects the IPA ';'-separated format",
                       what="hand-eye file")
    where = str(table.path)
    table.require(FLANGE_COLS + POINT_COLS + ROT_COLS, what="the IPA hand-eye format")
    meta = new_meta(table, "ipa-ur10 hand-eye")
    n = len(table.df)
    ids = np.arange(n)
    flange = table.columns(FLANGE_COLS)
    for k, c in enumerate(FLANGE_COLS[:3]):
        U.check_lengths(flange[:, k], "m", c, where, meta["warnings"], ids)
    pts = table.columns(POINT_COLS)
    for k, c in enumerate(POINT_COLS):
        U.check_lengths(pts[:, k], "mm", c, where, meta["warnings"], ids)
    Rf = rotation_from_quaternion(flange[:, 3:], where, meta["warnings"])
    Rt = rotation_from_euler(table.columns(ROT_COLS), EULER_CONVENTION, "deg", where)
    out = pd.DataFrame({c: flange[:, k] for k, c in enumerate(FLANGE_COLS[:3])})
    qf = _quat_xyzw(Rf)
    for k, c in enumerate(FLANGE_COLS[3:]):
        out[c] = qf[:, k]
    for k, a in enumerate("xyz"):
        out[f"tracker_{a}"] = pts[:, k] * 1e-3
    qt = _quat_xyzw(Rt)
    for k, a in enumerate(("qx", "qy", "qz", "qw")):
        out[f"tracker_{a}"] = qt[:, k]
    if all(c in table.df.columns for c in POINT_STD_COLS):
        out["tracker_std"] = _isotropic(table, POINT_STD_COLS, 1e-3)
    if all(c in table.df.columns for c in ROT_STD_COLS):
        out["tracker_rot_std"] = _isotropic(table, ROT_STD_COLS, np.pi / 180.0)
    if "measurement_temperature" in table.df.columns:
        out["temperature_c"] = table.column("measurement_temperature")
    meta["units"] = {"flange_x/y/z": "m", "measurement_x/y/z": "mm → m (tracker_x/y/z)",
                     "measurement_rx/ry/rz": "deg → quaternion tracker_q*"}
    meta["conventions"] = {
        "flange": "flange_q* is a scalar-last quaternion (x, y, z, w), as the source's loader "
                  "reads it; flange pose in the robot base frame (frame convention of the "
                  "source's robot base: unknown)",
        "rotations": _ROT_NOTE,
        "point_std": _STD_NOTE.replace("point_std", "tracker_std"),
    }
    report_non_finite({c: table.column(c) for c in FLANGE_COLS + POINT_COLS + ROT_COLS}, ids,
                      meta, where)
    out.attrs["meta"] = meta
    return out


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    out = np.full((R.shape[0], 4), np.nan)
    ok = np.isfinite(R).all(axis=(1, 2))
    if ok.any():
        out[ok] = Rotation.from_matrix(R[ok]).as_quat()
    return out


def handeye_transforms(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) flange2base and target2tracker from a :func:`read_ipa_handeye` table (m)."""
    n = len(df)
    F = np.tile(np.eye(4), (n, 1, 1))
    T = np.tile(np.eye(4), (n, 1, 1))
    F[:, :3, :3] = Rotation.from_quat(df[["flange_qx", "flange_qy", "flange_qz",
                                          "flange_qw"]].to_numpy()).as_matrix()
    F[:, :3, 3] = df[["flange_x", "flange_y", "flange_z"]].to_numpy()
    T[:, :3, :3] = Rotation.from_quat(df[["tracker_qx", "tracker_qy", "tracker_qz",
                                          "tracker_qw"]].to_numpy()).as_matrix()
    T[:, :3, 3] = df[["tracker_x", "tracker_y", "tracker_z"]].to_numpy()
    return F, T


def read_ipa_transform(path) -> np.ndarray:
    """Read a ``Trafo_TM_F_*.txt`` 4×4 transform (translation in mm) into metres.

    The source does not say which way it maps. Numerically ``Trafo_TM_F_init`` (rotation
    ≈ Rz(−90°), translation ≈ (0, 0, −109) mm) is the inverse of the probe offset that the
    measurement files' ``Goal`` columns imply (Rz(90°)·Tz(109 mm) after the flange), i.e. it is
    consistent with **flange2tmac** (maps flange coordinates into the T-Mac frame) in calibkit
    naming; ``Trafo_TM_F_init_calib`` is a pure rotation (B, C) or the identity (D).

    Parameters
    ----------
    path : str or Path
        Four lines of four numbers separated by spaces (or ``;``/``,``/tabs).

    Returns
    -------
    (4, 4) array
        Rotation as in the file, translation in m.

    Raises
    ------
    DataError
        Not 4×4 numbers, last row not ``0 0 0 1``, or the rotation block not a rotation.
    """
    from calibkit.io.generic import peek

    head = peek(path, comment="#", what="transform file")
    where = str(head.path)
    rows = []
    for lineno, line in enumerate(head.text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        toks = [t for t in re.split(r"[\s;,]+", s) if t]
        try:
            rows.append([float(t) for t in toks])
        except ValueError:
            bad = next(t for t in toks if not _is_float(t))
            raise DataError(f"Text {bad!r} in a 4×4 transform.", where=f"{where}, line {lineno}",
                            fix="The file must hold 4 lines of 4 numbers.") from None
        if len(rows[-1]) != 4:
            raise DataError(f"Line {lineno} has {len(rows[-1])} numbers, expected 4.",
                            where=f"{where}, line {lineno}",
                            fix="The file must hold 4 lines of 4 numbers.")
    if len(rows) != 4:
        raise DataError(f"The transform has {len(rows)} rows, expected 4.", where=where,
                        fix="The file must hold 4 lines of 4 numbers.")
    T = np.array(rows)
    if not np.isfinite(T).all():
        raise DataError("The transform has non-finite entries.", where=where,
                        fix="replace the NaN or infinite entry of the transform with its value.")
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
        raise DataError(f"The last row is {T[3].tolist()}, not [0, 0, 0, 1].", where=where,
                        fix="Give a homogeneous 4×4 transform.")
    R = T[:3, :3]
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > 1e-4 or np.linalg.det(R) < 0:
        raise DataError(f"The rotation block is not a rotation (‖RᵀR − I‖max = {err:.2g}, "
                        f"det = {np.linalg.det(R):.4f}).", where=where,
                        fix="Check the matrix (orthonormal, determinant +1).")
    out = T.copy()
    out[:3, 3] *= 1e-3
    return out


def _is_float(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False
