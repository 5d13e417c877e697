"""Step 06 (notebook 06_payload): the model it uses and the record it writes.

:func:`model_for_step` takes the calibrated model of step 04 when it has run (payload inertia
is sensitive to kinematic errors of a milliradian) and its identified compliance;
:func:`step_record` builds ``(summary, data, arrays)`` for ``cell.write_result("06_payload",
...)``.
"""

from __future__ import annotations

import numpy as np

from calibkit.payload.deflection import typical_compliance
from calibkit.payload.formats import controller_formats
from calibkit.payload.ft import FTPayloadResult
from calibkit.payload.inertia import InertialParameters
from calibkit.payload.torque import PayloadResult


def model_for_step(cell) -> dict:
    """The kinematic model step 06 should use, from the cell.

    The calibrated model of step 04 when it has run (its MDH export, read with
    :func:`calibkit.identify_step.calibration`) — payload inertia is sensitive to kinematic
    errors of a milliradian — else the nominal model. The joint compliance identified in step
    04 when it has one, else :func:`typical_compliance`.

    Returns
    -------
    dict
        ``model``, ``source`` (text), ``compliance`` (n,), ``compliance_source`` (text).
    """
    from calibkit.errors import CalibkitError

    model = cell.model()
    out = {"model": model, "source": "nominal model",
           "compliance": typical_compliance(model),
           "compliance_source": "typical values for a 10 kg-class arm"}
    if not cell.has_result("04_identify"):
        return out
    try:
        from calibkit.identify_step import calibration

        cal = calibration(cell)
    except (CalibkitError, KeyError, TypeError, ValueError, OSError):
        # an unreadable upstream result is reported by `calibkit status`; fall back to nominal
        out["source"] = "nominal model (the 04_identify result could not be read)"
        return out
    if list(cal.model.joint_names) == list(model.joint_names):
        out["model"] = cal.model
        out["source"] = f"calibrated in step 04 (level {cal.level})"
        if cal.compliance is not None and np.all(np.isfinite(cal.compliance)):
            out["compliance"] = np.asarray(cal.compliance, float)
            out["compliance_source"] = "identified in step 04"
    return out


def step_record(result: PayloadResult | None, ft: FTPayloadResult | None = None,
                design=None, deflection: dict | None = None, model_source: str = "",
                declared: InertialParameters | None = None,
                compliance_source: str = "") -> tuple[dict, dict, dict]:
    """``(summary, data, arrays)`` for ``cell.write_result("06_payload", ...)``.

    Parameters
    ----------
    result : PayloadResult or None
        The joint-torque identification (None: F/T only).
    ft : FTPayloadResult, optional
    design : calibkit.excitation.ExcitationDesign, optional
    deflection : dict, optional
        :func:`deflection_effect` output for ``declared``.
    model_source, compliance_source : str
    declared : InertialParameters, optional
    """
    summary, data, arrays = {}, {"model_source": model_source}, {}
    if result is not None:
        summary.update(result.summary())
        data.update(result.to_data())
        arrays.update(result.arrays())
    elif ft is not None:
        summary.update({"mass_kg": ft.params.mass, "com_mm": (ft.params.com * 1e3).tolist(),
                        "mass_std_kg": ft.mass_std,
                        "com_std_mm": (ft.com_std * 1e3).tolist(), "method": "ft"})
        data.update({"params": ft.params.to_dict(), "formats": controller_formats(ft.params)})
    if design is not None:
        summary["trajectory_s"] = design.trajectory.duration_s
        data["trajectory"] = design.trajectory.to_dict()
        data["trajectory_summary"] = design.summary()
        data["limits"] = design.limits.to_dict()
    if ft is not None:
        summary.update({"ft_mass_kg": ft.params.mass,
                        "ft_com_mm": (ft.params.com * 1e3).tolist()})
        data["ft"] = ft.to_data()
    if deflection is not None and declared is not None:
        data["deflection"] = {"declared_mass_kg": declared.mass,
                              "declared_com_mm": (declared.com * 1e3).tolist(),
                              "max_error_mm": float(np.max(deflection["error_mm"])),
                              "error_mm": np.asarray(deflection["error_mm"]).tolist(),
                              "deflection_mm": np.asarray(deflection["deflection_mm"]).tolist(),
                              "compliance_source": compliance_source}
        summary["wrong_payload_error_mm"] = float(np.max(deflection["error_mm"]))
    return summary, data, arrays
