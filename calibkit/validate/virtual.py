"""Before vs after on the virtual cell: the ISO 9283 tests of a calibration.

The same Cartesian test targets are commanded with the nominal model (what the controller does
by itself) and with the calibrated model (compensated targets,
:func:`calibkit.compensate.compensate_targets`, with the test load declared), measured in the
same tracker registration, so the difference is the model alone (:class:`VirtualValidation`).
The cube poses are new: none was used in the fit (hold-out). :class:`PoseTest` and
:class:`PathTest` hold what was attained and give the standard's characteristics.

What the virtual cell can and cannot show
----------------------------------------
- **Load** matters: the true robot's joints deflect under gravity and payload
  (``VirtualCell.set_payload``); a calibration with a compliance model compensates it for the
  declared load, one without does not.
- **Speed** does not change a static pose in the virtual cell: the true robot has no servo lag,
  friction or dynamics-dependent pose error, so AP and RP are the same at 100/50/10 % speed
  (up to noise) — said so in the tables rather than faked. Speed does change the *transient*:
  :func:`~calibkit.validate.settling.settling_record` is a documented virtual-cell scenario
  that produces the tracker time series from which the pose stabilisation time and overshoot
  are computed.
- **Paths** are quasi-static: the virtual cell has no trajectory generator, so a path is a
  dense sequence of poses, each reached and measured without dwell. AT and RT are then the
  geometric and compliance errors along the path; corner rounding, corner overshoot and path
  velocity (CR, CO, AV, RV, FV) need a real controller's trajectory and are not measured on the
  virtual cell (the functions are validated on synthetic data in the tests).
- **Drift** (dAP, dRP) is measured from cold on a fresh copy of the same virtual cell (same seed:
  same robot, same tracker): the thermal growth of the arm is the drift.

Shapes and units: attained positions (n_cycles, 5, 3) m in the base frame, commands (5, 3) m,
joint targets (5, n) rad / m; characteristics in SI (m).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from calibkit import iso9283
from calibkit.compensate import compensate_targets, inverse_kinematics
from calibkit.errors import CalibkitError
from calibkit.validate.conditions import (RATED_JOINT_ACCEL, RATED_JOINT_SPEED, RATED_LOAD_KG,
                                          Condition)
from calibkit.validate.cube import CubePlan
from calibkit.validate.settling import SettlingModel, settling_record


@dataclass
class PoseTest:
    """Attained positions of a pose test (base frame, m).

    Attributes
    ----------
    which : str
        ``"before"`` (nominal joint targets) or ``"after"`` (compensated).
    condition : Condition
    load_kg : float
    attained : (n_cycles, 5, 3) array
        Measured SMR positions at P1..P5 in each cycle (NaN on drop-out).
    commanded : (5, 3) array
        The command SMR positions.
    q : (5, n) array
        The joint targets sent.
    """

    which: str
    condition: Condition
    load_kg: float
    attained: np.ndarray
    commanded: np.ndarray
    q: np.ndarray

    def errors(self) -> np.ndarray:
        """Position error of every visit, (n_cycles, 5), m."""
        return np.linalg.norm(self.attained - self.commanded[None], axis=2)

    def characteristics(self) -> dict:
        """AP, RP per pose and AD/RD between P2 and P4 (SI)."""
        per = {}
        for k in range(5):
            ap = iso9283.pose_accuracy_ap(self.attained[:, k], self.commanded[k])
            rp = iso9283.pose_repeatability_rp(self.attained[:, k])
            per[f"P{k + 1}"] = {"AP_p": ap["AP_p"], "AP_x": ap["AP_x"], "AP_y": ap["AP_y"],
                                "AP_z": ap["AP_z"], "RP_l": rp["RP_l"], "n": ap["n"]}
        ad = iso9283.distance_accuracy_ad(self.attained[:, 1], self.attained[:, 3],
                                          self.commanded[1], self.commanded[3])
        rd = iso9283.distance_repeatability_rd(self.attained[:, 1], self.attained[:, 3])
        e = self.errors()
        e = e[np.isfinite(e)]
        return {"poses": per, "AD_p": ad["AD_p"], "RD_p": rd["RD_p"],
                "AP_p_max": max(v["AP_p"] for v in per.values()),
                "RP_l_max": max(v["RP_l"] for v in per.values()),
                "error_mean": float(e.mean()), "error_rms": float(np.sqrt(np.mean(e ** 2))),
                "error_max": float(e.max()),
                "n_dropouts": int(np.isnan(self.attained[..., 0]).sum())}


@dataclass
class PathTest:
    """Attained paths of a quasi-static path test (base frame, m)."""

    name: str
    which: str
    commanded: np.ndarray  # (M, 3)
    attained: list  # n cycles of (M, 3)
    closed: bool

    def characteristics(self) -> dict:
        at = iso9283.path_accuracy_at(self.attained, self.commanded, self.closed)
        rt = iso9283.path_repeatability_rt(self.attained, self.commanded, self.closed)
        return {"AT_p": at["AT_p"], "RT_l": rt["RT_l"], "n_cycles": at["n_cycles"],
                "length_m": float(np.sum(np.linalg.norm(np.diff(self.commanded, axis=0), axis=1)))}


class VirtualValidation:
    """The ISO 9283 tests of a calibration on a virtual cell, before vs after.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
        The cell (warmed up for the pose tests).
    result : calibkit.identify.IdentificationResult
        The calibration under test; its ``instrument2base`` registers the tracker and its
        ``target2tool[0]`` is the measuring point.
    plan : CubePlan
    rated_load_kg : float, optional
        100 % load (default :data:`RATED_LOAD_KG` of the robot).
    load_com : (3,) array_like
        Centre of mass of the test load in the tool frame, m (the standard asks for the
        manufacturer's offset; 50 mm along tool z here).
    unidirectional : bool
        Approach every pose unidirectionally in joint space (as the calibration's poses were,
        so backlash is the constant the calibration absorbed); the vAP test approaches from the
        three directions regardless.
    rated_speed, rated_accel : float
        100 % speed of the joint moves, rad/s and rad/s².
    """

    def __init__(self, vcell, result, plan: CubePlan, rated_load_kg: float | None = None,
                 load_com=(0.0, 0.0, 0.05), unidirectional: bool = True,
                 rated_speed: float = RATED_JOINT_SPEED, rated_accel: float = RATED_JOINT_ACCEL):
        self.vcell = vcell
        self.result = result
        self.plan = plan
        self.model = vcell.model
        self.rated_load_kg = float(RATED_LOAD_KG.get(self.model.name, 0.0)
                                   if rated_load_kg is None else rated_load_kg)
        self.load_com = np.asarray(load_com, float).reshape(3)
        self.unidirectional = bool(unidirectional)
        self.rated_speed = float(rated_speed)
        self.rated_accel = float(rated_accel)
        self.t_smr = np.asarray(result.target2tool, float)[0]
        self.inst = np.asarray(result.instrument2base, float)

    # ---- helpers
    def with_cell(self, vcell) -> "VirtualValidation":
        """The same tests on another virtual cell (e.g. a cold copy for the drift test)."""
        return VirtualValidation(vcell, self.result, self.plan, self.rated_load_kg, self.load_com,
                                 self.unidirectional, self.rated_speed, self.rated_accel)

    def smr(self, tool2base) -> np.ndarray:
        """Command positions of the measuring point for tool poses (M, 4, 4) → (M, 3)."""
        T = np.asarray(tool2base, float).reshape(-1, 4, 4)
        return np.einsum("mij,j->mi", T[:, :3, :3], self.t_smr) + T[:, :3, 3]

    def joint_targets(self, tool2base, which: str, load_kg: float, q_seed=None) -> np.ndarray:
        """Joint targets for tool poses: nominal inverse kinematics (``"before"``) or the
        compensated solution of the calibration with ``load_kg`` declared (``"after"``)."""
        T = np.asarray(tool2base, float).reshape(-1, 4, 4)
        if q_seed is None:
            q_seed = np.tile(self.plan.reach.q_ref, (len(T), 1))
        if which == "before":
            q, ok = inverse_kinematics(self.model, T, q_seed)
            if not ok.all():
                raise CalibkitError(f"Nominal inverse kinematics failed for {int((~ok).sum())} "
                                    "targets.", where="VirtualValidation.joint_targets")
            return q
        if which != "after":
            raise CalibkitError(f"which={which!r}; use 'before' or 'after'.")
        res = dataclasses.replace(self.result, payload_kg=float(load_kg),
                                  payload_com=self.load_com)
        return compensate_targets(res, T, q_seed)["q"]

    def _set(self, condition: Condition) -> float:
        load = condition.load_fraction * self.rated_load_kg
        self.vcell.set_payload(load, self.load_com)
        self.vcell.joint_speed = self.rated_speed * condition.speed_fraction
        self.vcell.joint_accel = self.rated_accel * condition.speed_fraction ** 2
        return load

    def measure(self, q, unidirectional: bool | None = None, settle_s: float = 2.0) -> np.ndarray:
        """Measure joint targets on the virtual cell: SMR in base (N, 3), NaN on drop-out."""
        uni = self.unidirectional if unidirectional is None else unidirectional
        df = self.vcell.measure_poses(np.atleast_2d(q), unidirectional=uni, settle_s=settle_s)
        p = df[["tracker_x", "tracker_y", "tracker_z"]].to_numpy(float)
        return p @ self.inst[:3, :3].T + self.inst[:3, 3]

    # ---- ISO tests
    def pose_test(self, which: str, condition: Condition = Condition(),
                  n_cycles: int = iso9283.POSE_CYCLES) -> PoseTest:
        """The pose test (§7.2): n cycles of P1 → P5 → P4 → P3 → P2 under ``condition``."""
        load = self._set(condition)
        q5 = self.joint_targets(self.plan.poses, which, load, self.plan.q_nominal)
        seq = iso9283.pose_sequence(n_cycles)
        p = self.measure(q5[seq[:, 1]])
        att = np.full((n_cycles, 5, 3), np.nan)
        att[seq[:, 0], seq[:, 1]] = p
        return PoseTest(which, condition, load, att, self.smr(self.plan.poses), q5)

    def multidirectional_test(self, which: str, n_cycles: int = iso9283.POSE_CYCLES,
                              offset: float = 0.05, condition: Condition = Condition()) -> dict:
        """vAP test (§7.3): P1, P2, P4 approached along −x, −y, −z of base from ``offset`` m.

        Returns
        -------
        dict
            ``"P1"``, ``"P2"``, ``"P4"`` → dict with ``vAP_p`` (m) and ``barycentres``.
        """
        load = self._set(condition)
        out = {}
        for k in (0, 1, 3):
            T = self.plan.poses[k]
            groups = []
            for h in range(3):
                via = T.copy()
                via[h, 3] += offset
                q_pair = self.joint_targets(np.stack([via, T]), which, load,
                                            np.stack([self.plan.q_nominal[k]] * 2))
                q = np.tile(q_pair, (n_cycles, 1))
                p = self.measure(q, unidirectional=False)
                groups.append(p[1::2])
            v = iso9283.multidirectional_pose_accuracy_variation_vap(groups)
            out[f"P{k + 1}"] = {"vAP_p": v["vAP_p"], "barycentres": v["barycentres"]}
        return out

    def settling_test(self, condition: Condition = Condition(), n_cycles: int = 3,
                      band: float = 50e-6, model: SettlingModel = SettlingModel()) -> dict:
        """Pose stabilisation time (§7.5) and overshoot (§7.6): the move P2 → P1, n cycles.

        Uses the compensated targets (the calibrated programme; the transient does not depend on
        the calibration). ``band`` is the limit band, m (the standard leaves it to the
        manufacturer; 50 µm is about 5σ of the tracker's noise here, so noise alone never leaves
        it). ``peak_after_m`` is the largest distance from the attained pose after the
        in-position instant, shown even when it stays inside the band.
        """
        load = self._set(condition)
        q5 = self.joint_targets(self.plan.poses, "after", load, self.plan.q_nominal)
        rows, records = [], []
        for _ in range(n_cycles):
            rec = settling_record(self.vcell, q5[1], q5[0], condition.speed_fraction,
                                  self.rated_speed, self.rated_accel, model)
            st = iso9283.pose_stabilization_time(rec["t"], rec["points"], band,
                                                 t_attained=rec["t_attained"])
            ov = iso9283.pose_overshoot(rec["t"], rec["points"], band, final=st["final"])
            after = rec["t"] >= rec["t_attained"]
            peak = float(np.nanmax(np.linalg.norm(rec["points"][after] - st["final"], axis=1)))
            rows.append((st["time_s"], ov["OV"], peak))
            records.append(rec)
        arr = np.array(rows)
        return {"stabilization_time_s": float(arr[:, 0].mean()),
                "overshoot_m": float(arr[:, 1].mean()), "peak_after_m": float(arr[:, 2].mean()),
                "per_cycle": arr, "band_m": band,
                "records": records, "natural_hz": records[0]["natural_hz"]}

    def path_test(self, name: str, which: str, n_cycles: int = iso9283.PATH_CYCLES,
                  n_samples: int = 60, condition: Condition = Condition()) -> PathTest:
        """Quasi-static path test (§8.2, §8.3) on ``"line"``, ``"circle_large"`` or
        ``"circle_small"`` in the measuring plane."""
        cube = self.plan.cube
        if name == "line":
            pts, closed = cube.line_path(n_samples)
        elif name in ("circle_large", "circle_small"):
            pts, closed = cube.circle_path(name == "circle_large", n_samples)
        else:
            raise CalibkitError(f"Unknown path {name!r}.",
                                fix="Use 'line', 'circle_large' or 'circle_small'.")
        load = self._set(condition)
        T = cube._poses(pts)
        q_seed, ok = self.plan.reach.ik(T)
        if not ok.all():
            raise CalibkitError(f"The {name} path leaves the reachable, visible region.",
                                where=f"{int((~ok).sum())} of {len(T)} samples",
                                fix="Plan a smaller cube.")
        q = self.joint_targets(T, which, load, q_seed)
        # run-in: arrive at the start as every later cycle does (from the path's end)
        self.measure(q[-1:], unidirectional=False, settle_s=0.0)
        if closed:
            q = np.vstack([q, q[:1]])
        cycles = []
        for _ in range(n_cycles):
            p = self.measure(q, unidirectional=False, settle_s=0.0)
            cycles.append(p[:len(pts)] if closed else p)
        return PathTest(name, which, self.smr(T), cycles, closed)

    def drift_test(self, which: str, duration_s: float = 8 * 3600.0, interval_s: float = 600.0,
                   n_per_group: int = 5) -> dict:
        """Drift of AP and RP (§7.7) at P1 over ``duration_s`` from the cell's current state.

        Run it on a cold cell (``with_cell(VirtualCell(model, seed))``): every ``interval_s``
        a group of ``n_per_group`` pose cycles is measured; between groups the robot keeps
        running (the clock advances).
        """
        cond = Condition(1.0, 1.0)
        load = self._set(cond)
        q5 = self.joint_targets(self.plan.poses, which, load, self.plan.q_nominal)
        seq = iso9283.pose_sequence(n_per_group)
        t0 = self.vcell.time_s
        times, groups = [], []
        while self.vcell.time_s - t0 <= duration_s + 1e-9:
            start = self.vcell.time_s
            p = self.measure(q5[seq[:, 1]])
            times.append(start - t0)
            groups.append(p[seq[:, 1] == 0])
            self.vcell.wait(max(0.0, interval_s - (self.vcell.time_s - start)))
        d = iso9283.drift_of_pose_characteristics(times, groups, self.smr(self.plan.poses[:1])[0])
        return {**d, "which": which, "interval_s": interval_s, "n_per_group": n_per_group}
