"""The robot model the TCP and frames are taught with: nominal or calibrated, with compliance.

:class:`ControllerModel` is the controller's side: on the virtual cell the virtual operator
(:mod:`calibkit.workflow.virtual.tcp_frames`) jogs the *true* robot (pinocchio truth, its own
inverse kinematics) until the *true* tip touches the point within a jog accuracy and records
the controller's joint readings; the fits then use this model, so the TCP error honestly
includes the kinematic error. :func:`model_for_cell` takes 04_identify's calibration when it
ran, else the nominal model (with the reason).

Shapes and units: joint readings (N, n) rad / m; flange poses (N, 4, 4), m; compliance
rad/(N·m); accuracy mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibkit.core.errors import CalibkitError


@dataclass
class ControllerModel:
    """The robot model the fits use: nominal or calibrated, optionally with joint compliance.

    Attributes
    ----------
    model : KinematicModel
    source : str
        ``"nominal"`` or ``"calibrated (04_identify, level …)"``.
    compliance : (n,) array or None
        Joint compliance, rad/(N·m); the joints sit at ``q + c·τ_gravity(q)``.
    nominal : KinematicModel or None
        Model for the gravity torques (default ``model``).
    accuracy_mm : float or None
        Validation RMS of the model's positioning (04_identify), mm; None if unknown.
    payload_kg : float
    payload_com : (3,) array
    upstream : calibkit.cell.Result or None
        The 04_identify result used.
    notes : list of str
        Where the model came from (or why the nominal one is used).
    instrument2base : (4, 4) array or None
        The tracker frame found by the identification (a cross-check of the base registration).
    """

    model: object
    source: str = "nominal"
    compliance: np.ndarray | None = None
    nominal: object = None
    accuracy_mm: float | None = None
    payload_kg: float = 0.0
    payload_com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    upstream: object = None
    notes: list = field(default_factory=list)
    instrument2base: np.ndarray | None = None

    @property
    def calibrated(self) -> bool:
        return self.source != "nominal"

    def deflection(self, q):
        """Joint deflection c·τ(q) (N, n), rad, or zeros without compliance.

        τ is the gravity torque of :func:`calibkit.core.identification.gravity_torques` (the arm and the
        declared payload, pinocchio RNEA on the nominal model), with the pinocchio model built
        once per ControllerModel instead of once per call.
        """
        q = np.atleast_2d(np.asarray(q, float))
        if self.compliance is None:
            return np.zeros_like(q)
        return self.compliance * self._gravity(q)

    def _gravity(self, q):
        import pinocchio as pin

        if getattr(self, "_grav", None) is None:
            from calibkit.core.urdf import PinocchioChain

            chain = PinocchioChain((self.nominal or self.model).to_urdf_string(), tool_frame="tool")
            m = chain.model
            m.gravity = pin.Motion(np.array([0.0, 0.0, -9.81]), np.zeros(3))
            if self.payload_kg > 0:
                f = m.frames[chain.tool_fid]
                m.appendBodyToJoint(f.parentJoint, pin.Inertia(self.payload_kg, np.zeros(3),
                                                               np.zeros((3, 3))),
                                    f.placement * pin.SE3(np.eye(3), self.payload_com))
            self._grav = (chain, m, m.createData())
        chain, m, d = self._grav
        out = np.empty_like(q)
        for k, qa in enumerate(q):
            tau = pin.computeGeneralizedGravity(m, d, chain.configuration(qa))
            out[k] = [-tau[m.idx_vs[j]] for j in chain.joint_ids]
        return out

    def flange2base(self, q) -> np.ndarray:
        """Flange poses (N, 4, 4) at joint readings q (N, n), compliance applied."""
        q = np.atleast_2d(np.asarray(q, float))
        return self.model.fk(q + self.deflection(q) if self.compliance is not None else q)


def model_for_cell(cell) -> ControllerModel:
    """The model a cell's TCP and frames are taught with: calibrated if 04_identify ran.

    The calibration is read with :func:`calibkit.calibrated.calibration` (the calibrated MDH
    export in ``steps/04_identify``, compliance, payload, instrument frame); a result without
    that export falls back to its identified parameters ``data["params"]`` (name → value). The
    positioning accuracy is the hold-out RMS ``summary["validation_rms_mm"]``.

    Returns
    -------
    ControllerModel
        Nominal (``source == "nominal"``) when 04_identify has not run or cannot be read (the
        reason is in ``notes``).
    """
    nominal = cell.model()
    if not cell.has_result("04_identify"):
        return ControllerModel(nominal, "nominal", notes=["04_identify has not run: the nominal "
                                                          "model is used"])
    try:
        res = cell.read_result("04_identify")
    except CalibkitError as e:
        return ControllerModel(nominal, "nominal", notes=[f"04_identify is unreadable ({e.what})"])
    d, s = res.data, res.summary
    level = s.get("level") or d.get("level") or "?"
    acc = s.get("validation_rms_mm")
    acc = None if acc is None else float(acc)
    try:
        from calibkit.calibrated import calibration

        cal = calibration(cell)
        if cal.model.joint_names != nominal.joint_names:
            raise KeyError("joint names differ")
        return ControllerModel(cal.model, f"calibrated (04_identify, level {level})",
                               cal.compliance, nominal, acc, float(d["payload_kg"]),
                               np.asarray(d["payload_com"], float), res,
                               notes=["calibrated model from 04_identify's MDH export"],
                               instrument2base=np.asarray(d["instrument2base"], float))
    except (ImportError, CalibkitError, KeyError, TypeError, ValueError, OSError) as e:
        reason = f"{type(e).__name__}: {e}"
    params = d.get("params")
    if isinstance(params, dict):
        names = set(nominal.param_names)
        vals = {k: float(v) for k, v in params.items() if k in names and v is not None}
        if vals:
            comp = d.get("compliance")
            comp = (np.asarray(comp, float) if comp is not None and len(comp) == nominal.n_joints
                    else None)
            return ControllerModel(nominal.with_params(nominal.params_from_dict(vals)),
                                   f"calibrated (04_identify, level {level})", comp, nominal, acc,
                                   float(d.get("payload_kg") or 0.0),
                                   np.asarray(d.get("payload_com") or np.zeros(3), float), res,
                                   notes=["calibrated model from 04_identify's parameters"])
    return ControllerModel(nominal, "nominal", upstream=res, notes=[
        f"04_identify's calibrated model could not be read ({reason}): the nominal model is used"])
