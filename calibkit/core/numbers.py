"""How calibkit writes a number for a person: value, unit, digits, uncertainty.

One module at the lowest layer (numpy only), used by the PDF report, ``calibkit status``, the
dashboard and the notebooks' Accept tables, so that a quantity reads the same everywhere::

    >>> fmt(0.04213, "mm")
    '0.042\u00a0mm'
    >>> fmt(8.12834, "kg", std=0.0041)
    '8.128\u00a0kg ± 0.004\u00a0kg'
    >>> fmt(12.183, "mm", std=103554.1)   # doctest: +NORMALIZE_WHITESPACE
    '12\u00a0mm (not determined: σ 1.0e5\u00a0mm > value)'

Rules
-----
- Without an uncertainty a value gets the unit's default decimals (mm 3, µm 1, ° 4, kg 3...;
  :data:`UNIT_SUFFIXES`), or ``digits`` decimals; magnitudes below ``10**-digits`` or from 1e6
  on in scientific notation.
- With an uncertainty ``std`` (1σ) the uncertainty is rounded to one significant digit (two
  when it starts with 1 or 2) and the value to the same decimal place: the digits shown are
  the digits that mean something.
- ``±`` is printed only for a meaningful uncertainty: a missing, NaN or zero ``std`` prints the
  value alone; an uncertainty larger than the value's magnitude is *flagged* ("not determined")
  instead of being printed as ``12.183 mm ± 103554.118 mm``.
- Negative numbers use the minus sign U+2212 (as typst sets them), a no-break space separates
  number and unit (none before ``°``, ``%``, ``m°``), a missing value is "–".
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

__all__ = ["MINUS", "UNIT_SUFFIXES", "fmt", "split_key", "vector", "limit", "count", "undetermined",
           "plain", "fix_uncertainties"]

#: summary-key suffix -> (unit shown, default decimals)
UNIT_SUFFIXES = {
    "mm": ("mm", 3), "um": ("µm", 1), "m": ("m", 4), "deg": ("°", 4), "mdeg": ("m°", 1),
    "mrad": ("mrad", 3), "urad": ("µrad", 1), "rad": ("rad", 5), "s": ("s", 1), "min": ("min", 1),
    "h": ("h", 2), "kg": ("kg", 3), "g": ("g", 1), "C": ("°C", 2), "pct": ("%", 1),
    "px": ("px", 3), "N": ("N", 2), "Nm": ("N·m", 3), "kgm2": ("kg·m²", 5),
}
_DIGITS_BY_UNIT = {u: d for u, d in UNIT_SUFFIXES.values()}
_NO_SPACE_UNITS = {"°", "%", "m°"}
MINUS = "\u2212"
NBSP = "\u00a0"


def _finite(v: Any) -> float | None:
    """``v`` as a finite float, or None (None, NaN, inf, non-numbers)."""
    if v is None or isinstance(v, (bool, np.bool_, str)):
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _with_unit(text: str, unit: str | None) -> str:
    if not unit or text == "–":
        return text
    return text + (unit if unit in _NO_SPACE_UNITS else NBSP + unit)


def _fixed(v: float, decimals: int) -> str:
    text = f"{v:.{max(decimals, 0)}f}"
    if float(text) == 0:
        text = text.lstrip("-")
    return text.replace("-", MINUS)


def _sci(v: float, sig: int = 2) -> str:
    """Scientific notation with a short exponent: 1.0e5, 3.2e−4."""
    mant, _, exp = f"{v:.{sig - 1}e}".partition("e")
    return f"{mant}e{int(exp)}".replace("-", MINUS)


def _plain_number(v: float, unit: str | None, digits: int | None) -> str:
    d = digits if digits is not None else _DIGITS_BY_UNIT.get(unit, 3)
    if v != 0 and (abs(v) < 10.0 ** -d or abs(v) >= 1e6):
        return f"{v:.2e}".replace("-", MINUS)
    return _fixed(v, d)


def _std_decimals(std: float) -> int:
    """Decimal place of an uncertainty rounded to 1 significant digit (2 if it starts 1 or 2)."""
    e = math.floor(math.log10(std))
    lead = std / 10.0 ** e
    sig = 2 if lead < 2.95 else 1
    d = sig - 1 - e
    # rounding may carry into the next decade (0.0096 -> 0.010): recompute once
    r = round(std, d)
    if r > 0 and math.floor(math.log10(r)) != e:
        d = (2 if r / 10.0 ** math.floor(math.log10(r)) < 2.95 else 1) - 1 - math.floor(
            math.log10(r))
    return d


def undetermined(std: Any, value: Any) -> bool:
    """True when ``std`` is a real uncertainty at least as large as ``|value|`` (the value is
    not determined by the data), or ``value`` is missing while ``std`` is not."""
    s, v = _finite(std), _finite(value)
    if s is None or s <= 0:
        return False
    return v is None or s >= abs(v)


def fmt(value: Any, unit: str | None = None, digits: int | None = None, *,
        std: Any = None) -> str:
    """Format a number with its unit (and, given, its 1σ uncertainty) as plain text.

    Parameters
    ----------
    value : float, int, bool, str, None or sequence of these
        None and non-finite floats give "–"; bools "yes"/"no"; strings are returned as they
        are; a sequence gives its items comma-separated with the unit once at the end.
    unit : str, optional
        Shown after the number ("mm", "°", "µm", ...).
    digits : int, optional
        Decimals (default by unit: mm 3, µm 1, ° 4, ... else 3). Ignored when ``std`` is a
        meaningful uncertainty (then the uncertainty sets the decimals).
    std : float, optional
        1σ uncertainty of ``value``, same unit. Printed as ``± std`` when it is finite, positive
        and smaller than ``|value|``; flagged as "not determined" when larger.

    Returns
    -------
    str
        Plain text (escape it before putting it into typst markup).
    """
    if isinstance(value, (list, tuple, np.ndarray)):
        return _with_unit(", ".join(fmt(v, None, digits) for v in
                                    np.asarray(value, dtype=object).ravel()), unit)
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if value is None:
        return "–"
    if isinstance(value, (int, np.integer)) and std is None:
        return _with_unit(str(int(value)).replace("-", MINUS), unit)
    if isinstance(value, str):
        return value
    v = _finite(value)
    if v is None:
        return "–"
    s = _finite(std)
    if s is None or s <= 0:
        return _with_unit(_plain_number(v, unit, digits), unit)
    if undetermined(s, v):
        # one or two significant digits of the value at most: it is not known better
        shown = _fixed(v, max(0, 1 - math.floor(math.log10(abs(v))))) if v else "0"
        sig = _sci(s) if s >= 1e4 or s < 1e-3 else _fixed(s, _std_decimals(s))
        return f"{_with_unit(shown, unit)} (not determined: σ {_with_unit(sig, unit)} > value)"
    d = _std_decimals(s)
    if d < 0:  # uncertainty of tens or more: round to that place, print no decimals
        q = 10.0 ** (-d)
        vq, sq = _fixed(round(v / q) * q, 0), _fixed(round(s / q) * q, 0)
        return f"{_with_unit(vq, unit)} ± {_with_unit(sq, unit)}"
    return f"{_with_unit(_fixed(v, d), unit)} ± {_with_unit(_fixed(s, d), unit)}"


def limit(value: Any, unit: str | None = None) -> str:
    """A goal or tolerance as it was set: no padding zeros (``0.2 mm``, not ``0.200 mm``)."""
    v = _finite(value)
    if v is None:
        return "–"
    text = f"{v:.6g}"
    if "e" in text:
        return fmt(v, unit)
    return _with_unit(text.replace("-", MINUS), unit)


def vector(values: Sequence[Any] | None, unit: str | None = None,
           digits: int | None = None) -> str:
    """A vector in parentheses with the unit once: ``(−16.3, 29.7, 85.0) mm``; "–" if None."""
    if values is None:
        return "–"
    items = [fmt(_finite(v), None, digits) for v in np.asarray(values, dtype=object).ravel()]
    return _with_unit("(" + ", ".join(items) + ")", unit)


def count(n: Any, singular: str, plural: str | None = None, zero: str | None = None) -> str:
    """``3 poses`` / ``1 pose`` / ``none`` (``zero``) for a count; "–" when ``n`` is missing."""
    k = _finite(n)
    if k is None:
        return f"? {plural or singular + 's'}"
    k = int(k)
    if k == 0 and zero is not None:
        return zero
    return f"{k} {singular if k == 1 else (plural or singular + 's')}"


def split_key(key: str) -> tuple[str, str | None, int | None]:
    """Split a summary key into (label, unit, digits): ``"rms_mm"`` -> ``("rms", "mm", 3)``."""
    head, _, suffix = key.rpartition("_")
    if head and suffix in UNIT_SUFFIXES:
        unit, digits = UNIT_SUFFIXES[suffix]
        return head.replace("_", " "), unit, digits
    return key.replace("_", " "), None, None


_NUM = r"[+\-\u2212]?\d+(?:\.\d+)?"
_PM_TEXT = None


def fix_uncertainties(text: str) -> str:
    """Rewrite every "value unit ± std unit" in free text whose std is at least the value with
    :func:`fmt`'s "not determined" flag (for messages written by step code)."""
    import re

    global _PM_TEXT
    if _PM_TEXT is None:
        _PM_TEXT = re.compile(rf"({_NUM})\s?(°|[a-zµ°·²]+)?\s*±\s*({_NUM})\s?(°|[a-zµ°·²]+)?")

    def sub(m):
        v, s = float(m.group(1).replace(MINUS, "-")), float(m.group(3).replace(MINUS, "-"))
        unit = m.group(2) or m.group(4)
        if s > 0 and s >= abs(v) and (m.group(4) in (None, unit)):
            return fmt(v, unit, std=s)
        return m.group(0)

    return _PM_TEXT.sub(sub, text)


def plain(text: str) -> str:
    """``text`` with no-break spaces and U+2212 minus turned into ASCII (for terminals/tests)."""
    return text.replace(NBSP, " ").replace(MINUS, "-")
