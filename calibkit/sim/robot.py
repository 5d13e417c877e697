"""The "true" robot of the virtual cell: a pinocchio model whose geometry, joints and structure
deviate from the nominal model by realistic amounts.

Rule 1 of the virtual cell: the truth is computed along a different code path from the one
that identifies it. The true robot is a pinocchio ``Model`` built from the nominal model's URDF
export, whose ``jointPlacements`` (and tool frame placement) are perturbed by small random rigid
errors; its forward kinematics are pinocchio's ``forwardKinematics`` /
``updateFramePlacements``. calibkit's own MDH forward kinematics are never used here.

Joint-angle bookkeeping (one convention, used everywhere)
--------------------------------------------------------
The robot is *commanded in encoder readings* ``q_cmd`` (what a robot program contains). The
servo holds the motor-side angle ``theta_m = q_cmd + servo noise``; the controller logs the
quantised encoder value ``reading = round(theta_m / resolution) * resolution``. The true joint
angle seen by the links is::

    q_true = theta_m + zero_offset + backlash + deflection + joint noise

* ``zero_offset`` — encoder zero (mastering) error, constant per joint;
* ``backlash = -(b / 2) * s`` with ``s = ±1`` the sign of the last motion of that joint (the
  output lags behind the motor); a unidirectional approach makes it the constant ``-b / 2``;
* ``deflection = -g(q_true) / k`` — the joint sags under gravity and payload, ``g`` being
  pinocchio's generalized gravity (``computeGeneralizedGravity``) of the true model with the
  payload added to the last body (solved by fixed-point iteration);
* ``joint noise`` — the hidden, non-repeatable part (repeatability, ISO 9283 RP).

Thermal growth scales the translation parts of all placements by ``1 + alpha * dT(t)`` with
``dT(t) = dT_max * (1 - exp(-t / tau))``, ``t`` the cell clock (robot running since ``t = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import pinocchio as pin

from calibkit.core.errors import DataError, ModelError

__all__ = ["SimConfig", "TrueRobot"]


@dataclass(frozen=True)
class SimConfig:
    """Error magnitudes of the virtual robot (SI units). Defaults are a typical 10 kg-class arm.

    Attributes
    ----------
    placement_translation_sigma : float
        σ of each joint placement's translation error, per axis, m (0.2 mm).
    placement_rotation_sigma : float
        σ of each joint placement's rotation error (rotation vector), per axis, rad (0.3 mrad).
    zero_offset_sigma : float
        σ of the encoder zero error of a revolute joint, rad (1 mrad).
    zero_offset_sigma_prismatic : float
        σ of the encoder zero error of a prismatic joint, m (0.1 mm).
    compliance : bool
        Joints deflect under gravity and payload.
    stiffness : tuple of float or None
        Per-joint stiffness, N·m/rad (revolute) or N/m (prismatic). None: geometric from
        ``stiffness_base`` on joint 1 down to ``stiffness_wrist`` on the last joint.
    stiffness_base, stiffness_wrist : float
        Ends of the default stiffness range, N·m/rad (1e6 and 2e5).
    stiffness_prismatic : float
        Default stiffness of a prismatic joint, N/m.
    stiffness_spread : float
        Relative σ of the random per-joint variation around the default stiffness.
    link_mass_per_m : float
        Only when the nominal model has no link inertials: each link becomes a point mass of
        this many kg per metre of link length at the link's mid-point (a crude stand-in), kg/m.
    gravity : tuple of float
        Gravity in the base frame, m/s² (robot standing upright on the floor).
    thermal_alpha : float
        Linear expansion coefficient of the links, 1/K (aluminium, 2.3e-5).
    thermal_dt_max : float
        Steady-state temperature rise of the arm, K.
    thermal_tau : float
        Thermal time constant, s (35 min).
    ambient_c : float
        Ambient (cold robot) temperature, °C.
    temperature_noise_c, temperature_resolution_c : float
        Noise σ and resolution of the joint-temperature reading, °C.
    backlash_min, backlash_max : float
        Per-joint backlash b is uniform in this range, rad (0.1–0.2 mrad).
    backlash_prismatic : float
        Backlash of a prismatic joint, m.
    encoder_bits : int or None
        Encoder resolution 2π / 2**bits rad at the joint output (20 bits ≈ 6 µrad); None: no
        quantisation.
    encoder_resolution_prismatic : float
        Encoder resolution of a prismatic joint, m.
    servo_noise_counts : float
        σ of the servo's hold position in encoder counts (visible in the readings).
    repeatability_sigma : float
        σ of the hidden joint noise, rad; 4 µrad gives an ISO RP of about ±0.03 mm on a
        1.3 m-reach arm.
    repeatability_sigma_prismatic : float
        Same for a prismatic joint, m.
    """

    placement_translation_sigma: float = 0.2e-3
    placement_rotation_sigma: float = 0.3e-3
    zero_offset_sigma: float = 1.0e-3
    zero_offset_sigma_prismatic: float = 0.1e-3
    compliance: bool = True
    stiffness: tuple | None = None
    stiffness_base: float = 1.0e6
    stiffness_wrist: float = 2.0e5
    stiffness_prismatic: float = 1.0e7
    stiffness_spread: float = 0.1
    link_mass_per_m: float = 10.0
    gravity: tuple = (0.0, 0.0, -9.81)
    thermal_alpha: float = 2.3e-5
    thermal_dt_max: float = 5.0
    thermal_tau: float = 35 * 60.0
    ambient_c: float = 20.0
    temperature_noise_c: float = 0.05
    temperature_resolution_c: float = 0.1
    backlash_min: float = 0.1e-3
    backlash_max: float = 0.2e-3
    backlash_prismatic: float = 10e-6
    encoder_bits: int | None = 20
    encoder_resolution_prismatic: float = 1e-6
    servo_noise_counts: float = 1.0
    repeatability_sigma: float = 4e-6
    repeatability_sigma_prismatic: float = 4e-6

    @classmethod
    def error_free(cls) -> "SimConfig":
        """A robot that *is* its nominal model: no geometric, compliance, thermal, backlash,
        quantisation or noise error (instrument noise is the tracker's business)."""
        return cls(placement_translation_sigma=0.0, placement_rotation_sigma=0.0,
                   zero_offset_sigma=0.0, zero_offset_sigma_prismatic=0.0, compliance=False,
                   thermal_dt_max=0.0, temperature_noise_c=0.0, backlash_min=0.0,
                   backlash_max=0.0, backlash_prismatic=0.0, encoder_bits=None,
                   encoder_resolution_prismatic=0.0, servo_noise_counts=0.0,
                   repeatability_sigma=0.0, repeatability_sigma_prismatic=0.0)

    def with_(self, **changes) -> "SimConfig":
        """Copy with some fields changed (``SimConfig().with_(compliance=False)``)."""
        known = {f.name for f in fields(self)}
        bad = sorted(set(changes) - known)
        if bad:
            raise ModelError(f"Unknown SimConfig field(s) {bad}.", where="SimConfig.with_",
                             fix=f"Use one of {sorted(known)}.")
        return replace(self, **changes)


def _se3_from_matrix(T: np.ndarray) -> pin.SE3:
    return pin.SE3(np.array(T[:3, :3]), np.array(T[:3, 3]))


class TrueRobot:
    """The physical robot of the virtual cell (ground truth), built on pinocchio.

    Parameters
    ----------
    nominal : calibkit.core.kinematics.KinematicModel
        Nominal model; only its URDF export, joint names/types/limits and link inertials are used.
    rng : numpy.random.Generator
        Draws the true errors at construction, then the noise of every move.
    config : SimConfig, optional
        Error magnitudes.
    payload_kg : float, optional
        Payload mass on the tool, kg.
    payload_com : (3,) array_like, optional
        Payload centre of mass in the tool frame, m.
    payload_inertia : (3, 3) array_like, optional
        Payload inertia about its CoM, in the tool frame, kg·m² (default: point mass).

    Notes
    -----
    The robot keeps an internal state (last command, last motion direction per joint, true
    angles). Time is set by the owner (the :class:`~calibkit.sim.cell.VirtualCell` clock)
    through :attr:`time_s`.
    """

    def __init__(self, nominal, rng: np.random.Generator, config: SimConfig | None = None,
                 payload_kg: float = 0.0, payload_com=(0.0, 0.0, 0.0), payload_inertia=None):
        if not isinstance(rng, np.random.Generator):
            raise ModelError("TrueRobot needs a numpy.random.Generator.",
                             where="TrueRobot(rng=...)",
                             fix="Pass numpy.random.default_rng(seed).")
        self.nominal = nominal
        self.config = config = config if config is not None else SimConfig()
        self.rng = rng
        self.joint_names = list(nominal.joint_names)
        self.joint_types = list(nominal.joint_types)
        self.n = n = nominal.n_joints
        self.lower = np.asarray(nominal.lower, float)
        self.upper = np.asarray(nominal.upper, float)
        self._revolute = np.array([t == "revolute" for t in self.joint_types])

        try:
            self.model = pin.buildModelFromXML(nominal.to_urdf_string())
        except Exception as e:  # pinocchio raises RuntimeError / ValueError on bad URDF
            raise ModelError(f"pinocchio cannot build the nominal URDF: {e}",
                             where=f"model {nominal.name}",
                             fix="Check the model exports a valid URDF (to_urdf_string).") from None
        self.model.gravity = pin.Motion(np.asarray(config.gravity, float), np.zeros(3))
        self._jid, self._iq, self._iv = [], [], []
        for name in self.joint_names:
            if not self.model.existJointName(name):
                raise ModelError(f"Joint {name!r} is missing from the URDF export.",
                                 where=f"model {nominal.name}", fix="Report this as a bug.")
            jid = self.model.getJointId(name)
            if self.model.joints[jid].nq != 1:
                raise ModelError(f"Joint {name!r} is not a 1-DoF joint in pinocchio.",
                                 where=f"model {nominal.name}",
                                 fix="Use revolute or prismatic joints with limits.")
            self._jid.append(jid)
            self._iq.append(self.model.joints[jid].idx_q)
            self._iv.append(self.model.joints[jid].idx_v)
        if self.model.nq != n:
            raise ModelError(f"The URDF export has {self.model.nq} DoF, the model {n}.",
                             where=f"model {nominal.name}", fix="Report this as a bug.")
        if not self.model.existFrame("tool"):
            raise ModelError("The URDF export has no frame named 'tool'.",
                             where=f"model {nominal.name}", fix="Report this as a bug.")
        self._tool_fid = self.model.getFrameId("tool")
        self._tool_jid = self.model.frames[self._tool_fid].parentJoint

        # ---- true geometry: rigid errors on every joint placement and on the tool frame
        nominal_placements = [self.model.jointPlacements[j].copy() for j in self._jid]
        nominal_tool = self.model.frames[self._tool_fid].placement.copy()
        self.placement_errors = []  # (n + 1) SE3 errors, right-multiplied; last = tool
        for _ in range(n + 1):
            w = rng.normal(0.0, config.placement_rotation_sigma, 3)
            t = rng.normal(0.0, config.placement_translation_sigma, 3)
            self.placement_errors.append(pin.SE3(pin.exp3(w), t))
        self._cold = [P * E for P, E in zip(nominal_placements + [nominal_tool],
                                             self.placement_errors)]
        sig0 = np.where(self._revolute, config.zero_offset_sigma,
                        config.zero_offset_sigma_prismatic)
        self.zero_offsets = rng.normal(0.0, 1.0, n) * sig0
        # ---- joint stiffness
        if config.stiffness is not None:
            k = np.asarray(config.stiffness, float)
            if k.shape != (n,) or np.any(k <= 0):
                raise ModelError(f"SimConfig.stiffness must be {n} positive values.",
                                 where="SimConfig.stiffness", fix="Give one value per joint.")
        else:
            frac = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
            k = config.stiffness_base * (config.stiffness_wrist / config.stiffness_base) ** frac
            k = np.where(self._revolute, k, config.stiffness_prismatic)
        spread = np.clip(1.0 + config.stiffness_spread * rng.normal(0.0, 1.0, n), 0.5, 1.5)
        self.stiffness = k * spread
        self.backlash = np.where(self._revolute,
                                 rng.uniform(config.backlash_min, config.backlash_max, n),
                                 config.backlash_prismatic)
        if config.encoder_bits is None:
            res = np.where(self._revolute, 0.0, config.encoder_resolution_prismatic)
        else:
            res = np.where(self._revolute, 2 * np.pi / 2 ** config.encoder_bits,
                           config.encoder_resolution_prismatic)
        self.encoder_resolution = res
        self._joint_noise = np.where(self._revolute, config.repeatability_sigma,
                                     config.repeatability_sigma_prismatic)

        # ---- masses: the nominal inertials (already in the URDF) or a crude fallback
        if getattr(nominal, "link_inertials", None) is None:
            self._fallback_inertias()
        self.payload_kg = 0.0
        self._bare_tool_inertia = self.model.inertias[self._tool_jid].copy()
        self.set_payload(payload_kg, payload_com, payload_inertia)

        self.data = self.model.createData()
        self._scale = None
        self.time_s = 0.0
        self._apply_thermal()
        # ---- state: start at the nominal zero of each joint clipped into the limits
        self._cmd = np.clip(np.zeros(n), self.lower, self.upper)
        self._direction = np.ones(n)
        self._theta_m = self._cmd.copy()
        self._reading = self._quantise(self._theta_m)
        self._q_true = self._settle(self._theta_m + self.zero_offsets
                                    - 0.5 * self.backlash * self._direction)

    # ------------------------------------------------------------------ configuration
    def _fallback_inertias(self) -> None:
        """Point masses at link mid-points (only when the nominal model has no inertials)."""
        q0 = pin.neutral(self.model)
        data = self.model.createData()
        pin.forwardKinematics(self.model, data, q0)
        pin.updateFramePlacements(self.model, data)
        for i, jid in enumerate(self._jid):
            a = data.oMi[jid]
            b = data.oMi[self._jid[i + 1]] if i + 1 < self.n else data.oMf[self._tool_fid]
            length = float(np.linalg.norm(b.translation - a.translation))
            mass = max(self.config.link_mass_per_m * length, 0.2)
            mid_local = a.actInv(0.5 * (a.translation + b.translation))
            self.model.inertias[jid] = pin.Inertia(mass, mid_local, np.zeros((3, 3)))

    def set_payload(self, mass_kg: float, com=(0.0, 0.0, 0.0), inertia=None) -> None:
        """Mount a payload on the tool.

        Parameters
        ----------
        mass_kg : float
            Payload mass, kg (0 removes it).
        com : (3,) array_like
            Centre of mass in the tool frame, m.
        inertia : (3, 3) array_like, optional
            Inertia about the CoM in the tool frame, kg·m² (default 0: point mass).
        """
        if not np.isfinite(mass_kg) or mass_kg < 0:
            raise DataError(f"Payload mass {mass_kg!r} kg is not a non-negative number.",
                            where="payload_kg", fix="Give the payload mass in kg.")
        com = np.asarray(com, float).reshape(3)
        inertia = np.zeros((3, 3)) if inertia is None else np.asarray(inertia, float)
        self.payload_kg = float(mass_kg)
        self.payload_com = com
        self.payload_inertia = inertia
        total = self._bare_tool_inertia.copy()
        if mass_kg > 0:
            tool_in_joint = self.model.frames[self._tool_fid].placement
            total = total + tool_in_joint.act(pin.Inertia(float(mass_kg), com, inertia))
        self.model.inertias[self._tool_jid] = total

    # ------------------------------------------------------------------ thermal
    def delta_t(self, t: float | None = None) -> float:
        """Temperature rise of the arm above ambient at time ``t`` (s; default now), K."""
        t = self.time_s if t is None else t
        c = self.config
        return c.thermal_dt_max * (1.0 - np.exp(-max(t, 0.0) / c.thermal_tau))

    def temperature_c(self) -> float:
        """Joint-temperature reading at the current time, °C (noisy, quantised)."""
        c = self.config
        value = c.ambient_c + self.delta_t() + self.rng.normal(0.0, 1.0) * c.temperature_noise_c
        if c.temperature_resolution_c > 0:
            value = np.round(value / c.temperature_resolution_c) * c.temperature_resolution_c
        return float(value)

    def _apply_thermal(self) -> None:
        scale = 1.0 + self.config.thermal_alpha * self.delta_t()
        if scale == self._scale:
            return
        for jid, P in zip(self._jid, self._cold[:-1]):
            self.model.jointPlacements[jid] = pin.SE3(P.rotation, P.translation * scale)
        T = self._cold[-1]
        self.model.frames[self._tool_fid].placement = pin.SE3(T.rotation, T.translation * scale)
        self._scale = scale

    # ------------------------------------------------------------------ joint physics
    def _pin_q(self, q: np.ndarray) -> np.ndarray:
        out = np.zeros(self.model.nq)
        out[self._iq] = q
        return out

    def gravity_torques(self, q_actual) -> np.ndarray:
        """Generalized gravity torques of the true model with payload.

        Parameters
        ----------
        q_actual : (n,) array_like
            True joint angles, rad / m.

        Returns
        -------
        (n,) array
            Torques the joints must exert to hold the arm, N·m (N for prismatic).
        """
        g = pin.computeGeneralizedGravity(self.model, self.data, self._pin_q(np.asarray(q_actual)))
        return np.asarray(g)[self._iv]

    def deflection(self, q_actual) -> np.ndarray:
        """Joint deflection under gravity and payload, ``-g(q) / k``, rad / m, shape (n,)."""
        if not self.config.compliance:
            return np.zeros(self.n)
        return -self.gravity_torques(q_actual) / self.stiffness

    def _settle(self, q_rigid: np.ndarray) -> np.ndarray:
        q = q_rigid.copy()
        if self.config.compliance:
            for _ in range(3):  # fixed point: the deflection is tiny, so this converges fast
                q = q_rigid + self.deflection(q)
        return q

    def _quantise(self, theta: np.ndarray) -> np.ndarray:
        res = self.encoder_resolution
        out = theta.copy()
        m = res > 0
        out[m] = np.round(theta[m] / res[m]) * res[m]
        return out

    @property
    def tool_frame_id(self) -> int:
        """Index of the tool frame (``"tool"``) in the true pinocchio model (:attr:`model`)."""
        return self._tool_fid

    @property
    def tool_joint_id(self) -> int:
        """Index of the joint that carries the tool frame in the true pinocchio model."""
        return self._tool_jid

    @property
    def command(self) -> np.ndarray:
        """The last joint command (encoder readings), rad / m, shape (n,)."""
        return self._cmd.copy()

    def check_command(self, q_cmd) -> np.ndarray:
        """Validate a joint command as the controller does before moving.

        Parameters
        ----------
        q_cmd : (n,) array_like
            Commanded joint readings, rad (revolute) or m (prismatic).

        Returns
        -------
        (n,) array
            The command as floats.

        Raises
        ------
        DataError
            Wrong shape, not finite, or outside the joint limits (naming the joint).
        """
        q = np.asarray(q_cmd, dtype=float)
        if q.shape != (self.n,):
            raise DataError(f"Joint command has shape {q.shape}, expected ({self.n},).",
                            where=f"joints {self.joint_names}",
                            fix="Pass one value per joint, rad (revolute) or m (prismatic).")
        if not np.all(np.isfinite(q)):
            raise DataError("Joint command contains NaN or inf.", where=f"{q}",
                            fix="Pass finite joint values.")
        bad = np.flatnonzero((q < self.lower - 1e-12) | (q > self.upper + 1e-12))
        if bad.size:
            j = bad[0]
            raise DataError(f"Joint {self.joint_names[j]} command {q[j]:.6g} is outside its "
                            f"limits [{self.lower[j]:.6g}, {self.upper[j]:.6g}].",
                            where=f"joint {self.joint_names[j]}",
                            fix="Keep commands inside the joint limits (the controller refuses).")
        return q

    def move_to(self, q_cmd) -> np.ndarray:
        """Move to a joint command given in encoder readings and settle.

        Parameters
        ----------
        q_cmd : (n,) array_like
            Commanded joint readings, rad (revolute) or m (prismatic).

        Returns
        -------
        (n,) array
            The true joint angles after the move (ground truth, not a reading).

        Raises
        ------
        DataError
            Command of the wrong shape, not finite or outside the joint limits.
        """
        q_cmd = self.check_command(q_cmd)
        self._apply_thermal()
        step = q_cmd - self._cmd
        self._direction = np.where(step > 0, 1.0, np.where(step < 0, -1.0, self._direction))
        self._cmd = q_cmd.copy()
        counts_sigma = self.config.servo_noise_counts * self.encoder_resolution
        self._theta_m = q_cmd + self.rng.normal(0.0, 1.0, self.n) * counts_sigma
        self._reading = self._quantise(self._theta_m)
        q_rigid = (self._theta_m + self.zero_offsets - 0.5 * self.backlash * self._direction
                   + self.rng.normal(0.0, 1.0, self.n) * self._joint_noise)
        self._q_true = self._settle(q_rigid)
        return self._q_true.copy()

    def reading(self) -> np.ndarray:
        """Joint readings the controller logs (quantised encoder values), rad / m, shape (n,)."""
        return self._reading.copy()

    def actual(self) -> np.ndarray:
        """True joint angles of the current state (ground truth), rad / m, shape (n,)."""
        return self._q_true.copy()

    # ------------------------------------------------------------------ true kinematics
    def _fk(self, q: np.ndarray) -> None:
        self._apply_thermal()
        pin.forwardKinematics(self.model, self.data, self._pin_q(q))
        pin.updateFramePlacements(self.model, self.data)

    def true_tool2base(self, q_actual) -> np.ndarray:
        """True tool2base from pinocchio on the perturbed model at the current temperature.

        Parameters
        ----------
        q_actual : (n,) or (N, n) array_like
            True joint angles (see :meth:`actual`), rad / m.

        Returns
        -------
        (4, 4) or (N, 4, 4) array
            tool2base.
        """
        q = np.asarray(q_actual, dtype=float)
        single = q.ndim == 1
        q = np.atleast_2d(q)
        out = np.empty((q.shape[0], 4, 4))
        for i, qi in enumerate(q):
            self._fk(qi)
            out[i] = self.data.oMf[self._tool_fid].homogeneous
        return out[0] if single else out

    def true_joint_origins(self, q_actual) -> np.ndarray:
        """Origins of the true (URDF) joint frames and of the tool, in base, m.

        Parameters
        ----------
        q_actual : (n,) array_like

        Returns
        -------
        (n + 1, 3) array
            Joint 1..n origins, then the tool origin.
        """
        return self.true_frames(q_actual)[1]

    def true_frames(self, q_actual) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`true_tool2base` and :meth:`true_joint_origins` from one FK pass.

        Parameters
        ----------
        q_actual : (n,) array_like

        Returns
        -------
        tool2base : (4, 4) array
        origins : (n + 1, 3) array, m
        """
        self._fk(np.asarray(q_actual, dtype=float))
        pts = [self.data.oMi[j].translation.copy() for j in self._jid]
        pts.append(self.data.oMf[self._tool_fid].translation.copy())
        return self.data.oMf[self._tool_fid].homogeneous.copy(), np.array(pts)

    def ground_truth(self) -> dict:
        """The true errors, for tests and benchmarks only (never for fitting).

        Returns
        -------
        dict
            ``placement_errors`` (n + 1, 4, 4) right-multiplied rigid errors of the joint
            placements and of the tool frame; ``zero_offsets`` (n,) rad/m; ``stiffness`` (n,);
            ``backlash`` (n,); ``encoder_resolution`` (n,); ``joint_noise_sigma`` (n,);
            ``delta_t`` K and ``thermal_scale`` at the current time; ``payload_kg``;
            ``payload_com`` (3,) m in tool.
        """
        return {
            "joint_names": list(self.joint_names),
            "placement_errors": np.array([E.homogeneous for E in self.placement_errors]),
            "zero_offsets": self.zero_offsets.copy(),
            "stiffness": self.stiffness.copy(),
            "backlash": self.backlash.copy(),
            "encoder_resolution": self.encoder_resolution.copy(),
            "joint_noise_sigma": self._joint_noise.copy(),
            "time_s": float(self.time_s),
            "delta_t": float(self.delta_t()),
            "thermal_scale": 1.0 + self.config.thermal_alpha * self.delta_t(),
            "payload_kg": self.payload_kg,
            "payload_com": self.payload_com.copy(),
        }
