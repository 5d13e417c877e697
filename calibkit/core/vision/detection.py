"""Board detection in images (OpenCV 5 CharucoDetector), its table, drawing, image coverage."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from calibkit.core.errors import DataError

from calibkit.core.vision.board import _PROBE_DICTIONARIES, DICTIONARIES, CharucoBoardSpec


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
