"""Real data: ISO-style pose characteristics of the IPA UR10 "ISO cubes" series.

The series holds blocks of 9 poses — a cube's centre, then its 8 corners — for cubes of
100/250/400 mm at many places and orientations (:func:`ipa_iso_cubes`). The tracker is
registered to the robot base on the *other* cubes (leave one cube out,
:func:`~calibkit.steps.validate.registration.register_pose`), so a cube's own poses never enter its
registration; with a calibration of the robot on other data, the same analysis gives the
"after" columns. What these data cannot give is listed in the result (``cannot``).

Units: mm and deg in the tables (centres in the controller frame, as commanded).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core import iso9283
from calibkit.core.errors import DataError
from calibkit.steps.validate.registration import register_pose


def _find_cubes(positions, tol=1e-3):
    """Blocks of 9 consecutive rows: a centre then 8 corners at ±h on every axis."""
    blocks, k, n = [], 0, len(positions)
    while k + 9 <= n:
        c = positions[k]
        d = positions[k + 1:k + 9] - c
        h = np.abs(d).mean()
        signs = np.sign(d)
        if (h > 5e-3 and np.all(np.abs(np.abs(d) - h) < tol)
                and len({tuple(s) for s in signs.astype(int)}) == 8):
            blocks.append((k, float(h)))
            k += 9
        else:
            k += 1
    return blocks


def _tool_poses(model, q, calibrated=None) -> np.ndarray:
    """Tool poses of joint readings: nominal FK, or the calibration's FK with its compliance."""
    if calibrated is None:
        return model.fk(q)
    from calibkit.core.identification import gravity_torques

    qe = np.atleast_2d(q)
    if calibrated.compliance is not None:
        qe = qe + calibrated.compliance * gravity_torques(calibrated.nominal, qe,
                                                          calibrated.payload_kg,
                                                          calibrated.payload_com)
    return calibrated.model.fk(qe)


def ipa_iso_cubes(raw: pd.DataFrame, ms, model, calibrated=None, min_repeats: int = 3) -> dict:
    """ISO-style pose characteristics of the IPA UR10 "ISO cubes" series (real data).

    The series holds blocks of 9 poses — a cube's centre, then its 8 corners — for cubes of
    100/250/400 mm at many places and orientations; some cubes are measured in several runs
    and nested cubes share their centre. The tracker is registered to the robot base by a
    full-pose registration (:func:`register_pose`: tracker frame and T-Mac probe on the flange,
    from the measured positions *and* orientations) on **the other cubes** (leave one cube out),
    so a cube's own poses never enter its registration. The command pose of each row is the
    model's forward kinematics of its joint readings with the registered probe (the readings
    stand for the commands: at standstill they agree to encoder counts).

    Parameters
    ----------
    raw : pandas.DataFrame
        From :func:`calibkit.io.read_ipa` (its ``Goal x/y/z`` and ``Goal roll/pitch/yaw``
        columns find the cubes).
    ms : MeasurementSet
        From :func:`calibkit.io.read_ipa` (with orientations).
    model : KinematicModel
        The nominal UR10 model.
    calibrated : IdentificationResult, optional
        A calibration of this robot on other data (e.g. series C); adds the "after" columns:
        the same leave-one-cube-out registration with the calibrated kinematics. "After" is
        then the calibrated model's prediction error on the cube poses — what an exact
        compensation would leave — since these data were commanded with the nominal model.
    min_repeats : int
        Runs needed before RP is computed (the standard uses 30 cycles).

    Returns
    -------
    dict
        ``cubes`` (DataFrame, one row per cube: centre mm (controller frame, as commanded),
        side mm, runs, ``AP_max_mm`` / ``AP_mean_mm`` over its 9 poses, ``APabc_max_deg``,
        ``AD_max_mm`` over the 4 body diagonals, ``RP_max_mm`` (with ``min_repeats`` runs);
        with ``calibrated`` the same ``*_after``), ``centres`` (RP at the cube centres visited
        ``min_repeats``+ times), ``registration_rms_mm``, ``cannot`` (what the data cannot
        give), ``n_rows``, ``n_cubes``, ``n_runs``.
    """
    from scipy.spatial.transform import Rotation

    if ms.rotations is None:
        raise DataError("The IPA cube analysis needs the T-Mac orientations.", where=ms.source,
                        fix="Read the file with calibkit.io.read_ipa.")
    goals = raw[["Goal x", "Goal y", "Goal z"]].to_numpy(float)
    ori = raw[["Goal roll", "Goal pitch", "Goal yaw"]].to_numpy(float)
    blocks = _find_cubes(goals)
    if not blocks:
        raise DataError("No ISO cube (a centre then 8 corners) found in the data.",
                        where=ms.source, fix="This analysis is for measurements_iso_cubes_*.csv.")
    keys, runs, cube_of_row = {}, [], np.full(len(raw), -1)
    for k, h in blocks:  # a cube = same centre (0.1 mm), size (0.1 mm) and orientation (0.01)
        R = Rotation.from_euler("xyz", ori[k]).as_matrix()
        key = next((kk for kk, (c0, h0, R0) in keys.items()
                    if np.linalg.norm(goals[k] - c0) < 1e-4 and abs(h - h0) < 1e-4
                    and np.linalg.norm(R - R0) < 0.02), None)
        if key is None:
            key = len(keys)
            keys[key] = (goals[k], h, R)
        cube_of_row[k:k + 9] = key
        runs.append((key, k))
    rows = {key: {"cube": key, "centre_x_mm": c0[0] * 1e3, "centre_y_mm": c0[1] * 1e3,
                  "centre_z_mm": c0[2] * 1e3, "side_mm": 2 * h0 * 1e3,
                  "runs": sum(1 for kk, _ in runs if kk == key)}
            for key, (c0, h0, _) in keys.items()}
    variants = [("", None)] + ([("_after", calibrated)] if calibrated is not None else [])
    reg_rms, centre_groups = {}, {}
    for suffix, cal in variants:
        T_all = _tool_poses(model, ms.q, cal)
        rms = []
        for key in keys:
            train = cube_of_row != key
            reg = register_pose(T_all[train], ms.points[train, 0], ms.rotations[train])
            rms.append(reg["rms_mm"])
            Y, X = reg["instrument2base"], reg["target2tool"]
            starts = [k for kk, k in runs if kk == key]
            idx = np.array([np.arange(k, k + 9) for k in starts])  # (runs, 9)
            cmd = T_all[idx] @ X  # (runs, 9, 4, 4) command probe poses
            att = np.tile(np.eye(4), idx.shape + (1, 1))
            att[..., :3, :3] = Y[:3, :3] @ ms.rotations[idx]
            att[..., :3, 3] = ms.points[idx, 0] @ Y[:3, :3].T + Y[:3, 3]
            ap, apr = [], []
            for j in range(9):
                C = cmd[0, j].copy()
                C[:3, 3] = cmd[:, j, :3, 3].mean(axis=0)
                a = iso9283.pose_accuracy_ap(att[:, j], C)
                ap.append(a["AP_p"])
                apr.append(max(abs(a["AP_a"]), abs(a["AP_b"]), abs(a["AP_c"])))
            signs = np.sign(goals[idx[0, 1:]] - goals[idx[0, 0]])
            ad = []
            for i in range(8):  # the 4 body diagonals: corner i and its opposite
                jopp = int(np.flatnonzero((signs == -signs[i]).all(axis=1))[0])
                if jopp > i:
                    ad.append(iso9283.distance_accuracy_ad(
                        att[:, i + 1], att[:, jopp + 1], cmd[:, i + 1].mean(axis=0),
                        cmd[:, jopp + 1].mean(axis=0))["AD_p"])
            r = rows[key]
            r[f"AP_max_mm{suffix}"] = max(ap) * 1e3
            r[f"AP_mean_mm{suffix}"] = float(np.mean(ap)) * 1e3
            r[f"APabc_max_deg{suffix}"] = float(np.degrees(max(apr)))
            r[f"AD_max_mm{suffix}"] = float(np.max(np.abs(ad))) * 1e3
            r[f"RP_max_mm{suffix}"] = (max(iso9283.pose_repeatability_rp(att[:, j, :3, 3])["RP_l"]
                                           for j in range(9)) * 1e3
                                       if len(starts) >= min_repeats else np.nan)
            if suffix == "":
                cid = tuple(np.round(keys[key][0], 3))
                centre_groups.setdefault(cid, []).extend(att[:, 0, :3, 3])
        reg_rms[suffix or "_before"] = float(np.mean(rms))
    cubes = pd.DataFrame(list(rows.values())).set_index("cube")
    cent = []
    for cid, pts in centre_groups.items():
        if len(pts) >= min_repeats:
            rp = iso9283.pose_repeatability_rp(np.array(pts))
            cent.append({"centre_x_mm": cid[0] * 1e3, "centre_y_mm": cid[1] * 1e3,
                         "centre_z_mm": cid[2] * 1e3, "visits": len(pts),
                         "RP_l_mm": rp["RP_l"] * 1e3, "l_mean_mm": rp["l_mean"] * 1e3})
    n_rep = int((cubes["runs"] >= min_repeats).sum())
    cannot = [
        f"RP in the standard's sense: each pose is measured once per run and {n_rep} cube(s) "
        f"have {min_repeats}+ runs (the standard asks 30 cycles); the cube centres shared by "
        "nested cubes give an RP-like figure from a few visits approached from different corners",
        "the P1..P5 layout on the C1–C2–C7–C8 plane: these cubes are measured at their centre "
        "and 8 corners",
        "vAP (no controlled approach directions); stabilisation time and overshoot (no time "
        "series: the Timestamp column is unusable); drift (no time base, two temperatures)",
        "load and speed conditions (one unknown load and speed) and every path characteristic "
        "(static poses only)",
        "a base frame independent of the robot: the registration is a best fit to the other "
        "cubes, so a constant part of the model error is absorbed by it (AP is a lower bound)",
    ]
    return {"cubes": cubes, "centres": pd.DataFrame(cent), "cannot": cannot,
            "registration_rms_mm": reg_rms, "n_rows": int(len(raw)), "n_cubes": int(len(keys)),
            "n_runs": int(len(runs))}
