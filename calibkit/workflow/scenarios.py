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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from calibkit.core.errors import CellError, DataError

__all__ = ["Scenario", "SCENARIOS", "apply_scenario", "scenario_of", "open_virtual_cell",
           "apply_to_vcell", "notebook_parameters", "single_axis_views", "bump_tracker"]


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
        ``apply(vcell)`` changes the virtual cell's truth (None: only declared inputs change).
    parameters : dict step -> dict
        Notebook parameter overrides per step: what the engineer declares or plans wrongly.
    """

    name: str
    description: str
    step: str
    symptom: str
    remedy: str
    apply: Callable[[Any], None] | None = None
    parameters: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)


def _events(vcell) -> list:
    ev = getattr(vcell, "scenario_events", None)
    if ev is None:
        ev = vcell.scenario_events = []
    return ev


# ------------------------------------------------------------------------- the faults
#: Zero shift of the motor-swap scenario, rad (0.2°).
MOTOR_SWAP_SHIFT_RAD = float(np.deg2rad(0.2))


def _motor_swap_j3(vcell, shift_rad: float = MOTOR_SWAP_SHIFT_RAD) -> None:
    """A mastered robot whose joint 3 encoder zero is then off by ``shift_rad``.

    The robot was mastered (every encoder-zero error 0: the state the reference marks leave),
    then the motor of joint 3 was swapped and re-mastered wrongly. Not recorded as a mastering
    event, so the mastering step's own replay never undoes or doubles it.
    """
    z = np.zeros_like(vcell.robot.zero_offsets)
    z[2] = float(shift_rad)
    vcell.robot.zero_offsets = z
    _events(vcell).append({"kind": "scenario", "name": "motor_swap_j3",
                           "joint": vcell.joint_names[2], "shift_rad": float(shift_rad)})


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


def _tracker_bumped(vcell) -> None:
    bump_tracker(vcell, TRACKER_BUMP_AT_S)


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
        apply=_motor_swap_j3),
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
        apply=_cold_robot),
    Scenario(
        "bad_tcp",
        "The TCP typed in from the tool drawing is off by (3, −2, 3) mm from the tool that is "
        "really mounted (wrong drawing revision).",
        "05_tcp_frames",
        "The touch check of the declared TCP fails: its tips do not meet in one point (spread of "
        "several mm) and it differs from the TCP fitted from the touches by many σ.",
        "Use the fitted TCP (or fix the drawing), enter it in the controller, and re-teach the "
        "frames that were taught with the wrong TCP.",
        parameters={"05_tcp_frames": {"cad_xyz_mm": list(BAD_TCP_XYZ_MM)}}),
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
        parameters={"06_payload": {"declared_mass_kg": 3.0, "declared_com_mm": (0.0, 0.0, 50.0)}}),
    Scenario(
        "handeye_no_rotation",
        "The hand-eye views were taken by turning the last joint only: every motion rotates the "
        "camera about the same axis.",
        "07_handeye",
        "The motion diagnostic says 'single_axis': the rotation of cam2flange about that axis "
        "and its translation along it are not observable; calibrate_handeye refuses to solve.",
        "Take new views that tilt the camera by ≥ 20° about at least two different axes.",
        parameters={"07_handeye": {"views": "single_axis"}}),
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
        apply=_tracker_bumped),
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


def apply_to_vcell(cell, vcell):
    """Apply the cell's scenario (if any) to a freshly built virtual cell; returns ``vcell``."""
    sc = scenario_of(cell)
    if sc is not None and sc.apply is not None:
        sc.apply(vcell)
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
    """Notebook parameter overrides of the cell's scenario for ``step`` ({} if none)."""
    sc = scenario_of(cell)
    return dict(sc.parameters.get(step, {})) if sc is not None else {}
