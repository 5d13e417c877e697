"""Tool centre point: N-point position, orientation, checks and uncertainty.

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

Orientation: the ABB-style *XYZ+Z* and *XYZ+X+Z* methods (jog, without reorienting, from the
reference point to "elongator" points that put the fixed point on the tool's desired +Z / +X
axis), or a direct 6-DoF target measurement; a CAD value can be entered and touch-checked.

Checks: "rotate about TCP" (reorient about the identified TCP and measure the tip's sweep); on
the virtual cell also with a deliberately wrong TCP.

The virtual cell's operator (:class:`calibkit.sim.touch.TouchOperator`) jogs the *true* robot
(pinocchio truth, its own inverse kinematics) until the *true* tip touches the point within a
jog accuracy, and records the controller's joint readings; the fit then uses the controller's
model (nominal or calibrated, :class:`ControllerModel`), so the TCP error honestly includes the
kinematic error.

Units: m and rad inside; results carry ``_mm`` / ``_deg`` where they are for reading.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
import numpy as np
from scipy.spatial.transform import Rotation

from calibkit import se3
from calibkit.errors import CalibkitError, DataError
from calibkit.frames import FrameEstimate, FrameWarning, adjoint, check_frame, hat, log6

__all__ = [
    "TcpResult", "OrientationResult", "ControllerModel", "TcpWarning",
    "tcp_from_touches", "tcp_from_joints", "tcp_orientation", "tcp_from_6dof", "tcp_from_cad",
    "touch_check", "rotate_about_tcp_poses", "tip_sweep", "touch_orientations",
    "relative_angles_deg", "model_for_cell", "tcp_frame", "result_record", "read_joint_readings",
]


class TcpWarning(FrameWarning):
    """A TCP result is usable but suspicious (duplicate touches, an outlier, weak geometry)."""


# ============================================================================ the position fit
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
    (a :class:`ControllerModel`) or ``fk(q)`` (a :class:`~calibkit.kinematics.KinematicModel`)."""
    f = getattr(model, "flange2base", None) or model.fk
    return tcp_from_touches(f(np.atleast_2d(np.asarray(q, float))), **kwargs)


# ============================================================================ orientation
@dataclass
class OrientationResult:
    """Orientation of the TCP frame in the flange frame.

    Attributes
    ----------
    R : (3, 3) array
        Rotation of tcp2flange.
    cov : (3, 3) array
        Covariance of its right perturbation (rad², TCP-frame axes).
    method : str
        ``"xyz+z"``, ``"xyz+x+z"``, ``"6dof"`` or ``"cad"``.
    warnings : list of str
    info : dict
        ``non_orthogonality_deg``, ``reorientation_deg`` (orientation change between the
        reference and the elongator poses), distances.
    """

    R: np.ndarray
    cov: np.ndarray
    method: str
    warnings: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def rpy_deg(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R
        return np.degrees(se3.xyz_rpy_from_matrix(T)[1])

    @property
    def std_deg(self) -> float:
        return float(np.degrees(np.sqrt(max(np.trace(self.cov), 0.0))))


def _orient_from_points(pr, pz, px, Rf):
    z = pr - pz
    z = z / np.linalg.norm(z)
    if px is None:
        x = Rf[:, 0] - (Rf[:, 0] @ z) * z  # XYZ+Z: x follows the flange's x
        if np.linalg.norm(x) < 0.1:
            x = Rf[:, 1] - (Rf[:, 1] @ z) * z
    else:
        x = pr - px
        x = x / np.linalg.norm(x)
        x = x - (x @ z) * z
    x = x / np.linalg.norm(x)
    Rb = np.column_stack([x, np.cross(z, x), z])  # TCP axes in base
    return Rf.T @ Rb


def tcp_orientation(tcp: TcpResult | np.ndarray, flange_ref, flange_z, flange_x=None, *,
                    jog_sigma: float | None = None, ortho_tol_deg: float = 1.0,
                    max_reorientation_deg: float = 0.5, min_distance: float = 0.05):
    """TCP orientation by the XYZ+Z or XYZ+X+Z method.

    From the reference pose (the TCP on the fixed point), the robot is jogged *without
    reorienting* to an elongator pose where the fixed point lies on the desired **+Z** axis of the
    tool (so the tool moved along −Z), and for XYZ+X+Z to one where it lies on the desired **+X**
    axis. In base, ``z = unit(p_ref − p_z)``, ``x = unit(p_ref − p_x)`` made orthogonal to z, and
    ``y = z × x``; with XYZ+Z only, x is the flange's x projected orthogonal to z.

    Parameters
    ----------
    tcp : TcpResult or (3,) array_like
        The TCP position in the flange frame (m).
    flange_ref, flange_z, flange_x : (4, 4) array_like
        Flange poses (model FK of the readings) at the reference and elongator points.
    jog_sigma : float, optional
        Jog accuracy σ per axis at each point, m (default: the TCP fit's σ̂): gives the covariance.
    ortho_tol_deg : float
        Warn when the jogged X and Z directions are further than this from 90°.
    max_reorientation_deg : float
        Refuse when the flange orientation changed more than this between the poses.
    min_distance : float
        Refuse elongator points closer than this to the reference, m (100–200 mm is usual).

    Returns
    -------
    OrientationResult

    Raises
    ------
    DataError
        The tool was reoriented between the poses, or an elongator point is too close.
    """
    t = tcp.xyz if isinstance(tcp, TcpResult) else np.asarray(tcp, float).reshape(3)
    if jog_sigma is None:
        jog_sigma = tcp.sigma if isinstance(tcp, TcpResult) else 0.0
    Fs = {"reference": np.asarray(flange_ref, float), "elongator Z": np.asarray(flange_z, float)}
    if flange_x is not None:
        Fs["elongator X"] = np.asarray(flange_x, float)
    for nm, T in Fs.items():
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise DataError(f"The {nm} flange pose is not a finite 4x4 matrix.",
                            where="tcp_orientation", fix="pass model.fk(q)[0] of its readings.")
    Rf = Fs["reference"][:3, :3]
    reo = {}
    for nm, T in Fs.items():
        ang = float(np.degrees(np.linalg.norm(Rotation.from_matrix(Rf.T @ T[:3, :3]).as_rotvec())))
        reo[nm] = ang
        if ang > max_reorientation_deg:
            raise DataError(f"The tool was reoriented by {ang:.2f}° between the reference and the "
                            f"{nm} pose.", where="tcp_orientation",
                            fix="jog linearly (base or tool frame) without rotating, from the "
                                "reference point to the elongator point.")
    p = {nm: T[:3, :3] @ t + T[:3, 3] for nm, T in Fs.items()}
    dists = {nm: float(np.linalg.norm(p["reference"] - v)) for nm, v in p.items()
             if nm != "reference"}
    for nm, d in dists.items():
        if d < min_distance:
            raise DataError(f"The {nm} point is only {d * 1e3:.1f} mm from the reference point.",
                            where="tcp_orientation", fix=f"jog at least {min_distance * 1e3:.0f} "
                            "mm along the axis (the angle error is jog error / distance).")
    px = p.get("elongator X")
    R = _orient_from_points(p["reference"], p["elongator Z"], px, Rf)
    warn, info = [], {"reorientation_deg": reo, "distances_mm": {k: v * 1e3 for k, v in
                                                                 dists.items()}}
    if px is not None:
        zb = p["reference"] - p["elongator Z"]
        xb = p["reference"] - px
        ang = float(np.degrees(np.arccos(np.clip(zb @ xb / np.linalg.norm(zb) / np.linalg.norm(xb),
                                                 -1, 1))))
        info["non_orthogonality_deg"] = ang - 90.0
        if abs(ang - 90.0) > ortho_tol_deg:
            warn.append(f"The jogged X and Z directions are {ang:.2f}° apart, {ang - 90:+.2f}° "
                        f"off square (tolerance {ortho_tol_deg}°): Z is kept and X is squared to "
                        "it; check the elongator X point.")
    # covariance: numerical Jacobian of the orientation w.r.t. the three jogged points
    keys = list(p)
    v0 = np.concatenate([p[k] for k in keys])
    J = np.zeros((3, v0.size))
    h = 1e-7

    def orient(v):
        pts = {k: v[3 * i: 3 * i + 3] for i, k in enumerate(keys)}
        return _orient_from_points(pts["reference"], pts["elongator Z"], pts.get("elongator X"), Rf)

    for k in range(v0.size):
        vp, vm = v0.copy(), v0.copy()
        vp[k] += h
        vm[k] -= h
        J[:, k] = (Rotation.from_matrix(R.T @ orient(vp)).as_rotvec()
                   - Rotation.from_matrix(R.T @ orient(vm)).as_rotvec()) / (2 * h)
    cov = jog_sigma ** 2 * J @ J.T
    for msg in warn:
        warnings.warn(msg, TcpWarning, stacklevel=2)
    method = "xyz+x+z" if px is not None else "xyz+z"
    info["jog_sigma_m"] = jog_sigma
    return OrientationResult(R, cov, method, warn, info)


def tcp_from_6dof(flange2base, target2tracker, tracker2base, target2tcp=None, *,
                  tracker2base_cov=None):
    """TCP pose from a 6-DoF target (e.g. a tracker's T-Probe/T-Mac) on the tool.

    Each pose gives ``tcp2flange_k = flange2base_k⁻¹ · tracker2base · target2tracker_k ·
    target2tcp⁻¹``; the estimate is their mean on SE(3) and its covariance the scatter over the
    number of poses (plus the tracker frame's own uncertainty, if given).

    Parameters
    ----------
    flange2base : (N, 4, 4) array_like
        Flange poses from the robot model.
    target2tracker : (N, 4, 4) array_like
        Measured target poses in the tracker frame.
    tracker2base : (4, 4) array_like or FrameEstimate
        The tracker frame (e.g. from :func:`calibkit.frames.base_from_tracker`).
    target2tcp : (4, 4) array_like, optional
        The target's pose on the tool relative to the TCP (the probe adapter's calibration);
        default identity (target frame = TCP frame).
    tracker2base_cov : (6, 6) array_like, optional
        Covariance of tracker2base (taken from the FrameEstimate when one is given).

    Returns
    -------
    FrameEstimate
        ``tcp2flange`` with covariance; ``info``: ``scatter_mm``, ``scatter_deg`` (RMS of the
        per-pose estimates about the mean) and ``n_poses``.
    """
    if isinstance(tracker2base, FrameEstimate):
        tracker2base_cov = tracker2base.cov if tracker2base_cov is None else tracker2base_cov
        tracker2base = tracker2base.T
    F = np.asarray(flange2base, float).reshape(-1, 4, 4)
    M = np.asarray(target2tracker, float).reshape(-1, 4, 4)
    if len(F) != len(M) or len(F) < 2:
        raise DataError(f"{len(F)} flange poses and {len(M)} target poses; need at least 2 "
                        "pairs.", where="tcp_from_6dof", fix="measure the target at 3+ poses.")
    ok = np.all(np.isfinite(M.reshape(len(M), -1)), axis=1)
    if not ok.all():
        raise DataError(f"Target poses {np.flatnonzero(~ok).tolist()} are not finite "
                        "(drop-outs).", where="tcp_from_6dof", fix="remove those poses.")
    G = np.eye(4) if target2tcp is None else check_frame(target2tcp, "target2tcp")
    B = np.asarray(tracker2base, float)
    X = se3.inverse(F) @ B @ M @ se3.inverse(G)
    rot = Rotation.from_matrix(X[:, :3, :3]).mean()
    T = np.eye(4)
    T[:3, :3] = rot.as_matrix()
    T[:3, 3] = X[:, :3, 3].mean(axis=0)
    xi = np.array([log6(se3.inverse(T) @ x) for x in X])
    n = len(X)
    cov = np.cov(xi.T, ddof=1) / n if n > 1 else np.zeros((6, 6))
    if tracker2base_cov is not None:
        # B·exp(ξ)·Y = B·Y·exp(Ad(Y⁻¹) ξ), Y = tcp2tracker: a tracker-frame error moves every
        # per-pose estimate by Ad(tracker2tcp_k) ξ; the mean by their average
        A = np.mean([adjoint(se3.inverse(M[k] @ se3.inverse(G))) for k in range(n)], axis=0)
        cov = cov + A @ np.asarray(tracker2base_cov, float) @ A.T
    info = {"scatter_mm": float(np.sqrt(np.mean(np.sum(xi[:, :3] ** 2, axis=1))) * 1e3),
            "scatter_deg": float(np.degrees(np.sqrt(np.mean(np.sum(xi[:, 3:] ** 2, axis=1))))),
            "n_poses": n}
    return FrameEstimate("tcp2flange", T, cov, method="6-DoF target", residuals=None, info=info)


def tcp_from_cad(xyz, rpy=(0.0, 0.0, 0.0), matrix=None) -> np.ndarray:
    """A CAD / drawing TCP value as a checked tcp2flange (4, 4).

    Parameters
    ----------
    xyz : (3,) array_like
        TCP position on the flange, m (convert mm from the drawing at the edge).
    rpy : (3,) array_like
        URDF roll-pitch-yaw, rad.
    matrix : (4, 4) array_like, optional
        Give the full matrix instead (checked: orthonormal, right-handed).

    Raises
    ------
    DataError
        Non-finite values, a TCP longer than 2 m (units: mm where m is expected?), a rotation that
        is not orthonormal or is left-handed.
    """
    if matrix is not None:
        return check_frame(matrix, "tcp_from_cad(matrix)")
    xyz = np.asarray(xyz, float).reshape(3)
    rpy = np.asarray(rpy, float).reshape(3)
    if not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(rpy))):
        raise DataError("The CAD TCP has non-finite values.", where="tcp_from_cad",
                        fix="enter x, y, z in m and roll, pitch, yaw in rad.")
    if np.linalg.norm(xyz) > 2.0:
        raise DataError(f"The CAD TCP is {np.linalg.norm(xyz):.4g} m from the flange: that looks "
                        "like millimetres where metres are expected.", where="tcp_from_cad",
                        fix="divide the drawing's mm values by 1000.")
    return se3.matrix_from_xyz_rpy(xyz, rpy)


def touch_check(tcp2flange, flange2base, *, fitted: TcpResult | None = None,
                tol: float = 0.3e-3) -> dict:
    """Check a TCP value (e.g. from CAD) against the touches: do its tips meet in one point?

    Parameters
    ----------
    tcp2flange : (4, 4) or (3,) array_like
        The TCP to check (its position is what the touches test).
    flange2base : (N, 4, 4) array_like
        Flange poses at the touches.
    fitted : TcpResult, optional
        The TCP fitted from the same touches: adds the offset between the two and how many σ it is.
    tol : float
        Largest acceptable distance of a tip from the mean tip, m.

    Returns
    -------
    dict
        ``spread_mm`` (largest distance of a touch's tip from the mean tip), ``rms_mm``,
        ``tips_mm`` (N, 3), ``ok`` (spread ≤ tol), and with ``fitted``: ``offset_mm`` (3,) and
        ``offset_norm_mm`` (CAD − fitted, flange frame), ``offset_sigma`` (Mahalanobis distance),
        ``fitted_spread_mm``.
    """
    t = np.asarray(tcp2flange, float)
    t = t[:3, 3] if t.shape == (4, 4) else t.reshape(3)
    F = np.asarray(flange2base, float).reshape(-1, 4, 4)
    tips = np.einsum("nij,j->ni", F[:, :3, :3], t) + F[:, :3, 3]
    d = np.linalg.norm(tips - tips.mean(axis=0), axis=1)
    out = {"spread_mm": float(d.max() * 1e3), "rms_mm": float(np.sqrt(np.mean(d ** 2)) * 1e3),
           "tips_mm": tips * 1e3, "ok": bool(d.max() <= tol), "tol_mm": tol * 1e3}
    if fitted is not None:
        off = t - fitted.xyz
        out["offset_mm"] = off * 1e3
        out["offset_norm_mm"] = float(np.linalg.norm(off) * 1e3)
        C = fitted.tcp_cov
        out["offset_sigma"] = float(np.sqrt(off @ np.linalg.pinv(C) @ off)) if np.trace(C) > 0 \
            else float("inf")
        tf = np.einsum("nij,j->ni", F[:, :3, :3], fitted.xyz) + F[:, :3, 3]
        out["fitted_spread_mm"] = float(np.linalg.norm(tf - tf.mean(axis=0), axis=1).max() * 1e3)
    return out


# ============================================================================ rotate about TCP
def rotate_about_tcp_poses(model, q_ref, tcp2flange, angle_deg: float = 20.0, axes: str = "xyz",
                           params=None):
    """Joint commands that reorient the tool about the TCP (the "rotate about TCP" check).

    Parameters
    ----------
    model : ControllerModel or KinematicModel
        The controller's model (its inverse kinematics is what a controller would run).
    q_ref : (n,) array_like
        Joint readings of the reference pose (e.g. a touch on the fixed point), rad / m.
    tcp2flange : (4, 4) array_like
        The TCP to rotate about (identified, CAD, or deliberately wrong).
    angle_deg : float
        Reorientation angle, degrees.
    axes : str
        TCP-frame axes to rotate about, ± each (``"xyz"`` → 6 poses plus the reference).

    Returns
    -------
    q : (M, n) array
        Reference first, then ±angle about each axis.
    tcp2base : (M, 4, 4) array
        The commanded TCP poses (all at the same point).

    Raises
    ------
    DataError
        A reoriented pose is out of reach or outside the joint limits.
    """
    from calibkit.compensate import inverse_kinematics

    km = model.model if isinstance(model, ControllerModel) else model
    defl = model.deflection if isinstance(model, ControllerModel) else None
    q_ref = np.asarray(q_ref, float).reshape(1, -1)
    X = np.asarray(tcp2flange, float)
    F0 = (model.flange2base(q_ref) if isinstance(model, ControllerModel)
          else km.fk(q_ref, params))[0]
    P0 = F0 @ X
    targets = [P0]
    for ax in axes:
        for sgn in (1, -1):
            D = np.eye(4)
            D[:3, :3] = Rotation.from_euler(ax, sgn * angle_deg, degrees=True).as_matrix()
            targets.append(P0 @ D)
    P = np.array(targets)
    Fd = P @ se3.inverse(X)
    q, ok = inverse_kinematics(km, Fd, np.repeat(q_ref, len(P), axis=0), params=params,
                               deflection=defl)
    lim = (q < km.lower - 1e-9) | (q > km.upper + 1e-9)
    bad = np.flatnonzero(~ok | lim.any(axis=1))
    if bad.size:
        raise DataError(f"The reoriented poses {bad.tolist()} are out of reach or outside the "
                        "joint limits.", where="rotate_about_tcp_poses",
                        fix="use a smaller angle, or a reference pose further from the limits.")
    return q, P


def tip_sweep(points) -> dict:
    """How far the tip moved while the tool was reoriented about the TCP.

    Parameters
    ----------
    points : (M, 3) array_like
        Tip positions measured at each reorientation (any fixed frame), m.

    Returns
    -------
    dict
        ``sweep_mm`` (largest distance from the mean position), ``span_mm`` (largest distance
        between two positions), ``rms_mm`` (RMS distance from the mean), ``points_mm``.
    """
    P = np.asarray(points, float).reshape(-1, 3)
    P = P[np.all(np.isfinite(P), axis=1)]
    if len(P) < 2:
        raise DataError("Fewer than 2 tip positions were measured.", where="tip_sweep",
                        fix="check the instrument saw the tip at each pose.")
    d = np.linalg.norm(P - P.mean(axis=0), axis=1)
    span = max(np.linalg.norm(P[i] - P[j]) for i in range(len(P)) for j in range(i))
    return {"sweep_mm": float(d.max() * 1e3), "span_mm": float(span * 1e3),
            "rms_mm": float(np.sqrt(np.mean(d ** 2)) * 1e3), "points_mm": P * 1e3}


# ============================================================================ the model in use
@dataclass
class ControllerModel:
    """The robot model the fits use: nominal or calibrated, optionally with joint compliance.

    Attributes
    ----------
    model : KinematicModel
    source : str
        ``"nominal"`` or ``"calibrated (04_identify, level …)"``.
    compliance : (n,) array or None
        Joint compliance, rad/(N·m); the joints sit at ``q + c·τ_gravity(q)``.
    nominal : KinematicModel or None
        Model for the gravity torques (default ``model``).
    accuracy_mm : float or None
        Validation RMS of the model's positioning (04_identify), mm; None if unknown.
    payload_kg : float
    payload_com : (3,) array
    upstream : calibkit.cell.Result or None
        The 04_identify result used.
    notes : list of str
        Where the model came from (or why the nominal one is used).
    instrument2base : (4, 4) array or None
        The tracker frame found by the identification (a cross-check of the base registration).
    """

    model: object
    source: str = "nominal"
    compliance: np.ndarray | None = None
    nominal: object = None
    accuracy_mm: float | None = None
    payload_kg: float = 0.0
    payload_com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    upstream: object = None
    notes: list = field(default_factory=list)
    instrument2base: np.ndarray | None = None

    @property
    def calibrated(self) -> bool:
        return self.source != "nominal"

    def deflection(self, q):
        """Joint deflection c·τ(q) (N, n), rad, or zeros without compliance.

        τ is the gravity torque of :func:`calibkit.identify.gravity_torques` (the arm and the
        declared payload, pinocchio RNEA on the nominal model), with the pinocchio model built
        once per ControllerModel instead of once per call.
        """
        q = np.atleast_2d(np.asarray(q, float))
        if self.compliance is None:
            return np.zeros_like(q)
        return self.compliance * self._gravity(q)

    def _gravity(self, q):
        import pinocchio as pin

        if getattr(self, "_grav", None) is None:
            from calibkit.urdf import PinocchioChain

            chain = PinocchioChain((self.nominal or self.model).to_urdf_string(), tool_frame="tool")
            m = chain.model
            m.gravity = pin.Motion(np.array([0.0, 0.0, -9.81]), np.zeros(3))
            if self.payload_kg > 0:
                f = m.frames[chain.tool_fid]
                m.appendBodyToJoint(f.parentJoint, pin.Inertia(self.payload_kg, np.zeros(3),
                                                               np.zeros((3, 3))),
                                    f.placement * pin.SE3(np.eye(3), self.payload_com))
            self._grav = (chain, m, m.createData())
        chain, m, d = self._grav
        out = np.empty_like(q)
        for k, qa in enumerate(q):
            tau = pin.computeGeneralizedGravity(m, d, chain.configuration(qa))
            out[k] = [-tau[m.idx_vs[j]] for j in chain.joint_ids]
        return out

    def flange2base(self, q) -> np.ndarray:
        """Flange poses (N, 4, 4) at joint readings q (N, n), compliance applied."""
        q = np.atleast_2d(np.asarray(q, float))
        return self.model.fk(q + self.deflection(q) if self.compliance is not None else q)


def model_for_cell(cell) -> ControllerModel:
    """The model a cell's TCP and frames are taught with: calibrated if 04_identify ran.

    The calibration is read with :func:`calibkit.identify_step.calibration` (the calibrated MDH
    export in ``steps/04_identify``, compliance, payload, instrument frame); a result without
    that export falls back to its identified parameters ``data["params"]`` (name → value). The
    positioning accuracy is the hold-out RMS ``summary["validation_rms_mm"]``.

    Returns
    -------
    ControllerModel
        Nominal (``source == "nominal"``) when 04_identify has not run or cannot be read (the
        reason is in ``notes``).
    """
    nominal = cell.model()
    if not cell.has_result("04_identify"):
        return ControllerModel(nominal, "nominal", notes=["04_identify has not run: the nominal "
                                                          "model is used"])
    try:
        res = cell.read_result("04_identify")
    except CalibkitError as e:
        return ControllerModel(nominal, "nominal", notes=[f"04_identify is unreadable ({e.what})"])
    d, s = res.data, res.summary
    level = s.get("level") or d.get("level") or "?"
    acc = s.get("validation_rms_mm")
    acc = None if acc is None else float(acc)
    try:
        from calibkit.identify_step import calibration

        cal = calibration(cell)
        if cal.model.joint_names != nominal.joint_names:
            raise KeyError("joint names differ")
        return ControllerModel(cal.model, f"calibrated (04_identify, level {level})",
                               cal.compliance, nominal, acc, float(cal.payload_kg),
                               np.asarray(cal.payload_com, float), res,
                               notes=["calibrated model from 04_identify's MDH export"],
                               instrument2base=np.asarray(cal.instrument2base, float))
    except (ImportError, CalibkitError, KeyError, TypeError, ValueError, OSError) as e:
        reason = f"{type(e).__name__}: {e}"
    params = d.get("params")
    if isinstance(params, dict):
        names = set(nominal.param_names)
        vals = {k: float(v) for k, v in params.items() if k in names and v is not None}
        if vals:
            comp = d.get("compliance")
            comp = (np.asarray(comp, float) if comp is not None and len(comp) == nominal.n_joints
                    else None)
            return ControllerModel(nominal.with_params(nominal.params_from_dict(vals)),
                                   f"calibrated (04_identify, level {level})", comp, nominal, acc,
                                   float(d.get("payload_kg") or 0.0),
                                   np.asarray(d.get("payload_com") or np.zeros(3), float), res,
                                   notes=["calibrated model from 04_identify's parameters"])
    return ControllerModel(nominal, "nominal", upstream=res, notes=[
        f"04_identify's calibrated model could not be read ({reason}): the nominal model is used"])


# ============================================================================ touch planning
def touch_orientations(n: int, tilt_deg: float = 45.0, spin_deg: float = 90.0,
                       approach=(0.0, 0.0, -1.0), first_vertical: bool = True,
                       rng: np.random.Generator | None = None) -> np.ndarray:
    """TCP orientations for N touches on one point: tilted around, spun about the tool axis.

    The tool z axis points along ``approach`` (down onto the point) for the first touch, and is
    tilted by ``tilt_deg`` at evenly spread azimuths for the others, each spun about the tool
    axis by alternately ±``spin_deg``/2 (a little random jitter with ``rng``).

    Returns
    -------
    (n, 3, 3) array
        TCP orientations in base.
    """
    a = np.asarray(approach, float)
    a = a / np.linalg.norm(a)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x0 = ref - (ref @ a) * a
    x0 /= np.linalg.norm(x0)
    R0 = np.column_stack([x0, np.cross(a, x0), a])
    out = []
    m = n - 1 if first_vertical else n
    for k in range(n):
        if first_vertical and k == 0:
            out.append(R0)
            continue
        i = k - 1 if first_vertical else k
        az = 2 * np.pi * i / max(m, 1) + (rng.uniform(-0.1, 0.1) if rng is not None else 0.0)
        spin = (spin_deg / 2) * (1 if i % 2 == 0 else -1)
        if rng is not None:
            spin += rng.uniform(-5, 5)
        tilt_axis = np.array([np.cos(az), np.sin(az), 0.0])
        Rt = Rotation.from_rotvec(np.radians(tilt_deg) * (R0 @ tilt_axis)).as_matrix()
        Rs = Rotation.from_euler("z", spin, degrees=True).as_matrix()
        out.append(Rt @ R0 @ Rs)
    return np.array(out)


def read_joint_readings(path, joint_names, angle_unit: str = "rad"):
    """Joint readings of touches exported from a controller: a CSV with one column per joint.

    Parameters
    ----------
    path : path-like
        CSV file with a header naming the joints (extra columns, e.g. ``label``, are kept as
        labels when named ``label`` or ``touch``).
    joint_names : list of str
        The model's joint names, in order.
    angle_unit : {"rad", "deg"}
        Unit of the revolute joints in the file (converted to rad).

    Returns
    -------
    q : (N, n) array, rad / m
    labels : list of str

    Raises
    ------
    DataError
        Missing joint columns, non-numeric or non-finite values, or radians that look like
        degrees (|q| > 2π).
    """
    import pandas as pd

    try:
        df = pd.read_csv(path)
    except (OSError, ValueError) as e:
        raise DataError(f"Cannot read the touches file ({e}).", where=str(path),
                        fix="export the joint readings as CSV with a header row.") from None
    missing = [j for j in joint_names if j not in df.columns]
    if missing:
        raise DataError(f"Joint columns {missing} are missing (found {list(df.columns)}).",
                        where=str(path), fix="name one column per joint as in the robot model.")
    try:
        q = df[list(joint_names)].to_numpy(float)
    except ValueError:
        raise DataError("A joint reading is not a number.", where=str(path),
                        fix="check the export's decimal separator.") from None
    bad = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
    if bad.size:
        raise DataError(f"Rows {(bad + 2).tolist()} have missing or non-finite readings.",
                        where=str(path), fix="re-record those touches.")
    if angle_unit == "deg":
        q = np.radians(q)
    elif np.max(np.abs(q), initial=0.0) > 2 * np.pi + 1e-6:
        raise DataError(f"Joint readings up to {np.max(np.abs(q)):.4g}: degrees where radians are "
                        "expected?", where=str(path), fix="pass angle_unit='deg'.")
    col = next((c for c in ("label", "touch") if c in df.columns), None)
    labels = ([str(v) for v in df[col]] if col else [f"T{k + 1}" for k in range(len(q))])
    return q, labels


# ============================================================================ frames and result
def tcp_frame(tcp: TcpResult) -> FrameEstimate:
    """The TCP as a :class:`~calibkit.frames.FrameEstimate` ``tcp2flange`` (6×6 covariance in the
    TCP frame's axes: position from the touches, rotation from the orientation method)."""
    R = tcp.tcp2flange[:3, :3]
    cov = np.zeros((6, 6))
    cov[:3, :3] = R.T @ tcp.tcp_cov @ R
    if tcp.rotation_cov is not None:
        cov[3:, 3:] = tcp.rotation_cov
    return FrameEstimate("tcp2flange", tcp.tcp2flange, cov,
                         method=f"{tcp.n_touches}-point touches"
                         + (f" + {tcp.orientation_method}" if tcp.orientation_method else ""),
                         residuals=tcp.residuals, warnings=list(tcp.warnings))


def result_record(tcp: TcpResult, *, model: ControllerModel, frames: dict | None = None,
                  sweep: dict | None = None, sweep_wrong: dict | None = None,
                  cad_check: dict | None = None, sixdof: FrameEstimate | None = None,
                  budget=None, portability: dict | None = None, truth: dict | None = None,
                  parameters: dict | None = None, tolerances: dict | None = None) -> dict:
    """Everything 05_tcp_frames writes, as keyword arguments of ``cell.write_result``.

    Parameters
    ----------
    tcp : TcpResult
        With its orientation (:meth:`TcpResult.with_orientation`) if one was taught.
    model : ControllerModel
        The model the touches were evaluated with.
    frames : dict of str to FrameEstimate, optional
        E.g. ``{"tracker2base": ..., "base2world": ..., "wobj2base": ...}``.
    sweep, sweep_wrong : dict, optional
        :func:`tip_sweep` results with the identified and with a deliberately wrong TCP.
    cad_check : dict, optional
        :func:`touch_check` of the CAD value.
    sixdof : FrameEstimate, optional
        The TCP from a 6-DoF target, for comparison.
    budget : pandas.DataFrame, optional
        :meth:`calibkit.frames.FrameChain.budget`.
    portability : dict, optional
        :func:`calibkit.frames.portability_check`.
    truth : dict, optional
        Virtual cell only: ``tcp2flange`` (true), for the error vs truth.
    parameters : dict, optional
        The notebook's parameters.
    tolerances : dict, optional
        The cell's tolerances (``tcp_tol_mm``, ``tcp_tol_deg``, ``frame_tol_mm``) for the verdicts.

    Returns
    -------
    dict
        ``summary``, ``data``, ``arrays``, ``parameters``, ``upstream`` (for ``write_result``).
    """
    tol = {"tcp_tol_mm": 0.1, "tcp_tol_deg": 0.05, "frame_tol_mm": 0.2, **(tolerances or {})}
    frames = dict(frames or {})
    s = tcp.summary()
    summary = {"tcp_mm": s["tcp_mm"], "tcp_std_mm": s["tcp_std_mm"],
               "sweep_mm": None if sweep is None else sweep["sweep_mm"]}
    if "tcp_rpy_deg" in s:
        summary["tcp_rpy_deg"] = s["tcp_rpy_deg"]
        summary["tcp_rot_std_deg"] = s["tcp_rot_std_deg"]
    summary.update({"n_touches": s["n_touches"], "min_angle_deg": s["min_angle_deg"],
                    "max_residual_mm": s["max_residual_mm"],
                    "condition_number": s["condition_number"], "touch_verdict": s["verdict"]})
    if sweep_wrong is not None:
        summary["sweep_wrong_tcp_mm"] = sweep_wrong["sweep_mm"]
    for key, nm in (("tracker2base", "tracker_frame"), ("base2world", "base"),
                    ("wobj2base", "wobj")):
        if key in frames:
            summary[f"{nm}_std_mm"] = frames[key].std_mm
    if budget is not None:
        summary["chain_std_mm"] = float(budget["std_mm"].iloc[-1])
    if portability is not None:
        summary["reteached_max_mm"] = portability["reteached_max_mm"]
        summary["not_reteached_max_mm"] = portability["not_reteached_max_mm"]
    summary["model"] = "calibrated" if model.calibrated else "nominal"
    verdicts = {"tcp_position": bool(tcp.tcp_std_mm <= tol["tcp_tol_mm"]),
                "touches": tcp.verdict == "ok"}
    if tcp.rotation_std_deg is not None:
        verdicts["tcp_orientation"] = bool(tcp.rotation_std_deg <= tol["tcp_tol_deg"])
    for key in ("base2world", "wobj2base"):
        if key in frames:
            verdicts[key] = bool(frames[key].std_mm <= tol["frame_tol_mm"])
    if sweep is not None:
        # the sweep should stay within what the TCP's uncertainty and the robot allow
        verdicts["sweep"] = bool(sweep["sweep_mm"] <= max(3 * tcp.tcp_std_mm, tol["tcp_tol_mm"])
                                 + 2 * (model.accuracy_mm or 0.0))
    if truth is not None:
        T = np.asarray(truth["tcp2flange"], float)
        summary["tcp_error_mm"] = float(np.linalg.norm(tcp.xyz - T[:3, 3]) * 1e3)
        if tcp.rotation_cov is not None:
            summary["tcp_rot_error_deg"] = float(np.degrees(np.linalg.norm(
                Rotation.from_matrix(T[:3, :3].T @ tcp.tcp2flange[:3, :3]).as_rotvec())))
    summary["verdict"] = "pass" if all(verdicts.values()) else "check"
    data = {"tcp": {**s, "tcp2flange": tcp.tcp2flange, "cov": tcp.cov,
                    "rotation_cov": tcp.rotation_cov, "orientation_info": tcp.orientation_info,
                    "touches": tcp.table().reset_index().to_dict(orient="list"),
                    "labels": tcp.labels},
            "model": {"source": model.source, "accuracy_mm": model.accuracy_mm,
                      "notes": list(model.notes)},
            "frames": {k: v.to_dict() for k, v in frames.items()},
            "verdicts": verdicts, "tolerances": tol,
            "warnings": list(tcp.warnings) + [w for f in frames.values() for w in f.warnings]}
    if sweep is not None:
        data["sweep"] = sweep
    if sweep_wrong is not None:
        data["sweep_wrong"] = sweep_wrong
    if cad_check is not None:
        data["cad_check"] = cad_check
    if sixdof is not None:
        data["sixdof"] = sixdof.to_dict()
        data["sixdof"]["vs_touches_mm"] = float(np.linalg.norm(sixdof.xyz - tcp.xyz) * 1e3)
    if budget is not None:
        data["budget"] = budget.to_dict(orient="list")
    if portability is not None:
        data["portability"] = {k: (v.to_dict() if isinstance(v, FrameEstimate) else v)
                               for k, v in portability.items()}
    if truth is not None:
        data["truth"] = {k: v for k, v in truth.items()}
    arrays = {"flange2base": tcp.flange2base, "residuals_m": tcp.residuals}
    return {"summary": summary, "data": data, "arrays": arrays,
            "parameters": dict(parameters or {}),
            "upstream": [model.upstream] if model.upstream is not None else []}
