"""The robot's systematic pose error for the hand-eye refinement: its kinematic error.

On a real cell the flange pose the robot reports is wrong mostly in a systematic way — the
kinematic parameters of its model are off (link lengths, joint zero offsets, axis tilts), by
an amount the identification of step 04 measured (or, uncalibrated, the arm's class). Those
errors move every view's flange pose through the same parameters: ``δ_i = J_i θ`` with ``J_i``
the identification Jacobian at the view's joints. :func:`kinematic_prior` gives ``J_i`` in the
refinement's coordinates and a prior σ of θ; the refinement estimates θ with X and Y (its
scale is a variance component found from the data) and keeps a white per-view rest.

Base and tool parameters are left out: they are the same for every view and move exactly as
Y and X do (eye-in-hand: ``base`` ↔ target2base, ``tool`` ↔ cam2flange).

Shapes and units: joints (N, n) rad / m; Jacobian (N, 6, P) rad and m per unit parameter.
"""

from __future__ import annotations

import numpy as np

#: Prior σ of an uncalibrated industrial arm's kinematic parameters: angles (rad), lengths (m).
UNCALIBRATED_SIGMA = {"angle": np.radians(0.05), "length": 0.5e-3}
#: The same after an identification (scaled by its accuracy when known).
CALIBRATED_SIGMA = {"angle": np.radians(0.01), "length": 0.1e-3}


def kinematic_prior(model, q, calibrated: bool = False, accuracy_mm=None, param_std=None):
    """Jacobian of the flange pose errors w.r.t. the joint parameters, and their prior σ.

    Parameters
    ----------
    model : KinematicModel
        The model that gave ``flange2base = model.fk(q)``.
    q : (N, n) array
        Joint readings.
    calibrated : bool
        The model comes from an identification (step 04): a tighter prior.
    accuracy_mm : float, optional
        The model's validation RMS (04_identify), mm: scales the calibrated prior (0.5 mm ↔
        :data:`CALIBRATED_SIGMA`).
    param_std : dict, optional
        1-σ of the parameters the identification estimated (04_identify's ``data["std"]``,
        name → rad or m): their prior σ; the others keep the class prior above.

    Returns
    -------
    J : (N, 6, P) array
        ``δ_i = J_i θ``: rotation vector then translation of the flange error, flange frame.
    sigma : (P,) array
        Prior σ of each parameter (rad or m).
    names : list of str
        The P parameter names (``joint.alpha`` … of the model's active parameters).
    """
    q = np.atleast_2d(np.asarray(q, float))
    F, J = model.fk_and_jacobian(q, kind="pose")
    N = len(q)
    J = J.reshape(N, 6, -1)
    names = list(model.param_names)
    keep = [k for k, n in enumerate(names) if not n.startswith(("base.", "tool."))]
    J = J[:, :, keep]
    R = np.swapaxes(F[:, :3, :3], 1, 2)
    out = np.concatenate([R @ J[:, 3:], R @ J[:, :3]], axis=1)  # [rotation; translation]
    base = CALIBRATED_SIGMA if calibrated else UNCALIBRATED_SIGMA
    scale = 1.0
    if calibrated and accuracy_mm is not None and np.isfinite(accuracy_mm) and accuracy_mm > 0:
        scale = float(accuracy_mm) / 0.5
    sigma = np.array([base["length"] if names[k].rsplit(".", 1)[1] in ("a", "d")
                      else base["angle"] for k in keep]) * scale
    for j, k in enumerate(keep):
        v = (param_std or {}).get(names[k])
        if v is not None and np.isfinite(v) and v > 0:
            sigma[j] = max(float(v), 1e-7)
    return out, sigma, [names[k] for k in keep]
