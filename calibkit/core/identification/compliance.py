"""Joint compliance: the gravity torques (pinocchio RNEA on the model's URDF, with a payload)
that make a joint of compliance c deflect by c·τ.

Two models of the arm's own weight:

* **mass-based** (the model has link inertials: a URDF with ``<inertial>``, an MDH table with
  ``mass``/``com``): RNEA on those masses; the fitted compliance is the joint's, rad/(N·m).
* **lumped** (no link masses: most MDH tables, URDFs without inertials, the built-in ``ur10``):
  an elasto-static model identifiable from positions alone. Each link — from joint i's frame to
  joint i+1's (the last one to the tool) — carries a point mass at its mid-point, proportional
  to its length (:data:`LUMPED_KG_PER_M`, a typical density of industrial arms); the payload,
  when declared, keeps its real mass and centre of mass. The configuration dependence of each
  joint's gravity torque then comes from the kinematics alone; the fitted per-joint
  "compliance" is a lumped gravity-compliance scale that absorbs the unknown true masses
  (c_fitted ≈ c_true · τ_true/τ_lumped). The deflection it predicts, c·τ, is what matters and
  what is validated; the value itself is a true compliance only as far as the lumped masses are
  right. :func:`gravity_model` says which model a model gets.

Coupled joints (:mod:`calibkit.core.kinematics.coupling`): RNEA runs on every joint of the chain
and the torques are mapped to the independent joints by the coupling's transpose (virtual
work, τ = Cᵀ·τ_chain); the compliance is per independent joint.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.kinematics import KinematicModel
from calibkit.core.kinematics.model import LinkInertial

#: Mass per metre of link of the lumped model, kg/m (its scale is fitted with the compliances).
LUMPED_KG_PER_M = 10.0
#: Smallest lumped link mass, kg (links of zero length: wrists).
LUMPED_MIN_KG = 0.2


def gravity_model(model: KinematicModel) -> str:
    """``"mass-based"`` when the model has link inertials, else ``"lumped"``."""
    return "lumped" if model.link_inertials is None else "mass-based"


def lumped_inertials(model: KinematicModel) -> list:
    """The lumped model's link masses: per joint a point mass at the mid-point of its link,
    :data:`LUMPED_KG_PER_M` per metre (at least :data:`LUMPED_MIN_KG`), in the joint's frame."""
    q0 = np.clip(np.zeros(model.n_joints), model.lower, model.upper)
    F = model.joint_frames(q0[None])[0]  # frame 0, joints 1..n (every chain joint), tool
    out = []
    for i in range(len(model.joints)):
        a, b = F[i + 1], F[i + 2]
        r = a[:3, :3].T @ (b[:3, 3] - a[:3, 3])  # next origin in joint i's frame
        mass = max(LUMPED_KG_PER_M * float(np.linalg.norm(r)), LUMPED_MIN_KG)
        out.append(LinkInertial(mass, 0.5 * r, np.zeros((3, 3))))
    return out


def gravity_torques(model: KinematicModel, q: np.ndarray, payload_kg: float = 0.0,
                    payload_com=(0.0, 0.0, 0.0), gravity=(0.0, 0.0, -9.81)) -> np.ndarray:
    """Joint torques (N·m; N for prismatic) that gravity puts on the joints, (N, n).

    Uses pinocchio's RNEA (``computeGeneralizedGravity``, which returns the torque the motors
    must apply, g(q)) on the model's URDF, with the payload as a point mass at ``payload_com``
    in the tool frame; gravity's own torque is −g(q), so a joint of compliance c (rad/(N·m))
    sags by c·τ. ``gravity`` is in the base frame. A model without link masses gets the lumped
    masses of :func:`lumped_inertials` (see the module docstring).
    """
    import pinocchio as pin

    from calibkit.core.urdf import PinocchioChain

    key = (float(payload_kg), tuple(np.asarray(payload_com, float)), tuple(gravity))
    cache = model.__dict__.setdefault("_gravity_models", {})  # models are never mutated
    if key not in cache:
        src = model
        if model.link_inertials is None or model.coupling:  # RNEA on every chain joint
            src = KinematicModel(model.name, model.joints, model.base_nominal, model.tool_nominal,
                                 model.link_inertials if model.link_inertials is not None
                                 else lumped_inertials(model))
        chain = PinocchioChain(src.to_urdf_string(), tool_frame="tool")
        m = chain.model
        m.gravity = pin.Motion(np.asarray(gravity, float), np.zeros(3))
        if payload_kg > 0:
            f = m.frames[chain.tool_fid]
            placement = f.placement * pin.SE3(np.eye(3), np.asarray(payload_com, float))
            m.appendBodyToJoint(f.parentJoint,
                                pin.Inertia(payload_kg, np.zeros(3), np.zeros((3, 3))), placement)
        cache[key] = (chain, m, m.createData())
    chain, m, d = cache[key]
    q = np.atleast_2d(np.asarray(q, float))
    qc = model.chain_q(q) if model.coupling else q
    out = np.empty_like(qc)
    for k, qa in enumerate(qc):
        tau = pin.computeGeneralizedGravity(m, d, chain.configuration(qa))
        out[k] = [-tau[m.idx_vs[j]] for j in chain.joint_ids]
    return out @ model._C if model.coupling else out
