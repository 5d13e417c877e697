"""Tests of the cell folder: config, raw data, atomic step results, provenance, staleness."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest
import yaml

import calibkit.cell as cellmod
from calibkit.cell import PREREQUISITES, SCHEMA, STEPS, Cell, atomic_write_bytes, to_jsonable
from calibkit.core.errors import CellError


@pytest.fixture
def cell(tmp_path):
    return Cell.create(tmp_path / "cell", robot="ur10e", virtual_seed=3)


def _run_chain(cell):
    """01 -> 03 -> 04 -> 08, each recording its upstream automatically."""
    cell.write_result("01_master", {"max_zero_error_deg": 0.013})
    cell.write_result("03_collect", {"n_poses": 60})
    cell.write_result("04_identify", {"rms_mm": 0.042})
    cell.write_result("08_validate", {"ap_mm": 0.08})


def _states(cell):
    return {r.step: r.state for r in cell.status()}


# ---- create / open ----------------------------------------------------------------------------
def test_create_writes_config_and_open_reads_it(cell):
    """A new cell records robot spec, virtual seed and default tolerances, and reopens the same."""
    again = Cell.open(cell.path)
    assert again.robot == {"source": "ur10e", "base_frame": None, "tool_frame": None,
                           "joints": None}
    assert again.virtual_seed == 3
    assert again.tolerances["accuracy_goal_mm"] == 0.2
    assert again.instruments["tracker"]["mpe_um"] == 15.0
    assert all((cell.path / d).is_dir() for d in ("config", "raw", "steps"))


def test_create_copies_model_file(tmp_path):
    """A model file is copied into config/ and the spec refers to the copy."""
    src = tmp_path / "my_robot.urdf"
    src.write_text("<robot name='r'/>")
    cell = Cell.create(tmp_path / "cell", model_file=src, base_frame="base", tool_frame="tool0",
                       joints=["j1", "j2"])
    assert cell.robot["source"] == "config/my_robot.urdf"
    assert (cell.path / "config" / "my_robot.urdf").read_text() == "<robot name='r'/>"
    assert cell.model_source() == str(cell.path / "config" / "my_robot.urdf")
    assert Cell.open(cell.path).robot["joints"] == ["j1", "j2"]


def test_create_refuses_existing_cell_unless_overwrite(cell):
    """Creating over an existing cell is refused; overwrite=True replaces it."""
    cell.write_result("01_master", {"x": 1})
    with pytest.raises(CellError, match="already exists"):
        Cell.create(cell.path, robot="ur10e")
    fresh = Cell.create(cell.path, robot="ur10e", overwrite=True)
    assert not fresh.has_result("01_master")


def test_create_never_touches_non_cell_folder(tmp_path):
    """A non-empty folder that is not a cell is refused even with overwrite=True."""
    (tmp_path / "precious.txt").write_text("keep me")
    with pytest.raises(CellError, match="not empty"):
        Cell.create(tmp_path, robot="ur10e", overwrite=True)
    assert (tmp_path / "precious.txt").read_text() == "keep me"


def test_create_rejects_unknown_robot_and_missing_model_file(tmp_path):
    """An unknown built-in name or a missing model file is a CellError; nothing is written."""
    with pytest.raises(CellError, match="ur11"):
        Cell.create(tmp_path / "a", robot="ur11")
    with pytest.raises(CellError, match="not found"):
        Cell.create(tmp_path / "b", model_file=tmp_path / "nope.urdf")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_open_missing_cell_says_how_to_create_it(tmp_path):
    """Opening a missing folder names the path and the `calibkit new` command."""
    with pytest.raises(CellError) as e:
        Cell.open(tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in str(e.value)
    assert "calibkit new" in str(e.value)


def test_open_malformed_cell_yaml(tmp_path):
    """A broken or robot-less cell.yaml is a CellError naming cell.yaml."""
    (tmp_path / "cell.yaml").write_text("name: [unclosed\n")
    with pytest.raises(CellError, match="cell.yaml"):
        Cell.open(tmp_path)
    (tmp_path / "cell.yaml").write_text(yaml.safe_dump({"name": "x"}))
    with pytest.raises(CellError, match="no robot model"):
        Cell.open(tmp_path)


def test_model_loads_through_kinematics(cell):
    """cell.model() loads the recorded robot via calibkit.core.kinematics.load_model."""
    pytest.importorskip("calibkit.core.kinematics")
    assert cell.model().n_joints == 6


# ---- atomic writes ----------------------------------------------------------------------------
def test_atomic_write_keeps_previous_file_when_replace_fails(tmp_path, monkeypatch):
    """If os.replace fails, the old file is untouched and no temp file is left behind."""
    target = tmp_path / "f.json"
    atomic_write_bytes(target, b"old")

    def boom(*a, **k):
        raise OSError("disk gone")

    monkeypatch.setattr(cellmod.os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.json"]


def test_interrupted_write_result_keeps_previous_result_and_arrays(cell, monkeypatch):
    """A write killed before result.json lands leaves the previous result and arrays readable."""
    cell.write_result("01_master", {"v": 1}, arrays={"q": np.arange(4.0)})
    real_replace = os.replace

    def fail_on_json(src, dst):
        if str(dst).endswith("result.json"):
            raise OSError("killed")
        real_replace(src, dst)

    monkeypatch.setattr(cellmod.os, "replace", fail_on_json)
    with pytest.raises(OSError):
        cell.write_result("01_master", {"v": 2}, arrays={"q": np.zeros(7)})
    monkeypatch.undo()
    res = cell.read_result("01_master")
    assert res.summary == {"v": 1}
    np.testing.assert_array_equal(res.arrays["q"], np.arange(4.0))


def test_leftover_partial_temp_file_is_ignored(cell):
    """A half-written temp file from a killed process does not affect the result or status."""
    cell.write_result("01_master", {"v": 1})
    (cell.step_dir("01_master") / ".result.json.x1y2.tmp").write_text('{"step": "01_ma')
    assert cell.read_result("01_master").summary == {"v": 1}
    assert _states(cell)["01_master"] == "done"


# ---- raw data ---------------------------------------------------------------------------------
def test_store_raw_records_hash_and_is_read_only(cell, tmp_path):
    """Raw files are stored as received, read-only, with sha256, size and source in the index."""
    src = tmp_path / "run1.csv"
    src.write_bytes(b"x,y\n1,2\n")
    p = cell.store_raw("tracker/run1.csv", src)
    assert p.read_bytes() == b"x,y\n1,2\n"
    assert stat.S_IMODE(p.stat().st_mode) == 0o444
    info = cell.raw_info("tracker/run1.csv")
    assert info["size"] == 8 and info["source"] == str(src)
    assert cell.raw_sha256("tracker/run1.csv") == cellmod.sha256_bytes(b"x,y\n1,2\n")
    index = json.loads((cell.path / "raw" / "index.json").read_text())
    assert index["files"]["tracker/run1.csv"]["sha256"] == info["sha256"]


def test_store_raw_refuses_different_content_and_ignores_identical(cell):
    """Storing identical bytes again is a no-op; different bytes under the same name are refused."""
    cell.store_raw("a.csv", b"1,2\n", source="tracker")
    stored = cell.raw_info("a.csv")["stored"]
    cell.store_raw("a.csv", b"1,2\n")
    assert cell.raw_info("a.csv")["stored"] == stored
    with pytest.raises(CellError, match="different content"):
        cell.store_raw("a.csv", b"9,9\n")
    assert cell.raw_path("a.csv").read_bytes() == b"1,2\n"


@pytest.mark.parametrize("name", ["../escape.csv", "/abs.csv", "index.json", ".hidden", "a/../b",
                                  ""])
def test_store_raw_rejects_bad_names(cell, name):
    """Names that would escape raw/ or clash with its index are refused."""
    with pytest.raises(CellError, match="raw file name"):
        cell.store_raw(name, b"x")


def test_unknown_raw_file_is_cell_error(cell):
    """Asking for a raw file that was never stored names it and says how to store it."""
    with pytest.raises(CellError, match="store_raw"):
        cell.raw_path("missing.csv")


# ---- results and provenance -------------------------------------------------------------------
def test_write_read_roundtrip_with_provenance(cell):
    """Summary, data, arrays and provenance (inputs, upstream, parameters) survive a round trip."""
    cell.store_raw("tracker/run1.csv", b"data")
    cell.write_result("01_master", {"a": 1})
    cell.write_result("03_collect", {"n_poses": np.int64(60), "rms_mm": np.float64(0.25)},
                      data={"poses": np.eye(2), "bad": float("nan")},
                      arrays={"q": np.ones((3, 6), dtype=np.float32)},
                      inputs=["tracker/run1.csv"], parameters={"n": 60})
    res = cell.read_result("03_collect")
    assert res.summary == {"n_poses": 60, "rms_mm": 0.25}
    assert res.data == {"poses": [[1.0, 0.0], [0.0, 1.0]], "bad": None}
    assert res.arrays["q"].dtype == np.float32 and res.arrays["q"].shape == (3, 6)
    prov = res.provenance
    assert prov["inputs"] == {"tracker/run1.csv": cell.raw_sha256("tracker/run1.csv")}
    assert prov["upstream"] == {"01_master": cell.read_result("01_master").sha256}
    assert prov["parameters"] == {"n": 60} and prov["calibkit_version"]
    assert json.loads(res.path.read_text())["schema"] == SCHEMA


def test_new_result_without_arrays_removes_old_arrays(cell):
    """Rewriting a result without arrays leaves no orphan arrays file."""
    cell.write_result("01_master", {"v": 1}, arrays={"q": [1, 2]})
    cell.write_result("01_master", {"v": 2})
    assert cell.read_result("01_master").arrays == {}
    assert not list(cell.step_dir("01_master").glob("arrays.*.npz"))


def test_upstream_records_version_actually_read(cell):
    """Passing the Result read earlier records its sha256, so a later rewrite shows as stale."""
    cell.write_result("03_collect", {"n": 1})
    used = cell.require("03_collect", for_step="04_identify")
    cell.write_result("03_collect", {"n": 2})
    cell.write_result("04_identify", {"rms_mm": 0.1}, upstream={"03_collect": used})
    row = {r.step: r for r in cell.status()}["04_identify"]
    assert row.state == "stale" and "03_collect changed" in row.reason


def test_to_jsonable_rejects_unsupported_types():
    """Objects that are not data are a CellError naming where they are."""
    assert to_jsonable({"a": (np.float32(1.5), np.bool_(True))}) == {"a": [1.5, True]}
    with pytest.raises(CellError, match=r"summary\['f'\]"):
        to_jsonable({"f": object()}, "summary")


def test_non_numeric_arrays_are_refused(cell):
    """Object arrays (which would need pickle) are refused."""
    with pytest.raises(CellError, match="not numeric"):
        cell.write_result("01_master", {}, arrays={"x": np.array([{}, None], dtype=object)})


def test_unknown_step_is_cell_error(cell):
    """A misspelt step name lists the valid ones."""
    with pytest.raises(CellError, match="04_identify"):
        cell.write_result("04_identfy", {})


# ---- corrupted results ------------------------------------------------------------------------
def _truncate(p):
    p.write_bytes(p.read_bytes()[:25])


def _foreign(p):
    p.write_text(json.dumps({"schema": "someone.else/3", "step": "04_identify"}))


def _wrong_step(p):
    rec = json.loads(p.read_text())
    rec["step"] = "03_collect"
    p.write_text(json.dumps(rec))


def _arrays_tampered(p):
    npz = next(p.parent.glob("arrays.*.npz"))
    npz.chmod(0o644)
    npz.write_bytes(npz.read_bytes() + b"junk")


@pytest.mark.parametrize("damage,words", [
    (_truncate, "not valid JSON"), (_foreign, "someone.else/3"),
    (_wrong_step, "belongs to step '03_collect'"), (_arrays_tampered, "does not match the sha256")])
def test_corrupted_result_is_cell_error_naming_file(cell, damage, words):
    """Truncated, foreign, mislabelled or array-tampered results raise CellError naming the file."""
    cell.write_result("03_collect", {"n": 1})
    path = cell.write_result("04_identify", {"rms_mm": 0.1}, arrays={"r": np.arange(3)})
    damage(path)
    with pytest.raises(CellError) as e:
        cell.read_result("04_identify")
    assert words in str(e.value)
    assert "04_identify" in str(e.value) and "re-run notebooks/04_identify.ipynb" in str(e.value)
    row = {r.step: r for r in cell.status()}["04_identify"]
    assert row.state == "stale" and "unreadable" in row.reason


# ---- prerequisites and status -----------------------------------------------------------------
def test_require_names_missing_step_and_notebook(cell):
    """A missing required upstream names both steps and the notebook to run."""
    with pytest.raises(CellError) as e:
        cell.require("03_collect", for_step="04_identify")
    assert "Step 04_identify needs 03_collect: run notebooks/03_collect.ipynb first" in str(e.value)
    with pytest.raises(CellError, match="04_identify needs 03_collect"):
        cell.write_result("04_identify", {"rms_mm": 0.1})
    assert not cell.has_result("04_identify")


def test_prerequisites_table_points_backwards():
    """Every prerequisite of a step comes before it in STEPS."""
    for step, pre in PREREQUISITES.items():
        assert all(STEPS.index(u) < STEPS.index(step) for u in pre.required + pre.optional)
    assert PREREQUISITES["04_identify"].required == ("03_collect",)
    assert PREREQUISITES["08_validate"].required == ("04_identify",)


def test_status_done_and_not_run(cell):
    """Steps written are done with their headline summary; the others are not run."""
    assert set(_states(cell).values()) == {"not run"}
    assert cell.next_step() == "01_master"
    _run_chain(cell)
    rows = {r.step: r for r in cell.status()}
    assert [r.step for r in cell.status()] == STEPS
    assert rows["04_identify"].state == "done" and rows["04_identify"].summary == {"rms_mm": 0.042}
    assert rows["02_warmup"].state == "not run"
    assert cell.next_step() == "02_warmup"


def test_remastering_makes_downstream_stale_transitively(cell):
    """Re-writing 01_master makes 03 and 04 stale, and 08 stale through 04."""
    _run_chain(cell)
    cell.write_result("01_master", {"max_zero_error_deg": 0.004})
    rows = {r.step: r for r in cell.status()}
    assert rows["01_master"].state == "done"
    assert rows["03_collect"].state == "stale"
    assert "01_master changed since 03_collect ran" in rows["03_collect"].reason
    assert "01_master changed since 04_identify ran" in rows["04_identify"].reason
    assert rows["08_validate"].state == "stale"
    assert "04_identify is stale" in rows["08_validate"].reason
    assert cell.next_step() == "03_collect"
    assert "notebooks/03_collect.ipynb" in cell.next_action()


def test_rerunning_downstream_clears_staleness(cell):
    """Once the stale steps are re-run in order, everything is done again."""
    _run_chain(cell)
    cell.write_result("01_master", {"max_zero_error_deg": 0.004})
    for step in ("03_collect", "04_identify", "08_validate"):
        cell.write_result(step, {"again": True})
    assert {s for s, st in _states(cell).items() if st != "not run"} == {
        "01_master", "03_collect", "04_identify", "08_validate"}
    assert "stale" not in _states(cell).values()


def test_optional_upstream_run_later_makes_step_stale(cell):
    """05 run without 04 becomes stale once 04 exists (TCP was computed on the nominal model)."""
    cell.write_result("05_tcp_frames", {"tcp_mm": 0.05})
    assert _states(cell)["05_tcp_frames"] == "done"
    cell.write_result("03_collect", {"n": 1})
    cell.write_result("04_identify", {"rms_mm": 0.1})
    row = {r.step: r for r in cell.status()}["05_tcp_frames"]
    assert row.state == "stale" and "04_identify has been run" in row.reason


def test_changed_raw_input_or_model_makes_step_stale(cell):
    """A raw input whose recorded hash changed, or an edited robot spec, makes the step stale."""
    cell.store_raw("m.csv", b"1")
    cell.write_result("01_master", {"v": 1}, inputs=["m.csv"])
    index_path = cell.path / "raw" / "index.json"
    index = json.loads(index_path.read_text())
    index["files"]["m.csv"]["sha256"] = "0" * 64
    index_path.write_text(json.dumps(index))
    assert "raw file m.csv changed" in cell.status()[0].reason
    cell.write_result("02_warmup", {"v": 1})
    cfg = yaml.safe_load((cell.path / "cell.yaml").read_text())
    cfg["robot"]["tool_frame"] = "tool0"
    (cell.path / "cell.yaml").write_text(yaml.safe_dump(cfg))
    row = Cell.open(cell.path).status()[1]
    assert row.state == "stale" and "robot model" in row.reason
