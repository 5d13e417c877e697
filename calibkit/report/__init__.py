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

Numbers are formatted by :func:`calibkit.core.numbers.fmt` (re-exported here as :func:`fmt`; give it
``std=`` for a value with its uncertainty), user strings are escaped (:func:`escape`), and the
template (``report.typ``) only lays things out. :func:`build_report` lives in
:mod:`calibkit.workflow.report_builder`.

Summary keys carry their unit as a suffix (``rms_mm``, ``max_zero_error_deg``, ``drift_um``,
``time_to_warm_min``, ``mass_kg``, ``temperature_C``...): see :data:`UNIT_SUFFIXES`.
"""

from __future__ import annotations

import re
from typing import Any, Callable, Iterable, Sequence

from calibkit.core.numbers import (MINUS, UNIT_SUFFIXES, fix_uncertainties, fmt,  # noqa: F401
                              split_key, vector)

SectionFn = Callable[[Any, Any], str]
SECTIONS: dict[str, SectionFn] = {}

# Markup-significant characters of typst (escaping any other ASCII punctuation is harmless too).
_SPECIAL = set("\\#$*_@<>`[]~/\"'=-+.")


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
    A "value ± uncertainty" whose uncertainty is at least the value is rewritten as
    :func:`calibkit.core.numbers.fix_uncertainties` flags it.
    """
    if isinstance(text, Markup):
        return text
    s = str(text).replace("\r\n", "\n").replace("\r", "\n")
    if "±" in s:  # a message from step code: an uncertainty larger than its value is flagged
        s = fix_uncertainties(s)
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


def format_summary_item(key: str, value: Any) -> tuple[str, str]:
    """(label, formatted value) of one summary entry, unit taken from the key suffix."""
    label, unit, digits = split_key(key)
    return label, fmt(value, unit, digits)


def headline(summary: dict, n: int = 3, step: str | None = None) -> str:
    """A step's summary in one sentence with units (:func:`calibkit.headlines.headline`); without
    ``step`` (or for an unknown summary) its first ``n`` quantities and how many more there are."""
    from calibkit.headlines import generic_headline
    from calibkit.headlines import headline as _headline

    return _headline(step, summary) if step else generic_headline(summary, n)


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


def image(cell, step: str, filename: str, width: str = "100%",
          caption: str | None = None) -> Markup:
    """A captioned figure: the PNG/SVG ``steps/<step>/<filename>`` of ``cell`` (root = cell
    folder) at ``width`` of the text column, with ``caption`` (plain text; default: the file
    name, so that no figure goes uncaptioned)."""
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._\-]*", filename):
        raise ValueError(f"invalid figure file name {filename!r}")
    if not (cell.path / "steps" / step / filename).is_file():
        return Markup(f"_(figure {escape(filename)} is missing)_\n")
    cap = escape(caption if caption else f"{step}: {filename}")
    return Markup(f'#figure(image("/steps/{step}/{filename}", width: {width}), '
                  f'caption: [{cap}])\n')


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
