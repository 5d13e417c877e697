"""The Universal Robots RTDE recorder's CSV (``record.py`` of the RTDE Python client library).

The recorder writes one header line of field names, vector fields expanded to ``<name>_<i>``
(``actual_q_0 … actual_q_5``), then one row per RTDE package, space-separated by default
(``csv_writer.CSVWriter(delimiter=" ")``); commas are accepted too, and a ``.gz`` file is read
as compressed. The fields calibkit uses (UR's RTDE guide; SI as UR gives them):

=============================  ========  ==================================================
``timestamp``                  s         time since the controller started
``actual_q_i``                 rad       joint positions (encoders)
``actual_current_i``           A         actual joint (motor) currents
``actual_current_as_torque_i``  N·m      the currents as joint torques (PolyScope ≥ 5.23)
``ft_raw_wrench_i``            N, N·m    raw wrist F/T reading in the tool-flange frame, not
                                         compensated for the payload (e-Series, ≥ 5.9)
=============================  ========  ==================================================

Any other recorded field (``target_q``, ``target_moment``, ``joint_temperatures``,
``actual_TCP_force`` …) is kept in the raw table and ignored. ``target_moment`` is the
controller's model torque for the *declared* payload, not a measurement; ``actual_TCP_force``
is compensated for the declared payload (and in the base frame), so neither identifies one.
"""

from __future__ import annotations

import gzip
import io
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError

__all__ = ["read_rtde_csv", "sniff_rtde", "looks_rtde", "rtde_joint_log", "rtde_wrench_log", "RTDE_FIELDS"]

RTDE_FIELDS = {"timestamp": "s", "actual_q": "rad", "actual_current": "A",
               "actual_current_as_torque": "N m", "ft_raw_wrench": "N, N m"}
_FIX = ("Record with the RTDE recorder (record.py) with at least timestamp, actual_q and "
        "actual_current (or actual_current_as_torque) in record_configuration.xml.")


def _text(path: Path, limit: int | None = None) -> str:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="utf-8") as f:
        return f.read() if limit is None else f.read(limit)


def _head(path) -> list[str]:
    """The first line (in a list; empty when the file is unreadable or not UTF-8 text)."""
    try:
        return _text(Path(path), 16384).splitlines()[:1]
    except (OSError, UnicodeDecodeError, EOFError, gzip.BadGzipFile):
        return []


def sniff_rtde(path) -> bool:
    """True when the file's first line is an RTDE recorder header (``timestamp`` and
    ``actual_q_0`` among its names)."""
    head = _head(path)
    names = head[0].replace(",", " ").split() if head else []
    return "timestamp" in names and "actual_q_0" in names


def looks_rtde(path) -> bool:
    """True when the header names look like RTDE fields (``timestamp`` and some ``actual_*`` or
    ``target_*``): the reader then says what is missing instead of another format's reader."""
    head = _head(path)
    names = head[0].replace(",", " ").split() if head else []
    return "timestamp" in names and any(n.startswith(("actual_", "target_")) for n in names)


def read_rtde_csv(path) -> pd.DataFrame:
    """Read an RTDE recorder CSV as it is (field names as columns, UR's units).

    Parameters
    ----------
    path : path-like
        Space- or comma-separated, optionally gzip-compressed (``.gz``).

    Returns
    -------
    pandas.DataFrame
        One column per recorded value; ``attrs``: ``source``, ``sample_rate_hz`` (median of
        the time steps), ``n_joints``, ``format`` = ``"ur_rtde"``.

    Raises
    ------
    DataError
        Missing file, not an RTDE header, no ``timestamp`` / ``actual_q_0``, text in a number,
        a missing value, fewer than 3 rows, time stamps that do not increase.
    """
    path = Path(path)
    where = str(path)
    try:
        text = _text(path)
    except FileNotFoundError:
        raise DataError("RTDE recording not found.", where=where, fix="Check the path.") from None
    except (OSError, UnicodeDecodeError, EOFError) as e:
        raise DataError(f"Cannot read the RTDE recording ({e}).", where=where,
                        fix="Give the recorder's CSV as written (text, or .gz).") from None
    first = text.split("\n", 1)[0]
    sep = "," if "," in first else r"\s+"
    names = first.replace(",", " ").split()
    if "timestamp" not in names or "actual_q_0" not in names:
        raise DataError("Not an RTDE recorder CSV: the header has no 'timestamp' and "
                        "'actual_q_0'.", where=f"{where}, line 1", fix=_FIX)
    try:
        df = pd.read_csv(io.StringIO(text), sep=sep, engine="python" if sep != "," else "c")
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise DataError(f"The RTDE recording is malformed ({e}).", where=where,
                        fix="Check that every row has one value per header name.") from None
    if len(df) < 3:
        raise DataError(f"The RTDE recording has only {len(df)} rows.", where=where,
                        fix="Record the whole run.")
    for c in df.columns:
        if not pd.api.types.is_numeric_dtype(df[c]):
            bad = pd.to_numeric(df[c], errors="coerce").isna() & df[c].notna()
            r = int(np.flatnonzero(bad.to_numpy())[0]) if bad.any() else 0
            raise DataError(f"Column {c!r} holds text {df[c].iloc[r]!r}, not a number.",
                            where=f"{where}, data row {r + 1}, column {c}",
                            fix="Remove the row or re-record.")
    nan = df.isna().any(axis=1).to_numpy()
    if nan.any():
        r = int(np.flatnonzero(nan)[0])
        col = df.columns[df.iloc[r].isna().to_numpy()][0]
        raise DataError("The RTDE recording has a missing value.",
                        where=f"{where}, data row {r + 1}, column {col}",
                        fix="Remove the incomplete row (the recorder was interrupted?).")
    t = df["timestamp"].to_numpy(float)
    dt = np.diff(t)
    if np.any(dt <= 0):
        r = int(np.flatnonzero(dt <= 0)[0]) + 2
        raise DataError("The RTDE time stamps do not increase.", where=f"{where}, data row {r}",
                        fix="Record again with the RTDE client's `record.py --buffered` (no skipped "
                            "or repeated packages).")
    n = 0
    while f"actual_q_{n}" in df.columns:
        n += 1
    df.attrs.update({"source": where, "format": "ur_rtde", "n_joints": n,
                     "sample_rate_hz": float(1.0 / np.median(dt))})
    return df


def _joints(df, joint_names, where):
    n = df.attrs.get("n_joints") or sum(1 for c in df.columns if c.startswith("actual_q_"))
    names = list(joint_names) if joint_names is not None else [f"joint_{i}" for i in range(n)]
    if len(names) != n:
        raise DataError(f"The RTDE recording has {n} joints, the robot model {len(names)}.",
                        where=where, fix="Import the recording into a cell of the same robot.")
    q = df[[f"actual_q_{i}" for i in range(n)]].to_numpy(float)
    if np.abs(q).max() > 2 * np.pi * 2.1:
        raise DataError("actual_q exceeds two turns: these are not radians.", where=where,
                        fix="The RTDE recorder writes radians; check the file.")
    return names, q


def rtde_joint_log(df: pd.DataFrame, joint_names=None) -> pd.DataFrame:
    """The joint log (calibkit convention) of an RTDE recording.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`read_rtde_csv` output.
    joint_names : list of str, optional
        The model's joint names, in the controller's order (default ``joint_0`` …).

    Returns
    -------
    pandas.DataFrame
        ``t`` (s), one column per joint (rad), and ``tau_<joint>`` (N·m, from
        ``actual_current_as_torque``) or ``cur_<joint>`` (A, from ``actual_current``); ``attrs``
        ``joint_names``, ``sample_rate_hz``, ``source``, ``kind`` = ``"joint log"``.
    """
    where = df.attrs.get("source", "RTDE recording")
    names, q = _joints(df, joint_names, where)
    n = len(names)
    if all(f"actual_current_as_torque_{i}" in df.columns for i in range(n)):
        prefix, field = "tau_", "actual_current_as_torque"
    elif all(f"actual_current_{i}" in df.columns for i in range(n)):
        prefix, field = "cur_", "actual_current"
    else:
        raise DataError("The RTDE recording has no actual_current_0 … (nor "
                        "actual_current_as_torque_0 …) columns.", where=where, fix=_FIX)
    out = pd.DataFrame({"t": df["timestamp"].to_numpy(float)})
    for i, nm in enumerate(names):
        out[nm] = q[:, i]
    for i, nm in enumerate(names):
        out[prefix + nm] = df[f"{field}_{i}"].to_numpy(float)
    out.attrs.update({"kind": "joint log", "joint_names": names, "source": where,
                      "sample_rate_hz": df.attrs.get("sample_rate_hz"), "format": "ur_rtde",
                      "torque_field": field})
    return out


def rtde_wrench_log(df: pd.DataFrame, joint_names=None) -> pd.DataFrame:
    """The F/T samples of an RTDE recording: ``t``, joints (rad), ``fx fy fz`` (N),
    ``tx ty tz`` (N·m) from ``ft_raw_wrench`` (flange frame, not payload-compensated)."""
    where = df.attrs.get("source", "RTDE recording")
    names, q = _joints(df, joint_names, where)
    if not all(f"ft_raw_wrench_{i}" in df.columns for i in range(6)):
        extra = (" actual_TCP_force is compensated for the declared payload, so it cannot "
                 "identify one." if "actual_TCP_force_0" in df.columns else "")
        raise DataError("The RTDE recording has no ft_raw_wrench_0 … 5 columns." + extra,
                        where=where, fix="Record ft_raw_wrench (e-Series, PolyScope ≥ 5.9) at "
                        "the static poses.")
    out = pd.DataFrame({"t": df["timestamp"].to_numpy(float)})
    for i, nm in enumerate(names):
        out[nm] = q[:, i]
    for i, ax in enumerate(("fx", "fy", "fz", "tx", "ty", "tz")):
        out[ax] = df[f"ft_raw_wrench_{i}"].to_numpy(float)
    out.attrs.update({"kind": "ft samples", "joint_names": names, "source": where,
                      "frame": "flange", "format": "ur_rtde"})
    return out
