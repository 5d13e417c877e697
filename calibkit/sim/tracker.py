"""A laser tracker in the virtual cell: pose in the cell, SMR target on the tool, published
error model, range limits and line of sight.

Error model
-----------
Trackers publish a maximum permissible error MPE = ±(15 µm + 6 µm/m · range) for a measured
point. Here the MPE is read as *twice the RMS of the 3-D error vector* and the error is
isotropic Gaussian, so the σ per axis is ``MPE / (2 √3)`` (about 9.5 µm per axis at 3 m).
Real trackers are anisotropic (the interferometer/ADM range is better than the angles); the
isotropic model is a simplification. A 6-DoF probe adds an orientation error: a rotation
vector with σ = 0.01° per axis.

Line of sight
-------------
A point is measured only when (a) its range is within the tracker's limits, (b) the beam
arrives inside the SMR's acceptance cone (±30° about the target normal, the target's z axis)
and (c) the beam does not hit the robot. The robot's links are approximated as capsules
(radius 60 mm) between consecutive true joint origins — a *capsule approximation*, not the
robot's mesh; the flange link that carries the target is not tested (the nest sits on it and
the acceptance cone already rules out a beam through it). Otherwise the reading is NaN with a
reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core.errors import DataError

__all__ = ["LaserTracker", "TrackerReading", "segment_distances"]


@dataclass
class TrackerReading:
    """One tracker measurement.

    Attributes
    ----------
    position : (3,) array
        SMR centre in the tracker frame, m (NaN on drop-out).
    std : float
        σ per axis of ``position``, m.
    visible : bool
    reason : str
        ``"ok"``, ``"range"``, ``"incidence"`` or ``"occluded:<joint>"``.
    range_m : float
        Distance tracker–target, m.
    quaternion : (4,) array or None
        6-DoF only: target2tracker orientation (w, x, y, z) (NaN on drop-out).
    """

    position: np.ndarray
    std: float
    visible: bool
    reason: str
    range_m: float
    quaternion: np.ndarray | None = None


def segment_distances(p0, p1, a, b) -> np.ndarray:
    """Shortest distances between the segment p0–p1 and each segment a_k–b_k.

    Parameters
    ----------
    p0, p1 : (3,) array_like
    a, b : (K, 3) array_like

    Returns
    -------
    (K,) array, m
    """
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    a, b = np.atleast_2d(a).astype(float), np.atleast_2d(b).astype(float)
    d1 = p1 - p0
    d2 = b - a
    r = p0 - a
    A = d1 @ d1
    E = np.einsum("ij,ij->i", d2, d2)
    F = np.einsum("ij,ij->i", d2, r)
    C = r @ d1
    Bm = d2 @ d1
    denom = A * E - Bm * Bm
    eps = 1e-15
    s = np.where(denom > eps, np.clip((Bm * F - C * E) / np.where(denom > eps, denom, 1), 0, 1), 0)
    t = np.where(E > eps, (Bm * s + F) / np.where(E > eps, E, 1), 0.0)
    # clamp t and recompute s where needed (Ericson, Real-Time Collision Detection, 5.1.9)
    lo, hi = t < 0, t > 1
    t = np.clip(t, 0, 1)
    s = np.where(lo, np.clip(-C / A, 0, 1), s)
    s = np.where(hi, np.clip((Bm - C) / A, 0, 1), s)
    s = np.where(E <= eps, np.clip(-C / A, 0, 1), s)  # degenerate capsule: a sphere
    c1 = p0 + s[:, None] * d1
    c2 = a + t[:, None] * d2
    return np.linalg.norm(c1 - c2, axis=1)


class LaserTracker:
    """A laser tracker at ``tracker2base`` measuring an SMR at ``target2tool``.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the placement (when not given) and the measurement noise.
    tracker2base : (4, 4) array_like, optional
        Tracker pose in the robot base frame. Default: random, 2.5–3.5 m from the base axis,
        1.0–1.5 m high, random azimuth and yaw, levelled within ~1 mrad.
    target2tool : (4, 4) array_like, optional
        SMR pose on the tool; its z axis is the target normal. Default: random, 50–100 mm off
        the flange within 45° of the tool z axis, normal within 20° of tool z.
    six_dof : bool, optional
        Also measure the target orientation (6-DoF probe).
    mpe_const, mpe_per_m : float, optional
        MPE = mpe_const + mpe_per_m · range, m and m/m (15 µm, 6 µm/m).
    angular_sigma : float, optional
        6-DoF orientation noise σ per axis, rad (0.01°).
    range_limits : (2,) tuple, optional
        Measurable range, m (1–20 m).
    acceptance_half_angle : float, optional
        SMR acceptance half-angle about the target normal, rad (30°).
    link_radius : float, optional
        Radius of the link capsules used for occlusion, m (60 mm).
    """

    def __init__(self, rng: np.random.Generator, tracker2base=None, target2tool=None,
                 six_dof: bool = False, mpe_const: float = 15e-6, mpe_per_m: float = 6e-6,
                 angular_sigma: float = np.deg2rad(0.01), range_limits=(1.0, 20.0),
                 acceptance_half_angle: float = np.deg2rad(30.0), link_radius: float = 0.06):
        if not isinstance(rng, np.random.Generator):
            raise DataError("LaserTracker needs a numpy.random.Generator.",
                            where="LaserTracker(rng=...)",
                            fix="Pass numpy.random.default_rng(seed).")
        self.rng = rng
        self.tracker2base = (self.random_tracker2base(rng) if tracker2base is None
                             else np.array(tracker2base, float))
        self.target2tool = (self.random_target2tool(rng) if target2tool is None
                            else np.array(target2tool, float))
        for name, T in (("tracker2base", self.tracker2base), ("target2tool", self.target2tool)):
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise DataError(f"{name} must be a finite 4x4 matrix.", where=name,
                                fix="Pass a homogeneous transform in m.")
        self.six_dof = bool(six_dof)
        self.mpe_const = float(mpe_const)
        self.mpe_per_m = float(mpe_per_m)
        self.angular_sigma = float(angular_sigma)
        self.range_limits = (float(range_limits[0]), float(range_limits[1]))
        self.acceptance_half_angle = float(acceptance_half_angle)
        self.link_radius = float(link_radius)
        self._base2tracker = np.linalg.inv(self.tracker2base)

    # ------------------------------------------------------------------ placement
    @staticmethod
    def random_tracker2base(rng: np.random.Generator, distance=(2.5, 3.5),
                            height=(1.0, 1.5)) -> np.ndarray:
        """Random tripod placement, (4, 4) tracker2base.

        Parameters
        ----------
        rng : numpy.random.Generator
        distance : (2,) tuple
            Horizontal distance range from the robot base axis, m.
        height : (2,) tuple
            Height range above the base plane, m.
        """
        azimuth = rng.uniform(-np.pi, np.pi)
        r = rng.uniform(*distance)
        T = np.eye(4)
        T[:3, 3] = [r * np.cos(azimuth), r * np.sin(azimuth), rng.uniform(*height)]
        tilt = rng.normal(0.0, 1e-3, 2)
        T[:3, :3] = Rotation.from_rotvec([tilt[0], tilt[1], 0.0]).as_matrix() @ \
            Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix()
        return T

    @staticmethod
    def random_target2tool(rng: np.random.Generator, offset=(0.05, 0.10),
                           max_offset_angle=np.deg2rad(45.0),
                           max_tilt=np.deg2rad(20.0)) -> np.ndarray:
        """Random SMR mount on the flange, (4, 4) target2tool (z axis = target normal).

        Parameters
        ----------
        rng : numpy.random.Generator
        offset : (2,) tuple
            Distance range from the flange origin, m.
        max_offset_angle : float
            Maximum angle of the offset direction from the tool z axis, rad.
        max_tilt : float
            Maximum angle of the target normal from the tool z axis, rad.
        """
        def cone(max_angle):
            theta = np.arccos(rng.uniform(np.cos(max_angle), 1.0))
            phi = rng.uniform(-np.pi, np.pi)
            return np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                             np.cos(theta)])

        T = np.eye(4)
        T[:3, 3] = rng.uniform(*offset) * cone(max_offset_angle)
        z = cone(max_tilt)
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        return T

    # ------------------------------------------------------------------ error model
    def sigma(self, range_m) -> np.ndarray:
        """σ per axis of a point measured at ``range_m`` (m): ``MPE / (2 √3)``, m."""
        mpe = self.mpe_const + self.mpe_per_m * np.asarray(range_m, float)
        return mpe / (2.0 * np.sqrt(3.0))

    def line_of_sight(self, target2base, link_points=None,
                      half_angle: float | None = None) -> tuple[bool, str, float]:
        """Whether the tracker sees the SMR.

        Parameters
        ----------
        target2base : (4, 4) array_like
            True SMR pose in the robot base frame.
        link_points : (K, 3) array_like, optional
            True joint origins (and tool origin last) in base, m; consecutive points are the
            capsule axes. The last segment (to the tool/flange) is not tested.
        half_angle : float, optional
            Acceptance half-angle to use instead of the tracker's, rad (a planner's margin).

        Returns
        -------
        visible : bool
        reason : str
        range_m : float
        """
        T = np.asarray(target2base, float)
        p = T[:3, 3]
        head = self.tracker2base[:3, 3]
        beam = head - p
        rng_m = float(np.linalg.norm(beam))
        if not (self.range_limits[0] <= rng_m <= self.range_limits[1]):
            return False, "range", rng_m
        half = self.acceptance_half_angle if half_angle is None else half_angle
        if beam @ T[:3, 2] < np.cos(half) * rng_m:
            return False, "incidence", rng_m
        if link_points is not None:
            pts = np.asarray(link_points, float)
            if len(pts) >= 3:
                a, b = pts[:-2], pts[1:-1]
                start = p + beam / rng_m * 0.02  # the SMR's own radius (~19 mm)
                dist = segment_distances(start, head, a, b)
                hit = np.flatnonzero(dist < self.link_radius)
                if hit.size:
                    return False, f"occluded:{int(hit[0]) + 1}", rng_m
        return True, "ok", rng_m

    def measure(self, target2base, link_points=None, joint_names=None) -> TrackerReading:
        """Measure the SMR (noise, drop-outs) — what the tracker's software records.

        Parameters
        ----------
        target2base : (4, 4) array_like
            True SMR pose in base.
        link_points : (K, 3) array_like, optional
            See :meth:`line_of_sight`.
        joint_names : list of str, optional
            Names for the occlusion reason (``"occluded:<link's first joint>"``).

        Returns
        -------
        TrackerReading
            Position in the tracker frame, m.
        """
        T = np.asarray(target2base, float)
        visible, reason, rng_m = self.line_of_sight(T, link_points)
        if reason.startswith("occluded:") and joint_names is not None:
            reason = f"occluded:{joint_names[int(reason.split(':')[1]) - 1]}"
        std = float(self.sigma(rng_m))
        noise = self.rng.normal(0.0, 1.0, 3) * std  # drawn always: one draw per pose
        rot_noise = self.rng.normal(0.0, 1.0, 3) * self.angular_sigma if self.six_dof else None
        target2tracker = self._base2tracker @ T
        if not visible:
            quat = np.full(4, np.nan) if self.six_dof else None
            return TrackerReading(np.full(3, np.nan), std, False, reason, rng_m, quat)
        pos = target2tracker[:3, 3] + noise
        quat = None
        if self.six_dof:
            R = Rotation.from_rotvec(rot_noise) * Rotation.from_matrix(target2tracker[:3, :3])
            x, y, z, w = R.as_quat()
            quat = np.array([w, x, y, z])
            if quat[0] < 0:
                quat = -quat
        return TrackerReading(pos, std, True, reason, rng_m, quat)
