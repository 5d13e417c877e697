"""Hand-eye calibration (step 07): where the camera is on the flange (eye-in-hand) or in the cell
(eye-to-hand), from robot poses and board poses.

X is ``cam2flange`` (eye-in-hand) or ``cam2base`` (eye-to-hand), Y the board's place
(``target2base`` / ``target2flange``); ``data`` has the frames, directions and loop equations.

One module per concept, in the order :func:`calibrate_handeye` runs them; this package
re-exports their public names (``from calibkit.steps.handeye import X`` as before):

- ``data`` — setups and the names of X and Y, :func:`check_inputs` (shapes, rotations, units,
  alignment), :func:`relative_motions` (A X = X B), the small SE(3) tools the others share
  (:func:`rotation_angle_deg`, :func:`transform_error`).
- ``diagnostics`` — :func:`diagnose_motions`: rotation diversity of the motions, degenerate
  sets and what exactly they leave undetermined; :func:`require_observable`.
- ``conventions`` — :func:`check_conventions`: which directions of the inputs make the data
  consistent, and whether images and robot poses are shifted against each other.
- ``outliers`` — :func:`screw_congruence`, :func:`reject_outliers`: poses whose motions break
  the screw invariants.
- ``solvers`` — the OpenCV closed forms (:func:`solve_opencv`, :func:`closed_form`), each
  checked and scored by :func:`loop_residuals`.
- ``refinement`` — :func:`refine`: nonlinear least squares over X, Y and each robot pose's
  error, with the covariance of X; :func:`robot_sigma_from_accuracy`. Its engine ``bundle``:
  sparse bundle adjustment (analytic Jacobians, Schur complement on the per-view blocks,
  robust loss, variance components estimated from the data).
- ``robot_errors`` — :func:`kinematic_prior`: the robot's systematic pose error as kinematic
  parameter errors (joint readings + model), estimated with X and Y.
- ``holdout`` — :func:`kfold_loop_error`: the k-fold hold-out loop error of the refinement and
  of every closed form on the same folds (:class:`HoldoutResult`).
- ``planning`` — :func:`plan_views` (joint poses that show the board from diverse
  orientations), :func:`recommend_views` (the next views that shrink X's uncertainty most).
- ``sessions`` — :class:`HandEyeSession` (joint readings and images as exported),
  :func:`store_session` (into the cell's ``raw/``).
- ``step`` — :func:`calibrate_handeye`, the whole step, and its :class:`HandEyeResult`.
- ``datasets`` — real data: :func:`figaroh_ur10_handeye`, :func:`ipa_handeye`.
- ``files`` — the step's input kinds (``raw/07_handeye/``: poses, images, intrinsics) and
  :func:`assemble` (images paired with poses by file name); ``config`` — the board and setup
  from ``cell.yaml``; ``workflow`` — :func:`run_step` / :func:`write_step` (notebook 07).

Units: SI inside (m, rad); tables and summaries add mm / deg (the key or column says which).
"""

from calibkit.steps.handeye.conventions import ConventionCheck, check_conventions
from calibkit.steps.handeye.data import (SETUPS, check_inputs, relative_motions, rotation_angle_deg,
                                   transform_error)
from calibkit.steps.handeye.datasets import figaroh_ur10_handeye, ipa_handeye
from calibkit.steps.handeye.diagnostics import MotionDiagnostics, diagnose_motions, require_observable
from calibkit.steps.handeye.outliers import OutlierReport, reject_outliers, screw_congruence
from calibkit.steps.handeye.planning import plan_views, recommend_views
from calibkit.steps.handeye.refinement import (INTRINSIC_NAMES, RefineResult, refine,
                                         robot_sigma_from_accuracy)
from calibkit.steps.handeye.holdout import HoldoutResult, kfold_loop_error
from calibkit.steps.handeye.robot_errors import kinematic_prior
from calibkit.steps.handeye.sessions import HandEyeSession, store_session
from calibkit.steps.handeye.solvers import (ALL_METHODS, HAND_EYE_METHODS, ROBOT_WORLD_METHODS,
                                      MethodResult, closed_form, loop_residuals, solve_opencv)
from calibkit.steps.handeye.step import HandEyeResult, calibrate_handeye
from calibkit.steps.handeye.config import board_for_cell, set_handeye, setup_for_cell
from calibkit.steps.handeye.files import HandEyeViews, assemble
from calibkit.steps.handeye.workflow import HandEyeRun, run_step, write_step

__all__ = [
    "SETUPS", "INTRINSIC_NAMES", "HAND_EYE_METHODS", "ROBOT_WORLD_METHODS", "ALL_METHODS",
    "check_inputs", "relative_motions", "MotionDiagnostics", "diagnose_motions",
    "require_observable", "ConventionCheck", "check_conventions", "screw_congruence",
    "OutlierReport", "reject_outliers", "MethodResult", "closed_form", "solve_opencv",
    "loop_residuals", "RefineResult", "refine", "recommend_views", "plan_views",
    "HandEyeResult", "calibrate_handeye", "HandEyeSession", "rotation_angle_deg",
    "figaroh_ur10_handeye", "ipa_handeye", "store_session", "robot_sigma_from_accuracy",
    "transform_error", "board_for_cell", "set_handeye", "setup_for_cell", "HandEyeViews",
    "assemble", "HandEyeRun", "run_step", "write_step", "HoldoutResult", "kfold_loop_error",
    "kinematic_prior",
]
