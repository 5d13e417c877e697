"""What a wrongly declared payload does: the tool deflection error it leaves.

Joints sag under the holding torques by their compliance; a controller that compensates the
sag with the *declared* payload misses by the deflection of the payload difference
(:func:`deflection_effect`). :func:`typical_compliance` gives a 10 kg-class arm's values when
step 04 identified none.

Units: compliance rad/(N·m) (m/N for prismatic joints); poses (N, n) rad / m; errors m.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import DataError
from calibkit.steps.payload.dynamics import RobotDynamics
from calibkit.steps.payload.inertia import DEFAULT_GRAVITY, InertialParameters


def typical_compliance(model) -> np.ndarray:
    """Typical joint compliances of a 10 kg-class arm, rad/(N·m) (m/N for prismatic).

    Stiffness from 1e6 N·m/rad at the first joint down to 2e5 N·m/rad at the last, geometric;
    1e7 N/m for prismatic joints. Use the compliance identified in step 04 when it exists.
    """
    n = model.n_joints
    frac = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(1)
    k = 1e6 * (2e5 / 1e6) ** frac
    k = np.where([t == "prismatic" for t in model.joint_types], 1e7, k)
    return 1.0 / k


def deflection_effect(model, q, actual: InertialParameters, declared: InertialParameters,
                      compliance=None, params=None, gravity=DEFAULT_GRAVITY) -> dict:
    """Tool deflection error left when the controller compensates a wrongly declared payload.

    Joints sag by ``Δq = −c ⊙ g(q)`` (``g`` the holding torques, ``c`` the compliance); a
    controller that compensates the sag computes it with the *declared* payload, so the tool
    misses by the deflection of the payload difference:
    ``e = fk(q − c ⊙ g_actual) − fk(q − c ⊙ g_declared)``.

    Parameters
    ----------
    model : KinematicModel
    q : (N, n) array_like
        Poses, rad / m.
    actual, declared : InertialParameters
        The real (identified) payload and the one declared in the controller.
    compliance : (n,) array_like, optional
        rad/(N·m); default :func:`typical_compliance`.
    params : (P,) array_like, optional
        Model parameters.

    Returns
    -------
    dict
        ``error_mm`` (N,) tool position error, ``error_vectors_mm`` (N, 3) in base,
        ``deflection_mm`` (N,) the sag of the actual payload itself, ``torque_error_Nm``
        (N, n) holding-torque difference.
    """
    q = np.atleast_2d(np.asarray(q, float))
    c = typical_compliance(model) if compliance is None else np.asarray(compliance, float)
    if c.shape != (model.n_joints,) or np.any(~np.isfinite(c)) or np.any(c < 0):
        raise DataError(f"Compliance must be {model.n_joints} non-negative values.",
                        where="deflection_effect(compliance=...)", fix="One per joint, rad/(N·m).")
    dyn = RobotDynamics(model, gravity)
    Y = dyn.payload_regressor(q)
    g_a, g_d = Y @ actual.phi, Y @ declared.phi
    p_a = model.fk(q - c * g_a, params)[:, :3, 3]
    p_d = model.fk(q - c * g_d, params)[:, :3, 3]
    p_0 = model.fk(q, params)[:, :3, 3]
    e = (p_a - p_d) * 1e3
    return {"error_mm": np.linalg.norm(e, axis=1), "error_vectors_mm": e,
            "deflection_mm": np.linalg.norm(p_a - p_0, axis=1) * 1e3,
            "torque_error_Nm": g_a - g_d}
