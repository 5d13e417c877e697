"""Pose planning: feasibility, optimal selection, forecast vs Monte Carlo, hold-out, export."""

import numpy as np
import pytest

import calibkit
from calibkit.steps.collect import poses
from calibkit.io import urscript
from calibkit.core.errors import CalibkitError
from calibkit.core.identification import identify
from calibkit.core.measurements import MeasurementSet
from calibkit.sim import SimConfig, VirtualCell
from calibkit.sim.tracker import segment_distances

TRACKER = np.array([2.4, -1.6, 1.2])
OFFSET = np.array([0.03, 0.01, 0.06])


@pytest.fixture(scope="module")
def ur10e():
    return calibkit.load_model("ur10e")


@pytest.fixture(scope="module")
def setup():
    return poses.TrackerSetup(position=TRACKER, target_offset=OFFSET)


@pytest.fixture(scope="module")
def cands(ur10e, setup):
    return poses.candidate_poses(ur10e, setup, 1500, rng=1)


@pytest.fixture(scope="module")
def design(ur10e, setup, cands):
    d = poses.IdentificationDesign(ur10e, "full", setup)
    d.fit_identifiable(cands.q)
    return d


def synthetic(model, q, inst2base, offset, rng, joint_std=0.0, sigma=None):
    """Noise-only data: the nominal model is the truth; tracker σ from the MPE model."""
    q_true = q + (rng.normal(0, joint_std, q.shape) if joint_std else 0.0)
    T = model.fk(q_true)
    p_base = np.einsum("nij,j->ni", T[:, :3, :3], offset) + T[:, :3, 3]
    inv = np.linalg.inv(inst2base)
    p = p_base @ inv[:3, :3].T + inv[:3, 3]
    s = poses.TrackerSetup(position=inst2base[:3, 3], target_offset=offset).sigma(p_base)
    if sigma is not None:
        s = np.full(len(q), sigma)
    pts = p + rng.normal(size=p.shape) * s[:, None]
    return MeasurementSet(list(model.joint_names), q, pts, point_std=s[:, None]), p


def test_segment_distance_matches_brute_force():
    """Batched segment–segment distance = dense sampling, including degenerate segments."""
    rng = np.random.default_rng(0)
    p0, p1, q0, q1 = rng.normal(size=(4, 60, 3))
    p1[:10] = p0[:10]  # points
    q1[5:15] = q0[5:15]
    q1[20:30] = q0[20:30] + 1e-3 * (p1[20:30] - p0[20:30])  # near parallel
    d = poses.segment_distance(p0, p1, q0, q1)
    s = np.linspace(0, 1, 201)
    A = p0[:, None] + s[None, :, None] * (p1 - p0)[:, None]
    B = q0[:, None] + s[None, :, None] * (q1 - q0)[:, None]
    brute = np.linalg.norm(A[:, :, None] - B[:, None], axis=3).min(axis=(1, 2))
    assert np.all(d <= brute + 1e-12) and np.all(brute - d < 2e-2)
    # and the virtual tracker's own (independent) implementation agrees (non-point first segment)
    ref = np.array([segment_distances(p0[k], p1[k], q0[k:k + 1], q1[k:k + 1])[0]
                    for k in range(10, 60)])
    assert np.allclose(d[10:], ref, atol=1e-9)


def test_capsule_checks_catch_folded_arm_and_floor(ur10e):
    """Elbow folded with the wrist turned into the shoulder collides, turned away it is free;
    an arm pointing down hits the floor."""
    col = poses.CollisionModel(ur10e, OFFSET)
    upright = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
    folded_away = np.array([0.0, -np.pi / 2, 2.79, 0.0, 0.0, 0.0])
    folded_into = np.array([0.0, -np.pi / 2, 2.79, 0.0, 2.9, 0.0])
    down = np.array([0.0, np.pi / 2, 0.0, 0.0, 0.0, 0.0])
    q = np.array([upright, folded_away, folded_into, down])
    why = poses.check_poses(ur10e, q, None, col, margin=0.0)
    assert why == ["ok", "ok", "self_collision", "floor"]
    # folded_into: the flange is ~0.11 m from the upper arm's axis, inside two 0.07 m radii
    F = ur10e.joint_frames(q[2:3])[0][:, :3, 3]
    assert poses.segment_distance(F[2], F[3], F[5], F[6]) < 0.14
    # consecutive wrist bodies touch everywhere: structural pairs, not tested
    assert col.structural and all(j - i <= 2 for i, j in col.structural)


def test_candidates_feasible_and_seen_by_an_independent_tracker(ur10e, setup, cands):
    """Every candidate passes the checks, respects the margin, and the virtual cell's own
    tracker (its occlusion and cone code, true robot) sees the SMR at each of 200 of them."""
    assert len(cands) == 1500 and set(cands.rejected) >= {"floor", "self_collision", "incidence"}
    assert set(poses.check_poses(ur10e, cands.q, setup)) == {"ok"}
    assert np.all(cands.q >= ur10e.lower + 0.1) and np.all(cands.q <= ur10e.upper - 0.1)
    T_tr = np.eye(4)
    T_tr[:3, 3] = TRACKER
    T_t = np.eye(4)
    T_t[:3, 3] = OFFSET
    cell = VirtualCell(ur10e, seed=3, config=SimConfig().with_(compliance=False),
                       tracker2base=T_tr, target2tool=T_t)
    df = cell.measure_poses(cands.q[:200])
    assert df["visible"].all(), df.loc[~df["visible"], "reason"].tolist()
    # and a spread of reach and orientations, not a cluster: the SMR normal must face the
    # tracker (±25°), but the rotation about it and every joint range are covered widely
    T = ur10e.fk(cands.q)
    assert np.ptp(np.linalg.norm(T[:, :3, 3], axis=1)) > 0.6
    assert np.linalg.norm(T[:, :3, 0].mean(axis=0)) < 0.5
    assert np.all(np.ptp(cands.q, axis=0) > 0.7 * (ur10e.upper - ur10e.lower - 0.2))


def test_identification_design_is_identifys_problem(ur10e, setup, design, cands):
    """Same unknowns as identify keeps, and the same Jacobian: identify's standard deviations
    are the design's times one common factor √σ̂² (the a-posteriori variance)."""
    rng = np.random.default_rng(5)
    q = cands.q[:40]
    ms, _ = synthetic(ur10e, q, setup.instrument2base(), OFFSET, rng)
    res = identify(ur10e, ms, "full", select=None)  # every identifiable unknown, as designed
    assert res.estimated == design.names and set(res.removed) == set(design.removed)
    sd = np.sqrt(np.diag(design.covariance(q)))
    ratio = np.array([res.std[nm] for nm in design.names]) / sd
    assert np.allclose(ratio, np.sqrt(res.sigma2), rtol=2e-3)


def test_d_optimal_beats_random_and_exchange_improves_greedy(design, cands):
    """D-plan's log det exceeds 50 random plans'; DETMAX never loses to greedy and improves
    a random start by a wide margin."""
    sel = poses.select_poses(design, cands, 25, "D")
    assert sel.value >= sel.greedy_value
    rng = np.random.default_rng(2)

    def logdet(idx):
        G = design.scaled(cands.q[idx]).reshape(-1, len(design.names))
        return np.linalg.slogdet(G.T @ G)[1]

    rand = [logdet(rng.choice(len(cands), 25, replace=False)) for _ in range(50)]
    assert abs(logdet(sel.index) - sel.value) < 1e-6
    assert sel.value > max(rand) + 3.0
    start = rng.choice(len(cands), 25, replace=False)
    ex = poses.select_poses(design, cands, 25, "D", initial=start)
    assert ex.exchanges > 0 and ex.value > logdet(start) + 5.0
    # the plan never clusters: chosen poses are min_separation apart
    q = cands.q[sel.index]
    d = np.linalg.norm(q[:, None] - q[None], axis=2) + np.eye(len(q)) * 9
    assert d.min() >= 0.1


def test_a_and_i_criteria_optimise_what_they_say(design, cands):
    """The A-plan has the smallest parameter-covariance trace, the I-plan the smallest
    forecast error over its workspace (vs the D-plan and random plans)."""
    sub, ws = cands.q[:500], cands.q[::5]
    plans = {c: poses.select_poses(design, sub, 25, c, workspace_q=ws, swap_pool=200).index
             for c in "DAI"}
    rng = np.random.default_rng(4)
    plans["random"] = rng.choice(len(sub), 25, replace=False)
    mask = ~design.frames_mask[design.keep]

    def a_trace(idx):
        G = design.scaled(sub[idx]).reshape(-1, len(design.names))
        return np.trace(np.linalg.inv(G.T @ G)[np.ix_(mask, mask)])

    fc = {k: poses.forecast(design, sub[v], ws).rms_mm for k, v in plans.items()}
    assert a_trace(plans["A"]) <= min(a_trace(plans[k]) for k in ("D", "I", "random"))
    assert fc["I"] <= min(fc["D"], fc["A"]) and fc["I"] < 0.9 * fc["random"]


def test_forecast_matches_monte_carlo_identification(ur10e, setup, design, cands):
    """Forecast RMS (model error and hold-out validation RMS) = Monte Carlo of identify on
    noise-only synthetic data, within 20 %, with tracker noise plus hidden joint noise."""
    noise = poses.RobotNoise(joint_std=6e-6)
    d = poses.IdentificationDesign(ur10e, "full", setup, robot_noise=noise)
    d.fit_identifiable(cands.q)
    q = cands.q[poses.select_poses(d, cands, 30, "D").index]
    ws = cands.q[1000:1200]
    fc = poses.forecast(d, q, ws)
    rng = np.random.default_rng(11)
    inst = setup.instrument2base()
    err, val = [], []
    for _ in range(40):
        ms, _ = synthetic(ur10e, q, inst, OFFSET, rng, joint_std=6e-6)
        res = identify(ur10e, ms, "full", select=None)
        hold, p_true = synthetic(ur10e, ws, inst, OFFSET, rng, joint_std=6e-6)
        T = ur10e.fk(ws)  # the error-free target at the commanded joints
        p_cmd = np.einsum("nij,j->ni", T[:, :3, :3], OFFSET) + T[:, :3, 3] - inst[:3, 3]
        err.append(res.predict_points(ws)[:, 0] - p_cmd)
        val.append(res.evaluate(hold)["rms_mm"])
    mc_rms = np.sqrt(np.mean(np.sum(np.concatenate(err) ** 2, axis=1))) * 1e3
    mc_val = np.sqrt(np.mean(np.square(val)))
    assert abs(fc.rms_mm / mc_rms - 1) < 0.2, (fc.rms_mm, mc_rms)
    assert abs(fc.validation_rms_mm / mc_val - 1) < 0.2, (fc.validation_rms_mm, mc_val)
    assert fc.p95_mm > fc.rms_mm and fc.validation_p95_mm > fc.validation_rms_mm


def test_smallest_plan_reaching_a_predicted_accuracy(ur10e, setup, cands):
    """target_rms_mm gives the fewest poses (by this search) whose forecast meets it."""
    ws = cands.q[::7]
    sub = poses.Candidates(cands.q[:400], 0, {}, {}, 0.0)
    plan = poses.plan_poses(ur10e, setup, "full", None, target_rms_mm=0.009, candidates=sub,
                            workspace_q=ws, rng=0, order=False)
    assert plan.forecast.rms_mm <= 0.009 and plan.n_poses > 10
    smaller = poses.select_poses(plan.design, sub, plan.n_poses - 1, "D", workspace_q=ws)
    assert poses.forecast(plan.design, sub.q[smaller.index], ws).rms_mm > 0.009


def test_holdout_never_overlaps_the_plan(ur10e, setup, cands, design):
    """Hold-out poses are feasible and ≥ min_distance (joint space) from every fitting pose."""
    q_fit = cands.q[poses.select_poses(design, cands, 30, "D").index]
    hold = poses.holdout_poses(ur10e, setup, q_fit, 60, rng=9, min_distance=0.3)
    assert hold.shape == (60, 6)
    assert poses.min_joint_distance(hold, q_fit).min() >= 0.3
    assert set(poses.check_poses(ur10e, hold, setup)) == {"ok"}


def test_iso_cube_poses_land_on_the_cube(ur10e, setup, cands):
    """ISO 9283 cube P1–P5: same tool orientation, target on the points (nominal model)."""
    T = ur10e.fk(cands.q)
    p = np.einsum("nij,j->ni", T[:, :3, :3], OFFSET) + T[:, :3, 3]
    sv = np.linalg.svd(ur10e.joint_jacobian(cands.q), compute_uv=False)
    reach = np.linalg.norm(p[:, :2], axis=1)
    good = np.flatnonzero((sv[:, -1] / sv[:, 0] > 0.1) & (reach > 0.6) & (reach < 1.0))
    with pytest.raises(CalibkitError, match="singularity"):
        poses.iso_cube_poses(ur10e, setup, p[0], 0.2, cands.q[np.argmin(sv[:, -1])])
    for k in good[:20]:  # a cube around a well-conditioned mid-reach pose's target
        centre = p[k]
        try:
            q5 = poses.iso_cube_poses(ur10e, setup, centre, 0.2, cands.q[k])
            break
        except CalibkitError:
            continue
    else:
        pytest.fail("no feasible ISO cube around 20 mid-reach poses")
    assert set(poses.check_poses(ur10e, q5, setup)) == {"ok"}
    T0 = ur10e.fk(q5[:1])[0]
    T5 = ur10e.fk(q5)
    pts = np.einsum("nij,j->ni", T5[:, :3, :3], OFFSET) + T5[:, :3, 3]
    assert np.allclose(pts, poses.iso_cube_points(centre, 0.2), atol=1e-6)
    assert np.allclose(T5[:, :3, :3], T0[:3, :3], atol=1e-6)
    corners = poses.iso_cube_points(centre, 0.2)[1:] - centre  # 10 % of the diagonal from corners
    assert np.allclose(np.linalg.norm(corners, axis=1), 0.8 * 0.1 * np.sqrt(3))


def test_plan_runs_on_the_virtual_cell(ur10e):
    """A plan from tape-measured inputs is fully visible on the cell and identify estimates
    exactly the planned unknowns; its summary is JSON-ready with the criterion values."""
    import json

    cell = VirtualCell(ur10e, seed=4, config=SimConfig().with_(compliance=False))
    rng = np.random.default_rng(0)
    tr = cell.tracker
    setup = poses.TrackerSetup(tr.tracker2base[:3, 3] + rng.normal(0, 0.03, 3),
                               tr.target2tool[:3, 3] + rng.normal(0, 0.003, 3),
                               tr.target2tool[:3, 2])
    plan = poses.plan_poses(ur10e, setup, "full", 25, n_candidates=1500, rng=rng)
    df = cell.measure_poses(plan.q)
    assert df["visible"].all(), df["reason"].tolist()
    res = identify(ur10e, cell.measurement_set(df), "full", select=None)
    assert res.estimated == plan.estimated
    s = json.loads(json.dumps(plan.summary()))
    assert s["n_poses"] == 25 and s["criterion_values"]["O1"] > 0
    assert s["predicted_validation_rms_mm"] > s["predicted_rms_mm"] > 0


def test_travel_order_shortens_the_tour(ur10e, design, cands):
    """Nearest-neighbour ordering beats the selection order on total joint travel."""
    q = cands.q[poses.select_poses(design, cands, 30, "D").index]
    order, _ = poses.order_for_travel(q)
    assert sorted(order) == list(range(30))

    def tour(x):
        return np.abs(np.diff(x, axis=0)).max(axis=1).sum()

    assert tour(q[order]) < 0.8 * tour(q)


def test_urscript_parses_and_visits_targets_in_plan_order(ur10e, design, cands, tmp_path):
    """The program parses; its measured targets are the plan in order, each approached from
    below on every joint, with the settle sleep after each."""
    q = cands.q[poses.select_poses(design, cands, 12, "D").index]
    text = urscript.plan_program(q, ur10e.lower, ur10e.upper, approach_offset=0.01, settle_s=1.5,
                                 title="ur10e test plan")
    prog = urscript.parse(text)
    assert prog.name == "calibkit_plan"
    assert np.allclose(urscript.targets(prog), q, atol=1e-8)
    mv = urscript.moves(prog)
    assert len(mv) == 2 * len(q)
    assert np.all(mv[0::2] < mv[1::2]) and np.allclose(mv[1::2] - mv[0::2], 0.01, atol=1e-8)
    sleeps = [s.args[0] for s in prog.statements if s.kind == "sleep"]
    assert sleeps == [1.5] * len(q)
    msgs = [s.args[0] for s in prog.statements if s.kind == "textmsg"]
    assert msgs[1] == "calibkit_plan: pose 0 of 12 reached"
    path = urscript.write(tmp_path / "plan.script", text)
    assert urscript.parse(path.read_text()).statements == prog.statements


@pytest.mark.parametrize("bad, line", [
    ("def p():\n  movej([1, 2, 3], a=1, v=1)\nend\n", 2),
    ("def p():\n  movej([1, 2, 3, 4, 5, 6], a=1, v=1)\n", 3),
    ("def p():\n  movel(p[1, 2, 3, 0, 0, 0])\nend\n", 2),
    ("def p():\n  sleep(1.0) sleep(2)\nend\n", 2),
    ("def p():\n  textmsg(\"x)\nend\n", 2),
    ("  movej([1, 2, 3, 4, 5, 6])\nend\n", 1),
    ("def p():\nsleep(1)\nend\n", 2),
    ("def p():\n  movej([1, 2, 3, 4, 5, 6], q=1)\nend\n", 2),
])
def test_urscript_parser_rejects_malformed_programs(bad, line):
    """Malformed or out-of-subset programs give URScriptError naming the line."""
    with pytest.raises(urscript.URScriptError) as e:
        urscript.parse(bad)
    assert e.value.where.startswith(f"line {line}")


def test_urscript_refuses_unapproachable_targets(ur10e):
    """A target whose pre-position leaves the limits, or a non-6-joint plan, is refused."""
    q = np.zeros((2, 6))
    q[1, 2] = ur10e.lower[2] + 0.001
    with pytest.raises(CalibkitError, match="approached from below"):
        urscript.plan_program(q, ur10e.lower, ur10e.upper)
    with pytest.raises(CalibkitError, match="6-joint"):
        urscript.plan_program(np.zeros((2, 7)))


def test_plan_csv_round_trip(tmp_path, ur10e, design, cands):
    """CSV export of joint targets reads back bit-for-bit at 10 significant digits."""
    q = cands.q[:7]
    path = poses.write_plan_csv(tmp_path / "plan.csv", q, ur10e.joint_names,
                                role=["fit"] * 5 + ["holdout"] * 2, meta={"level": "full"})
    back = poses.read_plan_csv(path)
    assert back["joint_names"] == ur10e.joint_names and back["meta"]["level"] == "full"
    assert np.allclose(back["q"], q, rtol=1e-9, atol=1e-12)
    assert back["role"] == ["fit"] * 5 + ["holdout"] * 2
    (tmp_path / "bad.csv").write_text("pose,role,a\n0,fit,1\n")
    with pytest.raises(CalibkitError, match="Not a calibkit pose plan"):
        poses.read_plan_csv(tmp_path / "bad.csv")


def test_joint_repeatability_estimate(ur10e, cands):
    """The joint noise the encoders miss is recovered from a 5×30 repeatability test."""
    rng = np.random.default_rng(3)
    q5 = cands.q[:5]
    sig = 8e-6
    reading = np.repeat(q5[:, None], 60, axis=1) + rng.normal(0, 5e-6, (5, 60, 6))
    q_true = reading + rng.normal(0, sig, reading.shape)
    T = ur10e.fk(q_true.reshape(-1, 6))
    p = (np.einsum("nij,j->ni", T[:, :3, :3], OFFSET) + T[:, :3, 3]).reshape(5, 60, 3)
    p += rng.normal(0, 5e-6, p.shape)
    est = poses.joint_repeatability_std(ur10e, reading, p, 5e-6, OFFSET)
    assert abs(est / sig - 1) < 0.2
    assert poses.point_repeatability_std(p, 5e-6) > 5e-6


def test_camera_setup_keeps_the_target_in_view(ur10e):
    """With a camera, candidates have the target inside the field of view and depth range."""
    cam = np.eye(4)
    cam[:3, :3] = np.array([[0, 0, -1], [1, 0, 0], [0, -1, 0]]).T @ np.diag([1, 1, 1])
    cam[:3, :3] = np.column_stack([[0, 1, 0], [0, 0, -1], [-1, 0, 0]])  # looks along -x
    cam[:3, 3] = [1.6, 0.0, 0.6]
    setup = poses.CameraSetup(cam, OFFSET, range_limits=(0.4, 1.5))
    c = poses.candidate_poses(ur10e, setup, 200, rng=2)
    T = ur10e.fk(c.q)
    p = np.einsum("nij,j->ni", T[:, :3, :3], OFFSET) + T[:, :3, 3]
    pc = (p - cam[:3, 3]) @ cam[:3, :3]
    assert np.all((pc[:, 2] > 0.4) & (pc[:, 2] < 1.5))
    assert np.all(np.abs(pc[:, 0] / pc[:, 2]) < np.tan(np.radians(30)))


def test_bad_inputs_give_clear_errors(ur10e, setup, design, cands):
    """Millimetres for metres, too few poses, unknown level or criterion: CalibkitError."""
    with pytest.raises(CalibkitError, match="millimetres"):
        poses.TrackerSetup(position=[2400, -1600, 1200], target_offset=OFFSET)
    with pytest.raises(CalibkitError, match="millimetres"):
        poses.TrackerSetup(position=TRACKER, target_offset=[30, 10, 60])
    with pytest.raises(CalibkitError, match="cannot identify"):
        poses.select_poses(design, cands, 5)
    with pytest.raises(CalibkitError, match="criterion"):
        poses.select_poses(design, cands, 30, "E")
    with pytest.raises(CalibkitError, match="level"):
        poses.IdentificationDesign(ur10e, "everything", setup)
    with pytest.raises(CalibkitError, match="approach offset"):
        poses.plan_poses(ur10e, setup, "full", 30, candidates=cands, approach_offset=0.2)
    far = poses.TrackerSetup(position=[40.0, 0, 1], target_offset=OFFSET)
    with pytest.raises(CalibkitError, match="feasible"):
        poses.candidate_poses(ur10e, far, 10, rng=0, max_samples=40000)
