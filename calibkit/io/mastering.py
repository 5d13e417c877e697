"""Mastering files: reference-mark joint readings, single-joint sweep measurements, sweep plans.

Three CSV formats (``docs/formats/01_master.md``), all read with :func:`~calibkit.io.generic.
load_table` (separator and decimal mark sniffed; ``#`` comment lines before the header):

**Reference-mark readings** (:func:`read_marks`) — the controller's joint readout while each
joint sits on its reference mark, one row per joint::

    joint,reading_deg,reference_deg
    shoulder_pan_joint,0.0153,0

``joint`` is the joint's name (or ``J1``/``A1``/``1``: its position in the model, 1-based);
the reading column is ``reading_deg`` / ``reading_rad``, or ``reading`` with the unit in a
``unit`` column or a ``# units: deg`` comment line; ``reference_*`` (the mark's angle, default
0) and ``timestamp`` are optional. Without a declared unit the values decide: beyond 2π·1.1 it
is degrees, otherwise the file is refused (a mark reading is near its reference, where degrees
and radians look alike). A prismatic joint's reading is in mm when the unit is deg, in m when
rad.

**Sweep measurements** (:func:`read_sweeps`) — one row per point: ``sweep`` (the swept joint;
optional when the file holds one sweep: the joint that moves), one column per joint (the
readings; unit ``deg``/``rad`` as a ``_deg``/``_rad`` suffix of every joint column or a
``# joints: deg`` comment; detected otherwise: beyond 2π·1.1 degrees, else radians), the
tracker's SMR position ``X``, ``Y``, ``Z`` in mm (the trackers' export; ``X [mm]``, ``x_mm``
and ``tracker_x`` also accepted; a ``# tracker: m`` comment declares metres) and optionally
``point``, ``timestamp`` (s or ISO 8601), ``visible`` (0/1). A row whose X, Y and Z are all
empty is a drop-out (the beam broke).

**Sweep plan** (:func:`write_sweep_plan`, :func:`read_sweep_plan`) — what the step writes for
the controller: ``# calibkit sweep plan v1; joints: deg`` then ``sweep,point,<joints...>``.

Readers return pandas DataFrames in SI (rad, m; prismatic joints: see above) with the file's
joint labels; the step maps the labels onto the model's joints.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io import units as U
from calibkit.io.generic import load_table, peek

__all__ = ["read_marks", "sniff_marks", "write_marks", "read_sweeps", "sniff_sweeps",
           "write_sweeps", "read_sweep_plan", "write_sweep_plan", "PLAN_MAGIC"]

PLAN_MAGIC = "calibkit sweep plan v1"
_UNIT_COMMENT = re.compile(r"^(units?|joints?)\s*[:=]\s*(deg|degrees?|rad|radians?)\b", re.I)
_TRACKER_COMMENT = re.compile(r"tracker\s*[:=]\s*(mm|m)\b", re.I)
_TRACKER_COLS = [("X", "Y", "Z"), ("X [mm]", "Y [mm]", "Z [mm]"), ("x_mm", "y_mm", "z_mm"),
                 ("tracker_x", "tracker_y", "tracker_z"), ("x", "y", "z")]
_SWEEP_RESERVED = {"sweep", "point", "index", "pose", "timestamp", "t", "time", "visible",
                   "reason", "tracker_std"}


def _norm_unit(u: str, where: str) -> str:
    u = str(u).strip().lower()
    if u in ("deg", "degree", "degrees", "°"):
        return "deg"
    if u in ("rad", "radian", "radians"):
        return "rad"
    raise DataError(f"Unknown angle unit {u!r}.", where=where, fix="declare deg or rad.")


def _comment_unit(comments) -> str | None:
    for c in comments:
        for part in re.split(r"[;,]", c):
            m = _UNIT_COMMENT.match(part.strip())
            if m:
                return _norm_unit(m.group(2), "comment line")
    return None


def _timestamps(table, col: str) -> np.ndarray:
    s = table.df[col]
    if pd.api.types.is_numeric_dtype(s.dtype):
        return s.to_numpy(float)
    try:
        t = pd.to_datetime(s, utc=True, format="ISO8601")
    except (ValueError, TypeError):
        return table.column(col)  # names the row with the text
    return ((t - t.iloc[0]).dt.total_seconds()).to_numpy(float)


# ------------------------------------------------------------------------------ marks
def sniff_marks(path) -> bool:
    """True when the file's header has a ``joint`` and a ``reading`` column."""
    head = peek(path, what="reference-mark file")
    cols = [c.strip().strip('"').lower() for c in re.split(r"[;,\t|]", head.header)]
    return "joint" in cols and any(c.startswith("reading") for c in cols)


def read_marks(path) -> pd.DataFrame:
    """Read a reference-mark reading file.

    Parameters
    ----------
    path : path-like
        CSV, one row per joint on its mark (module docstring).

    Returns
    -------
    pandas.DataFrame
        ``joint`` (label as in the file), ``reading_rad``, ``reference_rad`` (rad; for a
        prismatic joint m), ``t`` (s from the first row, NaN without timestamps).
        ``attrs``: ``unit`` (as declared or detected), ``source``, ``warnings``.

    Raises
    ------
    DataError
        Missing ``joint`` / reading column, text in a number, NaN, a repeated joint, no
        declared unit where the values cannot tell, a unit the values contradict.
    """
    table = load_table(path, what="reference-mark file")
    df, where = table.df, str(table.path)
    table.require(["joint"], "a reference-mark file",
                  fix="one row per joint: joint,reading_deg[,reference_deg].")
    read_col = next((c for c in ("reading_deg", "reading_rad", "reading") if c in df.columns),
                    None)
    if read_col is None:
        table.require(["reading_deg"], "a reference-mark file",
                      fix="name the reading column reading_deg or reading_rad.")
    if read_col == "reading":
        if "unit" in df.columns:
            us = {str(u).strip().lower() for u in df["unit"].dropna()}
            if len(us) != 1:
                raise DataError(f"The unit column holds {sorted(us) or 'nothing'}: one unit "
                                "per file.", where=f"{where}, column 'unit'",
                                fix="give every reading in deg (or every one in rad).")
            unit = _norm_unit(us.pop(), f"{where}, column 'unit'")
        else:
            unit = _comment_unit(table.comments)
    else:
        unit = read_col.rsplit("_", 1)[1]
    labels = df["joint"].astype("string").str.strip()
    if labels.isna().any() or (labels == "").any():
        r = int(np.flatnonzero((labels.isna() | (labels == "")).to_numpy(bool))[0])
        raise DataError("A row has no joint name.", where=f"{where}, {table.row_text(r)}",
                        fix="name the joint on every row.")
    dup = labels[labels.duplicated()]
    if len(dup):
        r = int(dup.index[0])
        raise DataError(f"Joint {dup.iloc[0]} appears twice.", where=f"{where}, "
                        f"{table.row_text(r)}", fix="one reading per joint per file.")
    reading = table.column(read_col)
    ref_col = next((c for c in ("reference_deg", "reference_rad", "reference")
                    if c in df.columns), None)
    reference = table.column(ref_col) if ref_col else np.zeros(len(df))
    for name, v in (("reading", reading), ("reference", reference)):
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise DataError(f"The {name} of joint {labels.iloc[bad[0]]} is empty or NaN.",
                            where=f"{where}, {table.row_text(bad[0])}",
                            fix="jog the joint to its mark again and record the reading.")
    warnings = list(table.warnings)
    if unit is None:
        if np.abs(reading).max() > U.MAX_JOINT_ANGLE_RAD:
            unit = "deg"
            warnings.append("no unit declared; readings beyond 2π·1.1 taken as degrees")
        else:
            raise DataError("The file declares no unit and the readings cannot tell degrees "
                            "from radians (all near zero).", where=where,
                            fix="name the column reading_deg or reading_rad (or add a "
                                "'# units: deg' line).")
    U.check_angles(reading, unit, read_col, where, warnings)
    f = U.angle_factor(unit)
    if ref_col and ref_col != "reference" and ref_col.rsplit("_", 1)[1] != unit:
        ref_f = U.angle_factor(ref_col.rsplit("_", 1)[1])
    else:
        ref_f = f
    if np.abs(reference * ref_f).max() > U.MAX_JOINT_ANGLE_RAD:
        r = int(np.argmax(np.abs(reference)))
        raise DataError(f"The reference of joint {labels.iloc[r]} is beyond 2π·1.1: not an angle.",
                        where=f"{where}, {table.row_text(r)}", fix="correct the reference.")
    t = _timestamps(table, "timestamp") if "timestamp" in df.columns else np.full(len(df), np.nan)
    out = pd.DataFrame({"joint": labels.to_numpy(str), "reading_rad": reading * f,
                        "reference_rad": reference * ref_f, "t": t})
    out.attrs.update(unit=unit, source=where, warnings=warnings)
    return out


def write_marks(marks: pd.DataFrame, unit: str = "deg", comment: str | None = None) -> str:
    """CSV text of a mark table (``joint``, ``reading_rad``, ``reference_rad``[, ``t``]) in the
    reader's format, readings in ``unit`` (``deg`` or ``rad``)."""
    f = 1.0 / U.angle_factor(unit)
    out = pd.DataFrame({"joint": marks["joint"],
                        f"reading_{unit}": np.asarray(marks["reading_rad"], float) * f,
                        f"reference_{unit}": np.asarray(marks["reference_rad"], float) * f})
    if "t" in marks.columns:
        out["timestamp"] = np.round(np.asarray(marks["t"], float), 3)
    head = f"# {comment}\n" if comment else ""
    return head + out.to_csv(index=False, float_format="%.9f", lineterminator="\n")


# ------------------------------------------------------------------------------ sweeps
def _tracker_cols(columns) -> tuple[str, str, str] | None:
    for trio in _TRACKER_COLS:
        if all(c in columns for c in trio):
            return trio
    return None


def sniff_sweeps(path) -> bool:
    """True when the header has tracker X/Y/Z columns and at least one other numeric one."""
    head = peek(path, what="sweep file")
    cols = [c.strip().strip('"') for c in re.split(r"[;,\t|]", head.header)]
    return _tracker_cols(cols) is not None and "joint" not in [c.lower() for c in cols]


def read_sweeps(path) -> pd.DataFrame:
    """Read a single-joint sweep measurement file.

    Parameters
    ----------
    path : path-like
        CSV, one row per point (module docstring).

    Returns
    -------
    pandas.DataFrame
        ``sweep`` (label of the swept joint; the moving joint's label when the file has no
        ``sweep`` column), ``point``, one column per joint label (rad; prismatic: see the
        module docstring), ``tracker_x/y/z`` (m, tracker frame), ``visible`` (bool), ``t`` (s,
        NaN without timestamps). ``attrs``: ``joint_unit``, ``tracker_unit``, ``joints``
        (labels in file order), ``source``, ``warnings``.

    Raises
    ------
    DataError
        No tracker columns, no joint column, text in a number, NaN joint readings, a partly
        empty X/Y/Z, units the values contradict, too few rows.
    """
    table = load_table(path, what="sweep file")
    df, where = table.df, str(table.path)
    trio = _tracker_cols(df.columns)
    if trio is None:
        table.require(["X", "Y", "Z"], "a sweep file (the tracker's SMR position, mm)",
                      fix="name the tracker columns X, Y, Z (mm).")
    warnings = list(table.warnings)
    tr_unit = "m" if trio[0] == "tracker_x" else "mm"
    for c in table.comments:
        m = _TRACKER_COMMENT.search(c)
        if m:
            tr_unit = m.group(1).lower()
    joint_cols = [c for c in df.columns if c not in trio and c.lower() not in _SWEEP_RESERVED
                  and c.lower() != "unit"]
    if not joint_cols:
        raise DataError("The sweep file has no joint columns.", where=where,
                        fix="one column per joint with its reading (e.g. shoulder_pan_joint_deg).")
    suffix = {c.rsplit("_", 1)[1].lower() for c in joint_cols if "_" in c}
    declared = _comment_unit(table.comments)
    labels = list(joint_cols)
    if all(c.lower().endswith(("_deg", "_rad")) for c in joint_cols):
        if len(suffix) != 1:
            raise DataError("Joint columns mix _deg and _rad.", where=where,
                            fix="give every joint in the same unit.")
        declared = declared or suffix.pop()
        labels = [c[:-4] for c in joint_cols]
    Q = table.columns(joint_cols)
    bad = np.argwhere(~np.isfinite(Q))
    if bad.size:
        r, k = bad[0]
        raise DataError(f"Joint reading {joint_cols[k]!r} is empty or NaN.",
                        where=f"{where}, {table.row_text(r)}, column {joint_cols[k]!r}",
                        fix="re-export the robot log; every row needs all joint readings.")
    unit = declared
    if unit is None:
        unit = "deg" if np.abs(Q).max() > U.MAX_JOINT_ANGLE_RAD else "rad"
        warnings.append(f"joint unit not declared: read as {unit}")
    for k, c in enumerate(joint_cols):
        U.check_angles(Q[:, k], unit, c, where, warnings)
    P = table.columns(list(trio))
    empty = ~np.isfinite(P)
    partial = np.flatnonzero(empty.any(axis=1) & ~empty.all(axis=1))
    if partial.size:
        raise DataError("The tracker position is only partly given.",
                        where=f"{where}, {table.row_text(partial[0])}",
                        fix="give X, Y and Z, or leave all three empty for a drop-out.")
    for k, c in enumerate(trio):
        U.check_lengths(P[:, k], tr_unit, c, where, warnings)
    vis = ~empty.all(axis=1)
    if "visible" in df.columns:
        v = table.column("visible")
        vis &= np.nan_to_num(v, nan=1.0) != 0
    if vis.sum() < 3:
        raise DataError(f"Only {int(vis.sum())} measured point(s) in the file.", where=where,
                        fix="export the whole sweep (a circle fit needs several points).")
    out = pd.DataFrame(Q * U.angle_factor(unit), columns=labels)
    if "sweep" in df.columns:
        sw = df["sweep"].astype("string").str.strip()
        if sw.isna().any() or (sw == "").any():
            r = int(np.flatnonzero((sw.isna() | (sw == "")).to_numpy(bool))[0])
            raise DataError("A row names no swept joint.", where=f"{where}, {table.row_text(r)}",
                            fix="name the swept joint on every row (column 'sweep').")
        sweep = sw.to_numpy(str)
    else:
        span = np.ptp(Q, axis=0)
        sweep = np.full(len(df), labels[int(np.argmax(span))], dtype=object)
        warnings.append(f"no 'sweep' column: the file is the sweep of {sweep[0]} (the joint "
                        "that moves)")
    out.insert(0, "sweep", sweep)
    out.insert(1, "point", table.column("point").astype(int) if "point" in df.columns
               else np.arange(len(df)))
    f = U.length_factor(tr_unit)
    out["tracker_x"], out["tracker_y"], out["tracker_z"] = (P * f).T
    out["visible"] = vis
    out["t"] = (_timestamps(table, "timestamp") if "timestamp" in df.columns else
                table.column("t") if "t" in df.columns else np.full(len(df), np.nan))
    out.attrs.update(joint_unit=unit, tracker_unit=tr_unit, joints=labels, source=where,
                     warnings=warnings)
    return out


def write_sweeps(df: pd.DataFrame, joint_names, comment: str | None = None) -> str:
    """CSV text of sweeps in the reader's format: joints in deg, X/Y/Z in mm, drop-outs empty.

    Parameters
    ----------
    df : pandas.DataFrame
        ``sweep``, ``index`` or ``point``, the joints (rad), ``tracker_x/y/z`` (m),
        optionally ``visible`` and ``t`` (s).
    joint_names : list of str
    comment : str, optional
        A first comment line.
    """
    vis = df["visible"].to_numpy(bool) if "visible" in df.columns else np.ones(len(df), bool)
    out = pd.DataFrame({"sweep": df["sweep"].to_numpy(),
                        "point": (df["point"] if "point" in df.columns else df["index"])
                        .to_numpy(int)})
    if "t" in df.columns:
        out["timestamp"] = np.round(df["t"].to_numpy(float), 3)
    for j in joint_names:
        out[f"{j}_deg"] = np.degrees(df[j].to_numpy(float))
    for a in "xyz":
        v = df[f"tracker_{a}"].to_numpy(float) * 1e3
        out[a.upper()] = np.where(vis, v, np.nan)
    head = f"# {comment}\n" if comment else ""
    return head + out.to_csv(index=False, float_format="%.6f", lineterminator="\n")


# ------------------------------------------------------------------------------ plan
def write_sweep_plan(plan: pd.DataFrame, joint_names, path) -> Path:
    """Write a sweep plan (``sweep``, ``index``, joints in rad) as the plan CSV (deg)."""
    from calibkit.core.atomic import atomic_write_bytes

    out = pd.DataFrame({"sweep": plan["sweep"].to_numpy(), "point": plan["index"].to_numpy(int)})
    for j in joint_names:
        out[j] = np.degrees(plan[j].to_numpy(float))
    text = f"# {PLAN_MAGIC}; joints: deg\n" + out.to_csv(index=False, float_format="%.10f",
                                                         lineterminator="\n")
    return atomic_write_bytes(Path(path), text.encode("utf-8"))


def read_sweep_plan(path) -> pd.DataFrame:
    """Read a sweep plan CSV: ``sweep``, ``index``, one column per joint (rad)."""
    table = load_table(path, what="sweep plan")
    if not any(PLAN_MAGIC in c for c in table.comments):
        raise DataError("Not a calibkit sweep plan (no header line).", where=str(path),
                        fix="write it with calibkit.steps.master.write_plan.")
    table.require(["sweep", "point"], "a sweep plan")
    joints = [c for c in table.df.columns if c not in ("sweep", "point")]
    Q = table.columns(joints)
    for j, name in enumerate(joints):
        if not np.isfinite(Q[:, j]).all():
            r = int(np.flatnonzero(~np.isfinite(Q[:, j]))[0])
            raise DataError(f"Joint {name}'s target is empty or NaN.",
                            where=f"{table.path}, {table.row_text(r)}",
                            fix="write the plan again with calibkit.steps.master.write_plan.")
        U.check_angles(Q[:, j], "deg", name, str(table.path))
    Q = Q * (math.pi / 180.0)
    out = pd.DataFrame(Q, columns=joints)
    out.insert(0, "index", table.column("point").astype(int))
    out.insert(0, "sweep", table.df["sweep"].astype(str).to_numpy())
    return out
