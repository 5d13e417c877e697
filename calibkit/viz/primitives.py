"""Drawing on a scene: points, magnified error vectors, line segments, cylinders and frames
(triads), with the input checks (shapes in metres, finite values, 4x4 transforms)."""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import CalibkitError
from calibkit.viz.colors import LINK_COLOR, POINT_COLOR, _rgb, error_colors
from calibkit.viz.page import _meshcat
from calibkit.viz.scene import Scene


def _points3(points, what: str) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim == 1 and p.shape[0] == 3:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3:
        raise CalibkitError(f"{what} must have shape (N, 3) in metres, got {p.shape}.",
                            where="calibkit.viz")
    if not np.all(np.isfinite(p)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(p), axis=1))[0])
        raise CalibkitError(f"{what} contains NaN or inf.", where=f"row {bad}",
                            fix="drop or fix the invalid measurements before drawing.")
    return p


def _transform(T, what: str = "T") -> np.ndarray:
    T = np.asarray(getattr(T, "homogeneous", T), dtype=float)
    if T.shape != (4, 4):
        raise CalibkitError(f"{what} must be a 4x4 homogeneous transform, got {T.shape}.",
                            where="calibkit.viz")
    return T


def _rot_y_to(u: np.ndarray) -> np.ndarray:
    """A rotation whose y column is the unit vector ``u`` (meshcat cylinders lie along y)."""
    u = u / np.linalg.norm(u)
    a = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = a - (a @ u) * u
    x /= np.linalg.norm(x)
    z = np.cross(x, u)
    return np.column_stack([x, u, z])


def _cylinder_between(scene: Scene, path: str, a, b, radius: float, color: int,
                      opacity: float = 1.0) -> None:
    g = _meshcat().geometry
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = float(np.linalg.norm(b - a))
    if length <= 0.0:
        return
    T = np.eye(4)
    T[:3, :3] = _rot_y_to(b - a)
    T[:3, 3] = (a + b) / 2
    scene[path].set_object(g.Cylinder(length, radius),
                           g.MeshLambertMaterial(color=color, opacity=opacity))
    scene[path].set_transform(T)
    scene._record(path, ("segment", a, b, radius, _rgb(color), opacity), np.vstack([a, b]))


def _triad(scene: Scene, path: str, T: np.ndarray, scale: float) -> None:
    g = _meshcat().geometry
    scene[path].set_object(g.triad(scale))
    scene[path].set_transform(T)
    scene._record(path, ("triad", T.copy(), scale), T[:3, 3][None])


def add_points(scene: Scene, name: str, points, color=POINT_COLOR,
               size: float = 0.01) -> Scene:
    """Draw measured or target points.

    Parameters
    ----------
    scene : Scene
    name : str
        Scene path; drawing again under the same name replaces the points.
    points : (N, 3) array_like
        Positions, m.
    color : colour or (N, 3) array_like
        One colour (0xRRGGBB, name, '#rrggbb', RGB) or one RGB row in [0, 1] per point.
    size : float
        Point size, m.

    Returns
    -------
    Scene
    """
    g = _meshcat().geometry
    p = _points3(points, "points")
    c = np.asarray(color, dtype=float) if not isinstance(color, (str, int, np.integer)) else None
    if c is not None and c.ndim == 2:
        if c.shape != p.shape:
            raise CalibkitError(f"Per-point colours have shape {c.shape}, points {p.shape}.",
                                where=f"calibkit.viz.add_points({name!r})")
        rgb = np.clip(c, 0, 1)
    else:
        rgb = np.tile(_rgb(color), (len(p), 1))
    scene._clear(name)
    scene[name].set_object(g.Points(g.PointsGeometry(p.T.astype(np.float32),
                                                     rgb.T.astype(np.float32)),
                                    g.PointsMaterial(size=float(size))))
    scene._record(name, ("points", p, rgb, size), p)
    return scene


def add_error_vectors(scene: Scene, name: str, p_from, p_to, magnify: float = 100.0,
                      vmax: float | None = None, show_points: bool = True) -> Scene:
    """Draw position errors as magnified vectors coloured by size (green → red).

    Parameters
    ----------
    scene : Scene
    name : str
        Scene path (replaced if drawn again).
    p_from, p_to : (N, 3) array_like
        E.g. predicted and measured positions, m. The vector drawn starts at ``p_from``
        and has ``magnify`` times the length of ``p_to - p_from``.
    magnify : float
        Magnification of the error vectors (100: 0.5 mm shows as 5 cm).
    vmax : float, optional
        Error size drawn full red, m (default: the largest).
    show_points : bool
        Also draw the ``p_from`` points.

    Returns
    -------
    Scene
        ``scene``; a legend line (magnification, colour scale in mm) is added to it.
    """
    g = _meshcat().geometry
    a = _points3(p_from, "p_from")
    b = _points3(p_to, "p_to")
    if a.shape != b.shape:
        raise CalibkitError(f"p_from has shape {a.shape} but p_to {b.shape}.",
                            where=f"calibkit.viz.add_error_vectors({name!r})",
                            fix="pass one predicted and one measured position per pose.")
    err = np.linalg.norm(b - a, axis=1)
    top = float(np.max(err)) if vmax is None and err.size else float(vmax or 0.0)
    rgb = error_colors(err, top if top > 0 else None)
    tips = a + float(magnify) * (b - a)
    pos = np.empty((2 * len(a), 3))
    pos[0::2], pos[1::2] = a, tips
    col = np.repeat(rgb, 2, axis=0)
    scene.delete(name)
    scene[f"{name}/vectors"].set_object(
        g.LineSegments(g.PointsGeometry(pos.T.astype(np.float32), col.T.astype(np.float32)),
                       g.LineBasicMaterial(vertexColors=True)))
    scene._record(f"{name}/vectors", ("lines", a, tips, rgb), np.vstack([a, tips]))
    if show_points:
        add_points(scene, f"{name}/points", a, color=rgb, size=0.006)
    line = (f"{name}: x{magnify:g}, green 0 mm -> red {top * 1e3:.3g} mm "
            f"(mean {float(np.mean(err)) * 1e3:.3g} mm, max {float(np.max(err)) * 1e3:.3g} mm)"
            if err.size else f"{name}: no errors")
    scene.legend = [s for s in scene.legend if not s.startswith(f"{name}:")] + [line]
    return scene


def add_lines(scene: Scene, name: str, a, b, colors=(0.1, 0.1, 0.1)) -> Scene:
    """Draw line segments from ``a[i]`` to ``b[i]`` (outlines, camera frustums, cube edges).

    Parameters
    ----------
    scene : Scene
    name : str
        meshcat path of the drawing.
    a, b : (M, 3) array_like
        Segment ends, m.
    colors : (3,) or (M, 3) array_like
        RGB in [0, 1], one for all or one per segment.

    Returns
    -------
    Scene
    """
    g = _meshcat().geometry
    a = np.asarray(a, float).reshape(-1, 3)
    b = np.asarray(b, float).reshape(-1, 3)
    if a.shape != b.shape:
        raise CalibkitError(f"add_lines: {len(a)} start points for {len(b)} end points.",
                            where=f"scene path {name!r}")
    rgb = np.broadcast_to(np.asarray(colors, float), a.shape).copy()
    pos = np.empty((2 * len(a), 3))
    pos[0::2], pos[1::2] = a, b
    scene[name].set_object(g.LineSegments(
        g.PointsGeometry(pos.T.astype(np.float32), np.repeat(rgb, 2, 0).T.astype(np.float32)),
        g.LineBasicMaterial(vertexColors=True)))
    scene._record(name, ("lines", a, b, rgb), np.vstack([a, b]))
    return scene


def add_cylinder(scene: Scene, name: str, a, b, radius: float, color: int = LINK_COLOR,
                 opacity: float = 1.0) -> Scene:
    """Draw a cylinder of ``radius`` (m) from point ``a`` to point ``b`` (a link, an axis)."""
    _cylinder_between(scene, name, a, b, radius, color, opacity)
    return scene


def add_frame(scene: Scene, name: str, T, scale: float = 0.1) -> Scene:
    """Draw a coordinate frame (red x, green y, blue z).

    Parameters
    ----------
    scene : Scene
    name : str
        Scene path, e.g. ``"frames/tracker2base"``.
    T : (4, 4) array_like or pinocchio.SE3
        The frame's pose in the scene (base) frame, m.
    scale : float
        Axis length, m.

    Returns
    -------
    Scene
    """
    T = _transform(T, f"frame {name!r}")
    scene._clear(name)
    _triad(scene, name, T, float(scale))
    return scene
