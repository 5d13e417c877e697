"""Nonlinear least-squares refinement of X and Y from the best closed form, with covariance.

:func:`refine` solves over X, Y and each robot pose's error (prior σ from
:func:`robot_sigma_from_accuracy`, then estimated from the data; optionally driven by the
robot's kinematic errors, :mod:`calibkit.steps.handeye.robot_errors`), minimising the reprojection
error of the board corners (or, with board poses only, their pose error), started from the best
closed form; it gives the covariance of X (and, optionally, refined intrinsics: a bundle
adjustment in which the robot's motions also constrain the camera). The engine is
:mod:`calibkit.steps.handeye.bundle` (analytic, block-sparse); the previous scipy ``least_squares``
implementation on a finite-difference Jacobian stays as ``solver="finite-difference"``.

Shapes and units: robot poses (N, 4, 4), m; robot pose errors (N, 6) rad, m in the flange
frame; 1-σ of X and Y (6,) deg ×3 then mm ×3; covariance (12, 12) of ``[ξ_X, ξ_Y]`` (rad, m).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calibkit.core.errors import DataError
from calibkit.steps.handeye.data import _check_setup, _exp
from calibkit.steps.handeye.solvers import _predict_target2cam

#: Intrinsic parameters the refinement can adjust.
INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
_INTRINSIC_SLOTS = {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2), "k1": (None, 0),
                    "k2": (None, 1), "p1": (None, 2), "p2": (None, 3), "k3": (None, 4)}


class _Problem:
    """Least-squares model of the hand-eye loop with per-view robot pose errors.

    Parameters x = [ξ_X (6), ξ_Y (6), intrinsics (9, optional), δ_1 … δ_N (6 each)]; X = X0·E(ξ_X),
    Y = Y0·E(ξ_Y), the true flange pose of view i is ``F_i · E(δ_i)`` with ``E`` the
    rotation-vector / translation exponential; δ_i has a Gaussian prior of σ (robot_sigma).
    Residuals: corner reprojection errors / σ_px ("reprojection"), or the board pose error in
    the camera frame / σ_cam ("pose"), then δ_i / σ.
    """

    def __init__(self, setup, F, X0, Y0, robot_sigma, kind, views=None, intrinsics=None,
                 C=None, sigma_px=0.2, sigma_cam=None, point=None, refine_intrinsics=False):
        self.setup = setup
        self.F = np.asarray(F, float)
        self.N = len(self.F)
        self.X0, self.Y0 = np.asarray(X0, float), np.asarray(Y0, float)
        self.kind = kind
        st, sr = robot_sigma
        self.prior_sigma = np.array([sr, sr, sr, st, st, st], float)
        self.B = len(self.prior_sigma)  # unknowns per view
        if refine_intrinsics is True:
            free = list(INTRINSIC_NAMES)
        elif not refine_intrinsics:
            free = []
        else:
            free = [str(f) for f in refine_intrinsics]
            bad = [f for f in free if f not in INTRINSIC_NAMES]
            if bad:
                raise DataError(f"Unknown intrinsic parameter(s) {bad}.", where="refine",
                                fix=f"choose among {', '.join(INTRINSIC_NAMES)}.")
        self.free_intrinsics = free if kind == "reprojection" else []
        self.refine_intrinsics = bool(self.free_intrinsics)
        self.n_glob = 12 + len(self.free_intrinsics)
        self.point = np.zeros(3) if point is None else np.asarray(point, float)
        if kind == "reprojection":
            self.K0 = intrinsics.camera_matrix.copy()
            self.d0 = intrinsics.dist_coeffs.copy()
            self.obj = np.vstack([v[0] for v in views])
            self.img = np.vstack([v[1] for v in views])
            self.vid = np.concatenate([np.full(len(v[0]), i) for i, v in enumerate(views)])
            self.sigma_px = float(sigma_px)
            n_obs = 2 * len(self.obj)
            self.row_view = np.concatenate([np.repeat(self.vid, 2),
                                            np.repeat(np.arange(self.N), self.B)])
        else:
            self.C = np.asarray(C, float)
            self.sigma_cam = np.asarray(sigma_cam, float)
            n_obs = 6 * self.N
            self.row_view = np.concatenate([np.repeat(np.arange(self.N), 6),
                                            np.repeat(np.arange(self.N), 6)])
        self.n_obs = n_obs
        self.n_par = self.n_glob + self.B * self.N

    def unpack(self, x):
        X = self.X0 @ _exp(x[:6])
        Y = self.Y0 @ _exp(x[6:12])
        if self.refine_intrinsics:
            K, d = self.K0.copy(), self.d0.copy()
            for name, v in zip(self.free_intrinsics, x[12:self.n_glob]):
                r, c = _INTRINSIC_SLOTS[name]
                if r is None:
                    d[c] += v
                else:
                    K[r, c] += v
        else:
            K, d = getattr(self, "K0", None), getattr(self, "d0", None)
        delta = x[self.n_glob:].reshape(self.N, self.B)
        return X, Y, K, d, delta

    def predicted(self, x, F=None):
        X, Y, K, d, delta = self.unpack(x)
        F = self.F if F is None else F
        G = F @ _exp(delta[:len(F), :6])
        return _predict_target2cam(G, X, Y, self.setup), K, d

    def residuals(self, x):
        from calibkit.core.vision import project_points

        A, K, d = self.predicted(x)
        delta = x[self.n_glob:].reshape(self.N, self.B)
        prior = (delta / self.prior_sigma).ravel()
        if self.kind == "reprojection":
            Av = A[self.vid]
            pc = np.einsum("kij,kj->ki", Av[:, :3, :3], self.obj) + Av[:, :3, 3]
            uv = project_points(pc, K, d)
            r = ((uv - self.img) / self.sigma_px).ravel()
        else:
            r = self._pose_error(A).ravel()
        return np.concatenate([r, prior])

    def _pose_error(self, A):
        C = self.C
        rot = Rotation.from_matrix(A[:, :3, :3] @ np.swapaxes(C[:, :3, :3], 1, 2)).as_rotvec()
        pa = A[:, :3, :3] @ self.point + A[:, :3, 3]
        pc = C[:, :3, :3] @ self.point + C[:, :3, 3]
        return np.hstack([rot, pa - pc]) / self.sigma_cam

    def jacobian(self, x):
        """Sparse (CSR) Jacobian by forward differences: the global parameters one by one,
        the robot errors δ_i of all views at once per component (view i's residuals depend on
        δ_i only)."""
        from scipy import sparse

        r0 = self.residuals(x)
        Jg = np.zeros((len(r0), self.n_glob))
        steps = np.concatenate([np.full(12, 1e-7),
                                [1e-4 if n in ("fx", "fy", "cx", "cy") else 1e-7
                                 for n in self.free_intrinsics]])
        for k in range(self.n_glob):
            xk = x.copy()
            xk[k] += steps[k]
            Jg[:, k] = (self.residuals(xk) - r0) / steps[k]
        rows = np.arange(len(r0))
        vals, cols = [], []
        for c in range(self.B):
            h = 1e-7
            xk = x.copy()
            xk[self.n_glob + c::self.B] += h
            vals.append((self.residuals(xk) - r0) / h)
            cols.append(self.n_glob + self.B * self.row_view + c)
        Jd = sparse.csr_matrix((np.concatenate(vals), (np.tile(rows, self.B),
                                                       np.concatenate(cols))),
                               shape=(len(r0), self.n_par))
        Jg_full = sparse.csr_matrix(np.hstack([Jg, np.zeros((len(r0), self.n_par - self.n_glob))]))
        return (Jg_full + Jd).tocsr()


@dataclass
class RefineResult:
    """Output of :func:`refine`.

    Attributes
    ----------
    X, Y : (4, 4) arrays
    X_std : (6,) array
        1-σ of X: rotation about its own x, y, z axes (deg), then translation x, y, z (mm).
    Y_std : (6,) array
        Same for Y.
    covariance : (12, 12) array
        Of ``[ξ_X, ξ_Y]`` (rad, m).
    rms : float
        RMS of the data residuals: px (reprojection) or normalised (pose).
    sigma_px : float
        Corner noise σ used, px (reprojection).
    sigma_cam : (6,) array or None
        Board-pose noise σ used (pose model): rad ×3, m ×3 in the camera frame.
    robot_delta : (N, 6) array
        Estimated error of each robot pose (rad, m in the flange frame).
    kind : str
        ``"reprojection"`` or ``"pose"``.
    per_view_rms : (N,) array
    intrinsics : CameraIntrinsics or None
        Refined intrinsics (``refine_intrinsics=True``).
    robot_sigma : (float, float)
        Robot pose σ per axis used in the end (m, rad): the one given, or widened (the
        finite-difference solver), or estimated from the data (bundle).
    weights : (M,) array or None
        Robust-loss weights of the data rows (bundle; 1 for inliers).
    redundancy : dict or None
        Redundancy of each variance-component group (``data``, ``robot``, ``kinematic``).
    solver : str
        ``"bundle"`` or ``"finite-difference"``.
    kinematic_theta : (P,) array or None
        The robot's kinematic parameter errors estimated with X and Y (``kin_jacobian``),
        named by ``kinematic_names``; ``kinematic_scale`` is the variance component of their
        prior (1: the prior σ fits the data).
    """

    X: np.ndarray
    Y: np.ndarray
    X_std: np.ndarray
    Y_std: np.ndarray
    covariance: np.ndarray
    rms: float
    sigma_px: float
    sigma_cam: np.ndarray | None
    robot_delta: np.ndarray
    kind: str
    per_view_rms: np.ndarray
    intrinsics: object = None
    nfev: int = 0
    seconds: float = 0.0
    problem: object = field(default=None, repr=False)
    information: np.ndarray | None = field(default=None, repr=False)
    x: np.ndarray | None = field(default=None, repr=False)
    robot_sigma: tuple = (np.nan, np.nan)
    weights: np.ndarray | None = field(default=None, repr=False)
    redundancy: dict | None = None
    solver: str = "bundle"
    kinematic_theta: np.ndarray | None = None
    kinematic_scale: float = np.nan
    kinematic_names: list | None = None


def _std6(cov6: np.ndarray) -> np.ndarray:
    s = np.sqrt(np.clip(np.diag(cov6), 0, None))
    return np.concatenate([np.degrees(s[:3]), s[3:] * 1e3])


def refine(flange2base, X0, Y0, setup: str = "eye_in_hand", views=None, intrinsics=None,
           target2cam=None, robot_sigma=(1e-4, np.radians(0.01)), sigma_px=None,
           sigma_cam=None, point=None, refine_intrinsics=False,
           adapt_robot_sigma: bool = True, iterations: int = 6, solver: str = "bundle",
           loss: str = "huber", f_scale: float = 3.0, kin_jacobian=None, kin_sigma=None
           ) -> RefineResult:
    """Nonlinear least-squares hand-eye refinement from a closed-form start.

    Unknowns: X, Y, and an error δ_i of every robot pose (6 per view, prior σ =
    ``robot_sigma``) — the robot is not taken as exact. With ``views`` and ``intrinsics``
    the residuals are the reprojection errors of every detected board corner ("reprojection",
    the maximum-likelihood estimate under pixel noise); with ``target2cam`` only, the board
    pose errors in the camera frame ("pose"), whose per-axis σ (depth is less certain than
    the lateral position) is estimated from the residuals by ``iterations`` rounds of
    variance-component estimation.

    ``solver="bundle"`` (default, :mod:`calibkit.steps.handeye.bundle`): analytic Jacobians,
    the views' 6×6 blocks eliminated (Schur complement), Levenberg-Marquardt; the noise
    levels (σ_px, σ_robot — or the board pose σ per camera axis) are variance components
    estimated from the data, and a robust loss (``loss``, ``f_scale`` in σ) down-weights bad
    corners. ``solver="finite-difference"``: the previous implementation (scipy's
    ``least_squares`` on a block finite-difference Jacobian, σ_robot widened ×1.5 when the
    robot errors fill their prior), kept as the benchmark's baseline. The covariance is
    ``(JᵀJ)⁻¹`` scaled by the reduced χ² when it exceeds 1.

    Parameters
    ----------
    flange2base : (N, 4, 4) array
        Robot poses as measured (valid views only).
    X0, Y0 : (4, 4) arrays
        Start (the best closed form).
    setup : {"eye_in_hand", "eye_to_hand"}
    views : list of (object_points (K, 3) m, image_points (K, 2) px), optional
    intrinsics : CameraIntrinsics, optional
    target2cam : (N, 4, 4) array, optional
        Board poses (pose model, or to estimate σ_px from the PnP residuals).
    robot_sigma : (float, float)
        σ of the robot's pose error per axis: translation (m), rotation (rad).
    sigma_px : float, optional
        Corner noise (px); default: estimated from the residuals (iterated).
    sigma_cam : (6,) array, optional
        Initial board-pose σ (rad ×3, m ×3) for the pose model.
    point : (3,) array, optional
        Board point for the pose model's translation error (the board centre), m.
    refine_intrinsics : bool or sequence of str
        Also refine the intrinsics (reprojection model): True for all of
        :data:`INTRINSIC_NAMES`, or the names to free: a bundle adjustment in which the
        robot's motions also constrain the focal length and the distortion. The principal
        point trades almost one for one with the camera's rotation on the flange; the
        covariance of X then carries that uncertainty.
    adapt_robot_sigma : bool
        Reprojection model: when the estimated robot pose errors fill their prior (the robot
        is less accurate than stated, e.g. a model calibrated elsewhere in the workspace or at
        another temperature), widen ``robot_sigma`` (×1.5 per round) instead of forcing the
        fit; the σ used is in :attr:`RefineResult.robot_sigma`.
    iterations : int
        Rounds of noise-level estimation.
    solver : {"bundle", "finite-difference"}
    loss : {"huber", "soft_l1", "linear"}
        Robust loss of the corner (or board pose) residuals (bundle solver).
    f_scale : float
        Residual, in σ, beyond which the robust loss down-weights (bundle solver).
    kin_jacobian : (N, 6, P) array, optional
        The robot's systematic error as kinematic parameter errors (bundle solver; see
        :func:`calibkit.steps.handeye.robot_errors.kinematic_prior`): δ_i = J_i θ + white.
    kin_sigma : (P,) array, optional
        Prior σ of θ (scaled by a variance component estimated from the data).

    Returns
    -------
    RefineResult
    """
    _check_setup(setup)
    t0 = time.perf_counter()
    F = np.asarray(flange2base, float)
    kind = "reprojection" if views is not None else "pose"
    if kind == "reprojection" and intrinsics is None:
        raise DataError("The reprojection refinement needs the camera intrinsics.",
                        where="refine", fix="pass intrinsics=... (calibrate_intrinsics).")
    if kind == "pose" and target2cam is None:
        raise DataError("refine needs either the corner views or the board poses.",
                        where="refine", fix="pass views=... or target2cam=....")
    if kind == "reprojection" and len(views) != len(F):
        raise DataError(f"{len(views)} views for {len(F)} robot poses.", where="refine",
                        fix="pass one view per valid robot pose, in the same order.")
    if solver == "bundle":
        from calibkit.steps.handeye.bundle import bundle_refine

        free = prob_free = []
        if kind == "reprojection":
            free = (list(INTRINSIC_NAMES) if refine_intrinsics is True else
                    [] if not refine_intrinsics else [str(f) for f in refine_intrinsics])
            prob_free = [f for f in free if f not in INTRINSIC_NAMES]
        if prob_free:
            raise DataError(f"Unknown intrinsic parameter(s) {prob_free}.", where="refine",
                            fix=f"choose among {', '.join(INTRINSIC_NAMES)}.")
        return bundle_refine(F, X0, Y0, setup, views, intrinsics, target2cam, robot_sigma,
                             sigma_px, sigma_cam, point, free, loss, f_scale,
                             estimate_robot_sigma=adapt_robot_sigma,
                             rounds=max(iterations, 10), kin_jacobian=kin_jacobian,
                             kin_sigma=kin_sigma)
    if solver != "finite-difference":
        raise DataError(f"Unknown refinement solver {solver!r}.", where="refine",
                        fix="use 'bundle' or 'finite-difference'.")
    if kind == "pose":
        s_cam = (np.array([np.radians(0.05)] * 3 + [0.5e-3, 0.5e-3, 2e-3])
                 if sigma_cam is None else np.asarray(sigma_cam, float))
        s_px = np.nan
    else:
        s_cam = None
        s_px = 0.2 if sigma_px is None else float(sigma_px)
    x = None
    prob = None
    rs = np.asarray(robot_sigma, float).copy()
    adapt = adapt_robot_sigma and kind == "reprojection"
    rounds = iterations if (sigma_px is None or kind == "pose" or adapt) else 1
    for it in range(max(1, rounds)):
        prob = _Problem(setup, F, X0, Y0, tuple(rs), kind, views, intrinsics, target2cam,
                        s_px, s_cam, point, refine_intrinsics)
        x0 = np.zeros(prob.n_par) if x is None else x
        sol = least_squares(prob.residuals, x0, jac=lambda z: prob.jacobian(z).toarray(),
                            method="lm", x_scale="jac", max_nfev=100, xtol=1e-10, ftol=1e-10,
                            gtol=1e-10)
        x = sol.x
        r = prob.residuals(x)[:prob.n_obs]
        if kind == "reprojection":
            done = True
            if sigma_px is None:
                dof = max(prob.n_obs - prob.n_par + prob.B * prob.N, 1)  # the δ have priors
                new = float(np.sqrt(np.sum((r * s_px) ** 2) / dof))
                done = abs(new - s_px) < 0.02 * s_px
                s_px = new
            if adapt:
                # a prior that is too tight shows as robot errors that fill it: widen it
                dl = x[prob.n_glob:].reshape(prob.N, prob.B)
                rms = np.array([np.sqrt(np.mean(dl[:, 3:6] ** 2)),
                                np.sqrt(np.mean(dl[:, :3] ** 2))])
                grow = rms > rs  # shrunk estimates exceed σ only when σ is too small
                if grow.any():
                    rs = np.where(grow, np.minimum(1.5 * rms, 10 * rs), rs)
                    done = False
            if done:
                break
        else:
            e = (r.reshape(-1, 6) * s_cam)
            dof_share = max(1.0 - 12.0 / max(prob.n_obs, 13), 0.2)
            new = np.sqrt(np.mean(e ** 2, axis=0) / dof_share)
            new = np.maximum(new, np.array([np.radians(1e-4)] * 3 + [1e-6] * 3))
            if np.all(np.abs(new - s_cam) < 0.02 * s_cam):
                s_cam = new
                break
            s_cam = new
    prob = _Problem(setup, F, X0, Y0, tuple(rs), kind, views, intrinsics, target2cam,
                    s_px, s_cam, point, refine_intrinsics)
    r_all = prob.residuals(x)
    J = prob.jacobian(x)
    info = np.asarray((J.T @ J).todense())
    cov_full = np.linalg.pinv(info)
    m = prob.n_obs
    chi2 = float(np.sum(r_all ** 2)) / max(m + prob.B * prob.N - prob.n_par, 1)
    cov_full *= max(1.0, chi2)
    cov = cov_full[:12, :12]
    X, Y, K, d, delta = prob.unpack(x)
    r = r_all[:m]
    if kind == "reprojection":
        res_px = r.reshape(-1, 2) * s_px
        per = np.array([np.sqrt(np.mean(np.sum(res_px[prob.vid == i] ** 2, axis=1)))
                        for i in range(prob.N)])
        rms = float(np.sqrt(np.mean(np.sum(res_px ** 2, axis=1))))
    else:
        per = np.sqrt(np.mean(r.reshape(-1, 6) ** 2, axis=1))
        rms = float(np.sqrt(np.mean(r ** 2)))
    new_intr = None
    if prob.refine_intrinsics:
        from calibkit.core.vision import CameraIntrinsics

        new_intr = CameraIntrinsics(intrinsics.width, intrinsics.height, K, d)
    return RefineResult(X, Y, _std6(cov[:6, :6]), _std6(cov[6:, 6:]), cov, rms,
                        float(s_px) if kind == "reprojection" else np.nan, s_cam, delta[:, :6],
                        kind, per, new_intr, int(sol.nfev), time.perf_counter() - t0, prob,
                        info, x, (float(rs[0]), float(rs[1])), solver="finite-difference")


def robot_sigma_from_accuracy(accuracy_mm=None, lever_m: float = 0.6) -> tuple[float, float]:
    """Per-axis σ of the robot's flange pose error for the refinement, from its accuracy.

    Parameters
    ----------
    accuracy_mm : float, optional
        RMS position error of the robot model (e.g. 04_identify's hold-out RMS), mm. None: an
        uncalibrated industrial arm (0.5 mm and 0.02° per axis).
    lever_m : float
        Arm length over which a flange orientation error shows as that position error, m.

    Returns
    -------
    (float, float)
        Translation σ per axis (m), rotation σ per axis (rad).
    """
    if accuracy_mm is None or not np.isfinite(accuracy_mm) or accuracy_mm <= 0:
        return 0.5e-3, np.radians(0.02)
    st = float(accuracy_mm) * 1e-3 / np.sqrt(3.0)
    return st, max(st / lever_m, np.radians(0.002))
