"""Tamper evidence per step (issue 18, class 5) on a real cell built from the recorded samples.

The cell is made the way a commissioning engineer makes one (``calibkit new``, ``calibkit import``
of ``sample_data/``, ``calibkit run --smoke --confirm all``; the fixture of
``tests/test_real_cell_e2e.py``). Then, for each of the eight steps, on a copy of the cell: its
``result.json`` or one of its exports is edited by hand → ``Cell.read_result`` refuses naming the
file, ``calibkit status`` says the step is tampered and names the file, later steps are stale;
and the PDF report of a cell whose every result was edited shows no result as valid.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from calibkit.cell import STEPS, Cell
from calibkit.core.errors import CellError
from test_real_cell_e2e import real_cell as _built_cell  # noqa: F401 (module-scoped)


@pytest.fixture(scope="module")
def real_cell(request):
    """The e2e cell; ``CALIBKIT_TAMPER_CELL``: a copy of one built before (to iterate)."""
    import os

    if os.environ.get("CALIBKIT_TAMPER_CELL"):
        return Path(os.environ["CALIBKIT_TAMPER_CELL"]), ""
    return request.getfixturevalue("_built_cell")


def _exports(cell_dir: Path, step: str) -> list[str]:
    seal = json.loads((cell_dir / "steps" / step / "seal.json").read_text())
    return sorted(n for n in seal["files"] if n != "result.json")


def test_every_step_is_sealed(real_cell):
    c, _ = real_cell
    cell = Cell.open(c)
    assert {r.step: r.state for r in cell.status()} == {s: "done" for s in STEPS}
    for step in STEPS:
        seal = json.loads((c / "steps" / step / "seal.json").read_text())
        assert "result.json" in seal["files"], step
    assert _exports(c, "04_identify"), "the calibrated model files are sealed"


def _edit(path: Path) -> None:
    if path.name == "result.json":
        rec = json.loads(path.read_text())
        rec["summary"]["edited_by_hand"] = True
        path.write_text(json.dumps(rec, indent=1))
    elif path.suffix in (".npz", ".png", ".pdf", ".jpg"):
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0xFF
        path.write_bytes(bytes(data))
    else:
        path.write_bytes(path.read_bytes() + b"\n# edited\n")


CASES = [(s, w) for s in STEPS for w in ("result.json", "export")]


@pytest.mark.parametrize("step,which", CASES)
def test_edited_output_is_named(real_cell, tmp_path, capsys, step, which):
    from calibkit.workflow.cli import main as cli

    src, _ = real_cell
    c = tmp_path / "cell"
    shutil.copytree(src, c, symlinks=True)
    if which == "export":
        names = _exports(c, step)
        if not names:
            pytest.skip(f"{step} writes no export besides result.json")
        name = names[-1]  # the model files of 04_identify, else the arrays file
    else:
        name = "result.json"
    _edit(c / "steps" / step / name)
    cell = Cell.open(c)
    with pytest.raises(CellError) as e:
        cell.read_result(step)
    assert f"steps/{step}/{name} was changed" in str(e.value), str(e.value)
    assert "What to do:" in str(e.value)
    rows = {r.step: r for r in cell.status()}
    assert rows[step].state == "stale" and rows[step].reason.startswith("Tampered"), rows[step]
    assert name in rows[step].reason
    assert [r for r in rows.values() if r.state == "done" and step in (r.reason or "")] == []
    assert cli(["status", str(c)]) == 0
    out = capsys.readouterr().out
    assert "Tampered" in out and name in out, out


@pytest.mark.parametrize("step,name", [("05_tcp_frames", "touch_plan.csv"),
                                       ("05_tcp_frames", "rotate_about_tcp.csv"),
                                       ("08_validate", "iso_test.csv"),
                                       ("08_validate", "pose_test_calibrated.script")])
def test_edited_programme_makes_the_result_stale(real_cell, tmp_path, capsys, step, name):
    """The plans and robot programmes a step wrote before its result (the robot ran them) are
    recorded with it: one edited afterwards makes the step stale, naming it."""
    from calibkit.workflow.cli import main as cli

    src, _ = real_cell
    c = tmp_path / "cell"
    shutil.copytree(src, c, symlinks=True)
    assert name in json.loads((c / "steps" / step / "result.json").read_text())[
        "provenance"]["programmes"]
    _edit(c / "steps" / step / name)
    cell = Cell.open(c)
    cell.read_result(step)  # still readable: the result itself is as written
    row = {r.step: r for r in cell.status()}[step]
    assert row.state == "stale" and f"steps/{step}/{name} was changed" in row.reason, row
    (c / "steps" / step / name).unlink()
    assert "is missing" in {r.step: r for r in cell.status()}[step].reason
    assert cli(["status", str(c)]) == 0 and name in capsys.readouterr().out


def test_report_of_tampered_cell(real_cell, tmp_path):
    """Every step's result.json edited: the report says so for each, no PASS is shown."""
    from calibkit.workflow.report_builder import build_report

    src, _ = real_cell
    c = tmp_path / "cell"
    shutil.copytree(src, c, symlinks=True)
    for step in STEPS:
        _edit(c / "steps" / step / "result.json")
    pdf = build_report(Cell.open(c), date="2025-01-01")
    pypdf = pytest.importorskip("pypdf")
    text = " ".join(" ".join(p.extract_text() for p in pypdf.PdfReader(pdf).pages).split())
    assert text.count("Tampered") >= len(STEPS), text[:2000]
    assert "PASS" not in text, text[:2000]
