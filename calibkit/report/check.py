"""Checks of a built report PDF, page by page (the tests run them on every page).

- :func:`layout_problems`: text outside the text area (2 cm side margins; every table spans at
  most the text width), e.g. a hash column clipped at the page edge;
- :func:`overlap_problems`: two text runs of one line on top of each other (a cell's text
  running into the next cell);
- :func:`margin_problems`: ink in the outer side margins of the rendered pages (figures too);
- :func:`number_problems`: a value printed with an uncertainty larger than itself
  ("12.183 mm ± 103554.118 mm");
- :func:`headline_problems`: a headline that dumps summary field names or is cut with "…";
- :func:`uncaptioned_figures`: an image that is not a captioned figure.

Text positions come from pypdf's text visitor (origin of each run, PDF points); a run's width
from the glyph widths of typst's embedded fonts (ToUnicode CMap and /W array).
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["text_runs", "layout_problems", "margin_problems", "render_pages", "ink_outside",
           "number_problems", "headline_problems", "page_texts", "page_count",
           "uncaptioned_figures", "overlap_problems"]

_EM = 0.6  # estimated advance per character, in font sizes (monospace is 0.6, serif less)


def _font_widths(font) -> dict:
    """unicode text -> advance width (1/1000 em) of a typst Type0 font (from its ToUnicode
    CMap and the descendant font's /W array); {} when the font does not say."""
    try:
        f = font.get_object()
        desc = f["/DescendantFonts"][0].get_object()
        w = list(desc.get("/W") or [])
        dw = float(desc.get("/DW", 1000))
        cmap = f["/ToUnicode"].get_object().get_data().decode("latin1")
    except (KeyError, IndexError, AttributeError, TypeError):
        return {}
    cid_w: dict[int, float] = {}
    i = 0
    while i < len(w):
        first = int(w[i])
        nxt = w[i + 1]
        if isinstance(nxt, list) or hasattr(nxt, "__iter__"):
            for k, v in enumerate(list(nxt)):
                cid_w[first + k] = float(v)
            i += 2
        else:
            for c in range(first, int(nxt) + 1):
                cid_w[c] = float(w[i + 2])
            i += 3
    out: dict[str, float] = {}
    for block in re.findall(r"beginbfchar(.*?)endbfchar", cmap, re.S):
        for cid, uni in re.findall(r"<([0-9A-Fa-f]+)>\s*<([0-9A-Fa-f]+)>", block):
            try:
                text = bytes.fromhex(uni).decode("utf-16-be")
            except ValueError:
                continue
            out[text] = cid_w.get(int(cid, 16), dw)
    for block in re.findall(r"beginbfrange(.*?)endbfrange", cmap, re.S):
        for lo, hi, uni in re.findall(r"<([0-9A-Fa-f]+)>\s*<([0-9A-Fa-f]+)>\s*<([0-9A-Fa-f]+)>",
                                      block):
            base = int(uni, 16)
            for k, cid in enumerate(range(int(lo, 16), int(hi, 16) + 1)):
                out[chr(base + k)] = cid_w.get(cid, dw)
    out[""] = dw
    return out


def text_runs(pdf: str | Path) -> list[tuple[int, float, float, float, float, str, float]]:
    """Every text run of the PDF: (page, x, y, right end x, page width, text, font size), in
    PDF points. The right end comes from the font's glyph widths (typst's embedded fonts);
    for a font without widths 0.6 em per character is assumed."""
    import pypdf

    reader = pypdf.PdfReader(str(pdf))
    runs = []
    cache: dict[int, dict] = {}
    for k, page in enumerate(reader.pages):
        width = float(page.mediabox.width)

        def visit(text, cm, tm, font, size, _k=k, _w=width):
            if not text.strip():
                return
            sx = (tm[0] * cm[0] + tm[1] * cm[2])
            x = tm[4] * cm[0] + tm[5] * cm[2] + cm[4]
            y = tm[4] * cm[1] + tm[5] * cm[3] + cm[5]
            eff = abs(size * sx) if sx else size
            widths = {}
            if font is not None:
                key = id(font)
                if key not in cache:
                    cache[key] = _font_widths(font)
                widths = cache[key]
            body = text.rstrip()
            if widths:
                adv = sum(widths.get(ch, widths[""]) for ch in body) / 1000.0
            else:
                adv = _EM * len(body)
            runs.append((_k + 1, x, y, x + adv * eff, _w, text, eff))

        page.extract_text(visitor_text=visit)
    return runs


def overlap_problems(pdf: str | Path, min_overlap_pt: float = 3.0) -> list[str]:
    """Pairs of text runs on the same line of a page whose boxes overlap horizontally by more
    than ``min_overlap_pt``: a cell's text running into the next cell, two labels on top of
    each other (kerning, which the width estimate ignores, stays below the threshold)."""
    out = []
    by_page: dict[int, list] = {}
    for r in text_runs(pdf):
        by_page.setdefault(r[0], []).append(r)
    for page, runs in by_page.items():
        runs.sort(key=lambda r: (round(r[2]), r[1]))
        for i, a in enumerate(runs):
            for b in runs[i + 1:]:
                if abs(b[2] - a[2]) > 0.5 * min(a[6], b[6]):
                    if b[2] - a[2] > max(a[6], b[6]):
                        break
                    continue
                # b starts right of a's start: overlap if it starts before a ends
                first, second = (a, b) if a[1] <= b[1] else (b, a)
                lead = len(second[5]) - len(second[5].lstrip())
                start = second[1] + (lead * 0.25 * second[6])  # a leading space is not ink
                if first[3] - start > min_overlap_pt:
                    out.append(f"page {page}: {first[5].strip()[:40]!r} (x {first[1]:.0f}–"
                               f"{first[3]:.0f}) overlaps {second[5].strip()[:40]!r} "
                               f"(from x {start:.0f}) at y {a[2]:.0f}")
    return out


def layout_problems(pdf: str | Path, margin_pt: float = 54.0) -> list[str]:
    """Text runs that start left of ``margin_pt`` or end right of ``width - margin_pt``.

    The report's side margins are 2 cm (56.7 pt) and every table spans at most the text
    width, so a run past the text area has left its table and may be clipped at the page
    edge; ``margin_pt`` is 2.7 pt inside the margin for kerning the width estimate ignores.
    """
    out = []
    for page, x, y, right, width, text, _size in text_runs(pdf):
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
