"""Kinematic identification: Levenberg–Marquardt on the analytic identification Jacobian.

The unknowns are the model parameters of the chosen level, the instrument frame
(``instrument2base``, 6 DoF, started from a closed-form Kabsch registration) and the target
points' offsets on the tool (3 per point). Measurement residuals are, per pose and point::

    e = tool2base(q) · target_k  −  instrument2base · p_measured        (m, base frame)

weighted by the instrument's stated standard deviation. Parameters that these poses cannot
tell apart are removed first (:func:`calibkit.core.observability.identifiable_subset`), with a
reason each. scipy's ``least_squares`` does the iterations (MINPACK LM, or trust-region with a
robust loss); calibkit supplies the residual and the analytic Jacobian.

Levels
------
``frames``   instrument frame + target offsets only (registration; the nominal model's accuracy)
``offsets``  + joint zero offsets (θ of revolute joints, d of prismatic ones)
``full``     + every MDH / Hayati parameter
``full+compliance`` + one compliance per joint: the joint deflects by c_i · τ_i, τ the gravity
             torque of the arm and the declared payload (pinocchio RNEA on the nominal model)

One module per concept; this package re-exports their names (``from calibkit.core.identification import X``
as before):

- ``levels`` — :data:`LEVELS`, :func:`level_parameters`, :func:`describe_param`, the instrument
  and target-frame unknowns, :func:`not_selected` (the PRESS reason).
- ``stats`` — :func:`position_error_stats`, :func:`orientation_error_stats`.
- ``compliance`` — :func:`gravity_torques` (pinocchio RNEA, payload as a point mass).
- ``checks`` — input checks (joint names, NaN, pose count, units, spread).
- ``registration`` — :func:`closed_form_registration`, the start of the frames.
- ``problem`` — the private ``_Problem`` (unknowns, weights, start); its stages are mixins:
  ``residuals`` (weighted residual, analytic Jacobian), ``weights`` (variance components),
  ``selection`` (rank test, PRESS selection), ``solver`` (frames pre-fit, prior, LM solve) and
  ``result`` (:class:`IdentificationResult`, and the covariance / outliers at the solution).
- ``api`` — :func:`identify`.
- ``evaluate`` — :func:`identify_and_evaluate` (training and hold-out sets, nominal beside),
  :func:`cross_validate`.
- ``tables`` — :func:`format_table`, :func:`format_summary`.
- ``priors`` — tolerance priors (MAP identification): :func:`~calibkit.core.identification.priors.resolve_priors`,
  the per-parameter prior σ, the data share 1 − σ²_post/σ²_prior.
- ``tree`` — :func:`~calibkit.core.identification.tree.identify_tree`: several branches (arms, targets)
  sharing a trunk in one fit.
"""

from calibkit.core.identification.api import identify
from calibkit.core.identification.checks import _check_data as _check_data
from calibkit.core.identification.checks import _check_joint_names as _check_joint_names
from calibkit.core.identification.compliance import gravity_torques
from calibkit.core.identification.evaluate import cross_validate, identify_and_evaluate
from calibkit.core.identification.levels import (DEFAULT_POINT_STD, DEFAULT_ROT_STD, INSTRUMENT_PARAMS, LEVELS,
                                      NOT_SELECTED_REASON, TARGET_ROTATION_PARAMS, describe_param,
                                      level_parameters, not_selected)
from calibkit.core.identification.levels import _is_prismatic as _is_prismatic
from calibkit.core.identification.levels import _model_unknowns as _model_unknowns
from calibkit.core.identification.problem import _Problem as _Problem
from calibkit.core.identification.registration import closed_form_registration
from calibkit.core.identification.residuals import _cross_columns as _cross_columns
from calibkit.core.identification.residuals import _delta_and_jac as _delta_and_jac
from calibkit.core.identification.residuals import _so3_inverse_jacobians as _so3_inverse_jacobians
from calibkit.core.identification.result import IdentificationResult
from calibkit.core.identification.solver import _embed as _embed
from calibkit.core.identification.solver import _solve as _solve
from calibkit.core.identification.stats import orientation_error_stats, position_error_stats
from calibkit.core.identification.tables import format_summary, format_table
from calibkit.core.identification.tree import TreeResult, identify_tree
from calibkit.core.identification.weights import _combined_weights as _combined_weights
from calibkit.core.identification.weights import _default_rot_std as _default_rot_std
from calibkit.core.identification.weights import _default_std as _default_std
from calibkit.core.identification.weights import _weights_differ as _weights_differ

__all__ = [
    "LEVELS", "INSTRUMENT_PARAMS", "TARGET_ROTATION_PARAMS", "DEFAULT_POINT_STD",
    "DEFAULT_ROT_STD", "NOT_SELECTED_REASON", "IdentificationResult", "identify",
    "identify_and_evaluate", "cross_validate", "level_parameters", "describe_param",
    "not_selected", "position_error_stats", "orientation_error_stats", "gravity_torques",
    "closed_form_registration", "format_table", "format_summary", "identify_tree", "TreeResult",
]
