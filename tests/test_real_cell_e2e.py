"""The whole checklist on a real cell, from files only: what a commissioning engineer types.

A non-virtual cell is made with ``calibkit new`` (every real-cell setting given on the command
line, nothing virtual), every step's recorded sample in ``sample_data/<step>/`` goes in with
``calibkit import`` exactly as each sample's README says, and ``calibkit run`` executes the nine
notebooks headless and builds the PDF. The answers are checked against the known answers of the
samples (the seed-7 virtual cell that wrote them; the truth is never in the files).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
S = ROOT / "sample_data"
STEPS = ["01_master", "02_warmup", "03_collect", "04_identify", "05_tcp_frames", "06_payload",
         "07_handeye", "08_validate"]


def _ck(*args, cwd=ROOT):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("CALIBKIT_AUTO_ACCEPT", None)  # the run confirms with --confirm, not a hidden switch
    p = subprocess.run([sys.executable, "-m", "calibkit", *map(str, args)], cwd=cwd, env=env,
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, f"calibkit {' '.join(map(str, args))}\n{p.stdout}\n{p.stderr}"
    return p.stdout + p.stderr


@pytest.fixture(scope="module")
def real_cell(tmp_path_factory):
    c = tmp_path_factory.mktemp("e2e") / "cell"
    _ck("new", c, "--robot", "ur10e", "--goal-mm", "0.2", "--instrument", "laser_tracker",
        "--instrument-mpe-um", "15", "--instrument-mpe-um-per-m", "6", "--payload-kg", "8.1",
        "--payload-com-mm=-16,30,85", "--tcp-mm=12.07,-7.9,185", "--tcp-rpy-deg", "0,20,0",
        "--board", "9x7,30,22,DICT_5X5_100", "--customer", "ACME", "--serial", "UR-0001",
        "--operator", "E. Engineer")
    imports = [
        ("master", [S / "01_master/marks_as_found.csv"], ["--role", "as_found"]),
        ("master", [S / "01_master/marks_after_correction.csv"], ["--role", "after_correction"]),
        ("master", [S / "01_master/sweeps.csv"], []),
        ("warmup", [S / "02_warmup/drift_table.csv"], []),
        ("collect", [S / "03_collect/ur10e_seed7_fit.csv"], ["--role", "train"]),
        ("collect", [S / "03_collect/ur10e_seed7_holdout.csv"], ["--role", "validation"]),
        ("tcp_frames", [S / "05_tcp_frames" / f for f in
                        ("tcp_touches.csv", "tcp_orientation.csv", "frame_points.csv")], []),
        ("tcp_frames", [S / "05_tcp_frames/rotate_check_fitted.csv"],
         ["--kind", "rotate_check", "--role", "fitted"]),
        ("tcp_frames", [S / "05_tcp_frames/rotate_check_wrong.csv"],
         ["--kind", "rotate_check", "--role", "wrong"]),
        *[("tcp_frames", [S / f"05_tcp_frames/{k}.csv"], ["--kind", k])
          for k in ("nests_tracker", "nests_world", "base_poses")],
        *[("payload", [S / f"06_payload/{f}"], ["--kind", k]) for f, k in
          [("rtde_loaded.csv.gz", "loaded_log"), ("rtde_unloaded.csv.gz", "unloaded_log"),
           ("rtde_ft.csv.gz", "ft_log"), ("drives.csv", "drives")]],
        ("handeye", [S / "07_handeye/poses.csv", *sorted((S / "07_handeye").glob("*.jpg"))], []),
        *[("validate", [S / f"08_validate/{k}_{r}.csv"], ["--role", r])
          for k in ("pose_test", "vap_test", "drift_test") for r in ("before", "after")],
    ]
    for step, files, opts in imports:
        _ck("import", c, step, *files, *opts)
    out = _ck("run", c, "--smoke", "--confirm", "all", "--operator", "E. Engineer")
    return c, out


def test_every_step_runs_on_a_real_cell_from_files(real_cell):
    from calibkit.cell import Cell

    c, out = real_cell
    cell = Cell.open(c)
    assert cell.virtual_seed is None
    for step in STEPS:
        assert f"{step} ... done" in out, out
        assert cell.read_result(step) is not None, step
    assert (c / "report" / "report.pdf").stat().st_size > 50_000
    status = _ck("status", c)
    assert "not run" not in status and "stale" not in status, status


def test_real_cell_answers_match_the_samples_known_answers(real_cell):
    """The figures each sample is known to give, reached through the real-cell path."""
    from calibkit.cell import Cell
    from calibkit.workflow.virtual.payload import truth as payload_truth

    cell = Cell.open(real_cell[0])
    master = cell.read_result("01_master").summary
    assert master["mastered"]
    warm = cell.read_result("02_warmup").summary
    assert warm["warm"] and warm["remaining_drift_mm"] < 0.01
    ident = cell.read_result("04_identify").summary
    assert ident["validation_rms_mm"] < 0.1 * ident["nominal_validation_rms_mm"]
    mass = cell.read_result("06_payload").summary["mass_kg"]
    assert abs(mass - payload_truth(7)["mass_kg"]) < 0.01 * payload_truth(7)["mass_kg"]
    he = cell.read_result("07_handeye").summary
    assert he["n_used"] >= 11 and he["translation_std_mm"] < 0.5
    val = cell.read_result("08_validate")
    known = json.loads((S / "08_validate/known_answer.json").read_text())
    assert val.summary["verdict"] == "pass"
    ref = [t for t in val.data["pose_tests"] if t["condition"] == known["condition"]]
    assert ref
    for t in ref:
        which = {"nominal": "before", "calibrated": "after"}[t["model"]]
        got = [t["poses"][k]["AP_p_mm"] for k in known["poses"][which]]
        want = [v["AP_p_mm"] for v in known["poses"][which].values()]
        assert np.allclose(got, want, atol=0.010), (which, got, want)


def test_real_cell_report_records_who_confirmed(real_cell):
    """The safety items were confirmed on the command line: each checklist records by whom, and
    the report says which items a script ticked (nobody attested those)."""
    from pypdf import PdfReader

    c, _ = real_cell
    lists = {p.parent.name: json.loads(p.read_text()) for p in c.glob("steps/*/checklist.json")}
    assert {"01_master", "06_payload"} <= set(lists)
    safety = lists["06_payload"]["items"]["dry_run"]
    assert safety["ticked"] and safety["by"] == "operator:E. Engineer"
    text = " ".join(p.extract_text() for p in PdfReader(c / "report" / "report.pdf").pages)
    assert "ACME" in text and "UR-0001" in text
    assert "E. Engineer, confirmed for a headless run" in text
    assert "ticked by a script" in text
