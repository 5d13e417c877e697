"""The calibration under test: the cell's 04_identify result, read from the cell folder.

The step validates the 04_identify result of the cell, rebuilt from its files
(:func:`calibration_from_cell`: ``steps/04_identify/calibrated_mdh.yaml`` and
``result.json``; the steps never import each other). The step validates *that* calibration,
so 04_identify is required (``cell.PREREQUISITES``); there is no private fallback. Stand-alone
uses without a cell (tests, benchmarks) make their own
(:func:`calibkit.workflow.virtual.validate.quick_identification`), and such a run cannot be
written into a cell. Its
instrument frame (``instrument2base``) is the registration of the tracker to the robot base
(which also fixes the base frame: the one the calibration defines), and its target offset
the measuring point on the tool.

Units: RMS figures in mm, payloads kg.
"""

from __future__ import annotations

from dataclasses import dataclass

from calibkit.core.errors import CellError


@dataclass
class IdentificationSource:
    """The calibration under test and where it comes from.

    Attributes
    ----------
    result : calibkit.core.identification.IdentificationResult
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


def calibration_from_cell(cell) -> IdentificationSource:
    """The calibration 08_validate validates: the cell's 04_identify result, read from its files.

    Rebuilt from ``steps/04_identify``: the calibrated model from its MDH export
    (``calibrated_mdh.yaml``), the compliance, payload, tracker registration and target offset
    from ``result.json`` (the steps do not import each other: the cell folder is the interface).

    Parameters
    ----------
    cell : calibkit.cell.Cell

    Returns
    -------
    IdentificationSource
        ``origin == "04_identify"``.

    Raises
    ------
    CellError
        04_identify has not been run (naming the notebook), or its result cannot be rebuilt.
    """
    from calibkit.cell import notebook_for

    step = "04_identify"
    res = cell.require(step, for_step="08_validate")
    try:
        d = res.data
        mdh = cell.step_dir(step) / d.get("files", {}).get("mdh", "calibrated_mdh.yaml")
        result = _rebuild(cell, d, mdh)
    except (KeyError, TypeError, ValueError, OSError) as e:
        raise CellError(f"The 04_identify result cannot be rebuilt ({type(e).__name__}: {e}).",
                        where=str(cell.step_dir(step)),
                        fix=f"re-run {notebook_for(step)}.") from None
    s = res.summary
    return IdentificationSource(result, "04_identify", _stat(s, "train_rms_mm"),
                                _stat(s, "validation_rms_mm"),
                                f"calibration from 04_identify ({result.level})")


def _rebuild(cell, d: dict, mdh):
    import numpy as np

    from calibkit.core.identification import IdentificationResult
    from calibkit.core.kinematics import load_model

    model = load_model(mdh)
    opt = d.get
    return IdentificationResult(
        level=d["level"], nominal=cell.model(), model=model, params=model.nominal_params,
        estimated=list(opt("params", {})), values=dict(opt("params", {})),
        std=dict(opt("std", {})), removed=dict(opt("removed", {})),
        correlated=opt("correlated", []), condition_number=float(opt("condition_number", 0.0)),
        singular_values=np.array([]), indices=opt("observability", {}),
        instrument2base=np.array(d["instrument2base"], float),
        target2tool=np.array(d["target2tool"], float),
        compliance=None if opt("compliance") is None else np.array(d["compliance"], float),
        payload_kg=float(opt("payload_kg", 0.0)),
        payload_com=np.array(opt("payload_com", [0.0, 0.0, 0.0]), float),
        target_rotation=None if opt("target_rotation") is None
        else np.array(d["target_rotation"], float),
        iterations=0, stop_reason="loaded from the cell", solve_seconds=0.0,
        train=opt("train", {}), sigma2=float("nan"), residuals=np.zeros((0, 1, 3)))
