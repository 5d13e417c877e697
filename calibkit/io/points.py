"""Named 3D points: a laser tracker's point export, or a cell drawing's nest coordinates.

The format is the one tracker software exports for measured points (SpatialAnalyzer's
"Export points to CSV": ``Collection, Group, Point Name, X, Y, Z``; PolyWorks / Leica Tracker
Pilot alike with ``Name, X, Y, Z``)::

    Point Name,X,Y,Z
    N1,1523.412,-201.100,12.035

Columns, case-insensitive: a name column (``Point Name``, ``Name``, ``Point``, ``Label``) and
``X``, ``Y``, ``Z``. Lengths are in **mm** unless a column carries its unit (``X [m]``,
``X_m``, ``X (mm)``) or a comment line ``# units: m`` says so; values are checked against the
declared unit (a file in m declared mm stops). Other columns (Collection, Group, RMS) are kept
as text. Lines starting with ``#`` are comments.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io import units as U

__all__ = ["Points", "read_points", "write_points", "looks_like_points"]

_NAME_COLS = ("point name", "name", "point", "label", "point_name")
_UNIT_RE = re.compile(r"^(?P<axis>[xyz])\s*(?:\[(?P<u1>[a-zµ]+)\]|\((?P<u2>[a-zµ]+)\)|_(?P<u3>[a-zµ]+))?$",
                      re.IGNORECASE)


@dataclass
class Points:
    """Named points read by :func:`read_points`.

    Attributes
    ----------
    names : list of str
    xyz : (K, 3) array, m
    unit : str
        The file's length unit.
    text : dict of str to list of str
        The other columns, as text.
    notes : list of str
    path : str
    """

    names: list
    xyz: np.ndarray
    unit: str
    text: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    path: str = ""

    def __len__(self) -> int:
        return int(len(self.names))

    def get(self, names) -> np.ndarray:
        """The points named ``names`` (list), (k, 3) m; DataError naming a missing one."""
        out = []
        for nm in names:
            if nm not in self.names:
                raise DataError(f"No point named {nm!r} (have {self.names}).", where=self.path,
                                fix="measure it, or name it as in the cell drawing.")
            out.append(self.xyz[self.names.index(nm)])
        return np.array(out).reshape(-1, 3)

    def describe(self) -> str:
        return f"{len(self.names)} points ({self.unit} in the file)"


def _columns(cols):
    name = next((c for c in cols if c.strip().lower() in _NAME_COLS), None)
    axes, units = {}, set()
    for c in cols:
        m = _UNIT_RE.match(c.strip())
        if m:
            axes[m.group("axis").lower()] = c
            u = m.group("u1") or m.group("u2") or m.group("u3")
            if u:
                units.add(u.lower())
    return name, axes, units


def looks_like_points(path) -> bool:
    """True when the header has a name column and X, Y, Z columns (and no joint columns)."""
    from calibkit.io.joint_readings import header_columns

    cols = header_columns(path)
    name, axes, _ = _columns(cols)
    return name is not None and set(axes) == {"x", "y", "z"} and len(cols) <= 8


def read_points(path, *, min_points: int = 1, what: str = "points") -> Points:
    """Read named points (see the module docstring for the format).

    Returns
    -------
    Points

    Raises
    ------
    DataError
        Unreadable file, a missing name or X/Y/Z column, a value that is not a number (row and
        column named), missing values, duplicate names, too few points, implausible units.
    """
    path = Path(path)
    where = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"Cannot read the file ({e}).", where=where,
                        fix="export the points as a UTF-8 CSV text file.") from None
    body = [ln for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    comments = [ln for ln in text.splitlines() if ln.strip().startswith("#")]
    if not body:
        raise DataError(f"The {what} file is empty.", where=where,
                        fix="export one row per point with a header row.")
    sep = ";" if body[0].count(";") > body[0].count(",") else ","
    try:
        df = pd.read_csv(path, sep=sep, comment="#", dtype=str, skipinitialspace=True,
                         encoding="utf-8-sig")
    except (ValueError, pd.errors.ParserError) as e:
        raise DataError(f"Cannot parse the {what} CSV ({e}).", where=where,
                        fix="one header row, then one row per point.") from None
    df.columns = [str(c).strip() for c in df.columns]
    name, axes, units = _columns(list(df.columns))
    if name is None or set(axes) != {"x", "y", "z"}:
        raise DataError(f"Expected a point-name column and X, Y, Z columns, found "
                        f"{list(df.columns)}.", where=where,
                        fix="export 'Point Name, X, Y, Z' (see docs/formats/05_tcp_frames.md).")
    for line in comments:
        m = re.search(r"units?\s*[:=]\s*(mm|m|cm|in)\b", line, re.IGNORECASE)
        if m:
            units.add(m.group(1).lower())
    if len(units) > 1:
        raise DataError(f"The columns declare different units {sorted(units)}.", where=where,
                        fix="give X, Y, Z in one unit.")
    unit = units.pop() if units else "mm"
    factor = U.length_factor(unit, where)
    xyz = np.empty((len(df), 3))
    for k, ax in enumerate("xyz"):
        c = axes[ax]
        raw = df[c].fillna("").str.strip()
        vals = pd.to_numeric(raw, errors="coerce").to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            r = int(bad[0])
            what_bad = "is missing" if raw.iloc[r] == "" else f"{raw.iloc[r]!r} is not a number"
            raise DataError(f"The value {what_bad}.", where=f"{where}, row {r + 2}, column {c!r}",
                            fix="use a dot as the decimal separator; re-measure a missing point.")
        xyz[:, k] = vals
    warn: list[str] = []
    if len(df) >= 3:
        U.check_lengths(xyz.ravel(), unit, "X/Y/Z", where, warn)
    names = df[name].fillna("").astype(str).str.strip().tolist()
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DataError(f"Point names {dup} appear more than once.", where=where,
                        fix="give each point its own name (or delete the repeated row).")
    if len(names) < min_points:
        raise DataError(f"Only {len(names)} point(s): {what} need at least {min_points}.",
                        where=where, fix="measure more points.")
    other = {c: df[c].fillna("").astype(str).tolist() for c in df.columns
             if c != name and c not in axes.values()}
    return Points(names, xyz * factor, unit, other, warn, where)


def write_points(path, names, xyz_m, *, comment: str | None = None, decimals: int = 4) -> Path:
    """Write named points in mm as ``Point Name,X,Y,Z`` (what :func:`read_points` reads)."""
    xyz = np.asarray(xyz_m, float).reshape(-1, 3) * 1e3
    path = Path(path)
    with open(path, "w", encoding="utf-8", newline="") as fh:
        if comment:
            fh.write(f"# {comment}\n")
        fh.write("Point Name,X,Y,Z\n")
        for nm, p in zip(names, xyz):
            fh.write(f"{nm}," + ",".join(f"{v:.{decimals}f}" for v in p) + "\n")
    return path
