"""The items of each step's checklist (:data:`STEP_CHECKLISTS`), written from the field
guide's rules, and the automatic ones' checks against the cell's facts; who may tick what in a
headless run (:data:`SAFETY_ITEMS`, :func:`confirmations`). The widgets are in
:mod:`calibkit.workflow.ui`."""

from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np


CHECKLIST_SCHEMA = "calibkit.checklist/1"
#: Note recorded with a manual item ticked by a headless run.
HEADLESS_NOTE = "ticked automatically (headless run)"
#: The field's "rule of ten": the instrument ~10× more accurate than what it checks.
INSTRUMENT_RATIO_MIN = 10.0
#: Typical tracker-to-target range when the plan is not known yet, m.
DEFAULT_TRACKER_RANGE_M = 3.0
#: Smallest angle between two TCP touches the guide accepts, deg.
MIN_TOUCH_ANGLE_DEG = 45.0
#: Largest condition number of the scaled identification Jacobian taken as well conditioned.
from calibkit.core.identification.choice import CONDITION_MAX  # noqa: E402  (one value for both)


#: Manual items a headless run ticks on a real cell only when the operator confirms them
#: (``calibkit run --confirm KEY,...|all``; ``$CALIBKIT_CONFIRM``, ``$CALIBKIT_OPERATOR``).
SAFETY_ITEMS = ("mechanical_check", "tool_tight", "real_payload", "dry_run")


def confirmations() -> tuple[set[str], str]:
    """The safety items the operator confirmed for a headless run, and the operator's name."""
    keys = {k.strip() for k in os.environ.get("CALIBKIT_CONFIRM", "").split(",") if k.strip()}
    return keys, os.environ.get("CALIBKIT_OPERATOR", "").strip()


def headless() -> bool:
    """True in a headless run: ``$CALIBKIT_AUTO_ACCEPT == "1"``, or (unset) ``$CALIBKIT_SMOKE``
    set to anything (the demo / test harness sets it, an interactive session does not)."""
    auto = os.environ.get("CALIBKIT_AUTO_ACCEPT")
    if auto is not None:
        return auto.strip() == "1"
    return os.environ.get("CALIBKIT_SMOKE") is not None


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds").replace("+00:00", "Z")


# ------------------------------------------------------------------------- automatic items
def instrument_accuracy_ratio(cell, range_m: float | None = None) -> tuple[float, float]:
    """Accuracy goal over the tracker's RMS 3-D error at ``range_m``.

    The tracker's MPE (``instruments.tracker``: ``mpe_um`` + ``mpe_um_per_m`` · range) is read as
    twice the RMS of its 3-D error (the convention of :mod:`calibkit.sim.tracker`), and compared
    with the cell's ``accuracy_goal_mm`` (a mean position error).

    Parameters
    ----------
    cell : calibkit.cell.Cell
    range_m : float, optional
        Largest tracker-to-target distance, m (default: ``instruments.tracker.range_m`` or
        :data:`DEFAULT_TRACKER_RANGE_M`).

    Returns
    -------
    ratio : float
        Accuracy goal / instrument RMS error (dimensionless).
    rms_mm : float
        The instrument's RMS 3-D error at that range, mm.
    """
    from calibkit.cell_config import instrument

    inst = instrument(cell)
    r = float(range_m if range_m is not None else inst.get("range_m", DEFAULT_TRACKER_RANGE_M))
    mpe_um = float(inst["mpe_um"]) + float(inst["mpe_um_per_m"]) * r
    rms_mm = mpe_um / 2.0 / 1e3
    goal = cell.accuracy_goal_mm
    return goal / rms_mm, rms_mm


def _auto_instrument(cell, facts):
    ratio, rms = instrument_accuracy_ratio(cell, facts.get("range_m"))
    where = (f"at {facts['range_m']:.2f} m" if facts.get("range_m") is not None
             else "at the typical range")
    return (ratio >= INSTRUMENT_RATIO_MIN,
            f"goal {cell.accuracy_goal_mm} mm / instrument RMS {rms * 1e3:.0f} µm "
            f"{where} = {ratio:.1f}× (need ≥ {INSTRUMENT_RATIO_MIN:.0f}×)")


def _pose_overlap(q_fit, q_test, tol_rad: float = 1e-6) -> int:
    """Number of test poses equal (all joints within ``tol_rad``) to a fitting pose."""
    a, b = np.asarray(q_fit, float), np.asarray(q_test, float)
    if a.size == 0 or b.size == 0:
        return 0
    d = np.abs(b[:, None, :] - a[None, :, :]).max(axis=2)
    return int((d.min(axis=1) <= tol_rad).sum())


def _auto_holdout(cell, facts):
    q_fit, q_test = facts.get("q_fit"), facts.get("q_test")
    if q_fit is None or q_test is None:
        return None, "checked when the fitting and hold-out poses are known"
    n_test = len(np.asarray(q_test))
    if n_test == 0:
        return False, "no hold-out poses"
    shared = _pose_overlap(q_fit, q_test)
    return shared == 0, (f"{n_test} hold-out poses, none among the {len(np.asarray(q_fit))} fitting poses"
                         if shared == 0 else f"{shared} of {n_test} hold-out poses were used to fit")


def _auto_rotation_diversity(cell, facts):
    diag = facts.get("motion_diagnostics")
    if diag is None:
        return None, "checked when the hand-eye poses are known"
    ok = diag.degenerate is None and diag.max_axis_angle_deg >= 30.0
    return ok, (f"largest angle between motion axes {diag.max_axis_angle_deg:.0f}°"
                + ("" if diag.degenerate is None else f"; degenerate: {diag.unobservable}"))


def _auto_condition(cell, facts):
    c = facts.get("condition_number")
    if c is None and cell.has_result("04_identify"):
        c = cell.read_result("04_identify").summary.get("condition_number")
    if c is None:
        return None, "checked when the identification has run"
    c = float(c)
    return (math.isfinite(c) and c <= CONDITION_MAX,
            f"condition number {c:.1f} (well conditioned ≤ {CONDITION_MAX:.0f})")


def _auto_touch_angles(cell, facts):
    a = facts.get("min_angle_deg")
    if a is None and cell.has_result("05_tcp_frames"):
        a = cell.read_result("05_tcp_frames").summary.get("min_angle_deg")
    if a is None:
        return None, "checked when the touches are fitted"
    return float(a) >= MIN_TOUCH_ANGLE_DEG, f"smallest angle between two touches {float(a):.1f}°"


@dataclass(frozen=True)
class Item:
    """One checklist item.

    Attributes
    ----------
    key : str
        Stable identifier (the key in checklist.json).
    text : str
        What the engineer reads.
    why : str
        The guide's reason, shown beside it.
    auto : callable, optional
        ``auto(cell, facts) -> (ok: bool | None, note: str)`` for an automatic item; ``None``
        means "not known yet" (counts as not ticked). Manual items have ``auto=None``.
    """

    key: str
    text: str
    why: str = ""
    auto: Callable[[Any, Mapping], tuple[bool | None, str]] | None = field(default=None,
                                                                        compare=False)

    @property
    def manual(self) -> bool:
        return self.auto is None


#: Each step's checklist, written from the field guide's rules.
STEP_CHECKLISTS: dict[str, list[Item]] = {
    "01_master": [
        Item("mechanical_check", "Mechanical check done: no loose bolts, no play at base, "
             "joints or flange", "a loose bolt or a worn joint shows up as a mastering error "
             "no correction can fix"),
        Item("marks_clean", "Reference marks clean and visible (mastering marks / "
             "calibration-cartridge seats)", "a dirty mark shifts the zero it defines"),
        Item("jog_same_side", "Each joint jogged onto its mark from the same side",
             "backlash is then the same at every mastering"),
    ],
    "02_warmup": [
        Item("started_cold", "Series started from a cold robot (at ambient temperature)",
             "the drift is only seen from where it starts"),
        Item("warmup_cycle", "Robot run through its warm-up cycle (a production-like "
             "program) between the visits", "standing still it does not warm like in production"),
    ],
    "03_collect": [
        Item("robot_warm", "Robot warmed up to operating temperature (02_warmup: time to warm)",
             "a calibration is valid at the temperature it was taken"),
        Item("instrument_ratio", "Instrument ~10× more accurate than the accuracy goal",
             "the rule of ten", auto=_auto_instrument),
        Item("tracker_stable", "Tracker stable on its stand, not bumped (reference nest "
             "checked before and after)", "a bumped tracker moves every later point"),
        Item("payload_declared", "The payload mounted is the one declared for the measurements",
             "compliance under load is part of the model"),
    ],
    "04_identify": [
        Item("holdout_not_fitted", "Validation poses not used to fit",
             "you haven't calibrated until you've measured on poses you didn't fit",
             auto=_auto_holdout),
        Item("condition_checked", "Condition number checked",
             "an ill-conditioned fit turns noise into parameters", auto=_auto_condition),
        Item("parameters_plausible", "Identified changes plausible (tenths of a mm / mrad, "
             "not centimetres)", "a large change means a wrong model or bad data, not a robot"),
    ],
    "05_tcp_frames": [
        Item("tool_tight", "Tool clamped tight on the flange, no play when pushed",
             "a moving tool has no TCP"),
        Item("fixed_point_rigid", "Touch point rigid and sharp (a fixed pin, not the part)",
             "the touches must meet in one point"),
        Item("touch_angles", "Touches ≥ 45° apart", "small angles leave the TCP undetermined "
             "along the tool axis", auto=_auto_touch_angles),
    ],
    "06_payload": [
        Item("real_payload", "Real payload mounted, as in production (gripper fingers, hoses, "
             "cables)", "the controller needs the payload it will really carry"),
        Item("dry_run", "Excitation trajectory dry-run at reduced speed, workspace clear",
             "the excitation moves every joint fast"),
    ],
    "07_handeye": [
        Item("board_rigid", "Board flat, rigid and not moved during the session",
             "AX=XB assumes one fixed board (or one fixed camera)"),
        Item("camera_fixed", "Focus, zoom and exposure fixed for the whole session",
             "the intrinsics change with focus"),
        Item("rotation_diversity", "Poses rotate about several well-separated axes (≥ 30°)",
             "hand-eye rotation accuracy lives or dies on orientation diversity",
             auto=_auto_rotation_diversity),
    ],
    "08_validate": [
        Item("robot_warm", "Robot warm (the same warm-up as for the calibration measurements)",
             "a cold robot fails a calibration that is right"),
        Item("holdout", "Hold-out poses: the test cube is not the fitting poses",
             "validation on fitted poses measures the fit, not the robot", auto=_auto_holdout),
        Item("calibrated_active", "The controller runs the calibrated model (or the "
             "compensated targets) for the 'after' run", "otherwise 'after' is 'before'"),
    ],
}


def fit_poses(cell, model=None):
    """Joint positions (N, n) of the fitting poses recorded by 03_collect, rad (None if it has
    not run): what the hold-out / test poses must not contain."""
    if not cell.has_result("03_collect"):
        return None
    from calibkit.collected import collected_sets
    return collected_sets(cell, model).get("train").q


def identify_verdicts(cell, run: Mapping) -> dict[str, bool]:
    """The identification's own verdicts for the Accept gate (:func:`calibkit.steps.identify.step.run`
    output): the hold-out mean error within the cell's accuracy goal, better than nominal, and
    the chosen level not one the choice excludes as worse than frames-only (a forced level)."""
    rep = run["reports"][run["chosen"]]
    val = rep["sets"].get("validation", {})
    nom = rep["nominal_sets"].get("validation", {})
    goal = cell.accuracy_goal_mm
    mean = val.get("mean_mm", math.inf)
    out = {f"hold-out mean error ≤ accuracy goal ({goal} mm)": bool(mean <= goal),
           "calibrated not worse than nominal on the hold-out poses":
               bool(mean <= nom.get("mean_mm", math.inf) * (1 + 1e-9))}
    choice = run.get("choice") or {}
    why = choice.get("excluded", {}).get(run["chosen"])  # a forced level the rule excludes
    if why:
        out[f"level {run['chosen']} not worse than frames-only: it is {why}"] = False
    elif choice.get("excluded"):
        out["levels worse than frames-only not chosen: " + "; ".join(
            f"{lv} {w}" for lv, w in choice["excluded"].items())] = True
    return out
