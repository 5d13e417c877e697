"""What the planner knows about the instrument before measuring: roughly where it is.

The planner uses only what a commissioning engineer knows before the first measurement: a
**rough** position of the instrument (a tape measurement of the tracker head relative to the
robot base, a few cm), a rough target offset on the tool (a few mm) and the instrument's
published error model. :class:`TrackerSetup` (laser tracker: range limits, the SMR's
acceptance cone, MPE = const + per-metre term) and :class:`CameraSetup` (a camera measuring a
point on the tool: field of view, depth range, tilt) state the σ of a measured point
(``sigma``) and test whether a target is in range and in sight (``sight``, returning the reason
codes of :mod:`~calibkit.core.feasibility`).

Shapes and units: positions (3,) m in the base frame, target offsets (K, 3) m in the tool frame,
angles rad, σ per axis m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from calibkit.core.errors import CalibkitError
from calibkit.core.feasibility import _INCIDENCE, _OK, _RANGE, _points


def _unit(v, where: str) -> np.ndarray:
    v = np.asarray(v, float).reshape(3)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0:
        raise CalibkitError(f"{where} must be a non-zero finite 3-vector, got {v}.", where=where,
                            fix="give a non-zero finite 3-vector (m or a direction).")
    return v / n


@dataclass
class TrackerSetup:
    """What the engineer knows about a laser tracker before measuring (roughly).

    Parameters
    ----------
    position : (3,) array_like
        Tracker head in the robot base frame, m — a tape measurement is enough (± a few cm).
    target_offset : (3,) or (K, 3) array_like
        SMR centre(s) in the tool frame, m (± a few mm).
    target_normal : (3,) array_like
        The SMR nest's axis (the centre of its acceptance cone) in the tool frame.
    mpe_const, mpe_per_m : float
        Published MPE = mpe_const + mpe_per_m · range (m, m/m); read as twice the RMS of the
        3-D error, so σ per axis = MPE / (2 √3) (as :func:`calibkit.cell_config.instrument_sigma_m`).
    range_limits : (2,) tuple
        Measurable range, m.
    acceptance_half_angle : float
        SMR acceptance half-angle, rad.
    smr_radius : float
        Radius of the SMR, m (the beam starts at its surface for the occlusion test).
    rotation : (3, 3) array_like, optional
        Rough tracker2base rotation. It does not change which poses are best (the instrument
        frame's columns span the same space for any rotation); only its position matters.
    """

    position: np.ndarray
    target_offset: np.ndarray
    target_normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    mpe_const: float = 15e-6
    mpe_per_m: float = 6e-6
    range_limits: tuple = (1.0, 20.0)
    acceptance_half_angle: float = math.radians(30.0)
    smr_radius: float = 0.02
    rotation: np.ndarray | None = None

    kind = "tracker"

    def __post_init__(self):
        self.position = np.asarray(self.position, float).reshape(3)
        if not np.all(np.isfinite(self.position)):
            raise CalibkitError("Tracker position must be finite (m, base frame).",
                                where="TrackerSetup.position",
                                fix="give the tracker position in m in the robot base frame.")
        if np.linalg.norm(self.position) > 100:
            raise CalibkitError(f"Tracker position {self.position} is over 100 units from the "
                                "base: it looks like millimetres where metres are expected.",
                                where="TrackerSetup.position", fix="Give it in metres.")
        self.target_offset = _points(self.target_offset, "TrackerSetup.target_offset")
        self.target_normal = _unit(self.target_normal, "TrackerSetup.target_normal")
        if self.rotation is not None:
            self.rotation = np.asarray(self.rotation, float).reshape(3, 3)

    @property
    def origin(self) -> np.ndarray:
        """Where the line of sight starts (the tracker head), (3,) m in base."""
        return self.position

    def instrument2base(self) -> np.ndarray:
        """Rough instrument2base, (4, 4)."""
        T = np.eye(4)
        T[:3, 3] = self.position
        if self.rotation is not None:
            T[:3, :3] = self.rotation
        return T

    def sigma(self, points) -> np.ndarray:
        """Stated σ per axis (m) of target points at ``points`` (..., 3) m in base."""
        rng_m = np.linalg.norm(np.asarray(points, float) - self.position, axis=-1)
        return (self.mpe_const + self.mpe_per_m * rng_m) / (2.0 * np.sqrt(3.0))

    def sight(self, p, normal, cone_margin: float) -> np.ndarray:
        """Range and incidence test of targets at ``p`` (N, 3) with normals (N, 3): codes."""
        beam = self.position - p
        r = np.linalg.norm(beam, axis=1)
        code = np.zeros(len(p), int)
        code[(r < self.range_limits[0]) | (r > self.range_limits[1])] = _RANGE
        cosang = np.einsum("ij,ij->i", beam, normal) / np.maximum(r, 1e-12)
        half = max(self.acceptance_half_angle - cone_margin, 0.0)
        code[(code == _OK) & (cosang < np.cos(half))] = _INCIDENCE
        return code

    def describe(self) -> dict:
        """JSON-ready description (what the plan assumed)."""
        return {"kind": "laser tracker", "position_m": self.position.tolist(),
                "target_offset_m": self.target_offset.tolist(),
                "target_normal": self.target_normal.tolist(),
                "mpe_um": [self.mpe_const * 1e6, self.mpe_per_m * 1e6],
                "range_limits_m": list(self.range_limits),
                "acceptance_half_angle_deg": math.degrees(self.acceptance_half_angle)}


@dataclass
class CameraSetup:
    """A camera that measures a target on the tool (a marker or board centre), roughly placed.

    Parameters
    ----------
    cam2base : (4, 4) array_like
        Rough camera pose in the base frame (optical axis = its z axis), m.
    target_offset : (3,) or (K, 3) array_like
        Target point(s) in the tool frame, m.
    target_normal : (3,) array_like
        Target normal in the tool frame (the board's z axis).
    fov : (2,) tuple
        Full horizontal and vertical field of view, rad.
    range_limits : (2,) tuple
        Depth range in which the target is in focus and large enough, m.
    max_tilt : float
        Largest angle between the target normal and the ray to the camera, rad.
    sigma_const, sigma_per_m : float
        σ per axis of a measured point = sigma_const + sigma_per_m · depth, m and m/m
        (isotropic: a simplification — a camera's depth error is larger than its lateral one).
    """

    cam2base: np.ndarray
    target_offset: np.ndarray
    target_normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    fov: tuple = (math.radians(60.0), math.radians(45.0))
    range_limits: tuple = (0.3, 2.5)
    max_tilt: float = math.radians(60.0)
    sigma_const: float = 20e-6
    sigma_per_m: float = 100e-6

    kind = "camera"

    def __post_init__(self):
        self.cam2base = np.asarray(self.cam2base, float).reshape(4, 4)
        self.target_offset = _points(self.target_offset, "CameraSetup.target_offset")
        self.target_normal = _unit(self.target_normal, "CameraSetup.target_normal")

    @property
    def origin(self) -> np.ndarray:
        return self.cam2base[:3, 3]

    def instrument2base(self) -> np.ndarray:
        return self.cam2base.copy()

    def sigma(self, points) -> np.ndarray:
        pc = (np.asarray(points, float) - self.origin) @ self.cam2base[:3, :3]
        return self.sigma_const + self.sigma_per_m * np.abs(pc[..., 2])

    def sight(self, p, normal, cone_margin: float) -> np.ndarray:
        pc = (p - self.origin) @ self.cam2base[:3, :3]
        z = pc[:, 2]
        code = np.zeros(len(p), int)
        code[(z < self.range_limits[0]) | (z > self.range_limits[1])] = _RANGE
        zs = np.maximum(z, 1e-9)
        tx = np.tan(max(self.fov[0] / 2 - cone_margin, 0.0))
        ty = np.tan(max(self.fov[1] / 2 - cone_margin, 0.0))
        out = (np.abs(pc[:, 0]) > tx * zs) | (np.abs(pc[:, 1]) > ty * zs)
        ray = self.origin - p
        cosang = np.einsum("ij,ij->i", ray, normal) / np.linalg.norm(ray, axis=1)
        out |= cosang < np.cos(max(self.max_tilt - cone_margin, 0.0))
        code[(code == _OK) & out] = _INCIDENCE
        return code

    def describe(self) -> dict:
        return {"kind": "camera", "cam2base": self.cam2base.tolist(),
                "target_offset_m": self.target_offset.tolist(),
                "fov_deg": [math.degrees(f) for f in self.fov],
                "range_limits_m": list(self.range_limits)}
