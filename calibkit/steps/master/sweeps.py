"""The single-joint sweeps of circle-point analysis: plan and checked split.

Each joint is swept alone (the others held at a reference configuration ``q_ref``) while the
laser tracker measures an SMR on the flange. :func:`plan_sweeps` lays out the joint commands
(the plan the controller runs); :func:`split_sweeps` checks a sweep table read from the cell's
files and splits it into one set per swept joint
(drop-outs skipped; NaN readings, a held joint that moved, too few points → ``DataError``).

Sweep tables have one row per point: ``sweep`` (the swept joint's name), one column per joint
(readings, rad / m), ``tracker_x/y/z`` (m, tracker frame) and optionally ``visible``,
``tracker_std`` (σ per axis, m) and ``pose`` (row id for messages).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.io.readers import tracker_positions
from calibkit.steps.master.fits import MIN_CIRCLE_POINTS

#: A joint that should be held still but moved more than this during a sweep is an error, rad/m.
HELD_JOINT_TOL = 2e-4


def plan_sweeps(model, q_ref, ranges, n_points: int = 20, margin: float = 0.1,
                joints=None) -> pd.DataFrame:
    """Joint commands of the single-joint sweeps.

    Parameters
    ----------
    model : KinematicModel
    q_ref : (n,) array_like
        Reference configuration (every joint but the swept one stays here), rad / m.
    ranges : (n, 2) array_like
        Range of each joint's sweep, rad / m (visible to the tracker).
    n_points : int
        Points per sweep.
    margin : float
        Fraction of each range left out at both ends (the beam's edge).
    joints : list of str, optional
        Joints to sweep (default all), in the order they are swept.

    Returns
    -------
    pandas.DataFrame
        ``sweep`` (swept joint's name), ``index`` (point in the sweep), one column per joint
        (the command, rad / m).
    """
    q_ref = np.asarray(q_ref, float)
    ranges = np.asarray(ranges, float)
    names = list(model.joint_names)
    joints = names if joints is None else list(joints)
    if n_points < MIN_CIRCLE_POINTS:
        raise DataError(f"{n_points} points per sweep is too few for a circle fit.",
                        where="plan_sweeps", fix=f"use at least {MIN_CIRCLE_POINTS} (20 is usual).")
    frames = []
    for j in joints:
        i = names.index(j)
        lo, hi = ranges[i]
        w = hi - lo
        vals = np.linspace(lo + margin * w, hi - margin * w, n_points)
        Q = np.tile(q_ref, (n_points, 1))
        Q[:, i] = vals
        df = pd.DataFrame(Q, columns=names)
        df.insert(0, "index", np.arange(n_points))
        df.insert(0, "sweep", j)
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def split_sweeps(df: pd.DataFrame, joint_names, joint_types=None,
                 held_tol: float = HELD_JOINT_TOL, source: str = "sweep table") -> dict:
    """Check a sweep table and split it into one (readings, points, σ) set per swept joint.

    Parameters
    ----------
    df : pandas.DataFrame
        Columns ``sweep`` (name of the swept joint), one per joint (readings, rad / m),
        ``tracker_x/y/z`` (m, tracker frame); optional ``visible`` (drop-outs are skipped),
        ``tracker_std`` (σ per axis, m), ``pose`` (row id used in messages).
    joint_names : list of str
    joint_types : list of str, optional
    held_tol : float
        How far a joint that should be held still may move during another joint's sweep,
        rad / m.
    source : str
        Name of the data for messages.

    Returns
    -------
    dict
        ``{joint: {"q": (m, n), "points": (m, 3), "std": (m,), "rows": (m,) row ids,
        "dropped": int}}`` in sweep order.

    Raises
    ------
    DataError
        Missing columns, NaN joint readings, a NaN position not marked as a drop-out, another
        joint that moved, too few points, a too small arc.
    """
    names = list(joint_names)
    types = list(joint_types) if joint_types is not None else ["revolute"] * len(names)
    need = ["sweep", *names, "tracker_x", "tracker_y", "tracker_z"]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise DataError(f"The sweep table lacks the column(s) {missing}.", where=source,
                        fix="add a 'sweep' column naming the "
                            "joint each row sweeps.")
    out = {}
    rows_all = df["pose"].to_numpy() if "pose" in df.columns else np.arange(len(df))
    for j in pd.unique(df["sweep"]):
        if j not in names:
            raise DataError(f"Sweep {j!r} is not a joint of the model.", where=source,
                            fix=f"name sweeps by joint: {names}.")
        d = df[df["sweep"] == j]
        rows = rows_all[df["sweep"].to_numpy() == j]
        i = names.index(j)
        where = f"{source}, sweep {j}"
        q = d[names].to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(q).all(axis=1))
        if bad.size:
            raise DataError("Joint reading is NaN or infinite.",
                            where=f"{where}, row {rows[bad[0]]}",
                            fix="re-export the robot log; every row needs all joint readings.")
        P, keep = tracker_positions(d, where, rows)
        held = [k for k in range(len(names)) if k != i]
        if held and keep.sum() > 0:
            qk = q[keep][:, held]
            dev = np.abs(qk - np.median(qk, axis=0))
            tol = np.where(np.array(types)[held] == "revolute", held_tol, held_tol * 0.1)
            viol = np.argwhere(dev > tol)
            if viol.size:
                r, c = viol[0]
                raise DataError(f"Joint {names[held[c]]} moved by {dev[r, c]:.3g} during the "
                                f"sweep of {j}; a circle-point sweep moves one joint only.",
                                where=f"{where}, row {rows[keep][r]}",
                                fix="repeat the sweep with the other joints held still.")
        m = int(keep.sum())
        if m < MIN_CIRCLE_POINTS:
            raise DataError(f"Only {m} measured point(s) on the sweep of {j} "
                            f"({int((~keep).sum())} drop-out(s)); a fit needs "
                            f"{MIN_CIRCLE_POINTS}.", where=where,
                            fix="sweep where the tracker sees the SMR, with more points.")
        std = (d["tracker_std"].to_numpy(float)[keep] if "tracker_std" in d.columns
               else np.full(m, np.nan))
        out[j] = {"q": q[keep], "points": P[keep], "std": std, "rows": rows[keep],
                  "dropped": int((~keep).sum())}
    if not out:
        raise DataError("The sweep table is empty.", where=source, fix="measure the sweeps.")
    return out
