"""N-point TCP position: the tool offset and the touched point from the flange poses at the touches.

"A bad TCP makes a perfectly calibrated arm look broken." The TCP (``tcp2flange``) is found the
way the field does it: the tool tip touches one fixed point from very different orientations
(4 is the minimum, 5–6 recommended). For touch k with flange pose ``(R_k, p_k)`` from the robot
model at the recorded joints, the tip is at the fixed point ``p``::

    R_k · t + p_k = p      →      [R_k  −I] [t; p] = −p_k          (3 equations per touch)

stacked and solved for the tool offset ``t`` (in the flange frame) and ``p`` (in base) by linear
least squares through the SVD. The SVD also gives the condition number and the direction the
touches determine worst; the covariance of (t, p) is ``σ̂² (AᵀA)⁻¹`` with σ̂ from the residuals.
Touches that are too alike (all about one axis, or from nearly one orientation) are refused with
a message that says how to fix them; a touch far off the others is named (leave-one-out test).

The fit uses the controller's model (nominal or calibrated,
:class:`~calibkit.controller.ControllerModel`), so on the virtual cell the TCP error
honestly includes the kinematic error.

Shapes and units: flange poses (N, 4, 4), m; the covariance (6, 6) of (t, p), m²; results carry
``_mm`` / ``_deg`` where they are for reading.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.core.frames import FrameWarning, hat

if TYPE_CHECKING:  # only for the annotation of TcpResult.with_orientation
    from calibkit.steps.tcp_frames.orientation import OrientationResult


class TcpWarning(FrameWarning):
    """A TCP result is usable but suspicious (duplicate touches, an outlier, weak geometry)."""


@dataclass
class TcpResult:
    """Outcome of :func:`tcp_from_touches`. Lengths m, angles rad unless the name says otherwise.

    Attributes
    ----------
    tcp2flange : (4, 4) array
        Tool centre point in the flange frame (rotation identity until an orientation is set,
        see :meth:`with_orientation`).
    fixed_point : (3,) array
        The touched point in the base frame.
    residuals : (N, 3) array
        Per touch, tip minus fixed point, base frame.
    cov : (6, 6) array
        Covariance of (t, p) (t in the flange frame, p in base), m².
    sigma : float
        a-posteriori σ per axis of a touch, from the residuals (``sqrt(SSR / (3N − 6))``), m.
    singular_values : (6,) array
        Of the design matrix A.
    noise_gain : float
        TCP standard deviation (worst direction) per unit of touch noise (σ per axis).
    weak_axis : (3,) array
        Flange-frame direction in which the touches determine the TCP worst.
    angles_deg : (N, N) array
        Relative rotation angle between every pair of touches.
    loo_mm : (N,) array
        Leave-one-out miss of each touch: how far its tip is from the point fitted without it.
    outlier : int or None
        Index of the touch flagged as an outlier.
    warnings : list of str
    labels : list of str
        Touch names used in messages and tables.
    excluded : list of int
        Touches left out on request (``exclude=``), indices into the original list.
    rotation_cov : (3, 3) array or None
        Covariance of the TCP orientation (right perturbation, rad²) once set.
    orientation_method : str or None
    """

    tcp2flange: np.ndarray
    fixed_point: np.ndarray
    residuals: np.ndarray
    cov: np.ndarray
    sigma: float
    singular_values: np.ndarray
    noise_gain: float
    weak_axis: np.ndarray
    angles_deg: np.ndarray
    loo_mm: np.ndarray
    outlier: int | None
    warnings: list
    labels: list
    flange2base: np.ndarray
    touch_sigma: float | None = None
    excluded: list = field(default_factory=list)
    rotation_cov: np.ndarray | None = None
    orientation_method: str | None = None
    orientation_info: dict = field(default_factory=dict)

    # -- headline numbers
    @property
    def xyz(self) -> np.ndarray:
        """TCP position in the flange frame, m."""
        return self.tcp2flange[:3, 3].copy()

    @property
    def n_touches(self) -> int:
        return int(len(self.residuals))

    @property
    def tcp_cov(self) -> np.ndarray:
        """Covariance (3, 3) of the TCP position in the flange frame, m²."""
        return self.cov[:3, :3].copy()

    @property
    def tcp_std_mm(self) -> float:
        """1σ radial uncertainty of the TCP position (``sqrt(trace Σ_t)``), mm."""
        return float(np.sqrt(max(np.trace(self.cov[:3, :3]), 0.0)) * 1e3)

    @property
    def tcp_std_xyz_mm(self) -> np.ndarray:
        """σ of the TCP along the flange's x, y, z, mm."""
        return np.sqrt(np.clip(np.diag(self.cov[:3, :3]), 0, None)) * 1e3

    @property
    def condition_number(self) -> float:
        s = self.singular_values
        return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")

    @property
    def min_angle_deg(self) -> float:
        """Smallest angle between two touches, degrees."""
        a = self.angles_deg[np.triu_indices(len(self.angles_deg), 1)]
        return float(a.min())

    @property
    def max_angle_deg(self) -> float:
        """Largest angle between two touches (the orientation spread), degrees."""
        a = self.angles_deg[np.triu_indices(len(self.angles_deg), 1)]
        return float(a.max())

    @property
    def residual_mm(self) -> np.ndarray:
        """Length of each touch's residual, mm."""
        return np.linalg.norm(self.residuals, axis=1) * 1e3

    @property
    def verdict(self) -> str:
        """``"ok"`` or ``"warn"`` (refused touch sets raise instead)."""
        return "warn" if self.warnings else "ok"

    @property
    def rotation_std_deg(self) -> float | None:
        """1σ RMS angle of the TCP orientation error, degrees (None before an orientation)."""
        if self.rotation_cov is None:
            return None
        return float(np.degrees(np.sqrt(max(np.trace(self.rotation_cov), 0.0))))

    def tip_cov(self, point_in_tcp=(0.0, 0.0, 0.0), flange_rotation=None) -> np.ndarray:
        """Covariance (3, 3) of a tool point from the TCP's position and orientation uncertainty.

        Parameters
        ----------
        point_in_tcp : (3,) array_like
            A point given in the TCP frame (default the TCP itself; e.g. a spindle's working
            point 50 mm further along the tool's z axis), m.
        flange_rotation : (3, 3) array_like, optional
            Flange orientation in base: the covariance is returned in base; default flange frame.

        Returns
        -------
        (3, 3) array, m²
        """
        R_t = self.tcp2flange[:3, :3]
        d = R_t @ np.asarray(point_in_tcp, float)
        C = self.cov[:3, :3].copy()
        if self.rotation_cov is not None:
            J = -hat(d) @ R_t  # small rotation φ (TCP frame) moves the point by (R_t φ) × d
            C = C + J @ self.rotation_cov @ J.T
        if flange_rotation is not None:
            R = np.asarray(flange_rotation, float)
            C = R @ C @ R.T
        return C

    def tip_effect_mm(self, angle_deg: float = 30.0, point_in_tcp=(0.0, 0.0, 0.0)) -> float:
        """RMS tip displacement expected from the TCP's uncertainty when the tool is reoriented
        about the TCP by ``angle_deg`` (the "rotate about TCP" check's noise floor), mm.

        A TCP error δt moves the tip by ``(R_b − R_a) δt``; averaged over rotation axes
        ⟂ the error this is ``2 sin(θ/2) · |δt|``, so the expected sweep is that times the
        1σ radial TCP uncertainty.
        """
        C = self.tip_cov(point_in_tcp)
        return float(2 * np.sin(np.radians(angle_deg) / 2) * np.sqrt(np.trace(C)) * 1e3)

    def with_orientation(self, orientation: "OrientationResult") -> "TcpResult":
        """A copy whose ``tcp2flange`` has the rotation of ``orientation``."""
        T = self.tcp2flange.copy()
        T[:3, :3] = orientation.R
        out = TcpResult(**{k: getattr(self, k) for k in self.__dataclass_fields__})
        out.tcp2flange = T
        out.rotation_cov = orientation.cov.copy()
        out.orientation_method = orientation.method
        out.orientation_info = orientation.info
        out.warnings = list(self.warnings) + list(orientation.warnings)
        return out

    # -- tables
    def table(self):
        """Per-touch table: residual x/y/z and length (mm), leave-one-out miss (mm), smallest
        angle to another touch (deg), flag.

        Returns
        -------
        pandas.DataFrame, index = touch label
        """
        import pandas as pd

        A = self.angles_deg.copy()
        np.fill_diagonal(A, np.inf)
        r = self.residuals * 1e3
        flag = ["" for _ in range(self.n_touches)]
        if self.outlier is not None:
            flag[self.outlier] = "outlier"
        return pd.DataFrame({"dx_mm": r[:, 0], "dy_mm": r[:, 1], "dz_mm": r[:, 2],
                             "residual_mm": self.residual_mm, "loo_mm": self.loo_mm,
                             "nearest_touch_deg": A.min(axis=1), "flag": flag},
                            index=pd.Index(self.labels, name="touch"))

    def summary(self) -> dict:
        """JSON-ready headline: xyz (mm), std, touches, geometry, verdict, warnings."""
        out = {"tcp_mm": self.xyz * 1e3, "tcp_std_mm": self.tcp_std_mm,
               "tcp_std_xyz_mm": self.tcp_std_xyz_mm, "n_touches": self.n_touches,
               "sigma_mm": self.sigma * 1e3, "max_residual_mm": float(self.residual_mm.max()),
               "condition_number": self.condition_number, "noise_gain": self.noise_gain,
               "min_angle_deg": self.min_angle_deg, "max_angle_deg": self.max_angle_deg,
               "fixed_point_mm": self.fixed_point * 1e3, "outlier": (
                   None if self.outlier is None else self.labels[self.outlier]),
               "excluded": list(self.excluded), "verdict": self.verdict,
               "warnings": list(self.warnings)}
        if self.rotation_cov is not None:
            out["tcp_rpy_deg"] = np.degrees(se3.xyz_rpy_from_matrix(self.tcp2flange)[1])
            out["tcp_rot_std_deg"] = self.rotation_std_deg
            out["orientation_method"] = self.orientation_method
        return out

    def __repr__(self) -> str:
        x = self.xyz * 1e3
        return (f"<TcpResult [{x[0]:.3f}, {x[1]:.3f}, {x[2]:.3f}] mm ± {self.tcp_std_mm:.3f} mm "
                f"from {self.n_touches} touches (min angle {self.min_angle_deg:.0f}°, "
                f"cond {self.condition_number:.1f}), {self.verdict}>")


def relative_angles_deg(R) -> np.ndarray:
    """Pairwise rotation angles (N, N) between rotations R (N, 3, 3), degrees."""
    R = np.asarray(R, float)
    rel = np.einsum("aji,bjk->abik", R, R)  # R_aᵀ R_b
    tr = np.clip((np.trace(rel, axis1=2, axis2=3) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(tr))


def _solve(F):
    """Least squares of the stacked touch equations; returns x, residuals, A, svd."""
    N = len(F)
    A = np.zeros((3 * N, 6))
    A[:, :3] = F[:, :3, :3].reshape(3 * N, 3)
    A[:, 3:] = np.tile(-np.eye(3), (N, 1))
    b = -F[:, :3, 3].reshape(-1)
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    x = Vt.T @ ((U.T @ b) / s) if s[-1] > 1e-12 * s[0] else np.full(6, np.nan)
    res = (A @ x - b).reshape(N, 3) if np.all(np.isfinite(x)) else np.full((N, 3), np.nan)
    return x, res, A, s, Vt


def tcp_from_touches(flange2base, *, touch_sigma: float | None = None, labels=None,
                     exclude=(), min_touches: int = 4, min_spread_deg: float = 15.0,
                     duplicate_deg: float = 10.0, warn_gain: float = 2.0,
                     refuse_gain: float = 8.0, outlier_factor: float = 4.0,
                     outlier_floor: float = 0.2e-3) -> TcpResult:
    """N-point TCP: the tool offset and the touched point from flange poses at the touches.

    Parameters
    ----------
    flange2base : (N, 4, 4) array_like
        Flange poses from the robot model at each touch's joint readings (N ≥ 4).
    touch_sigma : float, optional
        The operator's jog accuracy, σ per axis, m (e.g. 0.05–0.1 mm). Used for the outlier
        test and to judge the residuals; the covariance itself comes from the residuals.
    labels : list of str, optional
        Names of the touches (default ``"T1" …``).
    exclude : iterable of int
        Touches to leave out (e.g. a named outlier after looking at it).
    min_touches : int
        Refuse fewer touches (4, as in the field).
    min_spread_deg : float
        Refuse when the largest angle between two touches is below this (touches from nearly one
        orientation).
    duplicate_deg : float
        Warn about two touches closer than this (they add little).
    warn_gain, refuse_gain : float
        Noise gain (TCP σ along its worst direction per unit of touch σ) above which the result
        is flagged, or refused: the touches do not determine the offset.
    outlier_factor : float
        A touch whose leave-one-out miss is this many standard deviations off is an outlier (σ:
        the larger of ``touch_sigma`` and the residual σ of the other touches).
    outlier_floor : float
        ... and at least this far off, m (so that sub-noise misses are never flagged).

    Returns
    -------
    TcpResult

    Raises
    ------
    DataError
        Fewer than ``min_touches`` touches, non-finite poses, touches too alike to determine the
        offset (the message names the weak direction and what to do).

    Warns
    -----
    TcpWarning
        Duplicate touches, weak geometry, an outlier touch (named), residuals larger than the
        stated jog accuracy. The same messages are in ``result.warnings``.
    """
    F_all = np.asarray(flange2base, dtype=float)
    if F_all.ndim == 2:
        F_all = F_all[None]
    if F_all.ndim != 3 or F_all.shape[1:] != (4, 4):
        raise DataError(f"flange2base has shape {F_all.shape}, expected (N, 4, 4).",
                        where="tcp_from_touches",
                        fix="pass the flange pose of each touch (model.fk of its joint readings).")
    n_all = len(F_all)
    labels_all = list(labels) if labels is not None else [f"T{k + 1}" for k in range(n_all)]
    if len(labels_all) != n_all:
        raise DataError(f"{len(labels_all)} labels for {n_all} touches.", where="tcp_from_touches",
                        fix="give one label per touch.")
    exclude = sorted({int(k) for k in exclude})
    bad = [k for k in exclude if not 0 <= k < n_all]
    if bad:
        raise DataError(f"exclude={bad} is outside the {n_all} touches.", where="tcp_from_touches",
                        fix="give indices 0..N-1.")
    keep = [k for k in range(n_all) if k not in exclude]
    F = F_all[keep]
    labels_k = [labels_all[k] for k in keep]
    nonfinite = [labels_all[k] for k in keep if not np.all(np.isfinite(F_all[k]))]
    if nonfinite:
        raise DataError(f"Touches {nonfinite} have non-finite flange poses.",
                        where="tcp_from_touches", fix="re-record their joint readings.")
    for k, T in zip(labels_k, F):
        if not se3.is_rotation(T[:3, :3], tol=1e-6):
            raise DataError(f"The flange pose of touch {k} is not a rigid transform.",
                            where="tcp_from_touches", fix="pass model.fk(q) poses.")
    N = len(F)
    if N < min_touches:
        raise DataError(f"{N} touches; the N-point TCP needs at least {min_touches} "
                        f"(5–6 recommended).", where="tcp_from_touches",
                        fix="touch the fixed point again from more, very different orientations.")
    angles = relative_angles_deg(F[:, :3, :3])
    iu = np.triu_indices(N, 1)
    spread = float(angles[iu].max())
    if spread < min_spread_deg:
        raise DataError(f"The {N} touches are all from nearly one orientation (largest angle "
                        f"between two is {spread:.1f}°): the tool offset cannot be separated "
                        "from the fixed point.", where="tcp_from_touches",
                        fix="re-touch with the tool tilted 30–60° in different directions and "
                            "rotated about its own axis between touches.")
    x, res, A, s, Vt = _solve(F)
    M = (Vt.T / np.maximum(s, 1e-150 * s[0]) ** 2) @ Vt  # (AᵀA)⁻¹, huge along a null direction
    gain = float(np.sqrt(np.linalg.eigvalsh(M[:3, :3]).max()))
    _, V = np.linalg.eigh(M[:3, :3])
    weak = V[:, -1] * np.sign(V[np.argmax(np.abs(V[:, -1])), -1])
    if not np.all(np.isfinite(x)) or gain > refuse_gain:
        ax = ", ".join(f"{v:+.2f}" for v in weak)
        how = (f"each 0.1 mm of jog error becomes {gain * 0.1:.2f} mm of TCP error"
               if gain < 100 else "the offset along it is not determined at all")
        raise DataError(f"The touches do not determine the TCP along the flange direction [{ax}] "
                        f"(noise gain {gain:.3g}: {how}; condition number "
                        f"{s[0] / max(s[-1], 1e-300):.3g}). The orientations rotate about "
                        "(nearly) one axis.", where="tcp_from_touches",
                        fix="add touches with the tool tilted about a different axis (not only "
                            "rotated about one axis), e.g. 45° towards and away from the robot.")
    dof = 3 * N - 6
    sigma = float(np.sqrt(np.sum(res ** 2) / dof)) if dof > 0 else 0.0
    cov = sigma ** 2 * M
    warn = []
    np.fill_diagonal(angles, 0.0)
    A2 = angles + np.diag(np.full(N, np.inf))
    i, j = np.unravel_index(np.argmin(A2), A2.shape)
    if A2[i, j] < duplicate_deg:
        warn.append(f"Touches {labels_k[i]} and {labels_k[j]} are only {A2[i, j]:.1f}° apart: the "
                    f"second adds little; re-touch one of them from another orientation "
                    f"(≥ 30° from the others).")
    if gain > warn_gain:
        ax = ", ".join(f"{v:+.2f}" for v in weak)
        warn.append(f"Weak touch geometry: noise gain {gain:.1f} along the flange direction "
                    f"[{ax}] (0.1 mm of jog error → {gain * 0.1:.2f} mm of TCP error); spread the "
                    "orientations more (tilt about another axis).")
    # leave-one-out: how far each touch's tip is from the point fitted without it
    loo = np.full(N, np.nan)
    z = np.full(N, np.nan)
    if N - 1 >= 3:
        for k in range(N):
            others = [m for m in range(N) if m != k]
            xk, rk, Ak, sk, _ = _solve(F[others])
            if not np.all(np.isfinite(xk)) or sk[-1] < 1e-9 * sk[0]:
                continue
            miss = F[k, :3, :3] @ xk[:3] + F[k, :3, 3] - xk[3:]
            loo[k] = np.linalg.norm(miss) * 1e3
            Mk = np.linalg.pinv(Ak.T @ Ak)
            Bk = np.hstack([F[k, :3, :3], -np.eye(3)])
            Ck = np.eye(3) + Bk @ Mk @ Bk.T
            dofk = 3 * (N - 1) - 6
            # reference σ: the larger of the stated jog accuracy and what the other touches show
            # (an uncalibrated arm's own error must not make every touch an "outlier")
            s_others = np.sqrt(np.sum(rk ** 2) / dofk) if dofk > 0 else 0.0
            s_ref = max(touch_sigma or 0.0, s_others, 1e-6)
            z[k] = np.sqrt(miss @ np.linalg.solve(Ck, miss) / 3) / s_ref
    outlier = None
    if np.any(np.isfinite(z)):
        k = int(np.nanargmax(z))
        if z[k] > outlier_factor and loo[k] > outlier_floor * 1e3:
            outlier = k
            rest = np.delete(np.linalg.norm(res, axis=1), k)
            warn.append(f"Touch {labels_k[k]} is {loo[k]:.2f} mm off the point the other touches "
                        f"agree on (their residuals are ≤ {rest.max() * 1e3:.2f} mm): re-touch it, "
                        f"or leave it out with exclude=[{keep[k]}].")
    if touch_sigma and sigma > 3 * touch_sigma and outlier is None:
        warn.append(f"The residuals ({sigma * 1e3:.3f} mm per axis) are over 3× the jog accuracy "
                    f"({touch_sigma * 1e3:.3f} mm): check the tool is rigid and tight, the tip is "
                    "sharp, and the robot model (an uncalibrated arm adds its pose-dependent "
                    "error).")
    for msg in warn:
        warnings.warn(msg, TcpWarning, stacklevel=2)
    T = np.eye(4)
    T[:3, 3] = x[:3]
    return TcpResult(T, x[3:].copy(), res, cov, sigma, s, gain, weak, angles, loo, outlier,
                     warn, labels_k, F, touch_sigma, exclude)


def tcp_from_joints(model, q, **kwargs) -> TcpResult:
    """:func:`tcp_from_touches` from joint readings (N, n) and a model with ``flange2base(q)``
    (a :class:`ControllerModel`) or ``fk(q)`` (a :class:`~calibkit.core.kinematics.KinematicModel`)."""
    f = getattr(model, "flange2base", None) or model.fk
    return tcp_from_touches(f(np.atleast_2d(np.asarray(q, float))), **kwargs)
