"""Checks of a built report PDF, page by page (used by the tests and ``make demo``).

:func:`layout_problems` finds text that starts or ends outside the page's printable area (a
column clipped at the page edge), :func:`number_problems` a value printed with an uncertainty
larger than itself ("12.183 mm ± 103554.118 mm"), and :func:`headline_problems` a headline that
is a dump of summary field names or is cut off with "…". Text positions come from pypdf's
text visitor (origin of each text run, in PDF points); the width of a run is estimated from its
length and font size (0.6 em per character, an upper bound for the report's fonts).
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["text_runs", "layout_problems", "margin_problems", "render_pages", "ink_outside",
           "number_problems", "headline_problems", "page_texts", "page_count",
           "uncaptioned_figures"]

_EM = 0.6  # estimated advance per character, in font sizes (monospace is 0.6, serif less)


def text_runs(pdf: str | Path) -> list[tuple[int, float, float, float, float, str]]:
    """Every text run of the PDF: (page, x, y, estimated right end x, page width, text)."""
    import pypdf

    reader = pypdf.PdfReader(str(pdf))
    runs = []
    for k, page in enumerate(reader.pages):
        width = float(page.mediabox.width)

        def visit(text, cm, tm, font, size, _k=k, _w=width):
            if not text.strip():
                return
            sx = (tm[0] * cm[0] + tm[1] * cm[2])
            x = tm[4] * cm[0] + tm[5] * cm[2] + cm[4]
            y = tm[4] * cm[1] + tm[5] * cm[3] + cm[5]
            eff = abs(size * sx) if sx else size
            runs.append((_k + 1, x, y, x + _EM * eff * len(text.rstrip()), _w, text))

        page.extract_text(visitor_text=visit)
    return runs


def layout_problems(pdf: str | Path, margin_pt: float = 28.0) -> list[str]:
    """Text runs that start left of ``margin_pt`` or reach beyond ``width - margin_pt``.

    The report's page margins are 2 cm (57 pt); ``margin_pt`` (1 cm) leaves room for the width
    estimate, so a hit is text really running into the page edge.
    """
    out = []
    for page, x, y, right, width, text in text_runs(pdf):
        if x < margin_pt or right > width - margin_pt:
            out.append(f"page {page}: text at x = {x:.0f}–{right:.0f} pt on a {width:.0f} pt "
                       f"page: {text.strip()[:60]!r}")
    return out


def page_count(pdf: str | Path) -> int:
    """Number of pages of a PDF."""
    try:
        import pypdf
    except ImportError:  # pragma: no cover - count the page objects typst writes
        return len(re.findall(rb"/Type\s*/Page(?!s)", Path(pdf).read_bytes()))
    return len(pypdf.PdfReader(str(pdf)).pages)


def page_texts(pdf: str | Path) -> list[str]:
    """The text of each page, whitespace (incl. no-break spaces) collapsed to single spaces."""
    import pypdf

    return [re.sub(r"\s+", " ", p.extract_text().replace("\u200b", ""))
            for p in pypdf.PdfReader(str(pdf)).pages]


_NUM = r"[−-]?\d+(?:\.\d+)?(?:e[−-]?\d+)?"
_PM = re.compile(rf"({_NUM})\s*([^\s\d±(),;]*)\s*±\s*({_NUM})")


def _f(s: str) -> float:
    return float(s.replace("−", "-"))


def number_problems(text: str) -> list[str]:
    """Every "value ± uncertainty" in ``text`` whose uncertainty is at least the value."""
    out = []
    for m in _PM.finditer(text):
        v, s = _f(m.group(1)), _f(m.group(3))
        if s >= abs(v) and s > 0:
            out.append(m.group(0))
    return out


#: labels the old status/summary printed from summary keys ("n_train" -> "n train")
_FIELD_DUMPS = ("n train", "n validation", "n params", "excluded train", "excluded validation",
                "mass std", "com std", "tcp std", "ap after", "ap before", "rp after",
                "verdict pass", "verdict fail", "mastered yes", "warm yes", "max zero error",
                "translation std")


def headline_problems(text: str) -> list[str]:
    """Field-name dumps ("n train 30", "mass std 9.48e−04 kg") and headlines cut with "…"."""
    out = [f for f in _FIELD_DUMPS if re.search(rf"\b{f}\b", text)]
    out += [text[max(0, m.start() - 40):m.end()]
            for m in re.finditer(r"(?<![A-Za-z\d.])\d[\d.]*\s?[^\s\d]*\s…", text)]
    return out


def render_pages(typ_source: str | Path, root: str | Path, ppi: float = 36.0) -> list[bytes]:
    """PNG of every page of the report, compiled from the ``report.typ`` written beside it."""
    import typst

    src = Path(typ_source).read_bytes()
    pages = typst.compile(src, root=str(root), format="png", ppi=ppi, ignore_system_fonts=True)
    return [pages] if isinstance(pages, bytes) else list(pages)


def ink_outside(png: bytes, margin_cm: float = 1.2, ppi: float = 36.0) -> tuple[float, float]:
    """Share of non-white pixels in the left and right ``margin_cm`` strips of a page image
    (the report's side margins are 2 cm: anything there ran past the text area)."""
    import io

    import numpy as np
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
    w = int(round(margin_cm / 2.54 * ppi))
    ink = a < 200
    return float(ink[:, :w].mean()), float(ink[:, -w:].mean())


def margin_problems(typ_source: str | Path, root: str | Path) -> list[str]:
    """Pages with ink in the outer side margins (text or a figure beyond the page's text area)."""
    out = []
    for k, png in enumerate(render_pages(typ_source, root)):
        left, right = ink_outside(png)
        if left > 0 or right > 0:
            out.append(f"page {k + 1}: ink in the side margin (left {left:.2%}, right {right:.2%})")
    return out


def uncaptioned_figures(typ_source: str | Path) -> list[str]:
    """Images of the report's typst source that are not inside a captioned ``#figure``."""
    src = Path(typ_source).read_text(encoding="utf-8")
    out = []
    for m in re.finditer(r'image\("([^"]+)"', src):
        head = src[max(0, m.start() - 8):m.start()]
        tail = src[m.end():m.end() + 400]
        if not head.endswith("figure(") or "caption: [" not in tail.split("\n", 1)[0]:
            out.append(m.group(1))
    return out
