"""Time stamps of real logs: parse them when they are intact, say why when they are not.

Controllers and instruments write time as ISO 8601 text (``2020-11-04T15:30:12.250``),
as full-digit stamps (``20201104153012``, ``20201104153012.25`` or with milliseconds
``20201104153012250``), or as seconds (since the epoch or since the start of the log). A
spreadsheet that opened the file may have turned the full-digit stamps into a rounded number
(``2,02011E+13`` = ``20201100000000``: six significant digits, no day, no time): those are
**unusable**, and only those. :func:`parse_times` tells the cases apart from the values
themselves and never guesses a time that the file does not hold.

Units: s (relative to the first stamp) plus the absolute start where the stamps have one.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = ["Times", "parse_times"]

_E_NOTATION = re.compile(r"^\s*[+-]?\d+([.,]\d*)?[eE][+-]?\d+\s*$")


@dataclass
class Times:
    """Outcome of :func:`parse_times`.

    Attributes
    ----------
    t_s : (N,) array or None
        Seconds since the first stamp (NaN where a stamp is missing); None when unusable.
    start : pandas.Timestamp or None
        Absolute time of ``t_s == 0`` (None for relative seconds or unusable stamps).
    kind : str
        ``"iso"``, ``"digits"`` (YYYYmmddHHMMSS[.fff]), ``"seconds"`` or ``"unusable"``.
    note : str
        What was read, or why the stamps are unusable (for ``meta`` and messages).
    """

    t_s: np.ndarray | None
    start: pd.Timestamp | None
    kind: str
    note: str

    @property
    def usable(self) -> bool:
        return self.t_s is not None


def _digits(text: pd.Series):
    """Full-digit stamps ``YYYYmmddHHMMSS`` (optionally ``.f`` or 3 extra millisecond digits)."""
    s = text.str.strip().str.replace(",", ".", regex=False)
    m = s.str.fullmatch(r"(\d{14})(\d{3})?(\.\d+)?")
    if not m.all():
        return None
    parts = s.str.extract(r"^(\d{14})(\d{3})?(\.\d+)?$")
    base = pd.to_datetime(parts[0], format="%Y%m%d%H%M%S", errors="coerce")
    if base.isna().any():
        return None
    frac = (parts[1].fillna("0").astype(float) / 1000.0
            + pd.to_numeric(parts[2], errors="coerce").fillna(0.0))
    return base + pd.to_timedelta(frac, unit="s")


def parse_times(values, where: str = "Timestamp") -> Times:
    """Time stamps of a log column, in seconds since the first, or why they are unusable.

    Parameters
    ----------
    values : sequence
        The column as read (text or numbers). Text is best: a number that a reader already
        converted from ``2,02011E+13`` cannot be told from a real one except by its digits.
    where : str
        The column / file, for the note.

    Returns
    -------
    Times
        ``kind="unusable"`` (``t_s`` None) for E-notation, stamps that are no dates (day 00:
        a rounded full-digit stamp), text that is not a time, or fewer than two distinct
        stamps; otherwise seconds since the first stamp (NaN where empty).
    """
    s = pd.Series(list(values), dtype="object")
    present = s.notna() & (s.astype(str).str.strip() != "") & (s.astype(str) != "nan")
    n = len(s)
    if not present.any():
        return Times(None, None, "unusable", f"{where}: empty")
    txt = s[present].astype(str).str.strip()

    def unusable(why):
        return Times(None, None, "unusable", f"{where} unusable: {why}; the row order is kept "
                                             "as the time order")

    e = txt.str.match(_E_NOTATION)
    if e.any():
        return unusable(f"written in E-notation by a spreadsheet (e.g. {txt[e].iloc[0]!r}, "
                        f"{txt.nunique()} distinct value(s) in {n} rows): rounded to a few digits")
    # numbers already parsed as floats: render them without exponent
    if all(isinstance(v, (int, float, np.integer, np.floating)) for v in s[present]):
        txt = pd.Series([(f"{float(v):.3f}".rstrip("0").rstrip(".")) for v in s[present]],
                        index=txt.index)
    start, kind = None, ""
    stamps = _digits(txt)
    if stamps is not None:
        kind = "digits"
    elif txt.str.fullmatch(r"\d{14,17}(\.\d*)?").all():
        return unusable(f"{txt.iloc[0]!r} is no date (a rounded full-digit stamp: a spreadsheet "
                        "dropped its last digits)")
    else:
        num = pd.to_numeric(txt.str.replace(",", ".", regex=False), errors="coerce")
        if num.notna().all():
            kind = "seconds"
            v = num.to_numpy(float)
            t = np.full(n, np.nan)
            t[present.to_numpy()] = v - v[0]
            if np.unique(v).size < 2:
                return unusable(f"a single value {v[0]:g} in {n} rows")
            big = v[0] > 9e8  # epoch seconds (after 1998)
            if big:
                try:
                    start = pd.Timestamp(v[0], unit="s")
                except (OverflowError, ValueError, pd.errors.OutOfBoundsDatetime):
                    return unusable(f"{v[0]:g} s is neither a time since start nor an epoch "
                                    "time")
            return Times(t, start, kind, f"{where}: {'epoch ' if big else ''}seconds")
        stamps = pd.to_datetime(txt, format="ISO8601", errors="coerce")
        if stamps.isna().any():
            bad = txt[stamps.isna()].iloc[0]
            return unusable(f"{bad!r} is not a time (ISO 8601, YYYYmmddHHMMSS or seconds)")
        kind = "iso"
    if getattr(stamps.dt, "tz", None) is not None:
        stamps = stamps.dt.tz_convert("UTC").dt.tz_localize(None)
    if stamps.nunique() < 2:
        return unusable(f"one distinct stamp ({txt.iloc[0]!r}) in {n} rows")
    start = stamps.iloc[0]
    t = np.full(n, np.nan)
    t[present.to_numpy()] = (stamps - start).dt.total_seconds().to_numpy(float)
    span = float(np.nanmax(t) - np.nanmin(t))
    return Times(t, start, kind, f"{where}: {'YYYYmmddHHMMSS' if kind == 'digits' else 'ISO 8601'}"
                                 f" stamps from {start.isoformat()}, {span / 3600:.2f} h")
