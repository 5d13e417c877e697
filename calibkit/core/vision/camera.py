"""The camera model: intrinsics (OpenCV pinhole + distortion) and point projection."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibkit.core.errors import DataError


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
