"""A real-type cell end to end: measurement files from a real robot imported by notebook 03 and
identified by notebook 04 (TIAGo + motion capture, the shared figaroh-tiago data).

No virtual cell is behind it: the robot is the dataset's URDF, the files go into ``raw/`` as
received, 03 skips planning (the poses were planned elsewhere), and 04 fits and validates them.
"""

from __future__ import annotations

import json

import nbformat
import pytest

from calibkit import inputs
from calibkit.workflow import cli
from calibkit.cell import Cell
from calibkit.workflow.demo import execute_notebook
from conftest import NOTEBOOKS_DIR

JOINTS = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]


def _with_parameter(src, out, old: str, new: str):
    """A copy of notebook ``src`` whose parameter line ``old`` reads ``new`` (what a user edits
    in the notebook's first code cell)."""
    nb = nbformat.read(src, 4)
    cell = next(c for c in nb.cells if c.cell_type == "code" and old in c.source)
    cell.source = cell.source.replace(old, new)
    nbformat.write(nb, out)
    return out


def test_tiago_files_through_collect_and_identify(public_datasets, tmp_path, capsys):
    d = public_datasets / "figaroh-tiago"
    cell_dir = tmp_path / "tiago"
    # a mobile manipulator measured by motion capture: a goal of a few mm, not an arm's 0.2
    assert cli.main(["new", str(cell_dir), "--urdf", str(d / "tiago_48_schunk_nomesh.urdf"),
                     "--tool-frame", "wrist_ft_tool_link", "--joints", ",".join(JOINTS),
                     "--goal-mm", "4", "--instrument", "mocap", "--instrument-mpe-um", "200",
                     "--instrument-mpe-um-per-m", "0", "--payload-kg", "0",
                     "--payload-com-mm", "0,0,0"]) == 0
    files = {"train": str(d / "qualisys_2021-11-30_static_postures.csv"),
             "validation": str(d / "qualisys_2021-11-26_static_postures.csv")}
    env = {"CALIBKIT_CELL": str(cell_dir), "CALIBKIT_SMOKE": "1", "CALIBKIT_AUTO_ACCEPT": "1",
           "CALIBKIT_CONFIRM": "all", "CALIBKIT_OPERATOR": "test"}
    nb03 = _with_parameter(NOTEBOOKS_DIR / "03_collect.ipynb", tmp_path / "03_collect.ipynb",
                           "files = None", f"files = {files!r}")
    execute_notebook(nb03, tmp_path / "03.out.ipynb", env=env, cwd=NOTEBOOKS_DIR)
    r03 = json.loads((cell_dir / "steps" / "03_collect" / "result.json").read_text())
    assert r03["summary"]["n_train"] == 37 and r03["summary"]["n_validation"] == 62
    assert r03["data"]["plan"] == {} and r03["provenance"]["parameters"]["imported"] is True
    raw = (cell_dir / "raw" / "03_collect" / "measurements" /
           "qualisys_2021-11-30_static_postures.csv").read_bytes()
    assert raw == (d / "qualisys_2021-11-30_static_postures.csv").read_bytes()  # as received

    # no payload declared (the phantom 10 kg of old made full+compliance win the 3-fold CV):
    # on 37 poses the CV alone keeps `frames`; the engineer forces the geometric level
    nb04 = _with_parameter(NOTEBOOKS_DIR / "04_identify.ipynb", tmp_path / "04_identify.ipynb",
                           "level = None", 'level = "full"')
    execute_notebook(nb04, tmp_path / "04.out.ipynb", env=env, cwd=NOTEBOOKS_DIR)
    s = json.loads((cell_dir / "steps" / "04_identify" / "result.json").read_text())["summary"]
    # calibrated on 11-30, validated on 11-26 with the training frames: better than nominal
    assert s["validation_rms_mm"] < 0.9 * s["nominal_validation_rms_mm"]
    assert s["meets_goal"] and s["forecast_validation_rms_mm"] is None
    assert (cell_dir / "steps" / "04_identify" / "calibrated.urdf").is_file()
    assert cli.main(["status", str(cell_dir)]) == 0
    assert "04_identify    done" in capsys.readouterr().out


ENV = {"CALIBKIT_SMOKE": "1", "CALIBKIT_AUTO_ACCEPT": "1", "CALIBKIT_CONFIRM": "all",
       "CALIBKIT_OPERATOR": "test"}


def _run_03_04(cell_dir, tmp_path, level=None):
    env = {"CALIBKIT_CELL": str(cell_dir), **ENV}
    nb04 = NOTEBOOKS_DIR / "04_identify.ipynb"
    if level is not None:
        nb04 = _with_parameter(nb04, tmp_path / "04_identify.ipynb", "level = None",
                               f"level = {level!r}")
    for nb in (NOTEBOOKS_DIR / "03_collect.ipynb", nb04):
        execute_notebook(nb, tmp_path / f"{nb.stem}.out.ipynb", env=env, cwd=NOTEBOOKS_DIR)
    return [json.loads((cell_dir / "steps" / s / "result.json").read_text())
            for s in ("03_collect", "04_identify")]


def test_ipa_ur10_one_file_is_enough(public_datasets, tmp_path):
    """A real IPA UR10 laser-tracker series, one file: calibkit holds out 25 % (seeded)."""
    cell_dir = tmp_path / "ipa"
    assert cli.main(["new", str(cell_dir), "--robot", "ur10", "--goal-mm", "1",
                     "--instrument", "laser_tracker", "--instrument-mpe-um", "15",
                     "--instrument-mpe-um-per-m", "6", "--payload-kg", "0",
                     "--payload-com-mm", "0,0,0"]) == 0
    cell = Cell.open(cell_dir)
    f = public_datasets / "ipa-ur10" / "measurements_random_poses_C.csv"
    name, _ = inputs.import_file(cell, "collect", f)
    assert name == "03_collect/measurements/measurements_random_poses_C.csv"
    # the lumped compliance level's condition number is just over 100 on this series: the
    # engineer takes the geometric level (condition ~93)
    r03, r04 = _run_03_04(cell_dir, tmp_path, level="full")
    n = r03["summary"]["n_train"] + r03["summary"]["n_validation"] + sum(
        r03["summary"][f"excluded_{r}"] for r in ("train", "validation"))
    assert r03["summary"]["validation_source"] == "held out by calibkit"
    assert r03["data"]["split"]["fraction"] == 0.25 and r03["data"]["split"]["seed"] == 0
    assert abs(len(r03["data"]["split"]["validation_pose_ids"]) - 0.25 * n) <= 1
    s = r04["summary"]
    assert s["level"] == "full" and s["validation_rms_mm"] < 0.6 * s["nominal_validation_rms_mm"]


def test_sample_session_on_a_real_cell(tmp_path):
    """sample_data/03_collect imported into a non-virtual ur10e cell: 03 and 04 reach the
    virtual robot's truth (seed 7: ~0.02 mm after calibration, > 1 mm nominal)."""
    from calibkit.workflow.sample import SAMPLE_FILES, SESSION

    sample = NOTEBOOKS_DIR.parent / "sample_data" / "03_collect"
    cell = Cell.create(tmp_path / "c", robot="ur10e", settings={
        "goal_mm": 0.2, "instrument": "laser_tracker", "mpe_um": 15.0, "mpe_um_per_m": 6.0,
        "payload_kg": SESSION["payload_kg"],
        "payload_com_mm": [1e3 * c for c in SESSION["payload_com"]]})
    for role, f in SAMPLE_FILES.items():
        inputs.import_file(cell, "collect", sample / f, role=role)
    r03, r04 = _run_03_04(cell.path, tmp_path)
    assert r03["summary"]["n_train"] == 30 and r03["summary"]["n_validation"] == 100
    assert r03["summary"]["validation_source"] == "file"
    s = r04["summary"]
    assert s["nominal_validation_rms_mm"] > 1.0 and s["validation_rms_mm"] < 0.05


def test_real_cell_blanks_are_named(tmp_path):
    """`calibkit new CELL --robot ur10` alone is a valid real cell; a blank the step needs is
    named with its cell.yaml key and its calibkit new option."""
    from calibkit.steps.collect import step as collect
    from calibkit.core.errors import CellError

    assert cli.main(["new", str(tmp_path / "u"), "--robot", "ur10"]) == 0
    cell = Cell.open(tmp_path / "u")
    assert cell.virtual_seed is None and cell.board is None
    assert cell.site == {"customer": None, "robot_serial": None, "operator": None}
    with pytest.raises(CellError, match=r"tolerances.accuracy_goal_mm.*--goal-mm"):
        cell.accuracy_goal_mm
    with pytest.raises(CellError, match=r"tool.mass_kg.*--payload-kg"):
        collect.payload(cell)
