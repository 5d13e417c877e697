"""What the virtual cell's engineer knows before measuring: a tape measurement of the tracker.

:func:`tape_measured_tracker` plays the tape measure: the virtual tracker's true placement plus
3 cm of random error (tracker head) and 3 mm (SMR on the tool). The planner only ever sees
this, never the truth; identification never uses it at all.
"""

from __future__ import annotations

import numpy as np

__all__ = ["tape_measured_tracker"]


def tape_measured_tracker(model, seed: int, tape_sigma_m: float = 0.03,
                          offset_sigma_m: float = 0.003) -> dict:
    """``position_m``, ``target_offset_m``, ``target_normal`` (lists, m) of the virtual tracker
    of seed ``seed``, as a tape measure gives them (rng ``seed + 1000``)."""
    from calibkit.sim import VirtualCell

    vc = VirtualCell(model, seed=seed)
    rng = np.random.default_rng(seed + 1000)
    t2b, s2t = vc.tracker.tracker2base, vc.tracker.target2tool
    return {"position_m": (t2b[:3, 3] + rng.normal(0, tape_sigma_m, 3)).tolist(),
            "target_offset_m": (s2t[:3, 3] + rng.normal(0, offset_sigma_m, 3)).tolist(),
            "target_normal": s2t[:3, 2].tolist()}
