"""Pose planning for kinematic identification: feasible candidates, observability-optimal
selection, an accuracy forecast before measuring, and a hold-out validation plan.

A tracker day is expensive, so the plan should reach the target accuracy with as few poses as
possible, and the engineer should know before measuring what accuracy the plan can deliver.
The planner uses only what a commissioning engineer knows before the first measurement: the
robot's **nominal** model, a **rough** position of the instrument (a tape measurement of the
tracker head relative to the robot base, a few cm) and a rough target offset on the tool (a few
mm), plus the instrument's published error model. It never looks at a virtual cell's truth.

One module per concept; this package re-exports their public names
(``from calibkit.steps.collect.poses import X`` as before):

- ``instruments`` — :class:`TrackerSetup`, :class:`CameraSetup`: rough placement, σ, sight.
- ``feasibility`` — joint limits, floor, capsule self-collision, line of sight
  (:class:`CollisionModel`, :func:`check_poses`, :data:`REASONS`); :func:`candidate_poses`.
- ``design`` — :class:`IdentificationDesign`: the unknowns, their Jacobian, the noise.
- ``robot_noise`` — :class:`RobotNoise` and its estimates from a repeatability test.
- ``selection`` — :func:`select_poses`: greedy, Fedorov exchange, DETMAX; D / A / I criteria.
- ``forecasting`` — :func:`forecast`: predicted error map, RMS and p95, validation RMS.
- ``travel`` — :func:`order_for_travel`, :func:`path_is_free`: visiting order, free moves.
- ``plan`` — :func:`plan_poses` and the :class:`PosePlan` it returns (CSV, URScript export).
- ``holdout`` — :func:`holdout_poses`; ISO 9283 cube points and poses.
- ``plan_csv`` — :func:`write_plan_csv`, :func:`read_plan_csv`: the plan file format.
"""

from calibkit.steps.collect.poses.design import IdentificationDesign
from calibkit.core.feasibility import (REASONS, Candidates, CollisionModel, candidate_poses,
                                        check_poses, segment_distance)
from calibkit.steps.collect.poses.forecasting import Forecast, forecast
from calibkit.steps.collect.poses.holdout import (holdout_poses, iso_cube_points, iso_cube_poses,
                                    min_joint_distance)
from calibkit.steps.collect.poses.instruments import CameraSetup, TrackerSetup
from calibkit.steps.collect.poses.plan import PosePlan, plan_poses
from calibkit.io.plan_csv import PLAN_CSV_MAGIC, read_plan_csv, write_plan_csv
from calibkit.steps.collect.poses.robot_noise import (RobotNoise, joint_repeatability_std,
                                        point_repeatability_std)
from calibkit.steps.collect.poses.selection import Selection, select_poses
from calibkit.steps.collect.poses.travel import order_for_travel, path_is_free

__all__ = [
    "TrackerSetup", "CameraSetup", "CollisionModel", "Candidates", "IdentificationDesign",
    "Selection", "Forecast", "PosePlan", "REASONS", "segment_distance", "check_poses",
    "candidate_poses", "select_poses", "forecast", "plan_poses", "holdout_poses",
    "min_joint_distance", "iso_cube_points", "iso_cube_poses", "order_for_travel",
    "path_is_free", "RobotNoise", "point_repeatability_std", "joint_repeatability_std",
    "write_plan_csv", "read_plan_csv", "PLAN_CSV_MAGIC",
]
