"""Paired files: a robot joint log and a separate instrument export, matched pose by pose.

Controllers and measuring software usually write two files: the robot's joint log (UR RTDE
recorder, a KUKA/ABB log, a ROS bag exported to CSV) and the instrument's export (laser
tracker software, motion capture). :func:`read_joint_log` and :func:`read_instrument_points`
read one each; :func:`pair` matches them into one :class:`~calibkit.core.measurements.
MeasurementSet`. The rule (``docs/formats/03_collect.md#paired``):

1. **Pose index.** When both files have a pose column (``pose``, ``pose_id``, ``index``,
   ``point``, ``target``; a point name like ``P007`` gives pose 7), rows are matched by it.
   A joint-log pose the instrument has no row for is kept with NaN points (a drop-out: cleaning
   excludes it with a reason); instrument rows with no joint-log pose are listed in
   ``meta["warnings"]``.
2. **Timestamps** (otherwise; columns ``timestamp``, ``time``, ``t``, seconds on a shared,
   synchronised clock). A joint log with one row per pose (median step ≥ 0.25 s): each row takes
   the instrument sample nearest in time, within ``max_dt`` (0.5 s; none within: a drop-out).
   A streamed joint log (median step < 0.25 s): the robot's static plateaus
   (:func:`calibkit.io.static_plateaus`) are the poses and the instrument samples inside each
   plateau are averaged (:func:`calibkit.io.pair_plateaus`).

Units: joints rad unless the column name ends in ``_deg`` / ``[deg]`` or a ``# units: deg``
header line says so; instrument coordinates need a declared unit (``x_mm`` / ``X [mm]`` / ``#
units: mm``). SI inside.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io.generic import load_table, peek
from calibkit.io.units import angle_factor, check_angles, check_lengths, length_factor
from calibkit.core.measurements import MeasurementSet

__all__ = ["read_joint_log", "read_instrument_points", "pair", "read_paired",
           "sniff_joint_log", "sniff_instrument", "STREAM_DT_S", "MAX_DT_S"]

#: A joint log whose median time step is below this is a stream (plateaus are the poses), s.
STREAM_DT_S = 0.25
#: Largest time between a joint-log row and its instrument sample, s.
MAX_DT_S = 0.5

_POSE = ("pose", "pose_id", "index", "point", "point name", "point_name", "target", "name", "id")
_TIME = ("timestamp", "time", "t", "time_s", "t_s")
_UNIT_RE = re.compile(r"^(?P<base>.*?)\s*(?:[\[(](?P<u1>[a-zµ]+)[\])]|_(?P<u2>mm|m|um|µm|deg|rad))$",
                      re.IGNORECASE)


def _split_unit(col: str) -> tuple[str, str | None]:
    m = _UNIT_RE.match(col.strip())
    if m and m.group("base"):
        return m.group("base").strip().lower(), (m.group("u1") or m.group("u2")).lower()
    return col.strip().lower(), None


def _header_unit(comments) -> str | None:
    for c in comments:
        k, _, v = c.partition(":")
        if k.strip().lower() in ("units", "unit", "length_units", "joint_units"):
            return v.strip().split()[0].lower() if v.strip() else None
    return None


def _find(cols, names) -> str | None:
    low = {c.strip().lower(): c for c in cols}
    for n in names:
        if n in low:
            return low[n]
    return None


def _pose_index(values, where: str, col: str) -> np.ndarray:
    out = []
    for k, v in enumerate(values):
        try:
            f = float(v)
            if f == int(f) and f >= 0:
                out.append(int(f))
                continue
        except (TypeError, ValueError):
            pass
        m = re.search(r"(\d+)\s*$", str(v).strip())
        if not m:
            raise DataError(f"Pose label {v!r} has no pose number.", where=f"{where}, row {k}, "
                            f"column {col!r}", fix="label the poses 0, 1, ... or P000, P001, ...")
        out.append(int(m.group(1)))
    idx = np.asarray(out, int)
    dup = pd.Series(idx).duplicated()
    if dup.any():
        k = int(np.flatnonzero(dup)[0])
        raise DataError(f"Pose {idx[k]} appears twice.", where=f"{where}, row {k}, column {col!r}",
                        fix="keep one row per pose (or average the samples) in the export.")
    return idx


def _numeric(df, col, where) -> np.ndarray:
    v = pd.to_numeric(df[col], errors="coerce").to_numpy(float)
    bad = np.flatnonzero(np.isnan(v) & df[col].notna().to_numpy()
                         & (df[col].astype(str).str.strip() != ""))
    if bad.size:
        raise DataError(f"Text {str(df[col].iloc[bad[0]])!r} in a number column.",
                        where=f"{where}, row {bad[0]}, column {col!r}",
                        fix="export numbers only (decimal point or comma, no units in cells).")
    return v


def _time(df, col, where) -> np.ndarray:
    v = pd.to_numeric(df[col], errors="coerce")
    if v.isna().any():  # ISO date-times
        try:
            ts = pd.to_datetime(df[col], utc=True)
        except (ValueError, TypeError):
            k = int(np.flatnonzero(v.isna().to_numpy())[0])
            raise DataError(f"Time stamp {df[col].iloc[k]!r} is neither seconds nor a date-time.",
                            where=f"{where}, row {k}, column {col!r}",
                            fix=("give time stamps in seconds or as ISO date-times "
                                 "(2025-01-31T10:00:00.5).")) from None
        v = (ts - ts.iloc[0]).dt.total_seconds() + ts.iloc[0].timestamp()
    t = v.to_numpy(float)
    if len(t) > 1 and np.any(np.diff(t) < 0):
        k = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
        raise DataError("Time stamps go backwards.", where=f"{where}, row {k}, column {col!r}",
                        fix="export the log in time order.")
    return t


def _table(path):
    t = load_table(path, comment="#", what="paired measurement file")
    if len(t.df) < 1:
        raise DataError("The file has a header but no rows.", where=str(t.path),
                        fix=("export the file again with its rows (the export stopped after the "
                             "header?)."))
    return t


def read_joint_log(path, joint_names=None) -> dict:
    """Read a robot joint log (one row per pose, or a stream).

    Columns: a pose column and/or a time column (see module doc), and the joints: the model's
    joint names, or UR RTDE's ``actual_q_0`` … ``actual_q_<n-1>``, or (without ``joint_names``)
    every other numeric column, in file order. Separator ``,`` ``;`` tab or space.

    Parameters
    ----------
    path : path-like
    joint_names : list of str, optional
        The model's joints (n), in model order.

    Returns
    -------
    dict
        ``q`` (N, n) rad / m, ``pose`` (N,) int or None, ``t`` (N,) s or None,
        ``joint_names``, ``columns`` (joint -> file column), ``unit``.

    Raises
    ------
    DataError
        No pose or time column, missing joint columns, text in numbers, implausible units.
    """
    t = _table(path)
    df, where = t.df, str(t.path)
    cols = list(df.columns)
    pose_col, time_col = _find(cols, _POSE), _find(cols, _TIME)
    if pose_col is None and time_col is None:
        raise DataError("The joint log has no pose column and no time column.", where=where,
                        fix="export the pose index (column `pose`) or the time stamps (column "
                            "`timestamp`, s) with the joints (docs/formats/03_collect.md#paired).")
    rest = [c for c in cols if c not in (pose_col, time_col)]
    rtde = sorted((c for c in rest if re.fullmatch(r"actual_q_\d+", c.strip())),
                  key=lambda c: int(c.rsplit("_", 1)[1]))
    by_base = {_split_unit(c)[0]: c for c in rest}
    if joint_names is not None:
        jn = list(joint_names)
        if all(j.lower() in by_base for j in jn):
            jcols = [by_base[j.lower()] for j in jn]
        elif len(rtde) == len(jn):
            jcols = rtde
        else:
            miss = [j for j in jn if j.lower() not in by_base]
            raise DataError(f"Joint column(s) {', '.join(miss)} not in the joint log.",
                            where=f"{where}, header", fix=f"name the columns {', '.join(jn)} "
                            f"(or actual_q_0 … actual_q_{len(jn) - 1}); the file has "
                            f"{', '.join(cols)}.")
    else:
        jcols = rtde or [c for c in rest if pd.to_numeric(df[c], errors="coerce").notna().any()]
        jn = [_split_unit(c)[0] for c in jcols]
    if not jcols:
        raise DataError("The joint log has no joint columns.", where=f"{where}, header",
                        fix=("name the joint columns in the header "
                             "(docs/formats/03_collect.md#joint_log)."))
    units = {_split_unit(c)[1] for c in jcols} - {None}
    unit = units.pop() if len(units) == 1 else (_header_unit(t.comments) or "rad")
    fac = angle_factor(unit, where=where)
    q = np.column_stack([_numeric(df, c, where) for c in jcols])
    warns = []
    for c, col in zip(jcols, q.T):
        check_angles(col, unit, c, where, warns)
    pose = _pose_index(df[pose_col], where, pose_col) if pose_col else None
    tt = _time(df, time_col, where) if time_col else None
    return {"q": q * fac, "pose": pose, "t": tt, "joint_names": jn,
            "columns": dict(zip(jn, jcols)), "unit": unit, "warnings": warns, "where": where}


def read_instrument_points(path) -> dict:
    """Read an instrument export: one 3-D point per row (laser tracker, motion capture).

    Columns: a pose column and/or a time column, ``x, y, z`` with their unit (``x_mm``, ``X
    [mm]`` or a ``# units: mm`` header line), optionally ``std`` / ``sigma`` (same unit) and
    ``visible`` (false on a drop-out).

    Returns
    -------
    dict
        ``points`` (N, 3) m, ``std`` (N,) m or None, ``visible`` (N,) bool, ``pose`` (N,) int or
        None, ``t`` (N,) s or None, ``unit``.

    Raises
    ------
    DataError
        No coordinates, no unit, no pose / time column, text in numbers, implausible units.
    """
    t = _table(path)
    df, where = t.df, str(t.path)
    cols = list(df.columns)
    base = {_split_unit(c)[0]: c for c in cols}
    xyz = [base.get(a) for a in ("x", "y", "z")]
    if None in xyz:
        raise DataError("The instrument export has no x, y, z columns.", where=f"{where}, header",
                        fix="export the point coordinates as columns x, y, z with their unit "
                            "(e.g. x_mm); the file has " + ", ".join(cols) + ".")
    units = {_split_unit(c)[1] for c in xyz} - {None}
    unit = units.pop() if len(units) == 1 else _header_unit(t.comments)
    if unit is None:
        raise DataError("The unit of the coordinates is not declared.", where=f"{where}, header",
                        fix="name the columns x_mm, y_mm, z_mm (or x_m ...) or add a line "
                            "`# units: mm` before the header.")
    fac = length_factor(unit, where=where)
    P = np.column_stack([_numeric(df, c, where) for c in xyz])
    warns = []
    for c, col in zip(xyz, P.T):
        check_lengths(col, unit, c, where, warns)
    std_col = _find(cols, ("std", "sigma", "std_mm", "sigma_mm", "std_m", "rms"))
    std = _numeric(df, std_col, where) * length_factor(_split_unit(std_col)[1] or unit, where) \
        if std_col else None
    vis_col = _find(cols, ("visible", "valid"))
    vis = (df[vis_col].astype(str).str.strip().str.lower().isin(["true", "1", "yes"]).to_numpy()
           if vis_col else np.ones(len(df), bool))
    pose_col = _find(cols, _POSE)
    time_col = _find(cols, _TIME)
    if pose_col is None and time_col is None:
        raise DataError("The instrument export has no pose column and no time column.",
                        where=where, fix="export the point names / pose index or the time stamps "
                        "(docs/formats/03_collect.md#paired).")
    return {"points": P * fac, "std": std, "visible": vis & np.isfinite(P).all(axis=1),
            "pose": _pose_index(df[pose_col], where, pose_col) if pose_col else None,
            "t": _time(df, time_col, where) if time_col else None, "unit": unit,
            "warnings": warns, "where": where}


def pair(joints: dict, inst: dict, max_dt: float = MAX_DT_S) -> MeasurementSet:
    """Match a joint log and an instrument export into one MeasurementSet (module doc rule).

    Parameters
    ----------
    joints : dict
        From :func:`read_joint_log`.
    inst : dict
        From :func:`read_instrument_points`.
    max_dt : float
        Timestamp rule, one row per pose: the largest robot-to-instrument time gap, s.

    Returns
    -------
    MeasurementSet
        ``pose_ids``: the joint log's pose numbers (or its row / plateau numbers);
        ``meta["pairing"]``: ``"pose index"``, ``"timestamp"`` or ``"plateaus"``.
    """
    where = f"{joints['where']} + {inst['where']}"
    P = np.where(inst["visible"][:, None], inst["points"], np.nan)
    std = inst["std"]
    warns = list(joints["warnings"]) + list(inst["warnings"])
    q = joints["q"]
    if joints["pose"] is not None and inst["pose"] is not None:
        how, ids = "pose index", joints["pose"]
        pos = {p: k for k, p in enumerate(inst["pose"])}
        sel = np.array([pos.get(p, -1) for p in ids])
        extra = sorted(set(inst["pose"]) - set(ids))
        if extra:
            warns.append(f"instrument rows for poses not in the joint log: {extra[:10]}")
    elif joints["t"] is not None and inst["t"] is not None:
        tj, ti = joints["t"], inst["t"]
        if len(tj) > 3 and np.median(np.diff(tj)) < STREAM_DT_S:
            from calibkit.io.streams import pair_plateaus, static_plateaus

            plat = static_plateaus(tj, q)
            ok = inst["visible"]
            q, pts, cnt = pair_plateaus(plat, ti[ok], inst["points"][ok])
            ms = MeasurementSet(joints["joint_names"], q, pts, pose_ids=np.arange(len(q)),
                                meta={"pairing": "plateaus", "warnings": warns,
                                      "samples_per_pose": cnt.tolist()})
            return ms
        how, ids = "timestamp", joints["pose"] if joints["pose"] is not None else np.arange(len(tj))
        k = np.clip(np.searchsorted(ti, tj), 1, max(len(ti) - 1, 1))
        cand = np.stack([k - 1, np.minimum(k, len(ti) - 1)])
        best = cand[np.argmin(np.abs(ti[cand] - tj), axis=0), np.arange(len(tj))]
        sel = np.where(np.abs(ti[best] - tj) <= max_dt, best, -1)
        used = sel[sel >= 0]
        if len(set(used.tolist())) < len(used):
            raise DataError("Two robot poses match the same instrument sample.", where=where,
                            fix=f"poses must be more than {max_dt} s apart, or export the pose "
                                "index in both files.")
    else:
        raise DataError("The two files share no pose column and no time column.", where=where,
                        fix="export the pose index in both files, or time stamps in both "
                            "(docs/formats/03_collect.md#paired).")
    pts = np.full((len(q), 3), np.nan)
    pts[sel >= 0] = P[sel[sel >= 0]]
    st = None
    if std is not None:
        st = np.full(len(q), np.nan)
        st[sel >= 0] = std[sel[sel >= 0]]
        st = st[:, None]
    missing = int((sel < 0).sum())
    if missing:
        warns.append(f"{missing} robot pose(s) with no instrument reading (drop-outs)")
    return MeasurementSet(joints["joint_names"], q, pts, point_std=st, pose_ids=np.asarray(ids),
                          meta={"pairing": how, "warnings": warns,
                                "units": {"joints": joints["unit"], "points": inst["unit"]}})


def read_paired(joint_log, instrument, joint_names=None) -> MeasurementSet:
    """:func:`pair` of :func:`read_joint_log` and :func:`read_instrument_points`."""
    ms = pair(read_joint_log(joint_log, joint_names), read_instrument_points(instrument))
    ms.source = f"{Path(joint_log).name} + {Path(instrument).name}"
    return ms


def _names(path) -> list[str]:
    head = peek(path, comment="#")
    return [c.strip().strip('"') for c in re.split(r"[;,\t ]+", head.header.strip()) if c.strip()]


def sniff_joint_log(path) -> bool:
    """A header with a pose or time column and joint columns, but no x, y, z."""
    names = _names(path)
    base = {_split_unit(c)[0] for c in names}
    has_key = bool(base & set(_POSE) or base & set(_TIME))
    return has_key and not {"x", "y", "z"} <= base and "x1" not in base and not any(
        n.startswith(("measurement_", "tracker_")) for n in base) and len(names) >= 3


def sniff_instrument(path) -> bool:
    """A header with x, y, z and a pose or time column, and few other columns."""
    names = _names(path)
    base = {_split_unit(c)[0] for c in names}
    return {"x", "y", "z"} <= base and bool(base & set(_POSE) or base & set(_TIME)) \
        and len(names) <= 9
