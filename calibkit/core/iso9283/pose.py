"""Pose characteristics: accuracy AP (§7.2.1), repeatability RP (§7.2.2), vAP (§7.3), drift (§7.7).

Orientations are compared as rotation vectors (see :mod:`calibkit.core.iso9283.deviations`).

Known answer the tests check: for an isotropic 3-D Gaussian scatter of σ per axis,
``E[l] = σ·√(8/π)`` and ``S_l → σ·√(3 − 8/π)``, so ``RP_l → σ·(√(8/π) + 3·√(3 − 8/π))``.

Shapes and units: attained positions (n, 3) m or poses (n, 4, 4); commands (3,) or (4, 4);
results in m and rad (None for orientations when only positions are given).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core.errors import DataError
from calibkit.core.iso9283.deviations import _finite, _need, _split_poses, orientation_deviations


def pose_accuracy_ap(attained, commanded) -> dict:
    """Pose accuracy AP (ISO 9283:1998 §7.2.1).

    The deviation between the command pose and the barycentre of the attained poses::

        AP_p = √((x̄ − x_c)² + (ȳ − y_c)² + (z̄ − z_c)²),   AP_x = x̄ − x_c, ...
        AP_a = ā − a_c,  AP_b = b̄ − b_c,  AP_c = c̄ − c_c

    Parameters
    ----------
    attained : (n, 3) or (n, 4, 4) array_like
        Attained positions (m) or poses (base frame) of one command pose over n cycles; rows
        with NaN (instrument drop-outs) are left out.
    commanded : (3,) or (4, 4) array_like
        The command position or pose.

    Returns
    -------
    dict
        ``AP_p``, ``AP_x``, ``AP_y``, ``AP_z`` (m), ``AP_a``, ``AP_b``, ``AP_c`` (rad, None
        without orientations), ``barycentre`` (3,) m, ``n``.
    """
    p, R = _finite(*_split_poses(attained, "attained poses"), "attained")
    c, Rc = _split_poses(np.asarray(commanded, float)[None], "command pose")
    _need(len(p), 1, "pose accuracy AP")
    bary = p.mean(axis=0)
    d = bary - c[0]
    out = {"AP_p": float(np.linalg.norm(d)), "AP_x": float(d[0]), "AP_y": float(d[1]),
           "AP_z": float(d[2]), "AP_a": None, "AP_b": None, "AP_c": None,
           "barycentre": bary, "n": int(len(p))}
    if R is not None and Rc is not None:
        dev = orientation_deviations(R, Rc[0]).mean(axis=0)
        out.update(AP_a=float(dev[0]), AP_b=float(dev[1]), AP_c=float(dev[2]))
    return out


def pose_repeatability_rp(attained) -> dict:
    """Pose repeatability RP (ISO 9283:1998 §7.2.2).

    The radius of the sphere around the barycentre that holds the attained positions, and the
    spread of the attained orientations::

        l_j = √((x_j − x̄)² + (y_j − ȳ)² + (z_j − z̄)²),   l̄ = mean l_j,
        S_l = √(Σ (l_j − l̄)² / (n − 1)),   RP_l = l̄ + 3·S_l
        RP_a = ±3·S_a,  S_a = √(Σ (a_j − ā)² / (n − 1))   (same for b, c)

    For an isotropic Gaussian scatter of σ per axis, ``E[l] = σ·√(8/π)`` and ``S_l → σ·√(3 −
    8/π)``, so ``RP_l → 3.62·σ`` for large n.

    Parameters
    ----------
    attained : (n, 3) or (n, 4, 4) array_like
        Attained positions (m) or poses of one command pose; NaN rows are left out.

    Returns
    -------
    dict
        ``RP_l`` (m), ``l_mean`` (m), ``S_l`` (m), ``RP_a``, ``RP_b``, ``RP_c`` (rad, the ±
        value; None without orientations), ``n``.
    """
    p, R = _finite(*_split_poses(attained, "attained poses"), "attained")
    _need(len(p), 2, "pose repeatability RP")
    l = np.linalg.norm(p - p.mean(axis=0), axis=1)
    S = float(l.std(ddof=1))
    out = {"RP_l": float(l.mean() + 3 * S), "l_mean": float(l.mean()), "S_l": S,
           "RP_a": None, "RP_b": None, "RP_c": None, "n": int(len(p))}
    if R is not None:
        s = orientation_deviations(R).std(axis=0, ddof=1)
        out.update(RP_a=float(3 * s[0]), RP_b=float(3 * s[1]), RP_c=float(3 * s[2]))
    return out


def multidirectional_pose_accuracy_variation_vap(attained_by_direction) -> dict:
    """Multi-directional pose accuracy variation vAP (ISO 9283:1998 §7.3).

    The largest distance between the barycentres of the attained poses of one command pose
    approached from different directions (the standard: three mutually perpendicular
    directions parallel to the base axes, 30 cycles each)::

        vAP_p = max_{h,k} √((x̄_h − x̄_k)² + (ȳ_h − ȳ_k)² + (z̄_h − z̄_k)²)
        vAP_a = max_{h,k} |ā_h − ā_k|   (same for b, c)

    Parameters
    ----------
    attained_by_direction : sequence of (n_h, 3) or (n_h, 4, 4) array_like
        The attained positions / poses for each approach direction h.

    Returns
    -------
    dict
        ``vAP_p`` (m), ``vAP_a``, ``vAP_b``, ``vAP_c`` (rad or None), ``barycentres``
        (H, 3) m, ``pair`` (h, k) of the largest distance.
    """
    groups = [_finite(*_split_poses(a, "attained poses"), "attained")
              for a in attained_by_direction]
    if len(groups) < 2:
        raise DataError(f"vAP needs at least two approach directions, got {len(groups)}.",
                        where="multidirectional_pose_accuracy_variation_vap",
                        fix="Approach the pose from three perpendicular directions.")
    for p, _ in groups:
        _need(len(p), 1, "vAP (each direction)")
    bary = np.array([p.mean(axis=0) for p, _ in groups])
    best, pair = -1.0, (0, 1)
    for h, k in itertools.combinations(range(len(groups)), 2):
        d = float(np.linalg.norm(bary[h] - bary[k]))
        if d > best:
            best, pair = d, (h, k)
    out = {"vAP_p": best, "vAP_a": None, "vAP_b": None, "vAP_c": None,
           "barycentres": bary, "pair": pair}
    if all(R is not None for _, R in groups):
        ref = Rotation.from_matrix(np.vstack([R for _, R in groups])).mean().as_matrix()
        means = np.array([orientation_deviations(R, ref).mean(axis=0) for _, R in groups])
        spread = np.max(np.abs(means[:, None, :] - means[None, :, :]), axis=(0, 1))
        out.update(vAP_a=float(spread[0]), vAP_b=float(spread[1]), vAP_c=float(spread[2]))
    return out


def drift_of_pose_characteristics(times, attained_groups, commanded) -> dict:
    """Drift of pose accuracy and repeatability, dAP and dRP (ISO 9283:1998 §7.7).

    The change of AP and RP between the first (t = 1) and the last (t = T) group of
    measurements of a long run (the standard: 8 h from cold, at P1)::

        dAP_p = |AP_p(t=1) − AP_p(t=T)|,   dRP_l = |RP_l(t=1) − RP_l(t=T)|

    Parameters
    ----------
    times : (G,) array_like
        Time of each group, s.
    attained_groups : sequence of (n_g, 3) or (n_g, 4, 4) array_like
        The attained positions / poses of each group (n_g ≥ 2 for RP).
    commanded : (3,) or (4, 4) array_like

    Returns
    -------
    dict
        ``dAP_p``, ``dRP_l`` (m); ``dAP_a/b/c`` (rad or None); the series ``t_s`` (G,),
        ``AP_p`` (G,), ``RP_l`` (G,) m.
    """
    times = np.asarray(times, float).reshape(-1)
    if len(times) != len(attained_groups) or len(times) < 2:
        raise DataError(f"{len(times)} times for {len(attained_groups)} groups (need the same "
                        "number, at least 2).", where="drift_of_pose_characteristics",
                        fix="Give one time per measurement group.")
    ap = [pose_accuracy_ap(g, commanded) for g in attained_groups]
    rp = [pose_repeatability_rp(g) for g in attained_groups]
    out = {"dAP_p": abs(ap[0]["AP_p"] - ap[-1]["AP_p"]),
           "dRP_l": abs(rp[0]["RP_l"] - rp[-1]["RP_l"]),
           "t_s": times, "AP_p": np.array([a["AP_p"] for a in ap]),
           "RP_l": np.array([r["RP_l"] for r in rp])}
    for k in "abc":
        a0, a1 = ap[0][f"AP_{k}"], ap[-1][f"AP_{k}"]
        out[f"dAP_{k}"] = None if a0 is None else abs(a0 - a1)
    return out
