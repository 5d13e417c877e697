"""Step 08: ISO 9283 validation of a calibration, before vs after, on poses it was not fitted to.

"You haven't calibrated until you've measured the result on poses you didn't use to fit the
model." This package runs the ISO 9283 tests of :mod:`calibkit.iso9283` on the test cube: it
takes the cell's 04_identify calibration, plans the largest test cube in the workspace of
interest, writes the test programmes, and measures before (nominal joint targets) vs after
(compensated ones) in the same tracker registration, so the difference is the model alone.

One module per concept; this package re-exports their public names
(``from calibkit.validate import X`` as before):

- ``conditions`` — :class:`Condition` (load and speed, §6.5–6.6), rated load, speed and
  acceleration.
- ``source`` — the calibration under test: :func:`calibration_from_cell` (the cell's
  04_identify), :func:`quick_identification` (stand-alone runs).
- ``cube`` — :func:`plan_test_cube`: the largest reachable, visible ISO cube (§6.8);
  :class:`Reachability`, :func:`dry_run`.
- ``programs`` — :func:`test_programs`, :func:`write_test_programs`: CSV, URScript, plan CSV.
- ``settling`` — :func:`settling_record`: the virtual cell's speed-dependent settling scenario.
- ``virtual`` — :class:`VirtualValidation`: pose, vAP, settling, path and drift tests on the
  virtual cell; what it can and cannot show.
- ``tables`` — before/after tables, :func:`validation_gap`, :func:`load_shift`.
- ``result`` — :class:`ValidationRun`: the step's result and verdict.
- ``registration`` — :func:`register_pose`: instrument to base from tool and target poses.
- ``ipa_cubes`` — :func:`ipa_iso_cubes`: the IPA UR10 "ISO cubes" real data.
- ``figures`` — the cube scene and the step's plots, :func:`save_figures`.
"""

from calibkit.validate.conditions import (RATED_JOINT_ACCEL, RATED_JOINT_SPEED, RATED_LOAD_KG,
                                          STANDARD_CONDITIONS, Condition)
from calibkit.validate.cube import (CubePlan, Reachability, default_workspace, dry_run,
                                    facing_rotation, plan_test_cube)
from calibkit.validate.figures import (cube_scene, plot_before_after, plot_clusters, plot_drift,
                                       plot_settling, save_figures)
from calibkit.validate.ipa_cubes import ipa_iso_cubes
from calibkit.validate.programs import test_programs, write_test_programs
from calibkit.validate.registration import register_pose
from calibkit.validate.result import NOTES, ValidationRun, instrument_sigma
from calibkit.validate.settling import SettlingModel, settling_record
from calibkit.validate.source import (IdentificationSource, calibration_from_cell,
                                      quick_identification)
from calibkit.validate.tables import (before_after_table, load_shift, pose_test_table,
                                      validation_gap)
from calibkit.validate.virtual import PathTest, PoseTest, VirtualValidation

__all__ = [
    "RATED_LOAD_KG", "RATED_JOINT_SPEED", "RATED_JOINT_ACCEL", "Condition", "STANDARD_CONDITIONS",
    "IdentificationSource", "quick_identification", "calibration_from_cell",
    "default_workspace", "facing_rotation", "Reachability", "CubePlan", "plan_test_cube",
    "dry_run", "test_programs", "write_test_programs", "SettlingModel", "settling_record",
    "PoseTest", "PathTest", "VirtualValidation", "pose_test_table", "before_after_table",
    "validation_gap", "load_shift", "NOTES", "instrument_sigma", "ValidationRun",
    "register_pose", "ipa_iso_cubes", "save_figures", "cube_scene", "plot_clusters",
    "plot_before_after", "plot_settling", "plot_drift",
]
