"""Joint logs: the calibkit joint-log CSV, readers, merging and motor currents.

A joint log is a table of time ``t`` (s), every joint position (columns named after
``model.joint_names``, rad / m) and every joint torque ``tau_<joint>`` (N·m) or motor current
``cur_<joint>`` (A, converted with torque constants by :func:`torques_from_currents`); the
attributes carry the joint names and the drives' torque limits. :func:`joint_log_to_csv` /
:func:`read_joint_log` write and read it (header lines starting with
:data:`JOINT_LOG_MAGIC`), :func:`store_joint_log` puts it in the cell, :func:`merge_joint_logs`
pairs separately recorded positions and torques; ``_log_arrays`` checks a log and returns its
arrays for the fit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError

JOINT_LOG_MAGIC = "# calibkit joint log v1"


def joint_log_csv(df: pd.DataFrame) -> str:
    """The text of :func:`joint_log_to_csv` (header lines, then the table)."""
    a = df.attrs
    joints = list(a.get("joint_names") or [])
    if not joints:
        raise DataError("The joint log has no joint_names in its attrs.", where="joint log",
                        fix="Use the DataFrame of JointTorqueSensor.record or read_joint_log.")
    header = [JOINT_LOG_MAGIC, f"# robot: {a.get('robot', '')}", f"# joints: {','.join(joints)}"]
    if a.get("sample_rate_hz"):
        header.append(f"# sample_rate_hz: {float(a['sample_rate_hz']):.10g}")
    for key in ("torque_limits", "torque_constants"):
        if isinstance(a.get(key), dict):
            header.append(f"# {key}: " + ",".join(f"{float(a[key][j]):.10g}" for j in joints))
    header.append("# units: t s; joints rad (revolute) / m (prismatic); tau_* N m (N); cur_* A")
    body = df.to_csv(index=False, float_format="%.10g", lineterminator="\n")
    return "\n".join(header) + "\n" + body


def joint_log_to_csv(df: pd.DataFrame, path) -> Path:
    """Write a joint log (time, joint readings, torques or currents) as calibkit's CSV.

    The header lines are ``# calibkit joint log v1``, ``# robot: …``, ``# joints: a,b,…``,
    ``# sample_rate_hz: …``, optionally ``# torque_limits: …`` and ``# torque_constants: …``
    (one value per joint), then the table (``%.10g``). Written atomically.
    """
    from calibkit.cell import atomic_write_bytes

    path = Path(path)
    atomic_write_bytes(path, joint_log_csv(df).encode("utf-8"))
    return path


def store_joint_log(cell, stem: str, df: pd.DataFrame) -> str:
    """Store a joint log in the cell's ``raw/`` as received (CSV); returns its raw name.

    The name is ``<stem>_<first 10 hex of its sha256>.csv``, so a different run never
    collides with a stored one (raw data is never overwritten).
    """
    from calibkit.cell import sha256_bytes

    blob = joint_log_csv(df).encode("utf-8")
    name = f"{stem}_{sha256_bytes(blob)[:10]}.csv"
    cell.store_raw(name, blob, source=f"joint log ({df.attrs.get('robot', '')})")
    return name


def read_joint_log(path) -> pd.DataFrame:
    """Read a joint log written by :func:`joint_log_to_csv` (or by a controller export
    converted to it).

    Returns
    -------
    pandas.DataFrame
        Columns ``t``, joints, ``tau_<joint>`` or ``cur_<joint>``; header values in ``attrs``.

    Raises
    ------
    DataError
        Missing file, wrong format, non-numeric or missing values (with the row).
    """
    path = Path(path)
    where = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError("Joint log not found.", where=where, fix="Check the path.") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"Cannot read the joint log ({e}).", where=where,
                        fix="Export the log as UTF-8 CSV.") from None
    lines = text.splitlines()
    if not lines or lines[0].strip() != JOINT_LOG_MAGIC:
        raise DataError("Not a calibkit joint log (first line is not "
                        f"{JOINT_LOG_MAGIC!r}).", where=f"{where}, line 1",
                        fix="Convert the controller's trace with joint_log_to_csv.")
    attrs: dict = {"kind": "joint log"}
    k = 0
    while k < len(lines) and lines[k].startswith("#"):
        key, _, value = lines[k][1:].partition(":")
        attrs[key.strip()] = value.strip()
        k += 1
    joints = [j for j in attrs.get("joints", "").split(",") if j]
    if not joints:
        raise DataError("The joint log header has no '# joints:' line.", where=where,
                        fix="Add '# joints: name1,name2,...'.")
    import io

    try:
        df = pd.read_csv(io.StringIO("\n".join(lines[k:])))
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise DataError(f"The joint log table is malformed ({e}).", where=where,
                        fix="Check the CSV rows.") from None
    for c in df.columns:
        if not pd.api.types.is_numeric_dtype(df[c]):
            bad = pd.to_numeric(df[c], errors="coerce").isna() & df[c].notna()
            r = int(np.flatnonzero(bad.to_numpy())[0]) if bad.any() else 0
            raise DataError(f"Column {c!r} is not numeric.", where=f"{where}, data row {r + 1}",
                            fix="Remove text from the numeric columns.")
    out_attrs = {"kind": "joint log", "robot": attrs.get("robot", ""), "joint_names": joints,
                 "source": where}
    try:
        if "sample_rate_hz" in attrs:
            out_attrs["sample_rate_hz"] = float(attrs["sample_rate_hz"])
        for key in ("torque_limits", "torque_constants"):
            if key in attrs:
                vals = [float(v) for v in attrs[key].split(",")]
                if len(vals) != len(joints):
                    raise ValueError(f"{key} has {len(vals)} values for {len(joints)} joints")
                out_attrs[key] = dict(zip(joints, vals))
    except ValueError as e:
        raise DataError(f"Bad header value ({e}).", where=where, fix="Fix the header.") from None
    df.attrs.update(out_attrs)
    return df


def merge_joint_logs(positions: pd.DataFrame, torques: pd.DataFrame) -> pd.DataFrame:
    """One log from a position trace and a torque (current) trace of the same run.

    Both must be sampled at the same instants (same rate, same time stamps): the
    identification differentiates positions and regresses torques sample by sample.

    Raises
    ------
    DataError
        Different sample rates, lengths or time stamps.
    """
    for df, what in ((positions, "position"), (torques, "torque")):
        if "t" not in df.columns or len(df) < 3:
            raise DataError(f"The {what} log has no 't' column or fewer than 3 samples.",
                            where=f"{what} log", fix="Export time stamps with the trace.")
    tp, tt = positions["t"].to_numpy(float), torques["t"].to_numpy(float)
    fp, ft = 1.0 / np.median(np.diff(tp)), 1.0 / np.median(np.diff(tt))
    if abs(fp - ft) > 1e-3 * max(fp, ft):
        raise DataError(f"The position log is sampled at {fp:.4g} Hz and the torque log at "
                        f"{ft:.4g} Hz.", where="merge_joint_logs",
                        fix="Record both channels in one trace at the same rate (e.g. the "
                            "controller's 500 Hz / 250 Hz interpolation cycle).")
    if len(tp) != len(tt) or np.max(np.abs(tp - tt)) > 0.01 / fp:
        i = int(np.argmax(np.abs(tp[:min(len(tp), len(tt))] - tt[:min(len(tp), len(tt))])))
        raise DataError(f"The position and torque logs have different time stamps "
                        f"({len(tp)} vs {len(tt)} samples).", where=f"sample {i}",
                        fix="Export both channels from the same trace.")
    out = positions.copy()
    for c in torques.columns:
        if c != "t":
            out[c] = torques[c].to_numpy()
    out.attrs = {**torques.attrs, **positions.attrs}
    return out


def torques_from_currents(df: pd.DataFrame, torque_constants=None) -> pd.DataFrame:
    """Convert ``cur_<joint>`` (A) columns to ``tau_<joint>`` (N·m) with the joint-side torque
    constants (motor constant × gear ratio), N·m/A, from the argument or ``df.attrs``."""
    joints = list(df.attrs.get("joint_names") or [])
    kt = torque_constants if torque_constants is not None else df.attrs.get("torque_constants")
    if kt is None:
        raise DataError("The log holds motor currents but no torque constants are known.",
                        where="torques_from_currents",
                        fix="Pass torque_constants (N·m per A at the joint, one per joint).")
    if not isinstance(kt, dict):
        kt = dict(zip(joints, np.asarray(kt, float).ravel()))
    out = df.copy()
    for j in joints:
        if f"cur_{j}" in out.columns:
            if j not in kt or not np.isfinite(kt[j]) or kt[j] <= 0:
                raise DataError(f"No positive torque constant for joint {j}.",
                                where="torque_constants", fix="Give one per joint.")
            out[f"tau_{j}"] = out.pop(f"cur_{j}").to_numpy(float) * float(kt[j])
    out.attrs = dict(df.attrs)
    return out


def _log_arrays(df, joint_names, torque_constants, where):
    """t (N,), q (N, n), tau (N, n), torque limits (n,) or None from a joint log."""
    if isinstance(df, (tuple, list)) and len(df) == 2:
        df = merge_joint_logs(*df)
    if not isinstance(df, pd.DataFrame):
        raise DataError(f"Expected a joint log DataFrame, got {type(df).__name__}.", where=where,
                        fix="Pass the DataFrame from read_joint_log or JointTorqueSensor.record.")
    if any(f"cur_{j}" in df.columns for j in joint_names):
        df = torques_from_currents(df, torque_constants)
    missing = [c for c in ["t", *joint_names, *(f"tau_{j}" for j in joint_names)]
               if c not in df.columns]
    if missing:
        raise DataError(f"The joint log lacks column(s) {missing}.", where=where,
                        fix="Log time, every joint position and every joint torque (or "
                            "current); columns are named after model.joint_names.")
    if len(df) < 50:
        raise DataError(f"The joint log has only {len(df)} samples.", where=where,
                        fix="Record the whole excitation trajectory.")
    t = df["t"].to_numpy(float)
    q = df[list(joint_names)].to_numpy(float)
    tau = df[[f"tau_{j}" for j in joint_names]].to_numpy(float)
    for name, arr in (("t", t[:, None]), ("joint positions", q), ("torques", tau)):
        bad = ~np.isfinite(arr)
        if bad.any():
            r = int(np.flatnonzero(bad.any(axis=1))[0])
            raise DataError(f"The joint log has a missing or non-finite value in the {name}.",
                            where=f"{where}, row {r}", fix="Remove or repair the row.")
    dt = np.diff(t)
    if np.any(dt <= 0):
        r = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise DataError("The joint log's time stamps do not increase.", where=f"{where}, row {r}",
                        fix="Sort the log by time and remove duplicated samples.")
    lim = df.attrs.get("torque_limits")
    limits = (np.array([float(lim[j]) for j in joint_names]) if isinstance(lim, dict)
              and all(j in lim for j in joint_names) else None)
    return t, q, tau, limits
