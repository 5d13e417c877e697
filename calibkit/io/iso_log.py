"""ISO 9283 measurement logs: what the tracker and the controller record during the test.

calibkit ISO 9283 log, v1 (what :func:`iso_log_text` writes, ``docs/formats/08_validate.md``)::

    # calibkit iso9283 log v1; test: pose; run: before; units: mm, rad, s
    # robot: ur10e
    point,cycle,load_pct,speed_pct,timestamp,command_x,command_y,command_z,target_q_0,…,X,Y,Z

One row per measured pose (pose, vAP and drift tests) or per streamed sample (settling, path).

- ``point`` (P1 … P5 of the cube, or the via name of a vAP approach) and ``cycle`` (1, 2, …).
- ``X, Y, Z``: the measured target (SMR) position in the **tracker** frame, **mm**, as the
  tracker software exports it; empty on a beam break.
- ``command_x/y/z`` (optional): the commanded position of the target in the robot base, mm.
- ``target_q_0`` … (optional): the joint targets the controller commanded, rad (UR RTDE names);
  ``actual_q_0`` … (optional) the joint readings.
- ``timestamp`` (s; required for drift, settling and path logs), ``load_pct`` and ``speed_pct``
  (the test condition, % of rated; default 100), ``load_kg`` (optional).
- Test-specific: ``approach`` (vAP: ``x``, ``y``, ``z``, the approach direction), ``path``
  (``line``, ``circle_large``, ``circle_small``), ``in_position`` (settling: 1 from the
  controller's in-position instant on).
- Optional orientation ``Rx, Ry, Rz`` (deg) is read and kept, not used.

The first comment line names the test (``pose``, ``vap``, ``settling``, ``path``, ``drift``)
and the run (``before``: nominal targets; ``after``: calibrated / compensated targets).

Shapes and units inside: SI (m, rad, s); N rows.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io import units as U
from calibkit.io.generic import load_table, peek

MAGIC = "calibkit iso9283 log v1"
TESTS = ("pose", "vap", "settling", "path", "drift")
RUNS = ("before", "after")
POINT_COLS = ["X", "Y", "Z"]
COMMAND_COLS = ["command_x", "command_y", "command_z"]
PATHS = ("line", "circle_large", "circle_small")
_NEEDS_TIME = ("settling", "path", "drift")
_POINT = re.compile(r"^P[1-5]$")


@dataclass
class IsoLog:
    """One ISO 9283 measurement log, in SI.

    Attributes
    ----------
    test : str
        ``pose``, ``vap``, ``settling``, ``path`` or ``drift``.
    run : str or None
        ``before`` / ``after`` from the header (the import role overrides it).
    df : pandas.DataFrame
        The table as read (file units).
    point : (N,) array of str
    cycle : (N,) int array
    points : (N, 3) float array
        Measured target positions in the tracker frame, m (NaN on a beam break).
    command : (N, 3) float array or None
        Commanded target positions in the robot base, m.
    target_q, actual_q : (N, n) float arrays or None
        Joint targets / readings, rad.
    time : (N,) float array or None
        s.
    load_pct, speed_pct : (N,) float arrays
        The test condition, % of rated.
    load_kg : (N,) float array or None
    approach, path : (N,) arrays of str or None
    in_position : (N,) bool array or None
    meta : dict
        Header fields (``robot``, ``joints``…), warnings, the source path.
    """

    test: str
    run: str | None
    df: pd.DataFrame
    point: np.ndarray
    cycle: np.ndarray
    points: np.ndarray
    command: np.ndarray | None
    target_q: np.ndarray | None
    actual_q: np.ndarray | None
    time: np.ndarray | None
    load_pct: np.ndarray
    speed_pct: np.ndarray
    load_kg: np.ndarray | None = None
    approach: np.ndarray | None = None
    path: np.ndarray | None = None
    in_position: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def source(self) -> str:
        return str(self.meta.get("source", ""))

    def describe(self) -> str:
        """One line: what was read."""
        n_ok = int(np.isfinite(self.points).all(axis=1).sum())
        return (f"ISO 9283 {self.test} log ({self.run or 'run not named'}): {len(self.point)} "
                f"rows, {n_ok} measured, {len(set(self.cycle.tolist()))} cycles")


def _header(first_comment: str) -> dict:
    out = {}
    for part in first_comment.split(";")[1:]:
        if ":" in part:
            k, v = part.split(":", 1)
            out[k.strip().lower()] = v.strip()
    return out


def sniff_iso_log(path, test: str | None = None) -> bool:
    """True when ``path`` starts with the calibkit ISO 9283 log line (of ``test``, if given)."""
    with open(path, encoding="utf-8-sig", errors="replace") as f:
        line = f.readline().strip()
    if not line.startswith("#") or MAGIC not in line:
        return False
    return test is None or _header(line.lstrip("# ")).get("test") == test


def read_iso_log(path, test: str | None = None) -> IsoLog:
    """Read a calibkit ISO 9283 log.

    Parameters
    ----------
    path : str or Path
    test : str, optional
        The test the file must be (``pose`` …); DataError if the header names another.

    Returns
    -------
    IsoLog

    Raises
    ------
    DataError
        Not this format, another test, unknown units, a missing column, text in a number, a
        point label or run that is not the standard's, wrong units (mm expected), NaN joint
        targets, too few rows (under 2 cycles of a pose test).
    """
    path = Path(path)
    head = peek(path, what="ISO 9283 log")
    where = str(path)
    if not head.comments or MAGIC not in head.comments[0]:
        raise DataError(f"Not a calibkit ISO 9283 log: the first line must be '# {MAGIC}; "
                        "test: …; run: …'.", where=f"{where}, line 1",
                        fix="Export the test with that header (docs/formats/08_validate.md), "
                            "or name the kind of the file with --kind.")
    info = _header(head.comments[0])
    for c in head.comments[1:]:
        if ":" in c:
            k, v = c.split(":", 1)
            info.setdefault(k.strip().lower(), v.strip())
    t = info.get("test", "pose")
    if t not in TESTS:
        raise DataError(f"Unknown test {t!r} in the header.", where=f"{where}, line 1",
                        fix=f"Use one of: {', '.join(TESTS)}.")
    if test is not None and t != test:
        raise DataError(f"This is a {t} log, not a {test} log.", where=f"{where}, line 1",
                        fix=f"Import it as kind {t}_test (or {t}).")
    run = info.get("run") or None
    if run is not None and run not in RUNS:
        raise DataError(f"Unknown run {run!r} in the header.", where=f"{where}, line 1",
                        fix="Use run: before (nominal targets) or run: after (calibrated).")
    units = [u.strip() for u in info.get("units", "mm, rad, s").split(",")]
    if len(units) < 2 or units[0] != "mm" or units[1] != "rad":
        raise DataError(f"Units {info.get('units')!r}: the log's positions are in mm and its "
                        "joints in rad.", where=f"{where}, line 1",
                        fix="Export X, Y, Z in mm and the joints in rad ('units: mm, rad, s').")
    table = load_table(path, sep=",", what="ISO 9283 log")
    df = table.df
    need = ["point", "cycle"] + POINT_COLS + (["timestamp"] if t in _NEEDS_TIME else [])
    need += {"vap": ["approach"], "path": ["path"], "settling": ["in_position"]}.get(t, [])
    table.require(need, what=f"the ISO 9283 {t} log",
                  fix="Add the column(s) (docs/formats/08_validate.md).")
    warn = table.warnings
    n = len(df)
    rows = np.arange(n)
    point = df["point"].astype("string").str.strip().fillna("").to_numpy(dtype=str)
    if t != "path" and t != "vap":
        bad = np.flatnonzero(~np.array([bool(_POINT.match(p)) for p in point]))
        if bad.size:
            raise DataError(f"Point {str(point[bad[0]])!r} is not one of the cube's P1 … P5.",
                            where=f"{where}, {table.row_text(bad[0])}, column 'point'",
                            fix="Label each row with its test pose P1 … P5 (ISO 9283 §6.8).")
    cycle = table.column("cycle")
    if not np.isfinite(cycle).all() or np.any(cycle != np.round(cycle)) or np.any(cycle < 0):
        bad = int(np.flatnonzero(~np.isfinite(cycle) | (cycle != np.round(cycle))
                                 | (cycle < 0))[0])
        raise DataError(f"Cycle {df['cycle'].iloc[bad]!r} is not a whole number ≥ 0.",
                        where=f"{where}, {table.row_text(bad)}, column 'cycle'",
                        fix="Number the test cycles 1, 2, …")
    pts_mm = table.columns(POINT_COLS)
    for k, c in enumerate(POINT_COLS):
        U.check_lengths(pts_mm[:, k], "mm", c, where, warn, rows)
    if not np.isfinite(pts_mm).all(axis=1).any():
        raise DataError("No row has a measured position (X, Y, Z all empty).", where=where,
                        fix="Check the tracker export.")
    command = None
    if all(c in df.columns for c in COMMAND_COLS):
        cm = table.columns(COMMAND_COLS)
        for k, c in enumerate(COMMAND_COLS):
            U.check_lengths(cm[:, k], "mm", c, where, warn, rows)
        bad = np.flatnonzero(~np.isfinite(cm).all(axis=1))
        if bad.size:
            raise DataError("Empty or NaN commanded position.",
                            where=f"{where}, {table.row_text(bad[0])}, columns command_x/y/z",
                            fix="Give the commanded position on every row, or drop the columns.")
        command = cm * 1e-3

    def joints(prefix):
        cols = sorted((c for c in df.columns if re.fullmatch(prefix + r"\d+", c)),
                      key=lambda c: int(c.rsplit("_", 1)[1]))
        if not cols:
            return None
        q = table.columns(cols)
        for k, c in enumerate(cols):
            U.check_angles(q[:, k], "rad", c, where, warn, rows)
        return q

    target_q, actual_q = joints("target_q_"), joints("actual_q_")
    if target_q is not None and not np.isfinite(target_q).all():
        bad = int(np.flatnonzero(~np.isfinite(target_q).all(axis=1))[0])
        raise DataError("Empty or NaN joint target.",
                        where=f"{where}, {table.row_text(bad)}, columns target_q_*",
                        fix="The commanded joint values are known for every row: export them.")
    time = None
    if "timestamp" in df.columns:
        time = table.column("timestamp")
        if not np.isfinite(time).all():
            bad = int(np.flatnonzero(~np.isfinite(time))[0])
            raise DataError("Empty timestamp.", where=f"{where}, {table.row_text(bad)}, "
                            "column 'timestamp'", fix="Every row needs its time, s.")

    def pct(col):
        if col not in df.columns:
            return np.full(n, 100.0)
        v = table.column(col)
        if not np.isfinite(v).all() or np.any(v <= 0) or np.any(v > 150):
            bad = int(np.flatnonzero(~np.isfinite(v) | (v <= 0) | (v > 150))[0])
            raise DataError(f"{col} {df[col].iloc[bad]!r} is not a percentage in (0, 150].",
                            where=f"{where}, {table.row_text(bad)}, column {col!r}",
                            fix="Give the condition in % of rated (100, 50, 10).")
        return v

    out = IsoLog(t, run, df, point, cycle.astype(int), pts_mm * 1e-3, command, target_q,
                 actual_q, time, pct("load_pct"), pct("speed_pct"),
                 table.column("load_kg") if "load_kg" in df.columns else None,
                 meta={**info, "source": where, "warnings": warn})
    if t == "vap":
        out.approach = df["approach"].astype("string").str.strip().to_numpy(dtype=str)
        bad = np.flatnonzero(~np.isin(out.approach, ["x", "y", "z"]))
        if bad.size:
            raise DataError(f"Approach {str(out.approach[bad[0]])!r} is not x, y or z.",
                            where=f"{where}, {table.row_text(bad[0])}, column 'approach'",
                            fix="Name the direction each pose was approached from (§7.3).")
    if t == "path":
        out.path = df["path"].astype("string").str.strip().to_numpy(dtype=str)
        bad = np.flatnonzero(~np.isin(out.path, PATHS))
        if bad.size:
            raise DataError(f"Path {str(out.path[bad[0]])!r} is not one of {', '.join(PATHS)}.",
                            where=f"{where}, {table.row_text(bad[0])}, column 'path'",
                            fix="Name the test path of each sample (§8).")
        if command is None:
            raise DataError("A path log needs the commanded path (command_x/y/z).",
                            where=where, fix="Add the commanded position of every sample, mm.")
    if t == "settling":
        out.in_position = table.column("in_position") > 0.5
    if t == "pose" and len(set(out.cycle.tolist())) < 2:
        raise DataError(f"Only {len(set(out.cycle.tolist()))} cycle in the pose test: RP needs "
                        "several.", where=where, fix="Run the pose test's cycles (ISO 9283: 30).")
    return out


def iso_log_text(test: str, run: str | None, columns: dict, robot: str | None = None,
                 note: str | None = None) -> str:
    """The text of a calibkit ISO 9283 log (what :func:`read_iso_log` reads).

    Parameters
    ----------
    test : str
    run : str or None
    columns : dict
        Column name → values, in file units (mm, rad, s); NaN is written empty.
    robot : str, optional
    note : str, optional
        A comment line (what the file is).
    """
    lines = [f"# {MAGIC}; test: {test}; run: {run or ''}; units: mm, rad, s"]
    if robot:
        lines.append(f"# robot: {robot}")
    if note:
        lines.append(f"# {note}")
    buf = io.StringIO()
    pd.DataFrame(columns).to_csv(buf, index=False, float_format="%.10g", lineterminator="\n")
    return "\n".join(lines) + "\n" + buf.getvalue()
