"""Tests of the PDF report: formatting, escaping, sections, provenance, determinism."""

from __future__ import annotations

import datetime as dt
import re

import pytest

pypdf = pytest.importorskip("pypdf")
typst = pytest.importorskip("typst")

import calibkit.report as report  # noqa: E402
from calibkit.cell import Cell  # noqa: E402
from calibkit.report import escape, fmt, register_section, table  # noqa: E402
from calibkit.workflow.report_builder import build_report  # noqa: E402

DAY = dt.date(2025, 3, 14)


def _text(pdf_path) -> str:
    """All text of a PDF, whitespace (incl. no-break spaces) collapsed to single spaces."""
    reader = pypdf.PdfReader(str(pdf_path))
    return re.sub(r"\s+", " ", " ".join(p.extract_text() for p in reader.pages))


def _norm(s: str) -> str:
    return re.sub(r"\s+", " ", s)


@pytest.fixture
def cell(tmp_path):
    c = Cell.create(tmp_path / "Line 3 robot #2", robot="ur10e", virtual_seed=11)
    c.store_raw("tracker/run1.csv", b"x,y,z\n1,2,3\n", source="Leica AT960 export")
    c.write_result("03_collect", {"n_poses": 64, "rejected": 2})
    c.write_result("04_identify", {"rms_mm": 0.04213, "max_mm": 0.1187, "holdout_rms_mm": 0.05129,
                                   "bias_um": -3.4, "worst_param": "elbow_joint.a"},
                   inputs=["tracker/run1.csv"])
    return c


@pytest.fixture
def clean_sections():
    saved = dict(report.SECTIONS)
    yield report.SECTIONS
    report.SECTIONS.clear()
    report.SECTIONS.update(saved)


# ---- formatting and escaping ------------------------------------------------------------------
def test_fmt_numbers_units_and_missing_values():
    """fmt rounds by unit, uses U+2212 minus and no-break spaces, and shows missing values as –."""
    assert fmt(0.04213, "mm") == "0.042\u00a0mm"
    assert fmt(-3.4, "µm") == "\u22123.4\u00a0µm"
    assert fmt(0.0123456, "°") == "0.0123°"
    assert fmt(12.5, "%") == "12.5%"
    assert fmt(7) == "7" and fmt(True) == "yes"
    assert fmt(None, "mm") == "–" and fmt(float("nan")) == "–"
    assert fmt(-0.0001, "mm") == "\u22121.00e\u221204\u00a0mm"
    assert fmt(-0.0000001, "mm", digits=2) == "\u22121.00e\u221207\u00a0mm"
    assert fmt(-0.0004, digits=2) == "\u22124.00e\u221204"
    assert fmt(0.0004, "mm", digits=3) == "4.00e\u221204\u00a0mm"
    assert fmt([1.0, 2.5], "m", digits=1) == "1.0, 2.5\u00a0m"


def test_summary_keys_carry_units():
    """A summary key's suffix selects unit and decimals for its label/value pair."""
    assert report.format_summary_item("holdout_rms_mm", 0.05129) == ("holdout rms", "0.051\u00a0mm")
    assert report.format_summary_item("n_poses", 64) == ("n poses", "64")
    assert report.headline({"a_mm": 1.0, "b_deg": 0.5}) == "a 1.000\u00a0mm, b 0.5000°"


def test_escape_backslashes_every_special_character():
    """Each typst special character is preceded by a backslash; ordinary text is unchanged."""
    assert escape("a#b") == "a\\#b"
    for ch in "#$*_@<`\\[]":
        assert escape(ch) == "\\" + ch
    assert escape("plain text 123") == "plain text 123"
    assert escape(report.Markup("*bold*")) == "*bold*"


def test_escaped_text_renders_literally():
    """Hostile user text compiled through escape() comes out of the PDF character for character."""
    hostile = ("= #set page(width: 1cm) $x^2$ *b* _i_ @ref <lab> `raw` \\ [a] "
               "// not a comment -- 'q' 1.")
    pdf = typst.compile(f"#set text(font: \"Libertinus Serif\")\n{escape(hostile)}\n".encode(),
                        ignore_system_fonts=True)
    import io

    text = pypdf.PdfReader(io.BytesIO(pdf)).pages[0].extract_text()
    assert _norm(text).strip() == hostile


# ---- the report -------------------------------------------------------------------------------
def test_report_contains_cell_numbers_and_names(cell):
    """The PDF shows the cell name, robot, date, and each summary number as fmt formats it."""
    pdf = build_report(cell, date=DAY)
    assert pdf == cell.path / "report" / "report.pdf" and pdf.read_bytes().startswith(b"%PDF")
    text = _text(pdf)
    for expected in ["Line 3 robot #2", "ur10e", "2025-03-14", "virtual cell", "seed 11",
                     "04_identify", "Kinematic identification", "worst param elbow_joint.a",
                     "calibkit version 0.1.0"]:
        assert expected in text, expected
    res = cell.read_result("04_identify")
    for key, value in res.summary.items():
        label, shown = report.format_summary_item(key, value)
        assert _norm(f"{label} {shown}") in text, key
    assert "0.042 mm" in text and "\u22123.4 µm" in text


def test_report_provenance_lists_hashes(cell):
    """The appendix lists raw file and step result sha256s in full."""
    text = _text(build_report(cell, date=DAY))
    assert cell.raw_sha256("tracker/run1.csv") in text
    assert cell.read_result("04_identify").sha256 in text
    assert "Leica AT960 export" in text


def test_report_body_has_date_but_no_time(cell):
    """Only dates appear in the report, never a time of day."""
    text = _text(build_report(cell, date=DAY))
    assert "2025-03-14" in text
    assert not re.search(r"\d\d:\d\d", text)


def test_report_marks_stale_steps(cell):
    """A step whose upstream changed gets a STALE banner with the reason."""
    cell.write_result("03_collect", {"n_poses": 70, "rejected": 0})
    text = _text(build_report(cell, date=DAY))
    assert "STALE" in text and "03_collect changed since 04_identify ran" in text


def test_same_inputs_same_pdf(cell, tmp_path):
    """Building twice from the same cell and date gives byte-identical PDFs."""
    a = build_report(cell, output=tmp_path / "a.pdf", date=DAY).read_bytes()
    b = build_report(cell, output=tmp_path / "b.pdf", date=DAY).read_bytes()
    assert a == b


def test_registered_section_with_image_and_hostile_strings(cell, clean_sections):
    """A registered section replaces the generic one; its table, escaped text and PNG render."""
    png = typst.compile(b"#set page(width: 2cm, height: 1cm)\n#rect(fill: red)", format="png",
                        ignore_system_fonts=True)
    (cell.step_dir("04_identify") / "residuals.png").write_bytes(png)

    @register_section("04_identify")
    def _section(c, result):
        s = result.summary
        return (table(["Quantity", "Value"], [["RMS #1 [fit]", fmt(s["rms_mm"], "mm")]])
                + report.image(c, "04_identify", "residuals.png", width="30%")
                + report.verdict(s["rms_mm"] < c.tolerances["accuracy_goal_mm"],
                                 "accuracy goal met"))

    pdf = build_report(cell, date=DAY)
    text = _text(pdf)
    assert "RMS #1 [fit] 0.042 mm" in text and "PASS" in text
    assert text.count("holdout rms") == 1  # only in the summary table: generic section replaced
    reader = pypdf.PdfReader(str(pdf))
    assert any(page.images for page in reader.pages)


def test_unreadable_result_does_not_break_report(cell):
    """A corrupted result is reported as unreadable instead of failing the whole report."""
    cell.read_result("04_identify").path.write_text("{not json")
    text = _text(build_report(cell, date=DAY))
    assert "could not be read" in text and "not valid JSON" in text


def test_report_of_empty_cell(tmp_path):
    """A cell with no step run still gives a report saying so."""
    c = Cell.create(tmp_path / "empty", robot="ur10e")
    text = _text(build_report(c, date="2025-01-02"))
    assert "No step has been run" in text and "real cell" in text and "NOT RUN" in text
