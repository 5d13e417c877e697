"""Warm-up and thermal drift (step 02): is the robot warm, and when will it be?

"A calibration is valid at the temperature it was taken." An arm grows as its motors and
gearboxes warm up — tenths of a millimetre at the tool over the first hour — so the guide's
order is *warm up, then calibrate warm* (or, failing that, model the drift). One module per
concept; this package re-exports their public names (``from calibkit.steps.warmup import X`` as
before):

- ``table`` — the drift table (``t``, ``pose``, ``tracker_x/y/z``, ``temperature_c``):
  :func:`check_drift_table`, :func:`temperature_celsius`, :data:`MIN_SAMPLES`.
- ``inputs`` — the input kinds of ``raw/02_warmup/`` (drift table, joint log + tracker stream,
  measurement log), registered on import.
- ``sources`` — a drift series from each kind of input (:func:`drift_table_from_streams`,
  :func:`drift_table_from_log`, :func:`analyse_log`) and :func:`analyse_inputs`, the step's
  analysis of its stored files; :func:`early_look`, :func:`warm_tolerances`.
- ``fits`` — :func:`fit_first_order` (:class:`FirstOrderFit`), :func:`fit_first_order_shared`
  (:class:`SharedFirstOrderFit`, one τ for every axis and pose), :func:`fit_linear_temperature`
  (:class:`LinearTemperatureFit`); model choice by Akaike's criterion.
- ``analysis`` — :func:`analyse_drift` (:class:`WarmupAnalysis`): the "warm" verdict, the time to
  warm, the recommendation.
- ``result`` — :func:`warmup_result` (what 02_warmup writes).
- ``figures`` — :func:`plot_drift`.
- ``logs`` — :func:`drift_from_log` (:class:`LogDrift`): expansion and trend in a real log
  without a repeated pose.

Units: SI inside (m, s, °C); tables add mm, µm, min for reading.
"""

from calibkit.steps.warmup.analysis import WarmupAnalysis, analyse_drift
from calibkit.steps.warmup.figures import plot_drift
from calibkit.steps.warmup.fits import (FirstOrderFit, LinearTemperatureFit, SharedFirstOrderFit,
                                   fit_first_order, fit_first_order_shared,
                                   fit_linear_temperature)
from calibkit.steps.warmup.logs import LogDrift, drift_from_log
from calibkit.steps.warmup.result import warmup_result
from calibkit.steps.warmup import inputs as _inputs  # noqa: F401  (registers the input kinds)
from calibkit.steps.warmup.sources import (analyse_inputs, analyse_log, drift_table_from_log,
                                      drift_table_from_streams, early_look, repeated_poses,
                                      warm_tolerances)
from calibkit.steps.warmup.table import MIN_SAMPLES, check_drift_table, temperature_celsius

# public in the flat module but never in __all__: kept for attribute access, not star-exported
from calibkit.steps.warmup.logs import MAX_PLAUSIBLE_EXPANSION as MAX_PLAUSIBLE_EXPANSION
from calibkit.steps.warmup.table import AXES as AXES

__all__ = ["FirstOrderFit", "SharedFirstOrderFit", "LinearTemperatureFit", "WarmupAnalysis",
           "LogDrift", "MIN_SAMPLES", "check_drift_table", "fit_first_order",
           "fit_first_order_shared", "fit_linear_temperature", "analyse_drift",
           "warmup_result", "plot_drift", "drift_from_log", "temperature_celsius",
           "analyse_inputs", "analyse_log", "drift_table_from_log", "drift_table_from_streams",
           "early_look", "repeated_poses", "warm_tolerances"]
