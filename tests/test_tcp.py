"""Tests of calibkit.steps.tcp_frames: N-point TCP, orientation, checks and uncertainty, against known truth."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.core import se3
from calibkit.steps import tcp_frames as T
from calibkit.core.errors import DataError
from calibkit.sim import SimConfig, VirtualCell
from calibkit.sim.touch import TouchOperator

TOOL = se3.matrix_from_xyz_rpy([0.012, -0.008, 0.185], np.radians([0.0, 20.0, 0.0]))
POINT = np.array([-0.70, -0.25, 0.30])

#: A virtual robot that is its nominal model: a fit on it can be scored directly against the
#: true tool (its flange is the physical flange).
PERFECT = SimConfig.error_free()


def synthetic_touches(t, p, rotations, rng=None, sigma=0.0):
    """Flange poses whose tips (R t + f) sit on p, plus isotropic tip noise σ (m)."""
    F = np.repeat(np.eye(4)[None], len(rotations), axis=0)
    F[:, :3, :3] = rotations
    F[:, :3, 3] = p - np.einsum("nij,j->ni", rotations, t)
    if sigma:
        F[:, :3, 3] += rng.normal(0.0, sigma, (len(rotations), 3))
    return F


@pytest.fixture(scope="module")
def ur10e():
    return calibkit.load_model("ur10e")


@pytest.fixture(scope="module")
def perfect_operator(ur10e):
    cell = VirtualCell(ur10e, seed=3, config=PERFECT)
    return TouchOperator(cell, TOOL, ur10e, jog_sigma=0.1e-3, rng=np.random.default_rng(1))


# ------------------------------------------------------------------ the position fit
def test_noise_free_touches_give_the_exact_tcp_and_point():
    """Synthetic touches with no noise: t and p recovered to rounding, zero residuals."""
    R = T.touch_orientations(5, tilt_deg=40)
    t, p = np.array([0.03, -0.01, 0.21]), np.array([0.5, 0.2, 0.1])
    res = T.tcp_from_touches(synthetic_touches(t, p, R))
    assert np.allclose(res.xyz, t, atol=1e-12) and np.allclose(res.fixed_point, p, atol=1e-12)
    assert res.residual_mm.max() < 1e-9 and res.verdict == "ok"
    assert res.min_angle_deg > 40 and res.condition_number < 5


def test_tcp_recovered_within_the_touch_noise_budget_on_the_virtual_cell(perfect_operator, ur10e):
    """True robot jogged by the virtual operator (σ = 0.1 mm): the TCP is within 3σ of its own
    predicted uncertainty and within 0.25 mm of the true tool, over several touch sets."""
    errs, stds = [], []
    for rep in range(4):
        R = T.touch_orientations(6, tilt_deg=45, rng=np.random.default_rng(10 + rep))
        q = perfect_operator.touches(POINT, R)
        res = T.tcp_from_joints(ur10e, q, touch_sigma=0.1e-3)
        errs.append(np.linalg.norm(res.xyz - TOOL[:3, 3]) * 1e3)
        stds.append(res.tcp_std_mm)
        assert np.linalg.norm(res.fixed_point - POINT) < 0.4e-3
    assert max(errs) < 0.25, errs
    assert max(e / s for e, s in zip(errs, stds)) < 3.0, (errs, stds)
    # σ̂ estimates the jog accuracy (0.1 mm per axis) within its sampling spread (12 dof)
    assert 0.04 < res.sigma * 1e3 < 0.2


def test_covariance_matches_monte_carlo():
    """Predicted TCP covariance σ²(AᵀA)⁻¹ matches the scatter of 400 noisy fits."""
    rng = np.random.default_rng(5)
    R = T.touch_orientations(6, tilt_deg=45)
    t, p, sig = np.array([0.01, 0.02, 0.15]), np.array([0.4, 0.0, 0.2]), 1e-4
    est, pred = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", T.TcpWarning)
        for _ in range(400):
            res = T.tcp_from_touches(synthetic_touches(t, p, R, rng, sig))
            est.append(res.xyz)
            pred.append(res.tcp_cov)
    emp = np.cov(np.array(est).T)
    mean_pred = np.mean(pred, axis=0)
    assert np.trace(emp) / np.trace(mean_pred) == pytest.approx(1.0, abs=0.15)
    assert np.allclose(emp, mean_pred, atol=0.25 * np.trace(mean_pred) / 3)
    # the noise gain is the TCP's worst-direction std per unit σ: the predicted covariance / σ²
    gain = np.sqrt(np.linalg.eigvalsh(mean_pred / sig ** 2).max())
    assert res.noise_gain == pytest.approx(gain, rel=0.15)


# ------------------------------------------------------------------ bad touch sets
def test_fewer_than_four_touches_are_refused():
    R = T.touch_orientations(3, tilt_deg=45)
    with pytest.raises(DataError, match="3 touches; the N-point TCP needs at least 4"):
        T.tcp_from_touches(synthetic_touches(np.zeros(3) + 0.1, np.zeros(3), R))


def test_touches_from_one_orientation_are_refused():
    """Four touches within a few degrees: refused, with what to do."""
    R = T.touch_orientations(4, tilt_deg=3, spin_deg=4)
    with pytest.raises(DataError, match="nearly one orientation") as e:
        T.tcp_from_touches(synthetic_touches(np.array([0, 0, 0.2]), np.zeros(3), R))
    assert "tilted 30–60°" in str(e.value)


def test_touches_rotating_about_one_axis_are_refused_naming_the_weak_direction():
    """Spinning the tool about one axis only leaves the offset along that axis unknown."""
    axis = np.array([0.0, 0.0, 1.0])
    R = Rotation.from_rotvec(np.radians([0, 60, 120, 180, 240])[:, None] * axis).as_matrix()
    with pytest.raises(DataError, match=r"do not determine the TCP along the flange direction "
                                        r"\[\+0\.00, \+0\.00, \+1\.00\]"):
        T.tcp_from_touches(synthetic_touches(np.array([0.0, 0.01, 0.2]), np.ones(3), R))


def test_duplicate_touches_warn_and_name_the_pair():
    R = T.touch_orientations(5, tilt_deg=45)
    R = np.concatenate([R, (Rotation.from_matrix(R[2]) * Rotation.from_euler("x", 3, degrees=True)
                            ).as_matrix()[None]])
    with pytest.warns(T.TcpWarning, match="Touches T3 and T6 are only 3.0° apart"):
        res = T.tcp_from_touches(synthetic_touches(np.array([0, 0, 0.2]), np.zeros(3), R))
    assert res.verdict == "warn"


def test_an_outlier_touch_is_named_and_can_be_excluded():
    """One touch 2 mm off among six at 0.05 mm: named with exclude= advice; excluding it
    recovers the TCP."""
    rng = np.random.default_rng(2)
    t = np.array([0.0, 0.01, 0.18])
    R = T.touch_orientations(6, tilt_deg=45)
    F = synthetic_touches(t, np.zeros(3), R, rng, 0.05e-3)
    F[3, :3, 3] += [0.002, 0.0, -0.001]
    with pytest.warns(T.TcpWarning, match=r"Touch T4 is .* mm off .* exclude=\[3\]"):
        res = T.tcp_from_touches(F, touch_sigma=0.05e-3)
    assert res.outlier == 3 and res.table().loc["T4", "flag"] == "outlier"
    with warnings.catch_warnings():
        warnings.simplefilter("error", T.TcpWarning)
        clean = T.tcp_from_touches(F, touch_sigma=0.05e-3, exclude=[3])
    assert clean.n_touches == 5 and clean.excluded == [3]
    assert np.linalg.norm(clean.xyz - t) < 0.2e-3 < np.linalg.norm(res.xyz - t)


def test_non_finite_and_malformed_poses_are_refused():
    R = T.touch_orientations(5)
    F = synthetic_touches(np.array([0, 0, 0.2]), np.zeros(3), R)
    F[1, 0, 3] = np.nan
    with pytest.raises(DataError, match="T2"):
        T.tcp_from_touches(F)
    with pytest.raises(DataError, match="expected \\(N, 4, 4\\)"):
        T.tcp_from_touches(np.zeros((5, 3, 4)))


# ------------------------------------------------------------------ orientation
def _elongator(t_R, t, R_flange, d=0.15, sig=0.0, rng=None):
    """Flange poses for XYZ+X+Z: reference, TCP moved along −Z and −X of the true TCP frame."""
    Rt = R_flange @ t_R
    p_ref = np.array([0.5, 0.1, 0.3])
    out = []
    for move in (np.zeros(3), -d * Rt[:, 2], -d * Rt[:, 0]):
        F = np.eye(4)
        F[:3, :3] = R_flange
        F[:3, 3] = p_ref + move - R_flange @ t
        if sig:
            F[:3, 3] += rng.normal(0, sig, 3)
        out.append(F)
    return out


def test_xyz_x_z_orientation_is_exact_on_noise_free_jogs():
    R_true = Rotation.from_euler("xyz", [10, -25, 40], degrees=True).as_matrix()
    t = np.array([0.02, 0.0, 0.2])
    Rf = Rotation.from_euler("xyz", [170, 10, 30], degrees=True).as_matrix()
    Fr, Fz, Fx = _elongator(R_true, t, Rf)
    o = T.tcp_orientation(t, Fr, Fz, Fx, jog_sigma=0.0)
    assert np.allclose(o.R, R_true, atol=1e-12) and o.method == "xyz+x+z"
    assert abs(o.info["non_orthogonality_deg"]) < 1e-9
    oz = T.tcp_orientation(t, Fr, Fz, jog_sigma=0.0)  # XYZ+Z: z exact, x follows the flange
    assert np.allclose(oz.R[:, 2], R_true[:, 2], atol=1e-12) and oz.method == "xyz+z"


def test_orientation_uncertainty_matches_monte_carlo():
    """σ_jog = 0.1 mm at 150 mm: the predicted rotation covariance matches 300 noisy jogs."""
    rng = np.random.default_rng(8)
    R_true = Rotation.from_euler("y", 20, degrees=True).as_matrix()
    t = np.array([0.012, -0.008, 0.185])
    Rf = Rotation.from_euler("x", 180, degrees=True).as_matrix()
    errs, covs = [], []
    for _ in range(300):
        o = T.tcp_orientation(t, *_elongator(R_true, t, Rf, sig=1e-4, rng=rng), jog_sigma=1e-4,
                              ortho_tol_deg=10)
        errs.append(Rotation.from_matrix(R_true.T @ o.R).as_rotvec())
        covs.append(o.cov)
    emp = np.cov(np.array(errs).T)
    assert np.trace(emp) / np.trace(np.mean(covs, axis=0)) == pytest.approx(1.0, abs=0.2)


def test_reorienting_between_reference_and_elongator_is_refused():
    Rt = np.eye(3)
    t = np.array([0, 0, 0.2])
    Fr, Fz, Fx = _elongator(Rt, t, np.eye(3))
    Fz = Fz.copy()
    Fz[:3, :3] = Rotation.from_euler("x", 2, degrees=True).as_matrix()
    with pytest.raises(DataError, match="reoriented by 2.00°"):
        T.tcp_orientation(t, Fr, Fz, Fx)


def test_non_square_x_and_z_jogs_warn():
    t = np.array([0, 0, 0.2])
    Fr, Fz, Fx = _elongator(np.eye(3), t, np.eye(3))
    Fx = Fx.copy()
    Fx[:3, 3] += [0, 0, 0.01]  # the X elongator 10 mm off the square: ~3.8°
    with pytest.warns(T.TcpWarning, match="off square"):
        o = T.tcp_orientation(t, Fr, Fz, Fx)
    assert np.allclose(o.R[:, 2], [0, 0, 1], atol=1e-12)  # Z is kept


def test_6dof_target_gives_the_tcp_pose():
    """Noise-free 6-DoF target poses: tcp2flange recovered exactly through the tracker frame."""
    rng = np.random.default_rng(4)
    X = se3.matrix_from_xyz_rpy([0.01, 0.02, 0.16], [0.1, -0.3, 0.5])
    B = se3.matrix_from_xyz_rpy([2.0, -0.5, 1.1], [0.0, 0.0, 2.0])
    G = se3.matrix_from_xyz_rpy([0, 0, -0.06], [0.3, 0.0, 0.0])  # target2tcp
    F = np.array([se3.matrix_from_xyz_rpy(rng.uniform(-1, 1, 3), rng.uniform(-3, 3, 3))
                  for _ in range(5)])
    M = se3.inverse(B) @ F @ X @ G  # target2tracker
    est = T.tcp_from_6dof(F, M, B, G)
    assert np.allclose(est.T, X, atol=1e-12) and est.info["scatter_mm"] < 1e-9


# ------------------------------------------------------------------ CAD value
def test_cad_value_entry_checks_units_and_handedness():
    with pytest.raises(DataError, match="millimetres where metres"):
        T.tcp_from_cad([12.0, -8.0, 185.0])
    L = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(DataError, match="left-handed"):
        T.tcp_from_cad(None, matrix=L)
    assert np.allclose(T.tcp_from_cad([0.0, 0, 0.2], [0, 0.1, 0]),
                       se3.matrix_from_xyz_rpy([0, 0, 0.2], [0, 0.1, 0]))


def test_touch_check_flags_a_wrong_cad_tcp_and_passes_the_right_one():
    rng = np.random.default_rng(6)
    t = np.array([0.012, -0.008, 0.185])
    F = synthetic_touches(t, np.zeros(3), T.touch_orientations(6), rng, 0.03e-3)
    fit = T.tcp_from_touches(F)
    good = T.touch_check(t, F, fitted=fit)
    bad = T.touch_check(t + [0.0008, 0.0008, -0.0006], F, fitted=fit)
    assert good["ok"] and good["offset_sigma"] < 4
    assert not bad["ok"] and bad["spread_mm"] > 0.5 and bad["offset_sigma"] > 10
    assert bad["offset_norm_mm"] == pytest.approx(np.linalg.norm([0.8, 0.8, 0.6]), abs=0.1)


# ------------------------------------------------------------------ rotate about TCP
def test_rotate_about_tcp_sweep_small_with_the_fitted_tcp_large_with_a_wrong_one(
        perfect_operator, ur10e):
    """On the virtual cell: the identified TCP sweeps ~its uncertainty; a TCP 2 mm off sweeps
    about 2·sin(θ/2)·2 mm (θ = 20°), as the geometry says."""
    op = perfect_operator
    q = op.touches(POINT, T.touch_orientations(6, tilt_deg=45))
    fit = T.tcp_from_joints(ur10e, q, touch_sigma=0.1e-3)
    qs, P = T.rotate_about_tcp_poses(ur10e, q[0], fit.tcp2flange, angle_deg=20)
    assert qs.shape == (7, 6) and np.allclose(P[:, :3, 3], P[0, :3, 3], atol=1e-12)
    sweep = T.tip_sweep(op.measure_tip(qs))
    wrong = fit.tcp2flange.copy()
    wrong[:3, 3] += [0.0, 0.0, 0.002]
    sweep_w = T.tip_sweep(op.measure_tip(T.rotate_about_tcp_poses(ur10e, q[0], wrong, 20)[0]))
    assert sweep["sweep_mm"] < 3 * fit.tcp_std_mm + 0.05
    expected = 2 * np.sin(np.radians(10)) * 2.0  # rotations about x and y move the tip that far
    assert sweep_w["sweep_mm"] == pytest.approx(expected, rel=0.25)
    assert sweep_w["sweep_mm"] > 3 * sweep["sweep_mm"]


def test_tip_sweep_of_known_points():
    pts = np.array([[0, 0, 0], [0.001, 0, 0], [0, 0.001, 0], [0, 0, 0]], float)
    s = T.tip_sweep(pts)
    assert s["span_mm"] == pytest.approx(np.sqrt(2))
    assert s["sweep_mm"] == pytest.approx(np.linalg.norm([0.75, -0.25, 0]))
    with pytest.raises(DataError, match="Fewer than 2"):
        T.tip_sweep(np.full((3, 3), np.nan))


def test_tip_effect_and_tip_covariance():
    """Tip covariance: position-only equals the TCP covariance; orientation adds φ × lever."""
    R = T.touch_orientations(6)
    fit = T.tcp_from_touches(synthetic_touches(np.array([0, 0, 0.2]), np.zeros(3), R,
                                               np.random.default_rng(1), 1e-4))
    assert np.allclose(fit.tip_cov(), fit.tcp_cov)
    o = T.OrientationResult(np.eye(3), np.diag([1e-6, 1e-6, 0.0]), "cad")
    f2 = fit.with_orientation(o)
    C = f2.tip_cov([0, 0, 0.05])
    assert np.allclose(C - fit.tcp_cov, np.diag([1e-6 * 0.05 ** 2] * 2 + [0.0]), atol=1e-15)
    assert fit.tip_effect_mm(60) == pytest.approx(fit.tcp_std_mm, rel=1e-9)  # 2 sin 30° = 1


# ------------------------------------------------------------------ the model and the result
def test_model_for_cell_uses_nominal_without_04_and_calibrated_params_with_it(tmp_path):
    from calibkit.cell import Cell

    cell = Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=1)
    cm = T.model_for_cell(cell)
    assert cm.source == "nominal" and not cm.calibrated
    nominal = cell.model()
    cell.write_result("04_identify", {"level": "full", "validation_rms_mm": 0.07},
                      data={"params": {"elbow_joint.a": -0.6130, "instrument.x": 1.0}}, upstream=[])
    cm = T.model_for_cell(cell)
    assert cm.calibrated and cm.accuracy_mm == 0.07 and "level full" in cm.source
    k = cm.model.param_names.index("elbow_joint.a") if "elbow_joint.a" in cm.model.param_names \
        else None
    assert k is not None and cm.model.nominal_params[k] == pytest.approx(-0.6130)
    q = np.zeros((1, 6))
    assert not np.allclose(cm.flange2base(q), nominal.fk(q))


def test_controller_model_gravity_matches_identify_and_applies_compliance():
    """The cached gravity torques equal calibkit.core.identification.gravity_torques (payload included), and
    flange2base applies the joint deflection c·τ(q)."""
    from calibkit.core.identification import gravity_torques

    m = calibkit.load_model("ur10e")
    c = np.full(6, 2e-6)
    cm = T.ControllerModel(m, "calibrated (test)", c, m, payload_kg=3.0,
                           payload_com=np.array([0.0, 0.02, 0.08]))
    q = np.random.default_rng(0).uniform(-2, 2, (4, 6))
    tau = gravity_torques(m, q, 3.0, [0.0, 0.02, 0.08])
    assert np.allclose(cm.deflection(q), c * tau, rtol=0, atol=1e-15)
    assert np.allclose(cm.flange2base(q), m.fk(q + c * tau), atol=1e-15)
    assert cm.calibrated and not T.ControllerModel(m).calibrated


def test_read_joint_readings_checks_columns_and_units(tmp_path):
    names = calibkit.load_model("ur10e").joint_names
    p = tmp_path / "touches.csv"
    p.write_text("label," + ",".join(names) + "\nA,0,-90,90,-90,-90,0\nB,10,-80,90,-90,-90,30\n")
    with pytest.raises(DataError, match="degrees where radians"):
        T.read_joint_readings(p, names)
    q, labels = T.read_joint_readings(p, names, angle_unit="deg")
    assert labels == ["A", "B"] and q[0, 1] == pytest.approx(-np.pi / 2)
    with pytest.raises(DataError, match="missing"):
        T.read_joint_readings(p, names + ["extra_joint"], angle_unit="deg")


def test_result_record_writes_a_result_and_the_report_section_shows_its_numbers(tmp_path):
    from calibkit.cell import Cell
    from calibkit.report import fmt
    from calibkit.steps.tcp_frames.report import tcp_frames_section

    cell = Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=1)
    R = T.touch_orientations(6)
    fit = T.tcp_from_touches(synthetic_touches(np.array([0.01, 0, 0.2]), np.zeros(3), R,
                                               np.random.default_rng(3), 5e-5))
    fit = fit.with_orientation(T.OrientationResult(np.eye(3), np.eye(3) * 1e-8, "cad"))
    rec = T.result_record(fit, model=T.ControllerModel(cell.model()),
                          sweep={"sweep_mm": 0.042, "span_mm": 0.08, "rms_mm": 0.03},
                          tolerances=cell.tolerances)
    cell.write_result("05_tcp_frames", **rec)
    res = cell.read_result("05_tcp_frames")
    assert res.summary["tcp_std_mm"] == pytest.approx(fit.tcp_std_mm)
    assert res.summary["n_touches"] == 6 and res.summary["model"] == "nominal"
    text = tcp_frames_section(cell, res)
    assert fmt(res.summary["tcp_std_mm"], "mm").replace("\u00a0", " ") in \
        text.replace("\u00a0", " ").replace("\\.", ".")
    assert res.arrays["flange2base"].shape == (6, 4, 4)


def test_effective_truth_is_the_true_tool_on_a_robot_that_is_its_model(perfect_operator):
    """With no kinematic error, the TCP as the model sees it is the physical TCP, and the model's
    tips with it coincide."""
    tr = perfect_operator.effective_truth(POINT, T.touch_orientations(8, tilt_deg=35,
                                                                      spin_deg=140))
    assert tr["flange_offset_mm"] < 1e-4 and tr["spread_mm"] < 1e-4
    assert np.allclose(tr["tcp2flange"], TOOL, atol=1e-7)
