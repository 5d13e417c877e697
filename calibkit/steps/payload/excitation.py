"""Excitation trajectories for payload identification: finite Fourier series per joint.

Following Swevers, Ganseman, Tükel, De Schutter & Van Brussel (1997), each joint follows a
band-limited periodic motion with fundamental ``ω_f = 2π f``::

    q_j(t) = q0_j + Σ_{l=1..L} [ a_jl / (l ω_f) · sin(l ω_f t) − b_jl / (l ω_f) · cos(l ω_f t) ]

Periodicity lets a measurement average over periods and keeps the excitation inside a known
frequency band (so filtering does not bias the estimate). The coefficients are chosen to
minimise the condition number of the (per-joint weighted, column-equilibrated) identification
regressor ``[Y_payload | Y_friction]`` sampled over one period, subject to joint position,
velocity and acceleration limits and a floor clearance, with the robot starting and ending
at rest (``q̇(0) = q̈(0) = 0``, two linear equalities per joint). The optimiser is SLSQP with
the limits as linear constraints on the coefficients (they are linear in them) and the floor
clearance as a nonlinear constraint on the forward kinematics.

Two presets: ``"short"`` (10 s period, 5 harmonics, 6 periods: a one-minute run, like the OEMs'
two-minute routines with the unloaded reference run) and ``"thorough"`` (10 s period,
6 harmonics, 20 periods, more optimiser iterations and random restarts). Both keep the 0.1 Hz
fundamental: the condition number is blind to the absolute size of the excitation, and a lower
fundamental at the same velocity limits means smaller accelerations, which leaves the inertia
less excited against gravity (measured: a 20 s period was worse, not better).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from calibkit.core.errors import DataError
# the limits and the pose helpers live beside the payload code that also needs them (the F/T
# pose plan), so that calibkit.steps.payload never imports this module
from calibkit.steps.payload.limits import ExcitationLimits, _center_pose, _clearance_points  # noqa: F401

__all__ = ["PRESETS", "ExcitationLimits", "FourierTrajectory", "ExcitationDesign",
           "design_excitation", "excitation_condition", "regressor_weights"]

#: Presets of :func:`design_excitation`.
PRESETS = {
    "short": {"base_frequency_hz": 0.1, "harmonics": 5, "periods": 6, "max_iter": 40,
              "n_starts": 1, "n_eval": 100},
    "thorough": {"base_frequency_hz": 0.1, "harmonics": 6, "periods": 20, "max_iter": 100,
                 "n_starts": 3, "n_eval": 150},
}


@dataclass(frozen=True)
class FourierTrajectory:
    """A finite Fourier series per joint (Swevers et al. 1997).

    Attributes
    ----------
    base_frequency_hz : float
        Fundamental frequency f, Hz (period 1 / f).
    a, b : (n, L) arrays
        Coefficients, rad/s (m/s); harmonic l = 1..L.
    q0 : (n,) array
        Offsets, rad / m.
    periods : int
        Number of periods the robot runs.
    """

    base_frequency_hz: float
    a: np.ndarray
    b: np.ndarray
    q0: np.ndarray
    periods: int = 1

    def __post_init__(self):
        a = np.atleast_2d(np.asarray(self.a, float))
        b = np.atleast_2d(np.asarray(self.b, float))
        q0 = np.asarray(self.q0, float).ravel()
        if a.shape != b.shape or a.shape[0] != q0.size:
            raise DataError(f"Fourier coefficients a {a.shape}, b {b.shape} and q0 {q0.shape} "
                            "do not match.", where="FourierTrajectory",
                            fix="Give a and b as (n_joints, harmonics) and q0 as (n_joints,).")
        if not (np.isfinite(self.base_frequency_hz) and self.base_frequency_hz > 0):
            raise DataError(f"Base frequency {self.base_frequency_hz!r} Hz is not positive.",
                            where="FourierTrajectory", fix="Give f > 0 in Hz.")
        if int(self.periods) < 1:
            raise DataError("A trajectory runs at least one period.", where="FourierTrajectory",
                            fix="Give periods >= 1.")
        object.__setattr__(self, "a", a.copy())
        object.__setattr__(self, "b", b.copy())
        object.__setattr__(self, "q0", q0.copy())
        object.__setattr__(self, "periods", int(self.periods))

    @property
    def n_joints(self) -> int:
        return self.q0.size

    @property
    def harmonics(self) -> int:
        return self.a.shape[1]

    @property
    def period_s(self) -> float:
        return 1.0 / self.base_frequency_hz

    @property
    def duration_s(self) -> float:
        """Total duration, s (``periods`` periods)."""
        return self.periods / self.base_frequency_hz

    @property
    def max_frequency_hz(self) -> float:
        """Highest harmonic, Hz."""
        return self.harmonics * self.base_frequency_hz

    def _omega(self) -> np.ndarray:
        return 2 * np.pi * self.base_frequency_hz * np.arange(1, self.harmonics + 1)

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and accelerations at times ``t``.

        Parameters
        ----------
        t : (N,) array_like
            s from the start of the motion.

        Returns
        -------
        q, qd, qdd : (N, n) arrays
            rad, rad/s, rad/s² (m, m/s, m/s² for prismatic joints).
        """
        t = np.atleast_1d(np.asarray(t, float))
        w = self._omega()
        S, C = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
        q = self.q0 + (S / w) @ self.a.T - (C / w) @ self.b.T
        qd = C @ self.a.T + S @ self.b.T
        qdd = -(S * w) @ self.a.T + (C * w) @ self.b.T
        return q, qd, qdd

    @property
    def start(self) -> np.ndarray:
        """(n,) position at t = 0 (and at the end), where the robot is at rest."""
        return self.evaluate([0.0])[0][0]

    def sample(self, rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``t`` (N,) and ``q, qd, qdd`` (N, n) over the whole duration at ``rate_hz``."""
        t = np.arange(int(round(self.duration_s * rate_hz)) + 1) / rate_hz
        return (t, *self.evaluate(t))

    def violations(self, limits: ExcitationLimits, model=None, rate_hz: float = 200.0,
                   tol: float = 1e-9) -> list[str]:
        """What this trajectory breaks, one sentence each (empty if it is inside the limits).

        Parameters
        ----------
        limits : ExcitationLimits
        model : KinematicModel, optional
            Needed for the floor clearance (``limits.z_min``).
        rate_hz : float
            Check density over one period, Hz.
        """
        if limits.lower.size != self.n_joints:
            return [f"the limits are for {limits.lower.size} joints, the trajectory has "
                    f"{self.n_joints}"]
        t = np.arange(int(np.ceil(self.period_s * rate_hz)) + 1) / rate_hz
        q, qd, qdd = self.evaluate(t)
        names = (list(model.joint_names) if model is not None
                 else [f"joint {j + 1}" for j in range(self.n_joints)])
        out = []
        for j, name in enumerate(names):
            lo, hi = q[:, j].min(), q[:, j].max()
            if lo < limits.lower[j] - tol or hi > limits.upper[j] + tol:
                out.append(f"{name} moves over [{lo:.4g}, {hi:.4g}], outside its limits "
                           f"[{limits.lower[j]:.4g}, {limits.upper[j]:.4g}]")
            v = np.abs(qd[:, j]).max()
            if v > limits.max_velocity[j] * (1 + 1e-6) + tol:
                out.append(f"{name} reaches {v:.4g}/s, above its velocity limit "
                           f"{limits.max_velocity[j]:.4g}")
            acc = np.abs(qdd[:, j]).max()
            if acc > limits.max_acceleration[j] * (1 + 1e-6) + tol:
                out.append(f"{name} reaches {acc:.4g}/s², above its acceleration limit "
                           f"{limits.max_acceleration[j]:.4g}")
        if limits.z_min is not None and model is not None:
            z = _clearance_points(model, q)[..., 2]
            k = np.unravel_index(np.argmin(z), z.shape)
            if z[k] < limits.z_min - tol:
                out.append(f"point {k[1]} of the arm goes down to z = {z[k]:.3f} m at "
                           f"t = {t[k[0]]:.2f} s, below the floor clearance {limits.z_min} m")
        return out

    def check(self, limits: ExcitationLimits, model=None) -> None:
        """Raise DataError naming the first violation of ``limits`` (see :meth:`violations`)."""
        bad = self.violations(limits, model)
        if bad:
            raise DataError(f"The excitation trajectory is outside its limits: {bad[0]}"
                            + (f" (and {len(bad) - 1} more)" if len(bad) > 1 else "") + ".",
                            where="excitation trajectory",
                            fix="Design it with design_excitation(model, limits=...) or lower "
                                "its amplitudes.")

    def to_dict(self) -> dict:
        return {"base_frequency_hz": self.base_frequency_hz, "a": self.a.tolist(),
                "b": self.b.tolist(), "q0": self.q0.tolist(), "periods": self.periods}

    @classmethod
    def from_dict(cls, d: dict) -> "FourierTrajectory":
        try:
            return cls(float(d["base_frequency_hz"]), d["a"], d["b"], d["q0"],
                       int(d.get("periods", 1)))
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(f"Not a Fourier trajectory ({e}).", where="trajectory dict",
                            fix="Use FourierTrajectory.to_dict() output.") from None

    def with_periods(self, periods: int) -> "FourierTrajectory":
        return replace(self, periods=int(periods))


def regressor_weights(model, dyn=None, n_poses: int = 200, seed: int = 0) -> np.ndarray:
    """Per-joint torque scales (N·m) for weighting the regressor rows.

    Torque measurement noise grows with a joint's size, so rows are scaled by 1 / scale: the
    largest static gravity torque of the nominal robot with a 10 kg payload 0.1 m off the
    flange over random poses, carried down from the tip (a joint's drive is at least as large
    as the next one's, so a vertical first axis gets the shoulder's scale). Ones when the
    model has no link inertials.
    """
    from calibkit.steps.payload import InertialParameters, RobotDynamics

    n = model.n_joints
    if model.link_inertials is None:
        return np.ones(n)
    dyn = dyn or RobotDynamics(model)
    rng = np.random.default_rng(seed)
    q = rng.uniform(model.lower, model.upper, (n_poses, n))
    tau = dyn.robot_torques(q) + dyn.payload_regressor(q) @ InertialParameters(
        10.0, [0, 0, 0.1], np.eye(3) * 0.02).phi
    g = np.abs(tau).max(axis=0)
    scale = np.maximum.accumulate(g[::-1])[::-1]
    return np.maximum(scale, 1e-3 * max(scale.max(), 1.0))


# ====================================================================== design
@dataclass
class ExcitationDesign:
    """Outcome of :func:`design_excitation`.

    Attributes
    ----------
    trajectory : FourierTrajectory
    limits : ExcitationLimits
    preset : str
    condition_number : float
        Of the weighted, column-equilibrated regressor ``[payload | friction]`` over one period.
    initial_condition_number : float
        Same for the random feasible starting trajectory.
    n_structural_null : int
        Directions no trajectory of this robot can excite (e.g. a SCARA's tilting inertias).
    iterations : int
    seconds : float
    history : list of float
        Best condition number after each restart.
    """

    trajectory: FourierTrajectory
    limits: ExcitationLimits
    preset: str
    condition_number: float
    initial_condition_number: float
    n_structural_null: int
    iterations: int
    seconds: float
    history: list = field(default_factory=list)

    def summary(self) -> dict:
        tr = self.trajectory
        return {"preset": self.preset, "duration_s": tr.duration_s, "period_s": tr.period_s,
                "harmonics": tr.harmonics, "condition_number": self.condition_number,
                "initial_condition_number": self.initial_condition_number,
                "n_structural_null": self.n_structural_null, "iterations": self.iterations,
                "design_s": self.seconds}


class _Basis:
    """Linear maps from the coefficient vector x = [a (n·L), b (n·L), q0 (n)] to q, q̇, q̈."""

    def __init__(self, n, L, f, t):
        w = 2 * np.pi * f * np.arange(1, L + 1)
        S, C = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
        self.n, self.L, self.nt = n, L, t.size
        self.P = (np.hstack([S / w, -C / w]), True)   # position (plus q0)
        self.V = (np.hstack([C, S]), False)
        self.A = (np.hstack([-S * w, C * w]), False)

    def matrix(self, which) -> np.ndarray:
        """(nt·n, nx) map, rows ordered (time, joint)."""
        B, with_q0 = which
        n, L = self.n, self.L
        M = np.zeros((self.nt, n, 2 * n * L + n))
        for j in range(n):
            M[:, j, j * L:(j + 1) * L] = B[:, :L]
            M[:, j, n * L + j * L: n * L + (j + 1) * L] = B[:, L:]
            if with_q0:
                M[:, j, 2 * n * L + j] = 1.0
        return M.reshape(self.nt * n, -1)


def _unpack(x, n, L):
    return x[:n * L].reshape(n, L), x[n * L:2 * n * L].reshape(n, L), x[2 * n * L:]


def _scaled_singular_values(M: np.ndarray, keep=None) -> np.ndarray:
    """Singular values (descending) of M with unit-norm columns; ``keep`` selects columns
    (default: the non-zero ones)."""
    norms = np.linalg.norm(M, axis=0)
    if keep is None:
        keep = norms > 1e-12 * max(norms.max(), 1e-300)
    Ms = M[:, keep] / np.maximum(norms[keep], 1e-300)
    # singular values from the small Gram matrix: much faster than an SVD of the tall matrix,
    # and accurate enough for the condition numbers an excitation design works with
    ev = np.linalg.eigvalsh(Ms.T @ Ms)[::-1]
    return np.sqrt(np.maximum(ev, 0.0))


def excitation_condition(model, trajectory: FourierTrajectory, n_samples: int = 200,
                         weights=None, dyn=None, return_null: bool = False):
    """Condition number of the weighted, column-equilibrated identification regressor.

    The regressor is ``[Y_payload (10) | viscous, Coulomb, offset per joint]`` over one period
    (``n_samples`` samples), rows scaled by 1 / :func:`regressor_weights`. Directions that are
    structurally zero (columns or singular values below 1e-7 of the largest: what remains
    is round-off, e.g. of a π in the model) are left out of the ratio.

    Returns
    -------
    float, or (float, int) with ``return_null``: the number of structural null directions.
    """
    from calibkit.steps.payload import RobotDynamics

    dyn = dyn or RobotDynamics(model)
    w = regressor_weights(model, dyn) if weights is None else np.asarray(weights, float)
    t = np.arange(n_samples) * trajectory.period_s / n_samples
    q, qd, qdd = trajectory.evaluate(t)
    M = _design_matrix(dyn, q, qd, qdd, w)
    norms = np.linalg.norm(M, axis=0)
    s = _scaled_singular_values(M, norms > 1e-7 * norms.max())
    r = int(np.sum(s > 1e-7 * s[0]))
    cond = float(s[0] / s[r - 1])
    return (cond, M.shape[1] - r) if return_null else cond


def _design_matrix(dyn, q, qd, qdd, w, coulomb_velocity=0.05):
    from calibkit.steps.payload import friction_regressor

    Yp = dyn.payload_regressor(q, qd, qdd)
    Yf = friction_regressor(qd, coulomb_velocity=coulomb_velocity)
    M = np.concatenate([Yp, Yf], axis=2) / w[None, :, None]
    return M.reshape(-1, M.shape[2])


def design_excitation(model, preset: str = "short", limits: ExcitationLimits | None = None,
                      seed: int = 0, center=None, base_frequency_hz: float | None = None,
                      harmonics: int | None = None, periods: int | None = None,
                      max_iter: int | None = None, n_starts: int | None = None,
                      n_eval: int | None = None, progress: bool = False) -> ExcitationDesign:
    """Optimise a Fourier excitation trajectory for payload identification.

    Parameters
    ----------
    model : calibkit.core.kinematics.KinematicModel
        Nominal (or calibrated) model; only its kinematics (and link masses, for the row
        weights) are used.
    preset : {"short", "thorough"}
        Defaults for the other arguments (see :data:`PRESETS`).
    limits : ExcitationLimits, optional
        Default ``ExcitationLimits.from_model(model)``.
    seed : int
        Seed of the random starting coefficients (and of the start pose).
    center : (n,) array_like, optional
        Starting value of the offsets q0 (default: a pose well inside the limits, above the
        floor).
    base_frequency_hz, harmonics, periods, max_iter, n_starts, n_eval
        Override the preset: fundamental (Hz), harmonics per joint, periods to run, SLSQP
        iterations per start, random restarts, regressor samples per period.
    progress : bool
        Show a progress bar over the optimisation starts (:func:`calibkit.workflow.notebook.progress_bar`;
        silent in CI and smoke mode): each is an SLSQP run of seconds.

    Returns
    -------
    ExcitationDesign
        ``trajectory`` is verified against ``limits`` at 200 Hz.

    Raises
    ------
    DataError
        Unknown preset, infeasible limits, or no feasible trajectory found.
    """
    from scipy.optimize import minimize

    from calibkit.steps.payload import RobotDynamics

    if preset not in PRESETS:
        raise DataError(f"Unknown excitation preset {preset!r}.", where="design_excitation",
                        fix=f"Use one of {sorted(PRESETS)}.")
    opts = dict(PRESETS[preset])
    for k, v in (("base_frequency_hz", base_frequency_hz), ("harmonics", harmonics),
                 ("periods", periods), ("max_iter", max_iter), ("n_starts", n_starts),
                 ("n_eval", n_eval)):
        if v is not None:
            opts[k] = v
    t0 = time.perf_counter()
    n, L, f = model.n_joints, int(opts["harmonics"]), float(opts["base_frequency_hz"])
    limits = limits if limits is not None else ExcitationLimits.from_model(model)
    if limits.lower.size != n:
        raise DataError(f"Excitation limits are for {limits.lower.size} joints, the model has "
                        f"{n}.", where="design_excitation", fix="Build them from this model.")
    rng = np.random.default_rng(seed)
    dyn = RobotDynamics(model)
    w = regressor_weights(model, dyn)
    q_center = (_center_pose(model, limits, rng) if center is None
                else np.asarray(center, float).reshape(n))
    if np.any(q_center < limits.lower) or np.any(q_center > limits.upper):
        raise DataError("The centre pose of the excitation is outside the joint limits.",
                        where="design_excitation(center=...)", fix="Give a pose inside them.")

    # ---- constraints: linear in x on a grid over one period
    n_c = max(60, 12 * L)
    tc = np.arange(n_c) / (n_c * f)
    basis = _Basis(n, L, f, tc)
    P, V, A = basis.matrix(basis.P), basis.matrix(basis.V), basis.matrix(basis.A)
    lo_t, hi_t = np.tile(limits.lower, n_c), np.tile(limits.upper, n_c)
    vmax, amax = np.tile(0.98 * limits.max_velocity, n_c), np.tile(0.98 * limits.max_acceleration,
                                                                  n_c)
    G = np.vstack([P, -P, V, -V, A, -A])
    h = np.concatenate([hi_t, -lo_t, vmax, vmax, amax, amax])
    wl = 2 * np.pi * f * np.arange(1, L + 1)
    E = np.zeros((2 * n, 2 * n * L + n))
    for j in range(n):
        E[j, j * L:(j + 1) * L] = 1.0  # q̇(0) = Σ a = 0
        E[n + j, n * L + j * L: n * L + (j + 1) * L] = wl  # q̈(0) = Σ l ω b = 0
    Ez = np.linalg.svd(E)[2][2 * n:].T  # basis of the null space of E
    cons = [{"type": "ineq", "fun": lambda x: h - G @ x, "jac": lambda x: -G},
            {"type": "eq", "fun": lambda x: E @ x, "jac": lambda x: E}]
    n_z = max(24, 4 * L)
    tz = np.arange(n_z) / (n_z * f)
    bz = _Basis(n, L, f, tz)
    Pz = bz.matrix(bz.P)
    if limits.z_min is not None:
        def zfun(x):
            q = (Pz @ x).reshape(n_z, n)
            return (_clearance_points(model, q)[..., 2] - limits.z_min - 0.02).ravel()

        cons.append({"type": "ineq", "fun": zfun})

    # ---- objective: log condition number over one period
    n_e = int(opts["n_eval"])
    te = np.arange(n_e) / (n_e * f)
    be = _Basis(n, L, f, te)
    Pe, Ve, Ae = be.matrix(be.P), be.matrix(be.V), be.matrix(be.A)

    def matrix_of(x):
        q, qd, qdd = ((M @ x).reshape(n_e, n) for M in (Pe, Ve, Ae))
        return _design_matrix(dyn, q, qd, qdd, w)

    M0 = matrix_of(np.concatenate([rng.normal(0, 0.1, 2 * n * L), q_center]))
    norms0 = np.linalg.norm(M0, axis=0)
    cols = norms0 > 1e-7 * norms0.max()  # columns no motion can make non-zero are left out
    s0 = _scaled_singular_values(M0, cols)
    rank = int(np.sum(s0 > 1e-7 * s0[0]))

    def objective(x):
        s = _scaled_singular_values(matrix_of(x), cols)
        if not np.all(np.isfinite(s)):
            return 1e3
        return float(np.log(s[0] / max(s[rank - 1], 1e-300)))

    def feasible(x):
        ok = np.all(G @ x <= h + 1e-9) and np.all(np.abs(E @ x) < 1e-8)
        if ok and limits.z_min is not None:
            ok = np.all(zfun(x) >= -1e-9)
        return bool(ok)

    from calibkit.core.progress import progress_bar

    best_x, best_f, first_f, history, iters = None, np.inf, None, [], 0
    bar = progress_bar(int(opts["n_starts"]), "excitation design (optimisation starts)",
                       enabled=progress)
    for start in range(int(opts["n_starts"])):
        # random coefficients with the rest constraints, scaled into the limits
        x = np.concatenate([rng.normal(0, 1, 2 * n * L), q_center])
        c = Ez @ (Ez.T @ np.concatenate([x[:2 * n * L], np.zeros(n)]))
        x[:2 * n * L] = c[:2 * n * L]
        # scale each joint to about half of its own position, velocity and acceleration room
        a_, b_, _ = _unpack(x, n, L)
        dev = (P @ np.concatenate([x[:2 * n * L], np.zeros(n)])).reshape(n_c, n)
        vel = (V @ x).reshape(n_c, n)
        acc = (A @ x).reshape(n_c, n)
        room = np.minimum(q_center - limits.lower, limits.upper - q_center)
        sj = 0.5 * np.min([room / np.maximum(np.abs(dev).max(axis=0), 1e-12),
                           limits.max_velocity / np.maximum(np.abs(vel).max(axis=0), 1e-12),
                           limits.max_acceleration / np.maximum(np.abs(acc).max(axis=0), 1e-12)],
                          axis=0)
        x[:2 * n * L] = np.concatenate([(a_ * sj[:, None]).ravel(), (b_ * sj[:, None]).ravel()])
        coef = x[:2 * n * L].copy()
        for _ in range(60):
            x[:2 * n * L] = coef
            if feasible(x):
                break
            coef *= 0.8
        if not feasible(x):
            raise DataError("No feasible starting trajectory: the centre pose breaks a limit.",
                            where="design_excitation", fix="Choose another center pose.")
        # grow the amplitudes as far as the limits allow (a larger motion excites more)
        for _ in range(30):
            trial = x.copy()
            trial[:2 * n * L] *= 1.15
            if not feasible(trial):
                break
            x = trial
        f0 = objective(x)
        first_f = f0 if first_f is None else first_f
        res = minimize(objective, x, method="SLSQP", constraints=cons,
                       options={"maxiter": int(opts["max_iter"]), "ftol": 1e-6})
        iters += int(res.nit)
        xs = res.x if feasible(res.x) else x
        fs = objective(xs)
        if fs < best_f:
            best_x, best_f = xs, fs
        history.append(float(np.exp(best_f)))
        bar.update(1)
    bar.close()
    a, b, q0 = _unpack(best_x, n, L)
    traj = FourierTrajectory(f, a, b, q0, int(opts["periods"]))
    # the constraints were imposed on a grid: shrink the amplitudes if a denser check objects
    for _ in range(40):
        if not traj.violations(limits, model):
            break
        traj = replace(traj, a=traj.a * 0.97, b=traj.b * 0.97)
    traj.check(limits, model)
    cond, null = excitation_condition(model, traj, n_samples=n_e, weights=w, dyn=dyn,
                                      return_null=True)
    return ExcitationDesign(traj, limits, preset, cond, float(np.exp(first_f)), null, iters,
                            time.perf_counter() - t0, history)


# ====================================================================== the programme file
#: Files of the programme in ``steps/06_payload/``: the sampled trajectory a controller (or a
#: streaming client) plays, the URScript that plays the same series with servoj, and the design.
PROGRAMME_FILES = {"csv": "excitation.csv", "urscript": "excitation.script",
                   "design": "excitation.json", "ft_csv": "ft_poses.csv",
                   "ft_urscript": "ft_poses.script"}
PROGRAMME_STEP = "06_payload"


def _design_from_dict(d: dict) -> ExcitationDesign:
    s, lim = d["summary"], d["limits"]
    return ExcitationDesign(
        FourierTrajectory.from_dict(d["trajectory"]),
        ExcitationLimits(lim["lower"], lim["upper"], lim["max_velocity"], lim["max_acceleration"],
                         lim["z_min"]),
        s["preset"], float(s["condition_number"]), float(s["initial_condition_number"]),
        int(s["n_structural_null"]), int(s["iterations"]), float(s["design_s"]))


def _write_ft_poses(d, model, n: int = 6) -> None:
    """``ft_poses.csv`` (pose, joints in rad) and, for a 6-axis arm, ``ft_poses.script``: the
    static poses of the F/T cross-check (:func:`calibkit.steps.payload.ft_pose_plan`), each held 2 s."""
    from calibkit.io import urscript
    from calibkit.cell import atomic_write_bytes
    from calibkit.steps.payload import ft_pose_plan

    q = ft_pose_plan(model, n)
    rows = ["pose," + ",".join(model.joint_names)]
    rows += [f"{i}," + ",".join(f"{v:.10g}" for v in qi) for i, qi in enumerate(q)]
    atomic_write_bytes(d / PROGRAMME_FILES["ft_csv"], ("\n".join(rows) + "\n").encode("utf-8"))
    if model.n_joints == 6:
        text = urscript.plan_program(q, settle_s=2.0, name="calibkit_ft_poses",
                                     title="calibkit F/T payload poses: hold each 2 s while "
                                           "the RTDE recorder logs ft_raw_wrench")
        atomic_write_bytes(d / PROGRAMME_FILES["ft_urscript"], text.encode("utf-8"))


def programme(cell, model, preset: str = "short", smoke: bool = False, rate_hz: float = 125.0,
              progress: bool = False) -> ExcitationDesign | None:
    """The excitation programme of step 06, as files the controller runs.

    Designs a trajectory (:func:`design_excitation`) and writes, in ``steps/06_payload/``,
    ``excitation.csv`` (the joint trajectory sampled at ``rate_hz``:
    :func:`calibkit.io.trajectory.trajectory_csv`), ``excitation.script`` (URScript, ``servoj``),
    ``excitation.json`` (the design) and the F/T cross-check's static poses ``ft_poses.csv`` /
    ``ft_poses.script``. A programme already written for the same preset and
    model is reused. When joint logs are already stored for the step but no programme was
    written (a real cell's logs of another excitation), nothing is designed: the step analyses
    the trajectory in the logs as it is, and None is returned.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    model : KinematicModel
    preset : {"short", "thorough"}
    smoke : bool
        Small, fast sizes (tests): 3 optimiser iterations, 2 periods.
    rate_hz : float
        Rows per second of ``excitation.csv``.

    Returns
    -------
    ExcitationDesign or None
    """
    import json

    from calibkit import inputs
    from calibkit.cell import atomic_write_bytes
    from calibkit.io.trajectory import excitation_urscript, trajectory_csv

    d = cell.step_dir(PROGRAMME_STEP)
    key = {"preset": preset, "smoke": bool(smoke), "model": cell.model_sha256()}
    path = d / PROGRAMME_FILES["design"]
    if path.is_file():
        saved = json.loads(path.read_text(encoding="utf-8"))
        if saved.get("key") == key and (d / PROGRAMME_FILES["csv"]).is_file():
            return _design_from_dict(saved)
    if inputs.inputs(cell, PROGRAMME_STEP, "loaded_log"):
        return None
    sizes = {"max_iter": 3, "periods": 2, "n_eval": 60} if smoke else {}
    design = design_excitation(model, preset, progress=progress, **sizes)
    tr = design.trajectory
    atomic_write_bytes(d / PROGRAMME_FILES["csv"], trajectory_csv(
        tr, model.joint_names, model.name, rate_hz).encode("utf-8"))
    if model.n_joints == 6:
        atomic_write_bytes(d / PROGRAMME_FILES["urscript"], excitation_urscript(
            tr, title=f"calibkit excitation for {model.name}, preset {preset}").encode("utf-8"))
    _write_ft_poses(d, model)
    blob = {"key": key, "trajectory": tr.to_dict(), "summary": design.summary(),
            "limits": design.limits.to_dict()}
    atomic_write_bytes(path, json.dumps(blob, indent=1).encode("utf-8"))
    return design
