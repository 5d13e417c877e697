"""Mastering on the virtual cell: its reference cartridge and the simulator's scenario hooks.

:func:`read_reference_marks` is the virtual cell's reference cartridge, and
:func:`simulate_motor_replacement` and :func:`apply_zero_correction` are scenario hooks of the
simulator (a motor swapped; corrected mastering values typed into the controller). They act on
the :class:`~calibkit.sim.VirtualCell`'s true robot and are never used by the analysis
functions, which see only joint readings and tracker measurements. :func:`open_virtual_cell`
rebuilds a virtual cell folder's robot as mastering left it: the training scenario's fault,
then the events the latest ``01_master`` result recorded, replayed in order.

Units: rad (m for a prismatic joint); cell time in s.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.errors import DataError
from calibkit.mastering.geometry import _revolute_mask


def read_reference_marks(vcell, reference=None, joints=None, pose=None,
                         sigma_rad: float = np.deg2rad(0.002), sigma_m: float = 2e-6,
                         rng: np.random.Generator | None = None) -> pd.DataFrame:
    """The virtual cell's reference cartridge: jog each joint to its mark and log the reading.

    A simulated instrument (like the tracker, it looks at the true robot; the analysis never
    does). For each joint the robot is jogged, always approaching from below, until the *true*
    joint angle reaches the mark (the probe drops into the notch), with the cartridge's
    trigger repeatability ``sigma``; the controller's reading at that moment is logged. The
    other joints stay at ``pose``. The reading therefore contains the encoder-zero error, the
    backlash of the approach direction and the joint's deflection under gravity at the
    mastering pose — as on a real arm, where the mastering pose is part of the zero's
    definition.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    reference : (n,) array_like, optional
        Reference angle of each joint's mark, rad / m (default 0: marks at the nominal zero).
    joints : list of str, optional
        Joints to check (default all).
    pose : (n,) array_like, optional
        Readings of the other joints while one is checked (default ``reference``).
    sigma_rad, sigma_m : float
        Trigger repeatability of the cartridge, rad (revolute) / m (prismatic).
    rng : numpy.random.Generator, optional
        Draws the trigger noise (default: a generator seeded from the cell's seed).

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
    """Virtual-cell scenario hook: type corrected mastering values into the controller.

    On a real robot the engineer enters the corrections of :func:`mastering_from_marks` in the
    controller's mastering / calibration menu; from then on the reading of joint *i* is the
    old reading plus ``corrections[i]``. In the simulator that is the same as subtracting the
    correction from the true robot's encoder-zero error (``TrueRobot.zero_offsets``).

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    corrections : (n,) array_like
        rad / m, as :attr:`MasteringCheck.corrections`.
    """
    c = np.asarray(corrections, float).reshape(len(vcell.joint_names))
    if not np.all(np.isfinite(c)):
        raise DataError("Mastering corrections contain NaN or inf.", where="corrections",
                        fix="pass the corrections of mastering_from_marks.")
    vcell.robot.zero_offsets = vcell.robot.zero_offsets - c
    events = getattr(vcell, "scenario_events", None)
    if events is None:
        events = vcell.scenario_events = []
    events.append({"kind": "zero_correction", "corrections_rad": c.tolist()})


def simulate_motor_replacement(vcell, joint: str, shift_rad: float) -> None:
    """Virtual-cell scenario: the motor (and encoder) of ``joint`` is replaced.

    A scenario of the simulator, not an analysis: a new motor's encoder has a different zero,
    so the joint's encoder-zero error (``TrueRobot.zero_offsets``) jumps by ``shift_rad``
    while the readings look as plausible as before. Mastering must find it.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    joint : str
        Joint name.
    shift_rad : float
        Zero shift, rad (m for a prismatic joint).
    """
    names = list(vcell.joint_names)
    if joint not in names:
        raise DataError(f"Unknown joint {joint!r}.", where="simulate_motor_replacement",
                        fix=f"use one of {names}.")
    if not np.isfinite(shift_rad):
        raise DataError("The zero shift is not finite.", where="simulate_motor_replacement")
    z = vcell.robot.zero_offsets.copy()
    z[names.index(joint)] += float(shift_rad)
    vcell.robot.zero_offsets = z
    events = getattr(vcell, "scenario_events", None)
    if events is None:
        events = vcell.scenario_events = []
    events.append({"kind": "motor_replacement", "joint": joint, "shift_rad": float(shift_rad)})


def open_virtual_cell(cell, **kwargs):
    """The :class:`~calibkit.sim.VirtualCell` of a virtual cell folder, in its recorded state.

    The virtual robot is rebuilt from the cell's seed; the scenario events that the latest
    ``01_master`` result recorded (motors replaced, mastering corrections entered in the
    controller) are replayed, so that a later notebook sees the robot as mastering left it.

    Parameters
    ----------
    cell : calibkit.cell.Cell
        A virtual cell (``cell.virtual_seed`` is not None).
    **kwargs
        Passed to :class:`~calibkit.sim.VirtualCell`.

    Returns
    -------
    calibkit.sim.VirtualCell
    """
    from calibkit.errors import CellError
    from calibkit.sim import VirtualCell

    if cell.virtual_seed is None:
        raise CellError("This is a real cell: there is no virtual robot to open.",
                        where=str(cell.path), fix="read the instrument files instead.")
    vcell = VirtualCell(cell.model(), seed=cell.virtual_seed, **kwargs)
    vcell.scenario_events = []
    from calibkit.scenarios import apply_to_vcell

    apply_to_vcell(cell, vcell)  # a training scenario's fault, before mastering's own events
    if cell.has_result("01_master"):
        for ev in cell.read_result("01_master").data.get("virtual_events", []):
            if ev.get("kind") == "motor_replacement":
                simulate_motor_replacement(vcell, ev["joint"], ev["shift_rad"])
            elif ev.get("kind") == "zero_correction":
                apply_zero_correction(vcell, ev["corrections_rad"])
    return vcell
