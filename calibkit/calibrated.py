"""The cell's kinematic calibration as the later steps read it: step 04's result files.

A neutral module (no step imports another step): it reads ``steps/04_identify/result.json``
and the calibrated model it exports (``data.files.mdh``, an MDH YAML in the step folder), and
nothing else. Steps 05-08 call :func:`calibration` instead of importing the identify step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Calibration", "calibration", "IDENTIFY_STEP"]

IDENTIFY_STEP = "04_identify"


@dataclass
class Calibration:
    """What step 04 left for the later steps.

    Attributes
    ----------
    model : calibkit.core.kinematics.KinematicModel
        The calibrated model (its MDH export).
    level : str
        The identification level chosen (``"full"`` …).
    compliance : (n,) array or None
        Joint compliance identified with it, rad/(N·m); None when not identified.
    data : dict
        The whole ``data`` of the result (frames, parameters, standard deviations).
    """

    model: object
    level: str
    compliance: np.ndarray | None
    data: dict


def calibration(cell) -> Calibration | None:
    """Step 04's calibration of the cell, or None when that step has no result.

    Raises
    ------
    CalibkitError
        The result exists but its model file cannot be read (``calibkit status`` says why).
    """
    from calibkit.core.kinematics import load_model

    if not cell.has_result(IDENTIFY_STEP):
        return None
    d = cell.read_result(IDENTIFY_STEP).data
    model = load_model(cell.step_dir(IDENTIFY_STEP) / d["files"]["mdh"])
    comp = d.get("compliance")
    return Calibration(model=model, level=str(d.get("level", "")),
                       compliance=None if comp is None else np.asarray(comp, float), data=d)
