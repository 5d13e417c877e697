"""Training scenarios: each deliberate fault flips the verdict of the step meant to catch it.

Every test runs the step's public analysis functions on the virtual cell twice — without and
with the fault — and checks that the fault-free run passes and the faulted one fails (or is
flagged), for the reason the trainer's note gives.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

import calibkit
from calibkit.steps import handeye
from calibkit.steps import master as mastering
from calibkit.steps import payload
from calibkit.workflow import scenarios
from calibkit.core import se3
from calibkit.steps import tcp_frames as tcp
from calibkit.steps import warmup as thermal
from calibkit.cell import Cell
from calibkit.core.errors import CellError, DataError
from calibkit.core.identification import identify
from calibkit.workflow.scenarios import SCENARIOS, apply_scenario
from calibkit.sim import SimConfig, VirtualCell
from calibkit.sim.dynamics import FTSensor, demo_tool, measure_static_wrenches
from calibkit.sim.tool import declared_tool
from calibkit.sim.touch import TouchOperator

SEED = 7


@pytest.fixture(scope="module")
def ur10e():
    return calibkit.load_model("ur10e")


def faulted(model, name, seed=SEED, **kw):
    vc = VirtualCell(model, seed=seed, **kw)
    SCENARIOS[name].apply(vc)
    return vc


# ------------------------------------------------------------------ the registry and the cell
def test_every_scenario_is_complete():
    steps = {"01_master", "02_warmup", "03_collect", "04_identify", "05_tcp_frames",
             "06_payload", "07_handeye", "08_validate"}
    assert set(SCENARIOS) == {"motor_swap_j3", "cold_robot", "bad_tcp", "wrong_payload", "wrong_zero", "loose_target",
                              "validation_leak", "collision",
                              "handeye_no_rotation", "tracker_bumped"}
    for name, sc in SCENARIOS.items():
        assert sc.name == name and sc.step in steps
        assert sc.description and sc.symptom and sc.remedy
        assert sc.apply is not None or sc.parameters or sc.later is not None
        assert set(sc.parameters) <= steps


def test_apply_scenario_records_it_in_cell_yaml(tmp_path, ur10e):
    cell = Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=SEED)
    assert scenarios.scenario_of(cell) is None
    apply_scenario(cell, "motor_swap_j3")
    raw = yaml.safe_load((cell.path / "cell.yaml").read_text())
    assert raw["virtual"] == {"seed": SEED, "scenario": "motor_swap_j3"}
    again = Cell.open(cell.path)
    assert scenarios.scenario_of(again).name == "motor_swap_j3" and again.virtual_seed == SEED
    vc = scenarios.open_virtual_cell(again)
    clean = VirtualCell(ur10e, seed=SEED)
    dz = vc.robot.zero_offsets
    assert dz[2] == pytest.approx(np.deg2rad(0.2)) and np.allclose(np.delete(dz, 2), 0)
    assert not np.allclose(clean.robot.zero_offsets, dz)
    apply_scenario(again, "bad_tcp")
    cad = scenarios.notebook_parameters(again, "05_tcp_frames")["cad_xyz_mm"]
    assert cad == [15.0, -10.0, 188.0]
    assert scenarios.notebook_parameters(again, "06_payload") == {}
    apply_scenario(again, None)
    assert scenarios.scenario_of(Cell.open(cell.path)) is None


def test_apply_scenario_refuses_bad_input(tmp_path):
    real = Cell.create(tmp_path / "real", robot="ur10e")
    with pytest.raises(CellError):
        apply_scenario(real, "cold_robot")
    virt = Cell.create(tmp_path / "v", robot="ur10e", virtual_seed=1)
    with pytest.raises(DataError, match="Unknown training scenario"):
        apply_scenario(virt, "motor_swap_j9")
    assert "scenario" not in yaml.safe_load((virt.path / "cell.yaml").read_text())["virtual"]


# ------------------------------------------------------------------ 01 master: motor_swap_j3
def test_motor_swap_j3_fails_the_reference_mark_check_on_joint_3_only(ur10e):
    ok_cell = VirtualCell(ur10e, seed=SEED)
    scenarios._motor_swap_j3(ok_cell, 0.0)  # the same mastered robot, without the bad swap
    from calibkit.workflow.virtual.master import read_reference_marks

    good = mastering.mastering_from_marks(ur10e, read_reference_marks(ok_cell))
    bad = mastering.mastering_from_marks(
        ur10e, read_reference_marks(faulted(ur10e, "motor_swap_j3")))
    assert good.ok and good.failing == []
    assert not bad.ok and bad.failing == ["elbow_joint"]
    assert bad.table.loc["elbow_joint", "correction_deg"] == pytest.approx(0.2, abs=0.01)
    assert bad.summary()["max_tool_effect_mm"] > 1.0


# ------------------------------------------------------------------ 02 warm-up: cold_robot
def _warm_verdict(vc, ref_rng=3):
    q_refs = vc.random_reachable_poses(3, rng=np.random.default_rng(ref_rng))
    vc.warm_up(2 * 3600.0)  # the engineer starts the warm-up program (or believes so)
    from calibkit.workflow.virtual.warmup import drift_series

    df = drift_series(vc, q_refs, duration_s=1800.0, interval_s=60.0)
    return thermal.analyse_drift(df, drift_tol_mm=0.025, rate_tol_mm_per_min=0.002)


def test_cold_robot_is_not_warm_in_the_warmup_step(ur10e):
    good = _warm_verdict(VirtualCell(ur10e, seed=SEED))
    bad = _warm_verdict(faulted(ur10e, "cold_robot"))
    assert good.warm
    assert not bad.warm and bad.remaining_mm > 0.025


def test_cold_robot_identified_cold_misses_the_warm_validation(ur10e):
    """The trainee who ignores the verdict: fitted cold, validated hours later (warm)."""
    def run(vc):
        q = vc.random_reachable_poses(40, rng=np.random.default_rng(1))
        qv = vc.random_reachable_poses(60, rng=np.random.default_rng(2))
        vc.warm_up(2 * 3600.0)
        res = identify(ur10e, vc.measurement_set(vc.measure_poses(q)), "full+compliance")
        vc.wait(3 * 3600.0)
        return res.evaluate(vc.measurement_set(vc.measure_poses(qv)))["rms_mm"]

    good, bad = run(VirtualCell(ur10e, seed=SEED)), run(faulted(ur10e, "cold_robot"))
    assert good < 0.03 and bad > 2.5 * good


# ------------------------------------------------------------------ 05 TCP: bad_tcp
TOOL = se3.matrix_from_xyz_rpy([0.012, -0.008, 0.185], np.radians([0.0, 20.0, 0.0]))


def _touches(vc, ur10e):
    op = TouchOperator(vc, TOOL, ur10e, jog_sigma=0.05e-3, rng=np.random.default_rng(1))
    q = op.touches(op.default_point(), tcp.touch_orientations(6, tilt_deg=45))
    F = ur10e.fk(q)
    return F, tcp.tcp_from_touches(F)


def test_fault_free_cell_declares_its_real_tool(tmp_path):
    """A virtual cell's default declarations (notebooks 05 and 06) are the mounted tool's: the
    drawing's TCP within 0.1–0.3 mm of the real one, the data sheet's payload; cell.yaml's
    ``tool:`` section overrides them; a real cell without one is told what to add."""
    cell = Cell.create(tmp_path / "v", robot="ur10e", virtual_seed=SEED)
    d = cell.declared_tool()
    assert d == declared_tool(SEED)
    off = np.linalg.norm(np.subtract(d["tcp_xyz_mm"], np.asarray(TOOL[:3, 3]) * 1e3))
    assert 0.1 - 0.01 <= off <= 0.3 + 0.01
    assert d["mass_kg"] == pytest.approx(demo_tool(SEED)["mass_kg"], abs=0.05)
    assert d["mass_kg"] == 8.1
    cell.config["tool"] = {"mass_kg": 2.5}
    assert cell.declared_tool()["mass_kg"] == 2.5
    assert cell.declared_tool()["tcp_xyz_mm"] == d["tcp_xyz_mm"]
    real = Cell.create(tmp_path / "r", robot="ur10e")
    with pytest.raises(CellError, match="declares no mass_kg"):
        real.declared_tool(["mass_kg"])


def _fault_free_tcp():
    return np.array(declared_tool(SEED)["tcp_xyz_mm"]) / 1e3


def test_bad_tcp_fails_the_touch_check(ur10e):
    """On a robot that is its nominal model (the TCP check isolated, as in test_tcp): the
    fault-free cell's drawing TCP passes the touch check of notebook 05 (not flagged), the
    scenario's declared TCP fails it."""
    F, fit = _touches(VirtualCell(ur10e, seed=SEED, config=SimConfig.error_free()), ur10e)
    declared = np.array(SCENARIOS["bad_tcp"].parameters["05_tcp_frames"]["cad_xyz_mm"]) / 1e3
    good = tcp.touch_check(_fault_free_tcp(), F, fitted=fit)
    bad = tcp.touch_check(declared, F, fitted=fit)
    # the touches (σ ~ 0.02 mm) are sharper than the drawing's tolerance, so the right drawing
    # is a few σ off — far from the wrong one's hundreds
    assert good["ok"] and good["offset_norm_mm"] < 0.3 and good["offset_sigma"] < 20
    assert not bad["ok"] and bad["offset_norm_mm"] > 4.0 and bad["offset_sigma"] > 20


def test_bad_tcp_stands_out_of_the_robot_error_on_the_uncalibrated_cell(ur10e):
    """Seed-7 robot with its geometric errors, nominal controller model: the touch check's
    absolute 0.3 mm fails even the true TCP (the nominal flange is not the physical one), but
    the declared TCP is ~10x further from the fitted one than the true TCP is."""
    F, fit = _touches(VirtualCell(ur10e, seed=SEED), ur10e)
    declared = np.array(SCENARIOS["bad_tcp"].parameters["05_tcp_frames"]["cad_xyz_mm"]) / 1e3
    good = tcp.touch_check(_fault_free_tcp(), F, fitted=fit)
    bad = tcp.touch_check(declared, F, fitted=fit)
    assert good["offset_norm_mm"] < 1.0 and bad["offset_norm_mm"] > 6 * good["offset_norm_mm"]
    assert bad["spread_mm"] > 4 * good["spread_mm"]


# ------------------------------------------------------------------ 06 payload: wrong_payload
def test_wrong_payload_is_flagged_by_the_payload_step(ur10e):
    tool = demo_tool(SEED)
    vc = VirtualCell(ur10e, seed=SEED)
    vc.set_payload(tool["mass_kg"], tool["com"], tool["inertia"])
    ft = payload.identify_payload_ft(
        ur10e, measure_static_wrenches(vc, FTSensor(vc), payload.ft_pose_plan(ur10e, 6),
                                       samples=50))
    p = SCENARIOS["wrong_payload"].parameters["06_payload"]
    wrong = payload.InertialParameters(p["declared_mass_kg"],
                                       np.asarray(p["declared_com_mm"]) / 1e3, np.zeros((3, 3)))
    d = declared_tool(SEED)  # what the fault-free cell declares (notebook 06's default)
    right = payload.InertialParameters(d["mass_kg"], np.asarray(d["com_mm"]) / 1e3, np.zeros((3, 3)))
    poses = payload.ft_pose_plan(ur10e, 8, seed=1)
    tol = calibkit.cell.DEFAULT_TOLERANCES
    for declared, is_wrong in ((right, False), (wrong, True)):
        dm = abs(ft.params.mass - declared.mass)
        dc = np.linalg.norm(ft.params.com - declared.com) * 1e3
        flagged = dm > max(3 * ft.mass_std, tol["payload_mass_tol_kg"]) \
            or dc > max(3 * np.linalg.norm(ft.com_std) * 1e3, tol["payload_com_tol_mm"])
        assert flagged == is_wrong, (declared.mass, dm, dc)
    # what the wrong declaration costs in path accuracy (sag left uncompensated): it grows with
    # the mass error and is zero for the right declaration
    sag_wrong = payload.deflection_effect(ur10e, poses, ft.params, wrong)["error_mm"].max()
    sag_right = payload.deflection_effect(ur10e, poses, ft.params, right)["error_mm"].max()
    assert sag_wrong > 10 * sag_right


# ------------------------------------------------------------------ 07 hand-eye
def test_handeye_no_rotation_is_single_axis(ur10e):
    vc = VirtualCell(ur10e, seed=SEED)
    q_ref = vc.random_reachable_poses(1, rng=np.random.default_rng(4))[0]
    rng = np.random.default_rng(5)
    good_q = q_ref + rng.normal(0, np.radians(15), (12, ur10e.n_joints)) * [0, 0, 0, 1, 1, 1]
    bad_q = scenarios.single_axis_views(ur10e, q_ref, 12)
    good = handeye.diagnose_motions(ur10e.fk(good_q))
    bad = handeye.diagnose_motions(ur10e.fk(bad_q))
    assert good.ok and good.degenerate is None
    assert not bad.ok and bad.degenerate == "single_axis"
    with pytest.raises(DataError, match="one axis"):
        handeye.require_observable(bad)


# ------------------------------------------------------------------ 04 identify: tracker_bumped
def _session(vc, ur10e):
    q = vc.random_reachable_poses(40, rng=np.random.default_rng(1))
    qv = vc.random_reachable_poses(40, rng=np.random.default_rng(2))
    vc.warm_up(2 * 3600.0)
    df = vc.measure_poses(q)
    tr = vc.measurement_set(df)
    va = vc.measurement_set(vc.measure_poses(qv))
    res = identify(ur10e, tr, "full+compliance")
    tr.meta["t_range_s"] = (float(df["t"].min()), float(df["t"].max()))
    return res, tr, va


def test_tracker_bumped_breaks_the_fit(ur10e):
    good, tr_g, va_g = _session(VirtualCell(ur10e, seed=SEED), ur10e)
    vb = faulted(ur10e, "tracker_bumped")
    bad, tr_b, va_b = _session(vb, ur10e)
    assert [e["name"] for e in vb.scenario_events] == ["tracker_bumped"]
    t_bump = vb.scenario_events[0]["t_s"]
    t0, t1 = tr_b.meta["t_range_s"]
    assert t0 < t_bump < t1  # mid-way through the training poses
    noise_mm = float(np.sqrt(3) * np.median(tr_g.point_std)) * 1e3
    g, b = good.train["rms_mm"], bad.train["rms_mm"]
    assert g < 2 * noise_mm, (g, noise_mm)
    assert b > 5 * noise_mm and b > 4 * g, (b, g)
    vg, vb_ = good.evaluate(va_g)["rms_mm"], bad.evaluate(va_b)["rms_mm"]
    assert vg < 0.05 and vb_ > 0.3


def test_handeye_no_rotation_stops_notebook_07_with_the_reason(tmp_path):
    """On a `handeye_no_rotation` training cell, notebook 07 stops at its diagnostics and says why."""
    import os
    from pathlib import Path

    from calibkit.cell import Cell
    from calibkit.workflow.demo import execute_notebook
    from calibkit.core.errors import CalibkitError
    from calibkit.workflow.scenarios import apply_scenario

    cell = Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=7)
    apply_scenario(cell, "handeye_no_rotation")
    nb = Path(__file__).resolve().parents[1] / "notebooks" / "07_handeye.ipynb"
    env = dict(os.environ, CALIBKIT_CELL=str(cell.path), CALIBKIT_SMOKE="1")
    with pytest.raises(CalibkitError, match=r"degenerate \(single_axis\).*only the last joint"):
        execute_notebook(nb, tmp_path / "07.ipynb", env=env)
    assert not cell.has_result("07_handeye")


def test_cad_tolerance_passes_the_right_drawing_and_fails_bad_tcp(ur10e):
    """With the cell's default CAD tolerance (cad_tcp_tol_mm, 1 mm) the fault-free drawing
    passes the touch check on the uncalibrated robot and bad_tcp's does not."""
    from calibkit.cell import DEFAULT_TOLERANCES

    tol = DEFAULT_TOLERANCES["cad_tcp_tol_mm"] / 1e3
    F, fit = _touches(VirtualCell(ur10e, seed=SEED), ur10e)
    declared = np.array(SCENARIOS["bad_tcp"].parameters["05_tcp_frames"]["cad_xyz_mm"]) / 1e3
    good = tcp.touch_check(_fault_free_tcp(), F, fitted=fit, tol=tol)
    bad = tcp.touch_check(declared, F, fitted=fit, tol=tol)
    print(f"\nCAD touch check spread: fault-free {good['spread_mm']:.2f} mm, "
          f"bad_tcp {bad['spread_mm']:.2f} mm, tolerance {tol * 1e3:.1f} mm")
    assert good["ok"] and not bad["ok"]


# ------------------------------------------------------------------ 04 identify: loose_target
def test_loose_target_breaks_the_fit(ur10e):
    good, tr_g, _ = _session(VirtualCell(ur10e, seed=SEED), ur10e)
    vb = faulted(ur10e, "loose_target")
    bad, tr_b, _ = _session(vb, ur10e)
    assert [e["name"] for e in vb.scenario_events] == ["loose_target"]
    t0, t1 = tr_b.meta["t_range_s"]
    assert t0 < vb.scenario_events[0]["t_s"] < t1
    noise_mm = float(np.sqrt(3) * np.median(tr_g.point_std)) * 1e3
    g, b = good.train["rms_mm"], bad.train["rms_mm"]
    assert g < 2 * noise_mm and b > 5 * noise_mm and b > 4 * g, (g, b, noise_mm)


@pytest.mark.parametrize("name", ["wrong_zero", "bad_tcp", "wrong_payload", "tracker_bumped",
                                  "collision", "validation_leak",
                                  "loose_target"])
def test_drawn_sizes_differ_and_apply(name, ur10e):
    """A course draws a size per trainee; the same draw gives the same size."""
    sizes = [scenarios.draw_params(name, np.random.default_rng(s)) for s in range(6)]
    assert sizes[0] == scenarios.draw_params(name, np.random.default_rng(0))
    assert len({str(s) for s in sizes}) >= 2
    sc = SCENARIOS[name]
    if sc.apply is not None:
        vc = VirtualCell(ur10e, seed=SEED)
        sc.apply(vc, **sizes[1])
    if sc.declares is not None:
        assert set(sc.declares(sizes[1], SEED)) <= {"tcp_xyz_mm", "mass_kg", "com_mm"}


# ------------------------------------------------------------------ 04 identify: validation_leak
@pytest.mark.parametrize("leak", [0, 6])
def test_validation_leak_fails_the_holdout_check(tmp_path, ur10e, leak):
    """The fitting export holding hold-out rows fails 04's 'Validation poses not used to fit'."""
    from calibkit.workflow import checklist_items as ui
    from calibkit.io import read_measurements
    from calibkit.workflow.virtual.collect import measure

    cell = Cell.create(tmp_path / "cell", robot="ur10e", virtual_seed=SEED)
    rng = np.random.default_rng(3)
    vc = VirtualCell(ur10e, seed=SEED)
    plans = {"train": vc.random_reachable_poses(12, rng=rng),
             "validation": vc.random_reachable_poses(8, rng=rng)}
    names = measure(cell, plans, warm_up_s=0.0, leak_validation_poses=leak)
    q = {r: read_measurements(cell.raw_path(n), joint_names=ur10e.joint_names)[1].q
         for r, n in names.items()}
    assert len(q["train"]) == 12 + leak
    ok, note = ui._auto_holdout(cell, {"q_fit": q["train"], "q_test": q["validation"]})
    assert ok == (leak == 0), note
    if leak:
        assert f"{leak} of 8 hold-out poses were used to fit" in note
    sc = SCENARIOS["validation_leak"]
    assert sc.sized({"n_poses": 7})["03_collect"]["leak_validation_poses"] == 7


# ------------------------------------------------------------------ 08 validate: collision
def test_collision_after_calibration_misses_the_goal(ur10e):
    """The calibrated model meets the goal on the robot it was measured on, not after the
    collision (the validation's virtual operator applies it: scenarios.apply_later)."""
    vc = VirtualCell(ur10e, seed=SEED)
    res, _, _ = _session(vc, ur10e)
    qv = vc.random_reachable_poses(40, rng=np.random.default_rng(4))
    good = res.evaluate(vc.measurement_set(vc.measure_poses(qv)))["mean_mm"]
    SCENARIOS["collision"].later(vc)
    assert [e["name"] for e in vc.scenario_events] == ["collision"]
    bad = res.evaluate(vc.measurement_set(vc.measure_poses(qv)))["mean_mm"]
    goal = 0.2  # mm, the cell's default accuracy goal
    assert good < goal / 5 and bad > 2 * goal, (good, bad)
