"""Step 04, Identify: the step glue (``step.py``) over :mod:`calibkit.core.identification`."""
