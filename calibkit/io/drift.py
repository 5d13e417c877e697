"""The drift table: repeated tracker measurements of reference poses during a warm-up run.

One row per measurement of a reference pose (``docs/formats/02_warmup.md#drift-table``)::

    # calibkit drift table v1
    # robot: ur10e
    timestamp,pose,x_mm,y_mm,z_mm,std_mm,visible,temperature_c,temperature_j1_c,...
    2024-05-02T07:00:05.000,0,1523.1187,-402.5532,611.0921,0.0051,1,21.03,21.01,...

- time: ``timestamp`` (ISO 8601, full-digit ``YYYYmmddHHMMSS[.fff]`` or seconds) or ``t_s``
  (s). Uneven spacing and gaps are fine: the real times are used.
- ``pose``: index of the reference pose (default 0: one pose).
- ``x_mm, y_mm, z_mm`` (mm; or ``x_m, y_m, z_m``): the SMR in the tracker frame, empty on a
  drop-out; ``std_mm`` (or ``std_m``) its σ per axis; ``visible`` 1/0 (0: a drop-out).
- temperatures: ``temperature_c`` and / or any ``temperature_<where>_c`` (°C; ``_f`` °F,
  ``_k`` K are converted). Without ``temperature_c`` it is the mean of the others.
- any other column (joint readings, rad) is kept as read.

Units inside: s, m, °C.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io.generic import load_table, peek
from calibkit.io.timestamps import parse_times

__all__ = ["MAGIC", "temperature_celsius", "read_drift_table", "write_drift_table", "sniff_drift_table",
           "describe_drift"]

MAGIC = "calibkit drift table v1"
_TEMP = re.compile(r"^temperature(?:_(?P<name>[A-Za-z0-9]+))?_(?P<unit>[cfkCFK])$")
_HINT = "a drift table is ','-separated with timestamp (or t_s), pose, x_mm, y_mm, z_mm"


def temperature_celsius(values, unit: str = "C", where: str = "temperature") -> np.ndarray:
    """Temperatures in °C, converting a declared unit and refusing implausible values.

    Parameters
    ----------
    values : array_like
        Temperatures in ``unit``.
    unit : {"C", "F", "K"}
        Declared unit.
    where : str
        For messages.

    Returns
    -------
    array
        °C.

    Raises
    ------
    DataError
        Unknown unit, or values declared °C that look like kelvin (> 200) or Fahrenheit
        (a robot arm above 50 °C: 122 °F), naming the first such row.
    """
    T = np.asarray(values, float)
    u = str(unit).strip().upper().lstrip("°")
    if u == "C":
        Tc = T
    elif u == "F":
        Tc = (T - 32.0) * 5.0 / 9.0
    elif u == "K":
        Tc = T - 273.15
    else:
        raise DataError(f"Unknown temperature unit {unit!r}.", where=where,
                        fix="declare 'C', 'F' or 'K'.")
    finite = np.isfinite(Tc)
    if finite.any():
        if u == "C":
            hot = np.flatnonzero(finite & (Tc > 200.0))
            if hot.size:
                raise DataError(f"Temperature {T[hot[0]]:.6g} °C looks like kelvin.",
                                where=f"{where}, row {hot[0]}",
                                fix="declare temperature_unit='K' (converted to °C).")
            warm = np.flatnonzero(finite & (Tc > 50.0))
            if warm.size:
                raise DataError(f"Temperature {T[warm[0]]:.6g} °C is implausible for a robot "
                                "cell (Fahrenheit?).", where=f"{where}, row {warm[0]}",
                                fix="declare temperature_unit='F' (converted to °C).")
        cold = np.flatnonzero(finite & ((Tc < -30.0) | (Tc > 80.0)))
        if cold.size:
            raise DataError(f"Temperature {T[cold[0]]:.6g} {unit} is outside −30…80 °C once "
                            "converted.", where=f"{where}, row {cold[0]}",
                            fix="check the temperature column and its unit.")
    return Tc



def _to_celsius(v: np.ndarray, unit: str, col: str, where: str, table) -> np.ndarray:
    try:
        return temperature_celsius(v, unit, f"{where}, column {col!r}")
    except DataError as e:
        m = re.search(r"row (\d+)", e.where or "")
        loc = f"{where}, {table.row_text(int(m.group(1)))}, column {col!r}" if m else e.where
        raise DataError(e.what, where=loc, fix=e.fix) from None


def read_drift_table(path, encoding: str = "utf-8") -> pd.DataFrame:
    """Read a drift table into the columns :func:`calibkit.steps.warmup.check_drift_table` checks.

    Parameters
    ----------
    path : str or Path
    encoding : str

    Returns
    -------
    pandas.DataFrame
        One row per measurement, in file order: ``t`` (s since the first row), ``pose``,
        ``tracker_x/y/z`` (m, NaN on a drop-out), ``tracker_std`` (m, NaN if not given),
        ``visible`` (bool), ``temperature_c`` (°C, NaN if none), every ``temperature_<name>_c``
        (°C), and the other columns as read. ``attrs["meta"]``: source, time note and start,
        temperature columns, warnings.

    Raises
    ------
    DataError
        Missing time or position columns, text in a number, unusable time stamps, a NaN
        position not marked as a drop-out, time going backwards (per pose), temperatures in
        an implausible unit, fewer than 2 rows.
    """
    table = load_table(path, sep=",", what="drift table", format_hint=_HINT)
    df, where = table.df, str(table.path)
    cols = list(df.columns)
    if len(df) < 2:
        raise DataError(f"The drift table has {len(df)} row(s).", where=where,
                        fix="record the reference pose(s) many times during the warm-up run.")
    unit = "mm" if "x_mm" in cols else "m" if "x_m" in cols else None
    time_col = "timestamp" if "timestamp" in cols else "t_s" if "t_s" in cols else None
    if time_col is None:
        table.require(["timestamp"], what="a drift table (or a t_s column, s)",
                      fix="export the time of each measurement as timestamp (ISO 8601 / "
                          "YYYYmmddHHMMSS) or t_s (docs/formats/02_warmup.md#drift-table).")
    table.require([f"{a}_{unit or 'mm'}" for a in "xyz"], what="a drift table",
                  fix="export the SMR position as x_mm, y_mm, z_mm (tracker frame; "
                      "docs/formats/02_warmup.md#drift-table).")
    f = 1e-3 if unit == "mm" else 1.0
    meta = {"source": table.path.name, "format": "calibkit drift table", "warnings": [],
            "comments": list(table.comments)}
    if time_col == "t_s":
        t = table.column("t_s")
        meta["time"], meta["t_start"] = "t_s: seconds", None
    else:
        times = parse_times(df["timestamp"].tolist(), f"{table.path.name}, column timestamp")
        if not times.usable:
            raise DataError(f"The time stamps cannot be read: {times.note}.", where=where,
                            fix="export the time as ISO 8601 text, YYYYmmddHHMMSS or seconds "
                                "(t_s); do not let a spreadsheet reformat the column.")
        t = times.t_s
        meta["time"] = times.note
        meta["t_start"] = None if times.start is None else times.start.isoformat()
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError("Empty or non-finite time.", where=f"{where}, {table.row_text(bad[0])}",
                        fix="every measurement needs its time.")
    pose = table.column("pose") if "pose" in cols else np.zeros(len(df))
    if not np.isfinite(pose).all() or np.any(pose != np.round(pose)):
        r = int(np.flatnonzero(~np.isfinite(pose) | (pose != np.round(pose)))[0])
        raise DataError("The pose index is not an integer.",
                        where=f"{where}, {table.row_text(r)}, column 'pose'",
                        fix="number the reference poses 0, 1, 2 …")
    pose = pose.astype(int)
    for p in np.unique(pose):
        idx = np.flatnonzero(pose == p)
        back = np.flatnonzero(np.diff(t[idx]) < 0)
        if back.size:
            r = int(idx[back[0] + 1])
            raise DataError(f"Time goes backwards for reference pose {p}.",
                            where=f"{where}, {table.row_text(r)}",
                            fix="keep the rows in time order (clock reset? merged logs?).")
    P = table.columns([f"{a}_{unit}" for a in "xyz"]) * f
    from calibkit.io import units as U

    ids = np.arange(len(df))
    for k, a in enumerate("xyz"):
        U.check_lengths(P[:, k] / f, unit, f"{a}_{unit}", where, meta["warnings"], ids)
    visible = np.isfinite(P).all(axis=1)
    if "visible" in cols:
        v = table.column("visible")
        if not np.isin(v[np.isfinite(v)], (0, 1)).all():
            r = int(np.flatnonzero(np.isfinite(v) & ~np.isin(v, (0, 1)))[0])
            raise DataError("visible must be 1 or 0.", where=f"{where}, {table.row_text(r)}, "
                            "column 'visible'", fix="1: measured, 0: drop-out.")
        marked = np.isfinite(v) & (v == 0)
        hole = np.flatnonzero(~visible & ~marked)
        if hole.size:
            raise DataError("Empty position in a row not marked as a drop-out (visible=1).",
                            where=f"{where}, {table.row_text(hole[0])}",
                            fix="set visible=0 for a drop-out, or fill in the position.")
        visible = visible & ~marked
    else:
        hole = np.flatnonzero(~visible)
        if hole.size:
            raise DataError("Empty or non-finite position.", where=f"{where}, "
                            f"{table.row_text(hole[0])}", fix="add a column visible with 0 "
                            "for drop-outs, or fill in the position.")
    std_col = f"std_{unit}" if f"std_{unit}" in cols else None
    std = table.column(std_col) * f if std_col else np.full(len(df), np.nan)
    out = pd.DataFrame({"t": t, "pose": pose, "tracker_x": np.where(visible, P[:, 0], np.nan),
                        "tracker_y": np.where(visible, P[:, 1], np.nan),
                        "tracker_z": np.where(visible, P[:, 2], np.nan), "tracker_std": std,
                        "visible": visible})
    temps = {}
    for c in cols:
        m = _TEMP.match(str(c))
        if m:
            temps[c] = (m.group("name"), m.group("unit").upper())
    named = []
    for c, (name, u) in temps.items():
        Tc = _to_celsius(table.column(c), u, c, where, table)
        key = "temperature_c" if name is None else f"temperature_{name}_c"
        out[key] = Tc
        if name is not None:
            named.append(key)
    if "temperature_c" not in out.columns:
        out["temperature_c"] = (out[named].mean(axis=1) if named else np.nan)
        if named:
            meta["warnings"].append(f"temperature_c is the mean of {named}")
    meta["temperatures"] = ["temperature_c"] + named
    used = {time_col, "pose", "visible", std_col, *temps, *(f"{a}_{unit}" for a in "xyz")}
    for c in cols:
        if c not in used and c not in out.columns:
            out[c] = df[c].to_numpy()
    out.attrs["meta"] = meta
    return out


def write_drift_table(df: pd.DataFrame, path=None, robot: str | None = None,
                      t_start: str | None = None, extra_columns=()) -> str:
    """The text of a drift table (and write it to ``path`` when given).

    Parameters
    ----------
    df : pandas.DataFrame
        ``t`` (s), ``pose``, ``tracker_x/y/z`` (m), optional ``tracker_std`` (m), ``visible``,
        ``temperature_c`` and ``temperature_<name>_c`` (°C), and ``extra_columns`` (kept).
    path : path-like, optional
    robot : str, optional
        Written in the header.
    t_start : str, optional
        ISO time of ``t == 0``: the time column is then ``timestamp`` (ISO 8601, ms);
        otherwise ``t_s``.
    extra_columns : sequence of str
        Further columns written as they are (joint readings, rad).

    Returns
    -------
    str
    """
    out = pd.DataFrame()
    if t_start is not None:
        ts = pd.Timestamp(t_start) + pd.to_timedelta(df["t"].to_numpy(float), unit="s")
        out["timestamp"] = ts.strftime("%Y-%m-%dT%H:%M:%S.%f").str[:-3]
    else:
        out["t_s"] = df["t"].to_numpy(float)
    out["pose"] = df["pose"].to_numpy(int) if "pose" in df else 0
    vis = df["visible"].to_numpy(bool) if "visible" in df else np.ones(len(df), bool)
    for a in "xyz":
        out[f"{a}_mm"] = np.where(vis, df[f"tracker_{a}"].to_numpy(float) * 1e3, np.nan)
    if "tracker_std" in df:
        out["std_mm"] = df["tracker_std"].to_numpy(float) * 1e3
    out["visible"] = vis.astype(int)
    for c in df.columns:
        if _TEMP.match(str(c)):
            out[c] = df[c].to_numpy(float)
    for c in extra_columns:
        out[c] = df[c].to_numpy()
    head = [f"# {MAGIC}"] + ([f"# robot: {robot}"] if robot else []) + [
        "# units: x/y/z/std mm (tracker frame); temperatures degC; joints rad"]
    text = "\n".join(head) + "\n" + out.to_csv(index=False, float_format="%.10g",
                                              lineterminator="\n")
    if path is not None:
        with open(path, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
    return text


def sniff_drift_table(path) -> bool:
    """True when the header names a time column, ``x_mm``/``x_m`` and no IPA / stream columns."""
    head = peek(path, what="drift table")
    cols = [c.strip() for c in head.header.split(",")]
    if MAGIC in " ".join(head.comments):
        return True
    return (("timestamp" in cols or "t_s" in cols) and ("x_mm" in cols or "x_m" in cols)
            and "pose" in cols)


def describe_drift(df: pd.DataFrame) -> str:
    """One line: poses, measurements, span, temperatures."""
    n_p = int(pd.unique(df["pose"]).size)
    span = (df["t"].max() - df["t"].min()) / 60.0
    T = df["temperature_c"].to_numpy(float)
    temp = (f", {np.nanmin(T):.1f}–{np.nanmax(T):.1f} °C" if np.isfinite(T).any() else
            ", no temperature")
    return (f"{n_p} reference pose(s), {len(df)} measurements over {span:.0f} min"
            f"{temp}, {int((~df['visible']).sum())} drop-out(s)")
