"""Training courses: sealed trainee cells, findings, grading against the truth (issue 20)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from calibkit.cell import Cell
from calibkit.workflow.cli import format_status, main
from calibkit.workflow.course import findings as fnd
from calibkit.workflow.course.cells import new_course, parse_faults
from calibkit.workflow.course.grading import grade_course
from calibkit.workflow.course.key import KEY_ENV, new_key, seal, unseal
from calibkit.core.errors import CellError, DataError
from calibkit.workflow.scenarios import SCENARIOS, apply_to_vcell, faults_of

ROOT = Path(__file__).resolve().parents[1]


def _leaks(entry) -> list[str]:
    """Strings a trainee must not find: scenario names, the seed, the faults' sizes."""
    out = [r"\bseed\b", *SCENARIOS, *(f["cause"] for f in entry["faults"])]
    out += [rf"(?<![\d.]){entry['robot_seed']}(?![\d.])"]
    for f in entry["faults"]:
        for v in (f["size"] or {}).values():
            for x in np.atleast_1d(v):  # the drawn numbers (not small whole ones: joint 2)
                digits = f"{abs(x):g}".replace(".", "").lstrip("0")
                if x != int(x) and len(digits) >= 2:
                    out.append(rf"(?<![\d.]){re.escape(f'{x:g}')}(?!\d)")
    return out


def test_key_seals_and_refuses_another_key():
    k = new_key()
    tok = seal(k, {"seed": 7, "faults": [{"name": "bad_tcp"}]})
    assert "bad_tcp" not in tok and "7" not in tok.split(".")[0]
    assert unseal(tok, k)["seed"] == 7
    with pytest.raises(CellError, match="does not open"):
        unseal(tok, new_key())
    with pytest.raises(CellError, match="not a course token"):
        unseal("seed 7", k)


def test_parse_faults():
    assert parse_faults("none,one,two")[0] == [0, 1, 2]
    assert parse_faults("bad_tcp") == ([1], ["bad_tcp"])
    with pytest.raises(DataError, match="unknown scenarios"):
        parse_faults("one,bad_tcpp")
    with pytest.raises(DataError, match="at least two"):
        parse_faults("two,bad_tcp")


def test_course_new_reveals_nothing_to_the_trainees(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv(KEY_ENV, raising=False)
    course = tmp_path / "course"
    assert main(["course", "new", str(course), "--trainees", "3", "--seed", "5"]) == 0
    key = json.loads((course / "trainer" / "key.json").read_text())
    assert len(key["trainees"]) == 3
    assert sorted(len(e["faults"]) for e in key["trainees"]) == [0, 1, 2]  # one of each
    seeds = {e["robot_seed"] for e in key["trainees"]}
    assert len(seeds) == 3
    for e in key["trainees"]:
        folder = course / e["cell"]
        cell = Cell.open(folder)
        assert cell.sealed and cell.scenario is None and cell.virtual_seed == e["robot_seed"]
        assert set(yaml.safe_load((folder / "cell.yaml").read_text())["virtual"]) == {"sealed"}
        texts = {str(p): p.read_bytes().decode("utf-8", "replace")
                 for p in folder.rglob("*") if p.is_file()}
        texts["status"] = format_status(cell)
        for pat in _leaks(e):
            hits = [n for n, t in texts.items() if re.search(pat, t)]
            assert not hits, (pat, hits)
        # the producers see the faults (unsealed with the course key)
        assert [(sc.name, size) for sc, size in faults_of(cell)] == [
            (f["name"], f["size"]) for f in e["faults"]]
    # a drawn wrong zero moves the true robot's joint zero by the drawn angle
    from calibkit.sim import VirtualCell

    e = next((e for e in key["trainees"] if any(f["name"] == "wrong_zero" for f in e["faults"])),
             None)
    if e is not None:
        size = next(f["size"] for f in e["faults"] if f["name"] == "wrong_zero")
        cell = Cell.open(course / e["cell"])
        v = apply_to_vcell(cell, VirtualCell(cell.model(), seed=cell.virtual_seed))
        assert np.rad2deg(v.robot.zero_offsets[size["joint"]]) == pytest.approx(size["shift_deg"])
    # without the key (the trainer folder taken away), the robot cannot be opened
    moved = tmp_path / "elsewhere"
    (course / "trainer").rename(moved)
    with pytest.raises(CellError, match="course key is not found"):
        _ = Cell.open(course / key["trainees"][0]["cell"]).virtual_seed
    monkeypatch.setenv(KEY_ENV, str(moved / "course.key"))
    assert Cell.open(course / key["trainees"][0]["cell"]).virtual_seed == \
        key["trainees"][0]["robot_seed"]
    # a second `course new` on the same folder would orphan the cells: refused
    (moved).rename(course / "trainer")
    assert main(["course", "new", str(course), "--trainees", "3"]) == 2
    assert "already exists" in capsys.readouterr().err


def test_sealed_wrong_declarations_read_as_the_cells_own(tmp_path):
    key = new_course(tmp_path / "c", 1, faults="bad_tcp", seed=2)
    size = key["trainees"][0]["faults"][0]["size"]
    cell = Cell.open(tmp_path / "c" / key["trainees"][0]["cell"])
    d = cell.declared_tool()
    from calibkit.sim.tool import TCP_XYZ_MM

    assert np.allclose(np.subtract(d["tcp_xyz_mm"], TCP_XYZ_MM), size["offset_mm"], atol=0.01)
    assert "scenario" not in d["source"]


def test_findings_record_and_refusals(tmp_path, capsys):
    cell = Cell.create(tmp_path / "cell", robot="ur10e", virtual_seed=7)
    with pytest.raises(DataError, match="Unknown cause"):
        fnd.parse({"cause": "gremlins"})
    with pytest.raises(DataError, match="three parts"):
        fnd.parse("looks fine")
    assert main(["findings", str(cell.path), "master", "--saw", "elbow off", "--cause",
                 "joint_zero", "--action", "corrected"]) == 0
    rec = fnd.read(cell, "01_master")
    assert rec["cause"] == "joint_zero" and rec["saw"] == "elbow off" and rec["current"]
    assert main(["findings", str(cell.path), "master", "--cause", "gremlins"]) == 2


def test_findings_go_with_the_accepted_result(tmp_path, monkeypatch):
    """Checklist.accept(findings=...): checked before, written only once the result is."""
    from calibkit.workflow import ui

    monkeypatch.setenv("CALIBKIT_AUTO_ACCEPT", "0")
    cell = Cell.create(tmp_path / "cell", robot="ur10e", virtual_seed=7)
    cl = ui.Checklist(cell, "01_master")
    with pytest.raises(DataError, match="Unknown cause"):
        cl.accept(lambda: None, findings="a; gremlins; b")

    def write():
        cell.write_result("01_master", {"ok": True})

    gate = cl.accept(write, verdicts={"mastered": True},
                     findings="elbow 0.2 deg off; joint_zero; entered the correction")
    assert fnd.read(cell, "01_master") is None  # not accepted yet
    for it in cl.items:
        if it.manual:
            cl._boxes[it.key].value = True
    gate.button.click()
    rec = fnd.read(cell, "01_master")
    assert rec["cause"] == "joint_zero" and rec["action"] == "entered the correction"
    assert rec["current"] and rec["result_sha256"] == cell._result_sha("01_master")
    cell.write_result("01_master", {"ok": False})  # the step re-run: the findings are old
    assert not fnd.read(cell, "01_master")["current"]


def test_status_of_a_course_cell_needs_no_key(tmp_path, monkeypatch):
    monkeypatch.delenv(KEY_ENV, raising=False)
    key = new_course(tmp_path / "c", 1, faults="one,cold_robot", seed=4)
    (tmp_path / "c" / "trainer" / "course.key").unlink()
    text = format_status(Cell.open(tmp_path / "c" / key["trainees"][0]["cell"]))
    assert "virtual, training course" in text and "cold_robot" not in text


def test_a_declared_remedy_is_graded_as_applied(tmp_path):
    """wrong_payload: found at 06 and the true payload declared in cell.yaml `tool:` → applied;
    the declaration then reads as the trainee's (cell.yaml), not the fault's."""
    from calibkit.workflow.course.cells import load_key
    from calibkit.workflow.course.grading import grade_trainee
    from calibkit.sim.dynamics import demo_tool

    course = tmp_path / "c"
    key = new_course(course, 1, faults="wrong_payload", seed=6)
    e = key["trainees"][0]
    cell = Cell.open(course / e["cell"])
    wrong = cell.declared_tool()["mass_kg"]
    true = demo_tool(e["robot_seed"])
    assert abs(wrong - true["mass_kg"]) >= 1.4
    fnd.record(cell, "06_payload", "identified mass far from the declared; payload_declared; "
               "declared the identified payload")
    g = grade_trainee(course, e)["faults"][0]
    assert g["found"] and g["on_time"] and g["applied"] is False
    cfg = yaml.safe_load((cell.path / "cell.yaml").read_text())
    cfg["tool"] = {"mass_kg": round(float(true["mass_kg"]), 2),
                   "com_mm": (np.asarray(true["com"]) * 1e3).round(1).tolist()}
    (cell.path / "cell.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert grade_trainee(course, load_key(course)["trainees"][0])["faults"][0]["applied"] is True
    assert Cell.open(cell.path).declared_tool()["source"] == "cell.yaml"


def _run(cell_path, monkeypatch, steps=None):
    from calibkit.workflow.run import run_cell

    monkeypatch.setenv("PYTHONPATH", str(ROOT))  # the kernels import this checkout's calibkit
    run_cell(cell_path, steps, smoke=True, confirm=["all"], report=False, echo=lambda *a, **k: None)


def test_grading_a_headless_course(tmp_path, monkeypatch, capsys):
    """Trainee 1 (robot 7, joint 1's zero off by -0.394°) runs every notebook and writes the
    mastering finding; trainee 2 (fault-free) runs 01 and raises a false alarm there."""
    monkeypatch.delenv(KEY_ENV, raising=False)
    course = tmp_path / "course"
    key = new_course(course, 2, faults="none,one,wrong_zero", seed=1, robot_seeds=[7, 4978])
    t1, t2 = key["trainees"]
    assert t1["robot_seed"] == 7 and [f["name"] for f in t1["faults"]] == ["wrong_zero"]
    assert t1["faults"][0]["size"] == {"joint": 0, "shift_deg": -0.394} and not t2["faults"]
    c1, c2 = course / t1["cell"], course / t2["cell"]
    _run(c1, monkeypatch)
    _run(c2, monkeypatch, ["01_master"])
    # after the run: neither status nor the report names the fault or the robot's seed
    import datetime

    from calibkit.workflow.report_builder import report_source

    for text in (format_status(Cell.open(c1)),
                 report_source(Cell.open(c1), datetime.date(2026, 12, 20))[0]):
        assert "wrong_zero" not in text and not re.search(r"seed\W*7\b", text)
    # what the trainee's mastering saw: joint 1 corrected by the drawn angle
    m = Cell.open(c1).read_result("01_master").data
    assert abs(np.rad2deg(m["corrections_rad"][0])) == pytest.approx(0.394, abs=0.02)
    main(["findings", str(c1), "master", "--saw", "shoulder_pan 0.39 deg off at the marks",
          "--cause", "joint_zero", "--action", "entered the correction, marks re-checked"])
    main(["findings", str(c2), "master", "--saw", "wrist 3 looks odd", "--cause",
          "joint_zero", "--action", "re-mastered"])
    assert main(["course", "grade", str(course), "--date", "2026-12-20"]) == 0
    printed = capsys.readouterr().out
    assert "trainee_01" in printed and "where the class struggled" in printed
    res = grade_course(course, pdf=False)
    g = {x["name"]: x for x in res["grades"]}
    f1 = g["trainee_01"]["faults"][0]
    assert f1["found"] and f1["on_time"] and f1["shown"] and f1["applied"]
    assert not g["trainee_01"]["false_alarms"]
    fin = g["trainee_01"]["final"]
    assert fin["kinematic"]["value"] < 0.05 and fin["kinematic"]["ok"]   # true error, mm
    assert fin["tcp"]["value"] < 1.0 and fin["payload"]["value"] < 0.1
    assert g["trainee_01"]["passed"] and g["trainee_01"]["rank"] == 1
    assert [a["step"] for a in g["trainee_02"]["false_alarms"]] == ["01_master"]
    assert not g["trainee_02"]["passed"]
    assert (course / "trainer" / "grading" / "grades.pdf").read_bytes()[:4] == b"%PDF"
    csv = (course / "trainer" / "grading" / "grades.csv").read_text()
    assert csv.splitlines()[0].startswith("rank,trainee,score,passed")
    assert any("false alarms: 01_master ×1" in s for s in res["summary"])
    # ignoring what the step showed: trainee 1 writes "nothing wrong" at 01 instead
    main(["findings", str(c1), "master", "--saw", "all fine", "--cause", "none"])
    g1 = grade_trainee_of(course, "trainee_01")
    assert not g1["faults"][0]["found"] and g1["faults"][0]["ignored"] and not g1["passed"]


def grade_trainee_of(course, name):
    from calibkit.workflow.course.cells import load_key
    from calibkit.workflow.course.grading import grade_trainee

    entry = next(e for e in load_key(course)["trainees"] if e["name"] == name)
    return grade_trainee(course, entry)


def test_a_session_fault_strikes_the_collect_session_only(tmp_path):
    """tracker_bumped / loose_target happen during Collect's session, not in 02's warm-up run
    (which spans the same cell time from a cold start)."""
    from calibkit.workflow.scenarios import apply_scenario, open_virtual_cell
    from calibkit.workflow.virtual.collect import measure

    for name in ("tracker_bumped", "loose_target"):
        cell = Cell.create(tmp_path / name, robot="ur10e", virtual_seed=7)
        apply_scenario(cell, name)
        vc = open_virtual_cell(cell)  # what 01, 02, 05-08 measure with
        vc.wait(3 * 3600.0)
        vc.measure_poses(vc.random_reachable_poses(2, rng=np.random.default_rng(0)))
        assert [e for e in vc.scenario_events if e["kind"] == "scenario"] == []
        vc2 = open_virtual_cell(cell)
        rng = np.random.default_rng(1)
        plans = {"train": vc2.random_reachable_poses(30, rng=rng)}
        got = {}

        def spy(vcell):  # the Collect operator's own cell, with its session's fault
            got["v"] = vcell
            return vcell
        import calibkit.workflow.scenarios as sc_mod
        orig = sc_mod.apply_to_vcell
        try:
            sc_mod.apply_to_vcell = lambda c, v, session=None: spy(orig(c, v, session=session))
            measure(cell, plans)
        finally:
            sc_mod.apply_to_vcell = orig
        assert [e["name"] for e in got["v"].scenario_events] == [name]
