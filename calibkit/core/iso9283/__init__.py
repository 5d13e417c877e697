"""ISO 9283:1998 performance criteria of industrial robots: the test set-up and the characteristics.

One function per characteristic, named after the standard, with its clause:

====================================================  ========  ===============================
function                                              clause    characteristic
====================================================  ========  ===============================
:func:`pose_accuracy_ap`                              7.2.1     AP_p, AP_x/y/z, AP_a/b/c
:func:`pose_repeatability_rp`                         7.2.2     RP_l = l̄ + 3 S_l, RP_a/b/c = ±3 S
:func:`multidirectional_pose_accuracy_variation_vap`  7.3       vAP_p, vAP_a/b/c
:func:`distance_accuracy_ad`                          7.4.2     AD_p, AD_x/y/z, AD_a/b/c
:func:`distance_repeatability_rd`                     7.4.3     RD_p = ±3 S_D (and per axis)
:func:`pose_stabilization_time`                       7.5       t (s) into the limit band
:func:`pose_overshoot`                                7.6       OV (m)
:func:`drift_of_pose_characteristics`                 7.7       dAP, dRP
:func:`path_accuracy_at`                              8.2       AT_p (and per-plane deviations)
:func:`path_repeatability_rt`                         8.3       RT_l = max (l̄_i + 3 S_l,i)
:func:`corner_deviations_cr_co`                       8.5       CR, CO
:func:`path_velocity_characteristics`                 8.6       AV, RV, FV (%, m/s)
====================================================  ========  ===============================

Every function takes SI values (m, rad, s) and returns SI values in a plain dict; the tables
(:func:`pose_characteristics_table`) show mm and degrees. The clause numbers are those of
ISO 9283:1998 as commonly cited; check them against the customer's copy of the standard. Where
the standard leaves room, each module's docstring says how it was read; the known answers the
tests check (``tests/test_iso9283.py``) are there too.

One module per concept; this package re-exports their public names
(``from calibkit.core.iso9283 import X`` as before):

- ``cube`` — :class:`TestCube` (§6.8: the cube, its measuring plane, P1–P5, the paths),
  :func:`largest_test_cube`, :func:`pose_sequence`, the cycle constants.
- ``program`` — the test programme as a table, CSV and URScript.
- ``deviations`` — :func:`orientation_deviations` (a, b, c) and the input checks the
  characteristics share.
- ``pose`` — AP, RP, vAP and drift (§7.2, 7.3, 7.7).
- ``distance`` — AD, RD (§7.4).
- ``stabilization`` — stabilisation time and overshoot (§7.5, 7.6).
- ``path`` — AT, RT in the planes normal to the command path (§8.2, 8.3).
- ``corners`` — CR, CO (§8.5).
- ``velocity`` — AV, RV, FV (§8.6).
- ``tables`` — :func:`pose_characteristics_table`.
"""

from calibkit.core.iso9283.corners import corner_deviations_cr_co
from calibkit.core.iso9283.cube import (CORNERS, PATH_CYCLES, POSE_CYCLE, POSE_CYCLES, TestCube,
                                   largest_test_cube, pose_sequence)
from calibkit.core.iso9283.deviations import orientation_deviations
from calibkit.core.iso9283.distance import distance_accuracy_ad, distance_repeatability_rd
from calibkit.core.iso9283.path import (normal_plane_intersections, path_accuracy_at,
                                   path_repeatability_rt)
from calibkit.core.iso9283.pose import (drift_of_pose_characteristics,
                                   multidirectional_pose_accuracy_variation_vap, pose_accuracy_ap,
                                   pose_repeatability_rp)
from calibkit.core.iso9283.program import program_csv, program_table, program_urscript
from calibkit.core.iso9283.stabilization import pose_overshoot, pose_stabilization_time
from calibkit.core.iso9283.tables import pose_characteristics_table
from calibkit.core.iso9283.velocity import path_speeds, path_velocity_characteristics

__all__ = [
    "POSE_CYCLE", "POSE_CYCLES", "PATH_CYCLES", "CORNERS", "TestCube", "largest_test_cube",
    "pose_sequence", "program_table", "program_csv", "program_urscript",
    "orientation_deviations", "pose_accuracy_ap", "pose_repeatability_rp",
    "multidirectional_pose_accuracy_variation_vap", "distance_accuracy_ad",
    "distance_repeatability_rd", "pose_stabilization_time", "pose_overshoot",
    "drift_of_pose_characteristics", "normal_plane_intersections", "path_accuracy_at",
    "path_repeatability_rt", "corner_deviations_cr_co", "path_speeds",
    "path_velocity_characteristics", "pose_characteristics_table",
]
