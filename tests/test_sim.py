"""Tests of the virtual cell (calibkit.sim): truth path, error sources, tracker, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import least_squares

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.core.kinematics import load_model
from calibkit.sim import LaserTracker, SimConfig, TrueRobot, VirtualCell

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ur10e():
    return load_model("ur10e")


def _geometry_only():
    return SimConfig.error_free().with_(placement_translation_sigma=0.2e-3,
                                        placement_rotation_sigma=0.3e-3, zero_offset_sigma=1e-3)


# ---------------------------------------------------------------- truth path
@pytest.mark.parametrize("name", ["ur10e", "irb2600", "kinova_gen3"])
def test_error_free_truth_equals_calibkit_fk(name):
    """With no errors, pinocchio's truth on the URDF export equals calibkit's FK to 1e-9 m."""
    m = load_model(name)
    robot = TrueRobot(m, np.random.default_rng(0), SimConfig.error_free())
    q = np.random.default_rng(1).uniform(m.lower, m.upper, (50, m.n_joints))
    assert np.abs(robot.true_tool2base(q) - m.fk(q)).max() <= 1e-9


def test_default_truth_differs_from_nominal(ur10e):
    """The default true robot misses the nominal FK by tenths of a mm to a few mm."""
    robot = TrueRobot(ur10e, np.random.default_rng(0), SimConfig())
    q = np.random.default_rng(1).uniform(ur10e.lower, ur10e.upper, (50, 6))
    d = np.linalg.norm(robot.true_tool2base(q)[:, :3, 3] - ur10e.fk(q)[:, :3, 3], axis=1)
    assert 0.2e-3 < np.median(d) < 5e-3


@pytest.mark.parametrize("name", ["ur10e", "irb2600", "kinova_gen3"])
def test_geometric_truth_is_exactly_representable_by_mdh(name):
    """Placement + zero errors are fitted exactly (full pose, < 1e-9) by MDH+Hayati+base+tool."""
    m = load_model(name)
    robot = TrueRobot(m, np.random.default_rng(0), _geometry_only())
    q = np.random.default_rng(1).uniform(0.9 * m.lower, 0.9 * m.upper, (60, m.n_joints))
    T = robot.true_tool2base(q + robot.zero_offsets)

    def residual(p):
        return se3.pose_error(T, m.fk(q, p)).ravel()

    assert np.abs(residual(m.nominal_params)).max() > 1e-3
    sol = least_squares(residual, m.nominal_params, method="trf")
    assert np.abs(sol.fun).max() < 1e-9


# ---------------------------------------------------------------- robot error sources
def test_compliance_10kg_full_reach(ur10e):
    """10 kg at full horizontal reach deflects the UR10e tool by 0.1–0.6 mm, downwards."""
    q = np.zeros(6)  # UR zero pose: arm stretched horizontally
    assert np.hypot(*ur10e.fk(q)[0, :2, 3]) > 1.1
    cfg = SimConfig.error_free().with_(compliance=True)
    p = []
    for kg in (0.0, 10.0):
        robot = TrueRobot(ur10e, np.random.default_rng(0), cfg, payload_kg=kg)
        robot.move_to(q)
        p.append(robot.true_tool2base(robot.actual())[:3, 3])
    d = p[1] - p[0]
    assert 0.1e-3 <= np.linalg.norm(d) <= 0.6e-3
    assert d[2] < -0.8 * np.linalg.norm(d)


def test_thermal_first_order_law(ur10e):
    """ΔT(t) = ΔT_max(1 − e^(−t/τ)); the tool drift at t = τ is (1 − 1/e) of the final drift."""
    cfg = SimConfig.error_free().with_(thermal_dt_max=5.0, temperature_noise_c=0.05)
    cell = VirtualCell(ur10e, seed=1, config=cfg)
    robot = cell.robot
    q = np.array([0.3, -1.0, 1.2, -0.5, 1.0, 0.2])
    p0 = robot.true_tool2base(q)[:3, 3]
    tau = cfg.thermal_tau
    cell.wait(tau)
    assert robot.delta_t() == pytest.approx(5.0 * (1 - np.exp(-1)), rel=1e-12)
    temps = np.array([robot.temperature_c() for _ in range(400)])
    assert abs(temps.mean() - (20.0 + 5.0 * (1 - np.exp(-1)))) < 0.02
    d_tau = np.linalg.norm(robot.true_tool2base(q)[:3, 3] - p0)
    cell.wait(20 * tau)
    d_inf = np.linalg.norm(robot.true_tool2base(q)[:3, 3] - p0)
    assert d_tau / d_inf == pytest.approx(1 - np.exp(-1), rel=1e-3)
    # 5 K on aluminium over ~1.2 m of links: ~0.1 mm
    assert 0.05e-3 < d_inf < 0.3e-3


def _rp(points):
    """ISO 9283 pose repeatability RP = mean(l) + 3 S_l of distances to the barycentre."""
    dist = np.linalg.norm(points - points.mean(0), axis=1)
    return dist.mean() + 3 * dist.std(ddof=1)


def test_backlash_unidirectional_vs_bidirectional(ur10e):
    """Unidirectional approach repeats to ISO RP 0.02–0.05 mm; bidirectional is ≥ 3x worse."""
    cell = VirtualCell(ur10e, seed=3)
    cell.warm_up(1e5)
    q0 = cell.random_reachable_poses(1)[0]
    others = cell.random_reachable_poses(30)
    rp = {}
    for uni in (True, False):
        pts = []
        for q in others:
            cell.measure_poses(q, unidirectional=uni)
            cell.measure_poses(q0, unidirectional=uni)
            pts.append(cell.last_truth["target2base"][0, :3, 3])
        rp[uni] = _rp(np.array(pts))
    assert 0.02e-3 <= rp[True] <= 0.05e-3
    assert rp[False] >= 3 * rp[True]


def test_readings_are_quantised_and_offset(ur10e):
    """Readings are whole encoder counts; true − reading ≈ zero offset − b/2 (unidirectional)."""
    cell = VirtualCell(ur10e, seed=5, config=SimConfig().with_(compliance=False))
    q = cell.random_reachable_poses(20)
    df = cell.measure_poses(q)
    res = cell.robot.encoder_resolution
    counts = df[ur10e.joint_names].to_numpy() / res
    assert np.abs(counts - np.round(counts)).max() < 1e-6
    gt = cell.robot.ground_truth()
    diff = cell.last_truth["q_true"] - df[ur10e.joint_names].to_numpy()
    expected = gt["zero_offsets"] - 0.5 * gt["backlash"]
    assert np.abs(diff - expected).max() < 5 * res[0]


# ---------------------------------------------------------------- tracker
def test_tracker_noise_matches_mpe_model():
    """Per-axis std of repeated points is MPE/(2√3) within 10% at 2 m and at 8 m."""
    tr = LaserTracker(np.random.default_rng(0), tracker2base=np.eye(4))
    for r in (2.0, 8.0):
        T = np.eye(4)
        T[:3, 3] = [r, 0.0, 0.0]
        T[:3, :3] = se3.rot_y(-np.pi / 2)[:3, :3]  # normal (z) points back at the tracker
        pts = np.array([tr.measure(T).position for _ in range(1500)])
        sigma = (15e-6 + 6e-6 * r) / (2 * np.sqrt(3))
        assert np.all(np.abs(pts.std(0) / sigma - 1) < 0.10)
        assert np.abs(pts.mean(0) - [r, 0, 0]).max() < 4 * sigma / np.sqrt(1500)


def test_tracker_dropouts():
    """Target facing away, out of range or behind a link gives NaN with the right reason."""
    tr = LaserTracker(np.random.default_rng(0), tracker2base=np.eye(4))
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.0]
    T[:3, :3] = se3.rot_y(np.pi / 2)[:3, :3]  # normal along +x: away from the tracker
    m = tr.measure(T)
    assert not m.visible and m.reason == "incidence" and np.isnan(m.position).all()
    T[:3, :3] = se3.rot_y(-np.pi / 2)[:3, :3]
    assert tr.measure(T).visible
    links = np.array([[1.5, -0.5, 0.0], [1.5, 0.5, 0.0], [2.9, 0.0, 0.0]])  # crosses the beam
    m = tr.measure(T, links, ["j1", "j2"])
    assert not m.visible and m.reason == "occluded:j1"
    T[:3, 3] = [0.5, 0.0, 0.0]
    assert tr.measure(T).reason == "range"


def test_cell_dropouts_when_target_faces_away(ur10e):
    """In the cell, poses that turn the SMR away from the tracker come back NaN / not visible."""
    cell = VirtualCell(ur10e, seed=2)
    q = np.random.default_rng(0).uniform(ur10e.lower + 0.1, ur10e.upper - 0.1, (60, 6))
    df = cell.measure_poses(q)
    faced = df.reason == "incidence"
    assert faced.sum() > 10
    assert df.loc[~df.visible, ["tracker_x", "tracker_y", "tracker_z"]].isna().all().all()
    assert df.loc[df.visible, "tracker_x"].notna().all()


def test_six_dof_orientation_noise(ur10e):
    """A 6-DoF probe reports target2tracker orientation with ~0.01° noise per axis."""
    cell = VirtualCell(ur10e, seed=4, six_dof=True)
    df = cell.measure_poses(cell.random_reachable_poses(300))
    T_true = np.linalg.inv(cell.tracker.tracker2base) @ cell.last_truth["target2base"]
    from scipy.spatial.transform import Rotation
    quat = df[["tracker_qx", "tracker_qy", "tracker_qz", "tracker_qw"]].to_numpy()
    err = (Rotation.from_quat(quat) * Rotation.from_matrix(T_true[:, :3, :3]).inv()).as_rotvec()
    assert np.all(np.abs(err.std(0) / np.deg2rad(0.01) - 1) < 0.15)


# ---------------------------------------------------------------- cell
def test_measure_poses_columns_clock_and_determinism(ur10e, tmp_path):
    """Same seed → identical table; the clock advances; CSV round-trips; another seed differs."""
    tables = []
    for seed in (7, 7, 8):
        cell = VirtualCell(ur10e, seed=seed)
        tables.append(cell.measure_poses(cell.random_reachable_poses(15)))
    a, b, c = tables
    pd.testing.assert_frame_equal(a, b)
    assert not a[ur10e.joint_names].equals(c[ur10e.joint_names])
    expected = ["pose", "t", *ur10e.joint_names, "tracker_x", "tracker_y", "tracker_z",
                "tracker_std", "visible", "reason", "temperature_c"]
    assert list(a.columns) == expected
    assert np.all(np.diff(a.t) > 2.0)
    path = cell.to_csv(a, tmp_path / "m.csv")
    assert path.read_text().startswith("# calibkit measurements v1\n")
    back = pd.read_csv(path, comment="#")
    assert np.abs(back[ur10e.joint_names].to_numpy() - a[ur10e.joint_names].to_numpy()).max() \
        < 1e-9


def test_pose_outside_limits_is_refused(ur10e):
    """A pose outside the joint limits raises DataError naming the pose and joint."""
    cell = VirtualCell(ur10e, seed=1)
    q = np.zeros((3, 6))
    q[2, 2] = 3.0  # elbow limit is ±2.79 rad
    with pytest.raises(DataError, match=r"pose 2.*elbow_joint|elbow_joint.*pose 2"):
        cell.measure_poses(q)
    assert cell.time_s == 0.0


def _frames_only_rms(config):
    from calibkit.core.identification import identify

    model = load_model("ur10e")
    cell = VirtualCell(model, seed=7, config=config)
    cell.warm_up()
    ms = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(200)))
    return ms.n_poses, identify(model, ms, level="frames").train["rms_mm"]


def test_nominal_accuracy_is_realistic():
    """Nominal UR10e after frames-only registration misses by 0.5–2 mm RMS; noise floor ≤ 0.03."""
    n_visible, rms = _frames_only_rms(SimConfig())
    assert n_visible >= 190
    assert 0.5 <= rms <= 2.0
    assert _frames_only_rms(SimConfig.error_free())[1] <= 0.03
