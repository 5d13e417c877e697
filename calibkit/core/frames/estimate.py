"""A frame with its uncertainty: :class:`FrameEstimate`, and the checks of a given frame.

Conventions
-----------
- Frames are named ``a2b`` (maps coordinates in frame a to frame b), 4×4 homogeneous, m, rad.
- The covariance of a frame ``T`` is that of the **right (body) perturbation** ξ = (ρ, φ),
  ``T_true = T · exp(ξ^)`` (:mod:`calibkit.core.frames.lie`), ρ in m and φ in rad, both in the
  frame's *own* axes. Position error of a point ``p`` given in frame a, in frame b:
  ``δp = R (ρ − [p]× φ)``. Composition ``(A B)``: ``Σ = Ad(B⁻¹) Σ_A Ad(B⁻¹)ᵀ + Σ_B``;
  inverse: ``Σ_{T⁻¹} = Ad(T) Σ Ad(T)ᵀ`` (first order, independent links).
- Standard deviations shown as one number are the RMS length of the 3-D error (``sqrt(trace Σ)``,
  "1σ radial"), for positions in mm and rotations in degrees.

:func:`check_frame` refuses a user-given frame that is not a proper rigid transform (non-finite,
not orthonormal, left-handed); :class:`FrameWarning` flags a usable but suspicious result.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import CalibkitError, DataError
from calibkit.core.frames.lie import adjoint, exp6, hat


class FrameWarning(UserWarning):
    """A frame or TCP result is usable but suspicious (the message says what and what to do)."""


def check_frame(T, where: str = "frame", tol: float = 1e-6) -> np.ndarray:
    """Validate a user-given frame: finite 4×4, orthonormal, right-handed rotation.

    Parameters
    ----------
    T : (4, 4) array_like
    where : str
        Named in the error message.
    tol : float
        Tolerance on ``RᵀR = I`` and ``det R = 1``.

    Returns
    -------
    (4, 4) array

    Raises
    ------
    DataError
        Not a finite 4×4, a non-orthogonal rotation, or a left-handed one (det −1: usually one
        axis typed with the wrong sign, or a frame from a CAD system with another handedness).
    """
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise DataError(f"A frame must be a finite 4x4 matrix, got shape {T.shape}.", where=where,
                        fix="give a homogeneous transform (m), or xyz + rpy.")
    R = T[:3, :3]
    det = float(np.linalg.det(R))
    if det < 0:
        raise DataError(f"The frame is left-handed (det R = {det:.4f}).", where=where,
                        fix="check the sign of one axis (x × y must give z); a mirrored CAD frame "
                            "must be converted to a right-handed one.")
    ortho = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if ortho > tol or abs(det - 1) > tol:
        raise DataError(f"The frame's rotation is not orthonormal (|RᵀR − I| = {ortho:.2e}).",
                        where=where, fix="re-orthonormalise it, or enter it as xyz + rpy.")
    if not np.allclose(T[3], [0, 0, 0, 1]):
        raise DataError("The frame's last row is not [0, 0, 0, 1].", where=where,
                        fix="give a homogeneous transform.")
    return T


def _parse_name(name: str) -> tuple[str, str] | None:
    m = re.fullmatch(r"([A-Za-z0-9_]+)2([A-Za-z0-9_]+)", name)
    return (m.group(1), m.group(2)) if m else None


@dataclass
class FrameEstimate:
    """A frame with its uncertainty.

    Attributes
    ----------
    name : str
        ``a2b`` (e.g. ``"wobj2base"``).
    T : (4, 4) array
        The transform a→b, m.
    cov : (6, 6) array
        Covariance of the right perturbation (ρ m, φ rad) in frame a's axes.
    method : str
        How it was obtained ("3-point", "umeyama", "tracker + SMR on flange", ...).
    residuals : (N, 3) array or None
        Per-point residuals of the fit in frame b, m.
    warnings : list of str
    info : dict
        Method-specific extras (scale, SMR offset, non-orthogonality ...), JSON-able.
    """

    name: str
    T: np.ndarray
    cov: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    method: str = ""
    residuals: np.ndarray | None = None
    warnings: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.T = np.array(self.T, dtype=float)
        self.cov = np.array(self.cov, dtype=float)
        if self.T.shape != (4, 4) or self.cov.shape != (6, 6):
            raise CalibkitError(f"FrameEstimate {self.name!r}: T must be 4x4 and cov 6x6, got "
                                f"{self.T.shape} and {self.cov.shape}.", where="FrameEstimate",
                                fix="give T as a 4x4 transform and cov as its 6x6 covariance.")

    # -- numbers
    @property
    def std_mm(self) -> float:
        """1σ radial position uncertainty of the frame origin, mm (``sqrt(trace Σ_ρ)``)."""
        return float(np.sqrt(max(np.trace(self.cov[:3, :3]), 0.0)) * 1e3)

    @property
    def std_deg(self) -> float:
        """1σ rotation uncertainty (RMS angle of the rotation error), degrees."""
        return float(np.degrees(np.sqrt(max(np.trace(self.cov[3:, 3:]), 0.0))))

    @property
    def xyz(self) -> np.ndarray:
        """Origin of frame a in frame b, m."""
        return self.T[:3, 3].copy()

    @property
    def rpy(self) -> np.ndarray:
        """URDF roll-pitch-yaw of the rotation, rad."""
        return se3.xyz_rpy_from_matrix(self.T)[1]

    @property
    def rms_mm(self) -> float | None:
        """RMS length of the fit residuals, mm (None without residuals)."""
        if self.residuals is None or len(self.residuals) == 0:
            return None
        return float(np.sqrt(np.mean(np.sum(self.residuals ** 2, axis=1))) * 1e3)

    # -- algebra
    def inverse(self) -> "FrameEstimate":
        """The inverse frame ``b2a`` with its covariance (``Ad(T) Σ Ad(T)ᵀ``)."""
        parts = _parse_name(self.name)
        name = f"{parts[1]}2{parts[0]}" if parts else f"inv({self.name})"
        Ad = adjoint(self.T)
        return FrameEstimate(name, se3.inverse(self.T), Ad @ self.cov @ Ad.T,
                             method=f"inverse of {self.method or self.name}",
                             warnings=list(self.warnings), info=dict(self.info))

    def __matmul__(self, other: "FrameEstimate") -> "FrameEstimate":
        """``b2c @ a2b -> a2c`` with independent covariances propagated."""
        a, b = _parse_name(self.name), _parse_name(other.name)
        if a and b and a[0] != b[1]:
            raise CalibkitError(f"Cannot chain {self.name} after {other.name}: the frames do not "
                                f"meet ({other.name} ends in {b[1]!r}, {self.name} starts from "
                                f"{a[0]!r}).", where="FrameEstimate @",
                                fix="compose b2c @ a2b (use .inverse() to turn a frame around).")
        name = f"{b[0]}2{a[1]}" if a and b else f"{self.name}@{other.name}"
        Ad = adjoint(se3.inverse(other.T))
        cov = Ad @ self.cov @ Ad.T + other.cov
        return FrameEstimate(name, self.T @ other.T, cov, method="composed",
                             warnings=list(self.warnings) + list(other.warnings))

    def point_cov(self, p_local=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Covariance (3, 3) in frame b of a point given in frame a, m²."""
        J = self.T[:3, :3] @ np.hstack([np.eye(3), -hat(p_local)])
        return J @ self.cov @ J.T

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws ``T · exp(ξ)``, ξ ~ N(0, cov), shape (n, 4, 4) (for Monte Carlo checks)."""
        L = _psd_sqrt(self.cov)
        xi = rng.normal(size=(n, 6)) @ L.T
        return np.array([self.T @ exp6(x) for x in xi])

    def to_dict(self) -> dict:
        """JSON-ready: name, xyz_m, rpy_rad, matrix, std_mm, std_deg, cov, method, rms_mm,
        n_points, warnings, info."""
        return {"name": self.name, "xyz_m": self.xyz, "rpy_rad": self.rpy,
                "matrix": self.T, "std_mm": self.std_mm, "std_deg": self.std_deg,
                "cov": self.cov, "method": self.method, "rms_mm": self.rms_mm,
                "n_points": None if self.residuals is None else int(len(self.residuals)),
                "warnings": list(self.warnings), "info": self.info}

    @classmethod
    def from_dict(cls, d: dict) -> "FrameEstimate":
        """Inverse of :meth:`to_dict` (residuals are not kept)."""
        return cls(d["name"], np.array(d["matrix"], float), np.array(d["cov"], float),
                   d.get("method", ""), None, list(d.get("warnings") or []),
                   dict(d.get("info") or {}))

    def __repr__(self) -> str:
        x = self.xyz * 1e3
        return (f"<FrameEstimate {self.name}: xyz [{x[0]:.3f}, {x[1]:.3f}, {x[2]:.3f}] mm, "
                f"rpy [{', '.join(f'{v:.4f}' for v in np.degrees(self.rpy))}] deg, "
                f"±{self.std_mm:.3f} mm / ±{self.std_deg:.4f} deg ({self.method})>")


def _psd_sqrt(C: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    return V * np.sqrt(np.clip(w, 0.0, None))
