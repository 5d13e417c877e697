"""The virtual cell's operator and work cell: touches with the true robot, the world drawing,
a fixture that can be knocked.

- :class:`TouchOperator` — what a commissioning engineer does with the jog keys, done on the
  virtual cell's ground truth: jogs the *true* robot (pinocchio truth, its own inverse
  kinematics) until the *true* tool tip touches a point within a jog accuracy, and records the
  controller's joint readings. The fits (:mod:`calibkit.steps.tcp_frames`, :mod:`calibkit.core.frames`) then use
  the controller's model (nominal or calibrated), so the TCP error honestly includes the
  kinematic error.
- :class:`VirtualWorld` — the cell's world (CAD) frame: where the robot base really stands and
  reference nests with drawing coordinates (and their manufacturing error).
- :class:`VirtualFixture` — a work-piece fixture with three frame marks and program features,
  which can be moved (the "re-teach only the work object" demonstration).

These are simulators, not analysis: nothing here is used by the step functions, and nothing
here needs the step (:mod:`calibkit.steps.tcp_frames`, :mod:`calibkit.core.frames`). The controller's inverse
kinematics is :func:`calibkit.core.compensate.inverse_kinematics`. The engineer's side (teaching a
work object from the touched points, the files) is the virtual operator's,
:mod:`calibkit.workflow.virtual.tcp_frames`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core import se3
from calibkit.core.errors import DataError

__all__ = ["TouchOperator", "VirtualWorld", "VirtualFixture", "HOME_POSES", "TOOL_DOWN"]

#: Configurations with the tool pointing down in front of the robot, to seed inverse kinematics.
HOME_POSES = {
    "ur10e": np.radians([0.0, -100.0, 100.0, -90.0, -90.0, 0.0]),
    "irb2600": np.radians([0.0, 10.0, 10.0, 0.0, 70.0, 0.0]),
    "ur10": np.radians([0.0, -100.0, 100.0, -90.0, -90.0, 0.0]),
    "kinova_gen3": np.radians([0.0, 19.0, 180.0, -74.0, 0.0, -87.0, 90.0]),
}


#: TCP orientation in base with the tool pointing straight down (x along base x): the default
#: orientation of the work-object touches (``calibkit.steps.tcp_frames.touch_orientations(1)[0]``).
TOOL_DOWN = np.diag([1.0, -1.0, -1.0])


def _check_frame(T, where: str) -> np.ndarray:
    """A finite, proper rigid transform (4, 4); DataError otherwise."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not se3.is_rotation(T[:3, :3]) \
            or not np.allclose(T[3], [0, 0, 0, 1]):
        raise DataError("Not a finite, right-handed rigid transform (4x4).", where=where,
                        fix="give a homogeneous transform (m).")
    return T


class _KinematicController:
    """A bare kinematic model as the controller's model (no compliance, accuracy unknown): the
    part of :class:`calibkit.steps.tcp_frames.ControllerModel` the operator uses."""

    compliance = None
    accuracy_mm = None

    def __init__(self, model):
        self.model = model

    def deflection(self, q) -> np.ndarray:
        return np.zeros_like(np.atleast_2d(np.asarray(q, float)))

    def flange2base(self, q) -> np.ndarray:
        return self.model.fk(np.atleast_2d(np.asarray(q, float)))


def _wrap_into_limits(km, q):
    """Revolute joints shifted by ±2π where that brings them inside their limits (same pose)."""
    q = np.array(q, float)
    rev = np.array([t == "revolute" for t in km.joint_types])
    lo, hi = km.lower, km.upper
    for sh in (2 * np.pi, -2 * np.pi):
        moved = q + sh
        fix = rev & ((q < lo) | (q > hi)) & (moved >= lo) & (moved <= hi)
        q = np.where(fix, moved, q)
    return q


class TouchOperator:
    """The virtual cell's operator: jogs the *true* robot until the *true* tool tip is where wanted.

    What a real operator does by eye, done on the virtual cell's ground truth (pinocchio): the
    wanted TCP pose (plus the jog error, σ per axis) is turned into a true flange pose, the true
    robot's inverse kinematics gives the joint angles, and the robot is jogged (closed loop on the
    true joints, through its servo, backlash and compliance) until it is there. What is recorded
    is what a real cell records: the controller's joint readings. Nothing of the truth reaches the
    fits.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    tcp2flange : (4, 4) array_like
        The tool's **true** TCP on the true flange (unknown to the fits).
    model : calibkit.steps.tcp_frames.ControllerModel or KinematicModel
        The controller's model: seeds the jogging, and drives the robot in :meth:`land`. A bare
        KinematicModel is driven as it is (no compliance, accuracy unknown); wrap it in a
        ControllerModel for what the TCP step records.
    jog_sigma : float
        Operator's jog accuracy, σ per axis, m.
    rng : numpy.random.Generator, optional
        For the jog errors (default: spawned from the cell's seed).
    q_home : (n,) array_like, optional
        A configuration near the work area (default :data:`HOME_POSES` for the built-in robots).
    unidirectional : bool
        Approach every final position from below (like the calibration plan), so that backlash
        is the same as during identification.
    """

    def __init__(self, vcell, tcp2flange, model, jog_sigma: float = 0.05e-3,
                 rng: np.random.Generator | None = None, q_home=None,
                 unidirectional: bool = True, settle_s: float = 2.0):
        self.vcell = vcell
        self.robot = vcell.robot
        self.tcp2flange = _check_frame(tcp2flange, "TouchOperator.tcp2flange")
        # a controller model (calibkit.steps.tcp_frames.ControllerModel: flange2base, deflection, ...) or a
        # bare kinematic model, driven without compliance
        self.model = model if hasattr(model, "flange2base") else _KinematicController(model)
        self.jog_sigma = float(jog_sigma)
        self.rng = rng if rng is not None else np.random.default_rng(
            np.random.SeedSequence([int(vcell.seed), 505]))
        n = self.robot.n
        if q_home is None:
            q_home = HOME_POSES.get(self.model.model.name, np.zeros(n))
        self.q_home = np.clip(np.asarray(q_home, float), self.robot.lower, self.robot.upper)
        self.unidirectional = bool(unidirectional)
        self.settle_s = float(settle_s)
        self.log: list[dict] = []

    # -- truth-side kinematics
    def _true_ik(self, flange2base, q0, tol=1e-13, max_iter=50):
        q = np.array(q0, float)
        h = 1e-7
        n = len(q)
        for _ in range(max_iter):
            T = self.robot.true_tool2base(q)
            e = se3.pose_error(flange2base[None], T[None])[0]
            J = np.empty((6, n))
            for j in range(n):
                dq = np.zeros(n)
                dq[j] = h
                J[:, j] = se3.pose_error(self.robot.true_tool2base(q + dq)[None], T[None])[0] / h
            step = np.linalg.solve(J.T @ J + 1e-10 * np.eye(n), J.T @ e)
            q = q + step
            if step @ step < tol:
                break
        err = se3.pose_error(flange2base[None], self.robot.true_tool2base(q)[None])[0]
        if np.linalg.norm(err[:3]) > 1e-7 or np.linalg.norm(err[3:]) > 1e-7:
            raise DataError("The virtual operator cannot reach this pose with the true robot.",
                            where="TouchOperator", fix="choose a point/orientation inside reach.")
        return q

    def _seed(self, flange2base):
        """Controller-model IK from home, approached in steps (continuation) for robustness."""
        from scipy.spatial.transform import Slerp

        from calibkit.core.compensate import inverse_kinematics  # the controller's IK

        km = self.model.model
        q = self.q_home[None].copy()
        T0 = km.fk(q)[0]
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix([T0[:3, :3], flange2base[:3, :3]]))
        for s in np.linspace(0.25, 1.0, 4):
            T = np.eye(4)
            T[:3, :3] = slerp([s]).as_matrix()[0] if s < 1 else flange2base[:3, :3]
            T[:3, 3] = (1 - s) * T0[:3, 3] + s * flange2base[:3, 3]
            q, ok = inverse_kinematics(km, T[None], q)
        q = _wrap_into_limits(km, q)
        if not ok[0] or np.any(q[0] < km.lower) or np.any(q[0] > km.upper):
            raise DataError("The tool cannot reach this pose within the joint limits.",
                            where="TouchOperator", fix="choose a point/orientation inside reach.")
        return q[0]

    def _move(self, q_cmd):
        q_cmd = np.clip(q_cmd, self.robot.lower, self.robot.upper)
        if self.unidirectional:
            off = getattr(self.vcell, "approach_offset", 0.01)
            self.robot.move_to(np.clip(q_cmd - off, self.robot.lower, self.robot.upper))
        qa = self.robot.move_to(q_cmd)
        self.vcell.wait(self.settle_s)
        return qa

    def default_point(self, drop: float = 0.15) -> np.ndarray:
        """A touch point in front of the robot: below the tool tip at the home pose by ``drop``
        (m), in base — where the tool can reach it from many orientations."""
        P = self.model.flange2base(self.q_home[None])[0] @ self.tcp2flange
        return P[:3, 3] - np.array([0.0, 0.0, drop])

    def true_tip(self) -> np.ndarray:
        """Where the true tool tip is now, in base (ground truth), m."""
        T = self.robot.true_tool2base(self.robot.actual()) @ self.tcp2flange
        return T[:3, 3].copy()

    def _drive(self, q_act_target, flange_target, tol=5e-6, max_iter=8):
        """Jog (closed loop on the true joints) until the true flange is at ``flange_target``."""
        q_cmd = q_act_target.copy()
        want = (flange_target @ self.tcp2flange)[:3, 3]
        best = None
        for _ in range(max_iter):
            qa = self._move(q_cmd)
            tip_now = (self.robot.true_tool2base(qa) @ self.tcp2flange)[:3, 3]
            tip_err = float(np.linalg.norm(tip_now - want))
            if best is None or tip_err < best[0]:
                best = (tip_err, q_cmd.copy())
            if tip_err < tol:
                break
            q_cmd = q_cmd + (q_act_target - qa)
        if best[0] >= tol:
            self._move(best[1])
        return self.robot.reading()

    def place_tcp(self, tcp2base, jog: bool = True, jog_axes=None) -> np.ndarray:
        """Put the true TCP at ``tcp2base`` (plus the jog error) and return the joint readings.

        Parameters
        ----------
        tcp2base : (4, 4) array_like
            Wanted true TCP pose in base.
        jog : bool
            Add the operator's jog error (σ per axis) to the position.
        jog_axes : (k, 3) array_like, optional
            Only along these base directions (e.g. lateral to a jog line).

        Returns
        -------
        (n,) array
            Joint readings logged by the controller.
        """
        P = np.array(tcp2base, float)
        if jog and self.jog_sigma > 0:
            if jog_axes is None:
                P[:3, 3] += self.rng.normal(0.0, self.jog_sigma, 3)
            else:
                for ax in np.atleast_2d(jog_axes):
                    P[:3, 3] += self.rng.normal(0.0, self.jog_sigma) * np.asarray(ax, float)
        Fd = P @ se3.inverse(self.tcp2flange)
        q_act = self._true_ik(Fd, self._seed(Fd))
        reading = self._drive(q_act, Fd)
        self.log.append({"tcp2base_wanted": P, "reading": reading})
        return reading

    def touch(self, point, rotation) -> np.ndarray:
        """Touch ``point`` (base, m) with the TCP oriented as ``rotation`` (3, 3); readings (n,)."""
        P = np.eye(4)
        P[:3, :3] = rotation
        P[:3, 3] = point
        return self.place_tcp(P)

    def touches(self, point, rotations) -> np.ndarray:
        """:meth:`touch` for each rotation (N, 3, 3); readings (N, n)."""
        return np.array([self.touch(point, R) for R in rotations])

    def touch_points(self, points, rotation) -> np.ndarray:
        """Touch each point (K, 3) with one orientation; readings (K, n)."""
        return np.array([self.touch(p, rotation) for p in np.atleast_2d(points)])

    def elongator_poses(self, point, rotation, distance: float = 0.15, with_x: bool = True):
        """Readings for XYZ+Z / XYZ+X+Z: reference on ``point``, then jogged without reorienting
        so that ``point`` lies on the tool's true +Z axis (and +X axis) at ``distance``.

        The operator aligns by eye: the jog error is lateral to the axis (σ per axis).

        Returns
        -------
        dict of (n,) arrays: ``reference``, ``z`` and (with_x) ``x``.
        """
        R = np.asarray(rotation, float)
        P = np.eye(4)
        P[:3, :3] = R
        P[:3, 3] = point
        out = {"reference": self.place_tcp(P)}
        for key, ax in (("z", 2), ("x", 0)) if with_x else (("z", 2),):
            Q = P.copy()
            Q[:3, 3] = np.asarray(point, float) - distance * R[:, ax]
            lateral = [R[:, k] for k in range(3) if k != ax]
            out[key] = self.place_tcp(Q, jog_axes=lateral)
        return out

    def effective_truth(self, point, rotations) -> dict:
        """The true TCP *as this controller model sees it* (virtual cell, for scoring only).

        A model's flange is not the physical flange: a calibration cannot see where along the
        last link the flange is (those parameters are removed as unobservable; the base frame
        likewise), and a nominal model is off in a pose-dependent way. The TCP a given model
        needs is the offset that makes its tips coincide when the *true* tip really is on one
        point. Here the true tip is placed exactly on ``point`` (no jog error) at validation
        orientations other than the touches', and the offset ``t`` minimising the spread of the
        model's tips ``flange2base_model(readings) · t`` about their mean is solved on the
        centred equations ``(R_j − R̄) t = −(p_j − p̄)`` (no fixed-point unknown, a different
        formulation from :func:`tcp_from_touches`).

        Parameters
        ----------
        point : (3,) array_like
            Work point in base, m.
        rotations : (M, 3, 3) array_like
            TCP orientations (use others than the touches', e.g. :func:`touch_orientations` with
            another tilt and jitter), M ≥ 6 recommended.

        Returns
        -------
        dict
            ``tcp2flange`` (4, 4) effective truth (rotation: the true TCP's rotation seen through
            the model's mean flange error), ``spread_mm`` (RMS distance of the model's tips from
            their mean with that TCP: how well one TCP can serve this model there),
            ``true_tcp2flange`` (on the physical flange), ``flange_offset_mm`` (effective minus
            physical TCP: the part no touch can see, and none needs to).
        """
        saved = self.jog_sigma
        self.jog_sigma = 0.0
        try:
            Fm, Ft = [], []
            for R in rotations:
                P = np.eye(4)
                P[:3, :3] = R
                P[:3, 3] = point
                r = self.place_tcp(P, jog=False)
                Ft.append(self.robot.true_tool2base(self.robot.actual()))
                Fm.append(self.model.flange2base(r[None])[0])
        finally:
            self.jog_sigma = saved
        Fm, Ft = np.array(Fm), np.array(Ft)
        Rm, pm = Fm[:, :3, :3], Fm[:, :3, 3]
        A = (Rm - Rm.mean(axis=0)).reshape(-1, 3)
        b = -(pm - pm.mean(axis=0)).reshape(-1)
        t = np.linalg.lstsq(A, b, rcond=None)[0]
        tips = np.einsum("nij,j->ni", Rm, t) + pm
        spread = np.linalg.norm(tips - tips.mean(axis=0), axis=1)
        # orientation: the model's flange rotation error, mean over the poses, applied to the TCP
        Rerr = Rotation.from_matrix(np.einsum("nji,njk->nik", Rm, Ft[:, :3, :3])).mean()
        T = np.eye(4)
        T[:3, :3] = Rerr.as_matrix() @ self.tcp2flange[:3, :3]
        T[:3, 3] = t
        return {"tcp2flange": T, "spread_mm": float(np.sqrt(np.mean(spread ** 2)) * 1e3),
                "true_tcp2flange": self.tcp2flange.copy(),
                "flange_offset_mm": float(np.linalg.norm(t - self.tcp2flange[:3, 3]) * 1e3),
                "n_poses": int(len(Fm))}

    # -- the controller side
    def land(self, points, rotation, tcp2flange_fit) -> np.ndarray:
        """Drive the controller's TCP (model + fitted TCP) to ``points``; where the true tip lands.

        Parameters
        ----------
        points : (K, 3) array_like
            Targets in base, m.
        rotation : (3, 3) array_like
            TCP orientation at the targets.
        tcp2flange_fit : (4, 4) array_like
            The TCP the controller uses.

        Returns
        -------
        (K, 3) array
            True tip positions in base (ground truth), m.
        """
        from calibkit.core.compensate import inverse_kinematics

        km = self.model.model
        out = []
        for p in np.atleast_2d(points):
            P = np.eye(4)
            P[:3, :3] = rotation
            P[:3, 3] = p
            Fd = P @ se3.inverse(tcp2flange_fit)
            q, ok = inverse_kinematics(km, Fd[None], self._seed(Fd)[None],
                                       deflection=(self.model.deflection
                                                   if self.model.compliance is not None else None))
            if not ok[0]:
                raise DataError("The controller's inverse kinematics did not converge.",
                                where="TouchOperator.land", fix="choose a reachable target.")
            self._move(q[0])
            out.append(self.true_tip())
        return np.array(out)

    def run_program(self, q_cmd) -> np.ndarray:
        """Move to each joint command (M, n) and return the true tip positions (M, 3) in base."""
        out = []
        for q in np.atleast_2d(q_cmd):
            self._move(np.asarray(q, float))
            out.append(self.true_tip())
        return np.array(out)

    def measure_tip(self, q_cmd, rng: np.random.Generator | None = None) -> np.ndarray:
        """Run joint commands and measure the tip with the cell's tracker (an SMR in a nest at
        the TCP, a wide-angle cat's-eye reflector turned towards the tracker at the first pose).

        Returns
        -------
        (M, 3) array
            Measured tip in the tracker frame, m (NaN where not visible).
        """
        from calibkit.sim.tracker import LaserTracker

        q_cmd = np.atleast_2d(q_cmd)
        trk = self.vcell.tracker
        self._move(q_cmd[0])
        tip = self.robot.true_tool2base(self.robot.actual()) @ self.tcp2flange
        beam = trk.tracker2base[:3, 3] - tip[:3, 3]
        z = tip[:3, :3].T @ (beam / np.linalg.norm(beam))  # nest normal in the TCP frame
        x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
        x /= np.linalg.norm(x)
        S = np.eye(4)
        S[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        smr = LaserTracker(rng if rng is not None else self.rng, tracker2base=trk.tracker2base,
                           target2tool=self.tcp2flange @ S, mpe_const=trk.mpe_const,
                           mpe_per_m=trk.mpe_per_m, acceptance_half_angle=np.radians(60.0))
        out = []
        for q in q_cmd:
            self._move(np.asarray(q, float))
            T = self.robot.true_tool2base(self.robot.actual()) @ smr.target2tool
            out.append(smr.measure(T).position)
        return np.array(out)

    def measure_6dof(self, q_cmd, target2tcp=None, rng: np.random.Generator | None = None):
        """Run joint commands and measure a 6-DoF target on the tool with a tracker.

        Parameters
        ----------
        q_cmd : (M, n) array_like
        target2tcp : (4, 4) array_like, optional
            The target's pose relative to the TCP (the adapter; default: a T-Probe 60 mm behind
            the tip, facing the tracker at the first pose).

        Returns
        -------
        readings : (M, n) array
            Joint readings.
        target2tracker : (M, 4, 4) array
            Measured target poses.
        target2tcp : (4, 4) array
            The adapter pose used (known from its calibration certificate).
        """
        from calibkit.sim.tracker import LaserTracker

        q_cmd = np.atleast_2d(q_cmd)
        trk = self.vcell.tracker
        if target2tcp is None:
            self._move(q_cmd[0])
            tip = self.robot.true_tool2base(self.robot.actual()) @ self.tcp2flange
            beam = trk.tracker2base[:3, 3] - tip[:3, 3]
            z = tip[:3, :3].T @ (beam / np.linalg.norm(beam))
            x = np.cross([0.0, 1.0, 0.0], z)
            x /= np.linalg.norm(x)
            target2tcp = np.eye(4)
            target2tcp[:3, :3] = np.column_stack([x, np.cross(z, x), z])
            target2tcp[:3, 3] = [0.0, 0.0, -0.06]
        G = _check_frame(target2tcp, "target2tcp")
        probe = LaserTracker(rng if rng is not None else self.rng, tracker2base=trk.tracker2base,
                             target2tool=self.tcp2flange @ G, six_dof=True,
                             mpe_const=trk.mpe_const, mpe_per_m=trk.mpe_per_m,
                             acceptance_half_angle=np.radians(60.0))
        readings, poses = [], []
        for q in q_cmd:
            self._move(np.asarray(q, float))
            T = self.robot.true_tool2base(self.robot.actual()) @ probe.target2tool
            m = probe.measure(T)
            M = np.full((4, 4), np.nan)
            if m.visible:
                w, x_, y_, z_ = m.quaternion
                M = np.eye(4)
                M[:3, :3] = Rotation.from_quat([x_, y_, z_, w]).as_matrix()
                M[:3, 3] = m.position
            readings.append(self.robot.reading())
            poses.append(M)
        return np.array(readings), np.array(poses), G

    def controller_points(self, q, tcp2flange_fit) -> np.ndarray:
        """TCP positions (K, 3) the controller computes from readings q (K, n), m."""
        return (self.model.flange2base(q) @ np.asarray(tcp2flange_fit, float))[:, :3, 3]


# ----------------------------------------------------------------------------- virtual world
class VirtualWorld:
    """The virtual cell's world (CAD) frame: where the robot base really stands, and reference
    nests whose world coordinates come from the cell drawing.

    Parameters
    ----------
    base2world : (4, 4) array_like
        True pose of the robot base in the world (truth; unknown to the fits).
    nests_world : (K, 3) array_like
        Reference nests in world/CAD coordinates, m. The first three are the table marks used by
        the 3-point method (origin, +X, +XY), the rest floor/pillar nests for the tracker.
    rng : numpy.random.Generator
        Draws the nests' manufacturing error (their true positions differ from the drawing).
    nest_sigma : float
        σ per axis of that error, m (20 µm).
    """

    def __init__(self, base2world, nests_world, rng: np.random.Generator,
                 nest_sigma: float = 20e-6):
        self.base2world = _check_frame(base2world, "VirtualWorld.base2world").copy()
        self.nests_world = np.asarray(nests_world, float).reshape(-1, 3)
        self.nest_sigma = float(nest_sigma)
        self._true_world = self.nests_world + rng.normal(0.0, nest_sigma, self.nests_world.shape)

    @classmethod
    def default(cls, rng: np.random.Generator, work_point=None) -> "VirtualWorld":
        """A robot on a 750 mm pedestal at world (1.5, 0.8), turned 160°, with a table in front
        and four floor nests.

        The table's marks (origin, +X and +Y 400 mm away along the world axes, world
        coordinates rounded to the millimetre as on a drawing) sit near ``work_point`` (in base,
        m; default: in front of a UR10e, table at z = 0.95 m in the world).
        """
        B = se3.trans([1.5, 0.8, 0.75]) @ se3.rot_z(np.radians(160.0))
        if work_point is None:
            o = np.array([2.0, 0.6, 0.95])
        else:
            ob = np.asarray(work_point, float) + [0.06, 0.18, -0.13]
            o = np.round(B[:3, :3] @ ob + B[:3, 3], 3)
        nests = [o, o + [0.4, 0.0, 0.0], o + [0.0, 0.4, 0.0],
                 [0.5, -0.5, 0.0], [3.5, -0.5, 0.0], [3.5, 2.5, 0.0], [0.5, 2.5, 0.3]]
        return cls(B, nests, rng)

    @property
    def world2base(self) -> np.ndarray:
        return se3.inverse(self.base2world)

    def nests_in_base(self) -> np.ndarray:
        """True nest positions in the robot base (truth), (K, 3) m."""
        W = self.world2base
        return self._true_world @ W[:3, :3].T + W[:3, 3]

    def measure_nests(self, tracker) -> np.ndarray:
        """Measure every nest with a :class:`calibkit.sim.LaserTracker` (SMR turned towards the
        tracker); returns the points in the tracker frame (K, 3), m (NaN on drop-out)."""
        out = []
        head = tracker.tracker2base[:3, 3]
        for p in self.nests_in_base():
            z = head - p
            z /= np.linalg.norm(z)
            x = np.cross([0.0, 0.0, 1.0], z)
            x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0, 0])
            T = np.eye(4)
            T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
            T[:3, 3] = p
            out.append(tracker.measure(T).position)
        return np.array(out)

    def table2world(self) -> np.ndarray:
        """The table frame of the drawing (marks 1–3: origin, +X, +XY) in world, exact CAD."""
        o, x, y = self.nests_world[:3]
        ex = (x - o) / np.linalg.norm(x - o)
        ez = np.cross(ex, y - o)
        ez /= np.linalg.norm(ez)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([ex, np.cross(ez, ex), ez])
        T[:3, 3] = o
        return T


# ----------------------------------------------------------------------------- virtual fixture
class VirtualFixture:
    """A fixture (work piece holder) in the virtual cell, with three frame marks and features.

    The fixture's own frame has its origin at the first mark, +X through the second and the
    third mark on +Y (marks at right angles, ``spacing`` apart), Z up. ``features`` are program
    points (e.g. weld or pick points) on the fixture, in the fixture's frame. Its pose in the
    robot's base, ``fixture2base``, is the truth (for the demonstration and tests only); the
    robot only ever touches the marks.

    Parameters
    ----------
    fixture2base : (4, 4) array_like
        True pose, m.
    spacing : (2,) tuple
        Distance of the +X and +Y marks from the origin mark, m.
    features : (K, 3) array_like, optional
        Feature points in the fixture frame, m (default: 5 points on the top face).
    """

    def __init__(self, fixture2base, spacing=(0.25, 0.18), features=None):
        self.fixture2base = _check_frame(fixture2base, "VirtualFixture.fixture2base").copy()
        sx, sy = spacing
        self.marks = np.array([[0.0, 0.0, 0.0], [sx, 0.0, 0.0], [0.0, sy, 0.0]])
        if features is None:
            features = [[0.05, 0.04, 0.0], [0.20, 0.03, 0.0], [0.12, 0.09, 0.0],
                        [0.04, 0.15, 0.0], [0.21, 0.14, 0.0]]
        self.features = np.asarray(features, float).reshape(-1, 3)

    def marks_in_base(self) -> np.ndarray:
        """True mark positions in base, (3, 3) m (origin, +X, +Y)."""
        T = self.fixture2base
        return self.marks @ T[:3, :3].T + T[:3, 3]

    def features_in_base(self) -> np.ndarray:
        """True feature positions in base, (K, 3) m."""
        T = self.fixture2base
        return self.features @ T[:3, :3].T + T[:3, 3]

    def moved(self, shift=(0.010, 0.0, 0.0), angle_deg: float = 1.0, axis="z") -> "VirtualFixture":
        """The same fixture bumped by ``shift`` (m, in base) and rotated ``angle_deg`` about its
        own ``axis`` (a knocked fixture: 10 mm and 1° by default)."""
        T = self.fixture2base.copy()
        R = Rotation.from_euler(axis, angle_deg, degrees=True).as_matrix()
        T[:3, :3] = T[:3, :3] @ R
        T[:3, 3] = T[:3, 3] + np.asarray(shift, float)
        out = VirtualFixture(T, features=self.features)
        out.marks = self.marks.copy()
        return out
