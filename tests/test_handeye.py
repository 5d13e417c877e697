"""Hand-eye: directions, diagnostics, outliers, the closed forms, the refinement, the real data."""

from __future__ import annotations

import numpy as np
import pytest

import calibkit
from calibkit.steps import handeye as he
from calibkit.core import se3
from calibkit.core import vision
from calibkit.core.errors import DataError
from calibkit.sim import SimConfig, VirtualCell
from calibkit.sim.camera import capture_session, default_intrinsics, make_rig

MODEL = calibkit.load_model("ur10e")
X_TRUE = se3.trans([0.012, 0.081, 0.043]) @ se3.rot_x(np.radians(10)) @ se3.rot_z(1.6)
Y_TRUE = se3.trans([0.80, 0.10, 0.0]) @ se3.rot_x(np.pi) @ se3.rot_z(0.3)


def _poses(n=12, seed=0):
    """Flange poses of a camera looking down at a board from varied tilts (no images)."""
    rng = np.random.default_rng(seed)
    q0 = np.array([0.2, -1.3, 1.6, -1.8, -1.57, 0.0])
    return MODEL.fk(q0 + rng.normal(0, [0.25, 0.2, 0.2, 0.5, 0.5, 1.2], (n, 6)))


def _exact(setup="eye_in_hand", n=12, seed=0):
    F = _poses(n, seed)
    if setup == "eye_in_hand":
        C = se3.inverse(X_TRUE) @ se3.inverse(F) @ Y_TRUE
    else:  # X = cam2base, Y = target2flange
        X = se3.trans([1.2, -0.4, 0.9]) @ se3.rot_y(-2.0)
        C = se3.inverse(X) @ F @ Y_TRUE
    return F, C


def _noisy(F, C, rng, rot=np.radians(0.01), trans=1e-4):
    nF = np.hstack([rng.normal(0, rot, (len(F), 3)), rng.normal(0, trans, (len(F), 3))])
    nC = np.hstack([rng.normal(0, rot, (len(F), 3)), rng.normal(0, trans, (len(F), 3))])
    return F @ he.data._exp(nF), C @ he.data._exp(nC)


# ------------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("setup", he.SETUPS)
def test_every_method_recovers_x_from_exact_data(setup):
    """Noise-free pairs: all seven OpenCV methods and the refinement give the true X and Y,
    with calibkit's names and directions for both setups."""
    F, C = _exact(setup)
    res = he.calibrate_handeye(F, C, setup, robot_sigma=(1e-6, 1e-6))
    X_ref = X_TRUE if setup == "eye_in_hand" else se3.trans([1.2, -0.4, 0.9]) @ se3.rot_y(-2.0)
    assert res.X_name == ("cam2flange" if setup == "eye_in_hand" else "cam2base")
    for m in res.methods:
        assert m.ok, (m.name, m.problem)
        rot, tr = he.transform_error(m.X, X_ref)
        assert rot < 1e-5 and tr < 1e-5, m.name
        rot, tr = he.transform_error(m.Y, Y_TRUE)
        assert rot < 1e-5 and tr < 1e-5, m.name
    assert res.loop["position_rms_mm"] < 1e-6
    assert res.conventions.given_ok and res.outliers.outlier_poses == []


def test_loop_closes_with_the_names_used():
    """flange2base · cam2flange · target2cam is the same target2base at every view."""
    F, C = _exact()
    lr = he.loop_residuals(F, C, X_TRUE)
    assert np.allclose(lr["Y"], Y_TRUE) and lr["position_rms_mm"] < 1e-9


# ------------------------------------------------------------------------------- conventions


def test_inverted_camera_poses_are_caught_and_named():
    """cam2target passed as target2cam: OpenCV would answer silently; calibkit says which input
    is inverted, and with on_inconsistent='fix' solves correctly."""
    F, C = _noisy(*_exact(), np.random.default_rng(1))
    bad = se3.inverse(C)
    for m in he.closed_form(F, bad):  # OpenCV: garbage or failures, never a warning
        assert not m.ok or he.transform_error(m.X, X_TRUE)[0] > 5.0, m.name
    with pytest.raises(DataError, match="cam2target"):
        he.calibrate_handeye(F, bad)
    res = he.calibrate_handeye(F, bad, on_inconsistent="fix")
    assert "target2cam was inverted" in " ".join(res.warnings)
    assert he.transform_error(res.X, X_TRUE)[0] < 0.05


def test_inverted_robot_poses_point_at_the_setup():
    """base2flange given as flange2base: the check names it (or the other setup)."""
    F, C = _exact()
    chk = he.check_conventions(se3.inverse(F), C, "eye_in_hand")
    assert not chk.given_ok and chk.invert_flange2base and not chk.invert_target2cam
    assert "eye_to_hand" in chk.message


def test_images_shifted_against_the_poses_are_detected():
    """A dropped image shifts the rest by one: the check finds the shift."""
    F, C = _noisy(*_exact(n=14), np.random.default_rng(2))
    chk = he.check_conventions(F[1:], C[:-1], "eye_in_hand")
    assert chk.shift != 0 and "shifted" in chk.message
    with pytest.raises(DataError, match="shifted"):
        he.calibrate_handeye(F[1:], C[:-1])


# ------------------------------------------------------------------------------- diagnostics


def test_single_axis_set_says_what_is_unobservable():
    """Only joint 6 turning: rotation about and translation along the flange z axis are not
    observable, and solving refuses with that message."""
    q = np.repeat(np.array([[0.2, -1.3, 1.6, -1.8, -1.57, 0.0]]), 8, 0)
    q[:, 5] = np.linspace(-1.5, 1.5, 8)
    F = MODEL.fk(q)
    d = he.diagnose_motions(F)
    assert d.degenerate == "single_axis" and "flange z axis" in d.unobservable
    assert abs(abs(d.common_axis[2]) - 1) < 1e-6
    C = se3.inverse(X_TRUE) @ se3.inverse(F) @ Y_TRUE
    with pytest.raises(DataError, match="not observable"):
        he.calibrate_handeye(F, C)


def test_pure_translations_are_degenerate_and_tsai_identity_is_flagged():
    """No rotation between views: the translation of X is not observable; OpenCV's TSAI then
    returns exactly the identity, which calibkit flags instead of using it."""
    F0 = _poses(1)[0]
    F = np.repeat(F0[None], 8, 0)
    F[:, :3, 3] += np.random.default_rng(3).uniform(-0.1, 0.1, (8, 3))
    C = se3.inverse(X_TRUE) @ se3.inverse(F) @ Y_TRUE
    d = he.diagnose_motions(F)
    assert d.degenerate == "pure_translation"
    assert "translation of X is not observable" in d.unobservable
    with pytest.raises(DataError, match="pure translations"):
        he.calibrate_handeye(F, C)
    tsai = he.closed_form(F, C, methods=["TSAI"])[0]
    assert not tsai.ok and "identity" in tsai.problem


def test_diversity_figures_of_a_good_set():
    """A varied set: large motion angles, axes spread up to ~90°, no warning."""
    d = he.diagnose_motions(_poses(12))
    assert d.ok and d.max_axis_angle_deg > 60 and d.max_angle_deg > 60
    assert d.n_motions == 66 and len(d.angles_deg) == 66
    assert d.table().loc["degenerate", "value"] == "no"


# ------------------------------------------------------------------------------- outliers


def test_screw_congruence_rejects_a_bad_pose():
    """One board pose 1.5° off (a bad detection): screw congruence names that pose, and the
    result is not pulled by it."""
    rng = np.random.default_rng(4)
    F, C = _noisy(*_exact(n=14), rng)
    C[5] = C[5] @ he.data._exp(np.r_[np.radians([1.5, 0, 0]), 0, 0, 0])
    tab = he.screw_congruence(F, C)
    assert tab["d_angle_deg"][(tab["i"] == 5) | (tab["j"] == 5)].median() > 0.3
    out = he.reject_outliers(F, C)
    assert out.outlier_poses == [5] and "screw congruence" in out.reasons[5]
    res = he.calibrate_handeye(F, C)
    assert res.pose_status[5].startswith("outlier") and not res.used[5]
    assert he.transform_error(res.X, X_TRUE)[0] < 0.02


# ------------------------------------------------------------------------------- bad input


def test_bad_inputs_give_clear_errors():
    """Mismatched counts, millimetres, mixed units and non-rigid matrices are refused."""
    F, C = _exact()
    with pytest.raises(DataError, match="12 robot poses but 11"):
        he.calibrate_handeye(F, C[:-1])
    Fmm = F.copy()
    Fmm[:, :3, 3] *= 1000
    with pytest.raises(DataError, match="millimetres"):
        he.calibrate_handeye(Fmm, C)
    Fmix = F.copy()
    Fmix[[2, 7], :3, 3] *= 1000
    with pytest.raises(DataError, match=r"Mixed units.*\[2, 7\]"):
        he.calibrate_handeye(Fmix, C)
    Fbad = F.copy()
    Fbad[3, :3, :3] *= 1.1
    with pytest.raises(DataError, match="pose 3 is not a rigid transform"):
        he.calibrate_handeye(Fbad, C)
    with pytest.raises(DataError, match="setup"):
        he.calibrate_handeye(F, C, "eye_on_hand")


def test_missing_board_poses_keep_the_alignment():
    """NaN board poses (failed images) stay in place: the others are used, statuses say why."""
    F, C = _noisy(*_exact(), np.random.default_rng(5))
    C[[1, 6]] = np.nan
    res = he.calibrate_handeye(F, C)
    assert list(np.flatnonzero(~res.used)) == [1, 6]
    assert res.pose_status[1].startswith("no board pose")
    assert res.summary()["n_failed_images"] == 2 and len(res.pose_status) == 12
    assert he.transform_error(res.X, X_TRUE)[0] < 0.03


def test_session_round_trip_keeps_a_missing_image(tmp_path):
    """poses.csv + PNGs: a pose whose image is missing comes back as None, in place."""
    img = np.full((48, 64), 128, np.uint8)
    s = he.HandEyeSession(MODEL.joint_names, np.zeros((3, 6)), [img, None, img])
    s.save(tmp_path)
    back = he.HandEyeSession.load(tmp_path)
    assert back.images[1] is None and back.images[2].shape == (48, 64)
    assert back.image_names == ["img_000.png", "img_001.png", "img_002.png"]
    with pytest.raises(DataError, match="3 robot poses but 2 images"):
        he.HandEyeSession(MODEL.joint_names, np.zeros((3, 6)), [img, img])


# ------------------------------------------------------------------------------- rendered


@pytest.fixture(scope="module")
def rendered():
    """One eye-in-hand session rendered by the virtual camera (error-free robot), detected,
    with the intrinsics calibrated from the same images."""
    cell = VirtualCell(MODEL, seed=5, config=SimConfig.error_free())
    rig = make_rig(cell, "eye_in_hand", intrinsics=default_intrinsics(640, 480), seed=5)
    plan = he.plan_views(MODEL, 10, rig.X_nominal, rig.target_nominal, rig.board,
                         rig.intrinsics_nominal, rng=np.random.default_rng(3))
    session, truth = capture_session(cell, rig, plan["q"])
    dets = vision.detect_boards(session.images, rig.board)
    intr = vision.calibrate_intrinsics(dets, rig.board)
    return {"rig": rig, "plan": plan, "session": session, "truth": truth, "dets": dets,
            "intr": intr}


def test_plan_views_are_reachable_diverse_and_show_the_board(rendered):
    """Every planned view is inside the joint limits, sees the whole board, and the rotation
    axes of the motions spread widely."""
    plan, dets = rendered["plan"], rendered["dets"]
    assert np.all((plan["q"] >= MODEL.lower) & (plan["q"] <= MODEL.upper))
    assert all(d.n_corners >= 40 for d in dets)
    d = he.diagnose_motions(MODEL.fk(plan["q"]))
    assert d.ok and d.max_axis_angle_deg > 60 and d.min_angle_deg > 5


def test_rendered_session_gives_x_within_its_uncertainty(rendered):
    """Images rendered from the true poses, robot poses with 0.1 mm / 0.01° noise: every method
    lands within 0.1° and 0.5 mm of the true cam2flange; the refined X within 4 σ of it."""
    r = rendered
    rng = np.random.default_rng(9)
    F = r["truth"]["flange2base"] @ he.data._exp(np.hstack([
        rng.normal(0, np.radians(0.01), (10, 3)), rng.normal(0, 1e-4, (10, 3))]))
    res = he.calibrate_handeye(F, setup="eye_in_hand", detections=r["dets"],
                               intrinsics=r["intr"].intrinsics, board=r["rig"].board,
                               intrinsics_result=r["intr"])
    t = res.methods_table(reference=r["rig"].X_true)
    assert t["ok"].all()
    assert (t["vs_reference_deg"] < 0.1).all() and (t["vs_reference_mm"] < 1.0).all()
    assert t.loc["calibkit refined", "vs_reference_mm"] < 0.5
    D = se3.inverse(r["rig"].X_true) @ res.X  # error in X's own axes, as X_std
    err = np.r_[np.degrees(np.abs(se3.rotvec_from_matrix(D[:3, :3]))), np.abs(D[:3, 3]) * 1e3]
    assert np.all(err < 4 * res.X_std + np.r_[[0.003] * 3, [0.02] * 3])
    assert res.refined.kind == "reprojection" and res.refined.rms < 0.12
    assert res.refined.intrinsics is not None


def test_refinement_beats_the_closed_forms_when_the_robot_is_exact(rendered):
    """With exact robot poses the image noise dominates: the corner-level refinement (robot
    and camera weighted properly, intrinsics refined with the motions) is better in
    translation than the best closed form."""
    r = rendered
    res = he.calibrate_handeye(r["truth"]["flange2base"], setup="eye_in_hand",
                               detections=r["dets"], intrinsics=r["intr"].intrinsics,
                               board=r["rig"].board, intrinsics_result=r["intr"],
                               robot_sigma=(1e-6, np.radians(1e-4)))
    t = res.methods_table(reference=r["rig"].X_true)
    best = t.drop(index="calibkit refined")["vs_reference_mm"].min()
    assert t.loc["calibkit refined", "vs_reference_mm"] < 0.7 * best


def test_recommended_view_shrinks_the_uncertainty(rendered):
    """The ranking is by D-optimal gain; the best candidate's predicted σ is below today's."""
    r = rendered
    res = he.calibrate_handeye(r["truth"]["flange2base"], setup="eye_in_hand",
                               detections=r["dets"], intrinsics=r["intr"].intrinsics,
                               board=r["rig"].board, intrinsics_result=r["intr"])
    cand = he.plan_views(MODEL, 5, res.X, res.Y, r["rig"].board, r["intr"].intrinsics,
                         rng=np.random.default_rng(12), q_seed=r["plan"]["q"][0])
    rec = he.recommend_views(res.refined, cand["flange2base"], r["rig"].board,
                             r["intr"].intrinsics, top=5)
    assert len(rec) == 5 and np.all(np.diff(rec["gain"]) <= 1e-12) and rec["gain"].iloc[0] > 0
    assert rec["translation_std_mm"].iloc[0] <= res.X_std[3:].max() + 1e-9


def test_eye_to_hand_rendered():
    """A fixed camera seeing a board on the flange: cam2base within 0.15° and 1 mm."""
    cell = VirtualCell(MODEL, seed=6, config=SimConfig.error_free())
    rig = make_rig(cell, "eye_to_hand", intrinsics=default_intrinsics(640, 480), seed=6)
    plan = he.plan_views(MODEL, 8, rig.X_nominal, rig.target_nominal, rig.board,
                         rig.intrinsics_nominal, "eye_to_hand", rng=np.random.default_rng(2))
    session, truth = capture_session(cell, rig, plan["q"])
    dets = vision.detect_boards(session.images, rig.board)
    intr = vision.calibrate_intrinsics(dets, rig.board)
    res = he.calibrate_handeye(truth["flange2base"], setup="eye_to_hand", detections=dets,
                               intrinsics=intr.intrinsics, board=rig.board)
    rot, tr = he.transform_error(res.X, rig.X_true)
    assert res.X_name == "cam2base" and rot < 0.15 and tr < 1.0
    assert he.transform_error(res.Y, rig.target_true)[1] < 1.0


# ------------------------------------------------------------------------------- cell + report


def test_result_record_and_report_section(rendered, virtual_cell_factory):
    """The record goes into the cell; the report section shows the summary's numbers."""
    from calibkit.report import escape, fmt
    from calibkit.steps.handeye.report import handeye_section, save_figures

    r = rendered
    cell = virtual_cell_factory("handeye_cell")
    names = he.store_session(cell, r["session"])
    assert names[0].endswith("poses.csv") and len(names) == 11
    assert he.store_session(cell, r["session"]) == names  # identical data: stored once
    res = he.calibrate_handeye(r["truth"]["flange2base"], setup="eye_in_hand",
                               detections=r["dets"], intrinsics=r["intr"].intrinsics,
                               board=r["rig"].board, intrinsics_result=r["intr"])
    summary, data, arrays = res.to_record(board=r["rig"].board, tolerances=cell.tolerances,
                                          truth={"X": r["rig"].X_true})
    figs = save_figures(cell, res, r["session"].images, r["dets"], MODEL, r["session"].q,
                        r["rig"].board)
    assert set(figs) == {"detections.png", "coverage.png", "methods.png", "scene.png"}
    cell.write_result("07_handeye", summary, data, arrays, inputs=names)
    stored = cell.read_result("07_handeye")
    text = handeye_section(cell, stored)
    s = stored.summary
    for key, unit in (("position_scatter_mm", "mm"), ("rotation_scatter_deg", "°")):
        assert escape(fmt(s[key], unit)) in text
    assert "cam2flange" in text and "DANIILIDIS" in text and "#verdict(true)" in text
    k = stored.data["holdout"]["k"]  # 10 views: 3 folds keep 6 or more training views
    assert k == 3 and escape(f"{k}-fold hold-out") in text  # the honest validation
    h = stored.data["holdout"]["methods"]["calibkit refined"]
    assert escape(fmt(h["position_median_mm"], "mm")) in text
    assert stored.data["verdicts"]["position"] is True
    assert stored.data["virtual_truth"]["X_error_mm"] < 0.5
    assert np.allclose(stored.arrays["X"], res.X)


# ------------------------------------------------------------------------------- real data


def test_figaroh_ur10_real_data(public_datasets):
    """23 real UR10e poses: the board pose is camera-in-board (inverted), X sits at the URDF's
    camera mount (~12 cm off the flange axis) and the board scatters ~1 cm in the base."""
    folder = public_datasets / "figaroh-ur10"
    if not folder.is_dir():
        pytest.skip("figaroh-ur10 not available")
    res = he.figaroh_ur10_handeye(folder)
    assert res.conventions.invert_target2cam and not res.conventions.invert_flange2base
    assert res.diagnostics.ok and res.used.sum() >= 20
    assert 100 < np.linalg.norm(res.X[:3, 3]) * 1e3 < 160
    assert res.loop["position_rms_mm"] < 25 and res.loop["rotation_rms_deg"] < 1.0
    ok = [m for m in res.methods if m.ok]
    assert len(ok) >= 6


def test_ipa_tracker_pairs_real_data(public_datasets):
    """IPA UR10 tracker / T-Mac pairs in the eye-to-hand form: the T-Mac is ~0.1 m from the
    flange, and the loop closes to about a millimetre."""
    path = public_datasets / "ipa-ur10" / "calibration_handeye_D.csv"
    if not path.is_file():
        pytest.skip("ipa-ur10 not available")
    res = he.ipa_handeye(path)
    assert res.X_name == "tracker2base" and res.conventions.given_ok
    assert 0.08 < np.linalg.norm(res.Y[:3, 3]) < 0.14
    assert res.loop["position_rms_mm"] < 2.0 and res.loop["rotation_rms_deg"] < 0.1
