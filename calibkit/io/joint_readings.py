"""Joint readings logged by a controller at touches (TCP touches, orientation jogs, frame points).

One row per recorded pose, one column per joint, optional text columns. The joint columns are
found by name, in this order of preference:

1. the robot model's joint names (``shoulder_pan_joint``, ...);
2. Universal Robots' RTDE names ``actual_q_0`` … ``actual_q_<n-1>`` (rad: what
   ``get_actual_joint_positions()`` and the RTDE recorder log);
3. ``q1`` … ``qn`` or ``j1`` … ``jn`` (ABB, KUKA and FANUC teach pendants show J1…J6 in degrees).

Units: a column may carry its unit (``q1 [deg]``, ``q1_deg``, ``q1 (rad)``), or a comment line
``# units: deg`` declares it for every joint column; otherwise radians are assumed and a file
whose largest reading is above 2π·1.1 is read as degrees (said in ``notes``). Prismatic joints
are in m. Lines starting with ``#`` are comments. Separator ``,`` or ``;``.

Text columns kept when present: ``label`` (or ``touch``), ``frame``, ``point``. Any other
numeric column (e.g. ``x_mm``) is kept in ``extra``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io import units as U

__all__ = ["JointReadings", "read_joint_readings", "header_columns", "TEXT_COLUMNS"]

TEXT_COLUMNS = ("label", "touch", "frame", "point")
_UNIT_RE = re.compile(r"^(?P<name>.*?)\s*(?:\[(?P<u1>[a-zµ]+)\]|\((?P<u2>[a-zµ]+)\)|_(?P<u3>deg|rad))$",
                      re.IGNORECASE)


@dataclass
class JointReadings:
    """What :func:`read_joint_readings` read.

    Attributes
    ----------
    q : (N, n) array
        Joint readings, rad (revolute) / m (prismatic), in the model's joint order.
    labels : list of str
        ``label`` column (or ``touch``), else ``T1``, ``T2``, …
    text : dict of str to list of str
        The text columns present (``frame``, ``point``, ...).
    extra : dict of str to (N,) array
        Other numeric columns, as read.
    unit : str
        ``"rad"`` or ``"deg"`` (of the file's revolute columns).
    columns : list of str
        The file's joint columns, in the model's joint order.
    notes : list of str
    path : str
    """

    q: np.ndarray
    labels: list
    text: dict
    extra: dict
    unit: str
    columns: list
    notes: list = field(default_factory=list)
    path: str = ""

    def __len__(self) -> int:
        return int(len(self.q))

    def describe(self) -> str:
        return (f"{len(self.q)} readings of {self.q.shape[1]} joints ({self.unit} in the file)"
                + (f"; {'; '.join(self.notes)}" if self.notes else ""))


def _read_lines(path: Path) -> tuple[list[str], list[str]]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"Cannot read the file ({e}).", where=str(path),
                        fix="export the readings as a UTF-8 CSV text file.") from None
    lines = text.splitlines()
    comments = [ln.lstrip("#").strip() for ln in lines if ln.strip().startswith("#")]
    body = [ln for ln in lines if ln.strip() and not ln.strip().startswith("#")]
    return comments, body


def header_columns(path) -> list[str]:
    """The column names of a CSV (first line that is not a comment), stripped; [] if none."""
    _, body = _read_lines(Path(path))
    if not body:
        return []
    sep = ";" if body[0].count(";") > body[0].count(",") else ","
    return [c.strip() for c in body[0].split(sep)]


def _split_unit(col: str) -> tuple[str, str | None]:
    m = _UNIT_RE.match(col.strip())
    if m:
        u = (m.group("u1") or m.group("u2") or m.group("u3")).lower()
        if u in U.ANGLE_UNITS or u in U.LENGTH_UNITS:
            return m.group("name").strip(), u
    return col.strip(), None


def _match_joints(cols: list[str], joint_names: list[str]) -> list[int] | None:
    base = [_split_unit(c)[0].lower() for c in cols]
    n = len(joint_names)
    for names in ([j.lower() for j in joint_names], [f"actual_q_{i}" for i in range(n)],
                  [f"q{i + 1}" for i in range(n)], [f"j{i + 1}" for i in range(n)]):
        if all(nm in base for nm in names):
            return [base.index(nm) for nm in names]
    return None


def read_joint_readings(path, joint_names, joint_types=None, *, min_rows: int = 1,
                        required_text=(), what: str = "joint readings") -> JointReadings:
    """Read a controller's CSV of joint readings (see the module docstring for the format).

    Parameters
    ----------
    path : path-like
    joint_names : list of str or None
        The model's joint names, in order (n); None: every column that is not a text column
        is a joint (used when a file is imported, before the model is at hand).
    joint_types : list of str, optional
        ``"revolute"`` / ``"prismatic"`` per joint (default all revolute).
    min_rows : int
        Fewer rows is an error.
    required_text : tuple of str
        Text columns that must be present (e.g. ``("frame", "point")``).
    what : str
        What the file is, for the messages.

    Returns
    -------
    JointReadings

    Raises
    ------
    DataError
        Unreadable file, missing joint or text columns, a value that is not a number (row and
        column named), missing or non-finite values, too few rows, mixed or implausible units.
    """
    path = Path(path)
    where = str(path)
    comments, body = _read_lines(path)
    if not body:
        raise DataError(f"The {what} file is empty.", where=where,
                        fix="export one row per recorded pose with a header row.")
    sep = ";" if body[0].count(";") > body[0].count(",") else ","
    try:
        df = pd.read_csv(path, sep=sep, comment="#", dtype=str, skipinitialspace=True,
                         encoding="utf-8-sig")
    except (OSError, ValueError, pd.errors.ParserError) as e:
        raise DataError(f"Cannot parse the {what} CSV ({e}).", where=where,
                        fix="one header row, then one row per pose, the same number of columns."
                        ) from None
    df.columns = [str(c).strip() for c in df.columns]
    cols = list(df.columns)
    idx: list | None = []
    if joint_names is None:  # every column that is not a text column, in file order
        idx = [i for i, c in enumerate(cols) if c.lower() not in TEXT_COLUMNS]
        joint_names = [_split_unit(cols[i])[0] for i in idx]
        if not idx:
            idx = None
    n = len(joint_names)
    idx = _match_joints(cols, list(joint_names)) if idx is not None else None
    if idx is None:
        raise DataError(f"The joint columns are missing: found {cols}, expected the model's "
                        f"joint names {list(joint_names)} (or actual_q_0…actual_q_{n - 1}, or "
                        f"q1…q{n}).", where=where,
                        fix="name one column per joint; see docs/formats/05_tcp_frames.md.")
    jcols = [cols[i] for i in idx]
    lower = {c.lower(): c for c in cols}
    missing_text = [t for t in required_text if t not in lower]
    if missing_text:
        raise DataError(f"Column(s) {missing_text} are missing (found {cols}).", where=where,
                        fix=f"add the column(s) {', '.join(missing_text)}.")
    if len(df) < min_rows:
        raise DataError(f"Only {len(df)} row(s): {what} need at least {min_rows}.", where=where,
                        fix="record more poses.")
    q = np.empty((len(df), n))
    for j, c in enumerate(jcols):
        vals = pd.to_numeric(df[c].str.strip(), errors="coerce").to_numpy(float)
        raw = df[c].fillna("").str.strip()
        bad = np.flatnonzero(np.isnan(vals) & (raw != "").to_numpy())
        if bad.size:
            r = int(bad[0])
            raise DataError(f"Value {raw.iloc[r]!r} in column {c!r} is not a number.",
                            where=f"{where}, row {r + 2}, column {c!r}",
                            fix="use a dot as the decimal separator (or ';' between columns).")
        empty = np.flatnonzero(~np.isfinite(vals))
        if empty.size:
            raise DataError(f"Rows {(empty + 2).tolist()[:10]} have missing or non-finite "
                            f"readings in column {c!r}.", where=where,
                            fix="re-record those poses, or delete their rows.")
        q[:, j] = vals
    types = list(joint_types) if joint_types is not None else ["revolute"] * n
    rev = np.array([t == "revolute" for t in types])
    declared = {_split_unit(c)[1] for c, r in zip(jcols, rev) if r} - {None}
    for line in comments:
        m = re.search(r"units?\s*[:=]\s*(deg|rad)\b", line, re.IGNORECASE)
        if m:
            declared.add(m.group(1).lower())
    notes: list[str] = []
    warn: list[str] = []
    if len(declared) > 1:
        raise DataError(f"The joint columns declare different units {sorted(declared)}.",
                        where=where, fix="give every joint in one unit.")
    if declared:
        unit = declared.pop()
        if unit not in ("deg", "rad"):
            raise DataError(f"Joint unit {unit!r}: revolute joints are in deg or rad.",
                            where=where, fix="declare [deg] or [rad].")
    else:
        big = np.max(np.abs(q[:, rev]), initial=0.0)
        unit = "deg" if big > U.MAX_JOINT_ANGLE_RAD else "rad"
        notes.append("no unit declared: read as " + ("degrees (a reading above 2π)"
                                                     if unit == "deg" else "radians"))
    for j, c in enumerate(jcols):
        if rev[j]:
            U.check_angles(q[:, j], unit, c, where, warn)
    q[:, rev] *= U.angle_factor(unit)
    notes.extend(warn)
    text = {t: df[lower[t]].fillna("").astype(str).str.strip().tolist()
            for t in TEXT_COLUMNS if t in lower}
    _, first, inverse = np.unique(q, axis=0, return_index=True, return_inverse=True)
    if len(first) < len(q):  # the same joint readings twice: a row pasted or recorded twice
        j = int(np.flatnonzero(np.arange(len(q)) != first[inverse.ravel()])[0])
        i = int(first[inverse.ravel()[j]])
        raise DataError(f"Data rows {i + 1} and {j + 1} hold the same joint readings.",
                        where=where, fix=f"remove the repeated row, or record {what} again at "
                        "a new pose (a repeated reading adds no information).")
    lab = text.get("label") or text.get("touch")
    labels = lab if lab else [f"T{k + 1}" for k in range(len(q))]
    extra = {}
    for c in cols:
        if c in jcols or c.lower() in TEXT_COLUMNS:
            continue
        v = pd.to_numeric(df[c], errors="coerce").to_numpy(float)
        if np.isfinite(v).any():
            extra[c] = v
    return JointReadings(q, labels, text, extra, unit, jcols, notes, where)


def write_joint_readings(path, q, joint_names, *, text: dict | None = None, unit: str = "rad",
                         comment: str | None = None) -> Path:
    """Write joint readings in the format :func:`read_joint_readings` reads.

    Parameters
    ----------
    q : (N, n) array, rad / m
    joint_names : list of str
        Column names (e.g. the model's joint names, or ``actual_q_0`` …).
    text : dict of str to list of str, optional
        Text columns written first (``label``, ``frame``, ``point``).
    unit : {"rad", "deg"}
        Unit of the revolute columns in the file (declared in each column's name).
    comment : str, optional
        A first comment line.
    """
    q = np.atleast_2d(np.asarray(q, float))
    f = 1.0 if unit == "rad" else 180.0 / np.pi
    df = pd.DataFrame({k: list(v) for k, v in (text or {}).items()})
    for j, nm in enumerate(joint_names):
        df[f"{nm} [{unit}]"] = [f"{v:.10g}" for v in q[:, j] * f]
    path = Path(path)
    with open(path, "w", encoding="utf-8", newline="") as fh:
        if comment:
            fh.write(f"# {comment}\n")
        df.to_csv(fh, index=False)
    return path
