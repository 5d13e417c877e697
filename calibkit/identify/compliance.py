"""Joint compliance: the gravity torques (pinocchio RNEA on the model's URDF, with a payload)
that make a joint of compliance c deflect by c·τ."""

from __future__ import annotations

import numpy as np

from calibkit.errors import CalibkitError
from calibkit.kinematics import KinematicModel


def gravity_torques(model: KinematicModel, q: np.ndarray, payload_kg: float = 0.0,
                    payload_com=(0.0, 0.0, 0.0), gravity=(0.0, 0.0, -9.81)) -> np.ndarray:
    """Joint torques (N·m; N for prismatic) that gravity puts on the joints, (N, n).

    Uses pinocchio's RNEA (``computeGeneralizedGravity``, which returns the torque the motors
    must apply, g(q)) on the model's URDF, with the payload as a point mass at ``payload_com``
    in the tool frame; gravity's own torque is −g(q), so a joint of compliance c (rad/(N·m))
    sags by c·τ. ``gravity`` is in the base frame.
    """
    import pinocchio as pin

    from calibkit.urdf import PinocchioChain

    if model.link_inertials is None and payload_kg == 0:
        raise CalibkitError(f"Model {model.name!r} has no link masses, so gravity torques are "
                            "unknown.", fix="Add mass/com per joint to the MDH table, or use a "
                            "URDF with inertials, or choose level 'full'.")
    key = (float(payload_kg), tuple(np.asarray(payload_com, float)), tuple(gravity))
    cache = model.__dict__.setdefault("_gravity_models", {})  # models are never mutated
    if key not in cache:
        chain = PinocchioChain(model.to_urdf_string(), tool_frame="tool")
        m = chain.model
        m.gravity = pin.Motion(np.asarray(gravity, float), np.zeros(3))
        if payload_kg > 0:
            f = m.frames[chain.tool_fid]
            placement = f.placement * pin.SE3(np.eye(3), np.asarray(payload_com, float))
            m.appendBodyToJoint(f.parentJoint,
                                pin.Inertia(payload_kg, np.zeros(3), np.zeros((3, 3))), placement)
        cache[key] = (chain, m, m.createData())
    chain, m, d = cache[key]
    q = np.atleast_2d(q)
    out = np.empty_like(q)
    for k, qa in enumerate(q):
        tau = pin.computeGeneralizedGravity(m, d, chain.configuration(qa))
        out[k] = [-tau[m.idx_vs[j]] for j in chain.joint_ids]
    return out
