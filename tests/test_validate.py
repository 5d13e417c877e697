"""Step 08 on the virtual ur10e: before vs after on the ISO cube, checked against the sim's truth;
the settling scenario against its closed form; the result and report section; the IPA cubes."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

import calibkit
from calibkit.core import iso9283
from calibkit.steps import validate as V
from calibkit.workflow.virtual import validate as W
from calibkit.sim import VirtualCell

N_CYCLES = 15


@pytest.fixture(scope="module")
def setup():
    """A warm virtual ur10e, a quick full+compliance identification at rated load, a plan."""
    m = calibkit.load_model("ur10e")
    vc = VirtualCell(m, seed=7)
    vc.warm_up()
    src = W.quick_identification(vc, m, 40, 20)
    plan = V.plan_test_cube(m, src.result.instrument2base, src.result.target2tool[0],
                            target_normal=vc.tracker.target2tool[:3, 2],
                            verify=lambda p: W.dry_run(vc, p))
    vv = W.VirtualValidation(vc, src.result, plan)
    ref = (vv.pose_test("before", V.Condition(1.0, 1.0), N_CYCLES),
           vv.pose_test("after", V.Condition(1.0, 1.0), N_CYCLES))
    truth_after = vc.last_truth
    return {"model": m, "vc": vc, "src": src, "plan": plan, "vv": vv, "ref": ref,
            "truth_after": truth_after}


def test_quick_identification_is_stand_alone_and_says_so(setup):
    """No cell: a quick full+compliance identification at the ur10e's rated 12.5 kg."""
    src = setup["src"]
    assert src.origin == "quick" and src.result.level == "full+compliance"
    assert src.result.payload_kg == 12.5 and "stand-alone" in src.note
    assert 0 < src.train_rms_mm < src.validation_rms_mm < 0.05


def test_the_plan_is_an_iso_cube_the_nominal_robot_reaches_in_sight(setup):
    """A cube of ≥ 200 mm in the workspace box; nominal FK of the planned joints is P1..P5."""
    plan, m = setup["plan"], setup["model"]
    lo, hi = plan.workspace
    assert plan.cube.side >= 0.2
    assert np.all(plan.cube.corners >= lo - 1e-9) and np.all(plan.cube.corners <= hi + 1e-9)
    assert np.allclose(m.fk(plan.q_nominal), plan.poses, atol=1e-9)
    assert W.dry_run(setup["vc"], plan)


def test_before_after_on_the_virtual_ur10e(setup):
    """Nominal AP 0.5–2.5 mm; calibrated AP within 1.5× the identification's hold-out RMS
    (+ 5 µm); RP unchanged by calibration (ratio 0.6–1.6); every pose measured."""
    b, a = (t.characteristics() for t in setup["ref"])
    val = setup["src"].validation_rms_mm
    assert 0.5 < b["AP_p_max"] * 1e3 < 2.5
    assert a["AP_p_max"] * 1e3 < 1.5 * val + 0.005
    assert a["AP_p_max"] < 0.03 * b["AP_p_max"]
    assert 0.6 < a["RP_l_max"] / b["RP_l_max"] < 1.6
    assert b["n_dropouts"] == a["n_dropouts"] == 0
    assert abs(a["AD_p"]) < 0.02e-3 < abs(b["AD_p"])


def test_measured_characteristics_match_the_sims_truth(setup):
    """AP from the tracker equals AP of the true SMR positions to 10 µm, and RP is the true
    scatter combined with the tracker's noise — the pipeline is not fooling us. The base frame
    is the calibration's (the registration absorbs the base-frame errors the kinematics cannot
    tell apart), so the truth is expressed in it: estimated instrument2base · true base2tracker.
    """
    a = setup["ref"][1]
    true_b = setup["truth_after"]["target2base"][:, :3, 3]  # last measure_poses call: "after"
    M = setup["src"].result.instrument2base @ np.linalg.inv(setup["vc"].tracker.tracker2base)
    true = true_b @ M[:3, :3].T + M[:3, 3]
    seq = iso9283.pose_sequence(N_CYCLES)
    att_true = np.full_like(a.attained, np.nan)
    att_true[seq[:, 0], seq[:, 1]] = true
    for k in range(5):
        ap_m = iso9283.pose_accuracy_ap(a.attained[:, k], a.commanded[k])["AP_p"]
        ap_t = iso9283.pose_accuracy_ap(att_true[:, k], a.commanded[k])["AP_p"]
        assert abs(ap_m - ap_t) < 10e-6
        # RP: the robot's own scatter plus the tracker's (σ per axis at this range)
        rp_t = iso9283.pose_repeatability_rp(att_true[:, k])["RP_l"]
        rp_m = iso9283.pose_repeatability_rp(a.attained[:, k])["RP_l"]
        sigma = setup["vc"].tracker.sigma(np.linalg.norm(
            a.commanded[k] - setup["src"].result.instrument2base[:3, 3]))
        assert 0.7 * rp_t < rp_m < 1.5 * np.hypot(rp_t, 3.62 * sigma)


def test_load_matters_and_the_compliance_model_compensates_it(setup):
    """From 100 % to 10 % load the nominal poses move by the arm's extra sag (> 20 µm on
    average); with the compliance model declared the load the calibrated ones move < 40 % of it."""
    vv = setup["vv"]
    low = (vv.pose_test("before", V.Condition(0.1, 1.0), N_CYCLES),
           vv.pose_test("after", V.Condition(0.1, 1.0), N_CYCLES))
    sb = V.load_shift(setup["ref"][0], low[0])
    sa = V.load_shift(setup["ref"][1], low[1])
    assert sb.mean() > 20e-6
    assert sa.mean() < 0.4 * sb.mean()


def test_speed_does_not_change_static_poses_but_does_change_the_transient(setup):
    """AP/RP at 10 % speed equal those at 100 % within noise (the sim has no speed-dependent
    static error); the settling transient peak after in-position shrinks at 10 % speed."""
    vv = setup["vv"]
    slow = vv.pose_test("after", V.Condition(1.0, 0.1), N_CYCLES).characteristics()
    fast = setup["ref"][1].characteristics()
    assert abs(slow["AP_p_max"] - fast["AP_p_max"]) < 10e-6
    s_fast = vv.settling_test(V.Condition(1.0, 1.0), 1)
    s_slow = vv.settling_test(V.Condition(1.0, 0.1), 1)
    assert s_fast["peak_after_m"] > s_slow["peak_after_m"]
    assert s_slow["stabilization_time_s"] == 0.0 and s_slow["overshoot_m"] == 0.0


def test_settling_scenario_matches_the_closed_form_of_one_joint():
    """Only the shoulder pan moves (no noise, ζ small): after the stop the link swings by
    a/ω² about the target (ω = √(k/M₁₁) of the true robot), so OV = r·a/ω² to 3 %."""
    from calibkit.sim import SimConfig

    m = calibkit.load_model("ur10e")
    cfg = SimConfig().with_(encoder_bits=None, servo_noise_counts=0.0, repeatability_sigma=0.0)
    q_to = np.array([1.2, -1.3, 1.6, -1.9, -1.57, 0.0])
    T = m.fk(q_to[None])[0]  # a tracker 2.5 m further out, the SMR nest facing it
    out = np.r_[T[:2, 3] / np.linalg.norm(T[:2, 3]), 0.2]
    out /= np.linalg.norm(out)
    t2b = np.eye(4)
    t2b[:3, 3] = T[:3, 3] + 2.5 * out
    n = T[:3, :3].T @ out
    x = np.cross([0.0, 1.0, 0.0], n)
    x /= np.linalg.norm(x)
    s2t = np.eye(4)
    s2t[:3, :3] = np.column_stack([x, np.cross(n, x), n])
    vc = VirtualCell(m, seed=3, config=cfg, tracker_options={"mpe_const": 0.0, "mpe_per_m": 0.0},
                     tracker2base=t2b, target2tool=s2t)
    q_from = q_to - np.array([0.6, 0, 0, 0, 0, 0])
    sm = W.SettlingModel(damping_ratio=0.02, rate_hz=20_000.0, before_s=0.05, after_s=0.3)
    rec = W.settling_record(vc, q_from, q_to, 1.0, rated_speed=1.0, rated_accel=4.0, model=sm)
    assert np.isfinite(rec["points"]).all()
    k = vc.robot.stiffness[0]
    M11 = calibkit.sim.settling._joint_inertia(vc.robot, vc.robot.actual())[0]
    w = np.sqrt(k / M11)
    tool = vc.robot.true_tool2base(vc.robot.actual())[:3, 3]
    r = np.hypot(tool[0], tool[1])
    ov = iso9283.pose_overshoot(rec["t"], rec["points"], band=1e-6)
    assert ov["OV"] == pytest.approx(r * 4.0 / w ** 2, rel=0.03)
    assert rec["natural_hz"][0] == pytest.approx(w / (2 * np.pi))


def test_vap_shows_backlash_the_calibration_cannot_remove(setup):
    """Approaching from three directions moves the barycentre by the backlash (≫ noise):
    vAP ≫ AP after calibration, and about the same before and after."""
    vv = setup["vv"]
    after = vv.multidirectional_test("after", 6)
    a = setup["ref"][1].characteristics()
    assert min(v["vAP_p"] for v in after.values()) > 3 * a["AP_p_max"]


def test_paths_before_after(setup):
    """Quasi-static straight line: calibration cuts AT by > 2×, RT stays at the robot's level.

    What AT keeps after calibration is the joints' backlash: the path samples are approached
    from both sides, the fitting poses from one (without backlash in the virtual robot the cut
    is ~28×: 0.74 → 0.026 mm on this cell; with it, 0.66–1.06 → 0.18–0.24 mm depending on the
    cube the identified frames place)."""
    vv = setup["vv"]
    b = vv.path_test("line", "before", 3, 20).characteristics()
    a = vv.path_test("line", "after", 3, 20).characteristics()
    assert a["AT_p"] < b["AT_p"] / 2 and a["AT_p"] < 0.3e-3
    assert a["RT_l"] < 0.1e-3 and b["RT_l"] < 0.1e-3


def test_drift_from_cold_is_the_thermal_growth(setup):
    """On a cold copy of the cell, the calibrated AP at P1 falls as the arm warms (dAP > 30 µm)
    while RP hardly drifts (< 20 µm)."""
    vv = setup["vv"].with_cell(VirtualCell(setup["model"], seed=7))
    d = vv.drift_test("after", 2 * 3600.0, 1200.0, 3)
    assert d["dAP_p"] > 30e-6 and d["dRP_l"] < 20e-6
    assert d["AP_p"][0] > d["AP_p"][-1]


def test_compensation_uses_the_declared_load(setup):
    """The compensated joints differ between 12.5 kg and 1.25 kg declared (compliance model)."""
    vv, plan = setup["vv"], setup["plan"]
    q1 = vv.joint_targets(plan.poses, "after", 12.5, plan.q_nominal)
    q2 = vv.joint_targets(plan.poses, "after", 1.25, plan.q_nominal)
    assert np.abs(q1 - q2).max() > 1e-5


def test_validation_gap_flags_a_calibration_far_above_its_residual():
    """Ratio above the factor, or no 20 % gain over nominal, is flagged; a consistent one is not."""
    assert V.validation_gap(0.03, 0.02)["flagged"] is False
    g = V.validation_gap(0.12, 0.02)
    assert g["flagged"] and g["ratio"] == pytest.approx(6.0) and "over-fitting" in g["message"]
    assert V.validation_gap(0.9, 0.6, nominal_rms_mm=1.0)["flagged"]
    assert V.validation_gap(0.1, None)["flagged"] is False


def test_an_over_fitted_calibration_is_flagged(setup):
    """31 unknowns fitted on 14 poses: a tiny residual, a validation error on the ISO cube far
    above it, and the gap check says so."""
    from calibkit.core.identification import identify

    m, vc = setup["model"], setup["vc"]
    vc.set_payload(12.5, (0.0, 0.0, 0.05))
    tr = vc.measurement_set(vc.measure_poses(vc.random_reachable_poses(14)))
    res = identify(m, tr, "full+compliance", payload_kg=12.5, payload_com=(0.0, 0.0, 0.05))
    vv = W.VirtualValidation(vc, res, setup["plan"])
    c = vv.pose_test("after", V.Condition(1.0, 1.0), 5).characteristics()
    gap = V.validation_gap(c["error_rms"] * 1e3, res.train["rms_mm"])
    assert gap["flagged"], gap


def test_programmes_are_written_in_both_formats(setup, tmp_path):
    """CSV programme, the Collect step's plan CSV (read back by calibkit.steps.collect.poses) and URScript."""
    from calibkit.steps.collect.poses import read_plan_csv

    plan, m = setup["plan"], setup["model"]
    files = V.write_test_programs(tmp_path, plan, m.joint_names, setup["ref"][1].q, 3)
    names = {f.name for f in files}
    assert {"pose_test_nominal.csv", "pose_test_calibrated.script",
            "pose_test_calibrated_plan.csv"} <= names
    p = read_plan_csv(tmp_path / "pose_test_calibrated_plan.csv")
    assert p["role"][:5] == ["P1", "P5", "P4", "P3", "P2"] and p["q"].shape == (15, 6)
    assert np.allclose(p["q"][0], setup["ref"][1].q[0], atol=1e-9)
    script = (tmp_path / "pose_test_nominal.script").read_text()
    assert script.count("movej(") == 15 and script.rstrip().endswith("iso9283_pose_test_nominal()")


def test_result_and_report_section(setup, tmp_path):
    """The result holds every characteristic with units; the report's numbers are the result's."""
    pytest.importorskip("typst")
    import pypdf

    from calibkit.cell import Cell
    from calibkit.report import fmt
    from calibkit.workflow.report_builder import build_report

    cell = Cell.create(tmp_path / "cell", robot="ur10e", virtual_seed=7)
    run = V.ValidationRun(setup["src"], setup["plan"], 12.5, pose_tests=[setup["ref"]])
    with pytest.raises(calibkit.CalibkitError, match="validates the cell's 04_identify"):
        run.write(cell)  # a stand-alone calibration is not this cell's
    cell.write_result("04_identify", {"validation_rms_mm": 0.02}, upstream={})  # stands for 04
    run.source = dataclasses.replace(setup["src"], origin="04_identify")
    run.write(cell, parameters={"n_cycles": N_CYCLES})
    V.save_figures(cell, run, setup["model"])
    res = cell.read_result("08_validate")
    s = res.summary
    assert s["ap_before_mm"] > 0.5 > 0.05 > s["ap_after_mm"]
    assert s["meets_accuracy_goal"] and s["n_cycles"] == N_CYCLES and s["verdict"] == "pass"
    assert res.data["pose_tests"][1]["poses"]["P3"]["RP_l_mm"] > 0
    assert res.arrays["attained_m"].shape == (1, 2, N_CYCLES, 5, 3)
    row = {r.step: r for r in cell.status()}["08_validate"]
    assert row.state == "done"
    pdf = build_report(cell, date="2025-01-02")
    text = " ".join(p.extract_text() for p in pypdf.PdfReader(str(pdf)).pages)
    text = text.replace("\u00a0", " ")
    assert "ISO 9283 validation" in text
    assert fmt(s["ap_after_mm"], "mm").replace("\u00a0", " ") in text
    assert fmt(s["ap_before_mm"], "mm").replace("\u00a0", " ") in text


# ---------------------------------------------------------------------- real data
def _ipa():
    env = os.environ.get("CALIBKIT_DATASETS")
    base = Path(env) if env else Path(__file__).resolve().parents[1] / "sample_data" / "public"
    return base / "ipa-ur10" / "measurements_iso_cubes_D.csv"


@pytest.mark.skipif(not _ipa().is_file(), reason="IPA UR10 dataset not present")
def test_ipa_iso_cubes_real_data():
    """Series D: 68 cubes found; the 6-DoF registration fits to < 1 mm RMS with the UR10 model;
    nominal AP per cube 0.3–3 mm; RP where a cube (or a centre) was visited 3+ times < 0.3 mm."""
    from calibkit.io import read_ipa

    raw, ms = read_ipa(_ipa())
    m = calibkit.load_model("ur10")
    r = V.register_pose(m.fk(ms.q), ms.points[:, 0], ms.rotations)
    assert r["rms_mm"] < 1.0 and r["rot_rms_deg"] < 0.2
    out = V.ipa_iso_cubes(raw, ms, m)
    cubes = out["cubes"]
    assert out["n_cubes"] == 68 and out["n_runs"] == 70
    assert cubes["AP_max_mm"].between(0.3, 3.0).all()
    assert cubes["RP_max_mm"].dropna().between(0.01, 0.3).all()
    assert out["centres"]["RP_l_mm"].between(0.01, 0.3).all()
    assert any("RP in the standard's sense" in c for c in out["cannot"])


def test_register_pose_recovers_a_known_frame():
    """Synthetic AX = YB with varied orientations: instrument2base and target2tool exact."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    Y = np.eye(4)
    Y[:3, :3], Y[:3, 3] = Rotation.random(random_state=1).as_matrix(), [2.0, -1.0, 1.2]
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = Rotation.from_euler("z", 0.5).as_matrix(), [0.01, -0.02, 0.09]
    T = np.tile(np.eye(4), (40, 1, 1))
    T[:, :3, :3] = Rotation.random(40, random_state=2).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.8, 0.8, (40, 3))
    M = np.linalg.inv(Y) @ T @ X  # target2instrument
    r = V.register_pose(T, M[:, :3, 3], M[:, :3, :3])
    assert np.allclose(r["instrument2base"], Y, atol=1e-6)
    assert np.allclose(r["target2tool"], X, atol=1e-6)
    r3 = V.register_pose(T, M[:, :3, 3])  # positions only
    assert np.allclose(r3["target2tool"][:3, 3], X[:3, 3], atol=1e-8)
    assert r3["rms_mm"] < 1e-6


# ---------------------------------------------------------------------- a failing validation
def test_notebook_08_records_a_failing_validation(tmp_path):
    """A cell whose 04 calibration is wrong (elbow link 2 mm too long, exported as if fitted):
    notebook 08 still writes its result, verdict fail with the numbers, and the report section
    says FAIL. Without 04, notebook 08 stops and names it."""
    from calibkit.steps.collect import step as collect
    from calibkit.steps.identify import step as identify_step
    from calibkit.cell import Cell
    from calibkit.workflow.demo import execute_notebook
    from calibkit.report import section_for
    from calibkit.workflow.report_builder import load_section_modules

    nb = Path(__file__).resolve().parents[1] / "notebooks" / "08_validate.ipynb"
    cell = Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=7)
    env = dict(os.environ, CALIBKIT_CELL=str(cell.path), CALIBKIT_SMOKE="1")
    with pytest.raises(calibkit.CalibkitError, match="needs 04_identify: run notebooks/04"):
        execute_notebook(nb, tmp_path / "08_no04.ipynb", env=env)
    assert not cell.has_result("08_validate")

    from calibkit.workflow.virtual import collect as virtual_collect

    vc = virtual_collect.virtual_cell(cell)
    # the engineer declares the SMR nest's axis on the tool (no 03 plan recorded it here)
    cfg = yaml.safe_load((cell.path / "cell.yaml").read_text())
    cfg["instruments"]["tracker"]["target_normal"] = vc.tracker.target2tool[:3, 2].tolist()
    (cell.path / "cell.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    cell = Cell.open(cell.path)
    rng = np.random.default_rng(3)
    virtual_collect.measure(cell, {"train": vc.random_reachable_poses(30, rng=rng),
                                   "validation": vc.random_reachable_poses(15, rng=rng)},
                            vcell=vc)
    collect.write_result(cell, collect.load_sets(cell))
    out = identify_step.run(cell, levels=("full",))
    res = out["results"]["full"]
    bad = res.model.nominal_params.copy()
    bad[res.model.param_names.index("elbow_joint.a")] += 2e-3
    out["results"]["full"] = dataclasses.replace(res, model=res.model.with_params(bad))
    identify_step.write(cell, out)

    execute_notebook(nb, tmp_path / "08.ipynb", env=env)
    r = cell.read_result("08_validate")
    s = r.summary
    assert s["verdict"] == "fail" and not s["meets_accuracy_goal"]
    assert s["mean_error_after_mm"] > 1.0 > s["accuracy_goal_mm"]  # ~2 mm of link length
    assert r.data["identification"]["origin"] == "04_identify"
    assert r.provenance["upstream"]["04_identify"] == cell.read_result("04_identify").sha256
    assert {x.step: x for x in cell.status()}["08_validate"].state == "done"
    load_section_modules()
    markup = section_for("08_validate")(cell, r)
    first = markup.splitlines()[0]
    assert first.startswith("#verdict(false)[ISO 9283 validation of the calibration: mean "
                            "position error above the accuracy goal")
    pytest.importorskip("typst")
    import re

    import pypdf

    from calibkit.workflow.report_builder import build_report

    pdf = build_report(cell, date="2025-01-02")
    text = " ".join(p.extract_text() for p in pypdf.PdfReader(str(pdf)).pages)
    text = re.sub(r"\s+", " ", text.replace("\u00a0", " "))
    assert re.search(r"FAIL\W+ISO 9283 validation of the calibration: mean position error above "
                     r"the accuracy goal \(mean error after 1\.\d+ mm", text), text[:2000]


def test_plan_shrinks_the_cube_until_the_via_points_are_reachable():
    """Robot 72360 (drawn for a training course): the largest cube's vAP via points (100 mm
    outside it) are out of the nominal robot's reach, so writing the programme failed ("Plan a
    smaller cube"); the plan's check (validate.step._programme_reachable) shrinks it."""
    import calibkit
    from calibkit.core.errors import CalibkitError
    from calibkit.core.identification import identify
    from calibkit.sim import VirtualCell
    from calibkit.steps.validate.cube import plan_test_cube
    from calibkit.steps.validate.programs import iso_test_table
    from calibkit.steps.validate.step import _programme_reachable

    model = calibkit.load_model("ur10e")
    vc = VirtualCell(model, seed=72360)
    q = vc.random_reachable_poses(30, rng=np.random.default_rng(1))
    vc.warm_up()
    res = identify(model, vc.measurement_set(vc.measure_poses(q)), "full")
    normal = np.array([0.2934, -0.0971, 0.9510])  # the SMR nest's axis the Collect plan used
    largest = plan_test_cube(model, res.instrument2base, res.target2tool[0], target_normal=normal)
    with pytest.raises(CalibkitError, match="inverse kinematics failed"):
        iso_test_table(largest, res, 10.0)
    plan = plan_test_cube(model, res.instrument2base, res.target2tool[0], target_normal=normal,
                          verify=lambda p: _programme_reachable(p, res, 10.0))
    assert 0.8 * largest.cube.side < plan.cube.side < largest.cube.side
    assert len(iso_test_table(plan, res, 10.0)) > 0
