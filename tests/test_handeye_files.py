"""Step 07's file boundary: the readers (pose files, images, intrinsics), the input kinds, the
board from cell.yaml, the virtual operator, and real-type cells that run notebook 07 on the
recorded sample session and on the public real datasets."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import calibkit
from calibkit import inputs
from calibkit.steps import handeye as he
from calibkit.core import se3
from calibkit.cell import Cell
from calibkit.core.errors import CellError, DataError
from calibkit.io.camera import read_image, read_intrinsics, write_intrinsics
from calibkit.io.handeye import read_handeye_poses, sniff_handeye_poses, write_handeye_poses
from calibkit.core.vision import CameraIntrinsics

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "sample_data" / "07_handeye"
NB = REPO / "notebooks" / "07_handeye.ipynb"
STEP = "07_handeye"
BOARD = {"squares_x": 9, "squares_y": 7, "square_mm": 30, "marker_mm": 22,
         "dictionary": "DICT_5X5_100"}


def _poses(n=10, seed=0):
    rng = np.random.default_rng(seed)
    return se3.trans([0.5, 0.1, 0.6]) @ np.array(
        [se3.trans(rng.normal(0, 0.1, 3)) @ np.eye(4) for _ in range(n)]) @ np.array(
        [np.block([[Rotation.from_rotvec(rng.normal(0, 0.5, 3)).as_matrix(), np.zeros((3, 1))],
                   [np.zeros((1, 3)), np.ones((1, 1))]]) for _ in range(n)])


def _csv(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(f"{v:.10g}" if not isinstance(v, str)
                                                         else v for v in r) for r in rows)
                    + "\n", encoding="utf-8")
    return path


# ------------------------------------------------------------------------------- readers
def test_calibkit_csv_round_trip_quaternions(tmp_path):
    F, C = _poses(8, 1), _poses(8, 2)
    p = write_handeye_poses(tmp_path / "pairs.csv", None, flange2base=F, target2cam=C)
    got = read_handeye_poses(p)
    assert got.n == 8 and got.robot_direction == "flange2base"
    assert got.board_direction == "target2cam" and got.images is None
    np.testing.assert_allclose(got.robot, F, atol=1e-9)
    np.testing.assert_allclose(got.board, C, atol=1e-9)
    assert any("in m (detected" in n for n in got.notes)


def test_rotation_vectors_in_mm_and_degrees_are_detected_and_stated(tmp_path):
    F = _poses(6, 3)
    xyz = F[:, :3, 3] * 1e3
    rv = np.degrees(Rotation.from_matrix(F[:, :3, :3]).as_rotvec())
    rv[0] = [170.0, 0, 0]  # one large rotation makes the degrees unambiguous
    F[0, :3, :3] = Rotation.from_rotvec(np.radians(rv[0])).as_matrix()
    rows = [[f"v{i}.png", *xyz[i], *rv[i]] for i in range(6)]
    p = _csv(tmp_path / "p.csv", "image,flange_x,flange_y,flange_z,flange_rx,flange_ry,flange_rz",
             rows)
    got = read_handeye_poses(p)
    assert got.images == [f"v{i}.png" for i in range(6)] and got.robot_direction is None
    np.testing.assert_allclose(got.robot, F, atol=1e-8)
    assert any("translation in mm" in n for n in got.notes)
    assert any("in deg" in n for n in got.notes)


def test_unit_suffix_and_stated_directions(tmp_path):
    F = _poses(5, 4)
    Fi = se3.inverse(F)
    rpy = Rotation.from_matrix(Fi[:, :3, :3]).as_euler("xyz", degrees=True)
    rows = [[f"a{i}.jpg", *(Fi[i, :3, 3] * 1e3), *rpy[i]] for i in range(5)]
    hdr = ("image,base2flange_x_mm,base2flange_y_mm,base2flange_z_mm,base2flange_roll_deg,"
           "base2flange_pitch_deg,base2flange_yaw_deg")
    got = read_handeye_poses(_csv(tmp_path / "p.csv", hdr, rows))
    assert got.robot_direction == "base2flange"
    np.testing.assert_allclose(se3.inverse(got.robot), F, atol=1e-8)


def test_matrix_text_file(tmp_path):
    F, C = _poses(4, 5), _poses(4, 6)
    lines = ["# robot: base2flange, board: cam2target, mm"]
    for f, c in zip(F, C):
        for M in (f, c):
            M = M.copy()
            M[:3, 3] *= 1e3
            lines += [" ".join(f"{v:.12g}" for v in row) for row in M]
    p = tmp_path / "pairs.txt"
    p.write_text("\n".join(lines) + "\n")
    assert sniff_handeye_poses(p)
    got = read_handeye_poses(p)
    assert got.format == "matrices" and got.robot_direction == "base2flange"
    assert got.board_direction == "cam2target"
    np.testing.assert_allclose(got.robot, F, atol=1e-9)
    np.testing.assert_allclose(got.board, C, atol=1e-9)


@pytest.mark.parametrize("per_line", [16, 32, 12])
def test_matrix_text_file_one_matrix_or_one_view_per_line(tmp_path, per_line):
    """Flattened matrices (row-major): one 4×4 per line, both 4×4 of a view per line, or 3×4
    without the last row; mm detected and stated, no direction comment (found later)."""
    F, C = _poses(5, 7), _poses(5, 8)
    lines = []
    for f, c in zip(F, C):
        vals = []
        for M in (f, c):
            M = M.copy()
            M[:3, 3] *= 1e3
            vals.append(M[:3].ravel() if per_line == 12 else M.ravel())
        if per_line == 32:
            lines.append(" ".join(f"{v:.12g}" for v in np.concatenate(vals)))
        else:
            lines += [",".join(f"{v:.12g}" for v in v_) for v_ in vals]
    p = tmp_path / "pairs.txt"
    p.write_text("\n".join(lines) + "\n")
    assert sniff_handeye_poses(p)
    got = read_handeye_poses(p)
    assert got.format == "matrices" and got.n == 5 and got.robot_direction is None
    np.testing.assert_allclose(got.robot, F, atol=1e-9)
    np.testing.assert_allclose(got.board, C, atol=1e-9)
    assert any("translation in mm (detected" in n for n in got.notes)


def test_public_formats_are_read(public_datasets):
    ipa = read_handeye_poses(public_datasets / "ipa-ur10" / "calibration_handeye_D.csv")
    assert ipa.format == "ipa" and ipa.setup == "eye_to_hand" and ipa.X_name == "tracker2base"
    fig = read_handeye_poses(public_datasets / "figaroh-ur10" / "calibration.csv")
    assert fig.format == "figaroh" and fig.n == 23 and fig.q.shape == (23, 6)
    assert fig.board_direction is None


@pytest.mark.parametrize("header, rows, words", [
    ("image,flange_x,flange_y,flange_z", [[f"{c}.png", 1, 2, 3] for c in "abc"],
     "no complete rotation"),
    ("image,flange_x,flange_y,flange_z,flange_rx,flange_ry,flange_rz",
     [["a.png", 0.1, 0.2, 0.3, 0, 0, "abc"], ["b.png", 0.1, 0.2, 0.3, 0, 0, 0.1],
      ["c.png", 0.1, 0.2, 0.3, 0, 0, 0.2]], "Text 'abc'"),
    ("image,flange_x,flange_y,flange_z,flange_qx,flange_qy,flange_qz,flange_qw",
     [["a.png", 0.1, 0.2, 0.3, 0, 0, 0, 2], ["b.png", 0.1, 0.2, 0.3, 0, 0, 0, 1],
      ["c.png", 0.1, 0.2, 0.3, 0, 0, 0, 1]], "norm 2"),
    ("image,q1,q2,q3,q4,q5,q6", [["a.png", 0, 0, 0, 0, 0, "nan"]] + [["b.png"] + [0] * 6]
     + [["c.png"] + [0] * 6], "Missing or non-numeric joint"),
    ("image,q1,q2,q3,q4,q5,q6", [["a.png"] + [0] * 6] * 3, "listed twice"),
    ("pose,q1,q2,q3,q4,q5,q6", [[0] * 7] * 3, "neither an image column nor board"),
    ("image,q1,q2,q3,q4,q5,q6", [["a.png"] + [0] * 6, ["b.png"] + [0] * 6], "Only 2 views"),
    ("foo,bar", [[1, 2]] * 3, "Not a hand-eye pose file"),
])
def test_bad_pose_files_are_refused_with_the_reason(tmp_path, header, rows, words):
    p = _csv(tmp_path / "bad.csv", header, rows)
    with pytest.raises(DataError, match=words):
        read_handeye_poses(p)


def test_bad_matrix_file(tmp_path):
    p = tmp_path / "m.txt"
    p.write_text("\n".join(["1 0 0 0", "0 1 0 0", "0 0 1 0", "0 0 0 1"] * 3) + "\n")
    with pytest.raises(DataError, match="not a whole number of views"):
        read_handeye_poses(p)


def test_intrinsics_opencv_yaml_and_json(tmp_path):
    k = CameraIntrinsics.from_fov(640, 480, 60.0, dist_coeffs=(-0.1, 0.05, 1e-3, -1e-3, 0.0))
    back = read_intrinsics(write_intrinsics(tmp_path / "cam.yaml", k))
    np.testing.assert_allclose(back.camera_matrix, k.camera_matrix)
    np.testing.assert_allclose(back.dist_coeffs, k.dist_coeffs)
    assert (back.width, back.height) == (640, 480)
    j = tmp_path / "cam.json"
    j.write_text(json.dumps({"camera_matrix": {"rows": 3, "cols": 3,
                                               "data": k.camera_matrix.ravel().tolist()},
                             "distortion_coefficients": {"data": [0.1, 0, 0, 0, 0]},
                             "image_width": 640, "image_height": 480}))
    assert read_intrinsics(j).dist_coeffs[0] == pytest.approx(0.1)
    j.write_text(json.dumps({"camera_matrix": [[1, 0, 2], [0, 1, 2], [0, 0, 1]]}))
    with pytest.raises(DataError, match="No image size"):
        read_intrinsics(j)
    j.write_text(json.dumps({"dist_coeffs": [0, 0, 0, 0]}))
    with pytest.raises(DataError, match="No camera matrix"):
        read_intrinsics(j)


def test_image_reader(tmp_path):
    img = np.full((48, 64, 3), 100, np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), img)
    assert read_image(tmp_path / "a.png").shape == (48, 64)
    (tmp_path / "b.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    with pytest.raises(DataError, match="Not an image"):
        read_image(tmp_path / "b.png")


def test_import_detects_images_and_pose_file(tmp_path):
    cell = Cell.create(tmp_path / "c", robot="ur10e")
    names = [inputs.import_file(cell, STEP, p)[0] for p in
             [SAMPLE / "poses.csv", SAMPLE / "img_000.jpg"]]
    assert names == ["07_handeye/poses/poses.csv", "07_handeye/images/img_000.jpg"]
    assert inputs.missing(cell, STEP) == []


# ------------------------------------------------------------------------------- the cell
def _truth(seed=7):
    from calibkit.workflow.virtual.collect import open_plain as virtual_cell
    from calibkit.sim.camera import make_rig

    vc = Cell.create(Path(__import__("tempfile").mkdtemp()) / "v", robot="ur10e",
                     virtual_seed=seed)
    return make_rig(virtual_cell(vc), "eye_in_hand")


def _real_cell(tmp_path, robot="ur10e", board=True):
    cell = Cell.create(tmp_path / "real", robot=robot)
    if board:
        he.set_handeye(cell, he.config.board_from_config(BOARD), "eye_in_hand")
    return cell


def test_images_without_a_board_name_the_key(tmp_path):
    from calibkit.workflow.acquire import acquire

    cell = _real_cell(tmp_path, board=False)
    files = acquire(cell, STEP, files=[SAMPLE / "poses.csv", *sorted(SAMPLE.glob("*.jpg"))])
    with pytest.raises(CellError, match="handeye.board"):
        he.run_step(cell, files)


def test_sample_is_what_the_virtual_operator_writes(tmp_path):
    from calibkit.workflow.virtual.handeye import write_sample

    write_sample(tmp_path)
    for p in SAMPLE.iterdir():
        assert (tmp_path / p.name).read_bytes() == p.read_bytes(), p.name
    assert sum(p.stat().st_size for p in SAMPLE.iterdir()) < 2_000_000


def _execute(cell, tmp_path):
    from calibkit.workflow.demo import execute_notebook

    execute_notebook(NB, tmp_path / "executed" / NB.name,
                     env={"CALIBKIT_CELL": str(cell.path), "CALIBKIT_SMOKE": "1",
                          "CALIBKIT_AUTO_ACCEPT": "1", "CALIBKIT_CONFIRM": "all",
                          "CALIBKIT_OPERATOR": "test"})
    return cell.read_result(STEP)


def test_real_cell_runs_notebook_on_the_sample_session(tmp_path):
    """A real-type cell: the recorded images + robot log imported, notebook 07 headless; the
    camera mount within 1 mm / 0.1° of the truth of seed 7 (never in the files)."""
    cell = _real_cell(tmp_path)
    for p in [SAMPLE / "poses.csv", *sorted(SAMPLE.glob("*.jpg"))]:
        inputs.import_file(cell, STEP, p)
    res = _execute(cell, tmp_path)
    X = np.asarray(res.arrays["X"])
    rot, tr = he.transform_error(X, _truth().X_true)
    assert rot < 0.1 and tr < 1.0, (rot, tr)
    assert res.summary["n_poses"] == 12 and res.summary["n_used"] >= 11
    # honest validation: the 4-fold hold-out loop error, calibkit and the best closed form on
    # the same folds. The virtual UR10e has kinematic errors (~0.5 mm at the board through the
    # nominal model): the refinement estimates them from the joint readings with X and Y and
    # predicts the held-out views several times better than any closed form.
    s = res.summary
    assert s["holdout_folds"] == 4 and 0 < s["holdout_position_mm"] < 0.3
    assert 0 < s["holdout_rotation_deg"] < 0.05
    assert s["holdout_ratio_position"] < 0.5 and s["holdout_ratio_rotation"] < 1.0
    assert res.data["refine"]["robot_errors"].startswith("kinematic")
    assert set(res.data["holdout"]["methods"]) >= {"TSAI", "SHAH", "calibkit refined"}
    assert res.data["input_format"] == "calibkit"
    assert (cell.step_dir(STEP) / "board.pdf").is_file()


def test_real_cell_runs_notebook_on_ipa_tracker_pairs(tmp_path, public_datasets):
    """The IPA tracker / T-Mac pairs as the main path of a real UR10 cell: eye-to-hand, the
    T-Mac ~0.1 m from the flange, the loop closing to about a millimetre (as
    test_handeye.test_ipa_tracker_pairs_real_data)."""
    cell = Cell.create(tmp_path / "ipa", robot="ur10")
    inputs.import_file(cell, STEP, public_datasets / "ipa-ur10" / "calibration_handeye_D.csv")
    res = _execute(cell, tmp_path)
    s, d = res.summary, res.data
    assert s["setup"] == "eye_to_hand" and d["X_name"] == "tracker2base"
    assert 0.08 < np.linalg.norm(np.asarray(d["tmac2flange"]["xyz_m"])) < 0.14
    assert s["position_scatter_mm"] < 2.0 and s["rotation_scatter_deg"] < 0.1
    assert d["conventions"]["given_ok"]


def test_real_cell_figaroh_board_poses_direction_found(tmp_path, public_datasets):
    """FIGAROH UR10e: 23 board poses + joints of a real cell; the board direction is not
    stated: found (cam2target) and stated; X at the camera mount (~12 cm off the flange)."""
    from calibkit.workflow.acquire import acquire

    cell = Cell.create(tmp_path / "fig", robot="ur10e")
    files = acquire(cell, STEP, files=public_datasets / "figaroh-ur10" / "calibration.csv")
    run = he.run_step(cell, files)
    assert any("board poses are cam2target (found from the data" in s for s in run.statements)
    r = run.result
    assert r.diagnostics.ok and r.used.sum() >= 20
    assert 100 < np.linalg.norm(r.X[:3, 3]) * 1e3 < 160
    assert r.loop["position_rms_mm"] < 25 and r.loop["rotation_rms_deg"] < 1.0


def test_pose_pairs_in_other_directions_and_units(tmp_path):
    """Pose pairs from other vision software (mm, deg rotation vectors, base2flange and
    cam2target, neither stated): both directions found, X recovered."""
    model = calibkit.load_model("ur10e")
    rng = np.random.default_rng(3)
    X = se3.trans([0.0, 0.08, 0.04]) @ se3.rot_x(np.radians(10.0))
    Y = se3.trans([0.8, 0.1, 0.0]) @ se3.rot_x(np.pi)
    q0 = np.array([0.0, -1.6, 1.6, -1.6, -1.6, 0.0])
    q = q0 + rng.normal(0, np.radians(15), (12, 6)) * [0.3, 0.3, 0.3, 1, 1, 1]
    F = model.fk(q)
    C = se3.inverse(F @ X) @ Y                     # target2cam
    Fi, Ci = se3.inverse(F), se3.inverse(C)        # what the other software exported
    rv = lambda T: np.degrees(Rotation.from_matrix(T[:, :3, :3]).as_rotvec())  # noqa: E731
    rf, rc = rv(Fi), rv(Ci)
    rows = [[*(Fi[i, :3, 3] * 1e3), *rf[i], *(Ci[i, :3, 3] * 1e3), *rc[i]] for i in range(12)]
    hdr = ",".join([f"flange_{a}" for a in ("x", "y", "z", "rx", "ry", "rz")]
                   + [f"board_{a}" for a in ("x", "y", "z", "rx", "ry", "rz")])
    p = _csv(tmp_path / "pairs.csv", hdr, rows)
    cell = Cell.create(tmp_path / "c", robot="ur10e")
    from calibkit.workflow.acquire import acquire

    run = he.run_step(cell, acquire(cell, STEP, files=p))
    text = run.text()
    assert "robot poses are base2flange (found" in text
    assert "board poses are cam2target (found" in text
    rot, tr = he.transform_error(run.result.X, X)
    assert rot < 1e-3 and tr < 1e-2


def test_step_never_imports_the_simulator():
    import ast

    for f in (REPO / "calibkit" / "handeye").glob("*.py"):
        tree = ast.parse(f.read_text())
        mods = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)] + [
            a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        assert not [m for m in mods if m and m.startswith("calibkit.sim")], f.name
    sim = (REPO / "calibkit" / "sim" / "camera.py").read_text()
    assert "calibkit.steps.handeye" not in sim
