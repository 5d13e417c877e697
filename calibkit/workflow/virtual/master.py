"""The virtual operator of 01_master: masters the virtual robot and stores what a real cell
exports — the joint readings at the reference marks and the tracker's sweep measurements.

On a real cell the engineer jogs each joint onto its mark and notes the controller's reading,
enters the corrections in the controller's mastering menu, reads the marks again, then runs the
sweep plan (``steps/01_master/sweep_plan.csv``) while the tracker measures the SMR. Here the
operator does the same on :class:`~calibkit.sim.VirtualCell`: :func:`read_reference_marks` is the
virtual reference cartridge, :func:`apply_zero_correction` types corrections into the
controller and :func:`simulate_motor_replacement` is the "motor replaced" service (option
``service_joint``). The operator plays the engineer: it takes the corrections from the step's
own analysis (:func:`calibkit.steps.master.mastering_from_marks` on the file it just wrote).

What the operator did to the robot (motors replaced, corrections entered) is the virtual
controller's state: it is kept in ``CELL/virtual/master_events.json`` and replayed by
:func:`open_virtual_cell`, so every later step's virtual operator sees the robot as mastering
left it. The step never reads that file.

Units: rad (m for a prismatic joint); cell time in s; files in deg and mm.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import CellError, DataError
from calibkit.inputs import store_input
from calibkit.io import mastering as mio
from calibkit.steps.master.geometry import _revolute_mask

__all__ = ["produce", "open_virtual_cell", "read_reference_marks", "apply_zero_correction",
           "simulate_motor_replacement", "find_reference_pose", "probe_sweep_ranges",
           "measure_sweeps", "sweep_plan", "write_sample", "EVENTS_FILE"]

STEP = "01_master"
EVENTS_FILE = "virtual/master_events.json"


def _events(vcell) -> list:
    ev = getattr(vcell, "scenario_events", None)
    if ev is None:
        ev = vcell.scenario_events = []
    return ev


def read_reference_marks(vcell, reference=None, joints=None, pose=None,
                         sigma_rad: float = np.deg2rad(0.002), sigma_m: float = 2e-6,
                         rng: np.random.Generator | None = None) -> pd.DataFrame:
    """The virtual cell's reference cartridge: jog each joint to its mark and log the reading.

    For each joint the robot is jogged, always approaching from below, until the *true* joint
    angle reaches the mark (the probe drops into the notch), with the cartridge's trigger
    repeatability ``sigma``; the controller's reading at that moment is logged. The reading
    therefore contains the encoder-zero error, the backlash of the approach direction and the
    joint's deflection under gravity at the mastering pose.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    reference : (n,) array_like, optional
        Reference angle of each joint's mark, rad / m (default 0).
    joints : list of str, optional
        Joints to check (default all).
    pose : (n,) array_like, optional
        Readings of the other joints while one is checked (default ``reference``).
    sigma_rad, sigma_m : float
        Trigger repeatability, rad (revolute) / m (prismatic).
    rng : numpy.random.Generator, optional

    Returns
    -------
    pandas.DataFrame
        ``joint``, ``reading_rad``, ``reference_rad``, ``t`` (cell time, s), ``instrument``.
    """
    robot = vcell.robot
    names = list(vcell.joint_names)
    n = len(names)
    ref = np.zeros(n) if reference is None else np.asarray(reference, float).reshape(n)
    pose = ref.copy() if pose is None else np.asarray(pose, float).reshape(n)
    joints = names if joints is None else list(joints)
    rng = np.random.default_rng([vcell.seed, 0x4D41]) if rng is None else rng
    rev = _revolute_mask(vcell.model.joint_types)
    rows = []
    for j in joints:
        k = names.index(j)
        target = ref[k] + rng.normal() * (sigma_rad if rev[k] else sigma_m)
        q = np.clip(pose.copy(), robot.lower, robot.upper)
        q[k] = ref[k]
        for _ in range(8):  # jog: move, compare the true angle with the mark, correct
            vcell.measure_poses(q[None, :], unidirectional=True, settle_s=1.0)
            err = target - vcell.last_truth["q_true"][0, k]
            if abs(err) < 1e-7:
                break
            q[k] = np.clip(q[k] + err, robot.lower[k], robot.upper[k])
        rows.append({"joint": j, "reading_rad": float(robot.reading()[k]),
                     "reference_rad": float(ref[k]), "t": float(vcell.time_s),
                     "instrument": "virtual reference cartridge"})
    return pd.DataFrame(rows)


def apply_zero_correction(vcell, corrections) -> None:
    """Type corrected mastering values into the virtual controller.

    From then on the reading of joint *i* is the old reading plus ``corrections[i]``: in the
    simulator, the correction is subtracted from the true encoder-zero error.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    corrections : (n,) array_like
        rad / m, as :attr:`calibkit.steps.master.MasteringCheck.corrections`.
    """
    c = np.asarray(corrections, float).reshape(len(vcell.joint_names))
    if not np.all(np.isfinite(c)):
        raise DataError("Mastering corrections contain NaN or inf.", where="corrections",
                        fix="pass the corrections of mastering_from_marks.")
    vcell.robot.zero_offsets = vcell.robot.zero_offsets - c
    _events(vcell).append({"kind": "zero_correction", "corrections_rad": c.tolist()})


def simulate_motor_replacement(vcell, joint: str, shift_rad: float) -> None:
    """The motor (and encoder) of ``joint`` is replaced: its encoder zero jumps by
    ``shift_rad`` (rad, m for a prismatic joint) while the readings look as plausible."""
    names = list(vcell.joint_names)
    if joint not in names:
        raise DataError(f"Unknown joint {joint!r}.", where="simulate_motor_replacement",
                        fix=f"use one of {names}.")
    if not np.isfinite(shift_rad):
        raise DataError("The zero shift is not finite.", where="simulate_motor_replacement")
    z = vcell.robot.zero_offsets.copy()
    z[names.index(joint)] += float(shift_rad)
    vcell.robot.zero_offsets = z
    _events(vcell).append({"kind": "motor_replacement", "joint": joint,
                           "shift_rad": float(shift_rad)})


def _replay(vcell, events) -> None:
    for ev in events:
        if ev.get("kind") == "motor_replacement":
            simulate_motor_replacement(vcell, ev["joint"], ev["shift_rad"])
        elif ev.get("kind") == "zero_correction":
            apply_zero_correction(vcell, ev["corrections_rad"])


def _events_path(cell) -> Path:
    return cell.path / EVENTS_FILE


def recorded_events(cell) -> list:
    """The virtual controller's mastering events stored in the cell (oldest first)."""
    p = _events_path(cell)
    return json.loads(p.read_text(encoding="utf-8")) if p.is_file() else []


def _save_events(cell, vcell, start: int) -> None:
    from calibkit.cell import atomic_write_json

    new = [e for e in _events(vcell)[start:] if e.get("kind") != "scenario"]
    if new:
        atomic_write_json(_events_path(cell), recorded_events(cell) + new)


def open_virtual_cell(cell, **kwargs):
    """The :class:`~calibkit.sim.VirtualCell` of a virtual cell folder, in its recorded state.

    Rebuilt from the cell's seed; the training scenario's fault is applied first, then the
    mastering events the virtual operator recorded (``virtual/master_events.json``: motors
    replaced, corrections entered), so a correction that fixes the fault stays fixed.

    Parameters
    ----------
    cell : calibkit.cell.Cell
        A virtual cell.
    **kwargs
        Passed to :class:`~calibkit.sim.VirtualCell`.
    """
    from calibkit.workflow.scenarios import apply_to_vcell
    from calibkit.sim import VirtualCell

    if cell.virtual_seed is None:
        raise CellError("This is a real cell: there is no virtual robot to open.",
                        where=str(cell.path), fix="import the files the cell exported.")
    vcell = VirtualCell(cell.model(), seed=cell.virtual_seed, **kwargs)
    vcell.scenario_events = []
    apply_to_vcell(cell, vcell)
    _replay(vcell, recorded_events(cell))
    return vcell


# ------------------------------------------------------------------ the sweeps
def find_reference_pose(vcell, n_candidates: int = 8, rng: np.random.Generator | None = None,
                        max_half_span=None, step_deg: float = 5.0, min_span_deg: float = 30.0):
    """A configuration from which every joint can be swept in sight of the tracker.

    The engineer's job of jogging the arm to where the tracker sees the SMR and trying each
    joint: candidates from the cell's pose sampler, each probed by stepping every joint
    through its range (:func:`probe_sweep_ranges`). The first candidate whose every visible
    range reaches ``min_span_deg`` is taken, else the one with the largest smallest span.

    Returns
    -------
    q_ref : (n,) array, rad / m
    ranges : (n, 2) array — visible range of each joint around ``q_ref``, rad / m
    """
    rng = np.random.default_rng([vcell.seed, 0x5157]) if rng is None else rng
    best, best_score = None, -np.inf
    cands = vcell.random_reachable_poses(n_candidates, rng=rng, cone_margin=np.deg2rad(12.0))
    rev = _revolute_mask(vcell.model.joint_types)
    for q in cands:
        ranges = probe_sweep_ranges(vcell, q, max_half_span=max_half_span, step_deg=step_deg)
        span = ranges[:, 1] - ranges[:, 0]
        score = float(np.min(np.where(rev, np.degrees(span), span * 1e3)))
        if score > best_score:
            best, best_score = (q, ranges), score
        if score >= min_span_deg:
            break
    return best


def probe_sweep_ranges(vcell, q_ref, max_half_span=None, step_deg: float = 5.0,
                       step_m: float = 0.02) -> np.ndarray:
    """For each joint, the range around ``q_ref`` in which the tracker keeps the SMR in sight
    (jogging one joint at a time until the beam breaks); (n, 2) array, rad / m."""
    model = vcell.model
    q_ref = np.asarray(q_ref, float)
    n = model.n_joints
    rev = _revolute_mask(model.joint_types)
    if max_half_span is None:
        max_half_span = np.where(rev, np.deg2rad(60.0), 0.2)
    hs = np.broadcast_to(np.asarray(max_half_span, float), (n,))
    out = np.tile(q_ref[:, None], (1, 2))
    for i in range(n):
        step = np.deg2rad(step_deg) if rev[i] else step_m
        k = int(np.floor(hs[i] / step))
        vals = np.unique(np.clip(q_ref[i] + np.arange(-k, k + 1) * step, model.lower[i],
                                 model.upper[i]))
        Q = np.tile(q_ref, (len(vals), 1))
        Q[:, i] = vals
        vis = vcell.measure_poses(Q)["visible"].to_numpy(bool)
        c = int(np.argmin(np.abs(vals - q_ref[i])))
        if not vis[c]:
            continue
        lo = hi = c
        while lo - 1 >= 0 and vis[lo - 1]:
            lo -= 1
        while hi + 1 < len(vals) and vis[hi + 1]:
            hi += 1
        out[i] = vals[lo], vals[hi]
    return out


def sweep_plan(vcell, model, n_points: int = 20, step_deg: float = 5.0,
               n_candidates: int = 8) -> pd.DataFrame:
    """A new sweep plan around a reference pose found by probing (:func:`find_reference_pose`)."""
    from calibkit.steps.master.sweeps import plan_sweeps

    q_ref, ranges = find_reference_pose(vcell, n_candidates=n_candidates, step_deg=step_deg)
    return plan_sweeps(model, q_ref, ranges, n_points=n_points)


def measure_sweeps(vcell, plan: pd.DataFrame, progress: bool = False) -> pd.DataFrame:
    """Run a sweep plan on the virtual cell: the ``measure_poses`` table (readings, tracker
    position in the tracker frame, ``visible``, ``t``...) plus ``sweep`` and ``index``."""
    names = list(vcell.joint_names)
    df = vcell.measure_poses(plan[names].to_numpy(float), progress=progress)
    df.insert(1, "sweep", plan["sweep"].to_numpy())
    df.insert(2, "index", plan["index"].to_numpy())
    return df


# ------------------------------------------------------------------ the operator
def _store_marks(cell, marks, role, stem) -> str:
    text = mio.write_marks(marks, "deg", comment=f"controller joint readout at the reference "
                                                  f"marks ({role.replace('_', ' ')})")
    return store_input(cell, STEP, "marks", text.encode("utf-8"), f"{stem}.csv", role=role,
                       source="virtual operator")


def _store_sweeps(cell, sweeps, names, role, stem) -> str:
    text = mio.write_sweeps(sweeps, names, comment="tracker SMR positions (mm) with the "
                                                   "controller's joint readings (deg)")
    return store_input(cell, STEP, "sweeps", text.encode("utf-8"), f"{stem}.csv", role=role,
                       source="virtual operator")


def produce(cell, n_points: int = 20, step_deg: float = 5.0, service_joint: str | None = None,
            service_shift_deg: float = 0.3, sweeps: bool = True, warm_up_s: float = 2 * 3600.0,
            tol_deg: float | None = None) -> list[str]:
    """Master the virtual robot and store the files a real cell would export.

    In order: (after a service: replace the motor of ``service_joint``, its zero jumping by
    ``service_shift_deg``;) read the marks as found; (after a service: warm up and run the
    sweep plan as found;) enter the corrections the step's analysis gives for the joints out
    of tolerance; read the marks again; warm up and run the sweep plan
    (``steps/01_master/sweep_plan.csv``; without one, find a reference pose by probing and
    write the plan there first).

    Returns
    -------
    list of str
        The raw names stored.
    """
    from calibkit.steps.master import mastering_from_marks
    from calibkit.steps.master.session import plan_path, read_plan

    model = cell.model()
    names = list(model.joint_names)
    tol = cell.tolerances["mastering_tol_deg"] if tol_deg is None else tol_deg
    vcell = open_virtual_cell(cell)
    start = len(_events(vcell))
    k = 1 + sum(1 for e in recorded_events(cell) if e.get("kind") == "motor_replacement")
    tag = f"service{k}_" if service_joint else ""
    out = []
    if service_joint:
        simulate_motor_replacement(vcell, service_joint, np.deg2rad(service_shift_deg))
    found = read_reference_marks(vcell)
    out.append(_store_marks(cell, found, "as_found", f"{tag}marks_as_found"))
    plan = read_plan(cell)
    warmed = False
    if sweeps and plan is None:
        vcell.warm_up(warm_up_s)
        warmed = True
        plan = sweep_plan(vcell, model, n_points=n_points, step_deg=step_deg)
        mio.write_sweep_plan(plan, names, plan_path(cell))
    if sweeps and service_joint:
        if not warmed:
            vcell.warm_up(warm_up_s)
            warmed = True
        out.append(_store_sweeps(cell, measure_sweeps(vcell, plan), names, "as_found",
                                 f"{tag}sweeps_as_found"))
    fm = found.assign(joint=found["joint"])
    check = mastering_from_marks(model, fm[["joint", "reading_rad", "reference_rad"]],
                                 tol_deg=tol)
    apply_zero_correction(vcell, check.needed)
    after = read_reference_marks(vcell)
    out.append(_store_marks(cell, after, "after_correction", f"{tag}marks_after_correction"))
    if sweeps:
        if not warmed:
            vcell.warm_up(warm_up_s)
        out.append(_store_sweeps(cell, measure_sweeps(vcell, plan), names, "after_correction",
                                 f"{tag}sweeps"))
    _save_events(cell, vcell, start)
    return out


def write_sample(out_dir, seed: int = 7, n_points: int = 20) -> list[Path]:
    """Regenerate ``sample_data/01_master/``: the files the operator writes for a virtual
    ur10e cell of ``seed`` (marks as found, after correction, sweeps). Truth is not written."""
    from calibkit.cell import Cell

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cell = Cell.create(Path(tmp) / "cell", robot="ur10e", virtual_seed=seed)
        names = produce(cell, n_points=n_points)
        paths = []
        for n in names:
            dst = out_dir / Path(n).name
            shutil.copyfile(cell.path / "raw" / n, dst)
            paths.append(dst)
        shutil.copyfile(cell.step_dir(STEP) / "sweep_plan.csv", out_dir / "sweep_plan.csv")
    return paths + [out_dir / "sweep_plan.csv"]
