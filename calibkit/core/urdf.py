"""URDF through pinocchio: :class:`PinocchioChain`, a parsed URDF with its active joints.

pinocchio parses the URDF and gives the joint axis lines at the reference configuration
(active joints at zero, every other joint at its neutral value);
:func:`calibkit.core.kinematics.from_urdf.load_urdf` rewrites the chain in MDH/Hayati form with
exactly the same forward kinematics (:func:`~calibkit.core.kinematics.mdh_from_axes`). This module
imports nothing from :mod:`calibkit.core.kinematics`: the dependency goes one way (kinematics → urdf).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from calibkit.core.errors import ModelError
from calibkit.core.urdf_check import check_urdf_tree, quiet_stderr

_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
             "JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
             "JointModelRevoluteUnboundedUnaligned")
_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")


class PinocchioChain:
    """A pinocchio model with the active-joint ↔ configuration mapping of a calibkit chain.

    Used by the URDF loader and, as an independent reference, by tests and the virtual cell.

    Parameters
    ----------
    urdf : str or Path
        URDF file path, or the URDF text itself when it starts with ``<``.
    base_frame, tool_frame : str, optional
    joints : list of str, optional
    """

    def __init__(self, urdf, base_frame=None, tool_frame=None, joints=None):
        import pinocchio as pin

        self.pin = pin
        text = str(urdf)
        where = "URDF text" if text.lstrip().startswith("<") else text
        noise: list = []  # pinocchio/urdfdom's own C++ stderr lines
        try:
            if text.lstrip().startswith("<"):
                check_urdf_tree(text, where)  # loops crash pinocchio: check the tree first
                with quiet_stderr(noise):
                    self.model = pin.buildModelFromXML(text)
            else:
                if not Path(text).is_file():
                    raise ModelError("URDF file not found.", where=text,
                                     fix=("check the path of the URDF (or pass the URDF text "
                                          "itself)."))
                check_urdf_tree(read_urdf_text(text), where)
                with quiet_stderr(noise):
                    self.model = pin.buildModelFromUrdf(text)
        except ModelError:
            raise
        except Exception as e:  # pinocchio raises ValueError/RuntimeError with its own text
            said = re.sub(r"\s*at line \d+ in \S+", "", " ".join(" ".join(noise).split()))[:300]
            raise ModelError(f"pinocchio could not parse the URDF: {e}"
                             + (f" (urdfdom: {said})" if said else ""), where=where,
                             fix="Check the file is a valid URDF (check_urdf from urdfdom).") from None
        self.where = where
        # the URDF's text, for what pinocchio's model does not keep (<mimic> couplings)
        self.urdf_text = text if text.lstrip().startswith("<") else read_urdf_text(text)
        self.data = self.model.createData()
        m = self.model
        frame_names = [f.name for f in m.frames]
        links = [f.name for f in m.frames if f.type == pin.FrameType.BODY]
        if base_frame is None:
            base_frame = frame_names[0]  # "universe"
        if tool_frame is None:
            if not links:
                raise ModelError("The URDF has no links.", where=where,
                                 fix=("check the file: a URDF lists its <link> and <joint> elements "
                                      "inside <robot>."))
            tool_frame = links[-1]
        for label, name in (("base_frame", base_frame), ("tool_frame", tool_frame)):
            if not m.existFrame(name):
                raise ModelError(f"{label} {name!r} is not a frame of the URDF.", where=where,
                                 fix=f"Use one of its links, e.g. {links[:6]}{' …' if len(links) > 6 else ''}.")
        self.base_frame, self.tool_frame = base_frame, tool_frame
        self.base_fid = m.getFrameId(base_frame)
        self.tool_fid = m.getFrameId(tool_frame)
        tool_path = self._ancestors(m.frames[self.tool_fid].parentJoint)
        base_path = set(self._ancestors(m.frames[self.base_fid].parentJoint))
        chain = [j for j in tool_path if j not in base_path]
        if joints is None:
            joints = [m.names[j] for j in chain if m.joints[j].nv == 1]
            if not joints:
                raise ModelError(f"No movable joint between {base_frame!r} and {tool_frame!r}.",
                                 where=where, fix="Check the frame names.")
        joints = list(joints)
        self.joint_ids = []
        for name in joints:
            if not m.existJointName(name):
                raise ModelError(f"Joint {name!r} is not in the URDF.", where=where,
                                 fix=f"Use joint names from the URDF, e.g. {list(m.names)[1:8]}.")
            jid = m.getJointId(name)
            if jid not in chain:
                raise ModelError(f"Joint {name!r} does not move {tool_frame!r} relative to "
                                 f"{base_frame!r}.", where=where,
                                 fix="List only joints on the path between base_frame and tool_frame.")
            self.joint_ids.append(jid)
        order = [chain.index(j) for j in self.joint_ids]
        if order != sorted(order):
            raise ModelError(f"Joints {joints} are not in base-to-tip order.", where=where,
                             fix=f"Order them as {[m.names[j] for j in chain if j in self.joint_ids]}.")
        self.joint_names = joints
        self.types = []
        for jid, name in zip(self.joint_ids, joints):
            short = m.joints[jid].shortname()
            if short in _REVOLUTE:
                self.types.append("revolute")
            elif short in _PRISMATIC:
                self.types.append("prismatic")
            else:
                raise ModelError(f"Joint {name!r} is a {short}; calibkit models revolute and "
                                 "prismatic joints only.", where=where,
                                 fix=("make the joint fixed, revolute or prismatic in the URDF, or "
                                      "choose the joints with --joints."))
        self.q_neutral = pin.neutral(m)

    def _ancestors(self, jid):
        out = []
        while jid > 0:
            out.append(jid)
            jid = self.model.parents[jid]
        return out[::-1]

    def configuration(self, q_active: np.ndarray) -> np.ndarray:
        """Pinocchio configuration vector from active joint values (others neutral)."""
        qp = self.q_neutral.copy()
        for k, jid in enumerate(self.joint_ids):
            iq, nq = self.model.idx_qs[jid], self.model.nqs[jid]
            if nq == 1:
                qp[iq] = q_active[k]
            else:  # unbounded revolute: (cos, sin)
                qp[iq], qp[iq + 1] = math.cos(q_active[k]), math.sin(q_active[k])
        return qp

    def fk(self, q) -> np.ndarray:
        """tool2base from pinocchio, (N, 4, 4), for active joints ``q`` (N, n)."""
        pin = self.pin
        q = np.atleast_2d(np.asarray(q, float))
        out = np.empty((q.shape[0], 4, 4))
        for k, qa in enumerate(q):
            pin.framesForwardKinematics(self.model, self.data, self.configuration(qa))
            out[k] = (self.data.oMf[self.base_fid].inverse() * self.data.oMf[self.tool_fid]).homogeneous
        return out

    def limits(self):
        m = self.model
        lo, hi = [], []
        for jid, t in zip(self.joint_ids, self.types):
            iq, nq = m.idx_qs[jid], m.nqs[jid]
            if nq == 2:
                lo.append(-math.pi)
                hi.append(math.pi)
                continue
            a, b = float(m.lowerPositionLimit[iq]), float(m.upperPositionLimit[iq])
            if not (math.isfinite(a) and math.isfinite(b)) or a >= b or max(abs(a), abs(b)) > 1e3:
                a, b = (-math.pi, math.pi) if t == "revolute" else (-1.0, 1.0)
            lo.append(a)
            hi.append(b)
        return np.array(lo), np.array(hi)

    def axes_at_zero(self):
        """Points (n, 3) and unit directions (n, 3) of the active axes in the base frame at zero."""
        pin = self.pin
        m, d = self.model, self.data
        qp = self.configuration(np.zeros(len(self.joint_ids)))
        pin.computeJointJacobians(m, d, qp)
        pin.updateFramePlacements(m, d)
        base_inv = d.oMf[self.base_fid].inverse()
        points, dirs = [], []
        for jid, t in zip(self.joint_ids, self.types):
            Jl = pin.getJointJacobian(m, d, jid, pin.ReferenceFrame.LOCAL)
            col = Jl[:, m.idx_vs[jid]]
            local = col[3:] if t == "revolute" else col[:3]
            M = base_inv * d.oMi[jid]
            points.append(M.translation.copy())
            dirs.append(M.rotation @ (local / np.linalg.norm(local)))
        tool = (base_inv * d.oMf[self.tool_fid]).homogeneous
        return np.array(points), np.array(dirs), tool, qp


def read_urdf_text(path) -> str:
    """The text of a URDF file, with a :class:`ModelError` when it cannot be read."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ModelError(f"The URDF cannot be read ({e.__class__.__name__}: {e}).", where=str(path),
                         fix="Give a readable UTF-8 URDF file.") from None
