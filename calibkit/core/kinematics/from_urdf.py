"""URDF → :class:`~calibkit.core.kinematics.KinematicModel`: the axis lines of a
:class:`~calibkit.core.urdf.PinocchioChain` rewritten in MDH/Hayati form, with the link inertials
carried by each active joint."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calibkit.core.kinematics.axes import mdh_from_axes
from calibkit.core.kinematics.coupling import urdf_mimic_coupling
from calibkit.core.kinematics.model import DEFAULT_PARALLEL_TOL, KinematicModel, LinkInertial
from calibkit.core.kinematics.urdf_writeback import remember_urdf
from calibkit.core.urdf import PinocchioChain


def load_urdf(path, base_frame=None, tool_frame=None, joints=None, hayati=None,
              parallel_tol: float = DEFAULT_PARALLEL_TOL) -> KinematicModel:
    """Load a URDF as an MDH/Hayati :class:`KinematicModel` (see :func:`calibkit.load_model`)."""
    pin_chain = PinocchioChain(path, base_frame, tool_frame, joints)
    points, dirs, tool, qp = pin_chain.axes_at_zero()
    lo, hi = pin_chain.limits()
    mdh_joints, base, tool_nom, frames = mdh_from_axes(
        pin_chain.joint_names, pin_chain.types, points, dirs, tool, lo, hi, parallel_tol, hayati)
    inertials = _link_inertials(pin_chain, frames, qp)
    name = pin_chain.model.name or (Path(str(path)).stem if not str(path).lstrip().startswith("<") else "urdf")
    pm = pin_chain.model
    tool_path = pin_chain._ancestors(pm.frames[pin_chain.tool_fid].parentJoint)
    base_path = set(pin_chain._ancestors(pm.frames[pin_chain.base_fid].parentJoint))
    path = [pm.names[j] for j in tool_path if j not in base_path]
    coupling = urdf_mimic_coupling(pin_chain.urdf_text, pin_chain.joint_names, path) \
        if getattr(pin_chain, "urdf_text", None) else {}
    model = KinematicModel(name, mdh_joints, base, tool_nom, inertials, source=str(path),
                           coupling=coupling)
    remember_urdf(model, pin_chain)  # to write calibrated values back into this URDF
    return model


def _link_inertials(chain: PinocchioChain, frames: np.ndarray, qp):
    """Inertia of everything rigidly carried by each active joint, in its MDH frame at zero."""
    pin = chain.pin
    m, d = chain.model, chain.data
    pin.forwardKinematics(m, d, qp)
    base_inv = d.oMf[chain.base_fid].inverse()
    active = {jid: k for k, jid in enumerate(chain.joint_ids)}
    total = [pin.Inertia.Zero() for _ in chain.joint_ids]
    for jid in range(1, m.njoints):
        a = jid
        while a > 0 and a not in active:
            a = m.parents[a]
        if a == 0:
            continue
        k = active[a]
        frame_k = pin.SE3(frames[k][:3, :3], frames[k][:3, 3])
        placement = frame_k.inverse() * base_inv * d.oMi[jid]
        total[k] = total[k] + placement.act(m.inertias[jid])
    out = []
    for I in total:
        if I.mass <= 0:
            out.append(None)
            continue
        out.append(LinkInertial(float(I.mass), np.array(I.lever), np.array(I.inertia)))
    return out if any(x is not None for x in out) else None
