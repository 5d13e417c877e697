"""Joint axis lines → the equivalent MDH/Hayati chain (:func:`mdh_from_axes`), and the choice
of the rows that use Hayati's β (near-parallel axes, or the caller's list)."""

from __future__ import annotations

import math

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import ModelError
from calibkit.core.kinematics.model import DEFAULT_PARALLEL_TOL, Joint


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
                         "base frame already covers it).", where=where,
                         fix=("remove 'hayati' from the first joint of the model (the base frame "
                              "covers it)."))
    for j, f in zip(joints, flags):
        j.hayati = f


def _auto_hayati_from_rows(joints: list[Joint], parallel_tol: float) -> list[bool]:
    """Row i is near-parallel when the angle between z_{i-1} and z_i, acos|cos α cos β|, is small."""
    out = []
    for i, j in enumerate(joints):
        c = abs(math.cos(j.alpha) * math.cos(j.beta))
        out.append(i > 0 and math.acos(min(1.0, c)) < parallel_tol)
    return out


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
