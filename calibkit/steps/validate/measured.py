"""What a test attained: :class:`PoseTest` and :class:`PathTest` give the standard's characteristics.

Filled from the ISO 9283 logs (:mod:`calibkit.steps.validate.logs`): attained positions in the robot
base (registered with the calibration's tracker frame), the commanded ones, the joint targets.

Shapes and units: attained positions (n_cycles, 5, 3) m in the base frame, commands (5, 3) m,
joint targets (5, n) rad / m; characteristics in SI (m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibkit.core import iso9283
from calibkit.core.iso9283.conditions import Condition


@dataclass
class PoseTest:
    """Attained positions of a pose test (base frame, m).

    Attributes
    ----------
    which : str
        ``"before"`` (nominal joint targets) or ``"after"`` (compensated).
    condition : Condition
    load_kg : float
    attained : (n_cycles, 5, 3) array
        Measured SMR positions at P1..P5 in each cycle (NaN on drop-out).
    commanded : (5, 3) array
        The command SMR positions.
    q : (5, n) array
        The joint targets sent.
    """

    which: str
    condition: Condition
    load_kg: float
    attained: np.ndarray
    commanded: np.ndarray
    q: np.ndarray

    def errors(self) -> np.ndarray:
        """Position error of every visit, (n_cycles, 5), m."""
        return np.linalg.norm(self.attained - self.commanded[None], axis=2)

    def characteristics(self) -> dict:
        """AP, RP per pose and AD/RD between P2 and P4 (SI)."""
        per = {}
        for k in range(5):
            ap = iso9283.pose_accuracy_ap(self.attained[:, k], self.commanded[k])
            rp = iso9283.pose_repeatability_rp(self.attained[:, k])
            per[f"P{k + 1}"] = {"AP_p": ap["AP_p"], "AP_x": ap["AP_x"], "AP_y": ap["AP_y"],
                                "AP_z": ap["AP_z"], "RP_l": rp["RP_l"], "n": ap["n"]}
        ad = iso9283.distance_accuracy_ad(self.attained[:, 1], self.attained[:, 3],
                                          self.commanded[1], self.commanded[3])
        rd = iso9283.distance_repeatability_rd(self.attained[:, 1], self.attained[:, 3])
        e = self.errors()
        e = e[np.isfinite(e)]
        return {"poses": per, "AD_p": ad["AD_p"], "RD_p": rd["RD_p"],
                "AP_p_max": max(v["AP_p"] for v in per.values()),
                "RP_l_max": max(v["RP_l"] for v in per.values()),
                "error_mean": float(e.mean()), "error_rms": float(np.sqrt(np.mean(e ** 2))),
                "error_max": float(e.max()),
                "n_dropouts": int(np.isnan(self.attained[..., 0]).sum())}


@dataclass
class PathTest:
    """Attained paths of a quasi-static path test (base frame, m)."""

    name: str
    which: str
    commanded: np.ndarray  # (M, 3)
    attained: list  # n cycles of (M, 3)
    closed: bool

    def characteristics(self) -> dict:
        at = iso9283.path_accuracy_at(self.attained, self.commanded, self.closed)
        rt = iso9283.path_repeatability_rt(self.attained, self.commanded, self.closed)
        return {"AT_p": at["AT_p"], "RT_l": rt["RT_l"], "n_cycles": at["n_cycles"],
                "length_m": float(np.sum(np.linalg.norm(np.diff(self.commanded, axis=0), axis=1)))}
