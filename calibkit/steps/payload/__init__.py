"""Payload identification (step 06): mass, centre of mass and inertia of the tool at the flange.

Two routes, as on the shop floor: **joint torques along an excitation trajectory** (KUKA *Load
Data Determination*, ABB *LoadIdentify*), physically consistent by construction (a
log-Cholesky-parametrised pseudo-inertia, Rucker & Wensing 2022), and **a wrist force/torque
sensor at ≥ 4 static poses** (the UR approach). Results convert to what the controllers take.
One module per concept; this package re-exports their public names (``from calibkit.steps.payload
import X`` as before):

- ``inertia`` — :class:`InertialParameters` (mass, CoM, inertia; φ in pinocchio's order) and
  their physical consistency; :data:`PHI_NAMES`, :data:`PARAMETER_NAMES`,
  :class:`PayloadWarning`.
- ``formats`` — :func:`kuka_load_data`, :func:`abb_loaddata`, :func:`ur_payload`,
  :func:`urdf_inertial`, :func:`controller_formats`.
- ``dynamics`` — :class:`RobotDynamics` (pinocchio dynamics with a payload slot, the payload
  regressor), :func:`friction_regressor`.
- ``joint_logs`` — the joint-log CSV (:data:`JOINT_LOG_MAGIC`, :func:`joint_log_csv`,
  :func:`joint_log_to_csv`, :func:`read_joint_log`, :func:`store_joint_log`),
  :func:`merge_joint_logs`, :func:`torques_from_currents`.
- ``signals`` — :func:`filter_and_differentiate` (:class:`FilteredSamples`): filtering,
  differentiation, decimation, saturation; aligning two runs.
- ``solve`` — the log-Cholesky weighted least squares, its covariance and excitation status.
- ``torque`` — :func:`identify_payload` (``"known"`` / ``"difference"``), :class:`PayloadResult`.
- ``ft`` — :func:`identify_payload_ft` (:class:`FTPayloadResult`), :func:`ft_pose_plan`.
- ``deflection`` — :func:`deflection_effect` of a wrongly declared payload,
  :func:`typical_compliance`.
- ``limits`` — :class:`ExcitationLimits` and the pose helpers shared with
  :mod:`calibkit.steps.payload.excitation` (which imports this package, never the other way round).
- ``files`` — the step's input kinds (``loaded_log``, ``unloaded_log``, ``ft_log``,
  ``drives``; registered on import), :func:`read_log`, :func:`read_ft`,
  :func:`static_wrenches`, :func:`torque_constants`.
- ``step`` — :func:`model_for_step`, :func:`declaration`, :func:`run` (the analysis of the
  logs in ``raw/06_payload/``), :func:`step_record` / :func:`record` (what 06_payload writes).

Frames: the payload is expressed in the model's tool frame, which is the mounting flange for
the built-in models (UR ``tool0``, KUKA ``FLANGE``, ABB ``tool0``). SI units throughout
(kg, m, kg·m², N, N·m, s); the controller formats convert to their own units (mm, degrees).
"""

from calibkit.steps.payload.deflection import deflection_effect, typical_compliance
from calibkit.steps.payload.dynamics import RobotDynamics, friction_regressor
from calibkit.steps.payload.formats import (abb_loaddata, controller_formats, kuka_load_data,
                                      ur_payload, urdf_inertial)
from calibkit.steps.payload.ft import FTPayloadResult, ft_pose_plan, identify_payload_ft
from calibkit.steps.payload.inertia import PARAMETER_NAMES, PHI_NAMES, InertialParameters, PayloadWarning
from calibkit.steps.payload.joint_logs import (JOINT_LOG_MAGIC, joint_log_csv, joint_log_to_csv,
                                         merge_joint_logs, read_joint_log, store_joint_log,
                                         torques_from_currents)
from calibkit.steps.payload.signals import FilteredSamples, filter_and_differentiate
from calibkit.steps.payload.files import read_ft, read_log, static_wrenches, torque_constants
from calibkit.steps.payload.step import (consistency_table, declaration, formats_table,
                                   logged_trajectory, model_for_step, record, run, step_record,
                                   verdicts)
from calibkit.steps.payload.torque import PayloadResult, identify_payload

# public in the flat module but never in __all__: kept for attribute access, not star-exported
from calibkit.steps.payload.inertia import DEFAULT_GRAVITY as DEFAULT_GRAVITY
from calibkit.steps.payload.inertia import PARAMETER_UNITS as PARAMETER_UNITS

__all__ = [
    "PHI_NAMES", "PARAMETER_NAMES", "InertialParameters", "PayloadWarning", "RobotDynamics",
    "friction_regressor", "kuka_load_data", "abb_loaddata", "ur_payload", "urdf_inertial",
    "controller_formats", "JOINT_LOG_MAGIC", "joint_log_csv", "joint_log_to_csv",
    "store_joint_log", "read_joint_log", "model_for_step", "step_record",
    "merge_joint_logs", "torques_from_currents", "FilteredSamples", "filter_and_differentiate",
    "PayloadResult", "identify_payload", "FTPayloadResult", "identify_payload_ft",
    "ft_pose_plan", "deflection_effect", "typical_compliance", "read_log", "read_ft",
    "static_wrenches", "torque_constants", "declaration", "run", "record", "verdicts", "logged_trajectory",
    "consistency_table", "formats_table",
]

from calibkit.steps.payload import files as _files  # noqa: E402

_files._register()
