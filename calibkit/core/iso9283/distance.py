"""Distance characteristics: distance accuracy AD (§7.4.2) and repeatability RD (§7.4.3).

They use P2 and P4 of the pose test (the same 30 cycles): the standard measures the distance
between two attained poses of one cycle; the per-axis distances are absolute component
differences ``|x1 − x2|`` as in the standard, and the orientation "distance" is the rotation
vector of ``R2 · R1ᵀ`` (absolute components).

Shapes and units: attained positions (n, 3) m or poses (n, 4, 4) of each of the two poses, one
row per cycle; results in m and rad.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core.errors import DataError
from calibkit.core.iso9283.deviations import _need, _split_poses


def _paired(att1, att2):
    p1, R1 = _split_poses(att1, "attained poses 1")
    p2, R2 = _split_poses(att2, "attained poses 2")
    if len(p1) != len(p2):
        raise DataError(f"The two poses have {len(p1)} and {len(p2)} attained values; the "
                        "distance needs one pair per cycle.", where="distance characteristics",
                        fix="Pass the attained poses of the same cycles.")
    ok = np.isfinite(p1).all(axis=1) & np.isfinite(p2).all(axis=1)
    rot = R1 is not None and R2 is not None
    if rot:
        ok &= np.isfinite(R1).all(axis=(1, 2)) & np.isfinite(R2).all(axis=(1, 2))
    return p1[ok], p2[ok], (R1[ok] if rot else None), (R2[ok] if rot else None)


def distance_accuracy_ad(attained_1, attained_2, commanded_1, commanded_2) -> dict:
    """Distance accuracy AD (ISO 9283:1998 §7.4.2).

    The deviation between the command distance and the mean of the attained distances between
    two poses, per cycle j::

        D_j = |P1_j − P2_j|,  D̄ = mean D_j,  D_c = |Pc1 − Pc2|,  AD_p = D̄ − D_c
        AD_x = D̄_x − D_cx with D_xj = |x1_j − x2_j|  (same for y, z)
        AD_a = D̄_a − D_ca, D_a the a-component of the relative rotation R2·R1ᵀ (absolute)

    Parameters
    ----------
    attained_1, attained_2 : (n, 3) or (n, 4, 4) array_like
        Attained positions / poses of the two poses in the same n cycles.
    commanded_1, commanded_2 : (3,) or (4, 4) array_like

    Returns
    -------
    dict
        ``AD_p``, ``AD_x``, ``AD_y``, ``AD_z``, ``D_mean``, ``D_c`` (m); ``AD_a``, ``AD_b``,
        ``AD_c`` (rad or None); ``n``.
    """
    p1, p2, R1, R2 = _paired(attained_1, attained_2)
    _need(len(p1), 1, "distance accuracy AD")
    c1, Rc1 = _split_poses(np.asarray(commanded_1, float)[None], "command pose 1")
    c2, Rc2 = _split_poses(np.asarray(commanded_2, float)[None], "command pose 2")
    D = np.linalg.norm(p1 - p2, axis=1)
    Dc = float(np.linalg.norm(c1[0] - c2[0]))
    Dxyz = np.abs(p1 - p2).mean(axis=0)
    Dcxyz = np.abs(c1[0] - c2[0])
    out = {"AD_p": float(D.mean() - Dc), "AD_x": float(Dxyz[0] - Dcxyz[0]),
           "AD_y": float(Dxyz[1] - Dcxyz[1]), "AD_z": float(Dxyz[2] - Dcxyz[2]),
           "D_mean": float(D.mean()), "D_c": Dc, "AD_a": None, "AD_b": None, "AD_c": None,
           "n": int(len(D))}
    if R1 is not None and Rc1 is not None and Rc2 is not None:
        Da = np.abs(Rotation.from_matrix(R2 @ np.swapaxes(R1, 1, 2)).as_rotvec()).mean(axis=0)
        Dca = np.abs(Rotation.from_matrix(Rc2[0] @ Rc1[0].T).as_rotvec())
        out.update(AD_a=float(Da[0] - Dca[0]), AD_b=float(Da[1] - Dca[1]),
                   AD_c=float(Da[2] - Dca[2]))
    return out


def distance_repeatability_rd(attained_1, attained_2) -> dict:
    """Distance repeatability RD (ISO 9283:1998 §7.4.3).

    The spread of the attained distances over n cycles::

        RD_p = ±3·S_D,  S_D = √(Σ (D_j − D̄)² / (n − 1))
        RD_x = ±3·S_Dx (|x1 − x2|), ..., RD_a = ±3·S_Da, ...

    Parameters
    ----------
    attained_1, attained_2 : (n, 3) or (n, 4, 4) array_like

    Returns
    -------
    dict
        ``RD_p``, ``RD_x``, ``RD_y``, ``RD_z`` (m, the ± value), ``RD_a``, ``RD_b``, ``RD_c``
        (rad or None), ``n``.
    """
    p1, p2, R1, R2 = _paired(attained_1, attained_2)
    _need(len(p1), 2, "distance repeatability RD")
    D = np.linalg.norm(p1 - p2, axis=1)
    Sx = np.abs(p1 - p2).std(axis=0, ddof=1)
    out = {"RD_p": float(3 * D.std(ddof=1)), "RD_x": float(3 * Sx[0]),
           "RD_y": float(3 * Sx[1]), "RD_z": float(3 * Sx[2]),
           "RD_a": None, "RD_b": None, "RD_c": None, "n": int(len(D))}
    if R1 is not None:
        Sa = np.abs(Rotation.from_matrix(R2 @ np.swapaxes(R1, 1, 2)).as_rotvec()).std(axis=0,
                                                                                     ddof=1)
        out.update(RD_a=float(3 * Sa[0]), RD_b=float(3 * Sa[1]), RD_c=float(3 * Sa[2]))
    return out
