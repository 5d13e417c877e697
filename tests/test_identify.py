"""Identification engine: reaches the noise floor on the virtual cell, removes what is
unobservable with reasons, analytic residual Jacobian, compliance, robust loss, bad input."""

import numpy as np
import pytest

import calibkit
from calibkit.core import observability
from calibkit.core.identification import identify, level_parameters, position_error_stats
from calibkit.core.measurements import MeasurementSet
from calibkit.sim import SimConfig, VirtualCell


@pytest.fixture(scope="module")
def ur10e():
    return calibkit.load_model("ur10e")


def measured(model, config, n_train=50, n_val=150, seed=11, payload=0.0):
    cell = VirtualCell(model, seed=seed, config=config, payload_kg=payload,
                       payload_com=(0.0, 0.0, 0.0))
    cell.warm_up()
    tr = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(n_train)))
    va = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(n_val)))
    return cell, tr, va


@pytest.fixture(scope="module")
def rigid_cell(ur10e):
    return measured(ur10e, SimConfig().with_(compliance=False))


def test_full_level_reaches_noise_floor_and_beats_lower_levels(ur10e, rigid_cell):
    """On a rigid virtual UR10e, full validation RMS ≈ √(1+p/3N)·noise, far below offsets/frames."""
    cell, tr, va = rigid_cell
    val = {lv: identify(ur10e, tr, lv).evaluate(va)["rms_mm"] for lv in ("frames", "offsets", "full")}
    assert val["frames"] > 0.5 and val["frames"] > val["offsets"] > 10 * val["full"]
    noise = 1e3 * np.sqrt(np.mean(np.sum((va.points[:, 0] - _true_points(cell, va)) ** 2, axis=1)))
    floor = noise * np.sqrt(1 + 27 / (3 * tr.n_poses))
    assert val["full"] < 1.2 * floor


def _true_points(cell, ms):
    t2b = cell.last_truth["target2base"][ms.pose_ids]
    b2t = np.linalg.inv(cell.tracker.tracker2base)
    return t2b[:, :3, 3] @ b2t[:3, :3].T + b2t[:3, 3]


def test_recovers_instrument_frame_and_target_offset(ur10e, rigid_cell):
    """The fitted tracker2base and SMR offset match the virtual cell's to sub-mm / sub-mrad."""
    cell, tr, _ = rigid_cell
    r = identify(ur10e, tr, "full")
    # base-frame redundancies (joint 1) shift the instrument frame slightly: compare loosely
    assert np.abs(r.instrument2base[:3, 3] - cell.tracker.tracker2base[:3, 3]).max() < 2e-3
    R = r.instrument2base[:3, :3].T @ cell.tracker.tracker2base[:3, :3]
    assert np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)) < 5e-3


def test_unidentifiable_parameters_removed_with_reasons(ur10e, rigid_cell):
    """Joint 1's four parameters go to the instrument frame, the last θ and d to the target."""
    _, tr, _ = rigid_cell
    r = identify(ur10e, tr, "full")
    assert set(r.removed) == {"shoulder_pan_joint.alpha", "shoulder_pan_joint.a",
                              "shoulder_pan_joint.theta", "shoulder_pan_joint.d",
                              "wrist_3_joint.theta", "wrist_3_joint.d"}
    assert r.removed["shoulder_pan_joint.theta"].startswith(
        "θ-offset of joint shoulder_pan_joint: same effect as ")
    assert "instrument frame rotation about z" in r.removed["shoulder_pan_joint.theta"]
    assert "target point 1" in r.removed["wrist_3_joint.d"]
    assert len(r.estimated) == 27 and r.condition_number < 200
    assert set(r.std) == set(r.estimated) and all(v > 0 for v in r.std.values())


def test_residual_jacobian_matches_finite_differences(ur10e):
    """The solver's analytic Jacobian (model + compliance + instrument + targets) = central FD."""
    model = ur10e
    cell, tr, _ = measured(model, SimConfig(), n_train=8, n_val=1, seed=3, payload=5.0)
    tr2 = MeasurementSet(tr.joint_names, tr.q, np.stack([tr.points[:, 0], tr.points[:, 0] + 0.01], 1))
    captured = {}
    import calibkit.core.identification.solver as ident  # the module whose _solve the stages call

    real = ident._solve

    def spy(fun, jac, x0, robust, max_nfev, **kw):
        captured.setdefault("calls", []).append((fun, jac, x0.copy()))
        return real(fun, jac, x0, robust, max_nfev, **kw)

    ident._solve = spy
    try:
        identify(model, tr2, "full+compliance", payload_kg=5.0)
    finally:
        ident._solve = real
    fun, jac, x0 = captured["calls"][-1]
    x = x0 + np.random.default_rng(0).normal(0, 1e-4, x0.size)
    J = jac(x)
    Jn = np.empty_like(J)
    n_model = 18  # 24 joint parameters of the UR10e minus the 6 the rank test removes
    for k in range(x.size):
        h = 1e-8 if n_model <= k < n_model + 5 else 1e-5  # compliances are ~1e-6 rad/(N·m)
        dx = np.zeros_like(x)
        dx[k] = h
        Jn[:, k] = (fun(x + dx) - fun(x - dx)) / (2 * h)
    scale = np.maximum(np.abs(Jn).max(axis=0), 1e-6)
    assert (np.abs(J - Jn).max(axis=0) / scale).max() < 1e-6


def test_compliance_level_closes_the_deflection_and_finds_stiffness(ur10e):
    """With a 10 kg payload, full leaves the sag, full+compliance removes it and finds 1/k."""
    cell, tr, va = measured(ur10e, SimConfig(), payload=10.0, seed=5)
    full = identify(ur10e, tr, "full", payload_kg=10.0)
    comp = identify(ur10e, tr, "full+compliance", payload_kg=10.0)
    assert comp.evaluate(va)["rms_mm"] < 0.5 * full.evaluate(va)["rms_mm"]
    k_true = cell.robot.ground_truth()["stiffness"]
    c = comp.compliance
    # the shoulder and elbow carry the load: their compliance is well determined
    for j in (1, 2):
        assert abs(c[j] * k_true[j] - 1.0) < 0.15, (j, c[j] * k_true[j])


def test_multi_point_target(ur10e, rigid_cell):
    """Several points of one rigid body are fitted together (offsets recovered for each)."""
    cell, tr, va = rigid_cell
    offs = np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0.02]])
    # make three-point data from the true target poses (noise-free extra points, for shape)
    t2b = cell.last_truth["target2base"]
    tr_t = cell.measure_poses(cell.random_reachable_poses(40))
    ms1 = cell.measurement_set(tr_t)
    t2b = cell.last_truth["target2base"][ms1.pose_ids]
    b2t = np.linalg.inv(cell.tracker.tracker2base)
    pts = np.einsum("nij,kj->nki", t2b[:, :3, :3], offs) + t2b[:, None, :3, 3]
    pts = pts @ b2t[:3, :3].T + b2t[:3, 3]
    ms = MeasurementSet(ms1.joint_names, ms1.q, pts + np.random.default_rng(0).normal(0, 1e-5, pts.shape))
    r = identify(calibkit.load_model("ur10e"), ms, "full")
    d = r.target2tool - r.target2tool[0]
    # offsets are in the tool frame, the truth's in the SMR frame: compare rotation-invariant Gram
    assert np.abs(d @ d.T - offs @ offs.T).max() < 1e-5
    assert r.train["rms_mm_all_points"] < 0.05


def test_robust_loss_reports_outlier_pose(ur10e, rigid_cell):
    """A pose with a 5 mm glitch is named in the outliers (robust fit), not silently dropped."""
    _, tr, _ = rigid_cell
    pts = tr.points.copy()
    pts[7, 0, 2] += 5e-3
    bad = MeasurementSet(tr.joint_names, tr.q, pts, point_std=tr.point_std, pose_ids=tr.pose_ids)
    r = identify(ur10e, bad, "full", robust="soft_l1")
    assert [p for p, _ in r.outliers] == [int(tr.pose_ids[7])]
    assert r.outliers[0][1] > 4.0


def test_reregister_eval(ur10e, rigid_cell):
    """Evaluating with a moved instrument: re-registration brings the error back to the fit's."""
    _, tr, va = rigid_cell
    r = identify(ur10e, tr, "full")
    T = np.eye(4)
    T[:3, 3] = [0.3, -0.2, 0.1]
    moved = MeasurementSet(va.joint_names, va.q, va.points @ np.eye(3).T + T[:3, 3])
    assert r.evaluate(moved)["rms_mm"] > 100
    assert r.evaluate(moved, reregister=True)["rms_mm"] < 1.2 * r.evaluate(va)["rms_mm"]


def test_joint_that_never_moved(ur10e, rigid_cell):
    """A joint held still: warning and removal reasons say so, and the fit still converges."""
    _, tr, _ = rigid_cell
    q = tr.q.copy()
    q[:, 3] = 0.4
    ms = MeasurementSet(tr.joint_names, q, tr.points)  # points of the moving joint: 130 mm
    r = identify(ur10e, ms, "full", check=False)  # off, so the plausibility gate only warns
    assert any("wrist_1_joint never moved" in w for w in r.warnings)
    assert any(w.startswith("implausible fit") for w in r.warnings)
    assert "wrist_1_joint.theta" in r.removed and "never moved" in r.removed["wrist_1_joint.theta"]


@pytest.mark.parametrize("case,expected", [
    ("nan", "NaN or infinite"), ("mm", "look like millimetres"), ("names", "do not match"),
    ("few", "Only 2 poses"), ("same", "nearly"), ("level", "Unknown identification level")])
def test_bad_input(ur10e, rigid_cell, case, expected):
    """Bad measurement sets raise a CalibkitError that says what is wrong."""
    _, tr, _ = rigid_cell
    ms, level = tr, "full"
    if case == "nan":
        p = tr.points.copy()
        p[3, 0, 1] = np.nan
        ms = MeasurementSet(tr.joint_names, tr.q, p)
    elif case == "mm":
        ms = MeasurementSet(tr.joint_names, tr.q, tr.points * 1000)
    elif case == "names":
        ms = MeasurementSet([n.upper() for n in tr.joint_names], tr.q, tr.points)
    elif case == "few":
        ms = tr.subset([0, 1])
    elif case == "same":
        ms = MeasurementSet(tr.joint_names, np.repeat(tr.q[:1], 10, 0), np.repeat(tr.points[:1], 10, 0))
    else:
        level = "everything"
    with pytest.raises(calibkit.CalibkitError, match=expected):
        identify(ur10e, ms, level)


def test_level_parameters(ur10e):
    """offsets = the six θ; full = every joint parameter, no base/tool (they are the frames)."""
    assert level_parameters(ur10e, "offsets") == [f"{j}.theta" for j in ur10e.joint_names]
    full = level_parameters(ur10e, "full")
    assert len(full) == 24 and not any(n.startswith(("base.", "tool.")) for n in full)


def test_observability_indices_known_values():
    """O1–O5 of known singular values (Sun & Hollerbach definitions)."""
    s = np.array([4.0, 2.0, 1.0])
    o = observability.observability_indices(s, n_poses=4)
    assert o["O1"] == pytest.approx(2.0 / 2.0)
    assert o["O2"] == pytest.approx(0.25) and o["O3"] == 1.0
    assert o["O4"] == pytest.approx(0.25) and o["O5"] == pytest.approx(1 / 1.75)


def test_position_error_stats_known_answer():
    """RMS/mean/max of known error vectors."""
    st = position_error_stats(np.array([[3e-3, 4e-3, 0], [0, 0, 1e-3]]))
    assert st["n"] == 2 and st["max_mm"] == pytest.approx(5.0)
    assert st["rms_mm"] == pytest.approx(np.sqrt(13.0)) and st["mean_mm"] == pytest.approx(3.0)


def test_six_dof_probe_orientation_is_fitted_and_jacobian_exact(ur10e):
    """6-DoF probe: orientation residuals fitted (target rotation found), analytic = FD Jacobian."""
    import calibkit.core.identification.solver as ident  # the module whose _solve the stages call

    cell = VirtualCell(ur10e, seed=4, config=SimConfig().with_(compliance=False), six_dof=True)
    tr = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(40)))
    va = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(60)))
    assert tr.rotations is not None
    captured = []
    real = ident._solve

    def spy(fun, jac, x0, robust, max_nfev, **kw):
        captured.append((fun, jac, x0.copy()))
        return real(fun, jac, x0, robust, max_nfev, **kw)

    ident._solve = spy
    try:
        r = identify(ur10e, tr, "full")
    finally:
        ident._solve = real
    assert "target_frame.rx" in r.estimated and r.target_rotation is not None
    ev = r.evaluate(va)
    assert ev["rms_mm"] < 0.05 and ev["rot_rms_deg"] < 0.02
    # the probe orientation on the tool: up to the tool-frame errors it absorbs (~mrad)
    R_true = cell.tracker.target2tool[:3, :3]
    ang = np.degrees(np.arccos(np.clip((np.trace(r.target_rotation.T @ R_true) - 1) / 2, -1, 1)))
    assert ang < 0.2
    fun, jac, x0 = captured[-1]
    x = x0 + np.random.default_rng(1).normal(0, 1e-4, x0.size)
    J, Jn = jac(x), np.empty((fun(x).size, x.size))
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx[k] = 1e-6
        Jn[:, k] = (fun(x + dx) - fun(x - dx)) / 2e-6
    scale = np.maximum(np.abs(Jn).max(axis=0), 1e-6)
    assert (np.abs(J - Jn).max(axis=0) / scale).max() < 1e-6


def test_grouped_press_equals_explicit_leave_one_pose_out():
    """The closed-form PRESS along the selection path = refitting without each pose."""
    rng = np.random.default_rng(3)
    n, b, P = 30, 3, 7
    J = rng.normal(size=(n * b, P))
    truth = np.array([1.0, -2.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    r = J @ truth + 0.3 * rng.normal(size=n * b)
    rows = np.repeat(np.arange(n), b)
    always = np.zeros(P, bool)
    always[:2] = True
    chosen, path, n_sel = observability.select_by_press(J, r, rows, np.ones(P, bool), always,
                                                        [f"p{k}" for k in range(P)])

    def explicit_press(cols):
        loo = []
        for i in range(n):
            m = rows != i
            x = np.linalg.lstsq(J[m][:, cols], r[m], rcond=None)[0]
            loo.append(np.sum((r[~m] - J[~m][:, cols] @ x) ** 2))
        return np.sqrt(np.mean(loo))

    cols = [0, 1]
    assert path[0][1] == pytest.approx(explicit_press(cols), rel=1e-9)
    for name, press in path[1:]:
        cols.append(int(name[1:]))
        assert press == pytest.approx(explicit_press(cols), rel=1e-9)
    # the real third column is chosen; the path's minimum is what is kept
    assert chosen[2] and chosen[:2].all()
    assert n_sel == int(np.argmin([p for _, p in path]))
    assert chosen.sum() == 2 + n_sel


def test_press_selection_keeps_what_matters_on_the_virtual_cell(ur10e, rigid_cell):
    """50 poses, tracker noise: PRESS keeps every parameter with an effect above the noise, so
    the validation error stays at the full fit's (within 2 %), never worse."""
    _, tr, va = rigid_cell
    allp = identify(ur10e, tr, "full", select=None)
    sel = identify(ur10e, tr, "full", select="press")
    auto = identify(ur10e, tr, "full")
    assert auto.estimated == sel.estimated  # 50 poses < 20 per candidate: auto = press
    assert sel.selection and sel.selection[0][0] == ""
    v_all, v_sel = allp.evaluate(va)["rms_mm"], sel.evaluate(va)["rms_mm"]
    assert v_sel < 1.02 * v_all
    assert v_sel < 0.03  # the floor is ~0.016 mm
    not_chosen = [k for k, why in sel.removed.items() if "PRESS" in why]
    assert len(sel.estimated) + len(not_chosen) == len(allp.estimated)
    with pytest.raises(calibkit.CalibkitError):
        identify(ur10e, tr, "full", select="lasso")


def test_explicit_parameter_subset(ur10e, rigid_cell):
    _, tr, _ = rigid_cell
    res = identify(ur10e, tr, "full", params=["shoulder_lift_joint.theta", "elbow_joint.a"],
                   select=None)
    assert [n for n in res.estimated if not n.startswith(("instrument", "target"))] == \
        ["shoulder_lift_joint.theta", "elbow_joint.a"]
    with pytest.raises(calibkit.CalibkitError, match="not estimated at level"):
        identify(ur10e, tr, "offsets", params=["elbow_joint.a"])


def test_closed_form_registration_recovers_frames_exactly(ur10e):
    """Noise-free points on a known tool offset in a known instrument frame: the linear start
    (general 3×3 matrix, projected onto SO(3)) recovers both to round-off in one round."""
    from calibkit.core import se3
    from calibkit.core.identification import closed_form_registration

    rng = np.random.default_rng(0)
    q = rng.uniform(-2, 2, size=(40, 6))
    T = ur10e.fk(q)
    inst2base = se3.matrix_from_xyz_rpy([2.0, -1.0, 0.3], [0.1, -0.2, 2.5])
    t = np.array([0.01, -0.02, 0.15])
    p_base = np.einsum("nij,j->ni", T[:, :3, :3], t) + T[:, :3, 3]
    inv = se3.inverse(inst2base)
    pts = (p_base @ inv[:3, :3].T + inv[:3, 3])[:, None, :]
    T0, t0 = closed_form_registration(T, pts, max_iter=1)
    assert np.allclose(T0, inst2base, atol=1e-9) and np.allclose(t0[0], t, atol=1e-9)


def test_tiago_mocap_beats_figaroh_published_validation(public_datasets):
    """Real data (TIAGo, motion capture): train 11-30, validate 11-26 with the training frames
    unchanged (FIGAROH's protocol). FIGAROH 1.0.2 published 4.87 / 4.23 / 3.22 mm."""
    from calibkit.io import read_measurements

    d = public_datasets / "figaroh-tiago"
    joints = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]
    model = calibkit.load_model(d / "tiago_48_schunk_nomesh.urdf", joints=joints,
                                tool_frame="wrist_ft_tool_link")
    _, tr = read_measurements(d / "qualisys_2021-11-30_static_postures.csv", joint_names=joints)
    _, va = read_measurements(d / "qualisys_2021-11-26_static_postures.csv", joint_names=joints)
    tr, va = tr.with_points([0]), va.with_points([0])
    val = {lv: identify(model, tr, lv).evaluate(va)["rms_mm"] for lv in ("frames", "offsets", "full")}
    print(f"\nTIAGo validation RMS mm: {val} (FIGAROH 4.875 / 4.229 / 3.219 in the same protocol)")
    assert val["frames"] < 4.88  # same 9 frame parameters: a tie (weights differ by < 5 %)
    assert val["offsets"] < 4.229
    assert val["full"] < 3.1
    # with FIGAROH's equal weights the frames fit is FIGAROH's own (4.8747 mm in its run)
    assert identify(model, tr, "frames", weighting="uniform").evaluate(va)["rms_mm"] == \
        pytest.approx(4.8747, abs=5e-4)
    # every parameter PRESS did not choose says why
    full = identify(model, tr, "full")
    assert any("PRESS" in why for why in full.removed.values())


def test_identify_runs_with_one_blas_thread_and_restores_the_callers(ur10e, rigid_cell,
                                                                      monkeypatch):
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads():
        return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    seen = []
    original = observability.covariance

    def spy(*a, **k):
        seen.append(blas_threads())
        return original(*a, **k)

    monkeypatch.setattr(observability, "covariance", spy)
    _, tr, _ = rigid_cell
    with threadpool_limits(limits=2, user_api="blas"):
        identify(ur10e, tr, "offsets")
        assert seen[-1] == {1}
        assert blas_threads() == {2}
        monkeypatch.setenv("CALIBKIT_BLAS_THREADS", "0")  # leave the BLAS alone
        identify(ur10e, tr, "offsets")
        assert seen[-1] == {2}


def test_selection_views(ur10e, rigid_cell):
    from calibkit.steps.identify import step as identify_step

    _, tr, _ = rigid_cell
    sel = identify(ur10e, tr, "full")
    fig = identify_step.selection_figure(sel)
    assert fig is not None and len(fig.axes[0].lines[0].get_xdata()) == len(sel.selection)
    table = identify_step.observability_table(sel)["value"]
    n_press = sum("PRESS" in why for why in sel.removed.values())
    assert table["not fitted (PRESS selection)"] == n_press
    assert table["removed (unobservable)"] == len(sel.removed) - n_press
    assert identify_step.selection_figure(identify(ur10e, tr, "full", select=None)) is None


def test_variance_components_at_the_solution(ur10e, rigid_cell):
    """The nominal model's residual (frames level) exceeds the tracker's noise: weights combine
    both and the warning says so. A full fit explains it: the weights return to the tracker's
    stated σ (the fit is redone once), and no warning is left."""
    _, tr, _ = rigid_cell
    assert np.ptp(tr.point_std) > 0.1 * tr.point_std.mean()  # "auto" weighting is active
    frames = identify(ur10e, tr, "frames")
    full = identify(ur10e, tr, "full")
    assert any("σ0" in w for w in frames.warnings)
    assert not any("σ0" in w for w in full.warnings)
    inst = identify(ur10e, tr, "full", weighting="instrument")
    assert full.evaluate(tr)["rms_mm"] == pytest.approx(inst.evaluate(tr)["rms_mm"], rel=1e-6)


def test_level_choice_never_worse_than_nominal_with_the_margin_stated():
    """choose_level: a level worse than frames-only on hold-out is excluded with the reason in
    words; among the rest the lowest CV wins, each other level's gap stated with its (paired)
    SE."""
    from calibkit.core.identification.choice import choose_level, describe_choice

    rng = np.random.default_rng(0)
    base = rng.uniform(1, 2, 40)
    cv = {"frames": {"rms_mm": 2.0, "pose_err_mm": base * 1.5},
          "offsets": {"rms_mm": 1.5, "pose_err_mm": base * 1.01},
          "full": {"rms_mm": 1.4, "pose_err_mm": base}}
    # full worse on hold-out than frames → excluded, offsets (lowest CV of the rest) chosen
    c = choose_level(["frames", "offsets", "full"], cv, holdout={"frames": 1.0, "offsets": 0.9,
                                                                  "full": 1.2})
    assert c["chosen"] == "offsets" and "full" in c["excluded"]
    assert "worse than frames-only on the hold-out poses (1.200 vs 1.000 mm" in c["excluded"]["full"]
    assert any("not chosen: full" in line for line in describe_choice(c))
    # without the veto the lowest CV wins even when offsets is within one SE of it
    c = choose_level(["frames", "offsets", "full"], cv)
    assert c["chosen"] == "full" and "full: lowest cross-validated RMS" in c["margin"]
    # a clearly better level is chosen; its margin is stated
    cv["offsets"]["pose_err_mm"] = base * 1.3
    c = choose_level(["frames", "offsets", "full"], cv)
    assert c["chosen"] == "full" and "more than one SE worse" in c["margin"]
    # no hold-out: CV vetoes a level worse than frames-only
    cv["full"]["rms_mm"] = 2.5
    cv["full"]["pose_err_mm"] = base * 2
    assert "full" in choose_level(["frames", "offsets", "full"], cv)["excluded"]


def test_extrapolation_and_condition_warnings(ur10e, rigid_cell):
    """Training poses that move only three joints: the evaluation over the workspace warns, per
    joint, with the fraction of poses outside the training ranges (the validity region)."""
    from calibkit.core.identification import identify_and_evaluate
    from calibkit.core.identification.choice import condition_warning, extrapolation

    cell, tr, va = rigid_cell
    q = tr.q.copy()
    q[:, 3:] = np.median(va.q[:, 3:], axis=0) + 0.01 * np.sin(np.arange(len(q)))[:, None]
    narrow = cell.measurement_set(cell.measure_poses(q))
    res, rep = identify_and_evaluate(ur10e, narrow, {"workspace": va}, level="offsets")
    assert set(res.validity) == set(ur10e.joint_names)
    frac = extrapolation(res.validity, va.q, ur10e.joint_names)
    assert min(frac[j] for j in ur10e.joint_names[3:]) > 0.5
    assert any("'workspace' lies outside the joint ranges" in w for w in rep["warnings"])
    assert "validity_region" in rep
    assert condition_warning(35624.0).startswith("condition number 35,624")
    assert condition_warning(50.0) is None


def _no_masses(model):
    from calibkit.core.kinematics import KinematicModel
    return KinematicModel(model.name + "_no_masses", model.joints, model.base_nominal,
                          model.tool_nominal, None)


@pytest.mark.parametrize("robot", ["ur10e", "ur10"])
def test_compliance_without_link_masses_recovers_the_deflection(robot):
    """Lumped gravity compliance (no link masses: an MDH table without masses, the built-in
    ur10): runs, and predicts the virtual cell's deflection at the tool on hold-out poses
    within 10 % (the truth uses the real inertials for ur10e)."""
    from calibkit.core.identification.compliance import gravity_model, gravity_torques

    true_model = calibkit.load_model(robot)
    model = _no_masses(true_model)
    assert gravity_model(model) == "lumped"
    cell, tr, va = measured(true_model, SimConfig(), payload=10.0, seed=5, n_train=60)
    comp = identify(model, tr, "full+compliance", payload_kg=10.0)
    full = identify(model, tr, "full", payload_kg=10.0)
    assert comp.evaluate(va)["rms_mm"] < 0.6 * full.evaluate(va)["rms_mm"]
    Jq = model.joint_jacobian(va.q)[:, :3]  # (N, 3, n) at the flange
    dq_true = np.array([cell.robot.deflection(q) for q in va.q])
    dq_fit = comp.compliance * gravity_torques(model, va.q, 10.0)
    d_true = np.einsum("nij,nj->ni", Jq, dq_true)
    d_fit = np.einsum("nij,nj->ni", Jq, dq_fit)
    rel = np.sqrt(np.mean(np.sum((d_fit - d_true) ** 2, 1)) / np.mean(np.sum(d_true ** 2, 1)))
    print(f"\n{robot}: deflection at the flange {1e3 * np.sqrt(np.mean(np.sum(d_true ** 2, 1))):.3f}"
          f" mm RMS, lumped model's error {100 * rel:.1f} %")
    assert rel < 0.10


def test_known_evaluation_points_on_tiago(public_datasets):
    """An evaluation set measured on another point of the hand: with that point known in the
    tool frame (eval_points) the error is the calibration's, not the distance between points."""
    from calibkit.core.identification import identify_and_evaluate
    from calibkit.io import read_measurements

    d = public_datasets / "figaroh-tiago"
    joints = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]
    model = calibkit.load_model(d / "tiago_48_schunk_nomesh.urdf", joints=joints,
                                tool_frame="wrist_ft_tool_link")
    _, tr = read_measurements(d / "qualisys_2021-11-30_static_postures.csv", joint_names=joints)
    _, va = read_measurements(d / "qualisys_2021-11-26_static_postures.csv", joint_names=joints)
    p3 = identify(model, tr, "offsets").target2tool[2]  # point 3 known in the tool frame
    other = va.with_points([2])
    res, rep = identify_and_evaluate(model, tr.with_points([0]), {"p3": other}, level="offsets",
                                     eval_points={"p3": p3})
    naive = res.evaluate(other)["rms_mm"]  # assumes the training target
    known = rep["sets"]["p3"]["rms_mm"]
    assert known < 10 < naive and rep["sets"]["p3"]["eval_points_m"] == [p3.tolist()]
    assert known == pytest.approx(res.evaluate(other, points=p3[None])["rms_mm"])
    with pytest.raises(calibkit.core.errors.DataError):
        res.evaluate(other, points=np.zeros((2, 3)))

def test_level_choice_skips_an_ill_conditioned_level():
    """A level whose condition number is above the checklist's limit is not chosen, even with
    the lowest CV error (its parameters would move with the noise); the reason names κ."""
    from calibkit.core.identification.choice import CONDITION_MAX, choose_level

    base = np.random.default_rng(1).uniform(1, 2, 40)
    cv = {"frames": {"rms_mm": 2.0, "pose_err_mm": base * 1.5},
          "offsets": {"rms_mm": 1.5, "pose_err_mm": base * 1.2},
          "full": {"rms_mm": 1.4, "pose_err_mm": base}}
    kappa = {"frames": 5.0, "offsets": 40.0, "full": 100.3}
    c = choose_level(["frames", "offsets", "full"], cv, condition=kappa,
                     condition_max=CONDITION_MAX)
    assert c["chosen"] == "offsets"
    assert "ill-conditioned: condition number 100.3 > 100" in c["excluded"]["full"]
    # within the limit it competes as before
    kappa["full"] = 99.0
    assert choose_level(["frames", "offsets", "full"], cv, condition=kappa,
                        condition_max=CONDITION_MAX)["chosen"] == "full"
