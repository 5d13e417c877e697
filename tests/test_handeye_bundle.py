"""Hand-eye bundle adjustment (analytic Jacobians, Schur complement, robust loss, variance
components) and the k-fold hold-out loop error, checked against the virtual rig's truth.

The corners are projected from the true board poses of planned views (no rendering, so the
noise is exactly the one stated); the robot poses carry the stated noise.
"""

from __future__ import annotations

import numpy as np
import pytest

import calibkit
from calibkit.steps import handeye as he
from calibkit.core import se3
from calibkit.core import vision
from calibkit.steps.handeye import bundle as B
from calibkit.steps.handeye.data import _exp
from calibkit.steps.handeye.holdout import CALIBKIT, folds, kfold_loop_error
from calibkit.sim import SimConfig, VirtualCell
from calibkit.sim.camera import default_intrinsics, make_rig

MODEL = calibkit.load_model("ur10e")
FREE = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"]


@pytest.fixture(scope="module")
def rig():
    cell = VirtualCell(MODEL, seed=3, config=SimConfig.error_free())
    r = make_rig(cell, "eye_in_hand", intrinsics=default_intrinsics(1280, 960), seed=3)
    plan = he.plan_views(MODEL, 15, r.X_nominal, r.target_nominal, r.board,
                         r.intrinsics_nominal, rng=np.random.default_rng(4))
    return r, MODEL.fk(plan["q"])


def _session(rig, n, seed, px=0.05, robot=(1e-4, np.radians(0.01))):
    """n views around the planned ones: true flange poses, corners with ``px`` noise, robot
    poses with ``robot`` (m, rad) noise per axis."""
    r, F0 = rig
    rng = np.random.default_rng(seed)
    F = F0[rng.integers(0, len(F0), n)] @ _exp(
        np.hstack([rng.normal(0, 0.05, (n, 3)), rng.normal(0, 0.01, (n, 3))]))
    C = se3.inverse(r.X_true) @ se3.inverse(F) @ r.target_true
    K = r.camera.intrinsics
    views = []
    for c in C:
        p = r.board.corners @ c[:3, :3].T + c[:3, 3]
        uv = vision.project_points(p, K.camera_matrix, K.dist_coeffs)
        uv += rng.normal(0, px, uv.shape)
        ok = (uv[:, 0] > 0) & (uv[:, 0] < K.width) & (uv[:, 1] > 0) & (uv[:, 1] < K.height)
        views.append((r.board.corners[ok], uv[ok]))
    st, sr = robot
    Fn = F @ _exp(np.hstack([rng.normal(0, sr, (n, 3)), rng.normal(0, st, (n, 3))]))
    return Fn, C, views, K


def _start(r, seed=0):
    rng = np.random.default_rng(seed)
    return r.X_true @ _exp(rng.normal(0, 2e-3, 6)), r.target_true @ _exp(rng.normal(0, 2e-3, 6))


@pytest.mark.parametrize("setup", he.SETUPS)
@pytest.mark.parametrize("kind", ["reprojection", "pose"])
def test_analytic_jacobians_match_finite_differences(rig, setup, kind):
    r, _ = rig
    F, C, views, K = _session(rig, 8, 1)
    X, Y = r.X_true, r.target_true
    if setup == "eye_to_hand":  # the same camera poses, read as a fixed camera
        Y = se3.trans([0.0, 0.0, 0.1])
        X = F[0] @ Y @ se3.inverse(C[0])
        C = se3.inverse(X) @ F @ Y
    prob = B.BundleProblem(setup, F, kind, views if kind == "reprojection" else None, C,
                           np.array([0.1, 0.1, 0.0]), FREE)
    rng = np.random.default_rng(2)
    s = B.BundleState(X @ _exp(rng.normal(0, 0.01, 6)), Y @ _exp(rng.normal(0, 0.01, 6)),
                      K.camera_matrix, K.dist_coeffs, rng.normal(0, 0.01, (8, 6)))
    sig = {"data": np.ones(1 if kind == "reprojection" else 6), "robot": np.ones(6)}
    r0, Jg, Jd = prob.linearize(s, sig)
    h = 1e-6
    for k in range(prob.ng):
        dg = np.zeros(prob.ng)
        dg[k] = h
        num = (prob.linearize(s.step(dg, np.zeros((8, 6)), prob.free), sig, jac=False) - r0) / h
        assert np.max(np.abs(num - Jg[:, k])) <= 1e-3 * np.max(np.abs(num)) + 1e-6, k
    for c in range(6):
        dd = np.zeros((8, 6))
        dd[:, c] = h
        num = (prob.linearize(s.step(np.zeros(prob.ng), dd, prob.free), sig, jac=False) - r0) / h
        assert np.max(np.abs(num - Jd[:, c])) <= 1e-3 * np.max(np.abs(num)) + 1e-6, c


def test_bundle_and_finite_difference_solvers_find_the_same_minimum(rig):
    """Same model, same fixed weights, no robust loss: the two solvers agree to far below X's
    uncertainty, and the bundle adjustment is many times faster."""
    r, _ = rig
    F, C, views, K = _session(rig, 20, 2)
    X0, Y0 = _start(r)
    kw = dict(views=views, intrinsics=K, target2cam=C, point=r.board.center, sigma_px=0.05,
              robot_sigma=(1e-4, np.radians(0.01)), adapt_robot_sigma=False,
              refine_intrinsics=FREE)
    a = he.refine(F, X0, Y0, "eye_in_hand", loss="linear", **kw)
    b = he.refine(F, X0, Y0, "eye_in_hand", solver="finite-difference", iterations=1, **kw)
    rot, tr = he.transform_error(a.X, b.X)
    assert rot < 0.05 * a.X_std[:3].min() and tr < 0.05 * a.X_std[3:].min()
    np.testing.assert_allclose(a.X_std, b.X_std, rtol=0.05)
    assert a.solver == "bundle" and b.solver == "finite-difference"
    assert a.seconds < b.seconds


def test_bundle_recovers_x_and_estimates_the_noise_levels(rig):
    """Robot noise 0.2 mm / 0.02° while the prior says 0.05 mm / 0.005°, corners 0.08 px
    while the start says 0.2 px: the variance components find both, and X lands within 4 σ
    of the truth."""
    r, _ = rig
    F, C, views, K = _session(rig, 40, 3, px=0.08, robot=(2e-4, np.radians(0.02)))
    X0, Y0 = _start(r)
    res = he.refine(F, X0, Y0, "eye_in_hand", views=views, intrinsics=K, target2cam=C,
                    point=r.board.center, robot_sigma=(5e-5, np.radians(0.005)),
                    refine_intrinsics=FREE)
    assert abs(res.sigma_px / 0.08 - 1) < 0.1
    assert abs(res.robot_sigma[0] / 2e-4 - 1) < 0.3
    assert abs(res.robot_sigma[1] / np.radians(0.02) - 1) < 0.3
    D = se3.inverse(r.X_true) @ res.X
    err = np.r_[np.degrees(np.abs(se3.rotvec_from_matrix(D[:3, :3]))), np.abs(D[:3, 3]) * 1e3]
    assert np.all(err < 4 * res.X_std), (err, res.X_std)
    assert res.redundancy["robot"] > 0.5 * 6 * 40


def test_solve_times_for_25_and_100_views(rig):
    """The issue's goal is 0.2 s (25 views) and 1 s (100 views) on 2 shared cores; asserted
    with a margin for a busy machine."""
    r, _ = rig
    for n, limit in ((25, 0.6), (100, 2.5)):
        F, C, views, K = _session(rig, n, 4)
        X0, Y0 = _start(r)
        best = min(he.refine(F, X0, Y0, "eye_in_hand", views=views, intrinsics=K, target2cam=C,
                             point=r.board.center, refine_intrinsics=FREE).seconds
                   for _ in range(2))
        assert best < limit, (n, best)


def test_robust_loss_downweights_a_bad_detection(rig):
    """Eight corners of one view misdetected by 4 px: Huber gives them small weights and keeps
    X closer to the truth than the plain least squares."""
    r, _ = rig
    F, C, views, K = _session(rig, 15, 5)
    obj, img = views[3]
    img = img.copy()
    img[:8] += 4.0
    views[3] = (obj, img)
    X0, Y0 = _start(r)
    kw = dict(views=views, intrinsics=K, target2cam=C, point=r.board.center,
              refine_intrinsics=FREE)
    hub = he.refine(F, X0, Y0, "eye_in_hand", loss="huber", **kw)
    lin = he.refine(F, X0, Y0, "eye_in_hand", loss="linear", **kw)
    start = sum(len(v[0]) for v in views[:3])
    w = hub.weights.reshape(-1, 2)[:, 0]
    assert np.all(w[start:start + 8] < 0.3) and np.median(w) == 1.0
    e_h = he.transform_error(hub.X, r.X_true)
    e_l = he.transform_error(lin.X, r.X_true)
    assert e_h[0] < e_l[0] and e_h[1] < e_l[1]
    assert hub.sigma_px < 0.8 * lin.sigma_px  # the outliers do not inflate the noise level


def test_pose_model_estimates_anisotropic_board_pose_noise(rig):
    """Pose pairs (no corners) whose board depth is 4× noisier than its lateral position:
    the per-axis σ of the camera frame is found, X within 4 σ."""
    r, _ = rig
    rng = np.random.default_rng(6)
    F, C, _, _ = _session(rig, 60, 6, robot=(1e-5, np.radians(0.001)))
    s_cam = np.array([np.radians(0.02)] * 3 + [0.2e-3, 0.2e-3, 0.8e-3])
    Cn = C.copy()
    Cn[:, :3, 3] += rng.normal(0, 1, (60, 3)) * s_cam[3:]
    Cn[:, :3, :3] = _exp(np.hstack([rng.normal(0, 1, (60, 3)) * s_cam[:3], np.zeros((60, 3))])
                         )[:, :3, :3] @ C[:, :3, :3]
    X0, Y0 = _start(r)
    res = he.refine(F, X0, Y0, "eye_in_hand", target2cam=Cn, robot_sigma=(1e-5,
                                                                           np.radians(0.001)))
    np.testing.assert_allclose(res.sigma_cam, s_cam, rtol=0.3)
    D = se3.inverse(r.X_true) @ res.X
    err = np.r_[np.degrees(np.abs(se3.rotvec_from_matrix(D[:3, :3]))), np.abs(D[:3, 3]) * 1e3]
    assert np.all(err < 4 * res.X_std), (err, res.X_std)


def test_kfold_holdout_predicts_every_view_once_per_method(rig):
    """Exact pose pairs: every method predicts the held-out board poses exactly. With noise,
    the hold-out loop error of calibkit is near the best closed form's and above the true X,
    Y's own loop error (the held-out views' noise, which no estimator removes)."""
    r, _ = rig
    F, C, _, _ = _session(rig, 16, 7, robot=(0.0, 0.0))
    h = kfold_loop_error(F, C, "eye_in_hand", 4, r.board.center)
    assert h.k == 4 and set(h.per_view.groupby("method")["view"].nunique()) == {16}
    assert (h.table["position_median_mm"] < 1e-3).all() and (
        h.table["rotation_median_deg"] < 1e-4).all()
    Fn, C, views, K = _session(rig, 24, 8)
    h = kfold_loop_error(Fn, C, "eye_in_hand", 4, r.board.center, views, K,
                         refine_kwargs={"refine_intrinsics": FREE})
    truth_rot, truth_pos = he.transform_error(
        se3.inverse(r.X_true) @ se3.inverse(Fn) @ r.target_true, C, r.board.center)
    t = h.table.loc[CALIBKIT]
    assert t["position_median_mm"] > np.median(truth_pos)
    assert t["rotation_median_deg"] > 0.9 * np.median(truth_rot)
    rp, rr = h.ratios()
    assert rp < 1.2 and rr < 1.2
    assert h.summary()["holdout_folds"] == 4 and h.to_dict()["methods"][CALIBKIT]["n_predicted"] == 24


def test_folds_are_interleaved_and_keep_enough_training_views():
    f = folds(10, 4)
    assert [list(x) for x in f] == [[0, 3, 6, 9], [1, 4, 7], [2, 5, 8]]
    assert len(folds(40, 4)) == 4 and sum(len(x) for x in folds(40, 4)) == 40


def test_kinematic_robot_errors_predict_held_out_views():
    """A virtual UR10e with kinematic errors whose joint readings go through the nominal model
    (a real, uncalibrated cell): estimating the kinematic errors with X and Y predicts the
    held-out board poses 3× better than any closed form, and X comes closer to the truth
    than with white robot errors."""
    from calibkit.steps.handeye.robot_errors import kinematic_prior

    cell = VirtualCell(MODEL, seed=100)
    r = make_rig(cell, "eye_in_hand", intrinsics=default_intrinsics(1280, 960), seed=0)
    plan = he.plan_views(MODEL, 15, r.X_nominal, r.target_nominal, r.board,
                         r.intrinsics_nominal, rng=np.random.default_rng(0))
    q, Ft = [], []
    for qc in plan["q"]:
        q.append(cell.measure_poses(qc[None])[cell.joint_names].to_numpy(float)[0])
        Ft.append(cell.robot.true_tool2base(cell.robot.actual()).reshape(4, 4))
    q = np.array(q)
    C = se3.inverse(r.X_true) @ se3.inverse(np.array(Ft)) @ r.target_true
    K = r.camera.intrinsics
    rng = np.random.default_rng(1)
    views = [(r.board.corners, vision.project_points(
        r.board.corners @ c[:3, :3].T + c[:3, 3], K.camera_matrix, K.dist_coeffs)
        + rng.normal(0, 0.05, (len(r.board.corners), 2))) for c in C]
    F = MODEL.fk(q)
    Jk, sk, names = kinematic_prior(MODEL, q)
    assert Jk.shape == (15, 6, len(names)) and not any(n.startswith(("base.", "tool."))
                                                      for n in names)
    kw = dict(refine_kwargs={"robot_sigma": he.robot_sigma_from_accuracy(None),
                             "refine_intrinsics": False})
    hw = kfold_loop_error(F, C, "eye_in_hand", 4, r.board.center, views, K, **kw)
    hk = kfold_loop_error(F, C, "eye_in_hand", 4, r.board.center, views, K, **kw,
                          kin_jacobian=Jk, kin_sigma=sk)
    assert hk.ratios()[0] < 0.33 and hk.ratios()[1] < 0.5, hk.ratios()
    assert hw.ratios()[0] > 0.8  # white robot errors cannot predict a systematic error
    X0 = r.X_true @ _exp(np.r_[[2e-3] * 3, [2e-3] * 3])
    res = {}
    for name, extra in (("white", {}), ("kin", {"kin_jacobian": Jk, "kin_sigma": sk})):
        res[name] = he.refine(F, X0, r.target_true, "eye_in_hand", views=views, intrinsics=K,
                              target2cam=C, point=r.board.center, refine_intrinsics=False,
                              robot_sigma=he.robot_sigma_from_accuracy(None), **extra)
    e_w = he.transform_error(res["white"].X, r.X_true)
    e_k = he.transform_error(res["kin"].X, r.X_true)
    assert e_k[1] < 0.9 * e_w[1] and e_k[1] < 0.2, (e_k, e_w)
    assert res["kin"].robot_sigma[0] < 0.5 * res["white"].robot_sigma[0]  # the white rest
    assert res["kin"].kinematic_theta.shape == (len(names),)


def test_kinematic_prior_units_and_the_identified_sigmas():
    """J moves the flange as the model does (finite differences of fk), lengths and angles get
    the class prior, an identified parameter its own σ; base and tool are left out."""
    from calibkit.steps.handeye.robot_errors import UNCALIBRATED_SIGMA, kinematic_prior

    q = np.array([[0.3, -1.2, 1.5, -1.7, -1.5, 0.4], [0.1, -1.0, 1.2, -1.9, -1.6, 1.0]])
    J, sig, names = kinematic_prior(MODEL, q, param_std={names_k: 2e-5 for names_k in
                                                          ["elbow_joint.theta"]})
    k = names.index("elbow_joint.theta")
    assert sig[k] == 2e-5
    a = [i for i, n in enumerate(names) if n.endswith(".a")][0]
    assert sig[a] == UNCALIBRATED_SIGMA["length"]
    p0 = MODEL.nominal_params.copy()
    full = list(MODEL.param_names)
    h = 1e-7
    for i in (a, k):
        p1 = p0.copy()
        p1[full.index(names[i])] += h
        D = se3.inverse(MODEL.fk(q, p0)) @ MODEL.fk(q, p1)  # = E(δ) in the flange frame
        num = np.hstack([se3.rotvec_from_matrix(D[:, :3, :3]), D[:, :3, 3]]) / h
        np.testing.assert_allclose(num, J[:, :, i], atol=1e-5)
