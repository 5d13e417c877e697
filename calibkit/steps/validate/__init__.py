"""Step 08: ISO 9283 validation of a calibration, before vs after, on poses it was not fitted to.

"You haven't calibrated until you've measured the result on poses you didn't use to fit the
model." This package runs the ISO 9283 tests of :mod:`calibkit.core.iso9283` on the test cube: it
takes the cell's 04_identify calibration, plans the largest test cube in the workspace of
interest, writes the test programmes, and measures before (nominal joint targets) vs after
(compensated ones) in the same tracker registration, so the difference is the model alone.

One module per concept; this package re-exports their public names
(``from calibkit.steps.validate import X`` as before):

- ``conditions`` — :class:`Condition` (load and speed, §6.5–6.6), rated load, speed and
  acceleration.
- ``source`` — the calibration under test: :func:`calibration_from_cell` (the cell's
  04_identify, read from its files).
- ``cube`` — :func:`plan_test_cube`: the largest reachable, visible ISO cube (§6.8);
  :class:`Reachability`.
- ``programs`` — :func:`write_iso_test` (``iso_test.csv``: every target with its nominal and
  compensated joint targets), :func:`test_programs`, :func:`write_test_programs`: CSV,
  URScript, plan CSV.
- ``kinds`` — the input kinds (the ISO 9283 logs, the IPA ISO-cube series).
- ``logs`` — :func:`validation_run`: the validation from the stored logs alone.
- ``measured`` — :class:`PoseTest`, :class:`PathTest`: what a test attained.
- ``step`` — the notebook's calls: :func:`plan`, :func:`write_programme`, :func:`analyse`.
- ``tables`` — before/after tables, :func:`validation_gap`, :func:`load_shift`.
- ``result`` — :class:`ValidationRun`: the step's result and verdict.
- ``registration`` — :func:`register_pose`: instrument to base from tool and target poses.
- ``ipa_cubes`` — :func:`ipa_iso_cubes`: the IPA UR10 "ISO cubes" real data.
- ``figures`` — the cube scene and the step's plots, :func:`save_figures`.
"""

from calibkit.core.iso9283.conditions import (RATED_JOINT_ACCEL, RATED_JOINT_SPEED, RATED_LOAD_KG,
                                          STANDARD_CONDITIONS, Condition)
from calibkit.steps.validate.cube import (CubePlan, Reachability, default_workspace, facing_rotation,
                                    plan_test_cube)
from calibkit.steps.validate.figures import (cube_scene, plot_before_after, plot_clusters, plot_drift,
                                       plot_settling, save_figures)
from calibkit.steps.validate.ipa_cubes import ipa_iso_cubes
from calibkit.steps.validate.programs import (iso_test_table, joint_targets, read_iso_test,
                                       test_programs, write_iso_test, write_test_programs)
from calibkit.steps.validate.registration import register_pose
from calibkit.steps.validate.result import NOTES, ValidationRun, instrument_sigma
from calibkit.steps.validate.source import IdentificationSource, calibration_from_cell
from calibkit.steps.validate.tables import (before_after_table, load_shift, pose_test_table,
                                      validation_gap)
from calibkit.steps.validate.measured import PathTest, PoseTest
from calibkit.steps.validate.logs import plan_from_log, validation_run
from calibkit.steps.validate import kinds as _kinds  # noqa: F401  (registers the input kinds)
from calibkit.steps.validate.step import (analyse, attained_scene, plan, rated_load, result_figures,
                                   result_tables,
                                   test_poses, verdict_line, write_programme)

__all__ = [
    "RATED_LOAD_KG", "RATED_JOINT_SPEED", "RATED_JOINT_ACCEL", "Condition", "STANDARD_CONDITIONS",
    "IdentificationSource", "calibration_from_cell",
    "default_workspace", "facing_rotation", "Reachability", "CubePlan", "plan_test_cube",
    "test_programs", "write_test_programs", "iso_test_table", "joint_targets", "read_iso_test",
    "write_iso_test", "plan_from_log", "validation_run", "analyse", "plan", "rated_load",
    "write_programme", "result_tables", "result_figures", "attained_scene", "verdict_line", "test_poses",
    "PoseTest", "PathTest", "pose_test_table", "before_after_table",
    "validation_gap", "load_shift", "NOTES", "instrument_sigma", "ValidationRun",
    "register_pose", "ipa_iso_cubes", "save_figures", "cube_scene", "plot_clusters",
    "plot_before_after", "plot_settling", "plot_drift",
]
