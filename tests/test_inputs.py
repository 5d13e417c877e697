"""The file boundary's framework: input kinds, `calibkit import`, `acquire`, `calibkit run`'s
step selection and the headless confirmation of safety items."""

from __future__ import annotations

import json
import os

import pytest

from calibkit import inputs
from calibkit.cell import Cell
from calibkit.workflow.cli import main
from calibkit.core.errors import CalibkitError, CellError, DataError


def _read_marks(path):
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    if not lines or lines[0] != "joint,angle_deg":
        raise DataError("Not a marks file (header 'joint,angle_deg').", where=str(path),
                        fix="export the reference-mark readings.")
    return [ln.split(",") for ln in lines[1:]]


@pytest.fixture()
def fake_kinds(monkeypatch):
    """Two kinds of a step with no real inputs of its own (04 reads 03's results)."""
    reg = {k: dict(v) for k, v in inputs._REGISTRY.items()}
    monkeypatch.setattr(inputs, "_REGISTRY", reg)
    monkeypatch.setitem(inputs.STEP_MODULES, "04_identify", "calibkit.core.errors")  # no import side
    inputs.register(
        inputs.InputKind("04_identify", "marks", "reference-mark readings", _read_marks,
                         sniff=lambda p: p.read_text().startswith("joint,angle_deg"),
                         anchor="marks", describe=lambda rows: f"{len(rows)} joints"),
        inputs.InputKind("04_identify", "notes", "a note", lambda p: p.read_text(),
                         sniff=lambda p: p.suffix == ".txt", required=False,
                         roles=("before", "after")))
    return reg


def test_step_names_resolve_and_unknown_ones_list_the_steps():
    assert inputs.step_name("master") == "01_master"
    assert inputs.step_name("08") == "08_validate"
    assert inputs.step_name("tcp") == "05_tcp_frames"
    assert inputs.step_name("07_handeye") == "07_handeye"
    with pytest.raises(CalibkitError, match="Unknown step 'calibrate'.*01_master \\(master\\)"):
        inputs.step_name("calibrate")


def test_import_detects_checks_stores_and_never_overwrites(tmp_path, fake_kinds):
    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    f = tmp_path / "marks.csv"
    f.write_text("joint,angle_deg\nj1,0.01\nj2,-0.02\n")
    assert [k.name for k in inputs.missing(cell, "04")] == ["marks"]
    with pytest.raises(CellError, match="needs reference-mark readings.*calibkit import"):
        inputs.require(cell, "04")
    name, summary = inputs.import_file(cell, "identify", f)
    assert name == "04_identify/marks/marks.csv" and summary == "2 joints"
    assert inputs.import_file(cell, "identify", f)[0] == name  # same file again: no copy
    f.write_text("joint,angle_deg\nj1,0.02\n")  # a second reading under the same file name
    name2, _ = inputs.import_file(cell, "identify", f)
    assert name2 == "04_identify/marks/marks_2.csv"
    assert inputs.inputs(cell, "04", "marks") == [name, name2]  # in the order stored
    info = cell.raw_info(name2)
    assert info["step"] == "04_identify" and info["kind"] == "marks" and "role" not in info
    assert not os.access(cell.path / "raw" / name, os.W_OK) or os.geteuid() == 0
    assert inputs.missing(cell, "04") == []
    rows = {r["kind"]: r for r in inputs.input_rows(cell, "04")}
    assert rows["marks"]["files"] == 2 and rows["notes"]["files"] == 0
    assert rows["marks"]["format"] == "docs/formats/04_identify.md#marks"


def test_import_refuses_bad_files_and_stores_nothing(tmp_path, fake_kinds):
    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    bad = tmp_path / "other.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(DataError, match="does not look like any input.*--kind"):
        inputs.import_file(cell, "04", bad)
    with pytest.raises(DataError, match="Not a marks file"):
        inputs.import_file(cell, "04", bad, kind_name="marks")
    with pytest.raises(DataError, match="File not found"):
        inputs.import_file(cell, "04", tmp_path / "nope.csv")
    note = tmp_path / "n.txt"
    note.write_text("x")
    with pytest.raises(CalibkitError, match="Unknown role 'train'.*before, after"):
        inputs.import_file(cell, "04", note, role="train")
    with pytest.raises(CalibkitError, match="reads no input kind 'tracker'"):
        inputs.import_file(cell, "04", note, kind_name="tracker")
    assert inputs.inputs(cell, "04") == []
    name, _ = inputs.import_file(cell, "04", note, role="after")
    assert inputs.inputs(cell, "04", "notes", role="after") == [name]
    assert inputs.inputs(cell, "04", "notes", role="before") == []


def test_acquire_on_a_real_cell_imports_or_names_the_missing_input(tmp_path, fake_kinds):
    from calibkit.workflow.acquire import acquire

    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    with pytest.raises(CellError, match="04_identify needs reference-mark readings.*calibkit "
                                        "import .* identify FILE --kind marks"):
        acquire(cell, "04")
    f = tmp_path / "m.csv"
    f.write_text("joint,angle_deg\nj1,0\n")
    got = acquire(cell, "04", files={"marks": f})
    assert got.latest("marks").name == "m.csv" and got.new == ["04_identify/marks/m.csv"]
    assert acquire(cell, "04").names["marks"] == ["04_identify/marks/m.csv"]


def test_real_cell_has_no_virtual_operator(tmp_path):
    from calibkit.workflow.virtual import produce

    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    with pytest.raises(CellError, match="real cell.*calibkit import"):
        produce(cell, "01_master")


def test_cli_import_prints_what_is_stored_and_what_is_missing(tmp_path, fake_kinds, capsys):
    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    f = tmp_path / "marks.csv"
    f.write_text("joint,angle_deg\nj1,0.01\n")
    assert main(["import", str(cell.path), "04", str(f)]) == 0
    out = capsys.readouterr().out
    assert "stored raw/04_identify/marks/marks.csv: 1 joints" in out
    assert "has its required inputs" in out
    assert main(["import", str(cell.path), "04", str(tmp_path / "x.csv")]) == 2
    assert "File not found" in capsys.readouterr().err


def test_run_selects_steps_in_checklist_order():
    from calibkit.workflow.run import select_steps

    assert select_steps()[0] == "01_master" and len(select_steps()) == 8
    assert select_steps("identify") == ["04_identify"]
    assert select_steps(from_step="tcp") == ["05_tcp_frames", "06_payload", "07_handeye",
                                             "08_validate"]
    assert "07_handeye" not in select_steps(skip=["handeye"])
    with pytest.raises(CalibkitError, match="not both"):
        select_steps("identify", "tcp")


def test_headless_run_never_ticks_a_real_cells_safety_items_unconfirmed(tmp_path, monkeypatch):
    from calibkit.workflow import ui

    monkeypatch.setenv("CALIBKIT_AUTO_ACCEPT", "1")
    monkeypatch.delenv("CALIBKIT_CONFIRM", raising=False)
    real = Cell.create(tmp_path / "real", robot="ur10e")
    cl = ui.checklist(real, "01_master")
    assert not cl.is_ticked("mechanical_check")  # a safety item: only the operator attests it
    assert cl.is_ticked("marks_clean")  # ticked, and recorded as ticked by the script
    state = json.loads(cl.path.read_text())["items"]
    assert state["marks_clean"]["by"] == "headless" and "mechanical_check" not in state
    with pytest.raises(CalibkitError, match="--confirm mechanical_check --operator"):
        cl.accept(lambda: None)
    monkeypatch.setenv("CALIBKIT_CONFIRM", "mechanical_check")
    monkeypatch.setenv("CALIBKIT_OPERATOR", "A. Engineer")
    cl = ui.checklist(real, "01_master")
    rec = json.loads(cl.path.read_text())["items"]["mechanical_check"]
    assert cl.is_ticked("mechanical_check") and rec["by"] == "operator:A. Engineer"
    assert "confirmed by A. Engineer" in rec["note"]
    virtual = Cell.create(tmp_path / "virtual", robot="ur10e", virtual_seed=1)
    monkeypatch.delenv("CALIBKIT_CONFIRM")
    assert ui.checklist(virtual, "01_master").is_ticked("mechanical_check")


def test_report_says_who_ticked_the_manual_items(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from calibkit.workflow import ui
    from calibkit.workflow.report_builder import _checklists

    monkeypatch.setenv("CALIBKIT_AUTO_ACCEPT", "1")
    monkeypatch.setenv("CALIBKIT_CONFIRM", "all")
    monkeypatch.setenv("CALIBKIT_OPERATOR", "B. Operator")
    real = Cell.create(tmp_path / "real", robot="ur10e")
    ui.checklist(real, "01_master")
    text = _checklists(real, [SimpleNamespace(step="01_master", state="done")])
    assert "2 of 3 manual items were ticked by a script" in text
    assert "Operator, confirmed for a headless run" in text
    assert _checklists(real, [SimpleNamespace(step="01_master", state="not run")]) == ""
