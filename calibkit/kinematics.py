"""Kinematic model for identification: modified-DH (Craig) with Hayati β, base and tool frames.

Row ``i`` of the table (one per joint, base to tip) maps frame ``i-1`` to frame ``i``::

    T_{i-1,i}(q_i) = Rx(alpha) · Tx(a) · Ry(beta) · Rz(theta [+ q_i]) · Tz(d [+ q_i])

with ``alpha, a`` = Craig's α_{i-1}, a_{i-1}, ``theta, d`` = θ_i, d_i, and ``beta`` = Hayati's
β_{i-1} (Hayati & Mirmirani 1985). Where axis i-1 and axis i are within ``parallel_tol`` of
parallel, plain MDH is ill-conditioned — the common normal slides far along the axis, so d_{i-1}
runs away and d_i compensates — so β_{i-1} becomes a parameter and d_{i-1} is held fixed.

The whole chain is::

    tool2base = B_nom · δ(base) · T_{0,1} ··· T_{n-1,n} · T_nom · δ(tool)
    δ(x, y, z, rx, ry, rz) = Tx(x) · Ty(y) · Tz(z) · Rx(rx) · Ry(ry) · Rz(rz)

so the 6 base and 6 tool parameters are small corrections (nominal 0) after a fixed nominal
pose; they never meet the gimbal lock of an absolute roll-pitch-yaw.

Because every parameter enters through one elementary rotation or translation, the
identification Jacobian is analytic: the column of a parameter is the unit twist of its
elementary motion, expressed at the tool (as in a geometric joint Jacobian). Written by hand
because no maintained library offers MDH/Hayati identification Jacobians with respect to the
geometric parameters; pinocchio is used for URDF parsing and as the independent reference.
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from calibkit import se3
from calibkit.errors import ModelError

JOINT_PARAMS = ("alpha", "a", "beta", "theta", "d")
FRAME_PARAMS = ("x", "y", "z", "rx", "ry", "rz")
BUILTIN_ROBOTS = ("ur10e", "ur10", "irb2600", "kinova_gen3")
DEFAULT_PARALLEL_TOL = math.radians(1.0)


@dataclass
class Joint:
    """One row of the MDH/Hayati table (lengths m, angles rad)."""

    name: str
    type: str = "revolute"  # "revolute" | "prismatic"
    alpha: float = 0.0
    a: float = 0.0
    beta: float = 0.0
    theta: float = 0.0
    d: float = 0.0
    lower: float = -math.pi
    upper: float = math.pi
    hayati: bool = False  # this row uses beta; the previous row's d is then fixed


@dataclass
class LinkInertial:
    """Mass (kg), centre of mass (m) and inertia about the CoM (kg·m²), in the joint's MDH frame."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))


class KinematicModel:
    """A serial chain in modified-DH + Hayati form with base and tool frames.

    Build one with :func:`load_model`. Instances are never mutated; :meth:`with_params`
    returns a new model.

    Attributes
    ----------
    name : str
    joints : list of Joint
    base_nominal, tool_nominal : (4, 4) arrays
        Fixed nominal poses that the base and tool corrections are applied after.
    param_names : list of str
        Active parameters (those an identification may estimate), in vector order.
    nominal_params : (P,) array
    link_inertials : list of LinkInertial or None, one per joint
    """

    def __init__(self, name, joints, base_nominal=None, tool_nominal=None,
                 link_inertials=None, source=None):
        self.name = str(name)
        self.joints = [copy.copy(j) for j in joints]
        self.base_nominal = np.eye(4) if base_nominal is None else np.array(base_nominal, float)
        self.tool_nominal = np.eye(4) if tool_nominal is None else np.array(tool_nominal, float)
        self.link_inertials = link_inertials
        self.source = source
        n = len(self.joints)
        if n == 0:
            raise ModelError("The model has no joints.", where=str(source),
                             fix="List at least one active joint.")
        # Full vector: 5 per joint, then base 6, then tool 6.
        full = []
        for j in self.joints:
            full += [j.alpha, j.a, j.beta, j.theta, j.d]
        full += [0.0] * 12
        self._full_nominal = np.array(full, dtype=float)
        names, active = [], []
        for i, j in enumerate(self.joints):
            next_hayati = i + 1 < n and self.joints[i + 1].hayati
            for p in JOINT_PARAMS:
                names.append(f"{j.name}.{p}")
                active.append(not ((p == "beta" and not j.hayati) or (p == "d" and next_hayati)))
        for frame in ("base", "tool"):
            for p in FRAME_PARAMS:
                names.append(f"{frame}.{p}")
                active.append(True)
        self._full_names = names
        self._active = np.array(active)
        self._active_index = np.flatnonzero(self._active)
        self.param_names = [names[k] for k in self._active_index]
        self.nominal_params = self._full_nominal[self._active_index].copy()
        self._revolute = np.array([j.type == "revolute" for j in self.joints])

    # ------------------------------------------------------------------ basic facts
    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def joint_types(self) -> list[str]:
        return [j.type for j in self.joints]

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.joints])

    @property
    def hayati_joints(self) -> list[str]:
        """Names of the joints whose row uses Hayati's β (previous axis near-parallel)."""
        return [j.name for j in self.joints if j.hayati]

    def __repr__(self) -> str:
        return (f"KinematicModel({self.name!r}, {self.n_joints} joints, "
                f"{len(self.param_names)} parameters, hayati={self.hayati_joints})")

    # ------------------------------------------------------------------ parameters
    def _full(self, params) -> np.ndarray:
        if params is None:
            return self._full_nominal
        params = np.asarray(params, dtype=float)
        if params.shape != (len(self.param_names),):
            raise ModelError(
                f"Parameter vector has shape {params.shape}, expected ({len(self.param_names)},).",
                where=f"model {self.name}", fix="Pass a vector ordered like model.param_names.")
        if not np.all(np.isfinite(params)):
            bad = [self.param_names[k] for k in np.flatnonzero(~np.isfinite(params))]
            raise ModelError(f"Parameters are not finite: {bad}.", where=f"model {self.name}")
        full = self._full_nominal.copy()
        full[self._active_index] = params
        return full

    def params_dict(self, params=None) -> dict[str, float]:
        """Active parameters as ``{name: value}`` (SI)."""
        p = self.nominal_params if params is None else np.asarray(params, float)
        return dict(zip(self.param_names, map(float, p)))

    def params_from_dict(self, values: dict[str, float]) -> np.ndarray:
        """Active parameter vector from a (partial) ``{name: value}``; missing names are nominal."""
        p = self.nominal_params.copy()
        index = {n: k for k, n in enumerate(self.param_names)}
        for name, v in values.items():
            if name not in index:
                raise ModelError(f"Unknown parameter {name!r}.", where=f"model {self.name}",
                                 fix=f"Use one of model.param_names ({len(index)} names).")
            p[index[name]] = v
        return p

    def with_params(self, params) -> "KinematicModel":
        """A new model whose nominal geometry is ``params`` (base/tool corrections folded in)."""
        full = self._full(params)
        joints = []
        for i, j in enumerate(self.joints):
            jj = copy.copy(j)
            jj.alpha, jj.a, jj.beta, jj.theta, jj.d = full[5 * i: 5 * i + 5]
            joints.append(jj)
        nj = 5 * self.n_joints
        base = self.base_nominal @ delta_transform(full[nj: nj + 6])
        tool = self.tool_nominal @ delta_transform(full[nj + 6: nj + 12])
        return KinematicModel(self.name, joints, base, tool, self.link_inertials, self.source)

    # ------------------------------------------------------------------ kinematics
    def _check_q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            q = q[None, :]
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise ModelError(
                f"Joint array has shape {q.shape}, expected (N, {self.n_joints}).",
                where=f"model {self.name} (joints {self.joint_names})",
                fix="Pass one row per pose and one column per joint, in model.joint_names order.")
        return q

    def _chain(self, q, params):
        """Batched frames along the chain.

        Returns
        -------
        frames : (N, n + 2, 4, 4)
            Frame 0 (base after its correction), MDH frames 1..n, tool.
        full : (P_full,) parameter vector
        """
        q = self._check_q(q)
        full = self._full(params)
        N, n = q.shape[0], self.n_joints
        nj = 5 * n
        frames = np.empty((N, n + 2, 4, 4))
        F = np.broadcast_to(self.base_nominal @ delta_transform(full[nj: nj + 6]), (N, 4, 4))
        frames[:, 0] = F
        for i in range(n):
            alpha, a, beta, theta, d = full[5 * i: 5 * i + 5]
            G = F @ _row_constant(alpha, a, beta, theta)
            # G · Rz(q) · Tz(d) (revolute) or G · Tz(d + q) (prismatic), column by column:
            # cheaper than building the joint matrices and a second batched product
            F = np.empty((N, 4, 4))
            if self._revolute[i]:
                c, sn = np.cos(q[:, i])[:, None], np.sin(q[:, i])[:, None]
                F[:, :, 0] = G[:, :, 0] * c + G[:, :, 1] * sn
                F[:, :, 1] = G[:, :, 1] * c - G[:, :, 0] * sn
                F[:, :, 3] = G[:, :, 2] * d + G[:, :, 3]
            else:
                F[:, :, :2] = G[:, :, :2]
                F[:, :, 3] = G[:, :, 2] * (d + q[:, i])[:, None] + G[:, :, 3]
            F[:, :, 2] = G[:, :, 2]
            frames[:, i + 1] = F
        frames[:, n + 1] = F @ (self.tool_nominal @ delta_transform(full[nj + 6: nj + 12]))
        return frames, full

    def _param_axes(self, frames, full):
        """Unit axis and a point on it, in the base frame, of every parameter's elementary motion.

        Every parameter enters as one rotation about, or translation along, an axis of a frame
        that is a constant offset from one of the chain's frames ("group": base, the frame
        before joint i, or the last joint frame for the tool).

        Returns
        -------
        axes, points : (N, P_full, 3) arrays
        is_rotation : (P_full,) bool array
        """
        N, n = frames.shape[0], self.n_joints
        nj = 5 * n
        axes = np.empty((N, nj + 12, 3))
        points = np.zeros((N, nj + 12, 3))
        rot = np.zeros(nj + 12, bool)

        def place(G, sl, local_axes, local_points):
            axes[:, sl] = local_axes @ np.swapaxes(G[:, :3, :3], 1, 2)
            points[:, sl] = local_points @ np.swapaxes(G[:, :3, :3], 1, 2) + G[:, None, :3, 3]

        def frame_ops(T_nom, v):
            """Local axes/points of Tx Ty Tz Rx Ry Rz applied after T_nom."""
            R0, t0 = T_nom[:3, :3], T_nom[:3, 3]
            cx, sx, cy, sy = math.cos(v[3]), math.sin(v[3]), math.cos(v[4]), math.sin(v[4])
            rx_ey = np.array([0.0, cx, sx])
            rxy_ez = np.array([sy, -sx * cy, cx * cy])
            la = np.stack([R0[:, 0], R0[:, 1], R0[:, 2], R0[:, 0], R0 @ rx_ey, R0 @ rxy_ez])
            lp = np.tile(t0 + R0 @ v[:3], (6, 1))
            return la, lp

        eye = np.broadcast_to(np.eye(4), (N, 4, 4))
        la, lp = frame_ops(self.base_nominal, full[nj: nj + 6])
        place(eye, slice(nj, nj + 6), la, lp)
        rot[nj + 3: nj + 6] = True
        # all joints at once: local axes (n, 5, 3) and points in the frame before each joint
        al, a_, be = full[0:nj:5], full[1:nj:5], full[2:nj:5]
        cx, sx, cy, sy = np.cos(al), np.sin(al), np.cos(be), np.sin(be)
        la = np.zeros((n, 5, 3))
        la[:, 0:2, 0] = 1.0
        la[:, 2, 1], la[:, 2, 2] = cx, sx
        la[:, 3, 0], la[:, 3, 1], la[:, 3, 2] = sy, -sx * cy, cx * cy
        la[:, 4] = la[:, 3]
        lp = np.zeros((n, 5, 3))
        lp[:, 2:, 0] = a_[:, None]
        GR = np.swapaxes(frames[:, :n, :3, :3], 2, 3)  # (N, n, 3, 3) transposed rotations
        axes[:, :nj] = (la @ GR).reshape(N, nj, 3)
        points[:, :nj] = (lp @ GR + frames[:, :n, None, :3, 3]).reshape(N, nj, 3)
        rot[:nj] = np.tile([True, False, True, True, False], n)
        la, lp = frame_ops(self.tool_nominal, full[nj + 6: nj + 12])
        place(frames[:, n], slice(nj + 6, nj + 12), la, lp)
        rot[nj + 9: nj + 12] = True
        return axes, points, rot

    def fk(self, q, params=None) -> np.ndarray:
        """Forward kinematics.

        Parameters
        ----------
        q : (N, n) array
            Joint positions (rad for revolute, m for prismatic), columns in ``joint_names`` order.
        params : (P,) array, optional
            Active parameters (default: nominal).

        Returns
        -------
        (N, 4, 4) array
            tool2base transforms.
        """
        return self._chain(q, params)[0][:, -1].copy()

    def joint_frames(self, q, params=None) -> np.ndarray:
        """Frames along the chain for drawing: base (after its correction), MDH frames 1..n, tool.

        Returns
        -------
        (N, n + 2, 4, 4) array, each frame2base.
        """
        return self._chain(q, params)[0]

    def identification_jacobian(self, q, params=None, kind: str = "position") -> np.ndarray:
        """Analytic Jacobian of the tool pose with respect to the active parameters.

        Parameters
        ----------
        q : (N, n) array
        params : (P,) array, optional
        kind : {"position", "pose"}
            ``position``: rows ``[x, y, z]`` of each pose (3N rows). ``pose``: rows
            ``[x, y, z, φx, φy, φz]`` per pose (6N rows), φ the small rotation of the tool in
            the base frame (``R_new ≈ (I + [φ]×) R``), matching :func:`calibkit.se3.pose_error`.

        Returns
        -------
        (3N, P) or (6N, P) array (m per unit, rad per unit).
        """
        return self.fk_and_jacobian(q, params, kind)[1]

    def fk_and_jacobian(self, q, params=None, kind: str = "pose"):
        """:meth:`fk` and :meth:`identification_jacobian` from one pass along the chain.

        Returns
        -------
        tool2base : (N, 4, 4) array
        J : (3N, P) or (6N, P) array
        """
        if kind not in ("position", "pose"):
            raise ModelError(f"Unknown Jacobian kind {kind!r}.", fix="Use 'position' or 'pose'.")
        frames, full = self._chain(q, params)
        axes, points, rot = self._param_axes(frames, full)
        idx = self._active_index
        axes, points, rot = axes[:, idx], points[:, idx], rot[idx]
        p_tool = frames[:, -1, :3, 3]
        N, P = axes.shape[0], idx.size
        J = np.zeros((N, 6 if kind == "pose" else 3, P))
        lin = _cross(axes, p_tool[:, None, :] - points)
        J[:, :3, :] = np.where(rot[None, :, None], lin, axes).transpose(0, 2, 1)
        if kind == "pose":
            J[:, 3:, :] = np.where(rot[None, :, None], axes, 0.0).transpose(0, 2, 1)
        return frames[:, -1].copy(), J.reshape(-1, P)

    def joint_jacobian(self, q, params=None) -> np.ndarray:
        """Geometric Jacobian of the tool w.r.t. the joints, (N, 6, n): rows [v; ω] in base."""
        frames, full = self._chain(q, params)
        axes, points, _ = self._param_axes(frames, full)
        n = self.n_joints
        # joint i moves like its row's theta (revolute) or d (prismatic) parameter
        k = 5 * np.arange(n) + np.where(self._revolute, 3, 4)
        ax, pt = axes[:, k], points[:, k]
        p_tool = frames[:, -1, :3, 3]
        J = np.zeros((frames.shape[0], 6, n))
        lin = _cross(ax, p_tool[:, None, :] - pt)
        J[:, :3, :] = np.where(self._revolute[None, :, None], lin, ax).transpose(0, 2, 1)
        J[:, 3:, :] = np.where(self._revolute[None, :, None], ax, 0.0).transpose(0, 2, 1)
        return J

    # ------------------------------------------------------------------ export
    def _urdf_origins(self, params):
        """URDF joint origins, the per-joint spin φ_i about z, and the tool origin.

        URDF joint frame i is ``U_i = F_i · Tz(-d_i) · Rz(φ_i)`` (F_i the MDH frame): d_i moves
        into the next origin, and the spin φ_i ∈ {0, π/2} (which commutes with the joint motion)
        keeps every origin's roll-pitch-yaw away from gimbal lock, where rpy loses precision.
        """
        full = self._full(params)
        nj = 5 * self.n_joints
        base = self.base_nominal @ delta_transform(full[nj: nj + 6])
        tool = self.tool_nominal @ delta_transform(full[nj + 6: nj + 12])
        origins, spins, prev = [], [], base
        for i in range(self.n_joints):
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
            lines.append(
                f'  <joint name="{j.name}" type="{j.type}"><parent link="{parent}"/>'
                f'<child link="{link}"/>{_urdf_origin(T)}'
                f'<axis xyz="0 0 1"/><limit lower="{float(j.lower)!r}" upper="{float(j.upper)!r}" '
                f'effort="1000" velocity="10"/></joint>')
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

    def to_urdf(self, path, params=None) -> Path:
        """Write :meth:`to_urdf_string` atomically to ``path``; load it back with
        ``load_model(path, tool_frame="tool")``."""
        path = Path(path)
        _atomic_write_text(path, self.to_urdf_string(params))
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


# ====================================================================== helpers
def _cross(u, v) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (np.cross is slow on small batches)."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    out[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    out[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    out[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return out


def _row_constant(alpha, a, beta, theta) -> np.ndarray:
    """``Rx(alpha)·Tx(a)·Ry(beta)·Rz(theta)`` in closed form (the hot path of the chain)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    ct, st = math.cos(theta), math.sin(theta)
    return np.array([
        [cb * ct, -cb * st, sb, a],
        [sa * sb * ct + ca * st, -sa * sb * st + ca * ct, -sa * cb, 0.0],
        [-ca * sb * ct + sa * st, ca * sb * st + sa * ct, ca * cb, 0.0],
        [0.0, 0.0, 0.0, 1.0]])


def delta_transform(v) -> np.ndarray:
    """4x4 ``Tx(x)·Ty(y)·Tz(z)·Rx(rx)·Ry(ry)·Rz(rz)`` of a 6-vector (m, rad): a frame correction."""
    x, y, z, rx, ry, rz = v
    T = _row_constant(rx, 0.0, ry, rz)
    T[:3, 3] = (x, y, z)
    return T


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


def _assign_hayati(joints: list[Joint], hayati, auto: list[bool], where: str) -> None:
    """Mark the rows that use β.

    ``auto`` holds the automatic choice per row (previous axis near-parallel). ``hayati`` may be
    None (automatic), a list of joint names (exactly those), or ``{name: bool}`` overrides.
    """
    names = [j.name for j in joints]
    if hayati is None:
        flags = list(auto)
    elif isinstance(hayati, dict):
        flags = [bool(hayati.get(n, a)) for n, a in zip(names, auto)]
    else:
        flags = [n in set(hayati) for n in names]
    asked = set(hayati) if hayati is not None else set()
    unknown = asked - set(names)
    if unknown:
        raise ModelError(f"Hayati joints {sorted(unknown)} are not joints of the model.",
                         where=where, fix=f"Use names from {names}.")
    if flags and flags[0]:
        raise ModelError("The first joint cannot use Hayati's β (it has no previous axis; the "
                         "base frame already covers it).", where=where)
    for j, f in zip(joints, flags):
        j.hayati = f


def _auto_hayati_from_rows(joints: list[Joint], parallel_tol: float) -> list[bool]:
    """Row i is near-parallel when the angle between z_{i-1} and z_i, acos|cos α cos β|, is small."""
    out = []
    for i, j in enumerate(joints):
        c = abs(math.cos(j.alpha) * math.cos(j.beta))
        out.append(i > 0 and math.acos(min(1.0, c)) < parallel_tol)
    return out


# ---------------------------------------------------------------------- axes -> MDH
def mdh_from_axes(names, types, points, dirs, tool2base_zero, lower, upper,
                  parallel_tol=DEFAULT_PARALLEL_TOL, hayati=None):
    """Equivalent MDH/Hayati chain from the joint axis lines at the zero configuration.

    Parameters
    ----------
    names, types : sequences of str, length n
    points, dirs : (n, 3) arrays
        A point on each joint axis and its unit direction (sign = positive motion), in the
        base frame, with every joint at zero.
    tool2base_zero : (4, 4) array
        Tool pose at the zero configuration.
    lower, upper : (n,) arrays

    Returns
    -------
    joints : list of Joint
    base_nominal, tool_nominal : (4, 4) arrays
    frames : (n, 4, 4) MDH frames at zero (frame_i2base), for converting inertials.

    Notes
    -----
    Frame 0 is frame 1 at zero (z on axis 1); x_i lies on the common normal of axes i and i+1,
    or, where they are near-parallel, points from frame i's origin to where axis i+1 pierces
    frame i's xy-plane (Hayati). The last frame's x is kept from the previous frame (θ_n = 0).
    """
    n = len(names)
    points = np.asarray(points, float)
    dirs = np.asarray(dirs, float)
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    joints = [Joint(name=names[i], type=types[i], lower=float(lower[i]), upper=float(upper[i]))
              for i in range(n)]
    # Which rows use beta (row i: axes i-1, i parallel)
    auto = [i > 0 and math.acos(min(1.0, abs(float(dirs[i - 1] @ dirs[i])))) < parallel_tol
            for i in range(n)]
    _assign_hayati(joints, hayati, auto, "axis conversion")

    # Frame 1 at zero: z along axis 1, x any perpendicular (prefer base x projected).
    z = dirs[0]
    x = _perpendicular(z)
    F = _frame(x, z, points[0])
    base_nominal = F.copy()
    frames = [F]
    for i in range(1, n):
        zi_prev, o_prev = F[:3, 2], F[:3, 3]
        u, pt = dirs[i], points[i]
        jt = joints[i]
        if not jt.hayati:
            cross = np.cross(zi_prev, u)
            s = np.linalg.norm(cross)
            if s < 1e-12:
                raise ModelError(
                    f"Axes of joints {names[i - 1]} and {names[i]} are exactly parallel but were "
                    "asked not to use Hayati's β.", fix="Let calibkit choose (hayati=None).")
            xn = cross / s
            # feet of the common normal on both lines
            w = o_prev - pt
            b = zi_prev @ u
            denom = 1 - b * b
            t_prev = (b * (u @ w) - (zi_prev @ w)) / denom
            foot_prev = o_prev + t_prev * zi_prev
            foot_next = pt + u * ((foot_prev - pt) @ u)  # projection: exactly on line i
            d_prev = t_prev  # shift frame i-1's origin along its z to the common-normal foot
            a = float((foot_next - foot_prev) @ xn)
            new_origin_prev = foot_prev
        else:
            # Hayati: d_{i-1} fixed at 0; x_{i-1} points to where axis i pierces the xy-plane.
            denom = u @ zi_prev
            t = ((o_prev - pt) @ zi_prev) / denom
            pierce = pt + t * u
            r = pierce - o_prev
            r -= zi_prev * (r @ zi_prev)
            a = float(np.linalg.norm(r))
            xn = r / a if a > 1e-12 else F[:3, 0]
            d_prev = 0.0
            new_origin_prev = o_prev
        # Re-seat frame i-1: rotate about its z so x -> xn, slide along z by d_prev.
        x_old = F[:3, 0]
        y_old = F[:3, 1]
        dth = math.atan2(float(xn @ y_old), float(xn @ x_old))
        joints[i - 1].theta += dth
        joints[i - 1].d += d_prev
        F = _frame(xn, zi_prev, new_origin_prev)
        frames[-1] = F
        # Rotation from z_{i-1} to u about x (alpha) then y (beta)
        ul = F[:3, :3].T @ u
        if jt.hayati:
            beta = math.asin(max(-1.0, min(1.0, float(ul[0]))))
            alpha = math.atan2(-float(ul[1]), float(ul[2]))
        else:
            beta = 0.0
            alpha = math.atan2(-float(ul[1]), float(ul[2]))
        jt.alpha, jt.a, jt.beta = alpha, a, beta
        Fi = F @ se3.rot_x(alpha) @ se3.trans([a, 0, 0]) @ se3.rot_y(beta)
        frames.append(Fi)
        F = Fi
    tool_nominal = se3.inverse(F) @ np.asarray(tool2base_zero, float)
    # frame 1's re-seating (theta_1, d_1) was folded into joints[0]; base stays at frame "0"
    return joints, base_nominal, tool_nominal, np.stack(frames)


def _perpendicular(z):
    ref = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = ref - z * (ref @ z)
    return x / np.linalg.norm(x)


def _frame(x, z, origin):
    F = np.eye(4)
    F[:3, 0] = x
    F[:3, 1] = np.cross(z, x)
    F[:3, 2] = z
    F[:3, 3] = origin
    return F


# ---------------------------------------------------------------------- loaders
def load_model(source, base_frame=None, tool_frame=None, joints=None, hayati=None,
               parallel_tol: float = DEFAULT_PARALLEL_TOL) -> KinematicModel:
    """Load a nominal kinematic model.

    Parameters
    ----------
    source : str or Path
        A built-in robot name (``"ur10e"``, ``"irb2600"``, ``"kinova_gen3"``), an MDH table
        (``.yaml``/``.yml``, see README), or a URDF file (parsed by pinocchio).
    base_frame, tool_frame : str, optional
        URDF frame (link) names; default the URDF root and the last link of the chain.
    joints : list of str, optional
        Active joints in base-to-tip order (URDF only); all other joints stay at their neutral
        value. Default: every 1-DoF joint between ``base_frame`` and ``tool_frame``.
    hayati : list of str or dict, optional
        Joints whose row uses Hayati's β; default automatic (previous axis within
        ``parallel_tol``, rad, of parallel).

    Returns
    -------
    KinematicModel

    Raises
    ------
    ModelError
        File missing or malformed, unknown frame or joint, non-finite values, degrees where
        radians are expected, rotation matrices that are not rotations.
    """
    src = str(source)
    if src in BUILTIN_ROBOTS:
        ref = resources.files("calibkit") / "robots" / f"{src}.yaml"
        with resources.as_file(ref) as p:
            return _load_yaml(Path(p), hayati, parallel_tol)
    path = Path(src)
    if not path.exists():
        raise ModelError(f"Robot model {src!r} is neither a built-in robot nor an existing file.",
                         where=src, fix=f"Use one of {list(BUILTIN_ROBOTS)}, or a .yaml MDH "
                         "table or a .urdf file path.")
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        if joints is not None or base_frame is not None or tool_frame is not None:
            raise ModelError("base_frame, tool_frame and joints apply to URDF models only.",
                             where=src, fix="Edit the MDH table instead.")
        return _load_yaml(path, hayati, parallel_tol)
    if suffix in (".urdf", ".xml"):
        from calibkit.urdf import load_urdf

        return load_urdf(path, base_frame, tool_frame, joints, hayati, parallel_tol)
    raise ModelError(f"Unknown model file type {suffix!r}.", where=src,
                     fix="Give an MDH table (.yaml) or a URDF (.urdf).")


def _load_yaml(path: Path, hayati, parallel_tol) -> KinematicModel:
    import yaml

    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise ModelError(f"Cannot read the MDH table: {e}".rstrip(), where=str(path),
                         fix="Check the file is YAML in the format shown in the README.") from None
    if not isinstance(doc, dict):
        raise ModelError("The MDH table is not a YAML mapping.", where=str(path),
                         fix="Start the file with 'name:' and 'joints:' keys (see README).")
    if "frames" in doc and "joints" not in doc:
        return _load_frames_yaml(doc, path, hayati, parallel_tol)
    if "joints" not in doc or not isinstance(doc["joints"], list) or not doc["joints"]:
        raise ModelError("The MDH table has no 'joints' list.", where=str(path),
                         fix="Add 'joints:' with one entry per joint (see README).")
    name = str(doc.get("name", path.stem))
    rows, inertials = [], []
    seen = set()
    for k, row in enumerate(doc["joints"]):
        where = f"{path}, joints[{k}]"
        if not isinstance(row, dict):
            raise ModelError("A joint entry is not a mapping.", where=where,
                             fix="Write each joint as {name: ..., alpha: ..., a: ..., d: ..., theta: ...}.")
        jname = str(row.get("name", f"j{k + 1}"))
        if jname in seen:
            raise ModelError(f"Joint name {jname!r} is used twice.", where=where)
        seen.add(jname)
        jtype = str(row.get("type", "revolute"))
        if jtype not in ("revolute", "prismatic"):
            raise ModelError(f"Joint type {jtype!r} is not 'revolute' or 'prismatic'.", where=where)
        vals = {}
        for key in ("alpha", "a", "d", "theta"):
            if key not in row:
                raise ModelError(f"Joint {jname!r} has no '{key}'.", where=where,
                                 fix="Give alpha, a, d, theta for every joint (m, rad).")
        for key in ("alpha", "a", "d", "theta", "beta", "lower", "upper"):
            if key in row:
                vals[key] = _number(row[key], f"{where}.{key}")
        for key in ("alpha", "theta", "beta"):
            if key in vals and abs(vals[key]) > 2 * math.pi + 1e-9:
                raise ModelError(
                    f"Joint {jname!r}: {key} = {vals[key]} is larger than 2π; it looks like degrees.",
                    where=where, fix="Write angles in radians (e.g. 90° = 1.5708).")
        for key in ("a", "d"):
            if key in vals and abs(vals[key]) > 20:
                raise ModelError(f"Joint {jname!r}: {key} = {vals[key]} m is implausibly long; it "
                                 "looks like millimetres.", where=where, fix="Write lengths in metres.")
        lower = vals.get("lower", -math.pi if jtype == "revolute" else -1.0)
        upper = vals.get("upper", math.pi if jtype == "revolute" else 1.0)
        if lower >= upper:
            raise ModelError(f"Joint {jname!r}: lower limit {lower} is not below upper {upper}.",
                             where=where)
        if jtype == "revolute" and max(abs(lower), abs(upper)) > 4 * math.pi:
            raise ModelError(f"Joint {jname!r}: limits {lower}, {upper} look like degrees.",
                             where=where, fix="Write joint limits in radians.")
        rows.append(Joint(name=jname, type=jtype, alpha=vals["alpha"], a=vals["a"],
                          beta=vals.get("beta", 0.0), theta=vals["theta"], d=vals["d"],
                          lower=lower, upper=upper))
        if "mass" in row:
            inertials.append(_inertial(row, where))
        else:
            inertials.append(None)
    if hayati is None and isinstance(doc.get("hayati"), list):  # as written by to_mdh
        hayati = [str(h) for h in doc["hayati"]]
    _assign_hayati(rows, hayati, _auto_hayati_from_rows(rows, parallel_tol), str(path))
    base = _frame_entry(doc.get("base"), f"{path}, base")
    tool = _frame_entry(doc.get("tool"), f"{path}, tool")
    li = inertials if any(x is not None for x in inertials) else None
    return KinematicModel(name, rows, base, tool, li, source=str(path))


def _load_frames_yaml(doc, path, hayati, parallel_tol) -> KinematicModel:
    """A chain given as fixed joint-frame transforms at zero, each joint rotating about its z."""
    frames = doc["frames"]
    if not isinstance(frames, list) or not frames:
        raise ModelError("'frames' is not a non-empty list.", where=str(path))
    T = np.eye(4)
    names, points, dirs, lims = [], [], [], []
    tool = None
    for k, fr in enumerate(frames):
        where = f"{path}, frames[{k}]"
        if not isinstance(fr, dict) or "R0" not in fr or "p" not in fr:
            raise ModelError("A frame entry needs 'R0' (3x3) and 'p' (3).", where=where)
        R = _matrix(fr["R0"], (3, 3), f"{where}.R0")
        if not se3.is_rotation(R, 1e-6):
            raise ModelError(f"R0 is not a rotation matrix (det = {np.linalg.det(R):.3f}).",
                             where=where, fix="Correct the matrix (orthonormal, determinant +1).")
        p = _matrix(fr["p"], (3,), f"{where}.p")
        A = np.eye(4)
        A[:3, :3], A[:3, 3] = R, p
        T = T @ A
        if fr.get("fixed", False):
            tool = T.copy()
            continue
        names.append(str(fr.get("joint", f"joint_{len(names) + 1}")))
        points.append(T[:3, 3].copy())
        dirs.append(T[:3, 2].copy())
        lims.append((_number(fr.get("lower", -math.pi), where), _number(fr.get("upper", math.pi), where)))
    if tool is None:
        tool = T
    lims = np.array(lims)
    joints, base, tool_nom, _ = mdh_from_axes(names, ["revolute"] * len(names), points, dirs, tool,
                                              lims[:, 0], lims[:, 1], parallel_tol, hayati)
    return KinematicModel(str(doc.get("robot", doc.get("name", path.stem))), joints, base, tool_nom,
                          source=str(path))


def _number(v, where) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ModelError(f"{v!r} is not a number.", where=where) from None
    if not math.isfinite(x):
        raise ModelError(f"Value {v!r} is not finite.", where=where, fix="Give a finite number.")
    return x


def _matrix(v, shape, where) -> np.ndarray:
    try:
        m = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"Expected a numeric array of shape {shape}.", where=where) from None
    if m.shape != shape:
        raise ModelError(f"Expected shape {shape}, got {m.shape}.", where=where)
    if not np.all(np.isfinite(m)):
        raise ModelError("Array has NaN or infinite values.", where=where)
    return m


def _frame_entry(entry, where) -> np.ndarray:
    if entry is None:
        return np.eye(4)
    if not isinstance(entry, dict):
        raise ModelError("Frame entry must be {xyz: [x, y, z], rpy: [r, p, y]}.", where=where)
    xyz = _matrix(entry.get("xyz", [0, 0, 0]), (3,), f"{where}.xyz")
    if np.any(np.abs(xyz) > 50):
        raise ModelError(f"xyz {xyz.tolist()} is implausibly far; it looks like millimetres.",
                         where=where, fix="Write lengths in metres.")
    if "rotation" in entry:
        R = _matrix(entry["rotation"], (3, 3), f"{where}.rotation")
        if not se3.is_rotation(R, 1e-6):
            raise ModelError("'rotation' is not a rotation matrix (orthonormal, det +1).",
                             where=where, fix="Give an orthonormal matrix, or use rpy.")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, xyz
        return T
    rpy = _matrix(entry.get("rpy", [0, 0, 0]), (3,), f"{where}.rpy")
    if np.any(np.abs(rpy) > 2 * math.pi + 1e-9):
        raise ModelError(f"rpy {rpy.tolist()} has angles above 2π; it looks like degrees.",
                         where=where, fix="Write angles in radians.")
    return se3.matrix_from_xyz_rpy(xyz, rpy)


def _inertial(row, where) -> LinkInertial:
    mass = _number(row["mass"], f"{where}.mass")
    if mass < 0:
        raise ModelError(f"Negative link mass {mass}.", where=where)
    com = _matrix(row.get("com", [0, 0, 0]), (3,), f"{where}.com")
    inertia = row.get("inertia", np.zeros((3, 3)))
    inertia = np.array(inertia, dtype=float) if not isinstance(inertia, np.ndarray) else inertia
    if inertia.shape == (6,):  # ixx iyy izz ixy ixz iyz
        ixx, iyy, izz, ixy, ixz, iyz = inertia
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    inertia = _matrix(inertia.tolist(), (3, 3), f"{where}.inertia")
    return LinkInertial(mass, com, inertia)


def load_model_from_text(urdf_text: str, base_frame=None, tool_frame=None, joints=None,
                         hayati=None, parallel_tol: float = DEFAULT_PARALLEL_TOL) -> KinematicModel:
    """Like :func:`load_model` for a URDF given as text (e.g. a generated or fetched description)."""
    from calibkit.urdf import load_urdf

    return load_urdf(urdf_text, base_frame, tool_frame, joints, hayati, parallel_tol)
