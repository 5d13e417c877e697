"""Joint-torque and wrist force/torque sensors of the virtual cell.

The truth is pinocchio's RNEA (``pinocchio.rnea``) on a copy of the *true* robot's model
(:attr:`calibkit.sim.robot.TrueRobot.model`: perturbed joint placements, current thermal state,
the mounted payload) whose link inertias deviate from the nominal ones by realistic amounts
(masses ±3 %, centres of mass ±5 mm, inertias ±10 %), plus reflected rotor inertia (armature),
viscous and Coulomb friction, torque ripple, measurement noise, quantisation and saturation.
The identification in :mod:`calibkit.steps.payload` never sees any of this: it uses calibkit's nominal
model, pinocchio's regressors and the logged, quantised encoder readings.

What the sensors export is what a controller exports:

* :class:`JointTorqueSensor` (the :class:`~calibkit.sim.sensors.TorqueSensor` protocol):
  :meth:`~JointTorqueSensor.read_torques` at standstill, and
  :meth:`~JointTorqueSensor.record` — the log of a trajectory run at ``sample_rate_hz``:
  time, quantised encoder readings and joint torques (or motor currents), as a DataFrame in
  the format of :func:`calibkit.steps.payload.read_joint_log`. There are no velocities or
  accelerations in it, exactly as in a real robot's trace.
* :class:`FTSensor` (the :class:`~calibkit.sim.sensors.WrenchSensor` protocol): a wrist
  force/torque sensor between flange and tool with offsets, noise and resolution;
  :func:`measure_static_wrenches` visits poses and averages readings.

The executed motion is the commanded one plus a small servo tracking error (smooth, random,
1–6 Hz), so a loaded and an unloaded run of the same program are not sample-for-sample the
same motion. The link angle is the motor reading plus the encoder-zero error of the true robot.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import pandas as pd
import pinocchio as pin

from calibkit.core.errors import DataError, ModelError

__all__ = ["DynamicsConfig", "TrueDynamics", "JointTorqueSensor", "FTSensor",
           "measure_static_wrenches", "record_static_wrenches", "demo_tool", "dynamics_rng"]

#: spawn-key of the dynamics stream in a cell's SeedSequence (the cell uses 0, 1, 2)
_SPAWN_KEY = 6


def dynamics_rng(cell, stream: int = 0) -> np.random.Generator:
    """An independent random stream for the dynamics sensors of a :class:`VirtualCell`.

    Derived from the cell's seed with its own spawn key, so it never overlaps the robot,
    tracker or sampler streams and is the same for the same seed.
    """
    return np.random.default_rng(np.random.SeedSequence(cell.seed,
                                                        spawn_key=(_SPAWN_KEY, stream)))


@dataclass(frozen=True)
class DynamicsConfig:
    """Error and noise magnitudes of the virtual cell's dynamics (SI).

    Attributes
    ----------
    sample_rate_hz : float
        Controller log rate, Hz (UR RTDE 500 Hz).
    link_mass_sigma : float
        Relative σ of each link's true mass around the nominal.
    link_com_sigma : float
        σ of each link's true CoM offset, per axis, m.
    link_inertia_sigma : float
        Relative σ (log-normal) of each link's inertia about its CoM.
    rated_torque : tuple of float or None
        Per-joint rated torque, N·m; None: 1.5 × the largest static gravity torque of the
        nominal arm with ``rated_payload_kg`` at 0.1 m, carried down from the tip.
    rated_payload_kg : float
    armature_per_rated : float
        Reflected rotor inertia per N·m of rated torque, kg·m²/(N·m).
    viscous_per_rated, coulomb_per_rated : float
        Viscous (N·m·s/rad per N·m) and Coulomb (fraction) friction relative to the rating.
    friction_spread : float
        Relative σ of the per-joint random variation of armature and friction.
    coulomb_velocity : float
        Velocity of the smooth Coulomb transition ``tanh(q̇ / v)``, rad/s.
    torque_noise_per_rated : float
        σ of the torque (current) noise per sample, fraction of the rating.
    torque_ripple_per_rated : float
        Amplitude of the position-periodic torque ripple (cogging), fraction of the rating.
    ripple_periods_per_rev : float
        Ripple cycles per joint revolution (gear ratio × pole pairs).
    torque_resolution_per_rated : float
        Quantisation step of the logged torque, fraction of the rating.
    peak_torque_factor : float
        The drive saturates at this multiple of the rating.
    torque_constants : tuple of float or None
        N·m (at the joint) per A, to log motor currents instead of torques
        (``output="current"``); None: rating / 10 A.
    current_resolution : float
        Quantisation of logged currents, A.
    tracking_error_sigma : float
        RMS servo tracking error per joint during motion, rad.
    stiction_fraction : float
        At standstill the friction holds any torque within ± this fraction of the Coulomb
        level (what a static torque reading cannot know).
    max_velocity, max_acceleration : float
        Hardware limits the controller enforces on a trajectory, rad/s, rad/s².
    ft_force_noise, ft_torque_noise : float
        σ per sample of the F/T sensor, N and N·m.
    ft_force_resolution, ft_torque_resolution : float
        Its resolution, N and N·m.
    ft_force_offset_sigma, ft_torque_offset_sigma : float
        σ of its (unzeroed) offsets, N and N·m.
    ft_sample_rate_hz : float
    """

    sample_rate_hz: float = 500.0
    link_mass_sigma: float = 0.03
    link_com_sigma: float = 0.005
    link_inertia_sigma: float = 0.10
    rated_torque: tuple | None = None
    rated_payload_kg: float = 10.0
    armature_per_rated: float = 0.004
    viscous_per_rated: float = 0.02
    coulomb_per_rated: float = 0.03
    friction_spread: float = 0.2
    coulomb_velocity: float = 0.01
    torque_noise_per_rated: float = 0.003
    torque_ripple_per_rated: float = 0.002
    ripple_periods_per_rev: float = 400.0
    torque_resolution_per_rated: float = 1e-4
    peak_torque_factor: float = 2.0
    torque_constants: tuple | None = None
    current_resolution: float = 1e-3
    tracking_error_sigma: float = 3e-5
    stiction_fraction: float = 0.5
    max_velocity: float = 3.2
    max_acceleration: float = 20.0
    ft_force_noise: float = 0.05
    ft_torque_noise: float = 0.002
    ft_force_resolution: float = 1.0 / 32
    ft_torque_resolution: float = 1.0 / 2000
    ft_force_offset_sigma: float = 2.0
    ft_torque_offset_sigma: float = 0.1
    ft_sample_rate_hz: float = 1000.0

    @classmethod
    def ideal(cls) -> "DynamicsConfig":
        """Dynamics exactly as nominal: no link errors, friction, noise or quantisation."""
        return cls(link_mass_sigma=0.0, link_com_sigma=0.0, link_inertia_sigma=0.0,
                   armature_per_rated=0.0, viscous_per_rated=0.0, coulomb_per_rated=0.0,
                   torque_noise_per_rated=0.0, torque_ripple_per_rated=0.0,
                   torque_resolution_per_rated=0.0, tracking_error_sigma=0.0,
                   stiction_fraction=0.0, ft_force_noise=0.0, ft_torque_noise=0.0,
                   ft_force_resolution=0.0, ft_torque_resolution=0.0, ft_force_offset_sigma=0.0,
                   ft_torque_offset_sigma=0.0, peak_torque_factor=1e9, current_resolution=0.0)

    def with_(self, **changes) -> "DynamicsConfig":
        """Copy with some fields changed."""
        known = {f.name for f in fields(self)}
        bad = sorted(set(changes) - known)
        if bad:
            raise ModelError(f"Unknown DynamicsConfig field(s) {bad}.",
                             where="DynamicsConfig.with_", fix=f"Use one of {sorted(known)}.")
        return replace(self, **changes)


def demo_tool(rng: np.random.Generator | int = 0) -> dict:
    """A realistic gripper-like tool for the virtual cell: a 5–10 kg box off the flange axis.

    Returns
    -------
    dict
        ``mass_kg``, ``com`` (3,) m in the tool frame, ``inertia`` (3, 3) kg·m² about the CoM
        (a solid box, slightly rotated about z) — keyword arguments of
        :meth:`VirtualCell.set_payload` as ``set_payload(d["mass_kg"], d["com"], d["inertia"])``.
    """
    rng = np.random.default_rng(rng) if not isinstance(rng, np.random.Generator) else rng
    m = float(rng.uniform(5.0, 10.0))
    dims = rng.uniform([0.10, 0.08, 0.12], [0.22, 0.16, 0.25])
    com = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04),
                    0.5 * dims[2] + rng.uniform(0.01, 0.04)])
    a, b, c = dims
    I_box = m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    ang = rng.uniform(-0.5, 0.5)
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    return {"mass_kg": m, "com": com, "inertia": R @ I_box @ R.T}


def _phi(I: pin.Inertia) -> np.ndarray:
    return np.asarray(I.toDynamicParameters(), float)


class TrueDynamics:
    """The true inverse dynamics of a virtual robot (pinocchio RNEA + friction).

    Parameters
    ----------
    robot : calibkit.sim.robot.TrueRobot
    rng : numpy.random.Generator
        Draws the link-inertia errors, the armature and the friction once.
    config : DynamicsConfig, optional

    Notes
    -----
    The link errors are stored as differences of dynamic parameters, so whatever payload is
    mounted on the robot (:meth:`TrueRobot.set_payload`) at the time of a run is included.
    """

    def __init__(self, robot, rng: np.random.Generator, config: DynamicsConfig | None = None):
        if not isinstance(rng, np.random.Generator):
            raise ModelError("TrueDynamics needs a numpy.random.Generator.",
                             where="TrueDynamics(rng=...)", fix="Pass default_rng(seed).")
        self.robot = robot
        self.config = c = config if config is not None else DynamicsConfig()
        self.n = n = robot.n
        model = robot.model
        self._jid = [model.getJointId(name) for name in robot.joint_names]
        self._iq = [model.joints[j].idx_q for j in self._jid]
        self._iv = [model.joints[j].idx_v for j in self._jid]
        self._tool_jid = robot.tool_joint_id
        # ---- link errors as dynamic-parameter differences (payload excluded)
        bare = self._bare_inertias()
        self.link_deltas = []
        for I in bare:
            m = I.mass
            if m <= 0:
                self.link_deltas.append(np.zeros(10))
                continue
            m2 = m * max(0.2, 1.0 + c.link_mass_sigma * rng.normal())
            com2 = I.lever + c.link_com_sigma * rng.normal(size=3)
            Ic2 = I.inertia * float(np.exp(c.link_inertia_sigma * rng.normal()))
            self.link_deltas.append(_phi(pin.Inertia(m2, com2, Ic2)) - _phi(I))
        # ---- drive ratings, armature, friction
        if c.rated_torque is not None:
            rated = np.asarray(c.rated_torque, float)
            if rated.shape != (n,) or np.any(rated <= 0):
                raise ModelError(f"DynamicsConfig.rated_torque must be {n} positive values.",
                                 where="DynamicsConfig.rated_torque", fix="One per joint.")
        else:
            rated = self._default_rating(rng)
        self.rated_torque = rated
        def spread():
            return np.clip(1.0 + c.friction_spread * rng.normal(size=n), 0.3, 2.0)

        self.armature = c.armature_per_rated * rated * spread()
        self.viscous = c.viscous_per_rated * rated * spread()
        self.coulomb = c.coulomb_per_rated * rated * spread()
        self.ripple_phase = rng.uniform(0, 2 * np.pi, n)
        self.peak_torque = c.peak_torque_factor * rated
        if c.torque_constants is not None:
            kt = np.asarray(c.torque_constants, float)
            if kt.shape != (n,) or np.any(kt <= 0):
                raise ModelError(f"DynamicsConfig.torque_constants must be {n} positive values.",
                                 where="DynamicsConfig.torque_constants", fix="One per joint.")
        else:
            kt = rated / 10.0
        self.torque_constants = kt

    def _bare_inertias(self) -> list:
        """Link inertias of the true model without the payload (one per active joint)."""
        r = self.robot
        out = []
        for jid in self._jid:
            I = r.model.inertias[jid].copy()
            if jid == self._tool_jid and r.payload_kg > 0:
                pl = r.model.frames[r.tool_frame_id].placement.act(
                    pin.Inertia(r.payload_kg, r.payload_com, r.payload_inertia))
                I = pin.Inertia.FromDynamicParameters(_phi(I) - _phi(pl))
            out.append(I)
        return out

    def _default_rating(self, rng) -> np.ndarray:
        model = self.robot.model.copy()
        data = model.createData()
        f = model.frames[self.robot.tool_frame_id]
        model.inertias[f.parentJoint] = model.inertias[f.parentJoint] + f.placement.act(
            pin.Inertia(self.config.rated_payload_kg, np.array([0, 0, 0.1]), np.eye(3) * 0.02))
        r = self.robot
        g = np.zeros(self.n)
        for _ in range(300):
            q = np.zeros(model.nq)
            q[self._iq] = rng.uniform(r.lower, r.upper)
            g = np.maximum(g, np.abs(pin.computeGeneralizedGravity(model, data, q)[self._iv]))
        g = np.maximum.accumulate(g[::-1])[::-1]
        return 1.5 * np.maximum(g, max(0.05 * g.max(), 1.0))

    def true_model(self) -> pin.Model:
        """A copy of the true robot's pinocchio model (current geometry and payload) with the
        true link inertias and the armature."""
        self.robot.true_tool2base(self.robot.actual())  # placements at the current temperature
        model = self.robot.model.copy()
        for jid, d in zip(self._jid, self.link_deltas):
            model.inertias[jid] = pin.Inertia.FromDynamicParameters(_phi(model.inertias[jid]) + d)
        arm = np.zeros(model.nv)
        arm[self._iv] = self.armature
        model.armature = arm
        return model

    def friction(self, qd) -> np.ndarray:
        """Friction torque opposing the motion, (N, n), N·m."""
        qd = np.atleast_2d(qd)
        return self.viscous * qd + self.coulomb * np.tanh(qd / self.config.coulomb_velocity)

    def torques(self, q, qd, qdd, model: pin.Model | None = None) -> np.ndarray:
        """Noise-free joint torques of the true robot, (N, n), N·m.

        ``q`` are the true link angles, rad; ``qd``, ``qdd`` their derivatives.
        """
        model = model if model is not None else self.true_model()
        data = model.createData()
        q, qd, qdd = (np.atleast_2d(np.asarray(x, float)) for x in (q, qd, qdd))
        out = np.empty_like(q)
        Q, V, A = (np.zeros((q.shape[0], model.nq)) for _ in range(3))
        Q[:, self._iq], V[:, self._iv], A[:, self._iv] = q, qd, qdd
        for k in range(q.shape[0]):
            out[k] = pin.rnea(model, data, Q[k], V[k], A[k])[self._iv]
        return out + self.friction(qd)

    def payload_phi(self) -> np.ndarray:
        """(10,) true payload dynamic parameters in the tool (flange) frame."""
        r = self.robot
        if r.payload_kg <= 0:
            return np.zeros(10)
        return _phi(pin.Inertia(r.payload_kg, r.payload_com, r.payload_inertia))

    def ground_truth(self) -> dict:
        """For tests and benchmarks only: payload, link errors, friction, ratings."""
        r = self.robot
        return {"payload_kg": r.payload_kg, "payload_com": np.array(r.payload_com),
                "payload_inertia": np.array(r.payload_inertia), "payload_phi": self.payload_phi(),
                "link_deltas": np.array(self.link_deltas), "armature": self.armature.copy(),
                "viscous": self.viscous.copy(), "coulomb": self.coulomb.copy(),
                "rated_torque": self.rated_torque.copy(), "peak_torque": self.peak_torque.copy(),
                "torque_constants": self.torque_constants.copy(),
                "zero_offsets": r.zero_offsets.copy()}


def _quantise(x, res):
    res = np.broadcast_to(np.asarray(res, float), np.shape(x)[-1:])
    out = np.array(x, float)
    m = res > 0
    out[..., m] = np.round(out[..., m] / res[m]) * res[m]
    return out


class JointTorqueSensor:
    """Joint torques (motor currents) of the virtual robot, as the controller logs them.

    Implements :class:`calibkit.sim.sensors.TorqueSensor`.

    Parameters
    ----------
    cell : calibkit.sim.VirtualCell
        The cell (its robot, its clock).
    config : DynamicsConfig, optional
    rng : numpy.random.Generator, optional
        Default :func:`dynamics_rng` of the cell (the true dynamics draw from it first).
    output : {"torque", "current"}
        Log joint torques (N·m) or motor currents (A, ``cur_<joint>`` columns).
    """

    def __init__(self, cell, config: DynamicsConfig | None = None,
                 rng: np.random.Generator | None = None, output: str = "torque"):
        if output not in ("torque", "current"):
            raise ModelError(f"Unknown torque-log output {output!r}.", where="JointTorqueSensor",
                             fix="Use 'torque' or 'current'.")
        self.cell = cell
        self.robot = cell.robot
        self.config = config if config is not None else DynamicsConfig()
        self.rng = rng if rng is not None else dynamics_rng(cell)
        self.dynamics = TrueDynamics(self.robot, self.rng, self.config)
        self.output = output
        self.joint_names = list(self.robot.joint_names)
        self.sample_rate_hz = float(self.config.sample_rate_hz)

    # ------------------------------------------------------------------ helpers
    def _measure(self, tau_true: np.ndarray, q_link: np.ndarray) -> np.ndarray:
        c, d = self.config, self.dynamics
        ripple = (c.torque_ripple_per_rated * d.rated_torque
                  * np.sin(c.ripple_periods_per_rev * q_link + d.ripple_phase))
        noise = self.rng.normal(size=tau_true.shape) * c.torque_noise_per_rated * d.rated_torque
        tau = np.clip(tau_true + ripple + noise, -d.peak_torque, d.peak_torque)
        if self.output == "current":
            return _quantise(tau / d.torque_constants, c.current_resolution)
        return _quantise(tau, c.torque_resolution_per_rated * d.rated_torque)

    def _tracking_error(self, t: np.ndarray, moving: np.ndarray):
        """Smooth random servo error e(t) with derivatives, zero where ``moving`` is 0."""
        sig = self.config.tracking_error_sigma
        n = len(self.joint_names)
        e, ed, edd = (np.zeros((t.size, n)) for _ in range(3))
        if sig <= 0:
            return e, ed, edd
        for j in range(n):
            f = self.rng.uniform(1.0, 6.0, 3)
            ph = self.rng.uniform(0, 2 * np.pi, 3)
            amp = sig * np.sqrt(2.0 / 3.0)
            w = 2 * np.pi * f
            arg = np.outer(t, w) + ph
            e[:, j] = amp * np.sin(arg).sum(axis=1)
            ed[:, j] = amp * (np.cos(arg) * w).sum(axis=1)
            edd[:, j] = -amp * (np.sin(arg) * w * w).sum(axis=1)
        return e * moving[:, None], ed * moving[:, None], edd * moving[:, None]

    # ------------------------------------------------------------------ TorqueSensor protocol
    def read_torques(self) -> np.ndarray:
        """Joint torques at standstill at the robot's current pose, (n,), N·m (or A).

        Includes gravity and payload, a stiction torque anywhere within ± ``stiction_fraction``
        of the Coulomb level (standing still, friction takes whatever the drive leaves), and
        one sample of measurement noise.
        """
        q = self.robot.actual()[None, :]
        z = np.zeros_like(q)
        tau = self.dynamics.torques(q, z, z)
        tau += self.config.stiction_fraction * self.dynamics.coulomb * self.rng.uniform(
            -1, 1, q.shape)
        return self._measure(tau, q)[0]

    # ------------------------------------------------------------------ trajectory runs
    def record(self, trajectory, settle_s: float = 1.0) -> pd.DataFrame:
        """Run a trajectory on the robot and return the controller's log.

        Parameters
        ----------
        trajectory : object with ``duration_s`` and ``evaluate(t) -> (q, qd, qdd)``
            Commanded joint readings (e.g. :class:`calibkit.steps.payload.excitation.FourierTrajectory`),
            starting and ending at rest.
        settle_s : float
            Standstill logged before and after the motion, s.

        Returns
        -------
        pandas.DataFrame
            ``t`` (s, cell clock), one column per joint (encoder reading, rad / m), then
            ``tau_<joint>`` (N·m / N) or ``cur_<joint>`` (A). ``attrs``: ``robot``,
            ``joint_names``, ``sample_rate_hz``, ``units``, ``torque_limits`` (N·m, the drive's
            saturation), ``torque_constants`` (with currents), ``kind``.

        Raises
        ------
        DataError
            The trajectory leaves the joint limits or the controller's speed/acceleration
            limits (the controller refuses it before moving).
        """
        c, r = self.config, self.robot
        fs = self.sample_rate_hz
        dur = float(trajectory.duration_s)
        if not (np.isfinite(dur) and dur > 0):
            raise DataError(f"Trajectory duration {dur!r} s is not positive.",
                            where="JointTorqueSensor.record", fix="Pass a real trajectory.")
        n_pre = int(round(settle_s * fs))
        n_mov = int(round(dur * fs))
        k = np.arange(n_pre + n_mov + 1 + n_pre)
        tm = np.clip((k - n_pre) / fs, 0.0, dur)  # motion time (frozen during the rests)
        moving = ((k > n_pre) & (k < n_pre + n_mov)).astype(float)
        q_cmd, qd_cmd, qdd_cmd = (np.asarray(x, float) for x in trajectory.evaluate(tm))
        qd_cmd, qdd_cmd = qd_cmd * moving[:, None], qdd_cmd * moving[:, None]
        self._check_program(q_cmd, qd_cmd, qdd_cmd)
        # go to the start pose (a normal PTP move) and run
        start = q_cmd[0]
        self.cell.wait(self.cell.move_time(r.reading(), start))
        r.move_to(start)
        e, ed, edd = self._tracking_error(k / fs, moving)
        theta_m = q_cmd + e  # motor side, in encoder units
        q_link = theta_m + r.zero_offsets
        tau_true = self.dynamics.torques(q_link, qd_cmd + ed, qdd_cmd + edd)
        still = moving == 0
        tau_true[still] += (c.stiction_fraction * self.dynamics.coulomb
                            * self.rng.uniform(-1, 1, (int(still.sum()), r.n)))
        measured = self._measure(tau_true, q_link)
        reading = _quantise(theta_m, r.encoder_resolution)
        t0 = self.cell.time_s
        self.cell.wait(k[-1] / fs)
        r.move_to(q_cmd[-1])
        prefix = "cur_" if self.output == "current" else "tau_"
        df = pd.DataFrame({"t": t0 + k / fs})
        for j, name in enumerate(self.joint_names):
            df[name] = reading[:, j]
        for j, name in enumerate(self.joint_names):
            df[prefix + name] = measured[:, j]
        df.attrs.update({
            "kind": "joint log", "robot": self.cell.model.name,
            "joint_names": list(self.joint_names), "sample_rate_hz": fs,
            "units": {"t": "s", "joints": "rad (revolute) / m (prismatic)",
                      prefix.rstrip("_"): "N m (N)" if self.output == "torque" else "A"},
            "torque_limits": {nm: float(v) for nm, v in zip(self.joint_names,
                                                            self.dynamics.peak_torque)}})
        if self.output == "current":
            df.attrs["torque_constants"] = {nm: float(v) for nm, v in
                                            zip(self.joint_names, self.dynamics.torque_constants)}
        return df

    def _check_program(self, q, qd, qdd) -> None:
        r, c = self.robot, self.config
        for j, name in enumerate(self.joint_names):
            bad = np.flatnonzero((q[:, j] < r.lower[j] - 1e-12) | (q[:, j] > r.upper[j] + 1e-12))
            if bad.size:
                raise DataError(f"Joint {name} would reach {q[bad[0], j]:.5g}, outside its limits "
                                f"[{r.lower[j]:.5g}, {r.upper[j]:.5g}].",
                                where=f"trajectory sample {bad[0]}, joint {name}",
                                fix="Design the trajectory within the joint limits "
                                    "(calibkit.steps.payload.excitation.ExcitationLimits).")
        v, a = np.abs(qd).max(axis=0), np.abs(qdd).max(axis=0)
        for j, name in enumerate(self.joint_names):
            if v[j] > c.max_velocity or a[j] > c.max_acceleration:
                raise DataError(f"Joint {name} would reach {v[j]:.3g} rad/s and {a[j]:.3g} "
                                f"rad/s², above the controller's limits {c.max_velocity} rad/s "
                                f"and {c.max_acceleration} rad/s².", where=f"joint {name}",
                                fix="Lower the trajectory's velocity and acceleration limits.")


class FTSensor:
    """A wrist force/torque sensor between the flange and the tool.

    Implements :class:`calibkit.sim.sensors.WrenchSensor`. The sensor frame is the flange
    (tool) frame moved by ``sensor2flange``; it measures the payload's weight (the robot must
    be standing still: no inertial forces are simulated) plus its own offsets and noise.

    Parameters
    ----------
    cell : calibkit.sim.VirtualCell
    sensor2flange : (4, 4) array_like, optional
        Default identity.
    config : DynamicsConfig, optional
    rng : numpy.random.Generator, optional
        Default the cell's :func:`dynamics_rng` stream 1.
    """

    def __init__(self, cell, sensor2flange=None, config: DynamicsConfig | None = None,
                 rng: np.random.Generator | None = None):
        self.cell = cell
        self.robot = cell.robot
        self.config = c = config if config is not None else DynamicsConfig()
        self.rng = rng if rng is not None else dynamics_rng(cell, 1)
        self.sensor2flange = np.eye(4) if sensor2flange is None else np.asarray(sensor2flange,
                                                                                 float)
        self.force_offset = self.rng.normal(size=3) * c.ft_force_offset_sigma
        self.torque_offset = self.rng.normal(size=3) * c.ft_torque_offset_sigma
        self.sample_rate_hz = c.ft_sample_rate_hz

    def true_wrench(self) -> np.ndarray:
        """Noise-free, offset-free wrench of the payload in the sensor frame (truth)."""
        r = self.robot
        tool2base = r.true_tool2base(r.actual())
        sensor2base = tool2base @ self.sensor2flange
        g = np.asarray(r.config.gravity, float)
        F = r.payload_kg * sensor2base[:3, :3].T @ g
        S = self.sensor2flange
        c_s = S[:3, :3].T @ (np.asarray(r.payload_com, float) - S[:3, 3])
        return np.concatenate([F, np.cross(c_s, F)])

    def read_wrench(self) -> np.ndarray:
        """One reading ``[fx, fy, fz, tx, ty, tz]`` (N, N·m) in the sensor frame."""
        c = self.config
        w = self.true_wrench()
        w[:3] += self.force_offset + self.rng.normal(size=3) * c.ft_force_noise
        w[3:] += self.torque_offset + self.rng.normal(size=3) * c.ft_torque_noise
        res = np.array([c.ft_force_resolution] * 3 + [c.ft_torque_resolution] * 3)
        return _quantise(w, res)

    def ground_truth(self) -> dict:
        return {"force_offset": self.force_offset.copy(),
                "torque_offset": self.torque_offset.copy(),
                "sensor2flange": self.sensor2flange.copy()}


def measure_static_wrenches(cell, sensor: FTSensor, q_cmd, samples: int = 100,
                            settle_s: float = 1.0) -> pd.DataFrame:
    """Visit static poses and log the averaged F/T readings (the UR payload wizard's routine).

    Parameters
    ----------
    cell : VirtualCell
    sensor : FTSensor
    q_cmd : (N, n) array_like
        Poses (joint readings), rad / m.
    samples : int
        Readings averaged at each pose.
    settle_s : float
        Wait after each move, s.

    Returns
    -------
    pandas.DataFrame
        ``pose``, ``t``, one column per joint (reading), ``fx fy fz`` (N), ``tx ty tz``
        (N·m), and ``<axis>_std`` of the readings.
    """
    q_cmd = np.atleast_2d(np.asarray(q_cmd, float))
    if q_cmd.shape[1] != len(cell.joint_names):
        raise DataError(f"Pose array has shape {q_cmd.shape}, expected (N, "
                        f"{len(cell.joint_names)}).", where="measure_static_wrenches",
                        fix="One row per pose, one column per joint.")
    rows = []
    for i, q in enumerate(q_cmd):
        try:
            cell.robot.check_command(q)
            cell.wait(cell.move_time(cell.robot.reading(), q))
            cell.robot.move_to(q)
        except DataError as e:
            raise DataError(e.what, where=f"pose {i}, {e.where}", fix=e.fix) from None
        cell.wait(settle_s)
        W = np.array([sensor.read_wrench() for _ in range(int(samples))])
        cell.wait(samples / sensor.sample_rate_hz)
        row = {"pose": i, "t": cell.time_s}
        row.update(dict(zip(cell.joint_names, cell.robot.reading())))
        for k, ax in enumerate(("fx", "fy", "fz", "tx", "ty", "tz")):
            row[ax] = float(W[:, k].mean())
            row[ax + "_std"] = float(W[:, k].std(ddof=1)) if samples > 1 else 0.0
        rows.append(row)
    df = pd.DataFrame(rows)
    df.attrs.update({"kind": "static wrenches", "robot": cell.model.name,
                     "joint_names": list(cell.joint_names),
                     "units": {"f": "N", "t": "N m", "joints": "rad / m"},
                     "frame": "sensor"})
    return df


def record_static_wrenches(cell, sensor: FTSensor, q_cmd, samples: int = 25,
                           rate_hz: float = 125.0, settle_s: float = 1.0) -> pd.DataFrame:
    """Visit static poses and log every F/T reading, as a recorder running meanwhile would
    (no averaging: :func:`measure_static_wrenches` averages).

    Returns
    -------
    pandas.DataFrame
        ``pose``, ``t`` (cell clock), the joint readings, ``fx fy fz`` (N), ``tx ty tz``
        (N·m): ``samples`` rows per pose at ``rate_hz``.
    """
    q_cmd = np.atleast_2d(np.asarray(q_cmd, float))
    rows = []
    for i, q in enumerate(q_cmd):
        cell.robot.check_command(q)
        cell.wait(cell.move_time(cell.robot.reading(), q))
        cell.robot.move_to(q)
        cell.wait(settle_s)
        for _ in range(int(samples)):
            w = sensor.read_wrench()
            row = {"pose": i, "t": cell.time_s}
            row.update(dict(zip(cell.joint_names, cell.robot.reading())))
            row.update(dict(zip(("fx", "fy", "fz", "tx", "ty", "tz"), w)))
            rows.append(row)
            cell.wait(1.0 / rate_hz)
    return pd.DataFrame(rows)
