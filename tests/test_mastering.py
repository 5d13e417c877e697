"""Mastering: reference marks, circle-point analysis and zero shifts, against the virtual
cell's ground truth (pinocchio joint placements, the true encoder-zero errors) and closed forms."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import calibkit
from calibkit.steps import master as M
from calibkit.core.errors import CalibkitError, DataError
from calibkit.sim import SimConfig, VirtualCell
from calibkit.workflow.virtual import master as V

UR = calibkit.load_model("ur10e")


def _sweeps(vcell, n_points=12, step_deg=10.0):
    plan = V.sweep_plan(vcell, vcell.model, n_points=n_points, step_deg=step_deg)
    return plan, V.measure_sweeps(vcell, plan)


def _true_axes_in_tracker(vcell, sweeps):
    """Pinocchio's joint axis lines (tracker frame) at the middle of each joint's own sweep."""
    r = vcell.robot
    base2tracker = np.linalg.inv(vcell.tracker.tracker2base)
    q_true = vcell.last_truth["q_true"]
    dirs, pts = [], []
    for i, jid in enumerate(r._jid):
        rows = np.flatnonzero(sweeps["sweep"].to_numpy() == vcell.joint_names[i])
        r._fk(q_true[rows[len(rows) // 2]])
        o = r.data.oMi[jid]
        dirs.append(base2tracker[:3, :3] @ o.rotation[:, 2])  # URDF export: axis along z
        pts.append(base2tracker[:3, :3] @ o.translation + base2tracker[:3, 3])
    return np.array(dirs), np.array(pts)


@pytest.fixture(scope="module")
def rigid():
    """A warm virtual robot without compliance, swept once (20 points)."""
    vc = VirtualCell(UR, seed=11, config=SimConfig().with_(compliance=False))
    vc.warm_up(3 * 3600)
    plan, sweeps = _sweeps(vc, n_points=20, step_deg=5.0)
    truth = _true_axes_in_tracker(vc, sweeps)
    return vc, plan, sweeps, M.circle_point_analysis(UR, sweeps), truth


@pytest.fixture(scope="module")
def ideal():
    """An error-free robot (geometry = nominal) swept once; only tracker noise."""
    vc = VirtualCell(UR, seed=5, config=SimConfig.error_free())
    plan, sweeps = _sweeps(vc, n_points=16, step_deg=5.0)
    return vc, plan, M.circle_point_analysis(UR, sweeps)


# ---- fits against closed forms ------------------------------------------------------------
def _circle(n, centre, radius, q, phase=0.3, noise=0.0, rng=None):
    e1, e2 = M.geometry._perp_basis(n)
    a = q + phase
    P = centre + radius * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
    if noise:
        P = P + rng.normal(0, noise, P.shape)
    return P


def test_fit_circle_recovers_a_known_circle_and_signs_the_axis():
    """Plane normal, centre, radius of a synthetic 40° arc; the normal follows +q (right hand)."""
    rng = np.random.default_rng(0)
    n = np.array([0.3, -0.2, 0.93])
    n /= np.linalg.norm(n)
    c = np.array([1.0, -0.5, 0.4])
    q = np.linspace(-0.35, 0.35, 20)
    f = M.fit_circle(_circle(n, c, 0.4, q, noise=10e-6, rng=rng), q)
    assert np.degrees(np.arccos(f.normal @ n)) < 0.02
    assert np.linalg.norm(f.centre - c) < 0.2e-3
    assert abs(f.radius - 0.4) < 0.1e-3
    assert abs(f.slope - 1) < 1e-3 and f.rms_mm < 0.02
    # the same points against a reading that decreases: the axis flips
    g = M.fit_circle(_circle(n, c, 0.4, q), -q)
    assert g.normal @ n == pytest.approx(-1.0, abs=1e-9)
    # stated uncertainty is the right size: the errors are within 4 sigma
    assert np.linalg.norm(f.centre - c) * 1e3 < 4 * f.centre_std_mm * np.sqrt(2) + 1e-3


def test_fit_line_recovers_a_translation():
    """Direction and 1:1 scale of a prismatic sweep."""
    rng = np.random.default_rng(1)
    u = np.array([0.6, 0.0, 0.8])
    q = np.linspace(0.0, 0.3, 15)
    P = np.array([0.2, 0.1, 0.0]) + np.outer(q, u) + rng.normal(0, 10e-6, (15, 3))
    f = M.fit_line(P, q)
    assert np.degrees(np.arccos(f.direction @ u)) < 0.01
    assert f.scale == pytest.approx(1.0, abs=1e-3)
    assert f.rms_mm < 0.03


def test_lever_arm_is_the_tool_displacement_per_radian():
    """lever_arms equals |dFK/dq_i| at the tool point (finite differences of the FK)."""
    q = np.array([0.3, -1.2, 1.4, -0.8, 1.1, 0.5])
    tp = np.array([0.0, 0.05, 0.2])
    L = M.lever_arms(UR, q, tool_point=tp)
    h = 1e-7
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        T1, T0 = UR.fk(q + e)[0], UR.fk(q - e)[0]
        d = (T1[:3, :3] @ tp + T1[:3, 3]) - (T0[:3, :3] @ tp + T0[:3, 3])
        assert L[i] == pytest.approx(np.linalg.norm(d) / (2 * h), rel=1e-6)


# ---- circle-point on the virtual cell ------------------------------------------------------
def test_measured_axes_match_the_true_axes(rigid):
    """Axis directions and lines against pinocchio's true joint axes, within the stated σ."""
    vc, _, _, cpa, (tdir, tpt) = rigid
    am = cpa.axis_model
    for i, j in enumerate(UR.joint_names):
        err = np.degrees(np.arccos(np.clip(am.directions[i] @ tdir[i], -1, 1)))
        sd = cpa.axes.loc[j, "direction_std_deg"]
        assert err < max(4 * sd, 0.005), (j, err, sd)
        assert err < 0.15, (j, err)
        off = am.points[i] - tpt[i]
        off -= tdir[i] * (off @ tdir[i])
        assert np.linalg.norm(off) < 0.06e-3, (j, np.linalg.norm(off))
    assert cpa.poe_rms_mm < 3 * np.sqrt(3) * cpa.noise_mm


def test_consecutive_axes_and_mdh_on_an_ideal_robot(ideal):
    """Angles, common normals and the measured MDH table of an error-free UR10e are the
    published geometry (a2 = 612.7 mm, a3 = 571.55 mm, d4 = 174.15 mm, d5 = 119.85 mm)."""
    _, _, cpa = ideal
    c = cpa.consecutive
    np.testing.assert_allclose(c["angle_deg"].to_numpy(), [90, 0, 0, 90, 90], atol=0.06)
    np.testing.assert_allclose(c["common_normal_mm"].to_numpy()[1:3], [612.7, 571.55], atol=0.1)
    assert list(c["parallel"]) == [False, True, True, False, False]
    nc = M.compare_with_nominal(UR, cpa)
    mdh = nc.mdh
    np.testing.assert_allclose(mdh["a_mm_change"].iloc[1:].abs(), 0, atol=0.25)
    np.testing.assert_allclose(mdh["alpha_deg_change"].iloc[1:].abs(), 0, atol=0.06)
    np.testing.assert_allclose(mdh.loc[["wrist_1_joint", "wrist_2_joint"], "d_mm_measured"],
                               [174.15, 119.85], atol=0.25)
    assert not nc.flagged


def test_nominal_comparison_finds_a_middle_joint_zero_but_not_the_first(ideal):
    """A 0.1° zero error on the elbow shows as its θ error; on the base joint it is a rotation
    of the whole arm about axis 1, absorbed by the registration (needs the marks)."""
    _, plan, _ = ideal
    vc = VirtualCell(UR, seed=5, config=SimConfig.error_free())
    z = np.zeros(6)
    z[[0, 2]] = np.deg2rad(0.1)
    vc.robot.zero_offsets = z
    cpa = M.circle_point_analysis(UR, V.measure_sweeps(vc, plan))
    nc = M.compare_with_nominal(UR, cpa, tol_deg=0.02)
    t = nc.table
    assert t.loc["elbow_joint", "theta_error_deg"] == pytest.approx(0.1, abs=0.015)
    assert nc.flagged == ["elbow_joint"]
    assert not t.loc["shoulder_pan_joint", "observable_zero"]
    assert np.isnan(t.loc["shoulder_pan_joint", "theta_error_deg"])


def test_zero_shift_after_a_motor_replacement_is_recovered(rigid):
    """Same sweeps again after a 0.25° zero jump on wrist 1: the shift is recovered within
    0.003° and only that joint is flagged; with no change nothing is."""
    vc, plan, _, cpa, _ = rigid
    same = M.zero_shifts(cpa, V.measure_sweeps(vc, plan))
    assert same.changed == [] and same.consistent and same.matched
    truth_before = vc.robot.zero_offsets.copy()
    V.simulate_motor_replacement(vc, "wrist_1_joint", np.deg2rad(0.25))
    try:
        assert vc.robot.zero_offsets[3] - truth_before[3] == pytest.approx(np.deg2rad(0.25))
        zs = M.zero_shifts(cpa, V.measure_sweeps(vc, plan))
    finally:
        vc.robot.zero_offsets = truth_before
    assert zs.changed == ["wrist_1_joint"]
    assert zs.table.loc["wrist_1_joint", "shift_deg"] == pytest.approx(0.25, abs=0.003)
    others = zs.table.drop("wrist_1_joint")
    assert (others["shift_deg"].abs() < 4 * np.degrees(others["std_rad"]) + 1e-3).all()
    assert zs.consistent


def test_a_moved_tracker_is_not_mistaken_for_zero_shifts(rigid):
    """New sweeps seen from a tracker moved by 2 mm / 0.05°: the fit says it is inconsistent."""
    vc, plan, _, cpa, _ = rigid
    new = V.measure_sweeps(vc, plan)
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec([0.0, np.deg2rad(0.05), 0.0]).as_matrix()
    P = new[["tracker_x", "tracker_y", "tracker_z"]].to_numpy() @ R.T + [0.002, 0.0, 0.0]
    new[["tracker_x", "tracker_y", "tracker_z"]] = P
    zs = M.zero_shifts(cpa, new)
    assert not zs.consistent
    assert zs.residual_rms_mm > 3 * zs.expected_rms_mm


# ---- reference marks -----------------------------------------------------------------------
def test_reference_marks_find_and_fix_the_true_zero_errors():
    """Mark corrections match the true encoder-zero errors (within backlash and sag at the
    mastering pose); after entering them the marks read within 0.002° and the true zero
    errors are below 0.01°."""
    vc = VirtualCell(UR, seed=3)
    z0 = vc.robot.zero_offsets.copy()
    chk = M.mastering_from_marks(UR, V.read_reference_marks(vc), tol_deg=0.02)
    assert np.degrees(np.abs(chk.corrections - z0)).max() < 0.01
    expected_fail = [j for j, z in zip(UR.joint_names, z0) if abs(np.degrees(z)) > 0.03]
    assert set(expected_fail) <= set(chk.failing)
    V.apply_zero_correction(vc, chk.corrections)
    again = M.mastering_from_marks(UR, V.read_reference_marks(vc), tol_deg=0.02)
    assert again.ok and again.summary()["max_zero_error_deg"] < 0.002
    assert np.degrees(np.abs(vc.robot.zero_offsets)).max() < 0.01
    # tool effect = |correction| · lever arm at the tool point
    t = chk.table
    np.testing.assert_allclose(t["tool_effect_mm"], t["correction_rad"].abs() * t["lever_arm_m"]
                               * 1e3)


def test_mark_table_bad_input():
    """Unknown joint, NaN, degrees for radians, repeated joint: a DataError naming the row."""
    good = pd.DataFrame({"joint": ["elbow_joint"], "reading_rad": [0.001], "reference_rad": [0]})
    assert M.mastering_from_marks(UR, good).failing == ["elbow_joint"]
    for bad, match in [
        (good.assign(joint="elbow"), "Unknown joint"),
        (good.assign(reading_rad=np.nan), "NaN"),
        (good.assign(reading_rad=90.0), "degrees"),
        (pd.concat([good, good]), "twice"),
        (good.drop(columns="reference_rad"), "columns"),
    ]:
        with pytest.raises(DataError, match=match) as info:
            M.mastering_from_marks(UR, bad)
        assert isinstance(info.value, CalibkitError)


# ---- bad sweeps ----------------------------------------------------------------------------
def test_bad_sweeps_give_clear_errors(ideal):
    """Too few points, a 5° arc, NaN, collinear or coincident points, another joint moving,
    a missing joint: CalibkitError naming the sweep."""
    q = np.linspace(0, 0.5, 10)
    P = _circle(np.array([0, 0, 1.0]), np.zeros(3), 0.3, q)
    with pytest.raises(DataError, match="too few"):
        M.fit_circle(P[:4], q[:4])
    qs = np.linspace(0, np.deg2rad(5), 10)
    with pytest.raises(DataError, match="at least 10"):
        M.fit_circle(_circle(np.array([0, 0, 1.0]), np.zeros(3), 0.3, qs), qs)
    Pn = P.copy()
    Pn[3, 1] = np.nan
    with pytest.raises(DataError, match="point 3"):
        M.fit_circle(Pn, q)
    with pytest.raises(DataError, match="straight line"):
        M.fit_circle(np.outer(q, [1.0, 0.2, 0.0]), q)
    with pytest.raises(DataError, match="on the joint axis"):
        M.fit_circle(np.ones((10, 3)) + np.random.default_rng(0).normal(0, 1e-6, (10, 3)), q)
    with pytest.raises(DataError, match="this joint alone"):
        M.fit_circle(P, 2 * q)

    _, plan, _ = ideal
    vc = VirtualCell(UR, seed=5, config=SimConfig.error_free())
    sweeps = V.measure_sweeps(vc, plan)
    moved = sweeps.copy()
    rows = np.flatnonzero(moved["sweep"] == "elbow_joint")
    moved.loc[rows[5], "wrist_2_joint"] += 0.01
    with pytest.raises(DataError, match="wrist_2_joint moved") as info:
        M.circle_point_analysis(UR, moved)
    assert "sweep elbow_joint" in str(info.value) and f"row {rows[5]}" in str(info.value)
    with pytest.raises(DataError, match="not swept"):
        M.circle_point_analysis(UR, sweeps[sweeps["sweep"] != "wrist_3_joint"])
    few = sweeps.copy()
    few.loc[few["sweep"] == "wrist_2_joint", "visible"] = False
    with pytest.raises(DataError, match="Only 0 measured"):
        M.circle_point_analysis(UR, few)
    nan = sweeps.copy()
    nan.loc[rows[2], "tracker_y"] = np.nan
    with pytest.raises(DataError, match="not marked as a drop-out"):
        M.circle_point_analysis(UR, nan)
    with pytest.raises(DataError, match="lacks the column"):
        M.circle_point_analysis(UR, sweeps.drop(columns="sweep"))


# ---- prismatic joint -----------------------------------------------------------------------
def test_prismatic_joint_line_of_translation(tmp_path):
    """A gantry-like arm (linear axis + two revolute joints): the line of translation of the
    prismatic joint matches pinocchio's true axis."""
    (tmp_path / "lin.yaml").write_text("""name: linear_arm
joints:
  - {name: rail, type: prismatic, alpha: 0.0, a: 0.0, d: 0.3, theta: 0.0, lower: 0.0, upper: 0.8}
  - {name: j2, type: revolute, alpha: 1.5708, a: 0.1, d: 0.0, theta: 0.0, lower: -3.0, upper: 3.0}
  - {name: j3, type: revolute, alpha: 0.0, a: 0.5, d: 0.0, theta: 0.0, lower: -3.0, upper: 3.0}
tool: {xyz: [0.1, 0, 0], rpy: [0, 1.5708, 0]}
""")
    model = calibkit.load_model(tmp_path / "lin.yaml")
    q_ref = np.array([0.4, 0.0, 0.0])
    F = model.fk(q_ref)[0]
    T = np.eye(4)
    T[:3, 3] = F[:3, 3] + 2.5 * F[:3, 2]  # tracker 2.5 m in front of the tool
    vc = VirtualCell(model, seed=2, config=SimConfig().with_(compliance=False),
                     tracker2base=T, target2tool=np.eye(4),
                     tracker_options={"acceptance_half_angle": np.deg2rad(80)})
    vc.tracker.target2tool[:3, 3] = [0.06, 0.0, 0.02]
    ranges = V.probe_sweep_ranges(vc, q_ref, max_half_span=[0.3, 0.6, 0.6])
    plan = M.plan_sweeps(model, q_ref, ranges, n_points=12)
    sweeps = V.measure_sweeps(vc, plan)
    cpa = M.circle_point_analysis(model, sweeps)
    r = vc.robot
    r._fk(vc.last_truth["q_true"][0])
    true_dir = np.linalg.inv(T)[:3, :3] @ r.data.oMi[r._jid[0]].rotation[:, 2]
    assert cpa.axes.loc["rail", "type"] == "prismatic"
    err = np.degrees(np.arccos(cpa.axis_model.directions[0] @ true_dir))
    assert err < 0.05
    assert cpa.axes.loc["rail", "travel_mm"] > 100


# ---- cell, provenance, report --------------------------------------------------------------
def test_after_service_marks_identify_and_validate_stale(virtual_cell_factory):
    """A later mastering after a motor replacement (the virtual operator replaces it first)
    is read from its own files, finds the joint by the marks and by the sweeps against the
    stored baseline, and makes 04 and 08 stale; the replayed virtual cell carries the events."""
    cell = virtual_cell_factory("service", seed=4)
    V.produce(cell, n_points=8, step_deg=10.0)
    M.write(cell, M.run(cell))
    cell.write_result("03_collect", {"n_poses": 10})
    cell.write_result("04_identify", {"rms_mm": 0.05})
    cell.write_result("08_validate", {"ap_mm": 0.1})
    assert {r.step: r.state for r in cell.status()}["08_validate"] == "done"
    assert M.virtual_options(cell, None, "elbow_joint")["measure"]
    new = V.produce(cell, n_points=8, step_deg=10.0, service_joint="elbow_joint",
                    service_shift_deg=0.3)
    assert len(new) == 4 and not M.virtual_options(cell, None, "elbow_joint").get("measure")
    run = M.run(cell, service_joint="elbow_joint")
    assert run.check.failing == ["elbow_joint"] and run.final.ok
    assert run.check.table.loc["elbow_joint", "correction_deg"] == pytest.approx(0.3, abs=0.005)
    assert run.shifts.changed == ["elbow_joint"]
    assert run.shifts.table.loc["elbow_joint", "shift_deg"] == pytest.approx(0.3, abs=0.01)
    assert "elbow_joint" in run.service["text"]
    M.write(cell, run)
    state = {r.step: r for r in cell.status()}
    assert state["04_identify"].state == "stale" and "01_master" in state["04_identify"].reason
    assert state["08_validate"].state == "stale"
    assert state["01_master"].state == "done"
    # re-running on the same files re-analyses that session against the same baseline
    again = M.run(cell, service_joint="elbow_joint")
    assert again.session.reanalysis and again.shifts.changed == ["elbow_joint"]
    replay = V.open_virtual_cell(cell)
    assert [e["kind"] for e in replay.scenario_events] == [
        "zero_correction", "motor_replacement", "zero_correction"]
    assert abs(np.degrees(replay.robot.zero_offsets[2])) < 0.02


def test_master_result_roundtrip_and_report_section(rigid, tmp_path):
    """The stored sweeps rebuild the baseline; the report section shows the stored numbers."""
    from calibkit.cell import Cell
    from calibkit.report import escape, fmt
    from calibkit.steps.master.report import master_section

    vc, plan, sweeps, cpa, _ = rigid
    cell = Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=11)
    chk = M.mastering_from_marks(UR, V.read_reference_marks(vc))
    nc = M.compare_with_nominal(UR, cpa, n_samples=0)
    s, d, a = M.master_result(UR, chk, None, cpa, nc, plan=plan)
    cell.write_result("01_master", s, d, a)
    res = cell.read_result("01_master")
    assert M.has_sweeps(res)
    pd.testing.assert_frame_equal(M.plan_from_result(res), plan, check_dtype=False)
    base = M.baseline_from_result(UR, res)
    np.testing.assert_allclose(base.axis_model.directions, cpa.axis_model.directions, atol=1e-9)
    text = master_section(cell, res)
    for r in res.data["marks"]:
        assert escape(fmt(r["tool_effect_mm"], "mm")) in text
    assert escape(fmt(res.summary["max_zero_error_deg"], "°")) in text
    for r in res.data["circle_point"]["axes"]:
        assert escape(fmt(r["radius_mm"], "mm", 1)) in text
