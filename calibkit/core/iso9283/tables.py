"""Tables of the characteristics in the standard's layout, for reading (mm and degrees).

Shapes and units: attained positions / poses of P1..P5 (one array per pose), commands (5, 3) or
(5, 4, 4); the table in mm and deg.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core.iso9283.pose import pose_accuracy_ap, pose_repeatability_rp


def pose_characteristics_table(attained_by_point, commanded, labels=None) -> pd.DataFrame:
    """AP and RP of each test pose in the standard's layout, mm and degrees.

    Parameters
    ----------
    attained_by_point : sequence of (n, 3) or (n, 4, 4) array_like
        Attained positions / poses of P1..P5 (one array per pose).
    commanded : (5, 3) or (5, 4, 4) array_like
        The command positions / poses.
    labels : sequence of str, optional
        Row labels (default ``P1`` …).

    Returns
    -------
    pandas.DataFrame
        Index: pose; columns ``AP_p``, ``AP_x``, ``AP_y``, ``AP_z``, ``RP_l`` (mm), ``n``,
        and when orientations are given ``AP_a``, ``AP_b``, ``AP_c``, ``RP_a``, ``RP_b``,
        ``RP_c`` (deg; RP as the ± value).
    """
    labels = list(labels) if labels is not None else [f"P{k + 1}"
                                                      for k in range(len(attained_by_point))]
    rows = []
    for lab, att, cmd in zip(labels, attained_by_point, commanded):
        ap = pose_accuracy_ap(att, cmd)
        rp = pose_repeatability_rp(att)
        row = {"pose": lab, "AP_p": ap["AP_p"] * 1e3, "AP_x": ap["AP_x"] * 1e3,
               "AP_y": ap["AP_y"] * 1e3, "AP_z": ap["AP_z"] * 1e3, "RP_l": rp["RP_l"] * 1e3,
               "n": ap["n"]}
        if ap["AP_a"] is not None:
            for k in "abc":
                row[f"AP_{k}"] = np.degrees(ap[f"AP_{k}"])
            for k in "abc":
                row[f"RP_{k}"] = np.degrees(rp[f"RP_{k}"])
        rows.append(row)
    return pd.DataFrame(rows).set_index("pose")
