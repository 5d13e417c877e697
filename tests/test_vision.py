"""Vision: ChArUco board, the virtual camera's images, detection, intrinsics and board poses."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.sim.camera import RenderConfig, VirtualCamera, _look_at, default_intrinsics
from calibkit.sim.sensors import Camera
from calibkit.core.vision import (BoardDetection, CameraIntrinsics, CharucoBoardSpec, board_poses,
                             calibrate_intrinsics, detect_board, detect_boards, detection_table,
                             image_coverage, project_points)

BOARD = CharucoBoardSpec(9, 7, 0.030, 0.022, "DICT_5X5_100")
INTR = default_intrinsics(640, 480)


def _camera(board=BOARD, intr=INTR, seed=0, **render):
    state = {"T": np.eye(4)}
    cam = VirtualCamera(intr, board, lambda: state["T"], np.random.default_rng(seed),
                        RenderConfig(**render) if render else None)
    return cam, state


def _view(rng, board=BOARD, distance=(0.38, 0.55), tilt=(5, 40)):
    """A random target2cam looking at the board from its printed side."""
    d = rng.uniform(*distance)
    th, ph = np.radians(rng.uniform(*tilt)), rng.uniform(0, 2 * np.pi)
    eye = board.center + d * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph),
                                       -np.cos(th)])
    aim = board.center + np.r_[rng.uniform(-0.03, 0.03, 2), 0.0]
    c2t = _look_at(eye, aim, [0.0, -1.0, 0.0]) @ se3.rot_z(rng.uniform(-0.6, 0.6))
    return se3.inverse(c2t)


@pytest.fixture(scope="module")
def views():
    """Ten rendered views with their true poses (shared: rendering takes a moment)."""
    cam, state = _camera()
    rng = np.random.default_rng(4)
    out = []
    for _ in range(10):
        state["T"] = _view(rng)
        out.append((cam.capture(), cam.last_target2cam))
    return out


def _true_pixels(det, T, intr=INTR):
    pc = det.object_points @ T[:3, :3].T + T[:3, 3]
    return project_points(pc, intr.camera_matrix, intr.dist_coeffs)


# ------------------------------------------------------------------------------- board


def test_board_geometry_matches_opencv():
    """Corner ids index the board's chessboard corners; the board frame is OpenCV's."""
    assert BOARD.n_corners == 48 and BOARD.n_markers == 31
    c = BOARD.corners
    assert c.shape == (48, 3)
    assert np.allclose(c[0], [0.03, 0.03, 0.0]) and np.allclose(c[-1], [0.24, 0.18, 0.0])
    assert np.allclose(BOARD.size, (0.27, 0.21)) and np.allclose(BOARD.center, [0.135, 0.105, 0])


@pytest.mark.parametrize("kwargs, words", [
    ({"square_length": 30.0, "marker_length": 22.0}, "millimetres"),
    ({"square_length": 0.03, "marker_length": 0.03}, "not smaller"),
    ({"dictionary": "DICT_5X5_99"}, "Unknown ArUco dictionary"),
    ({"squares_x": 20, "squares_y": 20, "dictionary": "DICT_4X4_50"}, "markers"),
    ({"squares_x": 2}, "at least 3"),
])
def test_bad_board_specs_are_refused(kwargs, words):
    """A board spec in mm, with markers as large as squares, or a too small dictionary fails."""
    base = dict(squares_x=9, squares_y=7, square_length=0.03, marker_length=0.022)
    base.update(kwargs)
    with pytest.raises(DataError, match=words):
        CharucoBoardSpec(**base)


def test_printable_board_has_the_physical_size(tmp_path):
    """The PNG records its dpi and the PDF page is the board plus margins, at 100 % scale."""
    from PIL import Image
    import pypdf

    png = BOARD.save_printable(tmp_path / "board.png", dpi=200, margin_mm=10)
    with Image.open(png) as im:
        assert round(im.info["dpi"][0]) == 200
        assert im.size[0] == pytest.approx((0.27 + 0.02) / 0.0254 * 200, abs=2)
    pdf = BOARD.save_printable(tmp_path / "board.pdf", margin_mm=10)
    box = pypdf.PdfReader(pdf).pages[0].mediabox
    assert float(box.width) / 72 * 25.4 == pytest.approx(290.0, abs=0.5)
    assert float(box.height) / 72 * 25.4 == pytest.approx(230.0, abs=0.5)
    assert CharucoBoardSpec.from_dict(BOARD.to_dict()) == BOARD


# ------------------------------------------------------------------------------- rendering


def test_project_points_is_opencvs_model():
    """The vectorised projection equals cv2.projectPoints, distortion included."""
    rng = np.random.default_rng(1)
    p = rng.uniform([-0.2, -0.15, 0.3], [0.2, 0.15, 0.8], (50, 3))
    ref, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), INTR.camera_matrix, INTR.dist_coeffs)
    assert np.allclose(project_points(p, INTR.camera_matrix, INTR.dist_coeffs),
                       ref.reshape(-1, 2), atol=1e-9)


def test_virtual_camera_is_a_camera_and_renders_uint8():
    """VirtualCamera implements the sensors.Camera protocol and returns a camera image."""
    cam, state = _camera()
    state["T"] = _view(np.random.default_rng(0))
    img = cam.capture()
    assert isinstance(cam, Camera)
    assert img.dtype == np.uint8 and img.shape == (480, 640)
    assert 0 <= img.min() < 40 and 150 < img.max() <= 255


def test_detected_corners_land_on_the_true_projection(views):
    """Rendered and detected like a real image, the corners sit on the truth to < 0.12 px RMS
    without a bias (the renderer's texture mapping and distortion are right)."""
    errs = []
    for img, T in views:
        det = detect_board(img, BOARD)
        assert det.status in ("ok", "partial") and det.n_corners >= 40
        errs.append(det.image_points - _true_pixels(det, T))
    e = np.vstack(errs)
    assert np.sqrt(np.mean(np.sum(e ** 2, axis=1))) < 0.12
    assert np.all(np.abs(e.mean(axis=0)) < 0.03)


def test_exposure_and_blur_change_the_image():
    """Overexposure saturates the paper; blur lowers the contrast; noise differs per frame."""
    T = _view(np.random.default_rng(2))
    base, _ = _camera(seed=1)
    bright, _ = _camera(seed=1, exposure=2.0)
    blurred, _ = _camera(seed=1, blur_sigma_px=2.5)
    a, b, c = base.render(T), bright.render(T), blurred.render(T)
    assert (b == 255).mean() > 0.05 and (a == 255).mean() < 0.001
    assert np.std(np.diff(c.astype(float), axis=1)) < 0.7 * np.std(np.diff(a.astype(float), axis=1))
    assert not np.array_equal(a, base.render(T))


# ------------------------------------------------------------------------------- detection


def test_failures_are_reported_and_kept_aligned():
    """No board, board seen from behind, a missing frame: failed with a reason, in place."""
    cam, state = _camera()
    blank = np.full((480, 640), 90, np.uint8)
    T = _view(np.random.default_rng(3))
    behind = T @ se3.trans(BOARD.center) @ se3.rot_x(np.pi) @ se3.trans(-BOARD.center)
    dets = detect_boards([cam.render(T), blank, None, cam.render(behind)], BOARD)
    assert [d.index for d in dets] == [0, 1, 2, 3]
    assert [d.status for d in dets][1:] == ["failed"] * 3
    assert "no marker" in dets[1].reason and "no image" in dets[2].reason
    table = detection_table(dets, BOARD)
    assert list(table.index) == [0, 1, 2, 3] and table.loc[0, "fraction"] > 0.8


def test_board_partly_out_of_view_is_partial():
    """A board shifted half out of the image: a partial detection that says so."""
    cam, state = _camera()
    T = _view(np.random.default_rng(5), tilt=(0, 5))
    T[0, 3] += 0.17  # push the board towards the right edge
    det = detect_board(cam.render(T), BOARD)
    assert det.status == "partial"
    assert "out of view" in det.reason and 6 <= det.n_corners < 48


def test_wrong_dictionary_is_named():
    """Markers of another dictionary: the detection and the calibration say which one."""
    printed = CharucoBoardSpec(9, 7, 0.030, 0.022, "DICT_4X4_50")
    cam, _ = _camera(board=printed)
    rng = np.random.default_rng(6)
    imgs = [cam.render(_view(rng)) for _ in range(4)]
    dets = detect_boards(imgs, BOARD)
    assert all(d.status == "failed" and "DICT_4X4" in d.reason for d in dets)
    with pytest.raises(DataError, match="DICT_4X4"):
        calibrate_intrinsics(dets, BOARD)


def test_gray_conversion_accepts_bgr_and_rejects_garbage(views):
    """A BGR image is detected like the grey one; a non-image array is a DataError."""
    img, _ = views[0]
    g = detect_board(img, BOARD)
    c = detect_board(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), BOARD)
    assert np.allclose(g.image_points, c.image_points)
    with pytest.raises(DataError, match="Not an image"):
        detect_board(np.zeros(5), BOARD)


# ------------------------------------------------------------------------------- intrinsics


def test_intrinsics_recover_the_true_lens(views):
    """calibrateCamera on the rendered views finds the true focal length, principal point and
    distortion within a few σ; per-view RMS aligned with the images (NaN for a failed one)."""
    dets = detect_boards([v[0] for v in views] + [None], BOARD)
    res = calibrate_intrinsics(dets, BOARD)
    k = res.intrinsics
    assert res.rms_px < 0.1
    for name, est, true in (("fx", k.fx, INTR.fx), ("fy", k.fy, INTR.fy),
                            ("cx", k.cx, INTR.cx), ("cy", k.cy, INTR.cy)):
        assert abs(est - true) < max(4 * res.std[name], 0.3), name
    for j, name in enumerate(("k1", "k2", "p1", "p2")):
        assert abs(k.dist_coeffs[j] - INTR.dist_coeffs[j]) < max(4 * res.std[name], 2e-3), name
    assert len(res.per_view_rms_px) == 11 and np.isnan(res.per_view_rms_px[-1])
    assert not res.used[-1] and res.used[:-1].all()
    assert res.hurting == []
    assert 0 < res.coverage["grid_fraction"] <= 1 and res.table().shape[0] == 11


def test_a_corrupted_view_is_named_as_hurting(views):
    """One view with its corners displaced by a bad detection is the view that hurts."""
    dets = detect_boards([v[0] for v in views], BOARD)
    bad = dets[3]
    rng = np.random.default_rng(0)
    dets[3] = BoardDetection(bad.index, bad.image_size, bad.ids,
                             bad.image_points + rng.normal(0, 1.0, bad.image_points.shape),
                             bad.object_points, bad.n_markers, bad.status, bad.reason)
    res = calibrate_intrinsics(dets, BOARD)
    assert [h["index"] for h in res.hurting] == [3]
    assert res.loo_rms_px[3] < res.rms_px


def test_too_few_views_is_a_clear_error(views):
    """Fewer usable views than needed, or none: a DataError saying so and listing failures."""
    blank = np.full((480, 640), 90, np.uint8)
    with pytest.raises(DataError, match="No image shows the board"):
        calibrate_intrinsics(detect_boards([blank] * 5, BOARD), BOARD)
    with pytest.raises(DataError, match=r"Only 2 of 5 images .*#2: no marker"):
        calibrate_intrinsics(detect_boards([views[0][0], views[1][0]] + [blank] * 3, BOARD),
                             BOARD)


def test_coverage_counts_corners_per_cell():
    """Corners only in the top-left quarter: a quarter of the grid, the rest named empty."""
    pts = np.array([[10.0, 10.0], [150.0, 100.0], [300.0, 200.0]])
    det = BoardDetection(0, (640, 480), np.arange(3), pts, np.zeros((3, 3)), 3, "ok", "")
    cov = image_coverage([det], (640, 480), grid=(2, 2))
    assert cov["grid_fraction"] == 0.25 and cov["counts"][0, 0] == 3
    assert "bottom-right" in cov["empty_regions"] and "top-left" not in cov["empty_regions"]


# ------------------------------------------------------------------------------- poses


def test_board_poses_match_the_truth(views):
    """solvePnP with the true intrinsics: 0.1° and 0.3 mm of the true pose, NaN for failures."""
    dets = detect_boards([v[0] for v in views] + [None], BOARD)
    bp = board_poses(dets, INTR)
    assert bp.valid[:-1].all() and not bp.valid[-1] and np.isnan(bp.target2cam[-1]).all()
    for i, (_, T) in enumerate(views):
        E = bp.target2cam[i] @ se3.inverse(T)
        ang = np.degrees(np.linalg.norm(se3.rotvec_from_matrix(E[:3, :3])))
        d = np.linalg.norm(bp.target2cam[i][:3, :3] @ BOARD.center + bp.target2cam[i][:3, 3]
                           - (T[:3, :3] @ BOARD.center + T[:3, 3]))
        assert ang < 0.1 and d < 0.3e-3
    assert np.all(bp.rms_px[:-1] < 0.15)
    assert list(bp.table().columns[:3]) == ["status", "n_corners", "rms_px"]


def test_intrinsics_round_trip_and_validation():
    """to_dict / from_dict round trip; more than five distortion coefficients are refused."""
    k = CameraIntrinsics.from_dict(INTR.to_dict())
    assert np.allclose(k.camera_matrix, INTR.camera_matrix) and k.image_size == (640, 480)
    with pytest.raises(DataError, match="five"):
        CameraIntrinsics(640, 480, np.eye(3), np.zeros(8))
