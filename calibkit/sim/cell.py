"""The virtual cell: a true robot, a laser tracker and a clock, exporting what a real cell
exports (robot joint readings and tracker measurements).

Rule 2 of the virtual cell: it is a backend, not a shortcut. :meth:`VirtualCell.measure_poses`
returns the table a real measurement session produces; nothing in it is ground truth. The
truth is available separately (:attr:`VirtualCell.last_truth`, ``cell.robot.ground_truth()``,
``cell.tracker.tracker2base``) for tests and benchmarks only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.sim.robot import SimConfig, TrueRobot
from calibkit.sim.tracker import LaserTracker

__all__ = ["VirtualCell", "CSV_MAGIC", "measurements_to_csv"]

CSV_MAGIC = "# calibkit measurements v1"


class VirtualCell:
    """A robot cell with a laser tracker, played honestly.

    Parameters
    ----------
    model : calibkit.core.kinematics.KinematicModel
        Nominal model of the robot (the true robot deviates from it).
    seed : int, optional
        Seed of everything random in the cell (true errors, tracker placement, noise); the
        robot, the tracker and the pose sampler get independent streams spawned from it.
    config : SimConfig, optional
        Error magnitudes of the true robot (default ``SimConfig()``).
    payload_kg : float, optional
        Payload on the tool, kg.
    payload_com : (3,) array_like, optional
        Payload centre of mass in the tool frame, m.
    payload_inertia : (3, 3) array_like, optional
        Payload inertia about its CoM in the tool frame, kg·m².
    six_dof : bool, optional
        The tracker also measures the target orientation.
    tracker2base, target2tool : (4, 4) array_like, optional
        Tracker and SMR poses; default random (see :class:`LaserTracker`).
    tracker_options : dict, optional
        More keyword arguments for :class:`LaserTracker` (MPE, range, acceptance cone...).
    approach_offset : float, optional
        Unidirectional approach: each joint first goes this far below its target, rad / m.
    joint_speed, joint_accel : float, optional
        Trapezoidal joint-space motion used to advance the clock, rad/s and rad/s².

    Attributes
    ----------
    robot : TrueRobot
    tracker : LaserTracker
    time_s : float
        The cell clock, s since the robot was switched on.
    last_truth : dict or None
        Ground truth of the last :meth:`measure_poses` call: ``q_true`` (N, n),
        ``target2base`` (N, 4, 4). For tests and benchmarks only.
    """

    def __init__(self, model, seed: int = 7, config: SimConfig | None = None,
                 payload_kg: float = 0.0, payload_com=(0.0, 0.0, 0.05), payload_inertia=None,
                 six_dof: bool = False, tracker2base=None, target2tool=None,
                 tracker_options: dict | None = None, approach_offset: float = 0.01,
                 joint_speed: float = 1.0, joint_accel: float = 2.0):
        self.model = model
        self.seed = seed
        self.config = config if config is not None else SimConfig()
        robot_ss, tracker_ss, sampler_ss = np.random.SeedSequence(seed).spawn(3)
        self.robot = TrueRobot(model, np.random.default_rng(robot_ss), self.config,
                               payload_kg, payload_com, payload_inertia)
        self.tracker = LaserTracker(np.random.default_rng(tracker_ss), tracker2base=tracker2base,
                                    target2tool=target2tool, six_dof=six_dof,
                                    **(tracker_options or {}))
        self.sampler_rng = np.random.default_rng(sampler_ss)
        self.joint_names = list(model.joint_names)
        self.approach_offset = float(approach_offset)
        self.joint_speed = float(joint_speed)
        self.joint_accel = float(joint_accel)
        self.time_s = 0.0
        self.last_truth = None

    # ------------------------------------------------------------------ clock
    def wait(self, seconds: float) -> float:
        """Advance the clock (robot idle or running a warm-up program), s; returns the time."""
        if not np.isfinite(seconds) or seconds < 0:
            raise DataError(f"Cannot wait {seconds!r} s.", where="VirtualCell.wait",
                            fix="Give a non-negative duration in seconds.")
        self.time_s += float(seconds)
        self.robot.time_s = self.time_s
        return self.time_s

    def warm_up(self, duration_s: float = 2 * 3600.0) -> float:
        """Run a warm-up program for ``duration_s`` s (the thermal state follows the clock)."""
        return self.wait(duration_s)

    def move_time(self, q_from, q_to) -> float:
        """Duration of a synchronous trapezoidal joint move, s."""
        d = float(np.max(np.abs(np.asarray(q_to) - np.asarray(q_from)), initial=0.0))
        v, a = self.joint_speed, self.joint_accel
        return d / v + v / a if d > v * v / a else 2.0 * np.sqrt(d / a)

    def _move(self, q_cmd) -> np.ndarray:
        dt = self.move_time(self.robot.command, q_cmd)
        self.wait(dt)
        return self.robot.move_to(q_cmd)

    def set_payload(self, mass_kg: float, com=(0.0, 0.0, 0.05), inertia=None) -> None:
        """Change the payload on the tool (kg; CoM m in tool; inertia kg·m² about the CoM)."""
        self.robot.set_payload(mass_kg, com, inertia)

    # ------------------------------------------------------------------ measuring
    def _check_poses(self, q_cmd) -> np.ndarray:
        q = np.asarray(q_cmd, dtype=float)
        if q.ndim == 1:
            q = q[None, :]
        if q.ndim != 2 or q.shape[1] != len(self.joint_names):
            raise DataError(f"Pose array has shape {q.shape}, expected (N, "
                            f"{len(self.joint_names)}).", where=f"joints {self.joint_names}",
                            fix="Pass one row per pose, one column per joint (rad / m).")
        return q

    def measure_poses(self, q_cmd, unidirectional: bool = True, settle_s: float = 2.0,
                      progress: bool = False) -> pd.DataFrame:
        """Visit each pose, settle, log the joint readings and measure the SMR.

        Parameters
        ----------
        q_cmd : (N, n) array_like
            Commanded joint readings, rad / m, columns in ``model.joint_names`` order.
        unidirectional : bool, optional
            Approach every joint from below (``q - approach_offset`` first, clipped to the
            limits), as a calibration plan does to make backlash a constant offset. False:
            move straight from the previous pose.
        settle_s : float, optional
            Settle and measurement time at each pose, s.
        progress : bool, optional
            Show a progress bar (:func:`calibkit.workflow.notebook.progress_bar`; silent in CI).

        Returns
        -------
        pandas.DataFrame
            One row per pose: ``pose`` (index in ``q_cmd``), ``t`` (s), one column per joint
            (reading, rad / m), ``tracker_x``, ``tracker_y``, ``tracker_z`` (SMR in the tracker
            frame, m; NaN on drop-out), ``tracker_std`` (σ per axis, m), ``visible``,
            ``reason`` (``"ok"``, ``"range"``, ``"incidence"``, ``"occluded:<joint>"``),
            ``temperature_c`` (°C); with a 6-DoF probe also ``tracker_qw … tracker_qz``
            (target2tracker orientation). ``df.attrs`` holds the robot name, joint names,
            units and frame.

        Raises
        ------
        DataError
            Wrong shape, non-finite value or a pose outside the joint limits.
        """
        q_cmd = self._check_poses(q_cmd)
        for i, q in enumerate(q_cmd):  # refuse the whole plan before moving, like a controller
            try:
                self.robot.check_command(q)
            except DataError as e:
                raise DataError(e.what, where=f"pose {i}, {e.where}", fix=e.fix) from None
        rows, q_true, t2b = [], [], []
        from calibkit.core.progress import progress_bar

        bar = progress_bar(len(q_cmd), "measuring poses", enabled=progress)
        for i, q in enumerate(q_cmd):
            if unidirectional:
                self._move(np.clip(q - self.approach_offset, self.robot.lower, self.robot.upper))
            self._move(q)
            self.wait(settle_s)
            qa = self.robot.actual()
            tool2base, points = self.robot.true_frames(qa)
            target2base = tool2base @ self.tracker.target2tool
            m = self.tracker.measure(target2base, points, self.joint_names)
            row = {"pose": i, "t": self.time_s}
            row.update(dict(zip(self.joint_names, self.robot.reading())))
            row.update(tracker_x=m.position[0], tracker_y=m.position[1], tracker_z=m.position[2],
                       tracker_std=m.std, visible=m.visible, reason=m.reason,
                       temperature_c=self.robot.temperature_c())
            if self.tracker.six_dof:
                row.update(zip(("tracker_qw", "tracker_qx", "tracker_qy", "tracker_qz"),
                               m.quaternion))
            rows.append(row)
            q_true.append(qa)
            t2b.append(target2base)
            bar.update(1)
        bar.close()
        df = pd.DataFrame(rows)
        if df.empty:
            df = pd.DataFrame(columns=["pose", "t", *self.joint_names, "tracker_x", "tracker_y",
                                       "tracker_z", "tracker_std", "visible", "reason",
                                       "temperature_c"])
        df.attrs.update(self._attrs())
        self.last_truth = {"q_true": np.array(q_true).reshape(-1, len(self.joint_names)),
                           "target2base": np.array(t2b).reshape(-1, 4, 4)}
        return df

    def measurement_set(self, df: pd.DataFrame, visible_only: bool = True):
        """The :class:`~calibkit.core.measurements.MeasurementSet` of a :meth:`measure_poses` table.

        Drop-outs (``visible`` False) are left out when ``visible_only`` (the default); the
        cleaning step reports them with their reason instead when given the whole table.
        """
        from calibkit.core.measurements import MeasurementSet

        d = df[df["visible"].to_numpy(bool)] if visible_only else df
        rot = None
        if self.tracker.six_dof:
            from scipy.spatial.transform import Rotation

            quat = d[["tracker_qx", "tracker_qy", "tracker_qz", "tracker_qw"]].to_numpy(float)
            rot = Rotation.from_quat(quat).as_matrix()
        return MeasurementSet(
            list(self.joint_names), d[self.joint_names].to_numpy(float),
            d[["tracker_x", "tracker_y", "tracker_z"]].to_numpy(float), rotations=rot,
            point_std=d[["tracker_std"]].to_numpy(float), temperature=d["temperature_c"].to_numpy(float),
            pose_ids=d["pose"].to_numpy(int), source=f"virtual cell ({self.model.name})",
            meta={"instrument": "virtual laser tracker", "units": "m, rad"})

    def _attrs(self) -> dict:
        return {"robot": self.model.name, "joint_names": list(self.joint_names),
                "joint_types": list(self.model.joint_types), "frame": "tracker",
                "six_dof": self.tracker.six_dof,
                "units": {"t": "s", "joints": "rad (revolute) / m (prismatic)", "tracker": "m",
                          "temperature_c": "degC"}}

    def to_csv(self, df: pd.DataFrame, path) -> Path:
        """Write a :meth:`measure_poses` table in calibkit's measurement CSV format.

        See :func:`measurements_to_csv`.
        """
        return measurements_to_csv(df, path, robot=self.model.name,
                                   joint_names=self.joint_names,
                                   joint_types=list(self.model.joint_types))

    # ------------------------------------------------------------------ helper for tests
    def random_reachable_poses(self, n: int, rng: np.random.Generator | None = None,
                               margin: float = 0.1, z_min: float = 0.1, r_min: float = 0.3,
                               visible: bool = True, cone_margin: float = np.deg2rad(5.0),
                               max_candidates: int = 200_000) -> np.ndarray:
        """Random joint commands that put the arm above the floor and the SMR in sight.

        A stand-in for the pose planner, for tests and benchmarks: it looks at the *true*
        robot (at the commanded readings plus zero offsets, rigid) to throw away candidates,
        never at anything a fit would use. Candidates are uniform inside the joint limits
        shrunk by ``margin``.

        Parameters
        ----------
        n : int
            Number of poses.
        rng : numpy.random.Generator, optional
            Default: the cell's own sampler stream.
        margin : float
            Distance kept from each joint limit, rad / m.
        z_min : float
            Minimum height above the base plane of the elbow, wrist, tool and SMR, m.
        r_min : float
            Minimum horizontal distance of the tool from the base axis, m.
        visible : bool
            Require line of sight with an acceptance cone ``cone_margin`` narrower.
        max_candidates : int
            Give up after this many candidates.

        Returns
        -------
        (n, n_joints) array
            Joint commands (readings), rad / m.
        """
        rng = self.sampler_rng if rng is None else rng
        lo, hi = self.robot.lower + margin, self.robot.upper - margin
        half = self.tracker.acceptance_half_angle - cone_margin
        out, tried = [], 0
        while len(out) < n:
            if tried >= max_candidates:
                raise DataError(f"Found only {len(out)} of {n} reachable, visible poses in "
                                f"{tried} candidates.", where="random_reachable_poses",
                                fix="Relax z_min/r_min/visible or move the tracker.")
            q = rng.uniform(lo, hi)
            tried += 1
            tool2base, pts = self.robot.true_frames(q + self.robot.zero_offsets)
            target2base = tool2base @ self.tracker.target2tool
            if (np.any(pts[2:, 2] < z_min) or target2base[2, 3] < z_min
                    or np.hypot(*tool2base[:2, 3]) < r_min):
                continue
            if visible and not self.tracker.line_of_sight(target2base, pts, half)[0]:
                continue
            out.append(q)
        return np.array(out)


def measurements_to_csv(df: pd.DataFrame, path, robot: str, joint_names, joint_types=None) -> Path:
    """Write measurements as calibkit's simple CSV: ``#`` header lines, then one row per pose.

    The header is::

        # calibkit measurements v1
        # robot: ur10e
        # joints: shoulder_pan,shoulder_lift,...
        # joint_types: revolute,...
        # units: t s; joints rad (revolute) / m (prismatic); tracker_* m; temperature_c degC
        # frame: tracker

    then the table with the columns of :meth:`VirtualCell.measure_poses` (floats written with
    ``%.10g``, missing values empty). The file is written atomically.

    Parameters
    ----------
    df : pandas.DataFrame
    path : str or Path
    robot : str
    joint_names : list of str
    joint_types : list of str, optional

    Returns
    -------
    Path
    """
    path = Path(path)
    missing = [c for c in joint_names if c not in df.columns]
    if missing:
        raise DataError(f"Measurement table lacks joint column(s) {missing}.", where=str(path),
                        fix="Pass the table returned by measure_poses.")
    header = [CSV_MAGIC, f"# robot: {robot}", f"# joints: {','.join(joint_names)}"]
    if joint_types is not None:
        header.append(f"# joint_types: {','.join(joint_types)}")
    header += ["# units: t s; joints rad (revolute) / m (prismatic); tracker_* m; "
               "temperature_c degC", "# frame: tracker"]
    body = df.to_csv(index=False, float_format="%.10g", lineterminator="\n")
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(header) + "\n" + body, encoding="utf-8")
    tmp.replace(path)
    return path
