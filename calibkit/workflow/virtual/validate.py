"""The virtual operator of step 08: runs the ISO 9283 test programme on the virtual cell and
stores the tracker's logs, as an engineer does on a real cell.

:func:`produce` reads the programme the step wrote (``steps/08_validate/iso_test.csv``:
every target with its nominal and compensated joint targets), runs on a warm virtual robot the
pose test at the standard's four conditions, the vAP approaches, the settling moves, the test
paths and (on a cold copy of the cell) the drift test, each "before" with the nominal targets and
"after" with the compensated ones, and stores the logs in the calibkit ISO 9283 log format
(:mod:`calibkit.io.iso_log`) in ``raw/08_validate/<kind>/`` with the role. :func:`write_sample`
regenerates ``sample_data/08_validate``.

:class:`VirtualValidation` is the same set of tests driven from a plan and a calibration in
memory (stand-alone tests and benchmarks, :func:`quick_identification`); :func:`dry_run` visits
the cube's check poses.

The same Cartesian test targets are commanded with the nominal model (what the controller does
by itself) and with the calibrated model (compensated targets,
:func:`calibkit.core.compensate.compensate_targets`, with the test load declared), measured in the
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
  :func:`~calibkit.steps.validate.settling.settling_record` is a documented virtual-cell scenario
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
from pathlib import Path
from dataclasses import dataclass  # noqa: F401

import numpy as np

from calibkit.core import iso9283
from calibkit.core.compensate import compensate_targets, inverse_kinematics
from calibkit.core.errors import CalibkitError, CellError
from calibkit.sim.settling import SettlingModel, settling_record
from calibkit.core.iso9283.conditions import (RATED_JOINT_ACCEL, RATED_JOINT_SPEED, RATED_LOAD_KG,
                                          STANDARD_CONDITIONS, Condition)
from calibkit.steps.validate.cube import CubePlan
from calibkit.steps.validate.measured import PathTest, PoseTest
from calibkit.steps.validate.source import IdentificationSource

STEP = "08_validate"


def quick_identification(vcell, model=None, n_train: int = 60, n_validation: int = 40,
                         level: str = "full+compliance", payload_kg: float | None = None,
                         payload_com=(0.0, 0.0, 0.05)) -> IdentificationSource:
    """A quick identification on a virtual cell, for stand-alone validation runs without a cell
    folder (tests, benchmarks). The 08_validate step never uses it: it validates the cell's
    04_identify (:func:`calibration_from_cell`).

    Random reachable poses (the virtual cell's sampler, a stand-in for the Collect step's
    planner) are measured with ``payload_kg`` mounted (default: the robot's rated load,
    :data:`RATED_LOAD_KG`), identified at ``level`` with that payload declared, and evaluated
    on ``n_validation`` further poses.

    Returns
    -------
    IdentificationSource
    """
    from calibkit.core.identification import identify

    model = vcell.model if model is None else model
    if payload_kg is None:
        payload_kg = RATED_LOAD_KG.get(model.name, 0.0)
    vcell.set_payload(payload_kg, payload_com)
    tr = vcell.measurement_set(vcell.measure_poses(vcell.random_reachable_poses(n_train)))
    va = vcell.measurement_set(vcell.measure_poses(vcell.random_reachable_poses(n_validation)))
    res = identify(model, tr, level, payload_kg=payload_kg, payload_com=payload_com)
    val = res.evaluate(va)
    return IdentificationSource(res, "quick", res.train["rms_mm"], val["rms_mm"],
                                f"quick {level} identification on the virtual cell, "
                                f"stand-alone ({n_train} training, {n_validation} hold-out "
                                f"poses, {payload_kg:g} kg payload)")


def dry_run(vcell, plan: CubePlan, n_edge: int = 1) -> bool:
    """Visit the cube's check poses once (nominal joint targets) and report whether the
    instrument saw every one — what an engineer does before the test (jog to the corners)."""
    q, ok = plan.reach.ik(plan.cube.check_points(n_edge))
    if not ok.all():
        return False
    df = vcell.measure_poses(q, unidirectional=False, settle_s=0.5)
    return bool(df["visible"].all())


class VirtualValidation:
    """The ISO 9283 tests of a calibration on a virtual cell, before vs after.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
        The cell (warmed up for the pose tests).
    result : calibkit.core.identification.IdentificationResult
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


# ---------------------------------------------------------------------- the virtual operator
class _Runner:
    """Runs the targets of ``iso_test.csv`` on a virtual cell and logs what the tracker saw."""

    def __init__(self, vcell, head: dict, tab):
        self.vcell, self.head, self.tab = vcell, head, tab
        self.names = vcell.model.joint_names
        self.rated = float(head["rated_load_kg"])
        self.com = np.asarray(head["load_com_m"], float)

    def targets(self, test: str, which: str, load_pct: float = 100.0, point=None):
        m = (self.tab["test"] == test) & (self.tab["load_pct"] == load_pct)
        if point is not None:
            m &= self.tab["point"] == point
        rows = self.tab[m]
        pre = "nominal_" if which == "before" else "calibrated_"
        return rows, rows[[pre + j for j in self.names]].to_numpy(float)

    def set(self, c: Condition) -> float:
        load = c.load_fraction * self.rated
        self.vcell.set_payload(load, self.com)
        self.vcell.joint_speed = RATED_JOINT_SPEED * c.speed_fraction
        self.vcell.joint_accel = RATED_JOINT_ACCEL * c.speed_fraction ** 2
        return load

    def measure(self, q, unidirectional=True, settle_s=2.0):
        return self.vcell.measure_poses(np.atleast_2d(q), unidirectional=unidirectional,
                                        settle_s=settle_s)

    def columns(self, df, q, rows, extra: dict) -> dict:
        out = dict(extra)
        out["timestamp"] = df["t"].to_numpy(float)
        for k, c in enumerate("xyz"):
            out[f"command_{c}"] = rows[f"smr_{c}"].to_numpy(float) * 1e3
        for k in range(q.shape[1]):
            out[f"target_q_{k}"] = q[:, k]
        for k, j in enumerate(self.names):
            out[f"actual_q_{k}"] = df[j].to_numpy(float)
        for c, col in zip("XYZ", ("tracker_x", "tracker_y", "tracker_z")):
            out[c] = df[col].to_numpy(float) * 1e3
        return out


def _concat(blocks: list) -> dict:
    """Concatenate column blocks; scalars are broadcast to their block's length."""
    def n(b):
        return len(b["timestamp"])
    return {k: np.concatenate([np.broadcast_to(np.asarray(b[k]), (n(b),)) for b in blocks])
            for k in blocks[0]}


def pose_log(r: _Runner, which: str, n_cycles: int, conditions=STANDARD_CONDITIONS,
             truth: dict | None = None) -> dict:
    """The pose test (§7.2) at each condition: n cycles of P1 → P5 → P4 → P3 → P2.

    ``truth`` (a dict, optional) receives the true target positions in base of the first
    condition, ``truth[which]`` (n_cycles·5, 3) m, in the logged order (tests only)."""
    blocks = []
    seq = iso9283.pose_sequence(n_cycles)
    for c in conditions:
        load = r.set(c)
        rows, q5 = r.targets("pose", which, round(c.load_fraction * 100.0, 6))
        q = q5[seq[:, 1]]
        df = r.measure(q)
        if truth is not None and which not in truth:
            truth[which] = r.vcell.last_truth["target2base"][:, :3, 3].copy()
        blocks.append(r.columns(df, q, rows.iloc[seq[:, 1]], {
            "point": [f"P{k + 1}" for k in seq[:, 1]], "cycle": seq[:, 0] + 1,
            "load_pct": 100 * c.load_fraction, "speed_pct": 100 * c.speed_fraction,
            "load_kg": load}))
    return _concat(blocks)


def vap_log(r: _Runner, which: str, n_cycles: int) -> dict:
    """vAP (§7.3): P1, P2, P4 each approached n times from a via 100 mm along x, y, z."""
    r.set(Condition())
    _, q5 = r.targets("pose", which)
    blocks = []
    for k in (0, 1, 3):
        p = f"P{k + 1}"
        vias, qv = r.targets("vap", which, point=p)
        prow, _ = r.targets("pose", which)
        for h, a in enumerate("xyz"):
            q = np.tile(np.stack([qv[h], q5[k]]), (n_cycles, 1))
            df = r.measure(q, unidirectional=False).iloc[1::2]
            qq = q[1::2]
            blocks.append(r.columns(df, qq, prow.iloc[[k] * n_cycles], {
                "point": p, "cycle": np.arange(1, n_cycles + 1), "approach": a}))
    return _concat(blocks)


def settling_log(r: _Runner, n_cycles: int, model: SettlingModel = SettlingModel()) -> dict:
    """Stabilisation (§7.5, §7.6): the move P2 → P1 (compensated targets) at 100/50/10 % speed
    and full load, the tracker streaming at ``model.rate_hz``."""
    blocks = []
    for c in [c for c in STANDARD_CONDITIONS if c.load_fraction == 1.0]:
        r.set(c)
        _, q5 = r.targets("pose", "after")
        for cyc in range(n_cycles):
            rec = settling_record(r.vcell, q5[1], q5[0], c.speed_fraction, RATED_JOINT_SPEED,
                                  RATED_JOINT_ACCEL, model)
            n = len(rec["t"])
            blocks.append({"point": "P1", "cycle": np.full(n, cyc + 1),
                           "load_pct": 100.0, "speed_pct": 100 * c.speed_fraction,
                           "timestamp": rec["t"],
                           "in_position": (rec["t"] >= rec["t_attained"]).astype(int),
                           **{k: rec["points"][:, i] * 1e3 for i, k in enumerate("XYZ")}})
    return _concat(blocks)


def path_log(r: _Runner, which: str, n_cycles: int) -> dict:
    """The test paths (§8.2, §8.3), quasi-static: every sample reached and measured in turn."""
    r.set(Condition())
    blocks = []
    for name in ("line", "circle_large", "circle_small"):
        rows, q = r.targets(name, which)
        closed = name.startswith("circle")
        r.measure(q[-1:], unidirectional=False, settle_s=0.0)  # run-in from the path's end
        qq = np.vstack([q, q[:1]]) if closed else q
        for cyc in range(n_cycles):
            df = r.measure(qq, unidirectional=False, settle_s=0.0).iloc[:len(q)]
            blocks.append(r.columns(df, q, rows, {"point": rows["target"].to_numpy(),
                                                  "cycle": cyc + 1, "path": name}))
    return _concat(blocks)


def drift_log(r: _Runner, which: str, duration_s: float, interval_s: float,
              n_per_group: int) -> dict:
    """Drift (§7.7) from the cell's current state (run it cold): a group of ``n_per_group``
    pose cycles every ``interval_s`` for ``duration_s``."""
    r.set(Condition())
    rows, q5 = r.targets("pose", which)
    seq = iso9283.pose_sequence(n_per_group)
    t0, g, blocks = r.vcell.time_s, 0, []
    while r.vcell.time_s - t0 <= duration_s + 1e-9:
        start = r.vcell.time_s
        g += 1
        q = q5[seq[:, 1]]
        df = r.measure(q)
        blocks.append(r.columns(df, q, rows.iloc[seq[:, 1]], {
            "group": g, "point": [f"P{k + 1}" for k in seq[:, 1]],
            "cycle": seq[:, 0] + 1 + (g - 1) * n_per_group}))
        r.vcell.wait(max(0.0, interval_s - (r.vcell.time_s - start)))
    return _concat(blocks)


def produce(cell, n_cycles: int | None = None, path_cycles: int = 10, settling_cycles: int = 3,
            drift_hours: float = 8.0, drift_interval_s: float = 600.0, drift_group: int = 5,
            tests=("pose", "vap", "settling", "path", "drift"),
            truth: dict | None = None) -> list[str]:
    """Run the step's programme (``steps/08_validate/iso_test.csv``) on the virtual cell and
    store the logs, "before" (nominal targets) and "after" (compensated).

    Parameters
    ----------
    cell : calibkit.cell.Cell
        A virtual cell whose 08 programme is written.
    n_cycles : int, optional
        Pose-test cycles (default: the programme's).
    path_cycles, settling_cycles : int
    drift_hours, drift_interval_s, drift_group :
        The drift test from cold: duration h, interval s, cycles per group.
    tests : tuple of str
        Which tests to run.

    Returns
    -------
    list of str
        The raw names stored.
    """
    from calibkit.workflow.virtual.collect import open_plain as virtual_cell
    from calibkit.inputs import store_input
    from calibkit.io.iso_log import iso_log_text
    from calibkit.steps.validate.programs import ISO_TEST, read_iso_test

    p = cell.step_dir(STEP) / ISO_TEST
    if not p.is_file():
        raise CellError("No test programme to run: steps/08_validate/iso_test.csv is missing.",
                        where=str(cell.path), fix="Run the notebook's programme cell first.")
    head, tab = read_iso_test(p)
    n_cycles = int(n_cycles or head["n_cycles"])
    from calibkit.workflow.scenarios import apply_later

    vc = apply_later(cell, virtual_cell(cell))  # a training scenario's collision, if any
    vc.warm_up()  # the field rule: warm up before measuring
    r = _Runner(vc, head, tab)
    if truth is not None:
        truth["tracker2base"] = vc.tracker.tracker2base.copy()
    robot = cell.model().name
    names = []

    def store(kind, which, cols, note):
        text = iso_log_text(kind, which, cols, robot, note)
        names.append(store_input(cell, STEP, f"{kind}_test", text.encode(),
                                 f"{kind}_test_{which}.csv", role=which,
                                 source="virtual operator"))

    for which in ("before", "after"):
        if "pose" in tests:
            store("pose", which, pose_log(r, which, n_cycles, truth=truth), "ISO 9283 pose test")
        if "vap" in tests:
            store("vap", which, vap_log(r, which, n_cycles), "ISO 9283 vAP")
    if "settling" in tests:
        store("settling", "after", settling_log(r, settling_cycles), "settling P2 -> P1")
    if "path" in tests:
        for which in ("before", "after"):
            store("path", which, path_log(r, which, path_cycles), "ISO 9283 paths")
    if "drift" in tests:
        for which in ("before", "after"):
            cold = _Runner(apply_later(cell, virtual_cell(cell)), head, tab)
            store("drift", which, drift_log(cold, which, drift_hours * 3600.0, drift_interval_s,
                                            drift_group), "ISO 9283 drift from cold")
    return names


SAMPLE_TESTS = ("pose", "vap", "drift")


def write_sample(out_dir, seed: int = 7, collect_files=None) -> list:
    """Regenerate ``sample_data/08_validate``: the logs a virtual ur10e cell (``seed``) exports.

    A virtual cell is calibrated from the recorded Collect session (``collect_files``: role →
    path, default ``sample_data/03_collect/`` or the older ``sample_data/ur10e_seed7_*.csv``)
    through notebooks 03 and 04 (smoke sizes), the 08 programme is written (10 cycles) and run
    (pose test at the four conditions, vAP, a 1 h drift from cold); the logs are copied to
    ``out_dir`` with ``known_answer.json`` (AP_p, RP_l of the true target positions at the
    reference condition, mm, in the calibration's base frame: not an input of any step).

    Returns
    -------
    list of Path
    """
    import json
    import shutil
    import tempfile

    from calibkit.cell import Cell
    from calibkit.steps.validate import calibration_from_cell, plan, write_programme
    from calibkit.steps.validate.programs import read_iso_test

    root = Path(__file__).resolve().parents[3]
    if collect_files is None:
        d = root / "sample_data"
        cands = [(d / "03_collect" / f"ur10e_seed{seed}_fit.csv",
                  d / "03_collect" / f"ur10e_seed{seed}_holdout.csv"),
                 (d / f"ur10e_seed{seed}_fit.csv", d / f"ur10e_seed{seed}_holdout.csv")]
        fit, hold = next(c for c in cands if c[0].is_file())
        collect_files = {"train": str(fit), "validation": str(hold)}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cell = Cell.create(Path(tmp) / "cell", robot="ur10e", virtual_seed=seed)
        calibrate_from_files(cell, collect_files, Path(tmp))
        src = calibration_from_cell(cell)
        write_programme(cell, plan(cell, src), src, 10)
        truth = {}
        names = produce(cell, tests=SAMPLE_TESTS, drift_hours=1.0, drift_interval_s=900.0,
                        drift_group=3, truth=truth)
        written = []
        for n in names:
            dst = out / Path(n).name
            shutil.copyfile(cell.path / "raw" / n, dst)
            written.append(dst)
        M = src.result.instrument2base @ np.linalg.inv(truth["tracker2base"])
        seq = iso9283.pose_sequence(10)
        _, tab = read_iso_test(cell.step_dir(STEP) / "iso_test.csv")
        cmd = tab[(tab.test == "pose") & (tab.load_pct == 100.0)][
            ["smr_x", "smr_y", "smr_z"]].to_numpy(float)
        known = {"seed": seed, "condition": "100% load, 100% speed", "n_cycles": 10,
                 "frame": "the 04_identify calibration's base frame", "poses": {}}
        for which in ("before", "after"):
            tb = truth[which] @ M[:3, :3].T + M[:3, 3]
            att = np.full((10, 5, 3), np.nan)
            att[seq[:, 0], seq[:, 1]] = tb
            known["poses"][which] = {
                f"P{k + 1}": {"AP_p_mm": 1e3 * iso9283.pose_accuracy_ap(att[:, k], cmd[k])["AP_p"],
                              "RP_l_mm": 1e3 * iso9283.pose_repeatability_rp(att[:, k])["RP_l"]}
                for k in range(5)}
        (out / "known_answer.json").write_text(json.dumps(known, indent=1) + "\n")
        written.append(out / "known_answer.json")
    return written


def calibrate_from_files(cell, collect_files: dict, workdir) -> None:
    """Notebooks 03 (with ``files``) and 04 on ``cell``, smoke sizes, auto-accepted."""
    import nbformat

    from calibkit.workflow.demo import execute_notebook

    nbs = Path(__file__).resolve().parents[3] / "notebooks"
    env = {"CALIBKIT_CELL": str(cell.path), "CALIBKIT_SMOKE": "1", "CALIBKIT_AUTO_ACCEPT": "1",
           "CALIBKIT_CONFIRM": "all", "CALIBKIT_OPERATOR": "sample"}
    nb = nbformat.read(nbs / "03_collect.ipynb", 4)
    c = next(c for c in nb.cells if c.cell_type == "code" and "files = None" in c.source)
    c.source = c.source.replace("files = None", f"files = {dict(collect_files)!r}", 1)
    src = Path(workdir) / "03_collect.ipynb"
    nbformat.write(nb, src)
    execute_notebook(src, Path(workdir) / "03.out.ipynb", env=env, cwd=nbs)
    execute_notebook(nbs / "04_identify.ipynb", Path(workdir) / "04.out.ipynb", env=env, cwd=nbs)
