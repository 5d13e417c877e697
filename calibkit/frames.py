"""Frames of the cell: base/world, work-object (user) frames, and the chain between them.

"Each frame inherits the error of the frames above it": a program point taught in a work object
is ``base2world · wobj2base · tcp2wobj``, and its uncertainty is the sum of what every link
contributes. This module estimates the frames, each with a 6×6 covariance, and propagates them.

Conventions
-----------
- Frames are named ``a2b`` (maps coordinates in frame a to frame b), 4×4 homogeneous, m, rad.
- The covariance of a frame ``T`` is that of the **right (body) perturbation** ξ = (ρ, φ),
  ``T_true = T · exp(ξ^)``, ρ in m and φ in rad, both in the frame's *own* axes (the axes of
  frame a for ``a2b``). Position error of a point ``p`` given in frame a, in frame b:
  ``δp = R (ρ − [p]× φ)``. Composition ``(A B)``: ``Σ = Ad(B⁻¹) Σ_A Ad(B⁻¹)ᵀ + Σ_B``;
  inverse: ``Σ_{T⁻¹} = Ad(T) Σ Ad(T)ᵀ`` (first order, independent links).
- Standard deviations shown as one number are the RMS length of the 3-D error (``sqrt(trace Σ)``,
  "1σ radial"), for positions in mm and rotations in degrees.

Methods
-------
- :func:`umeyama` — closed-form similarity/rigid registration of point pairs (Umeyama 1991,
  "Least-squares estimation of transformation parameters between two point patterns",
  IEEE PAMI 13(4)), used with a **scale check** that catches unit mistakes (mm vs m, inches).
- :func:`register_points` — a frame from points known in both frames (e.g. reference nests
  given in world/CAD coordinates and measured by the tracker).
- :func:`base_from_tracker` — tracker2base from a tracker's SMR on the flange at several robot
  poses, with the SMR offset on the flange estimated jointly.
- :func:`frame_from_3_points` — the 3-point method (origin, a point on +X, a point in the +XY
  plane) used for user / work-object frames and for a base frame touched with a calibrated TCP.
- :class:`FrameChain` — composition along world → base → work object → TCP with the error
  budget per link (:meth:`FrameChain.budget`).
- :func:`portability_check` — the "re-teach only the work object" demonstration on a fixture
  that can be moved (the virtual cell's is :class:`calibkit.sim.touch.VirtualFixture`; the
  virtual world and operator live in :mod:`calibkit.sim.touch` too).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit import se3
from calibkit.errors import CalibkitError, DataError

__all__ = [
    "FrameEstimate", "FrameChain", "FrameWarning", "adjoint", "exp6", "log6", "hat",
    "check_frame", "umeyama", "register_points", "base_from_tracker", "frame_from_3_points",
    "frame_from_points_touched", "unit_hint", "teaching_chain", "portability_check",
]


class FrameWarning(UserWarning):
    """A frame or TCP result is usable but suspicious (the message says what and what to do)."""


# ----------------------------------------------------------------------------- SE(3) helpers
def hat(v) -> np.ndarray:
    """Skew matrix ``[v]×`` of a 3-vector (``hat(a) @ b == cross(a, b)``)."""
    x, y, z = np.asarray(v, float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def adjoint(T) -> np.ndarray:
    """Adjoint (6, 6) of a transform for twists ordered (ρ, φ): ``[[R, [t]× R], [0, R]]``."""
    T = np.asarray(T, float)
    R, t = T[:3, :3], T[:3, 3]
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = R
    out[:3, 3:] = hat(t) @ R
    return out


def _left_jacobian(phi: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(phi))
    K = hat(phi)
    if th < 1e-8:
        return np.eye(3) + 0.5 * K
    return (np.eye(3) + (1 - np.cos(th)) / th ** 2 * K + (th - np.sin(th)) / th ** 3 * K @ K)


def exp6(xi) -> np.ndarray:
    """Exponential map of a twist ξ = (ρ, φ) (m, rad) to a 4×4 transform."""
    xi = np.asarray(xi, float).reshape(6)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(xi[3:]).as_matrix()
    T[:3, 3] = _left_jacobian(xi[3:]) @ xi[:3]
    return T


def log6(T) -> np.ndarray:
    """Logarithm of a 4×4 transform: the twist (ρ, φ) with ``exp6(ξ) == T``."""
    T = np.asarray(T, float)
    phi = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    return np.concatenate([np.linalg.solve(_left_jacobian(phi), T[:3, 3]), phi])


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


# ----------------------------------------------------------------------------- estimate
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
                                f"{self.T.shape} and {self.cov.shape}.", where="FrameEstimate")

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


# ----------------------------------------------------------------------------- registration
#: Ratios dst/src a wrong unit produces (calibkit expects metres on both sides), and what they
#: say: {a} is the set that is too large, {b} the other.
_UNIT_RATIOS = [
    (1000.0, "{a} are probably in millimetres where metres are expected"),
    (1e6, "{a} are probably in micrometres where metres are expected"),
    (100.0, "{a} are probably in centimetres where metres are expected"),
    (1 / 0.0254, "{a} are probably in inches where metres are expected"),
    (25.4, "{a} are probably in millimetres and {b} in inches"),
]


def unit_hint(scale: float, src: str = "the first points",
              dst: str = "the second points") -> str | None:
    """What unit mistake a registration scale suggests (``scale`` = size of dst / size of src).

    Parameters
    ----------
    scale : float
        Umeyama scale of ``dst ≈ s R src + t``.
    src, dst : str
        How to name the two point sets in the message.

    Returns
    -------
    str or None
        e.g. ``"the second points are probably in millimetres where metres are expected"``, or None
        when the scale is no known unit ratio.
    """
    if not np.isfinite(scale) or scale <= 0:
        return None
    for ratio, text in _UNIT_RATIOS:
        if abs(np.log(scale / ratio)) < 0.03:
            return text.format(a=dst, b=src)
        if abs(np.log(scale * ratio)) < 0.03:
            return text.format(a=src, b=dst)
    return None


def umeyama(src, dst, with_scale: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity ``dst ≈ s R src + t`` between paired points (Umeyama 1991).

    Parameters
    ----------
    src, dst : (N, 3) array_like
        Paired points, N ≥ 3 not collinear.
    with_scale : bool
        Estimate the scale s (else s = 1: the Kabsch rigid fit).

    Returns
    -------
    R : (3, 3) array
        Proper rotation (det +1, reflections excluded).
    t : (3,) array
    s : float
    """
    a, b = np.asarray(src, float), np.asarray(dst, float)
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    A, B = a - ma, b - mb
    n = len(a)
    C = B.T @ A / n
    U, S, Vt = np.linalg.svd(C)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    var_a = float(np.sum(A ** 2) / n)
    s = float(np.trace(np.diag(S) @ D) / var_a) if with_scale and var_a > 0 else 1.0
    t = mb - s * R @ ma
    return R, t, s


def _check_pairs(src, dst, where: str, min_points: int = 3):
    a, b = np.asarray(src, float), np.asarray(dst, float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise DataError(f"Point sets have shapes {a.shape} and {b.shape}; expected two (N, 3) "
                        "arrays of paired points.", where=where,
                        fix="pass one row per point, x y z in m, in the same order in both sets.")
    bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1) | ~np.all(np.isfinite(b), axis=1))
    if bad.size:
        raise DataError(f"Points {bad.tolist()} are not finite (NaN: a drop-out?).", where=where,
                        fix="remove those rows (or re-measure them).")
    if len(a) < min_points:
        raise DataError(f"{len(a)} point pairs; a frame needs at least {min_points}.", where=where,
                        fix="measure more reference points (4–6 spread over the cell are usual).")
    for name, P in (("first", a), ("second", b)):
        sv = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
        if sv[0] < 1e-9 or sv[1] < 1e-3 * sv[0]:
            raise DataError(f"The {name} point set is (nearly) collinear: the rotation about their "
                            "line is undetermined.", where=where,
                            fix="use reference points that span a plane (not in a line).")
    return a, b


def _registration_cov(points_b: np.ndarray, T: np.ndarray, sigma: float) -> np.ndarray:
    """Covariance of a rigid registration a→b from isotropic noise σ on the points (right pert.)."""
    # left perturbation in b: δ(dst) = ρ − [q]× φ  →  J_k = [I, −[q_k]×]
    J = np.vstack([np.hstack([np.eye(3), -hat(q)]) for q in points_b])
    left = sigma ** 2 * np.linalg.inv(J.T @ J)
    Adi = adjoint(se3.inverse(T))
    return Adi @ left @ Adi.T


def register_points(src, dst, name: str = "src2dst", *, sigma: float | None = None,
                    scale_tol: float = 5e-4, method: str = "umeyama",
                    labels=None) -> FrameEstimate:
    """The frame src→dst from paired points (rigid Umeyama), with a scale check.

    The similarity scale s is estimated first. ``s`` near 1000, 1/1000, 25.4 ... is a unit
    mistake and raises; another ``|s − 1| > scale_tol`` is a warning (a tracker's weather
    compensation, thermal growth of the part, or points paired wrongly). The frame itself is the
    rigid fit (s = 1).

    Parameters
    ----------
    src : (N, 3) array_like
        Points in frame src (e.g. measured by the tracker), m.
    dst : (N, 3) array_like
        The same points in frame dst (e.g. world/CAD coordinates), m.
    name : str
        Frame name ``src2dst``, e.g. ``"tracker2world"``.
    sigma : float, optional
        Stated σ per axis of the points, m. The covariance uses ``max(σ, σ̂)``, σ̂ from the
        residuals (3N − 6 degrees of freedom).
    scale_tol : float
        Relative scale deviation that triggers a warning.
    labels : list of str, optional
        Point names for messages (default ``"point k"``).

    Returns
    -------
    FrameEstimate
        ``info``: ``scale``, ``scale_ppm``, ``sigma_hat_m``, ``max_residual_mm``, ``worst``.

    Raises
    ------
    DataError
        Bad shapes, fewer than 3 points, collinear points, or a scale that is a unit mistake
        (the message names the likely units).
    """
    a, b = _check_pairs(src, dst, f"register_points({name})")
    labels = list(labels) if labels is not None else [f"point {k}" for k in range(len(a))]
    R, t, s = umeyama(a, b, with_scale=True)
    hint = unit_hint(s, "the first points (src)", "the second points (dst)")
    if hint is not None or not (0.5 < s < 2.0):
        raise DataError(f"The two point sets differ in scale by a factor {s:.6g}: "
                        f"{hint or 'they are not in the same units, or not paired'}.",
                        where=f"register_points({name})",
                        fix="convert both sets to metres at the reader (calibkit works in SI), "
                            "and check the points are listed in the same order.")
    R, t, _ = umeyama(a, b, with_scale=False)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    res = b - (a @ R.T + t)
    dof = 3 * len(a) - 6
    sig_hat = float(np.sqrt(np.sum(res ** 2) / dof)) if dof > 0 else float("nan")
    sig = max(sigma or 0.0, sig_hat if np.isfinite(sig_hat) else 0.0)
    warn = []
    if abs(s - 1.0) > scale_tol:
        warn.append(f"{name}: the point sets differ in scale by {(s - 1) * 1e6:+.0f} ppm "
                    f"({(s - 1) * 1e3:+.3f} mm per m): check the tracker's weather compensation "
                    "and the part's temperature, or a wrongly paired point.")
    norms = np.linalg.norm(res, axis=1)
    worst = int(np.argmax(norms))
    if sigma and dof > 0 and sig_hat > 3 * sigma:
        warn.append(f"{name}: residuals ({sig_hat * 1e3:.3f} mm per axis) are over 3× the stated "
                    f"σ ({sigma * 1e3:.3f} mm); the worst is {labels[worst]} "
                    f"({norms[worst] * 1e3:.3f} mm): re-measure it or check its CAD value.")
    for w in warn:
        warnings.warn(w, FrameWarning, stacklevel=2)
    cov = _registration_cov(b, T, sig) if sig > 0 else np.zeros((6, 6))
    return FrameEstimate(name, T, cov, method=method, residuals=res, warnings=warn,
                         info={"scale": s, "scale_ppm": (s - 1) * 1e6, "sigma_hat_m": sig_hat,
                               "max_residual_mm": float(norms.max() * 1e3),
                               "worst": labels[worst], "n_points": len(a)})


def base_from_tracker(flange2base, p_tracker, smr2flange=None, *, sigma: float | None = None,
                      scale_tol: float = 5e-4, max_iter: int = 50) -> FrameEstimate:
    """tracker2base from an SMR on the flange measured by the tracker at several robot poses.

    Solves ``flange2base_k · s = tracker2base · p_k`` for the tracker frame and (unless given)
    the SMR's position ``s`` on the flange: a closed-form Umeyama start, alternation, then
    Gauss–Newton on all 9 unknowns. The scale of the registration is checked as in
    :func:`register_points`.

    Parameters
    ----------
    flange2base : (N, 4, 4) array
        Flange poses from the robot model at the measured joints.
    p_tracker : (N, 3) array
        SMR centre measured in the tracker frame, m.
    smr2flange : (3,) array_like, optional
        SMR position on the flange if known (a calibrated nest), m; estimated otherwise.
    sigma : float, optional
        Stated σ per axis of the points (tracker + robot accuracy), m.

    Returns
    -------
    FrameEstimate
        ``tracker2base``; ``info`` has ``smr2flange_m``, ``scale``, ``sigma_hat_m``.

    Raises
    ------
    DataError
        Fewer than 4 poses, collinear SMR positions, a unit mistake (scale far from 1), or no
        convergence.
    """
    F = np.asarray(flange2base, float)
    p = np.asarray(p_tracker, float)
    if F.ndim != 3 or F.shape[1:] != (4, 4) or p.shape != (len(F), 3):
        raise DataError(f"flange2base has shape {F.shape} and p_tracker {p.shape}; expected "
                        "(N, 4, 4) and (N, 3).", where="base_from_tracker",
                        fix="pass one flange pose and one tracker point per robot pose.")
    est_smr = smr2flange is None
    if len(F) < (4 if est_smr else 3):
        raise DataError(f"{len(F)} poses; tracker2base with the SMR offset needs at least 4 "
                        "(8 or more spread over the workspace are usual).",
                        where="base_from_tracker", fix="measure more robot poses.")
    s_off = np.zeros(3) if est_smr else np.asarray(smr2flange, float).reshape(3)
    q_base = F[:, :3, 3] + np.einsum("nij,j->ni", F[:, :3, :3], s_off)
    _check_pairs(p, q_base, "base_from_tracker")
    _, _, scale0 = umeyama(p, q_base, with_scale=True)
    hint = unit_hint(scale0, "the tracker points", "the robot's flange positions")
    if hint is not None or not (0.5 < scale0 < 2.0):
        raise DataError(f"The tracker points and the robot's flange positions differ in scale by "
                        f"a factor {scale0:.6g}: "
                        f"{hint or 'they are not in the same units, or not paired'}.",
                        where="base_from_tracker",
                        fix="convert the tracker export to metres at the reader, and check the "
                            "rows pair with the joint readings.")
    # alternation: tracker2base by Kabsch, then the SMR offset by linear least squares
    R, t, _ = umeyama(p, q_base, with_scale=False)
    if est_smr:
        A = F[:, :3, :3].reshape(-1, 3)
        for _ in range(10):
            rhs = (p @ R.T + t - F[:, :3, 3]).reshape(-1)
            s_off = np.linalg.lstsq(A, rhs, rcond=None)[0]
            q_base = F[:, :3, 3] + np.einsum("nij,j->ni", F[:, :3, :3], s_off)
            R, t, _ = umeyama(p, q_base, with_scale=False)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t

    def residual(T, s_off):
        return F[:, :3, 3] + np.einsum("nij,j->ni", F[:, :3, :3], s_off) - (p @ T[:3, :3].T
                                                                           + T[:3, 3])

    converged = False
    for _ in range(max_iter):
        r = residual(T, s_off)
        qk = p @ T[:3, :3].T + T[:3, 3]
        # r = F s + f − (exp(ξ) T p): ∂/∂ρ = −I, ∂/∂φ = [q]×, ∂/∂s = R_k
        J = np.concatenate([np.broadcast_to(-np.eye(3), (len(F), 3, 3)),
                            np.array([hat(x) for x in qk]),
                            F[:, :3, :3] if est_smr else np.zeros((len(F), 3, 0))], axis=2)
        Jm = J.reshape(-1, J.shape[2])
        dx = -np.linalg.lstsq(Jm, r.reshape(-1), rcond=None)[0]
        T = exp6(dx[:6]) @ T
        if est_smr:
            s_off = s_off + dx[6:9]
        if np.linalg.norm(dx) < 1e-12:
            converged = True
            break
    if not converged and np.linalg.norm(dx) > 1e-9:
        raise DataError("The tracker-to-base registration did not converge.",
                        where="base_from_tracker",
                        fix="check the tracker points pair with the joint readings (same order, "
                            "no drop-outs) and the poses spread over the workspace.")
    r = residual(T, s_off)
    n_unk = 9 if est_smr else 6
    dof = 3 * len(F) - n_unk
    sig_hat = float(np.sqrt(np.sum(r ** 2) / dof)) if dof > 0 else float("nan")
    sig = max(sigma or 0.0, sig_hat if np.isfinite(sig_hat) else 0.0)
    cov_left = sig ** 2 * np.linalg.pinv(Jm.T @ Jm)
    Adi = adjoint(se3.inverse(T))
    cov = Adi @ cov_left[:6, :6] @ Adi.T
    q_fit = F[:, :3, 3] + np.einsum("nij,j->ni", F[:, :3, :3], s_off)
    _, _, scale = umeyama(p, q_fit, with_scale=True)
    warn = []
    if abs(scale - 1.0) > scale_tol:
        warn.append(f"tracker2base: tracker and robot differ in scale by {(scale - 1) * 1e6:+.0f} "
                    "ppm: check the tracker's weather compensation, or the robot model (a "
                    "calibrated model absorbs the arm's thermal growth).")
    for w in warn:
        warnings.warn(w, FrameWarning, stacklevel=2)
    info = {"scale": scale, "scale_ppm": (scale - 1) * 1e6, "sigma_hat_m": sig_hat,
            "smr2flange_m": s_off, "smr_estimated": est_smr, "n_points": len(F),
            "max_residual_mm": float(np.max(np.linalg.norm(r, axis=1)) * 1e3)}
    if est_smr:
        info["smr2flange_std_m"] = np.sqrt(np.diag(cov_left[6:9, 6:9]))
    return FrameEstimate("tracker2base", T, cov, method="tracker, SMR on the flange",
                         residuals=r, warnings=warn, info=info)


# ----------------------------------------------------------------------------- 3-point frames
def _frame_axes(o, x, y):
    ex = x - o
    ex = ex / np.linalg.norm(ex)
    ez = np.cross(ex, y - o)
    ez = ez / np.linalg.norm(ez)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([ex, np.cross(ez, ex), ez])
    T[:3, 3] = o
    return T


def frame_from_3_points(origin, x_point, xy_point, name: str = "wobj2base", *,
                        point_sigma: float | None = None, up=None,
                        ortho_tol_deg: float | None = None, min_distance: float = 0.02,
                        min_angle_deg: float = 10.0, point_cov=None) -> FrameEstimate:
    """The 3-point (user / work-object) frame: origin, a point on +X, a point in the +XY plane.

    X points from ``origin`` to ``x_point``; Z is normal to the plane of the three points, on the
    side that makes ``xy_point`` have positive y; Y = Z × X.

    Parameters
    ----------
    origin, x_point, xy_point : (3,) array_like
        The touched points in the parent frame (e.g. base), m.
    name : str
        ``child2parent``, e.g. ``"wobj2base"`` or ``"world2base"``.
    point_sigma : float, optional
        σ per axis of each touched point, m (touch accuracy ⊕ robot accuracy); gives the covariance.
    up : (3,) array_like, optional
        A direction in the parent frame that the frame's +Z must point to (e.g. the base's +Z for
        a fixture on a table). A frame whose Z comes out the other way is refused as left-handed
        with respect to what was intended (X and Y points swapped).
    ortho_tol_deg : float, optional
        When the third point is meant to lie on the +Y *axis* (marks at right angles), the angle
        between OX and OY must be 90° within this tolerance, else a warning (not square, or a
        mark touched wrongly).
    min_distance : float
        Shortest acceptable distance of the X and XY points from the origin, m.
    min_angle_deg : float
        Smallest acceptable angle between OX and O-XY (collinear points give no plane).
    point_cov : (9, 9) array_like, optional
        Full covariance of the 9 coordinates (instead of ``point_sigma``), m².

    Returns
    -------
    FrameEstimate
        ``info``: ``angle_xy_deg`` (angle between OX and O-XY), ``non_orthogonality_deg``,
        ``distances_mm``.

    Raises
    ------
    DataError
        Non-finite points, points too close together, collinear points, or a left-handed result
        with respect to ``up``.
    """
    pts = [np.asarray(v, float).reshape(3) for v in (origin, x_point, xy_point)]
    where = f"frame_from_3_points({name})"
    if not all(np.all(np.isfinite(v)) for v in pts):
        raise DataError("A point of the 3-point frame is not finite.", where=where,
                        fix="touch the three points again.")
    o, x, y = pts
    dx, dy = np.linalg.norm(x - o), np.linalg.norm(y - o)
    for label, d in (("+X", dx), ("XY-plane", dy)):
        if d < min_distance:
            raise DataError(f"The {label} point is only {d * 1e3:.2f} mm from the origin.",
                            where=where, fix=f"touch points at least {min_distance * 1e3:.0f} mm "
                            "apart (further apart gives a more accurate frame).")
    ang = float(np.degrees(np.arccos(np.clip((x - o) @ (y - o) / (dx * dy), -1, 1))))
    if min(ang, 180 - ang) < min_angle_deg:
        raise DataError(f"The three points are (nearly) collinear: the XY point is {ang:.2f}° from "
                        "the X axis, so the plane (and Z) is undetermined.", where=where,
                        fix="touch the third point well off the X line (ideally on the +Y axis).")
    T = _frame_axes(o, x, y)
    warn = []
    if up is not None:
        u = np.asarray(up, float).reshape(3)
        if T[:3, 2] @ u < 0:
            raise DataError("These three points give a frame whose +Z points away from the 'up' "
                            "direction: it is left-handed with respect to the intended frame "
                            "(the X and XY points are probably swapped).", where=where,
                            fix="touch the origin, then a point on +X, then a point on the +Y "
                                "side, as seen from above (or pass up=None).")
    non_ortho = ang - 90.0
    if ortho_tol_deg is not None and abs(non_ortho) > ortho_tol_deg:
        warn.append(f"{name}: the Y point is {ang:.3f}° from the X axis, {non_ortho:+.3f}° off "
                    f"square (tolerance {ortho_tol_deg}°): the marks are not at right angles, or "
                    "one was touched wrongly; the frame uses the plane, X exactly.")
    if point_cov is not None:
        C = np.asarray(point_cov, float)
    elif point_sigma is not None:
        C = float(point_sigma) ** 2 * np.eye(9)
    else:
        C = np.zeros((9, 9))
    J = np.zeros((6, 9))
    v0 = np.concatenate(pts)
    Tinv = se3.inverse(T)
    h = 1e-7
    for k in range(9):
        v = v0.copy()
        v[k] += h
        Tp = _frame_axes(v[:3], v[3:6], v[6:])
        v[k] -= 2 * h
        Tm = _frame_axes(v[:3], v[3:6], v[6:])
        J[:, k] = (log6(Tinv @ Tp) - log6(Tinv @ Tm)) / (2 * h)
    for w in warn:
        warnings.warn(w, FrameWarning, stacklevel=2)
    return FrameEstimate(name, T, J @ C @ J.T, method="3-point (origin, +X, +XY plane)",
                         residuals=None, warnings=warn,
                         info={"angle_xy_deg": ang, "non_orthogonality_deg": non_ortho,
                               "distances_mm": [dx * 1e3, dy * 1e3],
                               "point_sigma_m": point_sigma})


def frame_from_points_touched(points, name: str = "wobj2base", **kwargs) -> FrameEstimate:
    """:func:`frame_from_3_points` from a (3, 3) array of touched points (origin, +X, +XY)."""
    P = np.asarray(points, float)
    if P.shape != (3, 3):
        raise DataError(f"The 3-point method needs exactly 3 points, got shape {P.shape}.",
                        where=f"frame_from_points_touched({name})",
                        fix="touch the origin, a point on +X and a point in the +XY plane.")
    return frame_from_3_points(P[0], P[1], P[2], name, **kwargs)


# ----------------------------------------------------------------------------- the chain
class FrameChain:
    """A chain of frames from a root to a leaf, e.g. world → base → work object → TCP.

    Parameters
    ----------
    links : list of FrameEstimate
        In order from the root: ``[base2world, wobj2base, tcp2wobj, ...]``; each link's child
        frame is the next link's parent. Pure uncertainty terms (a transform of identity whose
        covariance is an error acting in the leaf's frame, e.g. "robot accuracy") are links too:
        give them a name without "2" (e.g. ``"robot accuracy"``).

    Notes
    -----
    First-order propagation with independent links; checked against Monte Carlo in the tests.
    """

    def __init__(self, links):
        self.links = list(links)
        if not self.links:
            raise CalibkitError("A frame chain needs at least one link.", where="FrameChain")
        prev = None
        for L in self.links:
            parts = _parse_name(L.name)
            if parts and prev and parts[1] != prev:
                raise CalibkitError(f"Link {L.name} does not continue the chain: the previous "
                                    f"link ends in frame {prev!r}.", where="FrameChain",
                                    fix="order the links root first, each child2parent.")
            if parts:
                prev = parts[0]

    @property
    def names(self) -> list[str]:
        return [L.name for L in self.links]

    def transform(self) -> np.ndarray:
        """Leaf→root transform (4, 4)."""
        T = np.eye(4)
        for L in self.links:
            T = T @ L.T
        return T

    def _jacobians(self, p_leaf):
        """Per link: (3, 6) Jacobian of the leaf point's root position w.r.t. that link's ξ."""
        p_leaf = np.asarray(p_leaf, float).reshape(3)
        out = []
        prefix = np.eye(4)
        for i, L in enumerate(self.links):
            suffix = np.eye(4)
            for M in self.links[i + 1:]:
                suffix = suffix @ M.T
            p_i = suffix[:3, :3] @ p_leaf + suffix[:3, 3]  # point in link i's child frame
            R = (prefix @ L.T)[:3, :3]
            out.append(R @ np.hstack([np.eye(3), -hat(p_i)]))
            prefix = prefix @ L.T
        return out

    def point_cov(self, p_leaf=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Covariance (3, 3) in the root frame of a point given in the leaf frame, m²."""
        return sum(J @ L.cov @ J.T for J, L in zip(self._jacobians(p_leaf), self.links))

    def leaf(self) -> FrameEstimate:
        """The composed leaf→root frame with its 6×6 covariance."""
        out = None
        for L in self.links:
            L2 = L if _parse_name(L.name) else FrameEstimate("x2x", L.T, L.cov)
            out = L2 if out is None else _compose_loose(out, L2)
        root = next((_parse_name(L.name)[1] for L in self.links if _parse_name(L.name)), "root")
        leafn = next((_parse_name(L.name)[0] for L in reversed(self.links)
                      if _parse_name(L.name)), "leaf")
        return FrameEstimate(f"{leafn}2{root}", out.T, out.cov, method="frame chain")

    def budget(self, p_leaf=(0.0, 0.0, 0.0)):
        """Error budget at a point of the leaf frame: what each link contributes.

        Parameters
        ----------
        p_leaf : (3,) array_like
            The point in the leaf frame (default its origin, e.g. the TCP), m.

        Returns
        -------
        pandas.DataFrame
            One row per link plus ``total``: ``link``, ``std_mm`` (1σ radial at the point),
            ``share_pct`` (share of the total variance), ``frame_std_mm``, ``frame_std_deg``
            (the link's own uncertainty), ``method``.
        """
        import pandas as pd

        rows, total = [], 0.0
        for J, L in zip(self._jacobians(p_leaf), self.links):
            v = float(np.trace(J @ L.cov @ J.T))
            total += v
            rows.append({"link": L.name, "std_mm": np.sqrt(max(v, 0.0)) * 1e3, "var": v,
                         "frame_std_mm": L.std_mm, "frame_std_deg": L.std_deg,
                         "method": L.method})
        for r in rows:
            r["share_pct"] = 100.0 * r.pop("var") / total if total > 0 else 0.0
        rows.append({"link": "total", "std_mm": np.sqrt(total) * 1e3, "share_pct": 100.0,
                     "frame_std_mm": np.nan, "frame_std_deg": np.nan, "method": "RSS"})
        return pd.DataFrame(rows)[["link", "std_mm", "share_pct", "frame_std_mm",
                                   "frame_std_deg", "method"]]

    def sample_points(self, rng: np.random.Generator, n: int, p_leaf=(0.0, 0.0, 0.0)):
        """Monte Carlo: ``n`` root-frame positions of the leaf point with every link perturbed."""
        p = np.append(np.asarray(p_leaf, float), 1.0)
        draws = [L.sample(rng, n) for L in self.links]
        out = np.empty((n, 3))
        for k in range(n):
            T = np.eye(4)
            for d in draws:
                T = T @ d[k]
            out[k] = (T @ p)[:3]
        return out


def teaching_chain(base2world: FrameEstimate, wobj2base: FrameEstimate, target2wobj,
                   tcp2flange: FrameEstimate | None = None,
                   robot_sigma: float | None = None) -> FrameChain:
    """The chain world → base → work object → TCP of a program point, with its error sources.

    Parameters
    ----------
    base2world, wobj2base : FrameEstimate
    target2wobj : (4, 4) array_like or (3,) array_like
        The programmed TCP pose (or point) in the work object.
    tcp2flange : FrameEstimate, optional
        The TCP with its covariance (:func:`calibkit.tcp.tcp_frame`); enters as the link
        "TCP calibration" (its error acts in the TCP frame at the target).
    robot_sigma : float, optional
        The robot's positioning accuracy, σ per axis, m; enters as the link "robot accuracy".

    Returns
    -------
    FrameChain
        Links ``base2world``, ``wobj2base``, ``tcp2wobj`` (exact), then the error terms.
    """
    P = np.asarray(target2wobj, float)
    if P.shape == (3,):
        P = se3.trans(P)
    links = [base2world, wobj2base, FrameEstimate("tcp2wobj", P, method="program point")]
    if robot_sigma is not None:
        links.append(FrameEstimate("robot accuracy", np.eye(4),
                                   np.diag([float(robot_sigma) ** 2] * 3 + [0.0] * 3),
                                   method="positioning accuracy of the model in use"))
    if tcp2flange is not None:
        links.append(FrameEstimate("TCP calibration", np.eye(4), tcp2flange.cov,
                                   method=tcp2flange.method))
    return FrameChain(links)


def _compose_loose(a: FrameEstimate, b: FrameEstimate) -> FrameEstimate:
    Ad = adjoint(se3.inverse(b.T))
    return FrameEstimate("x2x", a.T @ b.T, Ad @ a.cov @ Ad.T + b.cov)


def portability_check(teach_wobj, touch, land, fixture, moved) -> dict:
    """Re-teach only the work object and check every taught point comes back.

    The program's points are taught by touching the fixture's features and stored in the work
    object taught on ``fixture``. The fixture is then moved; the points are driven to (a) with the
    old work object and (b) with the work object re-taught by three touches on the moved fixture.
    The true tip is compared with the true features of the moved fixture.

    Parameters
    ----------
    teach_wobj : callable(fixture) -> FrameEstimate
        Touches the fixture's three marks and returns ``wobj2base`` (e.g.
        :meth:`calibkit.sim.touch.TouchOperator.teach_wobj`).
    touch : callable((K, 3) true points in base) -> (K, 3) taught points in base
        Touches each point and returns the controller's TCP position (model and TCP) there.
    land : callable((K, 3) points in base) -> (K, 3) true tip positions in base
        Drives the robot's TCP to the given points (through the controller's model and TCP) and
        returns where the true tip lands (e.g. :meth:`calibkit.sim.touch.TouchOperator.land`).
    fixture, moved : calibkit.sim.touch.VirtualFixture
        Before and after the move (anything with ``features_in_base()``, (K, 3) m).

    Returns
    -------
    dict
        ``before_mm`` (K,): landing error on the original fixture; ``not_reteached_mm`` (K,):
        after the move with the old work object; ``reteached_mm`` (K,): after re-teaching only the
        work object; their maxima ``*_max_mm``; ``program_wobj_m`` (K, 3) the program points in the
        work object; ``wobj_before`` / ``wobj_after`` (FrameEstimate); ``shift_mm`` and
        ``angle_deg`` of the move as the two work objects see it.
    """
    w0 = teach_wobj(fixture)
    truth0 = fixture.features_in_base()
    taught = np.asarray(touch(truth0), float)
    inv0 = se3.inverse(w0.T)
    prog = taught @ inv0[:3, :3].T + inv0[:3, 3]  # program points, work-object coordinates

    def in_base(w):
        return prog @ w.T[:3, :3].T + w.T[:3, 3]

    before = np.linalg.norm(land(in_base(w0)) - truth0, axis=1)
    truth1 = moved.features_in_base()
    stale = np.linalg.norm(land(in_base(w0)) - truth1, axis=1)
    w1 = teach_wobj(moved)
    after = np.linalg.norm(land(in_base(w1)) - truth1, axis=1)
    d = inv0 @ w1.T
    return {"before_mm": before * 1e3, "not_reteached_mm": stale * 1e3,
            "reteached_mm": after * 1e3, "before_max_mm": float(before.max() * 1e3),
            "not_reteached_max_mm": float(stale.max() * 1e3),
            "reteached_max_mm": float(after.max() * 1e3), "program_wobj_m": prog,
            "wobj_before": w0, "wobj_after": w1,
            "shift_mm": float(np.linalg.norm(w1.T[:3, 3] - w0.T[:3, 3]) * 1e3),
            "angle_deg": float(np.degrees(np.linalg.norm(
                Rotation.from_matrix(d[:3, :3]).as_rotvec())))}
