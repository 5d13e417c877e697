"""Drawing a kinematic model: links between its joint frames, joint axes, base and tool
triads (:func:`add_robot`), and a scene framed on it (:func:`robot_scene`)."""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import CalibkitError
from calibkit.viz.colors import (AXIS_COLOR, BASE_COLOR, LINK_COLOR, PRISMATIC_COLOR, TOOL_COLOR,
                                 _color_int, _rgb)
from calibkit.viz.page import _meshcat
from calibkit.viz.primitives import _cylinder_between, _triad
from calibkit.viz.scene import Scene


def _zero_pose(model) -> np.ndarray:
    """q = 0 clipped into the model's joint limits (if it has them)."""
    n = getattr(model, "n_joints", None)
    if n is None:
        n = len(model.joint_names)
    q = np.zeros(int(n))
    lower, upper = getattr(model, "lower", None), getattr(model, "upper", None)
    if lower is not None and upper is not None:
        q = np.clip(q, np.asarray(lower, float), np.asarray(upper, float))
    return q


def add_robot(scene: Scene, model, q, params=None, name: str = "robot",
              color=LINK_COLOR, opacity: float = 1.0, radius: float | None = None,
              show_frames: bool = False, show_axes: bool = True) -> Scene:
    """Draw a kinematic model at one configuration.

    Links are cylinders along the modified-DH geometry between consecutive joint
    frames (an ``a`` leg perpendicular to the next joint axis, then a ``d`` leg along
    it), joint axes are short cylinders (boxes for prismatic joints) along each
    frame's z, the flange-to-tool offset is orange, base and tool are triads.

    Parameters
    ----------
    scene : Scene
    model : object with ``joint_frames(q, params=None) -> (N, n + 2, 4, 4)``
    q : (n,) or (1, n) array_like
        Joint positions, rad or m.
    params : (P,) array_like, optional
        Model parameters (default: the model's nominal).
    name : str
        Scene path of the robot; drawing again under the same name replaces it.
    opacity : float
        Below 1 for a "ghost" (e.g. a planned pose or the nominal beside the calibrated).
    radius : float, optional
        Link radius, m (default: 2.5 % of the drawn robot's extent, at least 5 mm).
    show_frames, show_axes : bool
        Draw a triad at every joint frame / the joint-axis cylinders.

    Returns
    -------
    Scene
        ``scene``, for chaining.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[0] != 1:
        raise CalibkitError(f"add_robot draws one configuration; q has shape {q.shape}.",
                            where="calibkit.viz.add_robot",
                            fix="pass q of shape (n,), or loop over the poses with distinct names.")
    try:
        frames = (model.joint_frames(q) if params is None
                  else model.joint_frames(q, params=np.asarray(params, dtype=float)))
    except CalibkitError:
        raise
    except Exception as exc:
        raise CalibkitError(f"Cannot compute the joint frames of the model: {exc}",
                            where="calibkit.viz.add_robot",
                            fix="check that q has one value per active joint of the model.") \
            from exc
    F = np.asarray(frames, dtype=float)
    if F.ndim != 4 or F.shape[0] != 1 or F.shape[2:] != (4, 4) or F.shape[1] < 3:
        raise CalibkitError(f"model.joint_frames returned shape {F.shape}; "
                            "expected (1, n + 2, 4, 4).", where="calibkit.viz.add_robot")
    F = F[0]
    n = F.shape[0] - 2
    origins = F[:, :3, 3]
    extent = float(np.max(np.linalg.norm(origins - origins[0], axis=1)))
    r = float(radius) if radius is not None else max(0.025 * extent, 0.005)
    tiny = max(1e-4, 0.05 * r)
    link_color = _color_int(color)
    names = list(getattr(model, "joint_names", [])) or [f"j{i}" for i in range(1, n + 1)]
    types = list(getattr(model, "joint_types", [])) or ["revolute"] * n

    scene.delete(name)
    # Base pedestal (a flat disc under frame 0) and base triad.
    base = F[0]
    _cylinder_between(scene, f"{name}/base", base[:3, 3] - base[:3, 2] * r, base[:3, 3],
                      2.2 * r, BASE_COLOR, opacity)
    _triad(scene, f"{name}/base_frame", base, max(4 * r, 0.05))
    # Links: frame i-1 -> frame i along the MDH "a" leg (perpendicular to z_i) then "d" leg.
    for i in range(1, n + 1):
        o_prev, o_i, z_i = origins[i - 1], origins[i], F[i, :3, 2]
        m = o_i - ((o_i - o_prev) @ z_i) * z_i
        legs = [(o_prev, m), (m, o_i)]
        for k, (a, b) in enumerate(legs):
            if np.linalg.norm(b - a) > tiny:
                _cylinder_between(scene, f"{name}/link{i}_{'ad'[k]}", a, b, r, link_color, opacity)
    # Flange -> tool.
    if np.linalg.norm(origins[n + 1] - origins[n]) > tiny:
        _cylinder_between(scene, f"{name}/tool_offset", origins[n], origins[n + 1], 0.5 * r,
                          TOOL_COLOR, opacity)
    _triad(scene, f"{name}/tool_frame", F[n + 1], max(4 * r, 0.05))
    # Joint axes.
    if show_axes:
        g = _meshcat().geometry
        for i in range(1, n + 1):
            z_i, o_i = F[i, :3, 2], origins[i]
            path = f"{name}/axis_{names[i - 1]}"
            if types[i - 1] == "prismatic":
                T = F[i].copy()
                T[:3, 3] = o_i
                scene[path].set_object(g.Box([1.6 * r, 1.6 * r, 3.0 * r]),
                                       g.MeshLambertMaterial(color=PRISMATIC_COLOR,
                                                             opacity=opacity))
                scene[path].set_transform(T)
                scene._record(path, ("segment", o_i - 1.5 * r * z_i, o_i + 1.5 * r * z_i,
                                     0.8 * r, _rgb(PRISMATIC_COLOR), opacity),
                              np.vstack([o_i]))
            else:
                _cylinder_between(scene, path, o_i - 1.6 * r * z_i, o_i + 1.6 * r * z_i,
                                  1.35 * r, AXIS_COLOR, opacity)
    if show_frames:
        for i in range(1, n + 1):
            _triad(scene, f"{name}/frame_{names[i - 1]}", F[i], max(3 * r, 0.04))
    return scene


def robot_scene(model, q=None, params=None, title: str | None = None, **kwargs) -> Scene:
    """A new :class:`Scene` with the robot drawn at ``q`` and the camera framing it.

    Parameters
    ----------
    model : object with ``joint_frames(q, params=None)``
    q : (n,) array_like, optional
        Joint positions, rad or m (default: q = 0, clipped into the joint limits).
    params : (P,) array_like, optional
        Model parameters (default: nominal).
    title : str, optional
        Defaults to the model's ``name``.
    **kwargs
        Passed to :func:`add_robot` (``name``, ``color``, ``opacity``, ``show_frames``...),
        plus ``vis`` (a live meshcat Visualizer) and ``height`` for the :class:`Scene`.

    Returns
    -------
    Scene
    """
    vis = kwargs.pop("vis", None)
    height = kwargs.pop("height", 480)
    if q is None:
        q = _zero_pose(model)
    scene = Scene(title or str(getattr(model, "name", "robot")), vis=vis, height=height)
    add_robot(scene, model, q, params=params, **kwargs)
    pts = scene._points()
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    target = (lo + hi) / 2
    size = max(float(np.linalg.norm(hi - lo)), 0.3)
    view = np.array([1.0, -1.0, 0.5]) / 1.5
    scene.set_camera(target + 1.25 * size * view, target=target)
    return scene
