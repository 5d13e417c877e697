"""Generic robot logs for the payload step: a joint log (time, positions, torques or motor
currents), a wrist F/T log (time, forces, torques, plus joint readings or a flange pose per
row) and a drive table (torque constants, gear ratios).

Any delimited text table with a header row (``,`` ``;`` or tab; ``#`` comment lines first) whose
columns are named as below (case-insensitive; joints by the model's joint name or by number
``1 … n``; a unit after ``_``, in ``[]`` or ``()``: ``q1_deg``, ``q1 [deg]``):

============  ================================================  ===============================
time          ``t``, ``time``, ``timestamp`` (``_s``, ``_ms``)   s (default), ms
positions     ``q<i>``, ``q_<i>``, ``<joint>``                 rad (default), deg
torques       ``tau<i>``, ``tau_<i>``, ``tau_<joint>``, ``torque<i>``   N·m (default), kN·m
currents      ``cur<i>``, ``i<i>``, ``current<i>``, ``cur_<joint>``     A (default), mA
forces        ``fx fy fz`` (``force_x`` …)                     N (default)
torques (F/T) ``tx ty tz`` (``mx my mz``, ``torque_x`` …)       N·m (default), N·mm
flange pose   ``x y z`` and ``qx qy qz qw`` or ``rx ry rz``    m / mm; quaternion or UR
              (rotation vector, rad)                           rotation vector
pose          ``pose`` (optional): rows of one static pose
============  ================================================  ===============================

Velocity columns (``dq``, ``qd``) are ignored: the identification differentiates filtered
positions. Everything returned is SI. Angle columns are checked against their unit
(:func:`calibkit.io.units.check_angles`).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io.generic import load_table
from calibkit.io.units import ANGLE_UNITS, check_angles

__all__ = ["read_joint_log_csv", "read_ft_log", "read_drives", "sniff_joint_log",
           "sniff_ft_log", "sniff_drives"]

_UNIT = re.compile(r"^(?P<base>.*?)(?:\s*[\[(](?P<u1>[^\])]+)[\])]|_(?P<u2>deg|rad|mrad|s|ms|"
                   r"n|nm|knm|nmm|a|ma|m|mm))?$", re.IGNORECASE)
_TIME = ("t", "time", "timestamp")
_SCALE = {"s": 1.0, "ms": 1e-3, "n": 1.0, "nm": 1.0, "knm": 1e3, "nmm": 1e-3, "a": 1.0,
          "ma": 1e-3, "n·m": 1.0, "n m": 1.0}


def _split(col: str) -> tuple[str, str | None]:
    m = _UNIT.match(col.strip())
    base = m.group("base").strip().lower()
    unit = (m.group("u1") or m.group("u2") or None)
    return base, (unit.strip().lower() if unit else None)


def _columns(df: pd.DataFrame) -> dict:
    """base name -> (column, unit)."""
    out = {}
    for c in df.columns:
        base, unit = _split(str(c))
        out.setdefault(base, (c, unit))
    return out


def _find(cols: dict, keys) -> tuple | None:
    for k in keys:
        if k in cols:
            return cols[k]
    return None


def _joint_keys(prefixes, j: int, name: str) -> list:
    out = []
    for p in prefixes:
        out += [f"{p}{j + 1}", f"{p}_{j + 1}", f"{p}_{name.lower()}"]
    return out


def _numeric(df: pd.DataFrame, col: str, where: str) -> np.ndarray:
    v = pd.to_numeric(df[col], errors="coerce")
    bad = v.isna().to_numpy()
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raw = df[col].iloc[r]
        what = "is missing" if pd.isna(raw) else f"is {raw!r}, not a number"
        raise DataError(f"Column {col!r} {what}.", where=f"{where}, data row {r + 1}, column {col}",
                        fix="Repair or remove the row.")
    x = v.to_numpy(float)
    if not np.all(np.isfinite(x)):
        r = int(np.flatnonzero(~np.isfinite(x))[0])
        raise DataError(f"Column {col!r} is not finite.", where=f"{where}, data row {r + 1}",
                        fix="Repair or remove the row.")
    return x


def _scale(unit: str | None, default: str, col: str, where: str, table=_SCALE) -> float:
    u = (unit or default).replace(" ", "").replace("·", "")
    if u not in table:
        raise DataError(f"Unknown unit {unit!r} in column {col!r}.", where=where,
                        fix=f"Use one of {', '.join(sorted(table))}.")
    return table[u]


def _time(df, cols, where) -> np.ndarray:
    hit = _find(cols, _TIME)
    if hit is None:
        raise DataError("The log has no time column (t, time or timestamp).", where=where,
                        fix="Add the time of each row in seconds.")
    t = _numeric(df, hit[0], where) * _scale(hit[1], "s", hit[0], where)
    if np.any(np.diff(t) <= 0):
        r = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 2
        raise DataError("The time stamps do not increase.", where=f"{where}, data row {r}",
                        fix="Sort the log by time and remove repeated rows.")
    return t


def _names(cols, joint_names) -> list:
    """The model's joint names, or ``joint_1 …`` for as many as the log has q1 … columns."""
    if joint_names is not None:
        return list(joint_names)
    n = 0
    while _find(cols, [f"q{n + 1}", f"q_{n + 1}"]) is not None:
        n += 1
    return [f"joint_{j + 1}" for j in range(n)]


def _angles(df, cols, joint_names, where, warnings, required=True):
    if not joint_names:
        if required:
            raise DataError("The log has no joint position columns (q1 … qn).", where=where,
                            fix="Name the joint columns q1 … qn (add _deg for degrees).")
        return None
    out = []
    for j, name in enumerate(joint_names):
        hit = _find(cols, [name.lower(), *_joint_keys(("q",), j, name)])
        if hit is None:
            if not required:
                return None
            raise DataError(f"The log has no position column for joint {name} (q{j + 1}, "
                            f"q_{j + 1} or {name}).", where=where,
                            fix="Name the joint columns q1 … qn (add _deg for degrees).")
        col, unit = hit
        unit = unit or "rad"
        if unit not in ANGLE_UNITS:
            raise DataError(f"Unknown angle unit {unit!r} in column {col!r}.", where=where,
                            fix="Use rad or deg.")
        x = _numeric(df, col, where)
        check_angles(x, unit, col, where, warnings)
        out.append(x * ANGLE_UNITS[unit])
    return np.column_stack(out)


def _table(path, what):
    tab = load_table(path, what=what)
    tab.df.columns = [str(c).strip() for c in tab.df.columns]
    return tab


def _header_names(path) -> list:
    try:
        tab = load_table(path, what="log")
    except DataError:
        return []
    return [_split(str(c))[0] for c in tab.df.columns]


def sniff_joint_log(path) -> bool:
    """A header with a time column, q1 / q_1 and tau1 / cur1 (or tau_/cur_) columns."""
    names = set(_header_names(path))
    has_t = bool(names & set(_TIME))
    has_q = any(re.fullmatch(r"q_?1", n) for n in names) or any(
        n.startswith(("tau_", "cur_")) for n in names)
    has_tau = any(re.fullmatch(r"(tau|torque|cur|current|i)_?1", n) or n.startswith(
        ("tau_", "cur_")) for n in names)
    return has_t and has_q and has_tau


def sniff_ft_log(path) -> bool:
    """A header with fx fy fz and tx ty tz (or mx my mz) columns."""
    names = set(_header_names(path))
    return {"fx", "fy", "fz"} <= names and ({"tx", "ty", "tz"} <= names
                                            or {"mx", "my", "mz"} <= names)


def sniff_drives(path) -> bool:
    """A header with a joint column and a torque-constant column."""
    names = _header_names(path)
    return "joint" in names and any("torque_constant" in n for n in names)


def read_joint_log_csv(path, joint_names) -> pd.DataFrame:
    """Read a generic joint log (see the module table) as a joint log in SI.

    Parameters
    ----------
    path : path-like
    joint_names : list of str or None
        The model's joints, in the controller's order (None: ``joint_1 …`` for the q1 …
        columns found).

    Returns
    -------
    pandas.DataFrame
        ``t`` (s), one column per joint (rad), ``tau_<joint>`` (N·m) or ``cur_<joint>`` (A);
        ``attrs``: ``joint_names``, ``sample_rate_hz``, ``source``, ``warnings``.

    Raises
    ------
    DataError
        No time, position, torque or current column for a joint; text in a number; a
        missing value; degrees declared as radians; time not increasing; < 3 rows.
    """
    where = str(path)
    tab = _table(path, "joint log")
    df, cols, warnings = tab.df, _columns(tab.df), list(tab.warnings)
    if len(df) < 3:
        raise DataError(f"The joint log has only {len(df)} rows.", where=where,
                        fix="Log the whole run.")
    t = _time(df, cols, where)
    joint_names = _names(cols, joint_names)
    q = _angles(df, cols, joint_names, where, warnings)
    out = pd.DataFrame({"t": t})
    for j, name in enumerate(joint_names):
        out[name] = q[:, j]
    kinds = {"tau_": ("tau", "torque"), "cur_": ("cur", "current", "i")}
    prefix = None
    for p, keys in kinds.items():
        if all(_find(cols, _joint_keys(keys, j, n)) for j, n in enumerate(joint_names)):
            prefix = p
            break
    if prefix is None:
        raise DataError("The joint log has no torque (tau1 …) or motor current (cur1 …) column "
                        "for every joint.", where=where,
                        fix="Log one torque (N·m) or current (A) column per joint.")
    for j, name in enumerate(joint_names):
        col, unit = _find(cols, _joint_keys(kinds[prefix], j, name))
        out[prefix + name] = _numeric(df, col, where) * _scale(
            unit, "nm" if prefix == "tau_" else "a", col, where)
    out.attrs.update({"kind": "joint log", "joint_names": list(joint_names), "source": where,
                      "sample_rate_hz": float(1.0 / np.median(np.diff(t))),
                      "warnings": warnings, "format": "generic"})
    return out


def _rotvec_or_quat(df, cols, where) -> np.ndarray | None:
    from scipy.spatial.transform import Rotation

    if all(k in cols for k in ("qx", "qy", "qz", "qw")):
        quat = np.column_stack([_numeric(df, cols[k][0], where) for k in ("qx", "qy", "qz", "qw")])
        norm = np.linalg.norm(quat, axis=1)
        if np.any(np.abs(norm - 1) > 1e-3):
            r = int(np.flatnonzero(np.abs(norm - 1) > 1e-3)[0])
            raise DataError("A flange quaternion is not unit length.",
                            where=f"{where}, data row {r + 1}", fix="Give qx qy qz qw (x y z w).")
        return Rotation.from_quat(quat).as_matrix()
    if all(k in cols for k in ("rx", "ry", "rz")):
        rv = np.column_stack([_numeric(df, cols[k][0], where) for k in ("rx", "ry", "rz")])
        unit = cols["rx"][1] or "rad"
        return Rotation.from_rotvec(rv * ANGLE_UNITS.get(unit, 1.0)).as_matrix()
    return None


def read_ft_log(path, joint_names) -> pd.DataFrame:
    """Read a wrist F/T log (see the module table): samples in the sensor frame, SI.

    Returns
    -------
    pandas.DataFrame
        ``t`` (s), the joints (rad) when logged, ``fx fy fz`` (N), ``tx ty tz`` (N·m),
        ``pose`` when given; ``attrs['rotations']`` (N, 3, 3) flange orientations in the base
        frame when the log gives a flange pose instead of joint readings.

    Raises
    ------
    DataError
        Missing force or torque columns, neither joint readings nor a flange orientation,
        text in a number, a missing value.
    """
    where = str(path)
    tab = _table(path, "F/T log")
    df, cols, warnings = tab.df, _columns(tab.df), list(tab.warnings)
    out = pd.DataFrame({"t": _time(df, cols, where)})
    joint_names = _names(cols, joint_names)
    q = _angles(df, cols, joint_names, where, warnings, required=False)
    rot = None
    if q is None:
        rot = _rotvec_or_quat(df, cols, where)
        if rot is None:
            raise DataError("The F/T log has neither joint readings (q1 …) nor a flange "
                            "orientation (qx qy qz qw or rx ry rz) per row.", where=where,
                            fix="Log the joint readings with each F/T sample.")
    else:
        for j, name in enumerate(joint_names):
            out[name] = q[:, j]
    for ax in ("x", "y", "z"):
        hit = _find(cols, [f"f{ax}", f"force_{ax}"])
        if hit is None:
            raise DataError(f"The F/T log has no force column f{ax}.", where=where,
                            fix="Name the columns fx fy fz tx ty tz (N, N·m).")
        out["f" + ax] = _numeric(df, hit[0], where) * _scale(hit[1], "n", hit[0], where)
    for ax in ("x", "y", "z"):
        hit = _find(cols, [f"t{ax}", f"m{ax}", f"torque_{ax}"])
        if hit is None:
            raise DataError(f"The F/T log has no torque column t{ax}.", where=where,
                            fix="Name the columns fx fy fz tx ty tz (N, N·m).")
        out["t" + ax] = _numeric(df, hit[0], where) * _scale(hit[1], "nm", hit[0], where)
    if "pose" in cols:
        out["pose"] = _numeric(df, cols["pose"][0], where).astype(int)
    out.attrs.update({"kind": "ft samples", "joint_names": list(joint_names), "source": where,
                      "frame": "sensor", "warnings": warnings, "format": "generic"})
    if rot is not None:
        out.attrs["rotations"] = rot
    return out


def read_drives(path, joint_names) -> dict:
    """Read a drive table: joint-side torque constants, N·m per A, one per joint.

    Columns ``joint`` (the joint's name or number 1 … n) and either
    ``torque_constant_Nm_per_A`` (at the joint: motor constant × gear ratio) or
    ``motor_torque_constant_Nm_per_A`` and ``gear_ratio``; optionally ``source`` (where the
    values come from: data sheet, identification).

    Returns
    -------
    dict
        joint name -> N·m/A (at the joint), plus ``"source"`` (text).
    """
    where = str(path)
    tab = _table(path, "drive table")
    df = tab.df
    cols = {str(c).strip().lower(): c for c in df.columns}
    if "joint" not in cols:
        raise DataError("The drive table has no 'joint' column.", where=where,
                        fix="Columns: joint, torque_constant_Nm_per_A.")
    if "torque_constant_nm_per_a" in cols:
        kt = _numeric(df, cols["torque_constant_nm_per_a"], where)
    elif "motor_torque_constant_nm_per_a" in cols and "gear_ratio" in cols:
        kt = (_numeric(df, cols["motor_torque_constant_nm_per_a"], where)
              * _numeric(df, cols["gear_ratio"], where))
    else:
        raise DataError("The drive table has no torque_constant_Nm_per_A column (nor "
                        "motor_torque_constant_Nm_per_A and gear_ratio).", where=where,
                        fix="Give the joint-side torque constant of each drive.")
    out = {}
    names_l = [n.lower() for n in joint_names]
    for r, (j, k) in enumerate(zip(df[cols["joint"]].astype(str).str.strip(), kt)):
        if j.lower() in names_l:
            name = joint_names[names_l.index(j.lower())]
        elif j.isdigit() and 1 <= int(j) <= len(joint_names):
            name = joint_names[int(j) - 1]
        else:
            raise DataError(f"Unknown joint {j!r} in the drive table.",
                            where=f"{where}, data row {r + 1}",
                            fix=f"Use a joint name ({', '.join(joint_names)}) or 1 … "
                                f"{len(joint_names)}.")
        if not 0 < k < 1e4:  # joint side: a few to a few hundred N·m/A
            raise DataError(f"Torque constant {k:.6g} N·m/A of joint {name} is not a drive's.",
                            where=f"{where}, data row {r + 1}",
                            fix="give the joint's torque constant in N·m/A (> 0) in the file.")
        out[name] = float(k)
    miss = [n for n in joint_names if n not in out]
    if miss:
        raise DataError(f"The drive table has no torque constant for {', '.join(miss)}.",
                        where=where, fix="Give one row per joint.")
    src = cols.get("source")
    out["source"] = (str(df[src].iloc[0]) if src is not None else f"drive table {Path(path).name}")
    return out

