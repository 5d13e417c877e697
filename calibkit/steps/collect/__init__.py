"""Step 03, Collect: the pose plan, the measurement files, the cleaned sets (``step.py``)."""
