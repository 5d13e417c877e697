"""calibkit.workflow.ui without a browser: construct the widgets, tick, click, reload from disk."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibkit.workflow import ui
from calibkit.core.errors import CalibkitError


@pytest.fixture
def cell(virtual_cell_factory):
    return virtual_cell_factory("ui_cell")


@pytest.fixture(autouse=True)
def interactive(monkeypatch):
    """Tests run as an interactive session unless they say otherwise."""
    monkeypatch.setenv("CALIBKIT_AUTO_ACCEPT", "0")


def _writer(cell, step="01_master"):
    calls = []

    def write():
        calls.append(1)
        cell.write_result(step, {"ok": True})
        return {"ok": True}
    return write, calls


def test_every_step_has_a_checklist_with_manual_and_known_items():
    """Every step notebook gates its result with a checklist, with unique keys."""
    from calibkit.cell import STEPS

    assert set(ui.STEP_CHECKLISTS) == set(STEPS)
    for step, items in ui.STEP_CHECKLISTS.items():
        keys = [i.key for i in items]
        assert len(keys) == len(set(keys)), step
    texts = [i.text for i in ui.STEP_CHECKLISTS["01_master"]]
    assert any("no loose bolts" in t for t in texts)


def test_accept_stays_disabled_until_every_manual_item_is_ticked(cell):
    """The button is disabled, a click does nothing; ticking the last item enables it."""
    cl = ui.Checklist(cell, "01_master")
    write, calls = _writer(cell)
    gate = cl.accept(write, verdicts={"mastered": True})
    assert gate.button.disabled and not gate.allowed
    gate.button.click()
    assert calls == [] and not cell.has_result("01_master")
    boxes = [cl._boxes[i.key] for i in cl.items]
    for box in boxes[:-1]:
        box.value = True  # as the engineer's click in the browser does
        assert gate.button.disabled
    boxes[-1].value = True
    assert not gate.button.disabled
    gate.button.click()
    assert calls == [1] and cell.has_result("01_master") and gate.done
    assert gate.button.disabled  # accepted once
    gate.button.click()
    assert calls == [1]


def test_a_failing_verdict_keeps_accept_disabled(cell):
    """All items ticked but a verdict false: no write; the blocker names the verdict."""
    cl = ui.Checklist(cell, "01_master")
    for it in cl.items:
        cl.tick(it.key)
    write, calls = _writer(cell)
    gate = cl.accept(write, verdicts={"every joint within tolerance": False})
    assert gate.button.disabled
    gate.button.click()
    assert calls == []
    assert gate.blockers() == ["verdict failed: every joint within tolerance"]
    assert "every joint within tolerance" in gate.to_html() and "not accepted" in repr(gate)


def test_ticks_survive_reopening(cell):
    """checklist.json keeps the ticks and the acceptance; a new Checklist shows them again."""
    cl = ui.Checklist(cell, "02_warmup")
    cl._boxes["started_cold"].value = True
    cl2 = ui.Checklist(cell, "02_warmup")
    assert cl2._boxes["started_cold"].value is True
    assert cl2._boxes["warmup_cycle"].value is False
    assert cl2.missing() == [ui.STEP_CHECKLISTS["02_warmup"][1].text]
    cl2._boxes["warmup_cycle"].value = True
    write, calls = _writer(cell, "02_warmup")
    cl2.accept(write, verdicts={"warm": True}).button.click()
    state = json.loads((cell.path / "steps" / "02_warmup" / "checklist.json").read_text())
    assert state["items"]["started_cold"]["by"] == "engineer"
    assert state["accepted"]["verdicts"] == {"warm": True}
    unticked = ui.Checklist(cell, "02_warmup")
    unticked._boxes["started_cold"].value = False
    assert not ui.Checklist(cell, "02_warmup").is_ticked("started_cold")


def test_headless_ticks_manual_items_with_a_note_and_clicks_accept(cell, monkeypatch):
    """CALIBKIT_SMOKE set (no CALIBKIT_AUTO_ACCEPT): manual items ticked with the headless
    note, the result written without a click."""
    monkeypatch.delenv("CALIBKIT_AUTO_ACCEPT")
    monkeypatch.setenv("CALIBKIT_SMOKE", "0")
    assert ui.headless()
    cl = ui.checklist(cell, "06_payload")
    write, calls = _writer(cell, "06_payload")
    gate = cl.accept(write, verdicts={"physically consistent": True})
    assert calls == [1] and gate.done
    state = json.loads(cl.path.read_text())
    assert {v["note"] for v in state["items"].values()} == {ui.HEADLESS_NOTE}
    assert state["accepted"]["headless"] is True


def test_headless_refuses_a_failing_verdict_with_a_message(cell):
    """A blocked gate in a headless run raises, naming the failing verdict; nothing written."""
    cl = ui.Checklist(cell, "06_payload", auto_accept=True)
    write, calls = _writer(cell, "06_payload")
    with pytest.raises(CalibkitError, match="verdict failed: physically consistent"):
        cl.accept(write, verdicts={"physically consistent": False})
    assert calls == [] and not cell.has_result("06_payload")


def test_environment_decides_headless(monkeypatch):
    """AUTO_ACCEPT wins; otherwise any CALIBKIT_SMOKE means the harness; nothing: interactive."""
    monkeypatch.setenv("CALIBKIT_AUTO_ACCEPT", "1")
    assert ui.headless()
    monkeypatch.setenv("CALIBKIT_AUTO_ACCEPT", "0")
    monkeypatch.setenv("CALIBKIT_SMOKE", "1")
    assert not ui.headless()
    monkeypatch.delenv("CALIBKIT_AUTO_ACCEPT")
    monkeypatch.delenv("CALIBKIT_SMOKE")
    assert not ui.headless()


def test_instrument_ratio_is_computed_from_instruments_and_tolerances(cell):
    """15 µm + 6 µm/m at 3 m = 33 µm MPE = 16.5 µm RMS: 0.2 mm goal is 12×; 0.1 mm is 6×."""
    ratio, rms_mm = ui.instrument_accuracy_ratio(cell, 3.0)
    assert rms_mm == pytest.approx(0.0165) and ratio == pytest.approx(0.2 / 0.0165)
    cl = ui.Checklist(cell, "03_collect", range_m=3.0)
    assert cl.is_ticked("instrument_ratio")
    cell.config["tolerances"]["accuracy_goal_mm"] = 0.1
    cl.update(range_m=3.0)
    assert not cl.is_ticked("instrument_ratio")
    assert "6.1×" in cl.rows()[1]["note"]
    with pytest.raises(CalibkitError, match="automatic"):
        cl.tick("instrument_ratio")


def test_holdout_item_catches_a_fitted_pose(cell):
    """Hold-out poses equal to a fitting pose untick 'validation poses not used to fit'."""
    rng = np.random.default_rng(0)
    q_fit, q_test = rng.uniform(-3, 3, (30, 6)), rng.uniform(-3, 3, (10, 6))
    cl = ui.Checklist(cell, "04_identify")
    assert cl.rows()[0]["state"] == "pending" and not cl.is_ticked("holdout_not_fitted")
    cl.update(q_fit=q_fit, q_test=q_test, condition_number=50.0)
    assert cl.is_ticked("holdout_not_fitted") and cl.is_ticked("condition_checked")
    cl.update(q_test=np.vstack([q_test, q_fit[3]]), condition_number=5e3)
    assert not cl.is_ticked("holdout_not_fitted") and not cl.is_ticked("condition_checked")
    assert "1 of 11 hold-out poses were used to fit" in cl.rows()[0]["note"]


def test_touch_angle_item_reads_the_tcp_result(cell):
    """'touches ≥ 45° apart' from the fit's facts, or from the stored 05 result."""
    cl = ui.Checklist(cell, "05_tcp_frames", min_angle_deg=30.0)
    assert not cl.is_ticked("touch_angles")
    cell.write_result("05_tcp_frames", {"min_angle_deg": 52.0})
    assert ui.Checklist(cell, "05_tcp_frames").is_ticked("touch_angles")


def test_static_fallbacks_show_the_items(cell):
    """The display bundle has the widget, a static HTML table and plain text."""
    cl = ui.Checklist(cell, "01_master")
    cl.tick("marks_clean", note="checked by JD")
    bundle = cl._repr_mimebundle_()
    assert "application/vnd.jupyter.widget-view+json" in bundle
    assert "no loose bolts" in bundle["text/html"] and "checked by JD" in bundle["text/html"]
    assert "[✔] Reference marks" in bundle["text/plain"]
    assert "[✘] Mechanical check" in repr(cl)


def test_dashboard_lists_every_step_with_state_numbers_and_next_action(cell):
    """Done / not run / stale rows, headline numbers, verdicts, the next action."""
    from calibkit.cell import STEPS

    d = ui.dashboard(cell)
    assert [r["step"] for r in d.rows] == STEPS and {r["state"] for r in d.rows} == {"not run"}
    assert "run notebooks/01_master.ipynb" in d.to_html()
    cell.write_result("01_master", {"mastered": True, "residual_zero_error_deg": 0.0144,
                                    "joints_corrected": 1})
    cell.write_result("02_warmup", {"warm": True, "time_to_warm_min": 65.0})
    cell.write_result("01_master", {"mastered": True, "residual_zero_error_deg": 0.01})
    d = ui.dashboard(cell)
    rows = {r["step"]: r for r in d.rows}
    assert rows["01_master"]["state"] == "done"
    assert rows["01_master"]["headline"] == ("zero error 0.0100° after correcting the joints out "
                                             "of tolerance")
    assert "mastered=True" in rows["01_master"]["verdicts"]
    assert rows["02_warmup"]["state"] == "stale" and "01_master changed" in rows["02_warmup"]["reason"]
    assert "02_warmup" in d.next_action and "next: run notebooks/02_warmup" in repr(d)
    bundle = d._repr_mimebundle_()
    assert "<table" in bundle["text/html"] and "warm 65 min after a cold start" in bundle["text/html"]
    assert d.widget.value == d.to_html()


def test_gate_static_view_shows_the_final_checklist(cell):
    """The Accept cell's static HTML/text carries the checklist as it was when accepted."""
    cl = ui.Checklist(cell, "05_tcp_frames", auto_accept=True)
    gate = cl.accept(lambda: None, verdicts={"touches": True}, min_angle_deg=52.0)
    assert gate.done
    assert "smallest angle between two touches 52.0°" in gate.to_html()
    assert "[✔] Touches ≥ 45° apart" in repr(gate) and "accepted" in repr(gate)


def test_handeye_rotation_diversity_item_follows_the_diagnostics(tmp_path):
    """The hand-eye checklist's automatic item is ticked for diverse poses, not for one axis."""
    import numpy as np

    from calibkit.steps import handeye
    from calibkit.cell import Cell
    from calibkit.core.kinematics import load_model

    cell = Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=1)
    m = load_model("ur10e")
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, size=(8, 6))
    one_axis = np.repeat(q[:1], 8, axis=0)
    one_axis[:, -1] += np.linspace(-1, 1, 8)
    ck = ui.checklist(cell, "07_handeye")
    ck.update(motion_diagnostics=handeye.diagnose_motions(m.fk(q)))
    assert ck.is_ticked("rotation_diversity")
    ck.update(motion_diagnostics=handeye.diagnose_motions(m.fk(one_axis)))
    assert not ck.is_ticked("rotation_diversity")
    assert "Poses rotate about several well-separated axes (≥ 30°)" in ck.missing()


def test_ticks_for_earlier_inputs_must_be_reconfirmed(cell):
    """Tick and accept 04; re-collect 03: on reopening, the old ticks show as 'ticked for
    earlier data', Accept is disabled; re-ticking enables it. Headless re-ticks by itself."""
    cell.write_result("03_collect", {"n_train": 40})
    cl = ui.Checklist(cell, "04_identify", items=ui.STEP_CHECKLISTS["04_identify"][2:])
    cl.tick("parameters_plausible", note="checked by JD")
    write, calls = _writer(cell, "04_identify")
    gate = cl.accept(write, verdicts={"meets goal": True})
    assert not gate.button.disabled
    gate.button.click()
    assert calls == [1]
    assert ui.dashboard(cell).rows[3]["checklist"] == "accepted"

    cl2 = ui.Checklist(cell, "04_identify", items=ui.STEP_CHECKLISTS["04_identify"][2:])
    assert cl2.is_ticked("parameters_plausible")  # nothing upstream changed: still counts

    cell.write_result("03_collect", {"n_train": 41})  # re-collected: 04 now sees other data
    cl3 = ui.Checklist(cell, "04_identify", items=ui.STEP_CHECKLISTS["04_identify"][2:])
    assert not cl3.is_ticked("parameters_plausible")
    assert cl3.ticked_for_earlier_data("parameters_plausible")
    assert cl3._boxes["parameters_plausible"].value is False
    row = cl3.rows()[0]
    assert row["state"] == "↻"
    assert row["note"].startswith("ticked for earlier data — re-confirm") and "JD" in row["note"]
    write, calls = _writer(cell, "04_identify")
    gate3 = cl3.accept(write, verdicts={"meets goal": True})
    assert gate3.button.disabled
    assert gate3.blockers() == ["ticked for earlier data, re-confirm: "
                                + ui.STEP_CHECKLISTS["04_identify"][2].text]
    gate3.button.click()
    assert calls == []
    assert ui.dashboard(cell).rows[3]["checklist"] == "accepted for earlier data"
    cl3._boxes["parameters_plausible"].value = True  # the engineer re-ticks in the browser
    assert not gate3.button.disabled
    gate3.button.click()
    assert calls == [1] and ui.dashboard(cell).rows[3]["checklist"] == "accepted"
    state = json.loads(cl3.path.read_text())
    assert state["items"]["parameters_plausible"]["inputs"] == cell.inputs_fingerprint("04_identify")

    cell.write_result("03_collect", {"n_train": 42})
    auto = ui.Checklist(cell, "04_identify", items=ui.STEP_CHECKLISTS["04_identify"][2:],
                        auto_accept=True)
    write, calls = _writer(cell, "04_identify")
    assert auto.accept(write, verdicts={"meets goal": True}).done and calls == [1]
    assert json.loads(auto.path.read_text())["items"]["parameters_plausible"]["note"] \
        == ui.HEADLESS_NOTE


def test_inputs_fingerprint_follows_upstream_results_and_model(cell):
    """The fingerprint changes with a prerequisite's result, not with an unrelated step's."""
    fp0 = cell.inputs_fingerprint("04_identify")
    cell.write_result("06_payload", {"mass_kg": 8.1})  # not an input of 04
    assert cell.inputs_fingerprint("04_identify") == fp0
    cell.write_result("01_master", {"mastered": True})  # optional input of 04
    fp1 = cell.inputs_fingerprint("04_identify")
    assert fp1 != fp0
    assert cell.inputs_fingerprint("01_master") == cell.inputs_fingerprint("01_master")
