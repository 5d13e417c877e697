"""Mastering (step 01): encoder zeros from reference marks, circle-point analysis of single-joint
sweeps, comparison with the nominal model and with the previous mastering.

"Garbage mastering in, garbage parameters out": every later step measures *from* the encoder
zeros, so this step checks them first, with three tools in the order a commissioning engineer
uses them — reference marks (the only absolute zero check), circle-point analysis of
single-joint sweeps measured by a laser tracker, and the comparisons of the measured axes with
the nominal model and with the previous mastering. One module per concept; this package
re-exports their public names (``from calibkit.steps.master import X`` as before):

- ``geometry`` — lever arms of the joints at the tool point; the line geometry the others share.
- ``marks`` — reference-mark mastering (:class:`MasteringCheck`, :func:`mastering_from_marks`).
- ``sweeps`` — sweep planning, :func:`split_sweeps`.
- ``fits`` — circle and line fit of one sweep (:class:`CircleFit`, :class:`LineFit`).
- ``circle_point`` — :class:`AxisModel` and :func:`circle_point_analysis` (axes, common normals,
  measured MDH table); what an axis line can and cannot tell.
- ``nominal`` — :func:`compare_with_nominal`: axis and θ errors after a best-fit registration.
- ``shifts`` — :func:`zero_shifts`: zero changes since the previous mastering.
- ``results`` — the ``01_master`` result in and out (:func:`master_result`).
- ``session`` — the step over the cell's files: the input kinds (``marks``, ``sweeps``, read by
  :mod:`calibkit.io.mastering`), the sweep plan file, one mastering session (:func:`run`),
  the result (:func:`write`).
- ``figures`` — the sweep-circle plot and the 3D scene of the measured axes.

The virtual cell's side (its reference cartridge, motor replacement, corrections typed into
the controller, running the sweep plan) is the virtual operator
:mod:`calibkit.workflow.virtual.master`; nothing here imports the simulator.

Units: SI inside (m, rad); tables add mm / deg columns for reading.
"""

from calibkit.steps.master.circle_point import AxisModel, CirclePointResult, circle_point_analysis
from calibkit.steps.master.figures import plot_circles, scene_circles
from calibkit.steps.master.fits import (MIN_ARC_DEG, MIN_CIRCLE_POINTS, CircleFit, LineFit,
                                     fit_circle, fit_line)
from calibkit.steps.master.geometry import lever_arms
from calibkit.steps.master.marks import MasteringCheck, mastering_from_marks
from calibkit.steps.master.nominal import (DEFAULT_AXIS_TOL_DEG, DEFAULT_AXIS_TOL_MM,
                                        NominalComparison, compare_with_nominal)
from calibkit.steps.master.results import (after_service_summary, axis_model_from_result,
                                        baseline_from_result, has_sweeps, master_result,
                                        plan_from_result, sweeps_from_result)
from calibkit.steps.master.session import (MasterRun, marks_table, read_plan, run, session,
                                        sweeps_table, virtual_options, write, write_plan)
from calibkit.steps.master.shifts import ZeroShiftResult, zero_shifts
from calibkit.steps.master.sweeps import plan_sweeps, split_sweeps

# public in the flat module but never in __all__: kept for attribute access, not star-exported
from calibkit.steps.master.fits import MIN_TRAVEL_M as MIN_TRAVEL_M
from calibkit.steps.master.results import sweeps_to_arrays as sweeps_to_arrays
from calibkit.steps.master.sweeps import HELD_JOINT_TOL as HELD_JOINT_TOL

__all__ = [
    "MIN_CIRCLE_POINTS", "MIN_ARC_DEG", "DEFAULT_AXIS_TOL_DEG", "DEFAULT_AXIS_TOL_MM",
    "MasteringCheck", "CircleFit", "LineFit", "AxisModel", "CirclePointResult",
    "NominalComparison", "ZeroShiftResult",
    "lever_arms", "mastering_from_marks", "plan_sweeps", "split_sweeps", "fit_circle",
    "fit_line", "circle_point_analysis", "compare_with_nominal", "zero_shifts",
    "master_result", "axis_model_from_result", "sweeps_from_result", "plan_from_result",
    "baseline_from_result", "plot_circles", "scene_circles", "has_sweeps",
    "after_service_summary", "MasterRun", "run", "write", "write_plan", "read_plan",
    "session", "marks_table", "sweeps_table", "virtual_options",
]
