"""Training scenarios: named, deliberate faults of a virtual cell, for a calibration course.

A trainer creates a virtual cell with a scenario (:func:`apply_scenario`, recorded in
``cell.yaml`` as ``virtual: {seed: 7, scenario: motor_swap_j3}``); the trainee runs the
notebooks as usual and must find the fault with the step that is meant to catch it
(:attr:`Scenario.step`). ``docs/training.md`` has the trainer's notes.

A scenario changes one of two things, never the analysis code:

- the **truth** of the virtual cell (:attr:`Scenario.apply`, called on the
  :class:`~calibkit.sim.VirtualCell` when a notebook opens it — :func:`open_virtual_cell`): a
  joint zero shifted, the warm-up program not run, the tracker tripod bumped mid-session;
- what the engineer **declares or plans** (:attr:`Scenario.parameters`, notebook parameter
  overrides per step — :func:`notebook_parameters`): the TCP typed from the drawing, the payload
  declared in the controller, the hand-eye views.

The analysis functions never read the scenario: the faults must be found from the data.

Scenarios
---------
``motor_swap_j3``
    Joint 3 (elbow) re-mastered wrongly after a motor swap: its encoder zero is 0.2° off.
``cold_robot``
    The warm-up program was not run: the robot is measured at its thermal state of t = 0.
``bad_tcp``
    The TCP declared from the tool drawing is off by (3, −2, 3) mm from the real one.
``wrong_payload``
    The payload declared in the controller (3 kg) is not the one mounted (the 8.1 kg demo tool).
``handeye_no_rotation``
    Hand-eye views taken by turning the last joint only: rotations about one axis.
``tracker_bumped``
    Someone knocks the tracker tripod 1 min into the measurement session: it moves 1 mm.
``wrong_zero``
    One joint's encoder zero is off (the joint and the angle are the fault's size).
``loose_target``
    The SMR nest is loose: the target slips ~1 mm on the tool mid-session.
``validation_leak``
    The fitting export also holds hold-out poses: the validation measures the fit.
``collision``
    After the calibration, a collision shifts the shoulder by ~0.05°: 08 validate fails.

Sizes
-----
A training course (:mod:`calibkit.workflow.course`) draws a size per trainee (:attr:`Scenario.draw`:
the wrong zero's joint and angle, the declared TCP's error, the declared payload's error, the
tracker's displacement) and seals the faults in the trainee's cell (``virtual: {sealed: …}``);
:func:`faults_of` returns them with their sizes, :func:`apply_to_vcell` applies them to the
virtual robot and :func:`sealed_declarations` gives the wrong declarations as the cell's own
(``Cell.declared_tool``), so nothing the trainee sees names a scenario. ``calibkit new
--scenario NAME`` keeps the fixed sizes above and records the name in clear.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from calibkit.core.errors import CellError, DataError

__all__ = ["Scenario", "SCENARIOS", "apply_scenario", "scenario_of", "open_virtual_cell",
           "apply_to_vcell", "notebook_parameters", "single_axis_views", "bump_tracker",
           "faults_of", "draw_params", "sealed_declarations", "apply_later"]


@dataclass(frozen=True)
class Scenario:
    """A deliberate fault of a virtual cell.

    Attributes
    ----------
    name : str
    description : str
        What is wrong (for the trainer).
    step : str
        The step whose verdict or diagnostic catches it (``01_master`` … ``08_validate``).
    symptom : str
        What the trainee sees in that step.
    remedy : str
        What a commissioning engineer does about it.
    apply : callable or None
        ``apply(vcell, **size)`` changes the virtual cell's truth (None: only declared inputs
        change); without a size, the fixed one of the scenario.
    parameters : dict step -> dict
        Notebook parameter overrides per step: what the engineer declares or plans wrongly.
    cause : str
        The cause a trainee's finding names for it (:data:`calibkit.workflow.course.findings.CAUSES`).
    draw : callable or None
        ``draw(rng) -> size`` (dict of JSON numbers): a size for one trainee (None: no size).
    declares : callable or None
        ``declares(size, seed) -> dict``: the wrong tool declarations (``tcp_xyz_mm``,
        ``mass_kg``, ``com_mm``) of a course cell with this fault, given its size.
    sized : callable or None
        ``sized(size) -> {step: {...}}``: :attr:`parameters` for a drawn size.
    later : callable or None
        ``later(vcell, **size)``: what happens to the robot after the calibration (applied by
        the validation's virtual operator: :func:`apply_later`).
    session : str or None
        Apply :attr:`apply` only to the session of this step's virtual operator (a tripod
        bumped, a nest slipping *during the Collect session*), not to every step's robot.
    """

    name: str
    description: str
    step: str
    symptom: str
    remedy: str
    apply: Callable[[Any], None] | None = None
    parameters: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    cause: str = ""
    draw: Callable[[np.random.Generator], dict] | None = None
    declares: Callable[[dict, int], dict] | None = None
    sized: Callable[[dict], Mapping[str, Mapping[str, Any]]] | None = None
    later: Callable[..., None] | None = None
    session: str | None = None


def _events(vcell) -> list:
    ev = getattr(vcell, "scenario_events", None)
    if ev is None:
        ev = vcell.scenario_events = []
    return ev


# ------------------------------------------------------------------------- the faults
#: Zero shift of the motor-swap scenario, rad (0.2°).
MOTOR_SWAP_SHIFT_RAD = float(np.deg2rad(0.2))


def _motor_swap_j3(vcell, shift_rad: float = MOTOR_SWAP_SHIFT_RAD, joint: int = 2,
                   name: str = "motor_swap_j3") -> None:
    """A mastered robot whose joint 3 encoder zero is then off by ``shift_rad``.

    The robot was mastered (every encoder-zero error 0: the state the reference marks leave),
    then the motor of joint 3 was swapped and re-mastered wrongly. Not recorded as a mastering
    event, so the mastering step's own replay never undoes or doubles it.
    """
    z = np.zeros_like(vcell.robot.zero_offsets)
    z[int(joint)] = float(shift_rad)
    vcell.robot.zero_offsets = z
    _events(vcell).append({"kind": "scenario", "name": name,
                           "joint": vcell.joint_names[int(joint)], "shift_rad": float(shift_rad)})


def _wrong_zero(vcell, joint: int = 2, shift_deg: float = 0.2) -> None:
    """Joint ``joint`` (0-based) of a mastered robot has its encoder zero off by ``shift_deg``."""
    _motor_swap_j3(vcell, np.deg2rad(shift_deg), joint=joint, name="wrong_zero")


def _draw_wrong_zero(rng) -> dict:
    return {"joint": int(rng.integers(0, 6)),
            "shift_deg": round(float(rng.choice([-1, 1]) * rng.uniform(0.08, 0.4)), 3)}


def _unit(rng) -> np.ndarray:
    d = rng.normal(size=3)
    return d / np.linalg.norm(d)


def _draw_bad_tcp(rng) -> dict:
    return {"offset_mm": np.round(_unit(rng) * rng.uniform(2.5, 6.0), 1).tolist()}


def _declares_bad_tcp(size: dict, seed: int) -> dict:
    from calibkit.sim.tool import TCP_XYZ_MM  # lazy: only a virtual cell's truth needs it

    off = size.get("offset_mm", (3.0, -2.0, 3.0))
    return {"tcp_xyz_mm": np.round(np.asarray(TCP_XYZ_MM) + off, 2).tolist()}


def _draw_wrong_payload(rng) -> dict:
    return {"mass_error_kg": round(float(rng.choice([-1, 1]) * rng.uniform(1.5, 4.0)), 1),
            "com_error_mm": np.round(_unit(rng) * rng.uniform(10.0, 40.0), 0).tolist()}


def _declares_wrong_payload(size: dict, seed: int) -> dict:
    from calibkit.sim.tool import demo_tool  # lazy: only a virtual cell's truth needs it

    tool = demo_tool(seed)
    if "mass_error_kg" not in size:
        return {"mass_kg": 3.0, "com_mm": [0.0, 0.0, 50.0]}
    return {"mass_kg": round(max(float(tool["mass_kg"]) + size["mass_error_kg"], 0.5), 1),
            "com_mm": np.round(np.asarray(tool["com"]) * 1e3 + size["com_error_mm"], 0).tolist()}


def slip_target(vcell, at_s: float, translation_m=(0.0004, -0.0003, 0.0005)) -> None:
    """The SMR nest slips on the tool at cell time ``at_s``: ``target2tool`` moves once by
    ``translation_m`` (tool frame, m), unnoticed by anyone.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    at_s : float
        Cell time of the slip, s.
    translation_m : (3,) array_like
        The target's displacement in the tool frame, m.
    """
    tr = vcell.tracker
    measure = tr.measure
    state = {"slipped": False}
    shift = np.asarray(translation_m, float).reshape(3)

    def slipped_measure(target2base, *args, **kwargs):
        if not state["slipped"] and vcell.time_s >= at_s:
            old = tr.target2tool.copy()
            tr.target2tool = old.copy()
            tr.target2tool[:3, 3] = old[:3, 3] + shift
            state["slipped"] = True
            _events(vcell).append({"kind": "scenario", "name": "loose_target",
                                   "t_s": float(vcell.time_s), "translation_m": shift.tolist()})
        if state["slipped"]:  # this pose's target too (computed with the nest as it was)
            T = np.array(target2base, float)
            T[..., :3, 3] = T[..., :3, 3] + T[..., :3, :3] @ shift
            target2base = T
        return measure(target2base, *args, **kwargs)

    tr.measure = slipped_measure


def _loose_target(vcell, slip_mm=None) -> None:
    slip = (0.4, -0.3, 0.5) if slip_mm is None else slip_mm
    slip_target(vcell, TRACKER_BUMP_AT_S, np.asarray(slip, float) * 1e-3)


def _draw_loose_target(rng) -> dict:
    return {"slip_mm": np.round(_unit(rng) * rng.uniform(0.5, 1.2), 2).tolist()}


def _collision(vcell, joint: int = 1, shift_deg: float = 0.05) -> None:
    """A collision after the calibration: joint ``joint``'s (0-based) geometry shifts by
    ``shift_deg`` (the arm pushed: a slipped gear or a bent link), on top of the state the
    mastering left."""
    z = np.array(vcell.robot.zero_offsets, float)
    z[int(joint)] += np.deg2rad(shift_deg)
    vcell.robot.zero_offsets = z
    _events(vcell).append({"kind": "scenario", "name": "collision",
                           "joint": vcell.joint_names[int(joint)], "shift_deg": float(shift_deg)})


def _draw_collision(rng) -> dict:
    return {"joint": int(rng.integers(1, 3)),
            "shift_deg": round(float(rng.choice([-1, 1]) * rng.uniform(0.03, 0.1)), 3)}


def _draw_tracker_bumped(rng) -> dict:
    return {"bump_mm": np.round(_unit(rng) * rng.uniform(0.6, 1.5), 2).tolist()}


def _cold_robot(vcell) -> None:
    """The warm-up program is never run: ``warm_up`` leaves the clock (and the arm) cold."""

    def warm_up(duration_s: float = 2 * 3600.0) -> float:
        return vcell.time_s

    vcell.warm_up = warm_up
    _events(vcell).append({"kind": "scenario", "name": "cold_robot"})


def bump_tracker(vcell, at_s: float, translation_m=(0.0006, -0.0005, 0.0006),
                 rotation_rad=(0.0, 0.0, 2e-5)) -> None:
    """The tracker tripod is knocked at cell time ``at_s``: its pose in base changes once.

    From the first measurement at or after ``at_s`` the tracker stands at
    ``tracker2base_new = Δ · tracker2base`` (Δ: ``translation_m`` in base, m, and a small
    rotation, rotation vector in rad), as if the tripod had been bumped and the head
    re-levelled itself. The tracker's software does not notice.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    at_s : float
        Cell time of the bump, s.
    translation_m : (3,) array_like
        Head displacement in the base frame, m (default ~1 mm).
    rotation_rad : (3,) array_like
        Rotation of the head about its own position, rad.
    """
    from scipy.spatial.transform import Rotation

    tr = vcell.tracker
    measure = tr.measure
    state = {"bumped": False}
    delta = np.eye(4)
    delta[:3, :3] = Rotation.from_rotvec(np.asarray(rotation_rad, float)).as_matrix()
    shift = np.asarray(translation_m, float).reshape(3)

    def bumped_measure(*args, **kwargs):
        if not state["bumped"] and vcell.time_s >= at_s:
            T = tr.tracker2base.copy()
            T[:3, :3] = delta[:3, :3] @ T[:3, :3]
            T[:3, 3] = T[:3, 3] + shift
            tr.tracker2base = T
            tr._base2tracker = np.linalg.inv(T)
            state["bumped"] = True
            _events(vcell).append({"kind": "scenario", "name": "tracker_bumped",
                                   "t_s": float(vcell.time_s), "translation_m": shift.tolist()})
        return measure(*args, **kwargs)

    tr.measure = bumped_measure


#: Cell time of the tracker bump: 1 min into the measurement session after a 2 h warm-up, s.
TRACKER_BUMP_AT_S = 2 * 3600.0 + 60.0


def _tracker_bumped(vcell, bump_mm=None) -> None:
    if bump_mm is None:
        bump_tracker(vcell, TRACKER_BUMP_AT_S)
    else:
        bump_tracker(vcell, TRACKER_BUMP_AT_S, translation_m=np.asarray(bump_mm, float) * 1e-3)


def single_axis_views(model, q_ref, n: int = 12, span_deg: float = 120.0) -> np.ndarray:
    """The faulty hand-eye view plan: ``n`` poses that only turn the last joint.

    Parameters
    ----------
    model : KinematicModel
    q_ref : (n_joints,) array_like
        Pose the camera looks at the board from, rad / m.
    n : int
    span_deg : float
        Range of the last joint around ``q_ref``, deg.

    Returns
    -------
    (n, n_joints) array
        rad / m, inside the joint limits.
    """
    q_ref = np.asarray(q_ref, float).reshape(model.n_joints)
    q = np.repeat(q_ref[None], n, axis=0)
    q[:, -1] += np.deg2rad(np.linspace(-span_deg / 2, span_deg / 2, n))
    return np.clip(q, model.lower, model.upper)


#: The TCP the drawing declares in the ``bad_tcp`` scenario, mm in the flange frame (notebook
#: 05's true virtual tool is at (12, −8, 185) mm).
BAD_TCP_XYZ_MM = (15.0, -10.0, 188.0)

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario(
        "motor_swap_j3",
        "Joint 3 (elbow) was re-mastered wrongly after its motor was swapped: its encoder zero "
        "is 0.2° off, while every reading looks plausible.",
        "01_master",
        "The reference-mark check fails on the elbow joint only, with a correction of about "
        "0.2° and ~2 mm at the tool; the other joints are within 0.02°.",
        "Re-master joint 3 (enter the correction, or redo the OEM mastering with the reference "
        "cartridge), check the marks again, then redo every step measured since the swap.",
        apply=_motor_swap_j3, cause="joint_zero"),
    Scenario(
        "cold_robot",
        "The warm-up program was not run (or the controller was rebooted): the arm is at its "
        "cold thermal state of t = 0 when the measurements start.",
        "02_warmup",
        "The warm-up verdict is 'not warm': the reference poses drift (first-order in time, "
        "following the joint temperature) and the fitted drift still to come is far above the "
        "tolerance. If the trainee goes on anyway, the model identified cold misses the warm "
        "robot's hold-out poses in 08 validate (several times the warm result).",
        "Run the warm-up program until the verdict is warm (typically 1–2 τ), then collect.",
        apply=_cold_robot, cause="not_warm"),
    Scenario(
        "bad_tcp",
        "The TCP typed in from the tool drawing is off by (3, −2, 3) mm from the tool that is "
        "really mounted (wrong drawing revision).",
        "05_tcp_frames",
        "The touch check of the declared TCP fails: its tips do not meet in one point (spread of "
        "several mm) and it differs from the TCP fitted from the touches by many σ.",
        "Use the fitted TCP (or fix the drawing), enter it in the controller, and re-teach the "
        "frames that were taught with the wrong TCP.",
        parameters={"05_tcp_frames": {"cad_xyz_mm": list(BAD_TCP_XYZ_MM)}},
        cause="tcp_declared", draw=_draw_bad_tcp, declares=_declares_bad_tcp),
    Scenario(
        "wrong_payload",
        "The payload declared in the controller (3 kg at 50 mm) is not the tool mounted "
        "(the 8.1 kg demo tool, CoM off-axis).",
        "06_payload",
        "The identified mass differs from the declared one by far more than its uncertainty, "
        "and its centre of mass is centimetres away; section 5 ('what a wrongly declared payload "
        "costs') shows the sag left uncompensated (tens of µm on this stiff arm — the bigger "
        "costs are feed-forward torques and a blinded or tripping collision detection).",
        "Declare the identified payload (the step prints the KUKA / ABB / UR values).",
        parameters={"06_payload": {"declared_mass_kg": 3.0, "declared_com_mm": (0.0, 0.0, 50.0)}},
        cause="payload_declared", draw=_draw_wrong_payload, declares=_declares_wrong_payload),
    Scenario(
        "handeye_no_rotation",
        "The hand-eye views were taken by turning the last joint only: every motion rotates the "
        "camera about the same axis.",
        "07_handeye",
        "The motion diagnostic says 'single_axis': the rotation of cam2flange about that axis "
        "and its translation along it are not observable; calibrate_handeye refuses to solve.",
        "Take new views that tilt the camera by ≥ 20° about at least two different axes.",
        parameters={"07_handeye": {"views": "single_axis"}}, cause="handeye_views"),
    Scenario(
        "tracker_bumped",
        "Someone knocks the tracker tripod 1 min into the measurement session (cell time "
        "2 h 1 min): the head moves by ~1 mm and the tracker's software does not notice.",
        "04_identify",
        "The poses measured before and after the bump cannot be fitted by one robot: the fit "
        "residual is ~25x the fault-free one (0.38 mm against 0.015 mm RMS on 40 poses, far "
        "above the tracker noise) with no single outlier to blame, and the hold-out poses miss "
        "by ~0.3 mm RMS, still ~0.26 mm after re-registration.",
        "Re-measure the session from a stable tracker (check the tracker's drift nests, or "
        "re-measure the first pose at the end); never mix data from two tracker stations "
        "without re-registering.",
        apply=_tracker_bumped, cause="tracker_moved", draw=_draw_tracker_bumped,
        session="03_collect"),
    Scenario(
        "wrong_zero",
        "One joint's encoder zero is off (a motor or encoder replaced, a battery lost, a "
        "crash): a drawn joint and angle (0.08–0.4°), every reading plausible.",
        "01_master",
        "The reference-mark check fails on that joint only, with a correction of the drawn "
        "angle; the other joints are within 0.02°.",
        "Correct the joint's zero (enter the correction or redo the OEM mastering), check the "
        "marks again, then redo every step measured with the wrong zero.",
        apply=_wrong_zero, cause="joint_zero", draw=_draw_wrong_zero),
    Scenario(
        "loose_target",
        "The SMR nest on the tool is loose: 1 min into the measurement session the target "
        "slips by ~0.7 mm on the tool (a drawn 0.5–1.2 mm in a course), and nobody notices.",
        "04_identify",
        "One robot with one target offset cannot explain the poses before and after the slip: "
        "the fit residual is many times the instrument's noise, with no single outlier; the "
        "residuals against the time column jump at the slip.",
        "Tighten the nest (check it by hand: a loose SMR turns), then re-measure the session; "
        "in the field, re-measure the first pose at the end of a session.",
        apply=_loose_target, cause="target_moved", draw=_draw_loose_target,
        session="03_collect"),
    Scenario(
        "validation_leak",
        "The operator exported the whole session into the fitting file: the training "
        "measurements also hold the first 10 hold-out poses (drawn 5–15 in a course).",
        "04_identify",
        "The checklist item 'Validation poses not used to fit' fails (N of the hold-out poses "
        "were used to fit): the hold-out RMS is partly the fit's own residual, optimistic.",
        "Re-export the fitting poses only (or drop the shared rows from the training file), "
        "identify again, and judge the calibration on poses it has not seen.",
        parameters={"03_collect": {"leak_validation_poses": 10}}, cause="validation_leak",
        draw=lambda rng: {"n_poses": int(rng.integers(5, 16))},
        sized=lambda size: {"03_collect": {"leak_validation_poses": int(size["n_poses"])}}),
    Scenario(
        "collision",
        "After the calibration was measured, the robot hit a fixture: the shoulder (joint 2) "
        "shifted by 0.05° (a drawn joint 2–3 and 0.03–0.1° in a course). Nobody reported it.",
        "08_validate",
        "Every step up to 07 passes, then the validation after calibration misses the goal: "
        "errors of the size of the nominal robot's or more, although the identification's "
        "hold-out looked good (the gap between 04's and 08's figures).",
        "Stop; check the reference marks (a slipped zero shows there), inspect the arm; "
        "re-master, then re-measure and re-identify: a calibration is only as good as the arm "
        "it was measured on.",
        cause="collision", draw=_draw_collision, later=_collision),
)}


# ------------------------------------------------------------------------- the cell
def _check_name(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise DataError(f"Unknown training scenario {name!r}.", where="scenario",
                        fix=f"use one of {', '.join(SCENARIOS)}.")
    return SCENARIOS[name]


def apply_scenario(cell, name: str | None):
    """Record a training scenario in a virtual cell's ``cell.yaml`` (``virtual.scenario``).

    Parameters
    ----------
    cell : calibkit.cell.Cell
        A virtual cell (created with ``--virtual``).
    name : str or None
        A key of :data:`SCENARIOS`; None removes the scenario.

    Returns
    -------
    Scenario or None

    Raises
    ------
    CellError
        A real cell (no virtual robot to fault).
    DataError
        Unknown scenario.
    """
    import yaml

    from calibkit.cell import atomic_write_bytes

    sc = None if name is None else _check_name(name)
    if cell.virtual_seed is None:
        raise CellError("A training scenario needs a virtual cell.", where=str(cell.path),
                        fix="create one with `calibkit new CELL --robot ur10e --virtual`.")
    yml = cell.path / "cell.yaml"
    config = yaml.safe_load(yml.read_text(encoding="utf-8"))
    virtual = dict(config.get("virtual") or {})
    if name is None:
        virtual.pop("scenario", None)
    else:
        virtual["scenario"] = name
    config["virtual"] = virtual
    atomic_write_bytes(yml, yaml.safe_dump(config, sort_keys=False, allow_unicode=True).encode())
    cell.config = config
    return sc


def scenario_of(cell) -> Scenario | None:
    """The training scenario recorded in ``cell.yaml``, or None."""
    v = cell.config.get("virtual")
    name = v.get("scenario") if isinstance(v, dict) else None
    return None if name is None else _check_name(name)


def faults_of(cell) -> list[tuple[Scenario, dict]]:
    """The cell's faults with their sizes: a course cell's sealed ones (unsealed with the course
    key), else the ``cell.yaml`` scenario at its fixed size, else none."""
    if getattr(cell, "sealed", False):
        from calibkit.workflow.course.key import sealed_payload

        return [(_check_name(f["name"]), dict(f.get("size") or {}))
                for f in sealed_payload(cell)["faults"]]
    sc = scenario_of(cell)
    return [] if sc is None else [(sc, {})]


def draw_params(name: str, rng: np.random.Generator) -> dict:
    """A size of fault ``name`` for one trainee ({} for a fault without a size)."""
    sc = _check_name(name)
    return sc.draw(rng) if sc.draw is not None else {}


def sealed_declarations(cell) -> dict:
    """The wrong tool declarations (``tcp_xyz_mm``, ``mass_kg``, ``com_mm``) of a course cell's
    faults ({} if none): ``Cell.declared_tool`` shows them as the cell's own."""
    out: dict = {}
    for sc, size in faults_of(cell):
        if sc.declares is not None:
            out.update(sc.declares(size, cell.virtual_seed))
    return out


def apply_later(cell, vcell):
    """Apply what happens after the calibration (:attr:`Scenario.later`, e.g. a collision) to
    the virtual cell the validation measures; returns ``vcell``."""
    for sc, size in faults_of(cell):
        if sc.later is not None:
            sc.later(vcell, **size)
    return vcell


def apply_to_vcell(cell, vcell, session: str | None = None):
    """Apply the cell's faults (if any) to a freshly built virtual cell; returns ``vcell``.

    ``session``: the step whose virtual operator opens it; faults of one session
    (:attr:`Scenario.session`) apply only there (the Collect operator calls this again with
    ``session="03_collect"``).
    """
    for sc, size in faults_of(cell):
        if sc.apply is not None and sc.session == session:
            sc.apply(vcell, **size)
    return vcell


def open_virtual_cell(cell, **kwargs):
    """The virtual cell with its scenario applied, then the mastering replayed.

    The same as :func:`calibkit.workflow.virtual.master.open_virtual_cell`, which applies the
    scenario's fault to the freshly built robot *before* the mastering events the virtual
    operator recorded (motor replacements, corrections entered), so a correction that fixes
    the fault stays fixed.
    """
    from calibkit.workflow.virtual.master import open_virtual_cell as open_mastered

    return open_mastered(cell, **kwargs)


def notebook_parameters(cell, step: str) -> dict:
    """Notebook parameter overrides of the cell's scenario for ``step`` ({} if none).

    A course cell's declarations come through ``Cell.declared_tool`` instead (so the notebook
    does not say "training scenario"); only what the virtual operator plans (the hand-eye
    views) is returned for it.
    """
    out: dict = {}
    for sc, size in faults_of(cell):
        if not (getattr(cell, "sealed", False) and sc.declares is not None):
            params = sc.sized(size) if sc.sized is not None and size else sc.parameters
            out.update(params.get(step, {}))
    return out
