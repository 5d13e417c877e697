"""The measurement set that identification fits: joint readings and instrument readings per pose.

Readers (:mod:`calibkit.io`) and the virtual cell produce it; :mod:`calibkit.core.identification` consumes
it. Nothing downstream knows whether it came from files or from the virtual cell.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibkit.core.errors import DataError


@dataclass
class MeasurementSet:
    """Static poses measured by an external instrument.

    Attributes
    ----------
    joint_names : list of str, length n
    q : (N, n) array
        Joint readings (rad / m) in ``joint_names`` order.
    points : (N, K, 3) array
        Measured positions of K target points rigidly attached to the tool, in the
        instrument frame (m). K = 1 for a single SMR.
    rotations : (N, 3, 3) array or None
        Measured orientation of the target body (6-DoF probe), target2instrument rotation.
    point_std : (N, K) array or None
        Stated standard deviation of each point (m, isotropic), for weighting.
    rotation_std : (N,) array or None
        Stated orientation standard deviation (rad).
    temperature : (N,) array or None
        °C.
    pose_ids : (N,) array of int
        Row identifiers in the source (kept through cleaning, used in reports).
    source : str
        File name or "virtual cell".
    meta : dict
        What the reader assumed (units, conventions), for the report.
    """

    joint_names: list
    q: np.ndarray
    points: np.ndarray
    rotations: np.ndarray | None = None
    point_std: np.ndarray | None = None
    rotation_std: np.ndarray | None = None
    temperature: np.ndarray | None = None
    pose_ids: np.ndarray | None = None
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.q = np.asarray(self.q, dtype=float)
        self.points = np.asarray(self.points, dtype=float)
        if self.points.ndim == 2:
            self.points = self.points[:, None, :]
        n = self.q.shape[0]
        where = self.source or "measurement set"
        if self.q.ndim != 2 or self.q.shape[1] != len(self.joint_names):
            raise DataError(f"Joint array has shape {self.q.shape} for {len(self.joint_names)} "
                            "joint names.", where=where,
                            fix="give one column of joint readings per joint name.")
        if self.points.ndim != 3 or self.points.shape[0] != n or self.points.shape[2] != 3:
            raise DataError(f"Point array has shape {self.points.shape}; expected ({n}, K, 3) "
                            f"for {n} poses.", where=where,
                            fix="Give one row of instrument readings per joint-reading row.")
        if self.pose_ids is None:
            self.pose_ids = np.arange(n)
        self.pose_ids = np.asarray(self.pose_ids)
        for name in ("rotations", "point_std", "rotation_std", "temperature"):
            v = getattr(self, name)
            if v is not None:
                v = np.asarray(v, dtype=float)
                if v.shape[0] != n:
                    raise DataError(f"{name} has {v.shape[0]} rows for {n} poses.", where=where,
                                    fix="give one row per pose.")
                setattr(self, name, v)

    @property
    def n_poses(self) -> int:
        return self.q.shape[0]

    @property
    def n_points(self) -> int:
        return self.points.shape[1]

    def subset(self, index) -> "MeasurementSet":
        """A new set with the poses selected by ``index`` (boolean mask or integer array)."""
        idx = np.asarray(index)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)

        def pick(v):
            return None if v is None else v[idx]

        return MeasurementSet(list(self.joint_names), self.q[idx], self.points[idx],
                              pick(self.rotations), pick(self.point_std), pick(self.rotation_std),
                              pick(self.temperature), self.pose_ids[idx], self.source,
                              dict(self.meta))

    def with_points(self, which) -> "MeasurementSet":
        """A new set keeping only the target points ``which`` (list of indices)."""
        s = self.subset(np.arange(self.n_poses))
        s.points = s.points[:, list(which), :]
        if s.point_std is not None:
            s.point_std = s.point_std[:, list(which)]
        return s
