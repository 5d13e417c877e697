"""Writing a :class:`~calibkit.core.kinematics.KinematicModel` out: URDF (loadable by pinocchio, the
same forward kinematics) and the MDH table (the YAML format of
:func:`~calibkit.core.kinematics.load_model`), written atomically."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import ModelError
from calibkit.core.kinematics.transforms import delta_transform


class _Export:
    """URDF and MDH-table output of :class:`~calibkit.core.kinematics.KinematicModel` (a mixin)."""

    def _urdf_origins(self, params):
        """URDF joint origins, the per-joint spin φ_i about z, and the tool origin.

        URDF joint frame i is ``U_i = F_i · Tz(-d_i) · Rz(φ_i)`` (F_i the MDH frame): d_i moves
        into the next origin, and the spin φ_i ∈ {0, π/2} (which commutes with the joint motion)
        keeps every origin's roll-pitch-yaw away from gimbal lock, where rpy loses precision.
        """
        full = self._full(params)
        nj = 5 * len(self.joints)
        base = self.base_nominal @ delta_transform(full[nj: nj + 6])
        tool = self.tool_nominal @ delta_transform(full[nj + 6: nj + 12])
        origins, spins, prev = [], [], base
        for i in range(len(self.joints)):
            alpha, a, beta, theta, d = full[5 * i: 5 * i + 5]
            T = prev @ se3.rot_x(alpha) @ se3.trans([a, 0, 0]) @ se3.rot_y(beta) @ se3.rot_z(theta)
            phi = 0.0 if abs(T[2, 0]) <= abs(T[2, 1]) else math.pi / 2
            origins.append(T @ se3.rot_z(phi))
            spins.append(phi)
            prev = se3.rot_z(-phi) @ se3.trans([0, 0, d])
        return origins, spins, prev @ tool, full

    def to_urdf_string(self, params=None, robot_name=None) -> str:
        """URDF of the chain: ``base_link`` → one link per joint → ``tool``; loadable by pinocchio.

        Forward kinematics are identical to :meth:`fk` (see :meth:`_urdf_origins` for the
        frames). Link inertials, when the model has them, are written in the URDF link frames.
        """
        origins, spins, tool_origin, full = self._urdf_origins(params)
        name = robot_name or self.name
        lines = ['<?xml version="1.0"?>', f'<robot name="{name}">', '  <link name="base_link"/>']
        parent = "base_link"
        for i, (j, T, phi) in enumerate(zip(self.joints, origins, spins)):
            link = f"link_{i + 1}_{j.name}"
            inertial = ""
            if self.link_inertials is not None and self.link_inertials[i] is not None:
                li = self.link_inertials[i]
                Rs = se3.rot_z(-phi)[:3, :3]
                com = Rs @ (np.asarray(li.com, float) + np.array([0, 0, full[5 * i + 4]]))
                Im = Rs @ np.asarray(li.inertia, float) @ Rs.T
                I = [float(v) for v in Im[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]]
                inertial = (
                    f'<inertial><origin xyz="{_fmt(com)}" rpy="0 0 0"/>'
                    f'<mass value="{float(li.mass)!r}"/><inertia ixx="{I[0]!r}" ixy="{I[1]!r}" '
                    f'ixz="{I[2]!r}" iyy="{I[3]!r}" iyz="{I[4]!r}" izz="{I[5]!r}"/></inertial>')
            lines.append(f'  <link name="{link}">{inertial}</link>')
            mimic = ""
            cp = self.coupling.get(j.name)
            if cp and len(cp["joints"]) == 1:  # URDF mimic: one source joint
                (src, mult), = cp["joints"].items()
                mimic = f'<mimic joint="{src}" multiplier="{mult!r}" offset="{cp["offset"]!r}"/>'
            elif cp:
                raise ModelError(f"Joint {j.name!r} is coupled to several joints "
                                 f"{list(cp['joints'])}; URDF's <mimic> takes one.",
                                 where=f"model {self.name}",
                                 fix="Export the MDH table (to_mdh), which keeps the coupling.")
            lines.append(
                f'  <joint name="{j.name}" type="{j.type}"><parent link="{parent}"/>'
                f'<child link="{link}"/>{_urdf_origin(T)}'
                f'<axis xyz="0 0 1"/><limit lower="{float(j.lower)!r}" upper="{float(j.upper)!r}" '
                f'effort="1000" velocity="10"/>{mimic}</joint>')
            parent = link
        if abs(tool_origin[2, 0]) > 0.99:  # gimbal lock: go through an intermediate frame
            lines.append('  <link name="tool_mount"/>')
            lines.append(f'  <joint name="tool_mount_joint" type="fixed"><parent link="{parent}"/>'
                         f'<child link="tool_mount"/>{_urdf_origin(tool_origin @ se3.rot_z(math.pi / 2))}'
                         '</joint>')
            parent, tool_origin = "tool_mount", se3.rot_z(-math.pi / 2)
        lines.append('  <link name="tool"/>')
        lines.append(f'  <joint name="tool_joint" type="fixed"><parent link="{parent}"/>'
                     f'<child link="tool"/>{_urdf_origin(tool_origin)}</joint>')
        lines.append("</robot>")
        return "\n".join(lines) + "\n"

    def to_urdf(self, path, params=None, own_urdf: bool | None = None,
                target2tool=None) -> Path:
        """Write the model as a URDF, atomically, to ``path``.

        For a model loaded from a URDF file (``own_urdf`` None or True): a copy of that URDF
        with the calibrated joint origins written back — same link and joint names, every other
        branch, inertials and meshes kept, plus the fixed frames ``<tool>_calibrated`` and
        (with ``target2tool``, m) ``calibkit_target``
        (:mod:`calibkit.core.kinematics.urdf_writeback`); load it back with
        ``load_model(path, joints=..., tool_frame=<the same tool frame>)``. Otherwise
        (``own_urdf=False``, or an MDH / built-in model): :meth:`to_urdf_string`, the chain
        ``base_link`` → ``tool``; load it back with ``load_model(path, tool_frame="tool")``.
        """
        path = Path(path)
        info = getattr(self, "urdf_origin", None)
        if own_urdf is None:
            own_urdf = bool(info and info.get("source"))
        if own_urdf:
            from calibkit.core.kinematics.urdf_writeback import write_back_urdf_string

            text = write_back_urdf_string(self, params, target2tool)
        else:
            text = self.to_urdf_string(params)
        _atomic_write_text(path, text)
        return path

    def to_corrections_yaml(self, path, params=None) -> Path:
        """The corrections written back into the user's URDF, as YAML (per joint: origin xyz m /
        rpy rad, nominal, change in mm / mrad)."""
        import yaml

        from calibkit.core.kinematics.urdf_writeback import corrections

        path = Path(path)
        text = ("# calibkit: calibrated URDF joint origins (xyz m, rpy rad) and their change "
                "from the nominal URDF (mm, mrad)\n")
        text += yaml.safe_dump(corrections(self, params), sort_keys=False, width=120)
        _atomic_write_text(path, text)
        return path

    def to_mdh_dict(self, params=None) -> dict:
        """The model as an MDH table (the YAML format of :func:`load_model`)."""
        m = self.with_params(params)
        joints = []
        for i, j in enumerate(m.joints):
            row = {"name": j.name, "type": j.type, "alpha": float(j.alpha), "a": float(j.a),
                   "d": float(j.d), "theta": float(j.theta)}
            if j.beta != 0.0 or j.hayati:
                row["beta"] = float(j.beta)
            row["lower"], row["upper"] = float(j.lower), float(j.upper)
            if m.link_inertials is not None and m.link_inertials[i] is not None:
                li = m.link_inertials[i]
                row["mass"] = float(li.mass)
                row["com"] = [float(v) for v in li.com]
                row["inertia"] = np.asarray(li.inertia, float).tolist()
            joints.append(row)
        out = {"name": m.name, "joints": joints}
        for key, T in (("base", m.base_nominal), ("tool", m.tool_nominal)):
            xyz, rpy = se3.xyz_rpy_from_matrix(T)
            out[key] = {"xyz": [float(v) for v in xyz]}
            if abs(T[2, 0]) < 0.99:
                out[key]["rpy"] = [float(v) for v in rpy]
            else:  # near gimbal lock rpy loses precision: write the matrix
                out[key]["rotation"] = T[:3, :3].tolist()
        out["hayati"] = m.hayati_joints
        if m.coupling:  # coupled joints (calibkit.core.kinematics.coupling), as read back
            out["coupling"] = {cj: {"joints": dict(v["joints"]), "offset": v["offset"]}
                               for cj, v in m.coupling.items()}
        return out

    def to_mdh(self, path, params=None) -> Path:
        """Write the model (with ``params``) as an MDH table YAML file, atomically."""
        import yaml

        path = Path(path)
        text = ("# calibkit MDH table: lengths m, angles rad; row i = alpha_{i-1}, a_{i-1}, "
                "beta_{i-1} (Hayati), theta_i, d_i\n")
        text += yaml.safe_dump(self.to_mdh_dict(params), sort_keys=False, width=120)
        _atomic_write_text(path, text)
        return path


def _urdf_origin(T) -> str:
    xyz, rpy = se3.xyz_rpy_from_matrix(T)
    return f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def _atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
