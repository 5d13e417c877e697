"""Tests of calibkit.core.frames: registration with scale check, 3-point frames, covariance
propagation (checked by Monte Carlo), the frame chain and the portability demonstration."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.core import frames as F
from calibkit.core import se3
from calibkit.steps import tcp_frames as T
from calibkit.core.errors import CalibkitError, DataError
from calibkit.sim import VirtualCell
from calibkit.sim.touch import TouchOperator, VirtualFixture, VirtualWorld


def random_frame(rng, scale=1.0):
    return se3.matrix_from_xyz_rpy(rng.uniform(-scale, scale, 3), rng.uniform(-np.pi, np.pi, 3))


# ------------------------------------------------------------------ SE(3) helpers
def test_exp_log_and_adjoint():
    """exp6/log6 are inverse; Ad(T) maps a body twist to the spatial one (T exp(ξ) T⁻¹)."""
    rng = np.random.default_rng(0)
    xi = rng.normal(size=6) * [0.1, 0.1, 0.1, 0.5, 0.5, 0.5]
    assert np.allclose(F.log6(F.exp6(xi)), xi, atol=1e-12)
    Tm = random_frame(rng)
    lhs = Tm @ F.exp6(1e-6 * xi) @ se3.inverse(Tm)
    assert np.allclose(F.log6(lhs), F.adjoint(Tm) @ (1e-6 * xi), atol=1e-15)


def test_check_frame_refuses_left_handed_and_non_orthonormal():
    M = np.eye(4)
    M[1, 1] = -1
    with pytest.raises(DataError, match="left-handed"):
        F.check_frame(M, "wobj from CAD")
    M = np.eye(4)
    M[0, 1] = 0.01
    with pytest.raises(DataError, match="not orthonormal"):
        F.check_frame(M)


# ------------------------------------------------------------------ registration
def test_umeyama_recovers_rotation_translation_and_scale():
    rng = np.random.default_rng(1)
    src = rng.uniform(-1, 1, (8, 3))
    Tm = random_frame(rng)
    dst = 1.37 * src @ Tm[:3, :3].T + Tm[:3, 3]
    R, t, s = F.umeyama(src, dst)
    assert np.allclose(R, Tm[:3, :3]) and np.allclose(t, Tm[:3, 3]) and s == pytest.approx(1.37)
    # a reflected point set still gives a proper rotation
    R2, _, _ = F.umeyama(src, src * [1, 1, -1], with_scale=False)
    assert np.linalg.det(R2) == pytest.approx(1.0)


def test_register_points_is_exact_and_its_covariance_matches_monte_carlo():
    """Rigid registration of 6 nests with σ = 20 µm: exact without noise; the predicted 6×6
    covariance matches the scatter of 400 noisy registrations."""
    rng = np.random.default_rng(2)
    src = rng.uniform(-2, 2, (6, 3))
    Tm = random_frame(rng, 3)
    dst = src @ Tm[:3, :3].T + Tm[:3, 3]
    est = F.register_points(src, dst, "tracker2world")
    assert np.allclose(est.T, Tm, atol=1e-12) and est.info["scale"] == pytest.approx(1.0)
    sig = 20e-6
    xis, covs = [], []
    for _ in range(400):
        e = F.register_points(src + rng.normal(0, sig, src.shape),
                              dst + rng.normal(0, sig, dst.shape), "a2b", sigma=sig * np.sqrt(2))
        xis.append(F.log6(se3.inverse(Tm) @ e.T))
        covs.append(e.cov)
    emp, pred = np.cov(np.array(xis).T), np.mean(covs, axis=0)
    for blk in (slice(0, 3), slice(3, 6)):
        assert np.trace(emp[blk, blk]) / np.trace(pred[blk, blk]) == pytest.approx(1.0, abs=0.2)


@pytest.mark.parametrize("factor, words", [
    (1000.0, r"second points \(dst\) are probably in millimetres where metres"),
    (1e-3, r"first points \(src\) are probably in millimetres where metres"),
    (25.4, r"second points \(dst\) are probably in millimetres and the first points \(src\) "
           "in inches")])
def test_scale_check_catches_unit_mistakes(factor, words):
    """Points ×1000 (mm for m), ×0.001, ×25.4: refused, naming the likely units."""
    rng = np.random.default_rng(3)
    src = rng.uniform(-2, 2, (5, 3))
    with pytest.raises(DataError, match=words):
        F.register_points(src, factor * src, "tracker2world")


def test_a_small_scale_difference_warns_in_ppm():
    rng = np.random.default_rng(4)
    src = rng.uniform(-2, 2, (6, 3))
    with pytest.warns(F.FrameWarning, match=r"\+1000 ppm"):
        est = F.register_points(src, 1.001 * src, "tracker2world")
    assert est.info["scale_ppm"] == pytest.approx(1000, abs=1)


def test_register_points_refuses_collinear_and_too_few_points():
    line = np.outer(np.linspace(0, 1, 5), [1.0, 2.0, 0.5])
    with pytest.raises(DataError, match="collinear"):
        F.register_points(line, line + 1.0)
    with pytest.raises(DataError, match="at least 3"):
        F.register_points(np.eye(3)[:2], np.eye(3)[:2])


def test_base_from_tracker_recovers_frame_and_smr_offset_and_catches_mm():
    """SMR on the flange at 10 robot poses: tracker2base and the SMR offset exactly (noise-free);
    the tracker export in mm is refused."""
    rng = np.random.default_rng(5)
    B = random_frame(rng, 2)  # tracker2base
    s = np.array([0.03, -0.02, 0.07])
    Fl = np.array([random_frame(rng, 0.8) for _ in range(10)])
    p_base = np.einsum("nij,j->ni", Fl[:, :3, :3], s) + Fl[:, :3, 3]
    Bi = se3.inverse(B)
    p_trk = p_base @ Bi[:3, :3].T + Bi[:3, 3]
    est = F.base_from_tracker(Fl, p_trk)
    assert np.allclose(est.T, B, atol=1e-10)
    assert np.allclose(est.info["smr2flange_m"], s, atol=1e-10)
    with pytest.raises(DataError, match="tracker points are probably in millimetres where metres"):
        F.base_from_tracker(Fl, p_trk * 1000)


# ------------------------------------------------------------------ 3-point frames
def test_three_point_frame_is_exact_on_noise_free_points():
    rng = np.random.default_rng(6)
    W = random_frame(rng)
    local = np.array([[0, 0, 0], [0.3, 0, 0], [0.07, 0.2, 0]], float)  # XY point off the Y axis
    pts = local @ W[:3, :3].T + W[:3, 3]
    est = F.frame_from_3_points(*pts, "wobj2base")
    assert np.allclose(est.T, W, atol=1e-12)
    assert est.info["angle_xy_deg"] == pytest.approx(np.degrees(np.arctan2(0.2, 0.07)))


def test_three_point_frame_covariance_matches_monte_carlo():
    rng = np.random.default_rng(7)
    W = random_frame(rng)
    local = np.array([[0, 0, 0], [0.25, 0, 0], [0, 0.18, 0]], float)
    pts = local @ W[:3, :3].T + W[:3, 3]
    sig = 0.1e-3
    xis = []
    for _ in range(500):
        e = F.frame_from_3_points(*(pts + rng.normal(0, sig, pts.shape)))
        xis.append(F.log6(se3.inverse(W) @ e.T))
    emp = np.cov(np.array(xis).T)
    pred = F.frame_from_3_points(*pts, point_sigma=sig).cov
    assert np.allclose(emp, pred, atol=0.2 * np.abs(pred).max())
    assert np.trace(emp) / np.trace(pred) == pytest.approx(1.0, abs=0.15)


def test_three_point_bad_inputs():
    o, x = np.zeros(3), np.array([0.3, 0, 0])
    with pytest.raises(DataError, match="collinear"):
        F.frame_from_3_points(o, x, np.array([0.5, 0.01, 0]))
    with pytest.raises(DataError, match="only 5.00 mm from the origin"):
        F.frame_from_3_points(o, np.array([0.005, 0, 0]), np.array([0, 0.2, 0]))
    with pytest.raises(DataError, match="left-handed"):
        F.frame_from_3_points(o, np.array([0, 0.2, 0]), x, up=[0, 0, 1])  # X and Y swapped
    with pytest.warns(F.FrameWarning, match="off square"):
        est = F.frame_from_3_points(o, x, np.array([0.02, 0.2, 0]), ortho_tol_deg=1.0)
    assert est.info["non_orthogonality_deg"] == pytest.approx(-5.71, abs=0.01)
    with pytest.raises(DataError, match="exactly 3 points"):
        F.frame_from_points_touched(np.zeros((4, 3)))


# ------------------------------------------------------------------ propagation and chain
def _random_estimate(rng, name, pos_sd, rot_sd):
    A = rng.normal(size=(6, 6))
    C = A @ A.T / 6 * np.r_[[pos_sd] * 3, [rot_sd] * 3][:, None] * np.r_[[pos_sd] * 3,
                                                                          [rot_sd] * 3][None]
    return F.FrameEstimate(name, random_frame(rng, 1.5), C)


def test_inverse_and_composition_covariance_match_monte_carlo():
    rng = np.random.default_rng(8)
    a = _random_estimate(rng, "base2world", 0.3e-3, 0.2e-3)
    b = _random_estimate(rng, "wobj2base", 0.2e-3, 0.5e-3)
    c = a @ b
    assert c.name == "wobj2world"
    n = 3000
    sa, sb = a.sample(rng, n), b.sample(rng, n)
    xi_c = np.array([F.log6(se3.inverse(c.T) @ x @ y) for x, y in zip(sa, sb)])
    assert np.allclose(np.cov(xi_c.T), c.cov, atol=0.1 * np.abs(c.cov).max())
    inv = a.inverse()
    assert inv.name == "world2base"
    xi_i = np.array([F.log6(se3.inverse(inv.T) @ se3.inverse(x)) for x in sa])
    assert np.allclose(np.cov(xi_i.T), inv.cov, atol=0.1 * np.abs(inv.cov).max())
    with pytest.raises(CalibkitError, match="do not meet"):
        b @ a


def test_frame_chain_point_covariance_and_budget_match_monte_carlo():
    """world → base → work object → TCP: the point covariance at the TCP equals the Monte Carlo
    scatter, and the budget's variances add up to the total."""
    rng = np.random.default_rng(9)
    links = [_random_estimate(rng, "base2world", 0.4e-3, 0.1e-3),
             _random_estimate(rng, "wobj2base", 0.1e-3, 0.3e-3),
             F.FrameEstimate("tcp2wobj", se3.trans([0.2, 0.1, 0.0])),
             F.FrameEstimate("TCP calibration", np.eye(4), np.diag([5e-5 ** 2] * 3 + [1e-8] * 3))]
    chain = F.FrameChain(links)
    C = chain.point_cov()
    pts = chain.sample_points(rng, 4000)
    assert np.allclose(np.cov(pts.T), C, atol=0.08 * np.abs(C).max())
    assert np.allclose(pts.mean(axis=0), chain.transform()[:3, 3], atol=3e-5)
    b = chain.budget()
    assert list(b["link"]) == [L.name for L in links] + ["total"]
    assert b["std_mm"].iloc[-1] == pytest.approx(np.sqrt(np.trace(C)) * 1e3)
    assert np.sum(b["std_mm"].iloc[:-1] ** 2) == pytest.approx(b["std_mm"].iloc[-1] ** 2)
    assert b["share_pct"].iloc[:-1].sum() == pytest.approx(100.0)
    leaf = chain.leaf()
    assert leaf.name == "tcp2world" and np.allclose(leaf.T, chain.transform())
    with pytest.raises(CalibkitError, match="does not continue"):
        F.FrameChain([links[1], links[0]])


# ------------------------------------------------------------------ the virtual cell
@pytest.fixture(scope="module")
def cell_and_operator():
    model = calibkit.load_model("ur10e")
    vc = VirtualCell(model, seed=11)
    vc.warm_up()
    tool = se3.matrix_from_xyz_rpy([0.0, 0.01, 0.16], [0.0, 0.0, 0.0])
    op = TouchOperator(vc, tool, model, jog_sigma=0.05e-3, rng=np.random.default_rng(3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", T.TcpWarning)
        q = op.touches([-0.70, -0.25, 0.30], T.touch_orientations(6))
        fit = T.tcp_from_joints(model, q, touch_sigma=0.05e-3)
    return vc, op, fit


def test_base_frame_from_the_tracker_within_the_tracker_and_robot_accuracy(cell_and_operator):
    """World nests (CAD) and the SMR on the flange, measured by the virtual tracker: tracker2world
    within tens of µm of the truth, and the nominal robot's base in world within its accuracy."""
    vc, op, fit = cell_and_operator
    world = VirtualWorld.default(np.random.default_rng(1))
    t2w = F.register_points(world.measure_nests(vc.tracker), world.nests_world, "tracker2world",
                            sigma=15e-6)
    truth_t2w = world.base2world @ vc.tracker.tracker2base
    assert np.linalg.norm(t2w.T[:3, 3] - truth_t2w[:3, 3]) < 0.1e-3
    assert t2w.std_mm < 0.1
    df = vc.measure_poses(vc.random_reachable_poses(10))
    ms = vc.measurement_set(df)
    t2b = F.base_from_tracker(op.model.flange2base(ms.q), ms.points[:, 0])
    b2w = t2w @ t2b.inverse()
    assert b2w.name == "base2world"
    err = np.linalg.norm(b2w.T[:3, 3] - world.base2world[:3, 3])
    assert err < 5e-3 and err < 4 * b2w.std_mm * 1e-3 + 1e-3  # nominal arm: ~1–2 mm
    with pytest.raises(DataError, match="second points .dst. are probably in millimetres"):
        F.register_points(world.measure_nests(vc.tracker), world.nests_world * 1000)


def test_portability_reteaching_the_work_object_brings_every_point_back(cell_and_operator):
    """The fixture moves 10 mm and 1°: the old program misses by ~10 mm, re-teaching only the
    work object (3 touches) brings every taught point back within a few tenths of a mm."""
    from calibkit.workflow.virtual.tcp_frames import teach_wobj

    vc, op, fit = cell_and_operator
    R = T.touch_orientations(1)[0]
    fx = VirtualFixture(se3.trans([-0.85, -0.35, 0.12]) @ se3.rot_z(np.radians(15)))
    X = fit.tcp2flange
    out = F.portability_check(lambda f: teach_wobj(op, f, X),
                              lambda P: op.controller_points(op.touch_points(P, R), X),
                              lambda P: op.land(P, R, X), fx, fx.moved((0.01, 0, 0), 1.0))
    assert out["not_reteached_max_mm"] > 5.0
    assert out["reteached_max_mm"] < 0.5 and out["before_max_mm"] < 0.5
    assert out["shift_mm"] == pytest.approx(10.0, abs=0.5)
    assert out["angle_deg"] == pytest.approx(1.0, abs=0.05)
    w = out["wobj_after"]
    true = fx.moved((0.01, 0, 0), 1.0).fixture2base
    assert np.linalg.norm(w.T[:3, 3] - true[:3, 3]) < 1.5e-3  # nominal arm's absolute error
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(w.T[:3, :3].T @ true[:3, :3])
                                     .as_rotvec())) < 0.2


def test_full_step_result_compiles_into_the_report(tmp_path, cell_and_operator):
    """A result with frames, budget and portability renders and compiles (typst) into the PDF."""
    pytest.importorskip("typst")
    from calibkit.cell import Cell
    from calibkit.workflow.report_builder import build_report

    vc, op, fit = cell_and_operator
    cell = Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=11)
    w = F.frame_from_3_points([0, 0, 0], [0.3, 0, 0], [0, 0.2, 0], point_sigma=1e-4)
    chain = F.FrameChain([F.FrameEstimate("base2world", np.eye(4), np.eye(6) * 1e-8), w,
                          F.FrameEstimate("tcp2wobj", se3.trans([0.1, 0.1, 0]))])
    cm = T.ControllerModel(op.model.model)  # the nominal model the operator's controller runs
    rec = T.result_record(fit, model=cm, frames={"wobj2base": w}, budget=chain.budget(),
                          sweep={"sweep_mm": 0.05}, tolerances=cell.tolerances,
                          portability={"before_max_mm": 0.1, "not_reteached_max_mm": 9.0,
                                       "reteached_max_mm": 0.15, "shift_mm": 10.0,
                                       "angle_deg": 1.0})
    cell.write_result("05_tcp_frames", **rec)
    pdf = build_report(cell)
    assert pdf.stat().st_size > 1000
    import pypdf

    text = " ".join(p.extract_text() for p in pypdf.PdfReader(str(pdf)).pages)
    assert "Tool centre point" in text and "Portability" in text and "wobj2base" in text


def test_teaching_chain_links_and_budget_terms():
    """world → base → work object → TCP with robot accuracy and TCP calibration as error terms:
    the robot term is σ√3 radial, the TCP term the TCP's own uncertainty."""
    b2w = F.FrameEstimate("base2world", se3.trans([1, 2, 0]), np.diag([1e-8] * 3 + [1e-10] * 3))
    w = F.frame_from_3_points([0, 0, 0], [0.3, 0, 0], [0, 0.2, 0], point_sigma=5e-5)
    tcpf = F.FrameEstimate("tcp2flange", np.eye(4), np.diag([4e-10] * 3 + [0.0] * 3))
    chain = F.teaching_chain(b2w, w, [0.1, 0.05, 0.0], tcpf, robot_sigma=30e-6)
    assert chain.names == ["base2world", "wobj2base", "tcp2wobj", "robot accuracy",
                           "TCP calibration"]
    b = chain.budget().set_index("link")
    assert b.loc["robot accuracy", "std_mm"] == pytest.approx(0.03 * np.sqrt(3))
    assert b.loc["TCP calibration", "std_mm"] == pytest.approx(np.sqrt(3 * 4e-10) * 1e3)
    assert b.loc["tcp2wobj", "std_mm"] == 0.0
