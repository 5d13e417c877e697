"""Tests of the PDF report: formatting, escaping, sections, provenance, determinism."""

from __future__ import annotations

import datetime as dt
import json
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
    assert report.headline({"a_mm": 1.0, "b_deg": 0.5}) == "a 1.000\u00a0mm; b 0.5000°"
    assert report.headline({"a_mm": 1.0, "b": 2, "c": 3, "d": 4}, n=2) == \
        "a 1.000\u00a0mm; b 2 (and 2 more in its section)"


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


def test_report_provenance_lists_each_file_once_with_short_hashes(cell):
    """The appendix is one table: each file once with its first 12 hex digits; the full
    hashes are in report/provenance.json beside the PDF."""
    pdf = build_report(cell, date=DAY)
    text = _text(pdf).replace("\u200b", "")
    appendix = text[text.index("Appendix: provenance"):]
    raw, res = cell.raw_sha256("tracker/run1.csv"), cell.read_result("04_identify").sha256
    assert raw[:12] in appendix and res[:12] in appendix
    assert raw not in text and res not in text  # never the full 64 digits in the PDF
    assert appendix.count("raw/tracker/run1.csv") == 1
    assert appendix.count("steps/04_identify/result.json") == 1
    assert "Leica AT960 export" in appendix
    side = json.loads((pdf.parent / "provenance.json").read_text())
    files = {f["path"]: f for f in side["files"]}
    assert files["raw/tracker/run1.csv"]["sha256"] == raw
    assert files["raw/tracker/run1.csv"]["used_by"] == ["04_identify"]
    assert files["steps/04_identify/result.json"]["sha256"] == res
    assert side["results"]["04_identify"]["upstream"]["03_collect"] == \
        cell.read_result("03_collect").sha256
    assert len(files) == len(side["files"])  # each file once
    import hashlib

    for f in side["files"]:  # the sidecar's hashes are the files' (what sha256sum prints)
        assert hashlib.sha256((cell.path / f["path"]).read_bytes()).hexdigest() == f["sha256"]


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
    assert check.uncaptioned_figures(pdf.with_suffix(".typ")) == []
    assert "residuals.png" in text  # the default caption names the file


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


# ---- numbers, headlines, the first page, layout (issue 19) ------------------------------------
from calibkit import headlines  # noqa: E402
from calibkit.core import numbers  # noqa: E402
from calibkit.report import check  # noqa: E402


def test_fmt_with_uncertainty_rounds_to_its_digits_and_flags_undetermined():
    """± only with a meaningful σ, digits from the σ; σ > value flagged, never ±103554 mm."""
    f = lambda *a, **k: numbers.plain(fmt(*a, **k))  # noqa: E731
    assert f(8.12834, "kg", std=0.0041) == "8.128 kg ± 0.004 kg"
    assert f(8.12834, "kg", std=0.0018) == "8.1283 kg ± 0.0018 kg"   # leading 1: two digits
    assert f(1234.5, "mm", std=43.0) == "1230 mm ± 40 mm"
    assert f(3.2, "min", std=0.96) == "3.2 min ± 1.0 min"              # 0.96 rounds up a decade
    assert f(0.04213, "mm", std=None) == "0.042 mm" == f(0.04213, "mm", std=float("nan"))
    assert f(0.04213, "mm", std=0.0) == "0.042 mm"
    flagged = f(12.183, "mm", std=103554.118)
    assert flagged == "12 mm (not determined: σ 1.0e5 mm > value)"
    assert "103554" not in flagged and "±" not in flagged
    assert numbers.undetermined(0.0277, -0.0218) and not numbers.undetermined(0.01, 0.5)
    fixed = numbers.plain(numbers.fix_uncertainties("θ off by -0.0218° ± 0.0277° (0.4 mm); "
                                                    "axis offset 0.93 ± 0.18 mm"))
    assert fixed == "θ off by -0.022° (not determined: σ 0.028° > value) (0.4 mm); " \
                    "axis offset 0.93 ± 0.18 mm"
    assert numbers.plain(numbers.vector([-16.27, 29.71, 85.0], "mm", 1)) == \
        "(-16.3, 29.7, 85.0) mm"
    assert numbers.limit(0.2, "mm") == "0.2\u00a0mm"


def test_headlines_are_sentences_with_units():
    """Each step's headline is a sentence from its summary (known answers), no field names."""
    h = lambda step, s: numbers.plain(headlines.headline(step, s))  # noqa: E731
    assert h("03_collect", {"n_train": 30, "excluded_train": 0, "n_validation": 100,
                            "excluded_validation": 0}) == \
        "30 training poses, 100 hold-out poses, none excluded"
    assert h("06_payload", {"mass_kg": 8.12834, "mass_std_kg": 0.0041,
                            "com_mm": [-16.27, 29.71, 84.99], "com_std_mm": [0.05, 0.06, 0.3]}) \
        == "payload 8.128 kg ± 0.004 kg, COM (-16.3, 29.7, 85.0) mm"
    assert h("04_identify", {"level": "full", "n_params": 24, "validation_mean_mm": 0.0172,
                             "nominal_validation_mean_mm": 0.788, "accuracy_goal_mm": 0.2}) == \
        "hold-out mean error 0.788 mm → 0.017 mm (goal 0.2 mm); level full, 24 parameters"
    assert h("08_validate", {"mean_error_before_mm": 0.904, "mean_error_after_mm": 0.0205,
                             "accuracy_goal_mm": 0.2, "rp_after_mm": 0.0326,
                             "repeatability_goal_mm": 0.05}) == \
        "ISO 9283 mean position error 0.904 mm → 0.021 mm (goal 0.2 mm); repeatability " \
        "0.033 mm (goal 0.05 mm)"
    assert h("02_warmup", {"time_to_warm_min": 66.2, "remaining_drift_mm": 0.0028,
                           "drift_tol_mm": 0.025, "time_constant_min": 38.08,
                           "time_constant_std_min": 3.55}) == \
        "warm 66 min after a cold start, 0.003 mm of drift still to come (tolerance " \
        "0.025 mm); time constant 38 min ± 4 min"
    for text in (h("03_collect", {"n_train": 30, "n_validation": 5}),
                 h("06_payload", {"mass_kg": 8.1, "mass_std_kg": 9.48e-4})):
        assert not check.headline_problems(text), text


IDENT = {"level": "full+compliance", "n_params": 28, "condition_number": 16.5,
         "train_rms_mm": 0.016, "validation_rms_mm": 0.023, "validation_mean_mm": 0.0211,
         "validation_max_mm": 0.050, "nominal_validation_rms_mm": 1.273,
         "nominal_validation_mean_mm": 1.221, "accuracy_goal_mm": 0.2, "meets_goal": True}


@pytest.fixture
def real_cell(tmp_path):
    """A real cell (no virtual seed) where only collect and identify ran, as `calibkit run
    --step collect/identify` leaves it: a goal typed in, a calibrated URDF exported."""
    c = Cell.create(tmp_path / "line7", robot="ur10e")
    c.store_raw("03_collect/measurements/fit.csv", b"q1,x\n0,1\n", source="tracker export")
    c.write_result("03_collect", {"n_train": 30, "excluded_train": 0, "n_validation": 100,
                                  "excluded_validation": 0},
                   inputs=["03_collect/measurements/fit.csv"])
    c.write_result("04_identify", IDENT, data={"validation": {"n": 100, "rms_mm": 0.023},
                                               "nominal_validation": {"n": 100, "max_mm": 2.03}},
                   exports={"calibrated.urdf": b"<robot name='ur10e'/>\n"})
    return c


def test_real_cell_summary_is_not_pass_without_validation(real_cell):
    """Page 1 of a cell without 08_validate says NOT VALIDATED (not PASS), shows accuracy
    before → after on the hold-out poses against the goal, what was not done and why, and the
    calibrated URDF with its short hash."""
    pdf = build_report(real_cell, date=DAY)
    page1 = check.page_texts(pdf)[0]
    assert "NOT VALIDATED" in page1 and "has not been run" in page1
    assert page1.split("NOT VALIDATED")[0].count("PASS") == 0  # the verdict box is not PASS
    assert "1.221 mm 0.021 mm 0.2 mm" in numbers.plain(page1)   # before, after, goal
    assert "100 poses measured but not used to fit" in page1
    assert "08_validate" in page1 and "not done with why" in page1
    assert "not imported: ISO 9283 pose test log" in page1
    assert "instrument not declared" in page1
    urdf = real_cell.step_dir("04_identify") / "calibrated.urdf"
    import hashlib

    assert "steps/04_identify/calibrated.urdf" in page1
    assert hashlib.sha256(urdf.read_bytes()).hexdigest()[:12] in page1
    assert "30 training poses, 100 hold-out poses, none excluded" in numbers.plain(page1)
    assert "Accepted by the customer" in page1  # the whole sign-off block is on page 1
    text = " ".join(check.page_texts(pdf))
    body = text[text.index("Steps not run"):]
    assert "08_validate ISO 9283 validation not imported: ISO 9283 pose test log" in body
    assert "calibkit import CELL validate FILE" in body


def test_stale_step_says_why_on_the_first_page(real_cell):
    """A step whose upstream changed is STALE on page 1 with its direct cause."""
    real_cell.write_result("03_collect", {"n_train": 31, "excluded_train": 0, "n_validation": 100,
                                          "excluded_validation": 0})
    page1 = check.page_texts(build_report(real_cell, date=DAY))[0]
    assert "STALE stale: 03_collect changed since 04_identify ran." in page1
    assert "NOT VALIDATED" in page1 and "Accepted by the customer" in page1


def test_summary_pass_only_with_a_passing_validation(real_cell):
    """With a passing 08_validate the verdict is PASS; a failing one gives FAIL."""
    from calibkit.workflow.report_summary import overall_verdict

    v = {"verdict": "pass", "mean_error_before_mm": 1.2, "mean_error_after_mm": 0.03,
         "accuracy_goal_mm": 0.2, "meets_accuracy_goal": True, "rp_after_mm": 0.02,
         "rp_before_mm": 0.02, "repeatability_goal_mm": 0.05, "meets_repeatability_goal": True}
    real_cell.write_result("08_validate", v)
    assert overall_verdict(real_cell, real_cell.status())[0] == "PASS"
    real_cell.write_result("08_validate", {**v, "verdict": "fail"})
    assert overall_verdict(real_cell, real_cell.status())[0] == "FAIL"
    page1 = check.page_texts(build_report(real_cell, date=DAY))[0]
    assert "FAIL" in page1 and "ISO 9283 pose test" in page1


def test_site_from_cell_yaml_or_command_line(real_cell):
    """Customer / serial / operator come from cell.yaml site: or build_report(site=...)."""
    page1 = check.page_texts(build_report(real_cell, date=DAY))[0]
    assert "not in cell.yaml: fill in" in page1
    page1 = check.page_texts(build_report(real_cell, date=DAY, site={
        "customer": "ACME Gearboxes", "robot_serial": "SN-42", "operator": "J. Smith"}))[0]
    for w in ("ACME Gearboxes", "SN-42", "J. Smith"):
        assert w in page1


def test_cli_report_takes_site_options(real_cell, capsys):
    """`calibkit report CELL --customer/--serial/--operator` fills the first page."""
    from calibkit.workflow import cli

    assert cli.main(["report", str(real_cell.path), "--date", "2025-03-14", "--customer",
                     "Gearbox Works", "--serial", "UR-77", "--operator", "A. Tester"]) == 0
    pdf = capsys.readouterr().out.strip()
    page1 = check.page_texts(pdf)[0]
    assert "Gearbox Works" in page1 and "UR-77" in page1 and "A. Tester" in page1


def test_report_pages_fit_and_read_well(real_cell, cell):
    """On every page: no ink in the side margins, no text run outside the text area or on top
    of another, no field-name headline, no number with an uncertainty larger than itself —
    real and virtual cell."""
    real_cell.store_raw("07_handeye/images/a_very_long_image_file_name_from_the_camera_0001.png",
                        b"x" * 10, source="sample_data/07_handeye/some/deep/folder/of/images")
    for c in (real_cell, cell):
        pdf = build_report(c, date=DAY)
        text = " ".join(check.page_texts(pdf))
        assert check.margin_problems(pdf.with_suffix(".typ"), c.path) == []
        assert check.layout_problems(pdf) == []
        assert check.overlap_problems(pdf) == []
        assert check.headline_problems(text) == []
        assert check.number_problems(text) == []


def test_layout_check_catches_overflow(tmp_path):
    """The checks are not blind: a long unbreakable string past the edge and two labels on top
    of each other are found; a plain table passes."""
    src = tmp_path / "x.typ"
    src.write_text('#set page(paper: "a4", margin: 2cm)\n#raw("' + "0123456789abcdef" * 12
                   + '")\n')
    assert check.margin_problems(src, tmp_path)
    pdf = tmp_path / "x.pdf"
    pdf.write_bytes(typst.compile(src.read_bytes(), ignore_system_fonts=True))
    assert check.layout_problems(pdf)
    two = tmp_path / "two.typ"
    two.write_text('#set page(paper: "a4", margin: 2cm)\n#place(dx: 0pt)[overlapping words]'
                   '#place(dx: 30pt)[second label]\n')
    pdf2 = tmp_path / "two.pdf"
    pdf2.write_bytes(typst.compile(two.read_bytes(), ignore_system_fonts=True))
    assert check.overlap_problems(pdf2)
    ok = tmp_path / "ok.typ"
    ok.write_text('#set page(paper: "a4", margin: 2cm)\n#table(columns: 3, [alpha], [beta], '
                  '[gamma σ ± τ])\n')
    pdf3 = tmp_path / "ok.pdf"
    pdf3.write_bytes(typst.compile(ok.read_bytes(), ignore_system_fonts=True))
    assert check.overlap_problems(pdf3) == [] and check.layout_problems(pdf3) == []
    assert check.number_problems("x 12.183 mm ± 103554.118 mm") == ["12.183 mm ± 103554.118"]


def test_status_headlines_are_sentences(real_cell):
    """`calibkit status` prints sentences with units, never field names or a cut "…"."""
    from calibkit.workflow.cli import format_status

    text = numbers.plain(format_status(real_cell))
    assert "30 training poses, 100 hold-out poses, none excluded" in text
    assert "hold-out mean error 1.221 mm → 0.021 mm (goal 0.2 mm)" in text
    assert not check.headline_problems(text)


def test_result_table_for_accept(real_cell):
    """Notebook Accept shows a short table with units, not a raw dict."""
    from calibkit.workflow.notebook import result_table

    t = result_table(real_cell, "04_identify")
    assert t.loc["hold-out error (mean)", "value"] == "0.021 mm"
    assert t.loc["accuracy goal (mean)", "value"] == "0.2 mm"
    assert t.loc["goal met", "value"] == "yes"
    assert "condition_number" not in t.index


# ---- whole reports: a real cell from the samples, the demo -----------------------------------
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _calibkit(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("CALIBKIT_AUTO_ACCEPT", None)
    p = subprocess.run([sys.executable, "-m", "calibkit", *map(str, args)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, f"calibkit {' '.join(map(str, args))}\n{p.stdout}\n{p.stderr}"
    return p.stdout + p.stderr


def _assert_pages_pass(pdf: Path, root: Path) -> list[str]:
    texts = check.page_texts(pdf)
    text = " ".join(texts)
    assert check.layout_problems(pdf) == []
    assert check.overlap_problems(pdf) == []
    assert check.margin_problems(pdf.with_suffix(".typ"), root) == []
    assert check.uncaptioned_figures(pdf.with_suffix(".typ")) == []
    assert check.number_problems(text) == []
    assert check.headline_problems(text) == []
    return texts


def test_real_cell_from_the_samples_collect_and_identify_only(tmp_path):
    """`calibkit new/import/run --step collect/identify/report` on the sample files: every page
    passes the checks; page 1 says NOT VALIDATED, names the customer, shows the hold-out
    accuracy against the goal and the instrument, and lists the six steps not run."""
    c = tmp_path / "line7"
    S = ROOT / "sample_data" / "03_collect"
    _calibkit("new", c, "--robot", "ur10e", "--goal-mm", "0.2", "--instrument", "laser_tracker",
              "--instrument-mpe-um", "15", "--instrument-mpe-um-per-m", "6", "--payload-kg",
              "2.0", "--payload-com-mm=0,0,50", "--customer", "ACME", "--serial", "UR-0001",
              "--operator", "E. Engineer")
    _calibkit("import", c, "collect", S / "ur10e_seed7_fit.csv", "--role", "train")
    _calibkit("import", c, "collect", S / "ur10e_seed7_holdout.csv", "--role", "validation")
    out = _calibkit("run", c, "--step", "collect", "--smoke")
    out += _calibkit("run", c, "--step", "identify", "--smoke")
    assert "pages)" in out  # calibkit run prints the page count
    pdf = c / "report" / "report.pdf"
    texts = _assert_pages_pass(pdf, c)
    page1 = numbers.plain(texts[0])
    assert "NOT VALIDATED" in page1 and "ACME" in page1 and "UR-0001" in page1
    assert "30 training poses, 100 hold-out poses, none excluded" in page1
    assert "100 poses measured but not used to fit" in page1 and "laser tracker" in page1
    assert page1.count("NOT RUN") == 6 and "Accepted by the customer" in page1
    side = json.loads((c / "report" / "provenance.json").read_text())
    paths = [f["path"] for f in side["files"]]
    assert len(paths) == len(set(paths)) and "steps/04_identify/calibrated.urdf" in paths


@pytest.mark.slow
def test_demo_report_every_page_passes(tmp_path):
    """The demo (every notebook on the virtual cell, smoke sizes): every page of its report
    passes the checks, page 1 is PASS with the ISO 9283 numbers, `demo` prints the page count."""
    out = _calibkit("demo", "--out", tmp_path / "demo", "--smoke")
    assert re.search(r"\(\d+ pages; full hashes in provenance.json\)", out)
    c = tmp_path / "demo" / "cell"
    texts = _assert_pages_pass(c / "report" / "report.pdf", c)
    page1 = numbers.plain(texts[0])
    assert "PASS" in page1 and "ISO 9283 pose test (08_validate)" in page1
    assert "virtual cell" in page1 and "Accepted by the customer" in page1
