"""Mastering (step 01): encoder zeros from reference marks, circle-point analysis of single-joint
sweeps, comparison with the nominal model and with the previous mastering.

"Garbage mastering in, garbage parameters out": every later step measures *from* the encoder
zeros, so this step checks them first, with three tools in the order a commissioning engineer
uses them — reference marks (the only absolute zero check), circle-point analysis of
single-joint sweeps measured by a laser tracker, and the comparisons of the measured axes with
the nominal model and with the previous mastering. One module per concept; this package
re-exports their public names (``from calibkit.mastering import X`` as before):

- ``geometry`` — lever arms of the joints at the tool point; the line geometry the others share.
- ``marks`` — reference-mark mastering (:class:`MasteringCheck`, :func:`mastering_from_marks`).
- ``virtual`` — the virtual cell's reference cartridge and scenario hooks (a motor replaced,
  corrections entered in the controller), :func:`open_virtual_cell`.
- ``sweeps`` — reference pose, sweep planning and measuring, :func:`split_sweeps`.
- ``fits`` — circle and line fit of one sweep (:class:`CircleFit`, :class:`LineFit`).
- ``circle_point`` — :class:`AxisModel` and :func:`circle_point_analysis` (axes, common normals,
  measured MDH table); what an axis line can and cannot tell.
- ``nominal`` — :func:`compare_with_nominal`: axis and θ errors after a best-fit registration.
- ``shifts`` — :func:`zero_shifts`: zero changes since the previous mastering.
- ``results`` — the ``01_master`` result in and out (:func:`master_result`), notebook helpers.
- ``figures`` — the sweep-circle plot and the 3D scene of the measured axes.

Units: SI inside (m, rad); tables add mm / deg columns for reading.
"""

from calibkit.mastering.circle_point import AxisModel, CirclePointResult, circle_point_analysis
from calibkit.mastering.figures import plot_circles, scene_circles
from calibkit.mastering.fits import (MIN_ARC_DEG, MIN_CIRCLE_POINTS, CircleFit, LineFit,
                                     fit_circle, fit_line)
from calibkit.mastering.geometry import lever_arms
from calibkit.mastering.marks import MasteringCheck, mastering_from_marks
from calibkit.mastering.nominal import (DEFAULT_AXIS_TOL_DEG, DEFAULT_AXIS_TOL_MM,
                                        NominalComparison, compare_with_nominal)
from calibkit.mastering.results import (after_service_summary, axis_model_from_result,
                                        baseline_from_result, has_sweeps, master_result,
                                        plan_from_result, store_raw_table, sweep_plan,
                                        sweeps_from_result)
from calibkit.mastering.shifts import ZeroShiftResult, zero_shifts
from calibkit.mastering.sweeps import (find_reference_pose, measure_sweeps, plan_sweeps,
                                       probe_sweep_ranges, split_sweeps)
from calibkit.mastering.virtual import (apply_zero_correction, open_virtual_cell,
                                        read_reference_marks, simulate_motor_replacement)

# public in the flat module but never in __all__: kept for attribute access, not star-exported
from calibkit.mastering.fits import MIN_TRAVEL_M as MIN_TRAVEL_M
from calibkit.mastering.results import sweeps_to_arrays as sweeps_to_arrays
from calibkit.mastering.sweeps import HELD_JOINT_TOL as HELD_JOINT_TOL

__all__ = [
    "MIN_CIRCLE_POINTS", "MIN_ARC_DEG", "DEFAULT_AXIS_TOL_DEG", "DEFAULT_AXIS_TOL_MM",
    "MasteringCheck", "CircleFit", "LineFit", "AxisModel", "CirclePointResult",
    "NominalComparison", "ZeroShiftResult",
    "lever_arms", "mastering_from_marks", "read_reference_marks", "apply_zero_correction",
    "simulate_motor_replacement", "open_virtual_cell", "find_reference_pose",
    "probe_sweep_ranges", "plan_sweeps", "measure_sweeps", "split_sweeps", "fit_circle",
    "fit_line", "circle_point_analysis", "compare_with_nominal", "zero_shifts",
    "master_result", "axis_model_from_result", "sweeps_from_result", "plan_from_result",
    "baseline_from_result", "plot_circles", "scene_circles", "store_raw_table", "sweep_plan",
    "has_sweeps", "after_service_summary",
]
