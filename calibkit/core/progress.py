"""Progress bars for long work, shared by the steps, the simulator and the workflow.

``tqdm.auto``: a widget in Jupyter, text in a terminal; silent in CI (``$CI``), in smoke mode
(``$CALIBKIT_SMOKE=1``) and when not enabled, so test logs and executed notebooks stay clean.
"""

from __future__ import annotations

import os

__all__ = ["progress_bar"]


def progress_bar(total: int, desc: str, enabled: bool = True):
    """A progress bar over ``total`` items labelled ``desc`` (use as a context manager)."""
    from tqdm.auto import tqdm

    quiet = ((not enabled) or bool(os.environ.get("CI"))
             or os.environ.get("CALIBKIT_SMOKE", "").strip() == "1")
    return tqdm(total=total, desc=desc, disable=quiet, leave=False)
