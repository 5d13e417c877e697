"""Step 08: ISO 9283 validation of a calibration, before vs after, on poses it was not fitted to.

"You haven't calibrated until you've measured the result on poses you didn't use to fit the
model." This module runs the ISO 9283 tests of :mod:`calibkit.iso9283` on the test cube:

1. **Identification to validate** — the 04_identify result of the cell, rebuilt with
   :func:`calibkit.identify_step.calibration` (:func:`calibration_from_cell`). The step
   validates *that* calibration, so 04_identify is required (``cell.PREREQUISITES``); there is
   no private fallback. Stand-alone uses without a cell (tests, benchmarks) make their own
   with :func:`quick_identification`, and such a run cannot be written into a cell. Its
   instrument frame (``instrument2base``) is the registration of the tracker to the robot base
   (which also fixes the base frame: the one the calibration defines), and its target offset
   the measuring point on the tool.
2. **Test set-up** — :func:`plan_test_cube`: the largest ISO cube in the workspace of interest
   with the test orientation (the SMR nest facing the instrument) reachable by the nominal
   inverse kinematics on one configuration branch, with the instrument's line of sight checked
   on the nominal model and a dry run on the cell. Test programmes
   (:func:`write_test_programs`): calibkit's ISO programme CSV and a URScript programme
   (:mod:`calibkit.iso9283`'s exporter; the Collect step has no URScript writer) and the
   Collect step's joint-plan CSV (:func:`calibkit.poses.write_plan_csv`).
3. **Before vs after** on the virtual cell (:class:`VirtualValidation`): the same Cartesian
   test targets commanded with the nominal model (what the controller does by itself) and with
   the calibrated model (compensated targets, :func:`calibkit.compensate.compensate_targets`,
   with the test load declared), measured in the same tracker registration, so the difference
   is the model alone. The cube poses are new: none was used in the fit (hold-out).

What the virtual cell can and cannot show
----------------------------------------
- **Load** matters: the true robot's joints deflect under gravity and payload
  (``VirtualCell.set_payload``); a calibration with a compliance model compensates it for the
  declared load, one without does not.
- **Speed** does not change a static pose in the virtual cell: the true robot has no servo lag,
  friction or dynamics-dependent pose error, so AP and RP are the same at 100/50/10 % speed
  (up to noise) — said so in the tables rather than faked. Speed does change the *transient*:
  :func:`settling_record` is a documented virtual-cell scenario (a second-order model of each
  joint's elasticity, below) that produces the tracker time series from which the pose
  stabilisation time and overshoot are computed.
- **Paths** are quasi-static: the virtual cell has no trajectory generator, so a path is a
  dense sequence of poses, each reached and measured without dwell. AT and RT are then the
  geometric and compliance errors along the path; corner rounding, corner overshoot and path
  velocity (CR, CO, AV, RV, FV) need a real controller's trajectory and are not measured on the
  virtual cell (the functions are validated on synthetic data in the tests).
- **Drift** (dAP, dRP) is measured from cold on a fresh copy of the same virtual cell (same seed:
  same robot, same tracker): the thermal growth of the arm is the drift.

Speed-dependent settling scenario (:func:`settling_record`)
-----------------------------------------------------------
Each joint i is the sim's joint spring (stiffness k_i of the true robot) carrying the joint-space
inertia M_ii(q) of the true model with its payload (pinocchio CRBA), with damping ratio ζ
(default 0.05, a typical structural damping; an assumption). The motor follows a synchronous
trapezoidal profile of speed ``s·v_rated`` and acceleration ``s²·a_rated`` (a speed override
scales time); the link deflection e = q_link − q_motor obeys ``ë + 2ζω ė + ω² e = −ü_motor``,
``ω = √(k/M_ii)``, solved in closed form (sum of step responses). The link angles are the
settled true angles of the virtual cell (offsets, backlash, gravity) plus the dynamic part, and
the tracker measures them at ``rate_hz``. Joints are uncoupled (the off-diagonal inertia is
ignored): a simplification.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from calibkit import iso9283
from calibkit.compensate import compensate_targets, inverse_kinematics
from calibkit.errors import CalibkitError, CellError, DataError

__all__ = [
    "RATED_LOAD_KG", "RATED_JOINT_SPEED", "RATED_JOINT_ACCEL", "Condition", "STANDARD_CONDITIONS",
    "IdentificationSource", "quick_identification", "calibration_from_cell",
    "default_workspace", "facing_rotation", "Reachability", "CubePlan", "plan_test_cube",
    "dry_run", "test_programs", "write_test_programs", "SettlingModel", "settling_record",
    "PoseTest", "PathTest", "VirtualValidation", "pose_test_table", "before_after_table",
    "validation_gap", "load_shift", "NOTES", "instrument_sigma", "ValidationRun",
    "register_pose", "ipa_iso_cubes", "save_figures", "cube_scene", "plot_clusters",
    "plot_before_after", "plot_settling", "plot_drift",
]

#: Rated payload of the built-in robots, kg (manufacturers' data sheets).
RATED_LOAD_KG = {"ur10e": 12.5, "irb2600": 12.0, "kinova_gen3": 4.0}
#: "100 % speed" of the point-to-point moves in the virtual cell: joint speed, rad/s ...
RATED_JOINT_SPEED = 2.0
#: ... and joint acceleration, rad/s² (typical of a 10 kg-class arm's joint moves).
RATED_JOINT_ACCEL = 8.0


@dataclass(frozen=True)
class Condition:
    """A test condition: fraction of rated load and of rated speed (ISO 9283 §6.5, §6.6)."""

    load_fraction: float = 1.0
    speed_fraction: float = 1.0

    @property
    def label(self) -> str:
        return f"{self.load_fraction:.0%} load, {self.speed_fraction:.0%} speed"

    @property
    def key(self) -> str:
        return f"load{round(self.load_fraction * 100)}_speed{round(self.speed_fraction * 100)}"


#: The standard's conditions: 100 % load at 100/50/10 % speed, and 10 % load at 100 % speed.
STANDARD_CONDITIONS = (Condition(1.0, 1.0), Condition(1.0, 0.5), Condition(1.0, 0.1),
                       Condition(0.1, 1.0))


# ====================================================================== identification to validate
@dataclass
class IdentificationSource:
    """The calibration under test and where it comes from.

    Attributes
    ----------
    result : calibkit.identify.IdentificationResult
    origin : str
        ``"04_identify"`` (the cell's step result) or ``"quick"`` (:func:`quick_identification`,
        stand-alone runs without a cell).
    train_rms_mm, validation_rms_mm : float or None
        Fitting residual and the identification's own hold-out RMS, mm.
    note : str
        What was done (for the notebook and the report).
    """

    result: object
    origin: str
    train_rms_mm: float | None
    validation_rms_mm: float | None
    note: str = ""
    check_rms_mm: float | None = None

    def summary(self) -> dict:
        return {"origin": self.origin, "level": self.result.level,
                "train_rms_mm": self.train_rms_mm, "validation_rms_mm": self.validation_rms_mm,
                "payload_kg": float(self.result.payload_kg), "note": self.note,
                "check_rms_mm": self.check_rms_mm}


def _stat(d, *keys):
    for k in keys:
        if isinstance(d, dict) and isinstance(d.get(k), (int, float)):
            return float(d[k])
    return None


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
    from calibkit.identify import identify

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


def calibration_from_cell(cell, vcell=None, n_check: int = 20) -> IdentificationSource:
    """The calibration 08_validate validates: the cell's 04_identify result.

    Rebuilt with :func:`calibkit.identify_step.calibration`. With a virtual cell, ``n_check``
    fresh random poses are measured and their RMS error under the calibration (with its tracker
    registration) is recorded in ``note`` and ``check_rms_mm`` — a diagnostic only: a
    calibration that misses them is still the one validated, and the validation then says
    FAIL with the numbers.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    vcell : calibkit.sim.VirtualCell, optional
    n_check : int
        Fresh poses of the check (0: none).

    Returns
    -------
    IdentificationSource
        ``origin == "04_identify"``.

    Raises
    ------
    CellError
        04_identify has not been run (naming the notebook), or its result cannot be rebuilt.
    """
    from calibkit import identify_step
    from calibkit.cell import notebook_for

    cell.require("04_identify", for_step="08_validate")
    try:
        res = identify_step.calibration(cell)
    except (KeyError, TypeError, ValueError) as e:
        raise CellError(f"The 04_identify result cannot be rebuilt ({type(e).__name__}: {e}).",
                        where=str(cell.step_dir("04_identify")),
                        fix=f"re-run {notebook_for('04_identify')}.") from None
    s = cell.read_result("04_identify").summary
    val_rms = _stat(s, "validation_rms_mm")
    note = f"calibration from 04_identify ({res.level})"
    rms = None
    if vcell is not None and n_check > 0:
        vcell.set_payload(res.payload_kg, res.payload_com)
        chk = vcell.measurement_set(vcell.measure_poses(vcell.random_reachable_poses(n_check)))
        rms = float(res.evaluate(chk)["rms_mm"])
        note += f"; check on {n_check} fresh poses: {rms:.3f} mm RMS"
        if rms > max(3.0 * (val_rms or 0.0), 1.0):
            note += (" — far above its hold-out RMS: the calibration or its tracker registration "
                     "does not fit the cell now (the validation will show it)")
    return IdentificationSource(res, "04_identify", _stat(s, "train_rms_mm"), val_rms, note,
                                check_rms_mm=rms)


# ====================================================================== planning the test cube
def _reach(model, rng=None) -> float:
    rng = np.random.default_rng(0) if rng is None else rng
    q = rng.uniform(model.lower, model.upper, size=(2000, model.n_joints))
    p = model.fk(q)[:, :3, 3]
    return float(np.max(np.hypot(p[:, 0], p[:, 1])))


def default_workspace(model, toward=None, rng=None) -> tuple[np.ndarray, np.ndarray]:
    """A workspace of interest in front of the robot (for demos; give your own in a real cell).

    A box of half-size 0.3·reach centred 0.55·reach from the base axis (in the direction of
    ``toward``, e.g. the instrument, else +x), 0.45·reach above the base (so its floor is
    0.15·reach above the base plane).

    Returns
    -------
    lower, upper : (3,) arrays, m
    """
    R = _reach(model, rng)
    d = np.array([1.0, 0.0]) if toward is None else np.asarray(toward, float)[:2]
    d = d / np.linalg.norm(d) if np.linalg.norm(d) > 0 else np.array([1.0, 0.0])
    c = np.array([0.55 * R * d[0], 0.55 * R * d[1], 0.45 * R])
    h = 0.3 * R
    return c - h, c + h


def facing_rotation(position, target, normal=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Tool orientation (3, 3) whose ``normal`` (tool frame) points from position to target.

    With the default normal the tool z axis faces the target, the tool y axis is horizontal
    (z × base z) and x completes the frame; another normal (an SMR nest tilted on the tool)
    turns that frame by the rotation taking the normal onto the tool z axis.
    """
    from scipy.spatial.transform import Rotation

    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    y = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(y) < 1e-6:
        y = np.array([0.0, 1.0, 0.0])
    y /= np.linalg.norm(y)
    R0 = np.column_stack([np.cross(y, z), y, z])
    n = np.asarray(normal, float).reshape(3)
    n /= np.linalg.norm(n)
    Rn = Rotation.align_vectors([[0.0, 0.0, 1.0]], [n])[0].as_matrix()  # Rn n = z
    return R0 @ Rn


class Reachability:
    """Can the robot hold a tool pose on one configuration branch, in sight of the instrument?

    Planning uses only the nominal model and the estimated instrument position (never the
    virtual cell's truth).

    Parameters
    ----------
    model : KinematicModel
        Nominal model.
    q_ref : (n,) array
        A configuration on the branch to stay on (e.g. the solution at the cube centre).
    target2tool : (3,) array_like, optional
        The measuring point (SMR) on the tool, m.
    instrument_position : (3,) array_like, optional
        Where the instrument is, in base, m: enables the line-of-sight test.
    limit_margin : float
        Distance kept from each joint limit, rad / m.
    max_branch_step : float
        Largest joint change from ``q_ref``, rad (staying on the branch).
    cone_half_angle : float
        Largest angle between the target normal and the beam, rad.
    link_radius : float
        Capsule radius of the links for occlusion, m.
    target_normal : (3,) array_like
        The target's normal (SMR nest axis) in the tool frame (roughly known).
    """

    def __init__(self, model, q_ref, target2tool=(0.0, 0.0, 0.0), instrument_position=None,
                 limit_margin: float = 0.05, max_branch_step: float = 0.5 * np.pi,
                 cone_half_angle: float = np.deg2rad(25.0), link_radius: float = 0.06,
                 target_normal=(0.0, 0.0, 1.0)):
        self.model = model
        self.q_ref = np.asarray(q_ref, float).reshape(-1)
        self.t = np.asarray(target2tool, float).reshape(3)
        self.instrument = None if instrument_position is None else np.asarray(
            instrument_position, float).reshape(3)
        self.margin = float(limit_margin)
        self.max_step = float(max_branch_step)
        self.cone = float(cone_half_angle)
        self.radius = float(link_radius)
        n = np.asarray(target_normal, float).reshape(3)
        self.normal = n / np.linalg.norm(n)

    def ik(self, tool2base, q_seed=None):
        """Nominal inverse kinematics from ``q_seed`` (default ``q_ref``): (q (M, n), ok (M,))."""
        T = np.asarray(tool2base, float).reshape(-1, 4, 4)
        seed = np.tile(self.q_ref, (len(T), 1)) if q_seed is None else np.asarray(q_seed, float)
        q, ok = inverse_kinematics(self.model, T, seed)
        ok &= np.all((q >= self.model.lower + self.margin) & (q <= self.model.upper - self.margin),
                     axis=1)
        ok &= np.max(np.abs(q - self.q_ref), axis=1) <= self.max_step
        return q, ok

    def visible(self, q) -> np.ndarray:
        """Line of sight of the measuring point at joint positions q (M, n), nominal model."""
        q = np.atleast_2d(q)
        if self.instrument is None:
            return np.ones(len(q), bool)
        from calibkit.poses import segment_distance

        F = self.model.joint_frames(q)
        out = np.ones(len(q), bool)
        for k in range(len(q)):
            tool = F[k, -1]
            p = tool[:3, :3] @ self.t + tool[:3, 3]
            beam = self.instrument - p
            r = np.linalg.norm(beam)
            if beam @ (tool[:3, :3] @ self.normal) < np.cos(self.cone) * r:
                out[k] = False
                continue
            pts = F[k, 1:, :3, 3]
            a, b = pts[:-2], pts[1:-1]
            start = p + beam / r * 0.02  # the SMR's radius
            if len(a) and np.any(segment_distance(start, self.instrument, a, b) < self.radius):
                out[k] = False
        return out

    def __call__(self, tool2base) -> np.ndarray:
        q, ok = self.ik(tool2base)
        if ok.any():
            vis = self.visible(q[ok])
            ok[np.flatnonzero(ok)] = vis
        return ok


@dataclass
class CubePlan:
    """A planned ISO test: the cube, its command poses and their nominal joint solutions.

    Attributes
    ----------
    cube : iso9283.TestCube
    poses : (5, 4, 4) array
        Command tool poses of P1..P5 (base).
    q_nominal : (5, n) array
        Nominal inverse kinematics of ``poses`` (what the controller commands by itself).
    reach : Reachability
        The predicate used (also solves further targets on the same branch).
    workspace : (2, 3) array
        The workspace of interest, m.
    """

    cube: iso9283.TestCube
    poses: np.ndarray
    q_nominal: np.ndarray
    reach: Reachability
    workspace: np.ndarray

    def summary(self) -> dict:
        return {**self.cube.summary(), "workspace_m": self.workspace.tolist(),
                "q_nominal_rad": self.q_nominal.tolist()}


def _centre_solution(model, T, target2tool, instrument, rng, normal, n_seeds=64, margin=0.05):
    seeds = rng.uniform(model.lower + margin, model.upper - margin,
                        size=(n_seeds, model.n_joints))
    q, ok = inverse_kinematics(model, np.repeat(T[None], n_seeds, axis=0), seeds)
    ok &= np.all((q >= model.lower + margin) & (q <= model.upper - margin), axis=1)
    if not ok.any():
        return None
    q = q[ok]
    probe = Reachability(model, q[0], target2tool, instrument, margin, target_normal=normal)
    vis = probe.visible(q)
    if not vis.any():
        return None
    q = q[vis]
    J = model.joint_jacobian(q)
    manip = np.sqrt(np.abs(np.linalg.det(J @ np.swapaxes(J, 1, 2))))
    room = np.min(np.minimum(q - model.lower, model.upper - q), axis=1)
    return q[int(np.argmax(manip * np.minimum(room, 1.0)))]


def plan_test_cube(model, instrument2base=None, target2tool=(0.0, 0.0, 0.0), workspace=None,
                   rotation=None, rng=None, n_grid: int = 2, min_side: float = 0.1,
                   tol: float = 0.01, verify=None, target_normal=(0.0, 0.0, 1.0)) -> CubePlan:
    """Plan the ISO 9283 test: the largest test cube with the orientation reachable (§6.8).

    Parameters
    ----------
    model : KinematicModel
        Nominal model.
    instrument2base : (4, 4) array_like, optional
        Tracker registration (from the identification): the test orientation faces it and the
        line of sight is checked. None: no visibility test, tool z along base −z.
    target2tool : (3,) array_like
        The measuring point on the tool, m.
    workspace : (2, 3) array_like, optional
        Lower and upper corner of the workspace of interest, m (default
        :func:`default_workspace`).
    rotation : (3, 3) array_like, optional
        The test orientation (default: tool z from the workspace centre to the instrument).
    rng : numpy.random.Generator, optional
        Seeds of the inverse kinematics at the cube centre (default seeded 0).
    n_grid, min_side, tol :
        See :func:`calibkit.iso9283.largest_test_cube`.
    verify : callable, optional
        ``verify(plan) -> bool``, e.g. a :func:`dry_run` on the cell: while it fails, the cube
        shrinks by 10 % about its centre.
    target_normal : (3,) array_like
        The target's normal in the tool frame (roughly known, e.g.
        :func:`calibkit.collect.tracker_setup`); the test orientation points it at the
        instrument.

    Returns
    -------
    CubePlan

    Raises
    ------
    CalibkitError
        No reachable cube (with the reason).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    inst = None if instrument2base is None else np.asarray(instrument2base, float)[:3, 3]
    if workspace is None:
        lo, hi = default_workspace(model, toward=inst)
    else:
        ws = np.asarray(workspace, float)
        if ws.shape != (2, 3):
            raise CalibkitError(f"workspace has shape {ws.shape}; expected (2, 3): lower and "
                                "upper corner, m.", where="plan_test_cube")
        lo, hi = ws
    mid = (lo + hi) / 2
    facing = rotation is None and inst is not None
    if rotation is None:
        rotation = (facing_rotation(mid, inst, target_normal) if inst is not None
                    else np.diag([1.0, -1.0, -1.0]))
    cube, reach = _search_cube(model, lo, hi, np.asarray(rotation, float), target2tool, inst,
                               rng, n_grid, min_side, tol, target_normal)
    if facing:  # face the instrument from the cube's own centre, and search again
        cube, reach = _search_cube(model, lo, hi,
                                   facing_rotation(cube.centre, inst, target_normal),
                                   target2tool, inst, rng, n_grid, min_side, tol, target_normal)
    plan = _plan(cube, reach, lo, hi)
    if verify is not None:
        while not verify(plan):
            side = 0.9 * plan.cube.side
            if side < min_side:
                raise CalibkitError("The instrument does not see every test pose even on a "
                                    f"{min_side * 1e3:.0f} mm cube.", where="plan_test_cube",
                                    fix="Move the instrument or the workspace of interest, or "
                                        "turn the target towards the instrument.")
            plan = _plan(iso9283.TestCube(plan.cube.centre, side, plan.cube.rotation,
                                          plan.cube.axes), reach, lo, hi)
    return plan


def _search_cube(model, lo, hi, rotation, target2tool, inst, rng, n_grid, min_side, tol, normal):
    mid = (lo + hi) / 2
    T_mid = np.eye(4)
    T_mid[:3, :3], T_mid[:3, 3] = rotation, mid
    q_ref = _centre_solution(model, T_mid, target2tool, inst, rng, normal)
    if q_ref is None:
        raise CalibkitError("The test orientation is not reachable (in sight of the instrument) "
                            "at the centre of the workspace of interest.",
                            where=f"centre {mid.round(3).tolist()} m",
                            fix="Move the workspace of interest or give another rotation.")
    reach = Reachability(model, q_ref, target2tool, inst, target_normal=normal)
    cube = iso9283.largest_test_cube(reach, lo, hi, rotation, n_grid=n_grid, min_side=min_side,
                                     tol=tol)
    return cube, reach


def _plan(cube, reach, lo, hi) -> CubePlan:
    poses = cube.poses()
    q, ok = reach.ik(poses)
    if not ok.all():  # pragma: no cover - the search checked these poses
        raise CalibkitError("The planned cube's poses are not reachable.", where="plan_test_cube")
    return CubePlan(cube, poses, q, reach, np.array([lo, hi]))


def dry_run(vcell, plan: CubePlan, n_edge: int = 1) -> bool:
    """Visit the cube's check poses once (nominal joint targets) and report whether the
    instrument saw every one — what an engineer does before the test (jog to the corners)."""
    q, ok = plan.reach.ik(plan.cube.check_points(n_edge))
    if not ok.all():
        return False
    df = vcell.measure_poses(q, unidirectional=False, settle_s=0.5)
    return bool(df["visible"].all())


def test_programs(plan: CubePlan, joint_names, q_after=None, n_cycles: int = iso9283.POSE_CYCLES,
                  condition: Condition = Condition(), load_kg: float | None = None,
                  rated_speed: float = RATED_JOINT_SPEED, rated_accel: float = RATED_JOINT_ACCEL,
                  base2controller=None) -> dict[str, str]:
    """The pose test programme (P1 → P5 → P4 → P3 → P2 × n cycles) as CSV and URScript.

    Parameters
    ----------
    plan : CubePlan
    joint_names : list of str
    q_after : (5, n) array_like, optional
        Compensated joint targets (the calibrated programme); adds ``*_calibrated`` files.
    n_cycles : int
    condition : Condition
        Speed (and load, recorded) of the programme.
    load_kg : float, optional
    rated_speed, rated_accel : float
        rad/s, rad/s².
    base2controller : (4, 4) array_like, optional
        See :func:`calibkit.iso9283.program_urscript`.

    Returns
    -------
    dict
        File name → text: ``pose_test_nominal.csv``, ``pose_test_nominal.script`` and, with
        ``q_after``, ``pose_test_calibrated.csv``, ``pose_test_calibrated.script``.
    """
    seq = iso9283.pose_sequence(n_cycles)
    labels = [f"P{k + 1}" for k in seq[:, 1]]
    out = {}
    variants = [("nominal", plan.q_nominal)]
    if q_after is not None:
        variants.append(("calibrated", np.asarray(q_after, float)))
    for name, q5 in variants:
        tab = iso9283.program_table(plan.poses[seq[:, 1]], q5[seq[:, 1]], joint_names, labels,
                                    seq[:, 0], condition.speed_fraction, load_kg)
        out[f"pose_test_{name}.csv"] = iso9283.program_csv(
            tab, f"ISO 9283 pose test ({name} joint targets, {condition.label})")
        out[f"pose_test_{name}.script"] = iso9283.program_urscript(
            tab, joint_names, f"iso9283_pose_test_{name}", rated_speed, rated_accel,
            dwell_s=3.0, base2controller=base2controller,
            comment=f"ISO 9283 pose test, {name} joint targets, {condition.label}, "
                    f"{n_cycles} cycles")
    return out


def write_test_programs(directory, plan: CubePlan, joint_names, q_after=None,
                        n_cycles: int = iso9283.POSE_CYCLES, condition: Condition = Condition(),
                        load_kg: float | None = None, **kw) -> list:
    """Write the pose test programmes into ``directory`` (e.g. ``cell.step_dir("08_validate")``).

    Writes the files of :func:`test_programs` and, in the Collect step's joint-plan format
    (:func:`calibkit.poses.write_plan_csv`, role = the ISO point label), ``*_plan.csv``, so the
    tooling that runs a Collect plan on the robot runs the ISO test too.

    Returns
    -------
    list of Path
    """
    from pathlib import Path

    from calibkit.poses import write_plan_csv

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    out = []
    for name, text in test_programs(plan, joint_names, q_after, n_cycles, condition, load_kg,
                                    **kw).items():
        p = d / name
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(p)
        out.append(p)
    seq = iso9283.pose_sequence(n_cycles)
    labels = [f"P{k + 1}" for k in seq[:, 1]]
    variants = [("nominal", plan.q_nominal)] + ([("calibrated", np.asarray(q_after, float))]
                                                if q_after is not None else [])
    for name, q5 in variants:
        out.append(write_plan_csv(d / f"pose_test_{name}_plan.csv", q5[seq[:, 1]], joint_names,
                                  labels, meta={"test": "ISO 9283 pose test (P1 P5 P4 P3 P2)",
                                                "cycles": n_cycles,
                                                "condition": condition.label}))
    return out


# ====================================================================== settling scenario
@dataclass(frozen=True)
class SettlingModel:
    """Parameters of the virtual-cell settling scenario (see the module docstring).

    Attributes
    ----------
    damping_ratio : float
        ζ of every joint's elastic mode (assumption).
    rate_hz : float
        Tracker sampling rate of the time series, Hz.
    before_s, after_s : float
        Recorded time before and after the motor reaches the target, s.
    """

    damping_ratio: float = 0.05
    rate_hz: float = 1000.0
    before_s: float = 0.3
    after_s: float = 1.0


def _trapezoid(D, v, a):
    """Switch times and accelerations of a trapezoidal profile of distance D (>0)."""
    if D > v * v / a:
        t1 = v / a
        T = D / v + t1
        return T, [(0.0, a), (t1, -a), (T - t1, -a), (T, a)]
    t1 = math.sqrt(D / a)
    return 2 * t1, [(0.0, a), (t1, -2 * a), (2 * t1, a)]


def _profile(t, D, switches):
    """Position along the profile at times t (piecewise quadratic from the switches)."""
    s = np.zeros_like(t)
    for tk, ak in switches:
        tau = np.clip(t - tk, 0.0, None)
        s += 0.5 * ak * tau ** 2
    return np.clip(s, 0.0, D)


def _step_response(tau, w, z):
    """Deflection response to a unit step of motor acceleration (input −1), at tau ≥ 0."""
    wd = w * math.sqrt(1 - z * z)
    tau = np.clip(tau, 0.0, None)
    env = np.exp(-z * w * tau)
    return -(1.0 - env * (np.cos(wd * tau) + z * w / wd * np.sin(wd * tau))) / w ** 2


def _joint_inertia(robot, q) -> np.ndarray:
    import pinocchio as pin

    m = robot.model
    qp = pin.neutral(m)
    idx_q = [m.joints[m.getJointId(nm)].idx_q for nm in robot.joint_names]
    idx_v = [m.joints[m.getJointId(nm)].idx_v for nm in robot.joint_names]
    qp[idx_q] = q
    M = pin.crba(m, m.createData(), qp)
    return np.diag(M)[idx_v]


def settling_record(vcell, q_from, q_to, speed_fraction: float = 1.0,
                    rated_speed: float = RATED_JOINT_SPEED, rated_accel: float = RATED_JOINT_ACCEL,
                    model: SettlingModel = SettlingModel()) -> dict:
    """A tracker time series of a joint move ending at ``q_to`` (virtual-cell scenario).

    The robot is moved to ``q_from`` (and measured there, as any pose), then to ``q_to`` at
    ``speed_fraction`` of the rated speed; the tracker samples the SMR from ``before_s`` before
    the motor reaches the target to ``after_s`` after. See the module docstring for the model.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    q_from, q_to : (n,) array_like
        Joint commands (readings), rad / m.
    speed_fraction : float
        Fraction of rated speed (acceleration scales with its square).
    rated_speed, rated_accel : float
        rad/s, rad/s².
    model : SettlingModel

    Returns
    -------
    dict
        ``t`` (M,) s from the start of the move, ``points`` (M, 3) SMR in the tracker frame, m
        (NaN on drop-outs), ``t_attained`` (s, the motor reaches the target — the controller's
        "in position"), ``natural_hz`` (n,) of the joints, ``peak_accel`` (n,) rad/s².
    """
    if not 0 < speed_fraction <= 1.5:
        raise CalibkitError(f"speed_fraction {speed_fraction!r} is not in (0, 1.5].",
                            where="settling_record", fix="Give a fraction of rated speed.")
    robot, tracker = vcell.robot, vcell.tracker
    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    vcell.measure_poses(q_from[None], unidirectional=False)
    dq = q_to - q_from
    D = float(np.max(np.abs(dq)))
    if D < 1e-9:
        raise CalibkitError("q_from and q_to are the same: no move to settle from.",
                            where="settling_record")
    v, a = rated_speed * speed_fraction, rated_accel * speed_fraction ** 2
    T_move, switches = _trapezoid(D, v, a)
    vcell.wait(T_move)
    q_static = robot.move_to(q_to)  # the settled truth (offsets, backlash, gravity)
    k = np.asarray(robot.stiffness, float)
    w = np.sqrt(k / np.maximum(_joint_inertia(robot, q_static), 1e-9))
    z = float(model.damping_ratio)
    t = np.arange(max(0.0, T_move - model.before_s), T_move + model.after_s, 1.0 / model.rate_hz)
    share = dq / D
    s = _profile(t, D, switches)
    u_dev = (s - D)[:, None] * share  # motor position minus its target, (M, n)
    e = np.zeros_like(u_dev)
    for tk, ak in switches:
        mask = t >= tk
        for j in range(len(w)):
            e[mask, j] += share[j] * ak * _step_response(t[mask] - tk, w[j], z)
    q_t = q_static + u_dev + e
    pts = np.full((len(t), 3), np.nan)
    for i, qi in enumerate(q_t):
        tool2base, origins = robot.true_frames(qi)
        m = tracker.measure(tool2base @ tracker.target2tool, origins, vcell.joint_names)
        pts[i] = m.position
    vcell.wait(model.after_s)
    return {"t": t, "points": pts, "t_attained": float(T_move), "natural_hz": w / (2 * np.pi),
            "peak_accel": np.abs(share) * a, "move_s": float(T_move)}


# ====================================================================== tests on the virtual cell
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


# ====================================================================== tables
def pose_test_table(test: PoseTest) -> pd.DataFrame:
    """AP / RP of P1..P5 of one pose test in the standard's layout, mm."""
    tab = iso9283.pose_characteristics_table([test.attained[:, k] for k in range(5)],
                                             test.commanded)
    tab.insert(0, "condition", test.condition.label)
    tab.insert(1, "model", {"before": "nominal", "after": "calibrated"}[test.which])
    return tab


def before_after_table(tests) -> pd.DataFrame:
    """One row per condition: AP, RP, AD, RD and the per-visit error, before and after, mm.

    Parameters
    ----------
    tests : iterable of (PoseTest before, PoseTest after)

    Returns
    -------
    pandas.DataFrame
        Index: condition label; columns ``load_kg``, ``speed_pct``, then for ``before`` and
        ``after``: ``AP_max``, ``RP_max``, ``AD``, ``RD``, ``error_mean``, ``error_rms`` (mm),
        and ``AP_ratio`` (after / before).
    """
    rows = []
    for b, a in tests:
        cb, ca = b.characteristics(), a.characteristics()
        row = {"condition": b.condition.label, "load_kg": b.load_kg,
               "speed_pct": 100 * b.condition.speed_fraction}
        for tag, c in (("before", cb), ("after", ca)):
            row.update({f"AP_max_{tag}": c["AP_p_max"] * 1e3, f"RP_max_{tag}": c["RP_l_max"] * 1e3,
                        f"AD_{tag}": c["AD_p"] * 1e3, f"RD_{tag}": c["RD_p"] * 1e3,
                        f"error_mean_{tag}": c["error_mean"] * 1e3,
                        f"error_rms_{tag}": c["error_rms"] * 1e3})
        row["AP_ratio"] = row["AP_max_after"] / row["AP_max_before"]
        rows.append(row)
    return pd.DataFrame(rows).set_index("condition")


def validation_gap(validation_rms_mm: float, train_rms_mm: float | None,
                   factor: float = 2.0, nominal_rms_mm: float | None = None) -> dict:
    """Flag a calibration whose validation error is far above its fitting residual.

    A model that fits its own poses much better than new ones has over-fitted (too many
    parameters for the data), or the cell has changed since (a collision, a re-mounted tool,
    another load, another session). The expected ratio for a well-posed fit is
    √((1 + p/3N) / (1 − p/3N)), about 1.2 for 30 parameters on 50 poses. With
    ``nominal_rms_mm``, a calibration that does not beat the nominal model by 20 % on the
    validation poses is flagged too.

    Parameters
    ----------
    validation_rms_mm : float
        RMS position error on the validation poses, mm.
    train_rms_mm : float or None
        RMS residual of the fit, mm.
    factor : float
        Ratio above which the calibration is flagged.
    nominal_rms_mm : float, optional
        The nominal model's RMS on the same validation poses, mm.

    Returns
    -------
    dict
        ``ratio``, ``flagged`` (bool), ``message``.
    """
    if train_rms_mm is None or not train_rms_mm > 0:
        return {"ratio": None, "flagged": False,
                "message": "no fitting residual known: the gap cannot be checked"}
    r = float(validation_rms_mm / train_rms_mm)
    flagged = r > factor
    msg = (f"validation RMS {validation_rms_mm:.3f} mm is {r:.1f}× the fitting residual "
           f"{train_rms_mm:.3f} mm")
    msg += (f" — above {factor:g}×: over-fitting, or the cell changed since the identification"
            if flagged else f" (≤ {factor:g}×: consistent)")
    if nominal_rms_mm is not None and validation_rms_mm > 0.8 * nominal_rms_mm:
        flagged = True
        msg += (f"; and it is not 20 % better than the nominal model's {nominal_rms_mm:.3f} mm "
                "on the same poses")
    return {"ratio": r, "flagged": bool(flagged), "message": msg}


def load_shift(test_a: PoseTest, test_b: PoseTest) -> np.ndarray:
    """How far the barycentre of each pose moved between two pose tests (e.g. 100 % and 10 %
    load), (5,) m."""
    a = np.nanmean(test_a.attained, axis=0)
    b = np.nanmean(test_b.attained, axis=0)
    return np.linalg.norm(a - b, axis=1)


# ====================================================================== the step's result
NOTES = [
    "Before and after are measured in the same tracker registration (the identification's "
    "instrument frame), so their difference is the model alone; the test poses were not used "
    "to fit the model.",
    "Speed: the virtual cell's static pose does not depend on speed (no servo lag, friction or "
    "dynamics-dependent pose error), so AP and RP at 100/50/10 % speed differ by noise only. "
    "Speed changes the transient, shown by the stabilisation time and overshoot of the "
    "settling scenario (joint elasticity, damping ratio 0.05 assumed).",
    "Paths are quasi-static on the virtual cell (dense poses, no trajectory generator): AT and "
    "RT are geometric and compliance errors along the path; corner deviations (CR, CO) and "
    "path velocity (AV, RV, FV) need a real controller and are not measured here.",
    "The pose test approaches each pose unidirectionally in joint space, like the calibration "
    "poses; vAP (approach from three directions) and the paths show the backlash the "
    "calibration cannot remove.",
]


def instrument_sigma(cell, plan: CubePlan, instrument2base) -> float:
    """The tracker's stated σ per axis at the cube centre, m: MPE / (2√3) with the cell's
    ``instruments.tracker`` MPE (the error model of :mod:`calibkit.sim.tracker`)."""
    inst = (cell.instruments or {}).get("tracker", {})
    r = float(np.linalg.norm(plan.cube.centre - np.asarray(instrument2base, float)[:3, 3]))
    mpe = (float(inst.get("mpe_um", 15.0)) + float(inst.get("mpe_um_per_m", 6.0)) * r) * 1e-6
    return mpe / (2.0 * np.sqrt(3.0))


@dataclass
class ValidationRun:
    """Everything the validation step measured, and its result for the cell folder.

    Fill the optional parts as they are measured; :meth:`write` records what is there.
    """

    source: IdentificationSource
    plan: CubePlan
    rated_load_kg: float
    pose_tests: list = field(default_factory=list)  # [(before, after)], reference first
    vap: dict | None = None  # {"before": {...}, "after": {...}} from multidirectional_test
    settling: dict | None = None  # condition label -> settling_test
    paths: dict | None = None  # name -> {"before": PathTest, "after": PathTest}
    drift: dict | None = None  # {"before": ..., "after": ...} from drift_test
    real_data: dict | None = None  # ipa_iso_cubes
    gap_factor: float = 2.0
    notes: list = field(default_factory=lambda: list(NOTES))
    instrument_sigma_m: float | None = None  # tracker σ per axis at the cube (instrument_sigma)

    @property
    def reference(self):
        """The (before, after) pose tests at the first condition (100 % load, 100 % speed)."""
        if not self.pose_tests:
            raise CalibkitError("No pose test has been run.", where="ValidationRun",
                                fix="Run VirtualValidation.pose_test first.")
        return self.pose_tests[0]

    def table(self) -> pd.DataFrame:
        """:func:`before_after_table` of the pose tests."""
        return before_after_table(self.pose_tests)

    def gap(self) -> dict:
        """:func:`validation_gap` of the calibrated per-visit RMS at the reference condition."""
        before, after = (t.characteristics() for t in self.reference)
        return validation_gap(after["error_rms"] * 1e3, self.source.train_rms_mm,
                              self.gap_factor, before["error_rms"] * 1e3)

    def summary(self, tolerances: dict) -> dict:
        """Headline numbers (mm) and verdicts against the cell's tolerances."""
        b, a = (t.characteristics() for t in self.reference)
        goal = float(tolerances.get("accuracy_goal_mm", 0.2))
        rgoal = float(tolerances.get("repeatability_goal_mm", 0.05))
        gap = self.gap()
        meets_acc = bool(a["error_mean"] * 1e3 <= goal)
        meets_rep = bool(a["RP_l_max"] * 1e3 <= rgoal)
        return {
            "verdict": "pass" if meets_acc and meets_rep else "fail",
            "ap_after_mm": a["AP_p_max"] * 1e3, "ap_before_mm": b["AP_p_max"] * 1e3,
            "rp_after_mm": a["RP_l_max"] * 1e3, "rp_before_mm": b["RP_l_max"] * 1e3,
            "mean_error_after_mm": a["error_mean"] * 1e3,
            "mean_error_before_mm": b["error_mean"] * 1e3,
            "accuracy_goal_mm": goal, "meets_accuracy_goal": meets_acc,
            "repeatability_goal_mm": rgoal, "meets_repeatability_goal": meets_rep,
            "identification_validation_rms_mm": self.source.validation_rms_mm,
            "identification_train_rms_mm": self.source.train_rms_mm,
            "gap_ratio": gap["ratio"], "gap_flagged": gap["flagged"],
            "cube_side_mm": self.plan.cube.side * 1e3, "n_cycles": int(a["poses"]["P1"]["n"]),
        }

    def data(self) -> dict:
        """Every characteristic with units and conditions (JSON-ready)."""
        def mm(x):
            return None if x is None else float(x) * 1e3

        conds = []
        for pair in self.pose_tests:
            for t in pair:
                c = t.characteristics()
                conds.append({
                    "condition": t.condition.label, "load_kg": t.load_kg,
                    "load_pct": 100 * t.condition.load_fraction,
                    "speed_pct": 100 * t.condition.speed_fraction,
                    "model": {"before": "nominal", "after": "calibrated"}[t.which],
                    "poses": {k: {"AP_p_mm": mm(p["AP_p"]), "AP_x_mm": mm(p["AP_x"]),
                                  "AP_y_mm": mm(p["AP_y"]), "AP_z_mm": mm(p["AP_z"]),
                                  "RP_l_mm": mm(p["RP_l"]), "n": p["n"]}
                              for k, p in c["poses"].items()},
                    "AD_P2_P4_mm": mm(c["AD_p"]), "RD_P2_P4_mm": mm(c["RD_p"]),
                    "AP_max_mm": mm(c["AP_p_max"]), "RP_max_mm": mm(c["RP_l_max"]),
                    "error_mean_mm": mm(c["error_mean"]), "error_rms_mm": mm(c["error_rms"]),
                    "error_max_mm": mm(c["error_max"]), "dropouts": c["n_dropouts"]})
        notes = list(self.notes)
        if self.instrument_sigma_m is not None:
            s = self.instrument_sigma_m
            notes.append(f"The tracker's stated noise, σ ≈ {s * 1e3:.4f} mm per axis at the cube, "
                         f"alone gives RP_l ≈ {3.62 * s * 1e3:.3f} mm (3.62 σ): the measured RP "
                         "is the robot's repeatability combined with the instrument's, an upper "
                         "bound of the robot's own.")
        out = {"identification": self.source.summary(), "cube": self.plan.summary(),
               "rated_load_kg": self.rated_load_kg, "pose_tests": conds, "gap": self.gap(),
               "notes": notes, "instrument_sigma_mm": mm(self.instrument_sigma_m)}
        if len(self.pose_tests) > 1:
            low = [p for p in self.pose_tests[1:]
                   if p[0].condition.load_fraction != self.reference[0].condition.load_fraction
                   and p[0].condition.speed_fraction == self.reference[0].condition.speed_fraction]
            if low:
                out["load_shift_mm"] = {
                    "between": [self.reference[0].condition.label, low[0][0].condition.label],
                    "before": (load_shift(self.reference[0], low[0][0]) * 1e3).tolist(),
                    "after": (load_shift(self.reference[1], low[0][1]) * 1e3).tolist()}
        if self.vap:
            out["vAP_mm"] = {w: {k: mm(v["vAP_p"]) for k, v in d.items()}
                             for w, d in self.vap.items()}
        if self.settling:
            out["settling"] = {lab: {"stabilization_time_s": s["stabilization_time_s"],
                                     "overshoot_mm": mm(s["overshoot_m"]),
                                     "peak_after_mm": mm(s["peak_after_m"]),
                                     "band_mm": mm(s["band_m"]),
                                     "cycles": int(len(s["per_cycle"]))}
                               for lab, s in self.settling.items()}
        if self.paths:
            out["paths"] = {name: {w: {k: (mm(v) if k in ("AT_p", "RT_l", "length_m") else v)
                                       for k, v in pt.characteristics().items()}
                                   for w, pt in d.items()} for name, d in self.paths.items()}
        if self.drift:
            out["drift"] = {w: {"dAP_mm": mm(d["dAP_p"]), "dRP_mm": mm(d["dRP_l"]),
                                "t_h": (np.asarray(d["t_s"]) / 3600).tolist(),
                                "AP_mm": (np.asarray(d["AP_p"]) * 1e3).tolist(),
                                "RP_mm": (np.asarray(d["RP_l"]) * 1e3).tolist()}
                            for w, d in self.drift.items()}
        if self.real_data:
            rd = self.real_data
            cubes = rd["cubes"]
            out["real_data"] = {
                "source": rd.get("source"), "calibration": rd.get("calibration"),
                "n_rows": rd["n_rows"], "n_cubes": rd["n_cubes"],
                "n_runs": rd["n_runs"], "registration_rms_mm": rd["registration_rms_mm"],
                "cubes": cubes.reset_index().to_dict(orient="records"),
                "centres": rd["centres"].to_dict(orient="records"), "cannot": rd["cannot"]}
        return out

    def arrays(self) -> dict:
        """Attained positions of the pose tests, (conditions, 2, cycles, 5, 3) m, and commands."""
        att = np.array([[t.attained for t in pair] for pair in self.pose_tests])
        return {"attained_m": att, "commanded_m": self.reference[0].commanded,
                "q_before": self.reference[0].q, "q_after": self.reference[1].q}

    def write(self, cell, parameters: dict | None = None):
        """Write ``steps/08_validate/result.json`` (upstream: the 04_identify validated, and
        05_tcp_frames if present), whatever the verdict: a failing validation is recorded
        (``summary["verdict"] == "fail"``, with its numbers), not withheld.

        Raises
        ------
        CellError
            The calibration under test is not the cell's 04_identify (a stand-alone
            :func:`quick_identification` is not a result of this cell).
        """
        from calibkit.cell import notebook_for

        if self.source.origin != "04_identify":
            raise CellError(f"08_validate validates the cell's 04_identify calibration; this run "
                            f"validated a {self.source.origin!r} one.", where=str(cell.path),
                            fix=f"run {notebook_for('04_identify')}, then validate "
                                "calibration_from_cell(cell).")
        ups = {"04_identify": cell.require("04_identify", for_step="08_validate")}
        if cell.has_result("05_tcp_frames"):
            ups["05_tcp_frames"] = cell.read_result("05_tcp_frames")
        return cell.write_result("08_validate", self.summary(cell.tolerances), data=self.data(),
                                 arrays=self.arrays(), upstream=ups,
                                 parameters=parameters or {})


# ====================================================================== real data: IPA ISO cubes
def register_pose(tool2base, points, rotations=None, iterations: int = 30,
                  min_spread: float = 1e-4) -> dict:
    """Register an instrument to the robot base from tool poses and measured target poses.

    Solves ``tool2base_i · target2tool = instrument2base · target2instrument_i`` (the AX = YB
    problem) in closed-form steps: with orientations (6-DoF probe), the rotations by
    alternating chordal means, then both translations by one linear least-squares solve; with
    positions only, alternating Kabsch (instrument frame) and linear least squares (target
    offset) — which needs varied tool orientations to fix the offset. With orientations, a
    direction of the target offset that the tool orientations leave undetermined (a probe that
    always faces the tracker: its offset along the tool z axis and the instrument position
    trade off exactly) is set to zero (truncated SVD, singular values² / N below
    ``min_spread``, about 0.6° RMS of orientation change): it changes no residual, but keeps
    registrations on different subsets in the same frame; it is reported.

    Parameters
    ----------
    tool2base : (N, 4, 4) array_like
        Tool poses from the robot model (nominal or calibrated).
    points : (N, 3) array_like
        Measured target positions in the instrument frame, m.
    rotations : (N, 3, 3) array_like, optional
        Measured target orientations (target2instrument).

    Returns
    -------
    dict
        ``instrument2base`` (4, 4), ``target2tool`` (4, 4) (rotation identity without
        orientations), ``rms_mm`` (position residual), ``rot_rms_deg`` (or None),
        ``undetermined`` (k, 3) tool-frame directions of the offset set to zero.
    """
    from scipy.spatial.transform import Rotation

    T = np.asarray(tool2base, float).reshape(-1, 4, 4)
    p = np.asarray(points, float).reshape(-1, 3)
    ok = np.isfinite(p).all(axis=1) & np.isfinite(T).all(axis=(1, 2))
    if rotations is not None:
        Rm = np.asarray(rotations, float).reshape(-1, 3, 3)
        ok &= np.isfinite(Rm).all(axis=(1, 2))
        Rm = Rm[ok]
    T, p = T[ok], p[ok]
    if len(T) < 4:
        raise DataError(f"Registration needs at least 4 poses, got {len(T)}.",
                        where="register_pose", fix="Measure more poses.")
    Rf, pf = T[:, :3, :3], T[:, :3, 3]

    def kabsch(a, b):  # R, t minimising |R a + t - b|
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        R = Rotation.align_vectors(b - cb, a - ca)[0].as_matrix()
        return R, cb - R @ ca

    def chordal_mean(Rs):  # the rotation nearest the mean matrix (chordal L2 mean)
        U, _, Vt = np.linalg.svd(Rs.sum(axis=0))
        return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt

    RY, tY = kabsch(p, pf)
    RX = np.eye(3)
    undetermined = np.zeros((0, 3))
    if rotations is not None:
        RmT = np.swapaxes(Rm, 1, 2)
        for _ in range(iterations):
            RX = chordal_mean(np.swapaxes(Rf, 1, 2) @ RY @ Rm)
            RY_new = chordal_mean(Rf @ RX @ RmT)
            done = np.abs(RY_new - RY).max() < 1e-13
            RY = RY_new
            if done:
                break
        # R_f t_X − t_Y = R_Y p_m − p_f; t_Y eliminated (it is the mean), then t_X by a
        # truncated SVD: directions the tool orientations leave undetermined get t_X = 0
        b = p @ RY.T - pf
        Rc = Rf - Rf.mean(axis=0)
        A = Rc.reshape(-1, 3)
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        keep = s ** 2 / len(T) > min_spread
        tX = Vt[keep].T @ ((U[:, keep].T @ (b - b.mean(axis=0)).reshape(-1)) / s[keep])
        tY = (np.einsum("nij,j->ni", Rf, tX) - b).mean(axis=0)
        undetermined = Vt[~keep]
    else:
        tX = np.zeros(3)
        for _ in range(iterations):
            RY, tY = kabsch(p, np.einsum("nij,j->ni", Rf, tX) + pf)
            A = Rf.reshape(-1, 3)
            tX = np.linalg.lstsq(A, (p @ RY.T + tY - pf).reshape(-1), rcond=None)[0]
    Y, X = np.eye(4), np.eye(4)
    Y[:3, :3], Y[:3, 3] = RY, tY
    X[:3, :3], X[:3, 3] = RX, tX
    e = np.einsum("nij,j->ni", Rf, tX) + pf - (p @ RY.T + tY)
    out = {"instrument2base": Y, "target2tool": X,
           "rms_mm": float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))) * 1e3), "rot_rms_deg": None,
           "undetermined": undetermined}
    if rotations is not None:
        er = Rotation.from_matrix(Rf @ RX @ np.swapaxes(RY @ Rm, 1, 2)).magnitude()
        out["rot_rms_deg"] = float(np.degrees(np.sqrt(np.mean(er ** 2))))
    return out


def _find_cubes(positions, tol=1e-3):
    """Blocks of 9 consecutive rows: a centre then 8 corners at ±h on every axis."""
    blocks, k, n = [], 0, len(positions)
    while k + 9 <= n:
        c = positions[k]
        d = positions[k + 1:k + 9] - c
        h = np.abs(d).mean()
        signs = np.sign(d)
        if (h > 5e-3 and np.all(np.abs(np.abs(d) - h) < tol)
                and len({tuple(s) for s in signs.astype(int)}) == 8):
            blocks.append((k, float(h)))
            k += 9
        else:
            k += 1
    return blocks


def _tool_poses(model, q, calibrated=None) -> np.ndarray:
    """Tool poses of joint readings: nominal FK, or the calibration's FK with its compliance."""
    if calibrated is None:
        return model.fk(q)
    from calibkit.identify import gravity_torques

    qe = np.atleast_2d(q)
    if calibrated.compliance is not None:
        qe = qe + calibrated.compliance * gravity_torques(calibrated.nominal, qe,
                                                          calibrated.payload_kg,
                                                          calibrated.payload_com)
    return calibrated.model.fk(qe)


def ipa_iso_cubes(raw: pd.DataFrame, ms, model, calibrated=None, min_repeats: int = 3) -> dict:
    """ISO-style pose characteristics of the IPA UR10 "ISO cubes" series (real data).

    The series holds blocks of 9 poses — a cube's centre, then its 8 corners — for cubes of
    100/250/400 mm at many places and orientations; some cubes are measured in several runs
    and nested cubes share their centre. The tracker is registered to the robot base by a
    full-pose registration (:func:`register_pose`: tracker frame and T-Mac probe on the flange,
    from the measured positions *and* orientations) on **the other cubes** (leave one cube out),
    so a cube's own poses never enter its registration. The command pose of each row is the
    model's forward kinematics of its joint readings with the registered probe (the readings
    stand for the commands: at standstill they agree to encoder counts).

    Parameters
    ----------
    raw : pandas.DataFrame
        From :func:`calibkit.io.read_ipa` (its ``Goal x/y/z`` and ``Goal roll/pitch/yaw``
        columns find the cubes).
    ms : MeasurementSet
        From :func:`calibkit.io.read_ipa` (with orientations).
    model : KinematicModel
        The nominal UR10 model.
    calibrated : IdentificationResult, optional
        A calibration of this robot on other data (e.g. series C); adds the "after" columns:
        the same leave-one-cube-out registration with the calibrated kinematics. "After" is
        then the calibrated model's prediction error on the cube poses — what an exact
        compensation would leave — since these data were commanded with the nominal model.
    min_repeats : int
        Runs needed before RP is computed (the standard uses 30 cycles).

    Returns
    -------
    dict
        ``cubes`` (DataFrame, one row per cube: centre mm (controller frame, as commanded),
        side mm, runs, ``AP_max_mm`` / ``AP_mean_mm`` over its 9 poses, ``APabc_max_deg``,
        ``AD_max_mm`` over the 4 body diagonals, ``RP_max_mm`` (with ``min_repeats`` runs);
        with ``calibrated`` the same ``*_after``), ``centres`` (RP at the cube centres visited
        ``min_repeats``+ times), ``registration_rms_mm``, ``cannot`` (what the data cannot
        give), ``n_rows``, ``n_cubes``, ``n_runs``.
    """
    from scipy.spatial.transform import Rotation

    if ms.rotations is None:
        raise DataError("The IPA cube analysis needs the T-Mac orientations.", where=ms.source,
                        fix="Read the file with calibkit.io.read_ipa.")
    goals = raw[["Goal x", "Goal y", "Goal z"]].to_numpy(float)
    ori = raw[["Goal roll", "Goal pitch", "Goal yaw"]].to_numpy(float)
    blocks = _find_cubes(goals)
    if not blocks:
        raise DataError("No ISO cube (a centre then 8 corners) found in the data.",
                        where=ms.source, fix="This analysis is for measurements_iso_cubes_*.csv.")
    keys, runs, cube_of_row = {}, [], np.full(len(raw), -1)
    for k, h in blocks:  # a cube = same centre (0.1 mm), size (0.1 mm) and orientation (0.01)
        R = Rotation.from_euler("xyz", ori[k]).as_matrix()
        key = next((kk for kk, (c0, h0, R0) in keys.items()
                    if np.linalg.norm(goals[k] - c0) < 1e-4 and abs(h - h0) < 1e-4
                    and np.linalg.norm(R - R0) < 0.02), None)
        if key is None:
            key = len(keys)
            keys[key] = (goals[k], h, R)
        cube_of_row[k:k + 9] = key
        runs.append((key, k))
    rows = {key: {"cube": key, "centre_x_mm": c0[0] * 1e3, "centre_y_mm": c0[1] * 1e3,
                  "centre_z_mm": c0[2] * 1e3, "side_mm": 2 * h0 * 1e3,
                  "runs": sum(1 for kk, _ in runs if kk == key)}
            for key, (c0, h0, _) in keys.items()}
    variants = [("", None)] + ([("_after", calibrated)] if calibrated is not None else [])
    reg_rms, centre_groups = {}, {}
    for suffix, cal in variants:
        T_all = _tool_poses(model, ms.q, cal)
        rms = []
        for key in keys:
            train = cube_of_row != key
            reg = register_pose(T_all[train], ms.points[train, 0], ms.rotations[train])
            rms.append(reg["rms_mm"])
            Y, X = reg["instrument2base"], reg["target2tool"]
            starts = [k for kk, k in runs if kk == key]
            idx = np.array([np.arange(k, k + 9) for k in starts])  # (runs, 9)
            cmd = T_all[idx] @ X  # (runs, 9, 4, 4) command probe poses
            att = np.tile(np.eye(4), idx.shape + (1, 1))
            att[..., :3, :3] = Y[:3, :3] @ ms.rotations[idx]
            att[..., :3, 3] = ms.points[idx, 0] @ Y[:3, :3].T + Y[:3, 3]
            ap, apr = [], []
            for j in range(9):
                C = cmd[0, j].copy()
                C[:3, 3] = cmd[:, j, :3, 3].mean(axis=0)
                a = iso9283.pose_accuracy_ap(att[:, j], C)
                ap.append(a["AP_p"])
                apr.append(max(abs(a["AP_a"]), abs(a["AP_b"]), abs(a["AP_c"])))
            signs = np.sign(goals[idx[0, 1:]] - goals[idx[0, 0]])
            ad = []
            for i in range(8):  # the 4 body diagonals: corner i and its opposite
                jopp = int(np.flatnonzero((signs == -signs[i]).all(axis=1))[0])
                if jopp > i:
                    ad.append(iso9283.distance_accuracy_ad(
                        att[:, i + 1], att[:, jopp + 1], cmd[:, i + 1].mean(axis=0),
                        cmd[:, jopp + 1].mean(axis=0))["AD_p"])
            r = rows[key]
            r[f"AP_max_mm{suffix}"] = max(ap) * 1e3
            r[f"AP_mean_mm{suffix}"] = float(np.mean(ap)) * 1e3
            r[f"APabc_max_deg{suffix}"] = float(np.degrees(max(apr)))
            r[f"AD_max_mm{suffix}"] = float(np.max(np.abs(ad))) * 1e3
            r[f"RP_max_mm{suffix}"] = (max(iso9283.pose_repeatability_rp(att[:, j, :3, 3])["RP_l"]
                                           for j in range(9)) * 1e3
                                       if len(starts) >= min_repeats else np.nan)
            if suffix == "":
                cid = tuple(np.round(keys[key][0], 3))
                centre_groups.setdefault(cid, []).extend(att[:, 0, :3, 3])
        reg_rms[suffix or "_before"] = float(np.mean(rms))
    cubes = pd.DataFrame(list(rows.values())).set_index("cube")
    cent = []
    for cid, pts in centre_groups.items():
        if len(pts) >= min_repeats:
            rp = iso9283.pose_repeatability_rp(np.array(pts))
            cent.append({"centre_x_mm": cid[0] * 1e3, "centre_y_mm": cid[1] * 1e3,
                         "centre_z_mm": cid[2] * 1e3, "visits": len(pts),
                         "RP_l_mm": rp["RP_l"] * 1e3, "l_mean_mm": rp["l_mean"] * 1e3})
    n_rep = int((cubes["runs"] >= min_repeats).sum())
    cannot = [
        f"RP in the standard's sense: each pose is measured once per run and {n_rep} cube(s) "
        f"have {min_repeats}+ runs (the standard asks 30 cycles); the cube centres shared by "
        "nested cubes give an RP-like figure from a few visits approached from different corners",
        "the P1..P5 layout on the C1–C2–C7–C8 plane: these cubes are measured at their centre "
        "and 8 corners",
        "vAP (no controlled approach directions); stabilisation time and overshoot (no time "
        "series: the Timestamp column is unusable); drift (no time base, two temperatures)",
        "load and speed conditions (one unknown load and speed) and every path characteristic "
        "(static poses only)",
        "a base frame independent of the robot: the registration is a best fit to the other "
        "cubes, so a constant part of the model error is absorbed by it (AP is a lower bound)",
    ]
    return {"cubes": cubes, "centres": pd.DataFrame(cent), "cannot": cannot,
            "registration_rms_mm": reg_rms, "n_rows": int(len(raw)), "n_cubes": int(len(keys)),
            "n_runs": int(len(runs))}


# ====================================================================== figures
def cube_scene(model, plan: CubePlan, q=None, instrument2base=None, attained=None,
               commanded=None, magnify: float = 100.0, title: str = "ISO 9283 test cube"):
    """Meshcat scene: the robot at P1, the cube edges, the measuring plane's P1..P5, and
    optionally the attained clusters as magnified error vectors.

    Parameters
    ----------
    attained : (n_cycles, 5, 3) array, optional
    commanded : (5, 3) array, optional
    """
    from calibkit import viz

    scene = viz.robot_scene(model, plan.q_nominal[0] if q is None else q, title=title)
    C = plan.cube.corners
    names = list(iso9283.CORNERS)
    a, b = [], []
    for i, j in [(i, j) for i in range(8) for j in range(i + 1, 8)]:
        if np.abs(np.array(iso9283.CORNERS[names[i]]) - iso9283.CORNERS[names[j]]).sum() == 2:
            a.append(C[i])
            b.append(C[j])
    P = plan.cube.plane
    for i in range(4):
        a.append(P[i])
        b.append(P[(i + 1) % 4])
    viz.add_error_vectors(scene, "cube", np.array(a), np.array(b), magnify=1.0, vmax=1e9,
                          show_points=False)
    scene.legend = [s for s in scene.legend if not s.startswith("cube:")]
    viz.add_points(scene, "cube/corners", C, color="grey", size=0.02)
    viz.add_points(scene, "cube/P", plan.cube.points, color="blue", size=0.03)
    if instrument2base is not None:
        viz.add_frame(scene, "instrument", instrument2base, scale=0.2)
    if attained is not None and commanded is not None:
        att = np.asarray(attained, float).reshape(-1, 3)
        cmd = np.repeat(np.asarray(commanded, float)[None], len(attained), axis=0).reshape(-1, 3)
        ok = np.isfinite(att).all(axis=1)
        viz.add_error_vectors(scene, "errors", cmd[ok], att[ok], magnify=magnify)
    return scene


def plot_clusters(tests, cube: iso9283.TestCube | None = None):
    """Attained-pose clusters of P1..P5 around their command point: one row per model (own
    scale), one panel per pose.

    Parameters
    ----------
    tests : sequence of PoseTest
        E.g. (before, after) of one condition.
    cube : iso9283.TestCube, optional
        Project on the measuring plane (u along C1→C2, v in the plane); default base x and z.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    if cube is not None:
        P = cube.plane
        u = (P[1] - P[0]) / np.linalg.norm(P[1] - P[0])
        w = np.cross(cube.normal, u)
        labels = ("along C1→C2", "in plane, ⊥")
    else:
        u, w = np.eye(3)[0], np.eye(3)[2]
        labels = ("x", "z")
    fig = Figure(figsize=(12, 2.6 * len(tests)), dpi=110)
    axes = np.atleast_2d(fig.subplots(len(tests), 5))
    colours = {"before": "#d62728", "after": "#1f77b4"}
    for row, t in zip(axes, tests):
        name = {"before": "nominal", "after": "calibrated"}.get(t.which, t.which)
        for k, ax in enumerate(row):
            d = (t.attained[:, k] - t.commanded[k]) * 1e3
            x, y = d @ u, d @ w
            ax.scatter(x, y, s=8, alpha=0.6, color=colours.get(t.which, "k"))
            ax.plot(np.nanmean(x), np.nanmean(y), "kx", markersize=8)
            ax.plot(0, 0, "k+", markersize=10)
            ax.set_title(f"P{k + 1}, {name}", fontsize=8)
            ax.set_xlabel(f"{labels[0]} [mm]", fontsize=7)
            ax.set_aspect("equal", adjustable="datalim")
            ax.tick_params(labelsize=6)
        row[0].set_ylabel(f"{labels[1]} [mm]", fontsize=7)
    fig.suptitle("Attained minus command position on the measuring plane (+: command, "
                 "x: barycentre)", fontsize=9)
    fig.tight_layout()
    return fig


def plot_before_after(table: pd.DataFrame):
    """Bar chart of AP_max and RP_max before and after for each condition (mm)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.4), dpi=110)
    ax1, ax2 = fig.subplots(1, 2)
    x = np.arange(len(table))
    for ax, key, title in ((ax1, "AP_max", "Pose accuracy AP (max over P1..P5)"),
                           (ax2, "RP_max", "Pose repeatability RP (max over P1..P5)")):
        ax.bar(x - 0.2, table[f"{key}_before"], 0.4, color="#d62728", label="nominal")
        ax.bar(x + 0.2, table[f"{key}_after"], 0.4, color="#1f77b4", label="calibrated")
        ax.set_xticks(x, [s.replace(", ", "\n") for s in table.index], fontsize=7)
        ax.set_ylabel("mm")
        ax.set_title(title, fontsize=9)
    ax1.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_settling(settling: dict):
    """Distance from the attained pose vs time after the move, one curve per speed.

    Parameters
    ----------
    settling : dict
        Condition label → result of :meth:`VirtualValidation.settling_test`.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 3.2), dpi=110)
    ax = fig.subplots()
    band = None
    for label, s in settling.items():
        rec = s["records"][0]
        p = rec["points"]
        final = np.nanmean(p[-max(3, len(p) // 10):], axis=0)
        d = np.linalg.norm(p - final, axis=1) * 1e3
        ax.plot(rec["t"] - rec["t_attained"], d, lw=0.8,
                label=f"{label}: t_s {s['stabilization_time_s']:.3f} s, "
                      f"OV {s['overshoot_m'] * 1e3:.3f} mm")
        band = s["band_m"]
    if band is not None:
        ax.axhline(band * 1e3, color="k", ls="--", lw=0.8, label="limit band")
    ax.set_xlabel("time after the in-position instant [s]")
    ax.set_ylabel("distance from attained pose [mm]")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title("Pose stabilisation (virtual-cell settling scenario)", fontsize=9)
    fig.tight_layout()
    return fig


def plot_drift(drifts: dict):
    """AP_p and RP_l at P1 vs time from cold (one curve per model)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 3.0), dpi=110)
    ax1, ax2 = fig.subplots(1, 2)
    for label, d in drifts.items():
        ax1.plot(np.asarray(d["t_s"]) / 3600, np.asarray(d["AP_p"]) * 1e3, ".-", label=label)
        ax2.plot(np.asarray(d["t_s"]) / 3600, np.asarray(d["RP_l"]) * 1e3, ".-", label=label)
    ax1.set_title("AP_p at P1", fontsize=9)
    ax2.set_title("RP_l at P1", fontsize=9)
    for ax in (ax1, ax2):
        ax.set_xlabel("time from cold [h]")
        ax.set_ylabel("mm")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    return fig


def save_figures(cell, run: ValidationRun, model) -> dict:
    """Write the step's figures into ``steps/08_validate`` (PNG, for the report).

    Returns
    -------
    dict
        Figure name → path: ``cube.png``, ``clusters.png``, ``before_after.png`` and, when
        measured, ``settling.png`` and ``drift.png``.
    """
    d = cell.step_dir("08_validate")
    b, a = run.reference
    out = {}
    scene = cube_scene(model, run.plan, attained=a.attained, commanded=a.commanded,
                       magnify=1000.0)
    out["cube.png"] = scene.save_png(d / "cube.png")
    figs = {"clusters.png": plot_clusters(run.reference, run.plan.cube),
            "before_after.png": plot_before_after(run.table())}
    if run.settling:
        figs["settling.png"] = plot_settling(run.settling)
    if run.drift:
        figs["drift.png"] = plot_drift({{"before": "nominal", "after": "calibrated"}[w]: dd
                                        for w, dd in run.drift.items()})
    for name, fig in figs.items():
        fig.savefig(d / name)
        out[name] = d / name
    return out
