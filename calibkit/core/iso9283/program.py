"""The ISO 9283 test programme: the test poses in cycle order as a table, CSV and URScript.

:func:`program_table` lists the poses (and joint targets) of the test cycles;
:func:`program_csv` and :func:`program_urscript` export it for the controller.

Shapes and units: tool poses (N, 4, 4) in the base frame, m; joint targets (N, n) rad / m;
the table is SI (x, y, z m; rx, ry, rz a rotation vector, rad: URScript's pose convention).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from calibkit.core.errors import CalibkitError


def program_table(tool2base, q=None, joint_names=None, labels=None, cycles=None,
                  speed_fraction: float = 1.0, load_kg: float | None = None) -> pd.DataFrame:
    """The test programme as a table: one row per commanded pose, SI units.

    Parameters
    ----------
    tool2base : (N, 4, 4) array_like
        Command poses in the base frame.
    q : (N, n) array_like, optional
        The joint targets the controller will command for them (nominal inverse kinematics,
        or the compensated solution), rad / m.
    joint_names : list of str, optional
        Column names of ``q``.
    labels : sequence of str, optional
        Point labels (``"P1"`` …).
    cycles : (N,) array_like of int, optional
        Cycle number of each row.
    speed_fraction : float
        Fraction of rated speed of the moves.
    load_kg : float, optional
        Test load, kg (recorded in every row).

    Returns
    -------
    pandas.DataFrame
        ``step, cycle, point, x, y, z`` (m), ``rx, ry, rz`` (rotation vector, rad — URScript's
        pose convention), ``speed_fraction``, ``load_kg``, then one column per joint.
    """
    T = np.asarray(tool2base, float).reshape(-1, 4, 4)
    n = len(T)
    rv = Rotation.from_matrix(T[:, :3, :3]).as_rotvec()
    df = pd.DataFrame({"step": np.arange(n),
                       "cycle": np.zeros(n, int) if cycles is None else np.asarray(cycles, int),
                       "point": list(labels) if labels is not None else [""] * n,
                       "x": T[:, 0, 3], "y": T[:, 1, 3], "z": T[:, 2, 3],
                       "rx": rv[:, 0], "ry": rv[:, 1], "rz": rv[:, 2],
                       "speed_fraction": float(speed_fraction),
                       "load_kg": np.nan if load_kg is None else float(load_kg)})
    if q is not None:
        q = np.asarray(q, float).reshape(n, -1)
        names = list(joint_names) if joint_names is not None else [f"q{k + 1}"
                                                                   for k in range(q.shape[1])]
        if len(names) != q.shape[1]:
            raise CalibkitError(f"{len(names)} joint names for {q.shape[1]} joint columns.",
                                where="program_table", fix="Give one name per joint.")
        for k, name in enumerate(names):
            df[name] = q[:, k]
    return df


def program_csv(table: pd.DataFrame, title: str = "ISO 9283 test programme") -> str:
    """The programme table as CSV text with ``#`` header lines (units, conventions).

    Parameters
    ----------
    table : pandas.DataFrame
        From :func:`program_table`.
    title : str

    Returns
    -------
    str
    """
    head = [f"# calibkit {title}",
            "# units: x y z m; rx ry rz rad (rotation vector, tool2base); joints rad / m",
            "# frame: robot base (calibkit model base)"]
    return "\n".join(head) + "\n" + table.to_csv(index=False, float_format="%.9g",
                                                  lineterminator="\n")


def _urs_list(v) -> str:
    return ", ".join(f"{float(x):.9g}" for x in v)


def program_urscript(table: pd.DataFrame, joint_names: Sequence[str], name: str = "iso9283_test",
                     joint_speed: float = 1.0, joint_accel: float = 2.0, dwell_s: float = 3.0,
                     base2controller=None, comment: str | None = None) -> str:
    """A URScript programme that runs the table's moves (joint moves to the joint targets).

    Each row becomes ``movej([q…], a=…, v=…)`` (the joint targets keep the configuration branch
    and carry the compensation exactly), preceded by the Cartesian target as a comment and
    followed by ``sleep(dwell_s)`` (the measurement dwell). Speed and acceleration are the rated
    values times the row's ``speed_fraction`` (acceleration times its square: a speed override
    scales time).

    Parameters
    ----------
    table : pandas.DataFrame
        From :func:`program_table`, with the joint columns.
    joint_names : sequence of str
        The joint columns, base to tip (six for a UR arm).
    name : str
        Programme (function) name, a URScript identifier.
    joint_speed, joint_accel : float
        Rated joint speed and acceleration, rad/s and rad/s².
    dwell_s : float
        Dwell at each pose for the measurement, s.
    base2controller : (4, 4) array_like, optional
        Transform from the calibkit base frame to the controller's base frame, used only for
        the Cartesian comments (a UR controller's base is the DH frame 0 turned by π about z,
        as the IPA UR10 data show: pass ``calibkit.core.se3.rot_z(np.pi)``).
    comment : str, optional
        A header comment line.

    Returns
    -------
    str
        The programme text (ends with a call of the function).

    Raises
    ------
    CalibkitError
        Invalid name, missing joint columns or non-finite values.
    """
    import re

    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise CalibkitError(f"{name!r} is not a valid URScript identifier.",
                            where="program_urscript", fix="Use letters, digits and '_'.")
    missing = [j for j in joint_names if j not in table.columns]
    if missing:
        raise CalibkitError(f"The programme table has no joint columns {missing}.",
                            where="program_urscript",
                            fix="Build it with program_table(..., q=..., joint_names=...).")
    q = table[list(joint_names)].to_numpy(float)
    if not np.isfinite(q).all():
        raise CalibkitError("The programme has non-finite joint targets.",
                            where="program_urscript", fix="Check the inverse kinematics.")
    B = np.eye(4) if base2controller is None else np.asarray(base2controller, float)
    lines = [f"# {comment}" if comment else "# calibkit ISO 9283 test programme",
             "# movej joint targets in rad; Cartesian comments: p[x, y, z, rx, ry, rz] (m, rad) "
             "in the controller base",
             f"def {name}():"]
    prev_cycle = None
    for _, row in table.iterrows():
        cyc = int(row.get("cycle", 0))
        if cyc != prev_cycle:
            lines.append(f"  # ---- cycle {cyc + 1}")
            prev_cycle = cyc
        s = float(row.get("speed_fraction", 1.0))
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec([row["rx"], row["ry"], row["rz"]]).as_matrix()
        T[:3, 3] = [row["x"], row["y"], row["z"]]
        Tc = B @ T
        pc = np.r_[Tc[:3, 3], Rotation.from_matrix(Tc[:3, :3]).as_rotvec()]
        label = str(row.get("point", "")) or f"step {int(row['step'])}"
        lines.append(f"  # {label}: p[{_urs_list(pc)}]")
        qj = [row[j] for j in joint_names]
        lines.append(f"  movej([{_urs_list(qj)}], a={joint_accel * s * s:.6g}, "
                     f"v={joint_speed * s:.6g})")
        if dwell_s > 0:
            lines.append(f"  sleep({dwell_s:.6g})")
    lines += ["end", f"{name}()", ""]
    return "\n".join(lines)
