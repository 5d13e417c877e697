"""The kinematic model, :class:`KinematicModel`: modified-DH (Craig) with Hayati β, base and
tool frames; forward kinematics, identification and joint Jacobians.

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
from dataclasses import dataclass, field

import numpy as np

from calibkit.core.errors import ModelError
from calibkit.core.kinematics.coupling import check_coupling, coupling_map
from calibkit.core.kinematics.export import _Export
from calibkit.core.kinematics.transforms import _cross, _row_constant, delta_transform

JOINT_PARAMS = ("alpha", "a", "beta", "theta", "d")
FRAME_PARAMS = ("x", "y", "z", "rx", "ry", "rz")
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
class KinematicModel(_Export):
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
                 link_inertials=None, source=None, coupling=None):
        self.name = str(name)
        self.joints = [copy.copy(j) for j in joints]
        # coupled joints (URDF mimic, MDH coupling): q_chain = C · q + c0, q the independent
        # joints (calibkit.core.kinematics.coupling)
        self.coupling = check_coupling([j.name for j in self.joints], coupling,
                                       where=f"model {name}")
        ind, self._C, self._c0 = coupling_map([j.name for j in self.joints], self.coupling)
        self._ind_idx = [k for k, j in enumerate(self.joints) if j.name in set(ind)]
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
        """Number of independent joints (the columns of q; all joints without coupling)."""
        return len(self._ind_idx)

    @property
    def joint_names(self) -> list[str]:
        """The independent joints (those measured), base to tip."""
        return [self.joints[k].name for k in self._ind_idx]

    @property
    def chain_joint_names(self) -> list[str]:
        """Every joint of the chain (independent and coupled), base to tip."""
        return [j.name for j in self.joints]

    @property
    def joint_types(self) -> list[str]:
        return [self.joints[k].type for k in self._ind_idx]

    @property
    def lower(self) -> np.ndarray:
        return np.array([self.joints[k].lower for k in self._ind_idx])

    @property
    def upper(self) -> np.ndarray:
        return np.array([self.joints[k].upper for k in self._ind_idx])

    def chain_q(self, q) -> np.ndarray:
        """Independent joint values (N, n) → every chain joint's (N, n_chain): C · q + c0."""
        q = self._check_q(q)
        return q if not self.coupling else q @ self._C.T + self._c0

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
            raise ModelError(f"Parameters are not finite: {bad}.", where=f"model {self.name}",
                             fix=("pass finite parameter values (m, rad); a NaN usually comes from "
                                  "a failed fit upstream."))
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
        nj = 5 * len(self.joints)
        base = self.base_nominal @ delta_transform(full[nj: nj + 6])
        tool = self.tool_nominal @ delta_transform(full[nj + 6: nj + 12])
        out = KinematicModel(self.name, joints, base, tool, self.link_inertials, self.source,
                             coupling=self.coupling)
        if getattr(self, "urdf_origin", None) is not None:  # the URDF it came from (write-back)
            out.urdf_origin = self.urdf_origin
        return out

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

    def _chain(self, q, params, chain: bool = False):
        """Batched frames along the chain.

        Returns
        -------
        frames : (N, n + 2, 4, 4)
            Frame 0 (base after its correction), MDH frames 1..n, tool.
        full : (P_full,) parameter vector
        """
        if chain:  # q already holds every chain joint (coupled ones too)
            q = np.atleast_2d(np.asarray(q, float))
            if q.shape[1] != len(self.joints):
                raise ModelError(f"Chain joint array has shape {q.shape}, expected "
                                 f"(N, {len(self.joints)}).", where=f"model {self.name}",
                                 fix="give one column per chain joint, coupled ones included "
                                     "(model.chain_joint_names), or pass chain=False.")
        else:
            q = self.chain_q(q)
        full = self._full(params)
        N, n = q.shape[0], len(self.joints)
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
        N, n = frames.shape[0], len(self.joints)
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

    def joint_frames(self, q, params=None, chain: bool = False) -> np.ndarray:
        """Frames along the chain for drawing: base (after its correction), MDH frames 1..n, tool.

        ``chain``: q (N, n_chain) holds every chain joint, coupled ones too (default: the
        independent joints, expanded through the coupling).

        Returns
        -------
        (N, n + 2, 4, 4) array, each frame2base.
        """
        return self._chain(q, params, chain)[0]

    def identification_jacobian(self, q, params=None, kind: str = "position") -> np.ndarray:
        """Analytic Jacobian of the tool pose with respect to the active parameters.

        Parameters
        ----------
        q : (N, n) array
        params : (P,) array, optional
        kind : {"position", "pose"}
            ``position``: rows ``[x, y, z]`` of each pose (3N rows). ``pose``: rows
            ``[x, y, z, φx, φy, φz]`` per pose (6N rows), φ the small rotation of the tool in
            the base frame (``R_new ≈ (I + [φ]×) R``), matching :func:`calibkit.core.se3.pose_error`.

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
        """Geometric Jacobian of the tool w.r.t. the (independent) joints, (N, 6, n): rows
        [v; ω] in base. With coupled joints, the chain's Jacobian times the coupling C."""
        frames, full = self._chain(q, params)
        axes, points, _ = self._param_axes(frames, full)
        n = len(self.joints)
        # joint i moves like its row's theta (revolute) or d (prismatic) parameter
        k = 5 * np.arange(n) + np.where(self._revolute, 3, 4)
        ax, pt = axes[:, k], points[:, k]
        p_tool = frames[:, -1, :3, 3]
        J = np.zeros((frames.shape[0], 6, n))
        lin = _cross(ax, p_tool[:, None, :] - pt)
        J[:, :3, :] = np.where(self._revolute[None, :, None], lin, ax).transpose(0, 2, 1)
        J[:, 3:, :] = np.where(self._revolute[None, :, None], ax, 0.0).transpose(0, 2, 1)
        return J @ self._C if self.coupling else J
