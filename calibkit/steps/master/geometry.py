"""Joint-axis geometry shared by the mastering modules.

:func:`lever_arms` is the distance of the tool point from each joint axis in a configuration:
the factor that turns a zero error ``c`` into its effect at the tool, ``e ≈ |c| · L`` (1 for a
prismatic joint, so the same formula holds for every joint type). The private helpers — the
revolute mask of a joint-type list, unit vectors, a basis perpendicular to a normal, Rodrigues
rotation of points about a line — are imported from here by :mod:`~calibkit.steps.master.fits`,
:mod:`~calibkit.steps.master.circle_point` and the comparisons.

Shapes and units: points (N, 3) m, directions unit (3,), angles rad, lever arms m.
"""

from __future__ import annotations

import numpy as np


def _revolute_mask(types) -> np.ndarray:
    return np.array([t == "revolute" for t in types])


def _unit(v, axis=-1):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=axis, keepdims=True)


def _rotate_about_line(points, omega, centre, angle):
    """Rotate points (N, 3) about the line (omega, centre) by angles (N,), Rodrigues."""
    p = points - centre
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    cross = np.cross(omega, p)
    dot = (p @ omega)[:, None]
    return centre + p * c + cross * s + omega[None, :] * dot * (1.0 - c)


def _perp_basis(n):
    n = _unit(n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = _unit(ref - n * (ref @ n))
    return e1, np.cross(n, e1)


def lever_arms(model, q, point=None, tool_point=None) -> np.ndarray:
    """Lever arm of each joint at the tool point: distance of the point from the joint axis.

    Parameters
    ----------
    model : KinematicModel
    q : (n,) array_like
        Configuration (joint readings), rad / m.
    point : (3,) array_like, optional
        The tool point in the base frame, m.
    tool_point : (3,) array_like, optional
        The tool point in the tool (flange) frame, m, used when ``point`` is not given
        (default: the tool origin — which lies on the last axis of most arms, so give the
        TCP's offset to see what a zero error of the last joint does at the tool).

    Returns
    -------
    (n,) array
        m. For a prismatic joint 1.0 (a zero error of ``δ`` m moves the tool by ``δ``), so
        that ``tool effect = |error| · lever arm`` holds for every joint type.
    """
    q = np.asarray(q, float).reshape(1, -1)
    F = model.joint_frames(q)[0]
    if point is not None:
        p = np.asarray(point, float)
    else:
        tp = np.zeros(3) if tool_point is None else np.asarray(tool_point, float).reshape(3)
        p = F[-1, :3, :3] @ tp + F[-1, :3, 3]
    out = np.ones(model.n_joints)
    for i, t in enumerate(model.joint_types):
        if t == "revolute":
            z, o = F[i + 1, :3, 2], F[i + 1, :3, 3]
            out[i] = float(np.linalg.norm(np.cross(z, p - o)))
    return out
