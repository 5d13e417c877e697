"""The checklist itself: the steps in commissioning order, their titles and prerequisites, the
notebook of each, and the defaults a new cell.yaml starts from. Plain data, imported by the cell
and by everything above it."""

from __future__ import annotations

from dataclasses import dataclass

#: The steps in commissioning order ("master, warm up, identify, TCP, payload, validate").
STEPS = ["01_master", "02_warmup", "03_collect", "04_identify",
         "05_tcp_frames", "06_payload", "07_handeye", "08_validate"]

STEP_TITLES = {
    "01_master": "Mastering", "02_warmup": "Warm-up", "03_collect": "Measurement collection",
    "04_identify": "Kinematic identification", "05_tcp_frames": "TCP and frames",
    "06_payload": "Payload", "07_handeye": "Hand-eye", "08_validate": "ISO 9283 validation",
}


@dataclass(frozen=True)
class Prerequisites:
    """Upstream steps of a step: ``required`` must have run; ``optional`` are used if present."""

    required: tuple[str, ...] = ()
    optional: tuple[str, ...] = ()


PREREQUISITES = {
    "01_master": Prerequisites(),
    "02_warmup": Prerequisites(optional=("01_master",)),
    "03_collect": Prerequisites(optional=("01_master", "02_warmup")),
    "04_identify": Prerequisites(required=("03_collect",), optional=("01_master", "02_warmup")),
    "05_tcp_frames": Prerequisites(optional=("04_identify",)),
    "06_payload": Prerequisites(optional=("04_identify", "05_tcp_frames")),
    "07_handeye": Prerequisites(optional=("04_identify",)),  # the camera is on the flange: no TCP
    "08_validate": Prerequisites(required=("04_identify",), optional=("05_tcp_frames",)),
}

#: Default tolerances written into a new cell.yaml (edit them there for a given cell).
DEFAULT_TOLERANCES = {
    "accuracy_goal_mm": 0.2,        # mean position error after calibration, on hold-out poses
    "repeatability_goal_mm": 0.05,  # ISO 9283 RP the robot is expected to reach
    "mastering_tol_deg": 0.02,      # largest acceptable encoder-zero error per joint
    "warm_drift_mm_per_min": 0.002,  # reference-pose drift rate below which the robot is warm
    "warm_remaining_drift_mm": 0.025,  # drift still to come (fitted) below which it is warm
    "mastering_axis_tol_deg": 0.1,  # measured joint axis vs nominal: direction
    "mastering_axis_tol_mm": 1.0,   # measured joint axis vs nominal: position
    "tcp_tol_mm": 0.1,              # TCP position uncertainty (1 sigma)
    "tcp_tol_deg": 0.05,            # TCP orientation uncertainty (1 sigma)
    # the drawing's TCP references the physical flange; a flange-tracker calibration cannot
    # place the model's flange along the last link better than ~0.5 mm: a CAD check catches a
    # wrong drawing or a bent tool (mm), not tenths
    "cad_tcp_tol_mm": 1.0,          # CAD TCP touch check: largest tip distance from their mean
    "frame_tol_mm": 0.2,            # base / work-object frame position uncertainty
    "payload_mass_tol_kg": 0.1,     # payload mass uncertainty
    "payload_com_tol_mm": 2.0,      # payload centre-of-mass uncertainty
    "handeye_tol_mm": 1.0,          # hand-eye translation residual
    "handeye_tol_deg": 0.2,         # hand-eye rotation residual
}

#: The tool declarations a cell.yaml ``tool:`` section holds (:meth:`Cell.declared_tool`).
TOOL_KEYS = ["tcp_xyz_mm", "tcp_rpy_deg", "mass_kg", "com_mm"]

DEFAULT_INSTRUMENTS = {"tracker": {"kind": "laser_tracker", "mpe_um": 15.0, "mpe_um_per_m": 6.0}}


def notebook_for(step: str) -> str:
    """Path of the notebook that runs ``step``, relative to the repository root."""
    return f"notebooks/{step}.ipynb"
