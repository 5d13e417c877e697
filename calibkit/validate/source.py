"""The calibration under test: the cell's 04_identify result, or a stand-alone quick one.

The step validates the 04_identify result of the cell, rebuilt with
:func:`calibkit.identify_step.calibration` (:func:`calibration_from_cell`). The step
validates *that* calibration, so 04_identify is required (``cell.PREREQUISITES``); there is
no private fallback. Stand-alone uses without a cell (tests, benchmarks) make their own
with :func:`quick_identification`, and such a run cannot be written into a cell. Its
instrument frame (``instrument2base``) is the registration of the tracker to the robot base
(which also fixes the base frame: the one the calibration defines), and its target offset
the measuring point on the tool.

Units: RMS figures in mm, payloads kg.
"""

from __future__ import annotations

from dataclasses import dataclass

from calibkit.errors import CellError
from calibkit.validate.conditions import RATED_LOAD_KG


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
