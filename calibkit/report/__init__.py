"""PDF report of a cell (typst).

Each step contributes one section, a function registered with :func:`register_section` that
turns the step's :class:`~calibkit.cell.Result` into typst markup::

    from calibkit.report import register_section, table, fmt

    @register_section("04_identify")
    def identify_section(cell, result):
        s = result.summary
        return table(["", "RMS", "max"],
                     [["hold-out", fmt(s["rms_mm"], "mm"), fmt(s["max_mm"], "mm")]])

Section modules placed in this package (``calibkit/report/<anything>.py``) are imported
automatically before a report is built; a module elsewhere registers its section when imported.
A step without a registered section gets :func:`generic_section` (a table of its summary).

Numbers are formatted here (:func:`fmt`), user strings are escaped (:func:`escape`), and the
template (``report.typ``) only lays things out. :func:`build_report` lives in
:mod:`calibkit.workflow.report_builder`.

Summary keys carry their unit as a suffix (``rms_mm``, ``max_zero_error_deg``, ``drift_um``,
``time_to_warm_min``, ``mass_kg``, ``temperature_C``...): see :data:`UNIT_SUFFIXES`.
"""

from __future__ import annotations

import math
import re
from typing import Any, Callable, Iterable, Sequence

import numpy as np

SectionFn = Callable[[Any, Any], str]
SECTIONS: dict[str, SectionFn] = {}

#: summary-key suffix -> (unit shown, default decimals)
UNIT_SUFFIXES = {
    "mm": ("mm", 3), "um": ("µm", 1), "m": ("m", 4), "deg": ("°", 4), "mdeg": ("m°", 1),
    "mrad": ("mrad", 3), "urad": ("µrad", 1), "rad": ("rad", 5), "s": ("s", 1), "min": ("min", 1),
    "h": ("h", 2), "kg": ("kg", 3), "g": ("g", 1), "C": ("°C", 2), "pct": ("%", 1),
    "px": ("px", 3), "N": ("N", 2), "Nm": ("N·m", 3), "kgm2": ("kg·m²", 5),
}
_DIGITS_BY_UNIT = {u: d for u, d in UNIT_SUFFIXES.values()}
_NO_SPACE_UNITS = {"°", "%", "m°"}
# Markup-significant characters of typst (escaping any other ASCII punctuation is harmless too).
_SPECIAL = set("\\#$*_@<>`[]~/\"'=-+.")
MINUS = "\u2212"


class Markup(str):
    """A string that is already typst markup (not escaped again by :func:`table` etc.)."""


def register_section(step: str) -> Callable[[SectionFn], SectionFn]:
    """Decorator registering ``fn(cell, result) -> str`` (typst markup) as ``step``'s section."""
    from calibkit.cell import PREREQUISITES

    if step not in PREREQUISITES:
        raise ValueError(f"unknown step {step!r}")

    def deco(fn: SectionFn) -> SectionFn:
        SECTIONS[step] = fn
        return fn

    return deco


def escape(text: Any) -> Markup:
    """Escape ``text`` so typst shows it literally in markup.

    Backslash-escapes ``\\ # $ * _ @ < > ` [ ] ~ / " ' = - + .`` (so no heading, list, label,
    math, comment, smart quote or dash shorthand is triggered) and turns newlines into line breaks.
    """
    if isinstance(text, Markup):
        return text
    s = str(text).replace("\r\n", "\n").replace("\r", "\n")
    out = []
    for ch in s:
        if ch in _SPECIAL:
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\\n")
        else:
            out.append(ch)
    return Markup("".join(out))


def typst_str(text: Any) -> str:
    """``text`` as a typst string literal (for code mode: ``#raw(...)``, function arguments)."""
    s = str(text).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\r", "")
    return f'"{s}"'


def fmt(value: Any, unit: str | None = None, digits: int | None = None) -> str:
    """Format a number for the report (and the ``calibkit status`` table).

    Parameters
    ----------
    value : float, int, bool, str, None or sequence of these
        None and non-finite floats give "–"; bools "yes"/"no"; strings are returned as they are.
    unit : str, optional
        Shown after the number ("mm", "°", "µm", ...), with a no-break space (none before ° and %).
    digits : int, optional
        Decimals (default by unit: mm 3, µm 1, ° 4, ... else 3). Magnitudes below ``10**-digits``
        or from 1e6 on are shown in scientific notation.

    Returns
    -------
    str
        Plain text (escape it before putting it in markup; :func:`table` does). Negative numbers
        use the minus sign U+2212, as typst typesets them.
    """
    if isinstance(value, (list, tuple, np.ndarray)):
        return ", ".join(fmt(v, None, digits) for v in np.asarray(value, dtype=object).ravel()) + (
            f"\u00a0{unit}" if unit else "")
    if isinstance(value, (bool, np.bool_)):
        text = "yes" if value else "no"
    elif value is None:
        text = "–"
    elif isinstance(value, (int, np.integer)):
        text = str(int(value))
    elif isinstance(value, (float, np.floating)):
        v = float(value)
        d = digits if digits is not None else _DIGITS_BY_UNIT.get(unit, 3)
        if not math.isfinite(v):
            text = "–"
        elif v != 0 and (abs(v) < 10.0 ** -d or abs(v) >= 1e6):
            text = f"{v:.2e}"
        else:
            text = f"{v:.{d}f}"
            if float(text) == 0:
                text = text.lstrip("-")
    else:
        return str(value)
    text = text.replace("-", MINUS)
    if unit and text != "–":
        text += unit if unit in _NO_SPACE_UNITS else "\u00a0" + unit
    return text


def split_key(key: str) -> tuple[str, str | None, int | None]:
    """Split a summary key into (label, unit, digits): ``"rms_mm"`` -> ``("rms", "mm", 3)``."""
    head, _, suffix = key.rpartition("_")
    if head and suffix in UNIT_SUFFIXES:
        unit, digits = UNIT_SUFFIXES[suffix]
        return head.replace("_", " "), unit, digits
    return key.replace("_", " "), None, None


def format_summary_item(key: str, value: Any) -> tuple[str, str]:
    """(label, formatted value) of one summary entry, unit taken from the key suffix."""
    label, unit, digits = split_key(key)
    return label, fmt(value, unit, digits)


def headline(summary: dict, n: int = 3) -> str:
    """The first ``n`` summary entries as ``"label value, label value"`` (plain text)."""
    items = [format_summary_item(k, v) for k, v in list(summary.items())[:n]]
    more = " …" if len(summary) > n else ""
    return ", ".join(f"{label} {text}" for label, text in items) + more


def _cell(c: Any) -> str:
    return f"[{c if isinstance(c, Markup) else escape(c)}]"


def table(headers: Sequence[Any], rows: Iterable[Sequence[Any]],
          columns: str | None = None) -> Markup:
    """Typst table markup. Cells are escaped unless they are :class:`Markup`.

    Parameters
    ----------
    headers : sequence
        Header cells (one per column).
    rows : iterable of sequences
        Body rows, same length as ``headers``.
    columns : str, optional
        Typst column spec, e.g. ``"(auto, 1fr)"`` (default: all auto).
    """
    rows = [list(r) for r in rows]
    n = len(headers)
    for i, r in enumerate(rows):
        if len(r) != n:
            raise ValueError(f"table row {i} has {len(r)} cells, expected {n}")
    cols = columns or f"({', '.join(['auto'] * n)},)"
    head = ", ".join(_cell(h) for h in headers)
    body = ",\n  ".join(", ".join(_cell(c) for c in r) for r in rows)
    return Markup(f"#table(columns: {cols},\n  table.header({head}),\n  {body}\n)\n")


def code(text: Any) -> Markup:
    """Monospace text (hashes, file names)."""
    return Markup(f"#raw({typst_str(text)})")


def image(cell, step: str, filename: str, width: str = "100%") -> Markup:
    """Markup including the PNG/SVG ``steps/<step>/<filename>`` of ``cell`` (root = cell folder)."""
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._\-]*", filename):
        raise ValueError(f"invalid figure file name {filename!r}")
    if not (cell.path / "steps" / step / filename).is_file():
        return Markup(f"_(figure {escape(filename)} is missing)_\n")
    return Markup(f'#image("/steps/{step}/{filename}", width: {width})\n')


def verdict(ok: bool, text: Any) -> Markup:
    """PASS/FAIL line (green/red) followed by ``text``."""
    return Markup(f"#verdict({'true' if ok else 'false'})[{escape(text)}]\n")


def generic_section(cell, result) -> Markup:
    """Fallback section: the step's summary as a table."""
    rows = [format_summary_item(k, v) for k, v in result.summary.items()]
    if not rows:
        return Markup("_This step recorded no headline numbers._\n")
    return table(["Quantity", "Value"], rows, columns="(auto, auto)")


def section_for(step: str) -> SectionFn:
    """The registered section function of ``step``, or :func:`generic_section`."""
    return SECTIONS.get(step, generic_section)



__all__ = ["SECTIONS", "Markup", "code", "escape", "fmt", "format_summary_item",
           "generic_section", "headline", "image", "register_section", "section_for", "split_key",
           "table", "typst_str", "verdict"]
