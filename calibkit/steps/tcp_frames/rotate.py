""""Rotate about TCP": reorient the tool about the identified TCP and measure the tip's sweep.

:func:`rotate_about_tcp_poses` gives the joint commands (the controller's inverse kinematics)
that reorient the tool by ± an angle about each TCP axis; :func:`tip_sweep` says how far the
measured tip moved. On the virtual cell the check is also run with a deliberately wrong TCP.

Shapes and units: joint positions (M, n) rad / m; poses (M, 4, 4), m; sweeps mm.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.controller import ControllerModel


def rotate_about_tcp_poses(model, q_ref, tcp2flange, angle_deg: float = 20.0, axes: str = "xyz",
                           params=None):
    """Joint commands that reorient the tool about the TCP (the "rotate about TCP" check).

    Parameters
    ----------
    model : ControllerModel or KinematicModel
        The controller's model (its inverse kinematics is what a controller would run).
    q_ref : (n,) array_like
        Joint readings of the reference pose (e.g. a touch on the fixed point), rad / m.
    tcp2flange : (4, 4) array_like
        The TCP to rotate about (identified, CAD, or deliberately wrong).
    angle_deg : float
        Reorientation angle, degrees.
    axes : str
        TCP-frame axes to rotate about, ± each (``"xyz"`` → 6 poses plus the reference).

    Returns
    -------
    q : (M, n) array
        Reference first, then ±angle about each axis.
    tcp2base : (M, 4, 4) array
        The commanded TCP poses (all at the same point).

    Raises
    ------
    DataError
        A reoriented pose is out of reach or outside the joint limits.
    """
    from calibkit.core.compensate import inverse_kinematics

    km = model.model if isinstance(model, ControllerModel) else model
    defl = model.deflection if isinstance(model, ControllerModel) else None
    q_ref = np.asarray(q_ref, float).reshape(1, -1)
    X = np.asarray(tcp2flange, float)
    F0 = (model.flange2base(q_ref) if isinstance(model, ControllerModel)
          else km.fk(q_ref, params))[0]
    P0 = F0 @ X
    targets = [P0]
    for ax in axes:
        for sgn in (1, -1):
            D = np.eye(4)
            D[:3, :3] = Rotation.from_euler(ax, sgn * angle_deg, degrees=True).as_matrix()
            targets.append(P0 @ D)
    P = np.array(targets)
    Fd = P @ se3.inverse(X)
    q, ok = inverse_kinematics(km, Fd, np.repeat(q_ref, len(P), axis=0), params=params,
                               deflection=defl)
    lim = (q < km.lower - 1e-9) | (q > km.upper + 1e-9)
    bad = np.flatnonzero(~ok | lim.any(axis=1))
    if bad.size:
        raise DataError(f"The reoriented poses {bad.tolist()} are out of reach or outside the "
                        "joint limits.", where="rotate_about_tcp_poses",
                        fix="use a smaller angle, or a reference pose further from the limits.")
    return q, P


def tip_sweep(points) -> dict:
    """How far the tip moved while the tool was reoriented about the TCP.

    Parameters
    ----------
    points : (M, 3) array_like
        Tip positions measured at each reorientation (any fixed frame), m.

    Returns
    -------
    dict
        ``sweep_mm`` (largest distance from the mean position), ``span_mm`` (largest distance
        between two positions), ``rms_mm`` (RMS distance from the mean), ``points_mm``.
    """
    P = np.asarray(points, float).reshape(-1, 3)
    P = P[np.all(np.isfinite(P), axis=1)]
    if len(P) < 2:
        raise DataError("Fewer than 2 tip positions were measured.", where="tip_sweep",
                        fix="check the instrument saw the tip at each pose.")
    d = np.linalg.norm(P - P.mean(axis=0), axis=1)
    span = max(np.linalg.norm(P[i] - P[j]) for i in range(len(P)) for j in range(i))
    return {"sweep_mm": float(d.max() * 1e3), "span_mm": float(span * 1e3),
            "rms_mm": float(np.sqrt(np.mean(d ** 2)) * 1e3), "points_mm": P * 1e3}
