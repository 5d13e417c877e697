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

from calibkit.core.vision.board import _PROBE_DICTIONARIES, DICTIONARIES, CharucoBoardSpec  # noqa: F401
from calibkit.core.vision.calibration import (IntrinsicsResult, _rt_to_matrix,  # noqa: F401
                                              BoardPoses, board_poses, calibrate_intrinsics)
from calibkit.core.vision.camera import CameraIntrinsics, project_points  # noqa: F401
from calibkit.core.vision.detection import (BoardDetection, detect_board,  # noqa: F401
                                            detect_boards, detection_table, draw_detection,
                                            image_coverage)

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
