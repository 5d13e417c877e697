"""Tests of the `calibkit` command line through main([...])."""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import pytest

import calibkit
from calibkit.workflow import cli
from calibkit.cell import Cell
from calibkit.workflow.cli import main


def test_new_status_report(tmp_path, capsys):
    """new creates a virtual cell, status lists the steps and next:, report prints the PDF path."""
    path = tmp_path / "cell"
    assert cli.main(["new", str(path), "--robot", "ur10e", "--virtual", "--seed", "5"]) == 0
    assert "next: run notebooks/01_master.ipynb" in capsys.readouterr().out
    cell = Cell.open(path)
    assert cell.virtual_seed == 5 and cell.robot["source"] == "ur10e"

    cell.write_result("01_master", {"max_zero_error_deg": 0.0131})
    assert cli.main(["status", str(path)]) == 0
    out = capsys.readouterr().out
    assert "01_master      done     largest zero error 0.0131° as found" in out
    assert "04_identify    not run" in out
    assert "next: run notebooks/02_warmup.ipynb" in out

    assert cli.main(["report", str(path), "--date", "2025-05-06"]) == 0
    printed = capsys.readouterr().out.strip()
    assert printed == str(path / "report" / "report.pdf")
    assert (path / "report" / "report.pdf").read_bytes().startswith(b"%PDF")


def test_status_shows_why_a_step_is_stale(tmp_path, capsys):
    """A stale step's reason is printed under it."""
    cell = Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=1)
    cell.write_result("03_collect", {"n_poses": 10})
    cell.write_result("04_identify", {"rms_mm": 0.05})
    cell.write_result("03_collect", {"n_poses": 12})
    assert cli.main(["status", str(cell.path)]) == 0
    out = capsys.readouterr().out
    assert "04_identify    stale" in out and "why: 03_collect changed since 04_identify ran" in out


def test_new_real_cell_from_seed_implies_virtual(tmp_path, capsys):
    """Without --virtual or --seed the cell is real; --seed alone makes it virtual."""
    assert cli.main(["new", str(tmp_path / "real"), "--robot", "ur10e"]) == 0
    assert Cell.open(tmp_path / "real").virtual_seed is None
    assert cli.main(["new", str(tmp_path / "v"), "--robot", "ur10e", "--seed", "9"]) == 0
    assert Cell.open(tmp_path / "v").virtual_seed == 9
    assert "real cell" in capsys.readouterr().out


def test_missing_cell_is_exit_2_with_clear_message(tmp_path, capsys):
    """status/report on a missing cell: exit 2, 'error:' + path + how to create it, no traceback."""
    for cmd in ("status", "report"):
        assert cli.main([cmd, str(tmp_path / "nope")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: Cell folder not found.")
        assert str(tmp_path / "nope") in err and "calibkit new" in err
        assert "Traceback" not in err


def test_new_errors_exit_2(tmp_path, capsys):
    """A missing model file, an unknown robot or an existing cell (without --force) give exit 2."""
    assert cli.main(["new", str(tmp_path / "a"), "--urdf", str(tmp_path / "none.urdf")]) == 2
    assert "Model file not found" in capsys.readouterr().err
    assert cli.main(["new", str(tmp_path / "b"), "--robot", "ur11"]) == 2
    assert "'ur11'" in capsys.readouterr().err and not (tmp_path / "b").exists()
    assert cli.main(["new", str(tmp_path / "c"), "--robot", "ur10e"]) == 0
    assert cli.main(["new", str(tmp_path / "c"), "--robot", "ur10e"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert cli.main(["new", str(tmp_path / "c"), "--robot", "ur10e", "--force"]) == 0


def test_usage_errors(capsys):
    """No subcommand or a bad option is a usage error (exit 2), --version exits 0."""
    assert cli.main([]) == 2
    assert "usage: calibkit" in capsys.readouterr().err
    assert cli.main(["new", "x"]) == 2  # one of --robot/--urdf/--mdh is required
    assert cli.main(["--version"]) == 0
    assert "calibkit" in capsys.readouterr().out


def test_registered_subcommand_runs(capsys, monkeypatch):
    """A subcommand added with @subcommand is parsed and run by main."""
    monkeypatch.setattr(cli, "SUBCOMMANDS", dict(cli.SUBCOMMANDS))

    @cli.subcommand("hello", "say hello", lambda p: p.add_argument("who"))
    def _hello(args):
        print(f"hello {args.who}")
        return 3

    assert cli.main(["hello", "cell"]) == 3
    assert capsys.readouterr().out == "hello cell\n"


def test_demo_calls_run_demo_lazily(tmp_path, monkeypatch):
    """`calibkit demo --out DIR --smoke` calls calibkit.workflow.demo.run_demo(DIR, smoke=True)."""
    calls = []
    fake = types.ModuleType("calibkit.workflow.demo")
    fake.run_demo = lambda out, smoke=False: calls.append((out, smoke)) or {"cell": out / "cell"}
    monkeypatch.setitem(sys.modules, "calibkit.workflow.demo", fake)
    assert cli.main(["demo", "--out", str(tmp_path), "--smoke"]) == 0
    assert calls == [(tmp_path, True)]


def test_new_with_training_scenario(tmp_path, capsys):
    """`calibkit new --scenario` records the fault in cell.yaml; an unknown name exits 2."""
    from calibkit.cell import Cell

    assert cli.main(["new", str(tmp_path / "t"), "--robot", "ur10e", "--scenario",
                     "cold_robot"]) == 0
    cell = Cell.open(tmp_path / "t")
    assert cell.scenario == "cold_robot" and cell.virtual_seed is not None
    assert cli.main(["status", str(tmp_path / "t")]) == 0
    assert "training scenario cold_robot" in capsys.readouterr().out
    assert cli.main(["new", str(tmp_path / "u"), "--robot", "ur10e", "--scenario", "x"]) == 2
    assert "Unknown training scenario 'x'" in capsys.readouterr().err
    assert not (tmp_path / "u").exists()


SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "03_collect"


def test_identify_on_the_sample_data_matches_the_api(tmp_path, capsys):
    """`calibkit identify` prints the table and writes the JSON the issue specifies, with the
    numbers of the Python API on the same files."""
    from calibkit.core.identification import identify
    from calibkit.io import read_measurements

    fit, hold = SAMPLE / "ur10e_seed7_fit.csv", SAMPLE / "ur10e_seed7_holdout.csv"
    out = tmp_path / "id.json"
    rc = main(["identify", "--model", "ur10e", "--data", str(fit), "--eval", str(hold),
               "--level", "full", "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "level full:" in text and "ur10e_seed7_holdout.csv" in text
    rep = json.loads(out.read_text())
    for key in ("level", "n_params", "params", "removed", "condition_number", "solve_seconds"):
        assert key in rep
    model = calibkit.load_model("ur10e")
    _, tr = read_measurements(fit, joint_names=model.joint_names)
    _, va = read_measurements(hold, joint_names=model.joint_names)
    res = identify(model, tr.with_points([0]), "full")
    ev = res.evaluate(va.with_points([0]))
    assert rep["n_params"] == len(res.estimated)
    assert rep["sets"]["ur10e_seed7_holdout.csv"]["rms_mm"] == pytest.approx(ev["rms_mm"], rel=1e-6)
    assert rep["sets"]["ur10e_seed7_holdout.csv"]["n"] == 100
    # a calibration, not a no-op: the hold-out error drops well below the nominal model's
    assert ev["rms_mm"] < 0.2 * rep["nominal_sets"]["ur10e_seed7_holdout.csv"]["rms_mm"]


def test_identify_several_levels_in_one_run(tmp_path, capsys):
    fit, hold = SAMPLE / "ur10e_seed7_fit.csv", SAMPLE / "ur10e_seed7_holdout.csv"
    out = tmp_path / "levels.json"
    rc = main(["identify", "--model", "ur10e", "--data", str(fit), "--eval", str(hold),
               "--level", "frames,offsets,full", "--select", "none", "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    summary = text[text.rindex("\nlevel ") + 1:]
    assert [ln.split()[0] for ln in summary.splitlines()[1:5]] == \
        ["nominal", "frames", "offsets", "full"]
    levels = json.loads(out.read_text())["levels"]
    rms = [levels[lv]["sets"]["ur10e_seed7_holdout.csv"]["rms_mm"] for lv in
           ("frames", "offsets", "full")]
    assert rms[0] > rms[1] > rms[2]
    assert not any("PRESS" in why for why in levels["full"]["removed"].values())


def test_identify_bad_input_is_exit_2_with_the_cause(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text((SAMPLE / "ur10e_seed7_fit.csv").read_text().replace("elbow_joint", "elbow"))
    rc = main(["identify", "--model", "ur10e", "--data", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error:") and "elbow_joint" in err
    assert "Traceback" not in err
    rc = main(["identify", "--model", "ur10e", "--data", str(SAMPLE / "ur10e_seed7_fit.csv"),
               "--level", "fulll"])
    assert rc == 2 and "fulll" in capsys.readouterr().err


def test_identify_eval_point_in_mm(tmp_path, capsys):
    """--eval-point X,Y,Z (mm, tool frame) evaluates the --eval sets on that known point."""
    fit, hold = SAMPLE / "ur10e_seed7_fit.csv", SAMPLE / "ur10e_seed7_holdout.csv"
    out = tmp_path / "ep.json"
    rc = main(["identify", "--model", "ur10e", "--data", str(fit), "--eval", str(hold),
               "--level", "frames", "--eval-point", "0,0,150", "--json", str(out)])
    assert rc == 0
    rep = json.loads(out.read_text())
    assert rep["sets"]["ur10e_seed7_holdout.csv"]["eval_points_m"] == [[0.0, 0.0, 0.15]]
    assert main(["identify", "--model", "ur10e", "--data", str(fit), "--eval-point", "1,2"]) == 2
    assert "is not X,Y,Z in mm" in capsys.readouterr().err


def test_identify_eval_point_per_set(tmp_path, capsys):
    """--eval-point SET=X,Y,Z gives one evaluation set its own known point; the other sets
    keep the fitted training target. The fitted target itself reproduces the default figure,
    a point 20 mm away does not; an unknown SET is an error."""
    import shutil

    fit, hold = SAMPLE / "ur10e_seed7_fit.csv", SAMPLE / "ur10e_seed7_holdout.csv"
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    shutil.copy(hold, a)
    shutil.copy(hold, b)
    out = tmp_path / "base.json"
    assert main(["identify", "--model", "ur10e", "--data", str(fit), "--eval", str(a),
                 "--level", "frames", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    t_mm = [1e3 * rep["params"][f"target1.{c}"] for c in "xyz"]  # the fitted target, mm
    xyz = ",".join(f"{v:.6f}" for v in t_mm)
    shifted = ",".join(f"{v + (20 if k == 2 else 0):.6f}" for k, v in enumerate(t_mm))
    out2 = tmp_path / "per.json"
    assert main(["identify", "--model", "ur10e", "--data", str(fit), "--eval", str(a), str(b),
                 "--level", "frames", "--eval-point", f"a.csv={xyz}",
                 "--eval-point", f"b.csv={shifted}", "--json", str(out2)]) == 0
    sets = json.loads(out2.read_text())["sets"]
    base = rep["sets"]["a.csv"]["rms_mm"]
    assert sets["a.csv"]["rms_mm"] == pytest.approx(base, rel=1e-6)
    assert sets["b.csv"]["rms_mm"] > 10 * base
    assert sets["b.csv"]["eval_points_m"][0][2] == pytest.approx(t_mm[2] * 1e-3 + 0.02, abs=1e-8)
    capsys.readouterr()
    assert main(["identify", "--model", "ur10e", "--data", str(fit), "--eval", str(a),
                 "--eval-point", f"nope.csv={xyz}"]) == 2
    assert "not --eval sets" in capsys.readouterr().err
