"""Camera side of the hand-eye step: ChArUco board, detection, intrinsics and board poses.

Everything here works on images exactly as a camera delivers them (uint8, grey or BGR), with
OpenCV 5's ChArUco pipeline: :class:`cv2.aruco.CharucoDetector` finds the markers and
interpolates the chessboard corners, ``board.matchImagePoints`` pairs them with the board's
3-D corners, ``cv2.calibrateCameraExtended`` estimates the intrinsics and ``cv2.solvePnP``
(IPPE, then Levenberg-Marquardt refinement) the board pose per image. (OpenCV 5 removed
``estimatePoseCharucoBoard`` and ``calibrateCameraCharuco``.)

Frames and units
----------------
- ``target`` is the board frame of OpenCV's ChArUco board: origin at the board's outer
  top-left corner (as printed, markers upright), x along the squares to the right, y down the
  page, z into the board. Board points are in m.
- ``cam`` is the camera's optical frame (OpenCV): x right, y down, z along the optical axis.
- ``target2cam`` maps target coordinates to camera coordinates (what solvePnP returns).
- Pixels: OpenCV convention, the centre of the top-left pixel is (0, 0).

Alignment
---------
Every function that takes a sequence of images returns one entry per image, in order, with
a status (``"ok"``, ``"partial"``, ``"failed"``) and a reason, and arrays use NaN for images
that gave nothing: image *i* always belongs to robot pose *i*, also when detection fails.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from calibkit.core.errors import DataError

__all__ = [
    "DICTIONARIES",
    "CharucoBoardSpec",
    "CameraIntrinsics",
    "BoardDetection",
    "BoardPoses",
    "IntrinsicsResult",
    "detect_board",
    "detect_boards",
    "detection_table",
    "calibrate_intrinsics",
    "board_poses",
    "image_coverage",
    "draw_detection",
    "project_points",
]

#: Predefined ArUco dictionaries by name (``"DICT_5X5_100"`` ...).
DICTIONARIES = {name: getattr(cv2.aruco, name) for name in dir(cv2.aruco)
                if name.startswith("DICT_") and name == name.upper()}

# Dictionaries tried when no marker of the board's own dictionary is found, to tell the user
# that the board spec names the wrong one.
_PROBE_DICTIONARIES = ("DICT_4X4_1000", "DICT_5X5_1000", "DICT_6X6_1000", "DICT_7X7_1000",
                       "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_36H11", "DICT_APRILTAG_16H5")


# --------------------------------------------------------------------------- board


@dataclass(frozen=True)
class CharucoBoardSpec:
    """A ChArUco board: a chessboard with ArUco markers in its white squares.

    Parameters
    ----------
    squares_x, squares_y : int
        Number of squares along x (columns) and y (rows).
    square_length : float
        Side of a chessboard square, m (as printed: measure it).
    marker_length : float
        Side of a marker, m (smaller than the square).
    dictionary : str
        ArUco dictionary name, one of :data:`DICTIONARIES` (``"DICT_5X5_100"``).
    legacy_pattern : bool
        OpenCV < 4.6 layout (the first square is white when ``squares_y`` is even).

    Examples
    --------
    >>> board = CharucoBoardSpec(9, 7, 0.030, 0.022)
    >>> board.n_corners
    48
    """

    squares_x: int = 9
    squares_y: int = 7
    square_length: float = 0.030
    marker_length: float = 0.022
    dictionary: str = "DICT_5X5_100"
    legacy_pattern: bool = False

    def __post_init__(self):
        where = "CharucoBoardSpec"
        if int(self.squares_x) < 3 or int(self.squares_y) < 3:
            raise DataError(f"A ChArUco board needs at least 3 x 3 squares, got "
                            f"{self.squares_x} x {self.squares_y}.", where=where,
                            fix="count the squares of the printed board.")
        for name in ("square_length", "marker_length"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise DataError(f"{name} must be a positive length in m, got {v!r}.", where=where,
                                fix="give the length in metres (> 0).")
            if v > 1.0:
                raise DataError(f"{name} = {v} m is larger than 1 m: millimetres given where "
                                "metres are expected?", where=where,
                                fix=f"give {name} in metres (e.g. 0.03 for 30 mm).")
        if self.marker_length >= self.square_length:
            raise DataError(f"marker_length {self.marker_length} m is not smaller than "
                            f"square_length {self.square_length} m.", where=where,
                            fix="the marker sits inside a white square: check the two values.")
        if self.dictionary not in DICTIONARIES:
            close = [d for d in DICTIONARIES if self.dictionary.upper().replace("DICT_", "")
                     in d]
            raise DataError(f"Unknown ArUco dictionary {self.dictionary!r}.", where=where,
                            fix=f"use one of {close or sorted(DICTIONARIES)[:8]} ...")
        n_markers = (self.squares_x * self.squares_y) // 2
        size = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary]).bytesList.shape[0]
        if n_markers > size:
            raise DataError(f"The board needs {n_markers} markers but {self.dictionary} has "
                            f"only {size}.", where=where, fix="use a larger dictionary.")

    # -- OpenCV objects
    @functools.cached_property
    def cv_board(self) -> cv2.aruco.CharucoBoard:
        """The :class:`cv2.aruco.CharucoBoard`."""
        d = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary])
        b = cv2.aruco.CharucoBoard((int(self.squares_x), int(self.squares_y)),
                                   float(self.square_length), float(self.marker_length), d)
        b.setLegacyPattern(bool(self.legacy_pattern))
        return b

    @property
    def n_corners(self) -> int:
        """Number of inner chessboard corners (the ChArUco corners)."""
        return (int(self.squares_x) - 1) * (int(self.squares_y) - 1)

    @property
    def n_markers(self) -> int:
        return len(self.cv_board.getIds())

    @property
    def size(self) -> tuple[float, float]:
        """(width, height) of the squared area, m."""
        return self.squares_x * self.square_length, self.squares_y * self.square_length

    @property
    def corners(self) -> np.ndarray:
        """(n_corners, 3) ChArUco corner positions in the target frame, m (index = corner id)."""
        return np.asarray(self.cv_board.getChessboardCorners(), dtype=float).reshape(-1, 3)

    @property
    def center(self) -> np.ndarray:
        """(3,) centre of the board in the target frame, m."""
        w, h = self.size
        return np.array([w / 2, h / 2, 0.0])

    # -- printing
    def image(self, px_per_m: float = 10_000.0, margin: float = 0.0) -> np.ndarray:
        """The board as an image (white 255 / black 0), one pixel = ``1 / px_per_m`` m.

        Parameters
        ----------
        px_per_m : float
            Resolution, pixels per metre (10 000: 0.1 mm per pixel).
        margin : float
            White margin around the squares, m.

        Returns
        -------
        (H, W) uint8 array
            Pixel (u, v) covers target x in [(u - m) / px_per_m, (u + 1 - m) / px_per_m), with
            ``m = margin * px_per_m``, likewise v and y.
        """
        w, h = self.size
        wp, hp = int(round(w * px_per_m)), int(round(h * px_per_m))
        img = self.cv_board.generateImage((wp, hp), marginSize=0, borderBits=1)
        m = int(round(margin * px_per_m))
        if m > 0:
            img = cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
        return img

    def save_printable(self, path, dpi: int = 300, margin_mm: float = 10.0) -> Path:
        """Write the board for printing at 100 % scale.

        Parameters
        ----------
        path : str or Path
            ``.png`` (with the dpi recorded, so that a print dialog at 100 % gives the right
            size) or ``.pdf`` (exact physical page size).
        dpi : int
            Dots per inch of the PNG.
        margin_mm : float
            White margin, mm.

        Returns
        -------
        Path
            The file written. Measure a printed square and put the measured value in
            ``square_length`` (printers scale by a fraction of a percent).
        """
        path = Path(path)
        px_per_m = dpi / 0.0254
        img = self.image(px_per_m, margin_mm * 1e-3)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix.lower() == ".pdf":
            from matplotlib.figure import Figure

            hp, wp = img.shape
            fig = Figure(figsize=(wp / px_per_m / 0.0254, hp / px_per_m / 0.0254))
            ax = fig.add_axes((0, 0, 1, 1))
            ax.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
            ax.set_axis_off()
            fig.text(0.01, 0.003, self.describe(), fontsize=5, color="0.4")
            fig.savefig(path)
        else:
            from PIL import Image

            Image.fromarray(img).save(path, dpi=(dpi, dpi))
        return path

    def describe(self) -> str:
        """One line for reports and print-outs."""
        return (f"ChArUco {self.squares_x}x{self.squares_y}, square "
                f"{self.square_length * 1e3:g} mm, marker {self.marker_length * 1e3:g} mm, "
                f"{self.dictionary}")

    def to_dict(self) -> dict:
        return {"squares_x": int(self.squares_x), "squares_y": int(self.squares_y),
                "square_length": float(self.square_length),
                "marker_length": float(self.marker_length), "dictionary": self.dictionary,
                "legacy_pattern": bool(self.legacy_pattern)}

    @classmethod
    def from_dict(cls, d: dict) -> "CharucoBoardSpec":
        try:
            return cls(**{k: d[k] for k in ("squares_x", "squares_y", "square_length",
                                             "marker_length", "dictionary")},
                       legacy_pattern=bool(d.get("legacy_pattern", False)))
        except (KeyError, TypeError) as e:
            raise DataError(f"Board description is incomplete ({e}).", where="board",
                            fix="give squares_x, squares_y, square_length, marker_length, "
                                "dictionary.") from None


# --------------------------------------------------------------------------- intrinsics


@dataclass
class CameraIntrinsics:
    """Pinhole camera with OpenCV's radial-tangential distortion.

    Attributes
    ----------
    width, height : int
        Image size, px.
    camera_matrix : (3, 3) array
        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, px.
    dist_coeffs : (5,) array
        ``k1, k2, p1, p2, k3`` (OpenCV order).
    """

    width: int
    height: int
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self):
        self.width, self.height = int(self.width), int(self.height)
        self.camera_matrix = np.asarray(self.camera_matrix, dtype=float).reshape(3, 3)
        d = np.zeros(5)
        dc = np.asarray(self.dist_coeffs, dtype=float).ravel()
        if dc.size > 5:
            raise DataError(f"{dc.size} distortion coefficients; calibkit uses the five of "
                            "OpenCV's standard model (k1, k2, p1, p2, k3).",
                            where="CameraIntrinsics",
                            fix=("give the five coefficients k1, k2, p1, p2, k3 (zeros for the "
                                 "unused ones)."))
        d[:dc.size] = dc
        self.dist_coeffs = d
        if self.width <= 0 or self.height <= 0 or not np.all(np.isfinite(self.camera_matrix)):
            raise DataError("Camera size must be positive and the camera matrix finite.",
                            where="CameraIntrinsics",
                            fix=("give the image size in pixels (> 0) and a finite 3x3 camera "
                                 "matrix."))

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, dist_coeffs=(0, 0, 0, 0, 0),
                 principal_offset=(0.0, 0.0)) -> "CameraIntrinsics":
        """Square pixels, a horizontal field of view (deg), centre plus ``principal_offset`` px."""
        f = width / 2 / np.tan(np.radians(hfov_deg) / 2)
        K = np.array([[f, 0, (width - 1) / 2 + principal_offset[0]],
                      [0, f, (height - 1) / 2 + principal_offset[1]], [0, 0, 1.0]])
        return cls(width, height, K, np.asarray(dist_coeffs, dtype=float))

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.camera_matrix[1, 1])

    @property
    def cx(self) -> float:
        return float(self.camera_matrix[0, 2])

    @property
    def cy(self) -> float:
        return float(self.camera_matrix[1, 2])

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) px, OpenCV's ``imageSize``."""
        return self.width, self.height

    def project(self, points_cam) -> np.ndarray:
        """Pixels of points given in the camera frame (m); see :func:`project_points`."""
        return project_points(points_cam, self.camera_matrix, self.dist_coeffs)

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height,
                "camera_matrix": self.camera_matrix.tolist(),
                "dist_coeffs": self.dist_coeffs.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "CameraIntrinsics":
        return cls(d["width"], d["height"], np.asarray(d["camera_matrix"]),
                   np.asarray(d["dist_coeffs"]))


def project_points(points_cam, camera_matrix, dist_coeffs) -> np.ndarray:
    """Project camera-frame points with OpenCV's distortion model (vectorised numpy).

    Same formula as ``cv2.projectPoints`` (k1, k2, p1, p2, k3), usable inside a least-squares
    residual on any leading shape.

    Parameters
    ----------
    points_cam : (..., 3) array
        Points in the camera frame, m (z > 0 in front of the camera).
    camera_matrix : (3, 3) array
    dist_coeffs : (5,) array

    Returns
    -------
    (..., 2) array
        Pixel coordinates.
    """
    p = np.asarray(points_cam, dtype=float)
    K = np.asarray(camera_matrix, dtype=float)
    k1, k2, p1, p2, k3 = np.asarray(dist_coeffs, dtype=float)[:5]
    x = p[..., 0] / p[..., 2]
    y = p[..., 1] / p[..., 2]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
    v = K[1, 1] * yd + K[1, 2]
    return np.stack([u, v], axis=-1)


# --------------------------------------------------------------------------- detection


@dataclass
class BoardDetection:
    """ChArUco corners found in one image.

    Attributes
    ----------
    index : int
        Position of the image in its sequence (= robot pose index).
    image_size : (int, int)
        (width, height) px.
    ids : (K,) int array
        ChArUco corner ids (rows of :attr:`CharucoBoardSpec.corners`).
    image_points : (K, 2) array
        Sub-pixel corner positions, px.
    object_points : (K, 3) array
        The same corners in the target frame, m.
    n_markers : int
        Markers of the board found.
    status : {"ok", "partial", "failed"}
        ``partial``: fewer corners than the board has (part of it out of view or occluded).
    reason : str
        Human-readable explanation (why it failed, what is partial).
    """

    index: int
    image_size: tuple
    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    n_markers: int
    status: str
    reason: str

    @property
    def n_corners(self) -> int:
        return int(len(self.ids))

    @property
    def usable(self) -> bool:
        """Enough corners for a pose / calibration (status ok or partial)."""
        return self.status != "failed"


def _gray(image, where: str) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if img.ndim != 2 or img.size == 0:
        raise DataError(f"Not an image: array of shape {np.asarray(image).shape}.", where=where,
                        fix="pass a (H, W) grey or (H, W, 3) BGR uint8 image.")
    if img.dtype != np.uint8:
        if img.dtype == np.uint16:
            img = (img >> 8).astype(np.uint8)
        elif np.issubdtype(img.dtype, np.floating) and np.nanmax(img) <= 1.0:
            img = np.clip(np.nan_to_num(img) * 255.0, 0, 255).astype(np.uint8)
        else:
            img = np.clip(img, 0, 255).astype(np.uint8)
    return img


@functools.lru_cache(maxsize=16)
def _detector(board: CharucoBoardSpec) -> cv2.aruco.CharucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    cp = cv2.aruco.CharucoParameters()
    cp.tryRefineMarkers = True
    return cv2.aruco.CharucoDetector(board.cv_board, cp, params)


def _probe_other_dictionaries(gray: np.ndarray, board: CharucoBoardSpec) -> str | None:
    for name in _PROBE_DICTIONARIES:
        if name == board.dictionary:
            continue
        det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(DICTIONARIES[name]))
        _, ids, _ = det.detectMarkers(gray)
        if ids is not None and len(ids) >= 3:
            return name
    return None


def detect_board(image, board: CharucoBoardSpec, index: int = 0, min_corners: int = 6,
                 diagnose: bool = True) -> BoardDetection:
    """Detect the ChArUco corners of ``board`` in one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array
        As the camera delivers it (uint8; uint16 and float in [0, 1] are converted).
    board : CharucoBoardSpec
    index : int
        Position of the image in its sequence (kept in the result for alignment).
    min_corners : int
        Fewer corners than this make the detection ``failed`` (a pose needs >= 4 non-collinear
        corners; 6 keeps it stable).
    diagnose : bool
        When nothing is found, try other ArUco dictionaries to tell a wrong dictionary apart
        from "no board in view".

    Returns
    -------
    BoardDetection
    """
    gray = _gray(image, f"image {index}")
    h, w = gray.shape
    corners, ids, mcorners, mids = _detector(board).detectBoard(gray)
    n_markers = 0 if mids is None else len(mids)
    empty = BoardDetection(index, (w, h), np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 3)),
                           n_markers, "failed", "")
    if n_markers == 0:
        reason = "no marker of the board found (board not in view, too dark, blurred?)"
        if diagnose:
            other = _probe_other_dictionaries(gray, board)
            if other:
                reason = (f"markers of {other} found but none of {board.dictionary}: the board "
                          "spec names the wrong dictionary")
        empty.reason = reason
        return empty
    if ids is None or len(ids) == 0:
        empty.reason = f"{n_markers} markers found but no chessboard corner could be interpolated"
        return empty
    obj, img = board.cv_board.matchImagePoints(corners, ids)
    ids = np.asarray(ids, dtype=int).ravel()
    img = np.asarray(img, dtype=float).reshape(-1, 2)
    obj = np.asarray(obj, dtype=float).reshape(-1, 3)
    order = np.argsort(ids)
    ids, img, obj = ids[order], img[order], obj[order]
    n = len(ids)
    if n < min_corners:
        return BoardDetection(index, (w, h), ids, img, obj, n_markers, "failed",
                              f"only {n} corners (< {min_corners}); the board is mostly out "
                              "of view or too small in the image")
    if board.cv_board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        return BoardDetection(index, (w, h), ids, img, obj, n_markers, "failed",
                              f"the {n} corners found are collinear (no pose from a line)")
    if n < board.n_corners:
        # where the missing corners would be: the board plane's homography from the found ones
        missing = np.setdiff1d(np.arange(board.n_corners), ids)
        Hm, _ = cv2.findHomography(obj[:, :2], img, 0)
        out_of_view = 0
        if Hm is not None:
            p = cv2.perspectiveTransform(board.corners[missing, None, :2], Hm).reshape(-1, 2)
            edge = 0.02 * max(w, h)
            out_of_view = int(np.sum((p[:, 0] < edge) | (p[:, 0] > w - 1 - edge)
                                     | (p[:, 1] < edge) | (p[:, 1] > h - 1 - edge)))
        why = (f"board partly out of view ({out_of_view} corners outside the image)"
               if out_of_view else "part of the board occluded or not detected")
        return BoardDetection(index, (w, h), ids, img, obj, n_markers, "partial",
                              f"{n}/{board.n_corners} corners: {why}")
    return BoardDetection(index, (w, h), ids, img, obj, n_markers, "ok",
                          f"{n}/{board.n_corners} corners")


def detect_boards(images: Sequence, board: CharucoBoardSpec, min_corners: int = 6,
                  diagnose: bool = True) -> list[BoardDetection]:
    """:func:`detect_board` on every image; one detection per image, in order.

    An entry of ``images`` that is None (a frame the camera did not deliver) gives a failed
    detection, so that the list stays aligned with the robot poses.
    """
    out = []
    for i, im in enumerate(images):
        if im is None:
            out.append(BoardDetection(i, (0, 0), np.zeros(0, int), np.zeros((0, 2)),
                                      np.zeros((0, 3)), 0, "failed", "no image for this pose"))
        else:
            out.append(detect_board(im, board, i, min_corners, diagnose))
    return out


def detection_table(detections: Sequence[BoardDetection], board: CharucoBoardSpec | None = None):
    """One row per image: ``image``, ``status``, ``n_corners``, ``fraction``, ``n_markers``,
    ``reason`` (pandas DataFrame indexed by image)."""
    import pandas as pd

    total = board.n_corners if board is not None else None
    rows = [{"image": d.index, "status": d.status, "n_corners": d.n_corners,
             "fraction": (d.n_corners / total) if total else np.nan, "n_markers": d.n_markers,
             "reason": d.reason} for d in detections]
    return pd.DataFrame(rows).set_index("image") if rows else pd.DataFrame(
        columns=["status", "n_corners", "fraction", "n_markers", "reason"])


def _check_wrong_dictionary(detections: Sequence[BoardDetection], board: CharucoBoardSpec) -> None:
    usable = [d for d in detections if d.usable]
    wrong = [d for d in detections if "wrong dictionary" in d.reason]
    if not usable and wrong:
        found = wrong[0].reason.split(" found")[0].replace("markers of ", "")
        raise DataError(f"No image shows markers of {board.dictionary}, but {len(wrong)} "
                        f"show markers of {found}.",
                        where=f"images {[d.index for d in wrong][:10]}",
                        fix=f"describe the board with dictionary={found!r} (or print the board "
                            "of the spec).")


def draw_detection(image, detection: BoardDetection, reprojected=None) -> np.ndarray:
    """A BGR copy of ``image`` with the detected corners (green) and optional reprojected
    corners (red crosses, (K, 2) px) drawn on it."""
    img = np.asarray(image)
    out = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
    if detection.n_corners:
        cv2.aruco.drawDetectedCornersCharuco(
            out, detection.image_points.reshape(-1, 1, 2).astype(np.float32),
            detection.ids.reshape(-1, 1).astype(np.int32), (0, 200, 0))
    if reprojected is not None:
        for u, v in np.asarray(reprojected, dtype=float).reshape(-1, 2):
            if np.isfinite(u) and np.isfinite(v):
                cv2.drawMarker(out, (int(round(u)), int(round(v))), (0, 0, 255),
                               cv2.MARKER_CROSS, 8, 1)
    color = {"ok": (0, 160, 0), "partial": (0, 160, 230), "failed": (0, 0, 220)}[detection.status]
    cv2.putText(out, f"#{detection.index} {detection.status} {detection.n_corners}",
                (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, color, 2)
    return out


# --------------------------------------------------------------------------- coverage


def image_coverage(detections: Sequence[BoardDetection], image_size, grid=(8, 6)) -> dict:
    """How well the detected corners cover the image (distortion is only learnt where seen).

    Parameters
    ----------
    detections : sequence of BoardDetection
    image_size : (width, height)
    grid : (int, int)
        Cells across and down.

    Returns
    -------
    dict
        ``grid_fraction`` (share of cells with at least one corner), ``counts`` ((gy, gx) int
        array of corners per cell), ``radial_fraction`` (largest distance of a corner from
        the image centre over the half-diagonal), ``corner_cells`` (how many of the four image
        corner cells are covered), ``empty_regions`` (names such as "top-left" of the 3x3
        regions with no corner).
    """
    w, h = image_size
    gx, gy = grid
    pts = [d.image_points for d in detections if d.usable and d.n_corners]
    p = np.vstack(pts) if pts else np.zeros((0, 2))
    counts = np.zeros((gy, gx), int)
    if len(p):
        ix = np.clip((p[:, 0] / w * gx).astype(int), 0, gx - 1)
        iy = np.clip((p[:, 1] / h * gy).astype(int), 0, gy - 1)
        np.add.at(counts, (iy, ix), 1)
    c = np.array([(w - 1) / 2, (h - 1) / 2])
    radial = (float(np.max(np.linalg.norm(p - c, axis=1)) / np.hypot(w / 2, h / 2))
              if len(p) else 0.0)
    corners = int((counts[0, 0] > 0) + (counts[0, -1] > 0) + (counts[-1, 0] > 0)
                  + (counts[-1, -1] > 0))
    names = [["top-left", "top", "top-right"], ["left", "centre", "right"],
             ["bottom-left", "bottom", "bottom-right"]]
    empty = []
    if len(p):
        r3 = np.zeros((3, 3), int)
        ix = np.clip((p[:, 0] / w * 3).astype(int), 0, 2)
        iy = np.clip((p[:, 1] / h * 3).astype(int), 0, 2)
        np.add.at(r3, (iy, ix), 1)
        empty = [names[i][j] for i in range(3) for j in range(3) if r3[i, j] == 0]
    else:
        empty = [n for row in names for n in row]
    return {"grid_fraction": float(np.mean(counts > 0)), "counts": counts,
            "radial_fraction": radial, "corner_cells": corners, "empty_regions": empty}


# --------------------------------------------------------------------------- calibration


@dataclass
class IntrinsicsResult:
    """Camera intrinsics from a set of board views (``cv2.calibrateCameraExtended``).

    Attributes
    ----------
    intrinsics : CameraIntrinsics
    rms_px : float
        Overall RMS reprojection error, px.
    per_view_rms_px : (N,) array
        RMS reprojection error of each image, px (NaN for images not used).
    used : (N,) bool array
        Images that entered the calibration.
    std : dict
        1-σ uncertainty of ``fx, fy, cx, cy`` (px) and ``k1, k2, p1, p2, k3``.
    loo_rms_px : (N,) array
        RMS of the *other* views when this one is left out (NaN if not computed).
    hurting : list of dict
        Views that hurt: ``index``, ``rms_px``, ``why``.
    coverage : dict
        See :func:`image_coverage`.
    target2cam : (N, 4, 4) array
        Board pose of each image from the calibration (NaN when not used).
    flags : int
        OpenCV calibration flags used.
    """

    intrinsics: CameraIntrinsics
    rms_px: float
    per_view_rms_px: np.ndarray
    used: np.ndarray
    std: dict
    loo_rms_px: np.ndarray
    hurting: list
    coverage: dict
    target2cam: np.ndarray
    flags: int = 0
    warnings: list = field(default_factory=list)

    def table(self):
        """Per image: ``used``, ``rms_px``, ``loo_rms_px`` (others' RMS without it), ``hurts``."""
        import pandas as pd

        hurt = {h["index"]: h["why"] for h in self.hurting}
        return pd.DataFrame({"used": self.used, "rms_px": self.per_view_rms_px,
                             "loo_rms_px": self.loo_rms_px,
                             "hurts": [hurt.get(i, "") for i in range(len(self.used))]}
                            ).rename_axis("image")

    def summary(self) -> dict:
        k = self.intrinsics
        return {"intrinsics_rms_px": self.rms_px, "fx_px": k.fx, "fy_px": k.fy, "cx_px": k.cx,
                "cy_px": k.cy, "fx_std_px": self.std.get("fx"), "n_views": int(self.used.sum()),
                "coverage_pct": 100 * self.coverage["grid_fraction"],
                "radial_coverage_pct": 100 * self.coverage["radial_fraction"],
                "hurting_views": [h["index"] for h in self.hurting]}


def _rt_to_matrix(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return T


_STD_NAMES = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]


def calibrate_intrinsics(detections: Sequence[BoardDetection], board: CharucoBoardSpec,
                         image_size=None, flags: int | None = None, min_views: int = 4,
                         leave_one_out: bool = True, initial: CameraIntrinsics | None = None
                         ) -> IntrinsicsResult:
    """Camera intrinsics from the ChArUco corners of several images.

    Parameters
    ----------
    detections : sequence of BoardDetection
        One per image, aligned with the robot poses (failed ones are skipped, not removed).
    board : CharucoBoardSpec
    image_size : (width, height), optional
        Default: from the detections.
    flags : int, optional
        OpenCV ``CALIB_*`` flags. Default ``CALIB_FIX_K3`` (k3 is poorly determined unless the
        corners reach the image corners; it is freed when they do).
    min_views : int
        Fewer usable views raise a DataError.
    leave_one_out : bool
        Recalibrate without each view to measure how much it hurts the others.
    initial : CameraIntrinsics, optional
        Starting guess (used with ``CALIB_USE_INTRINSIC_GUESS``).

    Returns
    -------
    IntrinsicsResult

    Raises
    ------
    DataError
        Too few usable views, a wrong dictionary in the board spec, inconsistent image sizes.
    """
    _check_wrong_dictionary(detections, board)
    sizes = {tuple(d.image_size) for d in detections if d.usable}
    if image_size is None:
        if len(sizes) > 1:
            raise DataError(f"Images of different sizes {sorted(sizes)} in one calibration.",
                            where="calibrate_intrinsics",
                            fix="calibrate each camera / resolution separately.")
        image_size = next(iter(sizes)) if sizes else None
    if image_size is None:
        raise DataError("No image shows the board.", where="calibrate_intrinsics",
                        fix="check the board is in view and the board spec matches the print.")
    image_size = (int(image_size[0]), int(image_size[1]))
    n = len(detections)
    idx = [i for i, d in enumerate(detections) if d.usable and d.n_corners >= 6]
    if len(idx) < min_views:
        bad = detection_table(detections)
        raise DataError(f"Only {len(idx)} of {n} images have a usable board detection "
                        f"(need {min_views}).", where="calibrate_intrinsics",
                        fix="take more images with the whole board in view; failures: "
                            + "; ".join(f"#{i}: {r}" for i, r in
                                        bad["reason"][bad["status"] == "failed"].items())[:400])
    cov = image_coverage(detections, image_size)
    if flags is None:
        flags = cv2.CALIB_FIX_K3 if cov["radial_fraction"] < 0.85 else 0
    K0 = None if initial is None else initial.camera_matrix.copy()
    d0 = None if initial is None else initial.dist_coeffs.copy()
    if initial is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS

    def run(sel):
        obj = [detections[i].object_points.astype(np.float32) for i in sel]
        img = [detections[i].image_points.astype(np.float32) for i in sel]
        K = np.eye(3) if K0 is None else K0.copy()
        d = np.zeros(5) if d0 is None else d0.copy()
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        return cv2.calibrateCameraExtended(obj, img, image_size, K, d, flags=flags, criteria=crit)

    try:
        rms, K, dist, rvecs, tvecs, std_int, _, per_view = run(idx)
    except cv2.error as e:
        raise DataError(f"OpenCV calibrateCamera failed: {str(e).strip().splitlines()[-1]}",
                        where="calibrate_intrinsics",
                        fix="check the detections (enough corners per view, views not all "
                            "parallel to the image plane).") from None
    intr = CameraIntrinsics(image_size[0], image_size[1], K, np.asarray(dist).ravel()[:5])
    per = np.full(n, np.nan)
    per[idx] = np.asarray(per_view).ravel()
    used = np.zeros(n, bool)
    used[idx] = True
    std = {name: float(v) for name, v in zip(_STD_NAMES, np.asarray(std_int).ravel()[:9])}
    T = np.full((n, 4, 4), np.nan)
    for k, i in enumerate(idx):
        T[i] = _rt_to_matrix(rvecs[k], tvecs[k])
    # leave one out: the RMS of the other views' points under a calibration without view i
    loo = np.full(n, np.nan)
    counts = np.array([detections[i].n_corners for i in idx], float)
    sq = np.asarray(per_view).ravel() ** 2 * counts
    base_rest = np.sqrt((sq.sum() - sq) / np.maximum(counts.sum() - counts, 1.0))
    if leave_one_out and len(idx) > min_views:
        for k, i in enumerate(idx):
            rest = [j for j in idx if j != i]
            try:
                r = run(rest)
            except cv2.error:
                continue
            loo[i] = float(r[0])
    hurting = []
    pv = np.asarray(per_view).ravel()
    med = float(np.median(pv))
    mad = float(np.median(np.abs(pv - med))) * 1.4826
    limit = max(2.0 * med, med + 4.0 * mad, 0.1)
    for k, i in enumerate(idx):
        why = []
        if pv[k] > limit:
            why.append(f"reprojection RMS {pv[k]:.3f} px vs median {med:.3f} px")
        if leave_one_out and np.isfinite(loo[i]):
            gain = base_rest[k] - loo[i]
            if gain > 0.15 * base_rest[k] and gain > 0.02:
                why.append(f"without it the other views fit {gain:.3f} px better")
        if why:
            hurting.append({"index": int(i), "rms_px": float(pv[k]), "why": "; ".join(why)})
    warn = []
    if cov["grid_fraction"] < 0.5:
        warn.append(f"corners cover only {100 * cov['grid_fraction']:.0f} % of the image "
                    f"(empty: {', '.join(cov['empty_regions']) or 'none of the 3x3 regions'}); "
                    "add views with the board near the image edges and corners")
    return IntrinsicsResult(intr, float(rms), per, used, std, loo, hurting, cov, T, int(flags),
                            warn)


# --------------------------------------------------------------------------- board poses


@dataclass
class BoardPoses:
    """Board pose of each image (``target2cam``) with its reprojection error.

    Attributes
    ----------
    target2cam : (N, 4, 4) array
        NaN for images without a usable detection.
    rms_px : (N,) array
        RMS reprojection error of the pose, px (NaN when missing).
    n_corners : (N,) int array
    valid : (N,) bool array
    status, reason : list of str
        From the detections (``"failed"`` images keep their reason).
    """

    target2cam: np.ndarray
    rms_px: np.ndarray
    n_corners: np.ndarray
    valid: np.ndarray
    status: list
    reason: list

    def table(self):
        """One row per image: ``status``, ``n_corners``, ``rms_px``, ``x_m``, ``y_m``,
        ``z_m`` (board origin in the camera), ``reason``."""
        import pandas as pd

        t = self.target2cam[:, :3, 3]
        return pd.DataFrame({"status": self.status, "n_corners": self.n_corners,
                             "rms_px": self.rms_px, "x_m": t[:, 0], "y_m": t[:, 1],
                             "z_m": t[:, 2], "reason": self.reason}).rename_axis("image")


def board_poses(detections: Sequence[BoardDetection], intrinsics: CameraIntrinsics,
                max_rms_px: float | None = None) -> BoardPoses:
    """``target2cam`` per image by solvePnP (IPPE for the planar board, then LM refinement).

    Parameters
    ----------
    detections : sequence of BoardDetection
    intrinsics : CameraIntrinsics
    max_rms_px : float, optional
        Poses whose reprojection RMS is larger are marked invalid (reason given); default:
        no limit.

    Returns
    -------
    BoardPoses
        Aligned with ``detections``.
    """
    n = len(detections)
    T = np.full((n, 4, 4), np.nan)
    rms = np.full(n, np.nan)
    valid = np.zeros(n, bool)
    status = [d.status for d in detections]
    reason = [d.reason for d in detections]
    K, dist = intrinsics.camera_matrix, intrinsics.dist_coeffs
    for i, d in enumerate(detections):
        if not d.usable or d.n_corners < 4:
            continue
        if tuple(d.image_size) != intrinsics.image_size:
            status[i], reason[i] = "failed", (f"image size {d.image_size} differs from the "
                                              f"calibrated {intrinsics.image_size}")
            continue
        obj = d.object_points.astype(np.float64)
        img = d.image_points.astype(np.float64)
        try:
            n_sol, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, K, dist,
                                                            flags=cv2.SOLVEPNP_IPPE)
            if not n_sol:
                raise cv2.error("no solution")
            k = int(np.argmin(np.asarray(errs).ravel()))
            rv, tv = cv2.solvePnPRefineLM(obj, img, K, dist, rvecs[k].copy(), tvecs[k].copy())
        except cv2.error as e:
            status[i], reason[i] = "failed", f"solvePnP failed ({str(e).strip()[:80]})"
            continue
        proj, _ = cv2.projectPoints(obj, rv, tv, K, dist)
        r = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
        Ti = _rt_to_matrix(rv, tv)
        if Ti[2, 3] <= 0:
            status[i], reason[i] = "failed", "pose behind the camera (mirror solution)"
            continue
        T[i], rms[i] = Ti, r
        if max_rms_px is not None and r > max_rms_px:
            reason[i] = f"pose reprojection RMS {r:.2f} px > {max_rms_px} px"
            status[i] = "failed"
            continue
        valid[i] = True
    return BoardPoses(T, rms, np.array([d.n_corners for d in detections], int), valid, status,
                      reason)
