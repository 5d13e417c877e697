"""Tests of payload identification (calibkit.steps.payload, calibkit.steps.payload.excitation) and of the virtual
cell's joint-torque and F/T sensors (calibkit.sim.dynamics)."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pinocchio as pin
import pytest

from calibkit.core import se3
from calibkit.core.errors import CalibkitError, DataError, ModelError
from calibkit.steps.payload.excitation import (ExcitationLimits, FourierTrajectory, design_excitation,
                                 excitation_condition)
from calibkit.core.kinematics import load_model
from calibkit.steps.payload import (PARAMETER_NAMES, InertialParameters, PayloadWarning,
                              RobotDynamics, abb_loaddata, deflection_effect,
                              filter_and_differentiate, ft_pose_plan, identify_payload,
                              identify_payload_ft, joint_log_to_csv,
                              kuka_load_data, merge_joint_logs, read_joint_log, step_record,
                              torques_from_currents, ur_payload, urdf_inertial)
from calibkit.sim import SimConfig, VirtualCell
from calibkit.sim.dynamics import (DynamicsConfig, FTSensor, JointTorqueSensor, demo_tool,
                                   measure_static_wrenches)
from calibkit.sim.sensors import TorqueSensor, WrenchSensor

SCARA = """
name: scara
joints:
  - {name: j1, type: revolute, alpha: 0.0, a: 0.0, d: 0.5, theta: 0.0, lower: -2.5, upper: 2.5,
     mass: 8.0, com: [0.2, 0.0, 0.0], inertia: [0.02, 0.1, 0.1, 0, 0, 0]}
  - {name: j2, type: revolute, alpha: 0.0, a: 0.4, d: 0.0, theta: 0.0, lower: -2.5, upper: 2.5,
     mass: 5.0, com: [0.15, 0.0, 0.0], inertia: [0.01, 0.05, 0.05, 0, 0, 0]}
  - {name: j3, type: prismatic, alpha: 0.0, a: 0.3, d: 0.0, theta: 0.0, lower: -0.3, upper: 0.0,
     mass: 2.0, com: [0.0, 0.0, 0.1], inertia: [0.005, 0.005, 0.001, 0, 0, 0]}
  - {name: j4, type: revolute, alpha: 0.0, a: 0.0, d: 0.0, theta: 0.0, lower: -3.0, upper: 3.0,
     mass: 0.5, com: [0.0, 0.0, 0.0], inertia: [0.001, 0.001, 0.001, 0, 0, 0]}
tool: {xyz: [0, 0, -0.05], rpy: [3.14159265, 0, 0]}
"""

NO_MASSES = """
name: two_link
joints:
  - {name: j1, type: revolute, alpha: 0.0, a: 0.0, d: 0.5, theta: 0.0, lower: -2.5, upper: 2.5}
  - {name: j2, type: revolute, alpha: 1.5707963, a: 0.4, d: 0.0, theta: 0.0,
     lower: -2.5, upper: 2.5}
"""


@pytest.fixture(scope="module")
def ur10e():
    return load_model("ur10e")


@pytest.fixture(scope="module")
def traj(ur10e):
    """A small but optimised excitation (5 harmonics of 0.1 Hz, 4 periods)."""
    d = design_excitation(ur10e, "short", harmonics=5, periods=4, max_iter=15, n_eval=60)
    return d.trajectory


@pytest.fixture(scope="module")
def tool():
    d = demo_tool(3)
    return d, InertialParameters(d["mass_kg"], d["com"], d["inertia"])


def _runs(model, traj, tool_d, seed=3, sim=None, dyn=None, payload=True):
    cell = VirtualCell(model, seed=seed, config=sim)
    sensor = JointTorqueSensor(cell, config=dyn)
    unloaded = sensor.record(traj)
    if payload:
        cell.set_payload(tool_d["mass_kg"], tool_d["com"], tool_d["inertia"])
    loaded = sensor.record(traj)
    return cell, sensor, loaded, unloaded


def _random_inertia(rng, m=4.0):
    A = rng.normal(size=(3, 3))
    R = np.linalg.qr(A)[0] * np.sign(np.linalg.det(np.linalg.qr(A)[0]))
    moments = rng.uniform(0.01, 0.05, 3)
    moments[2] = min(moments[2], moments[0] + moments[1] - 1e-3)
    return InertialParameters(m, rng.normal(0, 0.05, 3), R @ np.diag(moments) @ R.T)


# ---------------------------------------------------------------- inertial parameters
def test_phi_matches_pinocchio_and_round_trips():
    """φ and the pseudo-inertia equal pinocchio's; from_phi inverts phi."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        p = _random_inertia(rng)
        I = pin.Inertia(p.mass, p.com, p.inertia)
        assert np.allclose(p.phi, I.toDynamicParameters(), atol=1e-14)
        assert np.allclose(p.pseudo_inertia,
                           pin.PseudoInertia.FromDynamicParameters(p.phi).toMatrix(), atol=1e-14)
        q = InertialParameters.from_phi(p.phi)
        assert np.allclose(q.values, p.values, atol=1e-14)
        assert p.is_physically_consistent


def test_consistency_flags_a_violated_triangle_inequality():
    """Izz > Ixx + Iyy is a positive-definite tensor but no real body: not consistent."""
    p = InertialParameters(2.0, [0, 0, 0.1], np.diag([0.01, 0.01, 0.05]))
    c = p.consistency()
    assert c["inertia_positive_definite"] and not c["triangle_inequalities"]
    assert not c["consistent"] and c["pseudo_inertia_min_eig"] < 0
    with pytest.raises(ModelError):
        InertialParameters.from_phi(np.r_[-1.0, np.zeros(9)])


def test_kuka_and_abb_principal_axes_of_a_rotated_box():
    """KUKA A, B, C (Rz·Ry·Rx) and ABB's aom quaternion give back the box's rotation."""
    A, B, C = 25.0, -10.0, 5.0
    R = (se3.rot_z(np.radians(A)) @ se3.rot_y(np.radians(B)) @ se3.rot_x(np.radians(C)))[:3, :3]
    moments = np.array([0.02, 0.03, 0.045])
    p = InertialParameters(6.0, [0.01, -0.02, 0.09], R @ np.diag(moments) @ R.T)
    k = kuka_load_data(p)
    assert k["M"] == pytest.approx(6.0)
    assert [k["X"], k["Y"], k["Z"]] == pytest.approx([10.0, -20.0, 90.0])
    assert [k["A"], k["B"], k["C"]] == pytest.approx([A, B, C], abs=1e-6)
    assert [k["JX"], k["JY"], k["JZ"]] == pytest.approx(moments.tolist())
    a = abb_loaddata(p)
    from scipy.spatial.transform import Rotation

    w, x, y, z = a["aom"]
    assert np.allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), R, atol=1e-9)
    assert a["text"].startswith("PERS loaddata") and a["cog"] == pytest.approx([10, -20, 90])
    u = ur_payload(p)
    I = p.inertia
    assert u["inertia"] == pytest.approx([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])
    assert u["text"].startswith("set_target_payload(6.000")


def test_axis_aligned_tool_gives_zero_angles():
    """An axis-aligned tool has A = B = C = 0 and ABB aom [1, 0, 0, 0]."""
    p = InertialParameters(3.0, [0, 0, 0.05], np.diag([0.04, 0.02, 0.01]))
    k = kuka_load_data(p)
    assert [k["A"], k["B"], k["C"]] == pytest.approx([0, 0, 0], abs=1e-9)
    assert abb_loaddata(p)["aom"] == pytest.approx([1, 0, 0, 0])


def test_urdf_inertial_loads_in_pinocchio():
    """The URDF <inertial> written for the tool link is read back by pinocchio unchanged."""
    p = _random_inertia(np.random.default_rng(1))
    urdf = ('<robot name="t"><link name="base"/><link name="tool">' + urdf_inertial(p)
            + '</link><joint name="j" type="revolute"><parent link="base"/><child link="tool"/>'
            '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
            '</joint></robot>')
    m = pin.buildModelFromXML(urdf)
    I = m.inertias[1]
    assert I.mass == pytest.approx(p.mass, rel=1e-5)
    assert np.allclose(I.lever, p.com, atol=1e-6)
    assert np.allclose(I.inertia, p.inertia, atol=1e-6)


# ---------------------------------------------------------------- regressors
def test_payload_regressor_matches_rnea_of_a_loaded_model(ur10e):
    """Y(q, q̇, q̈)·φ equals the RNEA torque difference of the model with the payload added."""
    rng = np.random.default_rng(2)
    dyn = RobotDynamics(ur10e)
    p = _random_inertia(rng, 7.0)
    m2 = dyn.model.copy()
    f = m2.frames[dyn.tool_fid]
    m2.inertias[f.parentJoint] = m2.inertias[f.parentJoint] + f.placement.act(p.to_pinocchio())
    d2 = m2.createData()
    q, qd, qdd = rng.normal(size=(3, 5, 6))
    Y = dyn.payload_regressor(q, qd, qdd)
    base = dyn.robot_torques(q, qd, qdd)
    for k in range(5):
        full = pin.rnea(m2, d2, q[k], qd[k], qdd[k])
        assert np.allclose(Y[k] @ p.phi, full - base[k], atol=1e-9)


def test_static_payload_torque_matches_a_closed_form(ur10e):
    """Holding torque of a point mass: τ_j = −z_j · ((p_c − o_j) × m g), from calibkit's FK."""
    rng = np.random.default_rng(3)
    dyn = RobotDynamics(ur10e)
    q = rng.uniform(-2, 2, (6, 6))
    com = np.array([0.03, -0.02, 0.1])
    p = InertialParameters(5.0, com, np.zeros((3, 3)))
    tau = dyn.payload_regressor(q) @ p.phi
    F = ur10e.joint_frames(q)
    g = np.array([0, 0, -9.81])
    for k in range(len(q)):
        pc = F[k, -1, :3, :3] @ com + F[k, -1, :3, 3]
        for j in range(6):
            z, o = F[k, j + 1, :3, 2], F[k, j + 1, :3, 3]
            assert tau[k, j] == pytest.approx(-z @ np.cross(pc - o, 5.0 * g), abs=1e-9)


# ---------------------------------------------------------------- excitation
def test_fourier_trajectory_derivatives_rest_and_periodicity():
    """q̇, q̈ are the derivatives of q (finite differences); rest at t = 0 and after a period."""
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(2, 3, 4))
    a[:, -1] = -a[:, :-1].sum(axis=1)  # Σ a = 0
    w = np.arange(1, 5)
    b[:, -1] = -(b[:, :-1] * w[:-1]).sum(axis=1) / w[-1]  # Σ l b = 0
    tr = FourierTrajectory(0.2, a, b, [0.1, -0.2, 0.3], periods=2)
    t = np.linspace(0.3, 4.7, 7)
    h = 1e-5
    q, qd, qdd = tr.evaluate(t)
    qp, qdp, _ = tr.evaluate(t + h)
    qm, qdm, _ = tr.evaluate(t - h)
    assert np.allclose((qp - qm) / (2 * h), qd, atol=1e-6)
    assert np.allclose((qdp - qdm) / (2 * h), qdd, atol=1e-6)
    q0, qd0, qdd0 = tr.evaluate([0.0, tr.period_s])
    assert np.allclose(qd0, 0, atol=1e-12) and np.allclose(qdd0, 0, atol=1e-12)
    assert np.allclose(q0[0], q0[1]) and tr.duration_s == pytest.approx(10.0)
    assert FourierTrajectory.from_dict(tr.to_dict()).to_dict() == tr.to_dict()


def test_design_respects_limits_and_improves_the_condition(ur10e, traj):
    """The optimised trajectory is inside every limit, starts at rest, beats its random start."""
    lim = ExcitationLimits.from_model(ur10e)
    assert traj.violations(lim, ur10e) == []
    q, qd, qdd = traj.evaluate([0.0])
    assert np.allclose(qd, 0, atol=1e-9) and np.allclose(qdd, 0, atol=1e-9)
    d = design_excitation(ur10e, "short", harmonics=3, periods=1, max_iter=6, n_eval=40, seed=1)
    assert d.condition_number < d.initial_condition_number
    assert d.condition_number == pytest.approx(excitation_condition(ur10e, d.trajectory, 40))
    assert d.n_structural_null == 0


def test_trajectory_outside_limits_is_refused(ur10e, traj):
    """A too-large trajectory fails check(); the virtual controller refuses to run it."""
    big = FourierTrajectory(traj.base_frequency_hz, 4 * traj.a, 4 * traj.b, traj.q0, 1)
    lim = ExcitationLimits.from_model(ur10e)
    assert big.violations(lim, ur10e)
    with pytest.raises(DataError, match="outside its limits"):
        big.check(lim, ur10e)
    cell = VirtualCell(ur10e, seed=0)
    huge = FourierTrajectory(traj.base_frequency_hz, 40 * traj.a, 40 * traj.b, traj.q0, 1)
    with pytest.raises(DataError):
        JointTorqueSensor(cell).record(huge)
    with pytest.raises(DataError, match="preset"):
        design_excitation(ur10e, "medium")


# ---------------------------------------------------------------- virtual sensors
def test_sensors_implement_the_protocols(ur10e):
    """The sim's sensors satisfy calibkit.sim.sensors' Protocols and read plausible values."""
    cell = VirtualCell(ur10e, seed=1, payload_kg=4.0)
    ts, ft = JointTorqueSensor(cell), FTSensor(cell)
    assert isinstance(ts, TorqueSensor) and isinstance(ft, WrenchSensor)
    tau = ts.read_torques()
    assert tau.shape == (6,) and np.all(np.isfinite(tau))
    assert np.linalg.norm(ft.read_wrench()[:3]) == pytest.approx(4.0 * 9.81, abs=8.0)


def test_torque_log_has_no_velocities_and_quantised_positions(ur10e, traj):
    """The log holds time, quantised readings and torques only, at 500 Hz."""
    cell = VirtualCell(ur10e, seed=2)
    log = JointTorqueSensor(cell).record(traj)
    assert list(log.columns) == ["t", *ur10e.joint_names, *(f"tau_{j}" for j in ur10e.joint_names)]
    assert np.median(np.diff(log["t"])) == pytest.approx(1 / 500)
    res = cell.robot.encoder_resolution[0]
    counts = log[ur10e.joint_names[0]].to_numpy() / res
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert cell.time_s > traj.duration_s


# ---------------------------------------------------------------- identification
def test_difference_method_recovers_the_payload(ur10e, traj, tool):
    """Default noise, calibrated kinematics: mass ≤ 1 %, CoM ≤ 2 mm, principal inertias ≤ 30 %,
    physically consistent; the nominal-dynamics method is biased by the true link errors."""
    from calibkit.core.identification import identify

    tool_d, true = tool
    cell, sensor, loaded, unloaded = _runs(ur10e, traj, tool_d)
    df = cell.measure_poses(cell.random_reachable_poses(50))
    calibrated = identify(ur10e, cell.measurement_set(df), level="full").model
    with warnings.catch_warnings():
        warnings.simplefilter("error", PayloadWarning)
        r = identify_payload(calibrated, loaded, unloaded)
    p = r.params
    assert abs(p.mass - true.mass) / true.mass < 0.01
    assert np.abs(p.com - true.com).max() < 2e-3
    mt, me = np.linalg.eigvalsh(true.inertia), np.linalg.eigvalsh(p.inertia)
    assert np.all(np.abs(me - mt) / mt < 0.3), (me, mt)
    for k, name in enumerate(PARAMETER_NAMES[4:], start=4):  # honest inertia uncertainties
        assert abs(p.values[k] - true.values[k]) < 4 * r.std[name], name
    assert p.is_physically_consistent and not r.not_excited
    assert r.std["mass"] < 0.01 * true.mass
    gt = sensor.dynamics.ground_truth()
    assert np.allclose(gt["payload_phi"], true.phi)
    known = identify_payload(calibrated, loaded, method="known")
    assert abs(known.params.mass - true.mass) > abs(p.mass - true.mass)
    assert known.nuisance["viscous"].to_numpy() == pytest.approx(gt["viscous"], rel=0.3)


def test_known_method_is_exact_when_the_model_is(ur10e, traj, tool):
    """No geometric, link, friction or noise error: method 'known' recovers the payload (mass to
    1e-5, CoM to 1 µm, inertia to 1e-4 kg·m²: what filtering and differentiation leave)."""
    tool_d, true = tool
    cell = VirtualCell(ur10e, seed=0, config=SimConfig.error_free(), payload_kg=tool_d["mass_kg"],
                       payload_com=tool_d["com"], payload_inertia=tool_d["inertia"])
    log = JointTorqueSensor(cell, config=DynamicsConfig.ideal()).record(traj)
    r = identify_payload(ur10e, log, method="known", unresolvable="warn")
    err = np.abs(r.params.values - true.values)
    assert err[0] < 1e-5 * true.mass and err[1:4].max() < 1e-6 and err[4:].max() < 1e-4


def test_consistency_holds_on_bad_data(ur10e, traj, tool):
    """Swapped runs (negative mass) and pure noise: the unconstrained fit is unphysical, the
    log-Cholesky solve is consistent anyway; 'raise' refuses an unresolvable payload."""
    tool_d, _ = tool
    _, _, loaded, unloaded = _runs(ur10e, traj, tool_d)
    with pytest.raises(DataError, match="lighter than"):
        identify_payload(ur10e, unloaded, loaded)
    with pytest.warns(PayloadWarning):
        r = identify_payload(ur10e, unloaded, loaded, unresolvable="warn")
    assert r.unconstrained_phi[0] < 0 and not r.unconstrained_consistency["consistent"]
    assert r.params.mass > 0 and r.params.is_physically_consistent
    noisy = loaded.copy()
    rng = np.random.default_rng(0)
    for j in ur10e.joint_names:
        noisy[f"tau_{j}"] = rng.normal(0, 5.0, len(noisy))
    with pytest.warns(PayloadWarning):
        r2 = identify_payload(ur10e, noisy, unloaded, unresolvable="warn")
    c = r2.params.consistency()
    assert c["consistent"] and c["pseudo_inertia_min_eig"] > -1e-12


def test_scara_reports_what_it_cannot_excite(tmp_path):
    """A 4-axis SCARA excites m, cx, cy, Izz only; the rest is reported as not excited."""
    path = tmp_path / "scara.yaml"
    path.write_text(SCARA)
    m = load_model(path)
    lim = ExcitationLimits.from_model(m, margin=0.05, z_min=None)
    d = design_excitation(m, "short", limits=lim, harmonics=3, periods=2, max_iter=5, n_eval=40)
    assert d.n_structural_null > 0
    cell = VirtualCell(m, seed=0, config=SimConfig.error_free())
    sensor = JointTorqueSensor(cell, config=DynamicsConfig.ideal())
    unloaded = sensor.record(d.trajectory)
    true = InertialParameters(3.0, [0.02, -0.01, 0.08], np.diag([0.01, 0.012, 0.008]))
    cell.set_payload(true.mass, true.com, true.inertia)
    loaded = sensor.record(d.trajectory)
    with pytest.warns(PayloadWarning, match="cannot excite"):
        r = identify_payload(m, loaded, unloaded)
    assert set(r.not_excited) == {"com_z", "Ixx", "Iyy", "Ixy", "Ixz", "Iyz"}
    assert all(r.std[k] is None for k in r.not_excited)
    got = dict(zip(PARAMETER_NAMES, r.params.values))
    assert got["mass"] == pytest.approx(3.0, rel=1e-4)
    assert [got["com_x"], got["com_y"]] == pytest.approx([0.02, -0.01], abs=1e-5)
    assert got["Izz"] == pytest.approx(0.008, rel=1e-3)
    assert r.params.is_physically_consistent
    assert "not excited" in r.table()["status"].tolist()


# ---------------------------------------------------------------- F/T sensor
def test_ft_static_method_is_exact_on_noise_free_data(ur10e, tool):
    """No noise: mass, CoM (with a rotated, offset sensor) and both offsets come back exactly."""
    tool_d, true = tool
    cell = VirtualCell(ur10e, seed=4, config=SimConfig.error_free(), payload_kg=true.mass,
                       payload_com=true.com)
    cfg = DynamicsConfig.ideal().with_(ft_force_offset_sigma=3.0, ft_torque_offset_sigma=0.2)
    s2f = se3.trans([0, 0, 0.03]) @ se3.rot_z(0.7)
    sensor = FTSensor(cell, sensor2flange=s2f, config=cfg)
    poses = ft_pose_plan(ur10e, 5)
    df = measure_static_wrenches(cell, sensor, poses, samples=3)
    r = identify_payload_ft(ur10e, df, sensor2flange=s2f)
    assert r.params.mass == pytest.approx(true.mass, abs=1e-9)
    assert np.allclose(r.params.com, true.com, atol=1e-9)
    assert np.allclose(r.force_offset, sensor.force_offset, atol=1e-9)
    assert np.allclose(r.torque_offset, sensor.torque_offset, atol=1e-9)
    assert r.condition_force < 5 and r.condition_torque < 5 and r.gravity_spread_deg > 20


def test_ft_with_noise_and_its_pose_set_condition(ur10e, tool):
    """Default sensor noise and robot errors: mass within 1 %, CoM within 2 mm, honest std."""
    tool_d, true = tool
    cell = VirtualCell(ur10e, seed=5, payload_kg=true.mass, payload_com=true.com)
    df = measure_static_wrenches(cell, FTSensor(cell), ft_pose_plan(ur10e, 6), samples=50)
    r = identify_payload_ft(ur10e, df)
    assert abs(r.params.mass - true.mass) < 0.01 * true.mass
    assert np.abs(r.params.com - true.com).max() < 2e-3
    assert 0 < r.mass_std < 0.05 and np.all(r.com_std < 1e-3)
    assert set(r.summary()) >= {"ft_mass_kg", "ft_com_mm", "ft_condition_force"}


def test_ft_bad_pose_sets_are_refused(ur10e):
    """Fewer than 4 poses, or poses that hang the tool the same way, give a DataError."""
    cell = VirtualCell(ur10e, seed=6, payload_kg=5.0)
    sensor = FTSensor(cell)
    q = ft_pose_plan(ur10e, 4)
    df = measure_static_wrenches(cell, sensor, q[:3], samples=2)
    with pytest.raises(DataError, match="at least 4"):
        identify_payload_ft(ur10e, df)
    same = np.tile(q[0], (5, 1))
    same[:, 0] += np.linspace(0, 0.5, 5)  # turning the base axis keeps the tool's attitude to g
    df = measure_static_wrenches(cell, sensor, same, samples=2)
    with pytest.raises(DataError, match="degenerate"):
        identify_payload_ft(ur10e, df)
    with pytest.raises(DataError, match="lacks"):
        identify_payload_ft(ur10e, df.drop(columns=["fx"]))


# ---------------------------------------------------------------- logs and bad input
def test_joint_log_csv_round_trip_and_currents(ur10e, traj, tmp_path):
    """CSV out and back keeps values and header; currents convert with the torque constants."""
    cell = VirtualCell(ur10e, seed=7)
    sensor = JointTorqueSensor(cell, output="current")
    log = sensor.record(traj)
    assert any(c.startswith("cur_") for c in log.columns)
    path = joint_log_to_csv(log, tmp_path / "run.csv")
    back = read_joint_log(path)
    assert back.attrs["joint_names"] == ur10e.joint_names
    assert back.attrs["sample_rate_hz"] == pytest.approx(500.0)
    assert np.allclose(back.to_numpy(), log.to_numpy(), rtol=1e-9, atol=1e-12)
    tau = torques_from_currents(back)
    kt = sensor.dynamics.torque_constants
    j = ur10e.joint_names[1]
    assert np.allclose(tau[f"tau_{j}"], log[f"cur_{j}"] * kt[1])
    with pytest.raises(DataError, match="torque constants"):
        torques_from_currents(_without_attrs(back))
    (tmp_path / "bad.csv").write_text("# calibkit joint log v1\n# joints: a\nt,a,tau_a\n0,x,1\n")
    with pytest.raises(DataError, match="not numeric"):
        read_joint_log(tmp_path / "bad.csv")
    (tmp_path / "other.csv").write_text("t,a\n0,1\n")
    with pytest.raises(DataError, match="Not a calibkit joint log"):
        read_joint_log(tmp_path / "other.csv")


def _without_attrs(df):
    out = df.copy()
    out.attrs = {"joint_names": df.attrs["joint_names"]}
    return out


def test_filter_differentiates_a_quantised_sinusoid():
    """Butterworth + central differences recover q̇ and q̈ of 6 µrad-quantised motion."""
    fs, f = 500.0, 0.3
    t = np.arange(0, 20, 1 / fs)
    q = 0.5 * np.sin(2 * np.pi * f * t)[:, None]
    res = 2 * np.pi / 2 ** 20
    qr = np.round(q / res) * res
    s = filter_and_differentiate(t, qr, np.zeros_like(q), cutoff_hz=5.0)
    w = 2 * np.pi * f
    ok = s.valid[:, 0]
    assert np.abs(s.qd[ok, 0] - 0.5 * w * np.cos(w * s.t[ok])).max() < 2e-3 * 0.5 * w
    assert np.abs(s.qdd[ok, 0] + 0.5 * w * w * np.sin(w * s.t[ok])).max() < 6e-3 * 0.5 * w * w
    assert s.info["decimation"] == 25


def test_bad_logs_give_clear_errors(ur10e, traj, tool):
    """Dropped samples, different rates, saturation, wrong trajectory, missing columns."""
    tool_d, _ = tool
    _, _, loaded, unloaded = _runs(ur10e, traj, tool_d, seed=8)
    # a few dropped samples: warned about and handled; many: refused
    few = loaded.drop(index=range(3000, 3010))
    with pytest.warns(PayloadWarning, match="gap"):
        r = identify_payload(ur10e, few, unloaded)
    assert r.params.is_physically_consistent
    many = loaded.iloc[::2].iloc[: len(loaded) // 4]
    many = pd.concat([many, loaded.iloc[len(loaded) // 2:]])
    many.attrs = loaded.attrs
    with pytest.raises(DataError, match="dropped"):
        identify_payload(ur10e, many, unloaded)
    # positions and torques logged at different rates
    pos = loaded[["t", *ur10e.joint_names]]
    trq = loaded[["t", *(f"tau_{j}" for j in ur10e.joint_names)]].iloc[::2]
    with pytest.raises(DataError, match="sampled at"):
        merge_joint_logs(pos, trq)
    with pytest.raises(DataError, match="sampled at"):
        identify_payload(ur10e, (pos, trq), unloaded)
    # saturated torques (the drive's limit is in the log's attrs)
    sat = loaded.copy()
    j = ur10e.joint_names[1]
    lim = np.percentile(np.abs(sat[f"tau_{j}"]), 50)
    sat[f"tau_{j}"] = sat[f"tau_{j}"].clip(-lim, lim)
    sat.attrs = {**loaded.attrs, "torque_limits": {**loaded.attrs["torque_limits"], j: lim}}
    with pytest.raises(DataError, match="saturated"):
        identify_payload(ur10e, sat, unloaded)
    # not the same trajectory
    other = unloaded.copy()
    for jn in ur10e.joint_names:
        other[jn] = other[jn] + 0.1 * np.sin(np.arange(len(other)) / 300)
    with pytest.raises(DataError, match="not the same trajectory"):
        identify_payload(ur10e, loaded, other)
    # missing column, non-increasing time, unknown method, too light a payload
    with pytest.raises(DataError, match="lacks"):
        identify_payload(ur10e, loaded.drop(columns=[f"tau_{j}"]), unloaded)
    back = loaded.copy()
    back.loc[100, "t"] = back.loc[99, "t"]
    with pytest.raises(DataError, match="do not increase"):
        identify_payload(ur10e, back, unloaded)
    with pytest.raises(DataError, match="Unknown payload method"):
        identify_payload(ur10e, loaded, unloaded, method="magic")
    _, _, light, light_u = _runs(ur10e, traj, {**tool_d, "mass_kg": 0.002, "inertia": None},
                                 seed=8)
    with pytest.raises(DataError, match="lighter than"):
        identify_payload(ur10e, light, light_u)


def test_known_method_needs_link_inertials(tmp_path, traj):
    """A model without masses cannot subtract its own dynamics: ModelError saying what to do."""
    path = tmp_path / "nomass.yaml"
    path.write_text(NO_MASSES)
    m = load_model(path)
    log = pd.DataFrame({"t": np.arange(100) / 500.0, **{j: np.zeros(100) for j in m.joint_names},
                        **{f"tau_{j}": np.zeros(100) for j in m.joint_names}})
    with pytest.raises(ModelError, match="difference"):
        identify_payload(m, log, method="known")
    assert issubclass(ModelError, CalibkitError)


# ---------------------------------------------------------------- deflection and the step
def test_deflection_of_a_wrong_declaration(ur10e):
    """Same payload: no error; a wrong one: the linearised J·c·Δτ prediction, and it grows."""
    rng = np.random.default_rng(9)
    q = rng.uniform(-1.5, 1.5, (5, 6))
    actual = InertialParameters(8.0, [0.02, 0, 0.1], np.eye(3) * 0.03)
    assert np.allclose(deflection_effect(ur10e, q, actual, actual)["error_mm"], 0, atol=1e-12)
    declared = InertialParameters(5.0, [0, 0, 0.05], np.zeros((3, 3)))
    c = np.full(6, 1e-5)
    e = deflection_effect(ur10e, q, actual, declared, compliance=c)
    J = ur10e.joint_jacobian(q)[:, :3]
    lin = -np.einsum("nij,nj->ni", J, c * e["torque_error_Nm"]) * 1e3
    assert np.allclose(e["error_vectors_mm"], lin, rtol=1e-2, atol=1e-6)
    e2 = deflection_effect(ur10e, q, actual, InertialParameters(2.0, [0, 0, 0], np.zeros((3, 3))),
                           compliance=c)
    assert e2["error_mm"].mean() > e["error_mm"].mean() > 0


def test_step_result_and_report_section(virtual_cell_factory, ur10e, traj, tool):
    """step_record → write_result → the report section shows the stored numbers."""
    from calibkit.report import escape, fmt
    from calibkit.steps.payload.report import payload_section, save_figures

    cell = virtual_cell_factory("payload_cell", seed=3)
    tool_d, _ = tool
    _, _, loaded, unloaded = _runs(ur10e, traj, tool_d)
    r = identify_payload(ur10e, loaded, unloaded)
    summary, data, arrays = step_record(r, model_source="nominal model")
    save_figures(cell, r)
    cell.write_result("06_payload", summary, data, arrays)
    res = cell.read_result("06_payload")
    assert res.summary["mass_kg"] == pytest.approx(r.params.mass)
    assert res.summary["physically_consistent"] is True
    assert "fit_measured" in res.arrays
    text = payload_section(cell, res)
    assert escape(fmt(r.params.mass, "kg", 4)) in text
    assert "set_target_payload" in text
    assert "torque_fit.png" in text


def test_step_uses_the_calibrated_model_of_step_04(virtual_cell_factory):
    """Without 04: nominal + typical compliance; with 04's MDH export: that model and its
    compliance."""
    from calibkit.steps.payload import model_for_step

    cell = virtual_cell_factory("payload_04", seed=4)
    out = model_for_step(cell)
    assert out["source"] == "nominal model" and out["compliance"].shape == (6,)
    nominal = cell.model()
    p = nominal.nominal_params.copy()
    p[nominal.param_names.index("wrist_2_joint.theta")] += 1e-3
    d = cell.step_dir("04_identify")
    nominal.with_params(p).to_mdh(d / "calibrated_mdh.yaml")
    comp = [1e-6, 1e-6, 2e-6, 3e-6, 3e-6, 4e-6]
    cell.write_result("03_collect", {"n_poses": 0})  # 04 requires it; its content is not used
    cell.write_result("04_identify", {"level": "full"}, data={
        "level": "full", "params": {}, "std": {}, "removed": {}, "correlated": [],
        "condition_number": 10.0, "observability": {}, "instrument2base": np.eye(4).tolist(),
        "target2tool": [[0, 0, 0]], "compliance": comp, "payload_kg": 0.0,
        "payload_com": [0, 0, 0], "train": {}, "files": {"mdh": "calibrated_mdh.yaml"}})
    out = model_for_step(cell)
    assert out["source"].startswith("calibrated in step 04")
    q = np.zeros((1, 6))
    assert np.allclose(out["model"].fk(q), nominal.fk(q, p), atol=1e-9)
    assert out["compliance"] == pytest.approx(comp)
