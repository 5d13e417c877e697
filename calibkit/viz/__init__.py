"""3D views of robots, frames, measured points and errors, on meshcat — offline.

One vocabulary for every notebook and the report:

- :class:`Scene` records meshcat commands instead of sending them to a server. It
  renders as a **self-contained HTML page** (meshcat's bundled ``main.min.js`` inlined,
  the commands embedded as msgpack, no network, no running server), shows itself in a
  notebook through an ``<iframe srcdoc=...>`` (so it also works in an exported HTML
  notebook), can be saved to a file, drawn as a static matplotlib PNG for the report,
  and optionally mirrors every command to a live ``meshcat.Visualizer``.
- :func:`robot_scene` / :func:`add_robot` draw a kinematic model as links between its
  joint frames (``model.joint_frames(q)``), joint axes as short cylinders, base and
  tool as triads.
- :func:`add_points`, :func:`add_error_vectors`, :func:`add_frame` draw measurements,
  magnified errors coloured by size, and frames (``a2b`` 4x4 transforms).

Why record? ``meshcat.Visualizer.static_html()`` asks the zmq server for its scene
tree; with no server nothing can be exported. A :class:`Scene` is a
``meshcat.Visualizer`` whose *window* is a recorder (:class:`_RecordingWindow`), so the
whole meshcat Python API (``scene["a/b"].set_object(...)``) works unchanged, and the
recorder keeps the same last-write-wins tree the server would.

Units: metres and radians, frames in the robot's base frame unless said otherwise.
The model is duck-typed: anything with ``joint_frames(q, params=None)`` returning
``(N, n + 2, 4, 4)`` (frame 0, joint frames 1..n, tool), like
:class:`calibkit.core.kinematics.KinematicModel`.

One module per concept; this package re-exports their names (``from calibkit.viz import X``
and ``viz.X`` as before):

- ``colors`` — the palette (``LINK_COLOR``, ``AXIS_COLOR``, ...), colour parsing,
  :func:`error_colors`.
- ``page`` — meshcat imported lazily, the recorder (:class:`_RecordingWindow`), the
  self-contained HTML page.
- ``scene`` — :class:`Scene` (recording, camera, HTML / iframe / notebook output, live mirror).
- ``snapshot`` — the scene as a matplotlib figure / PNG (for the report).
- ``primitives`` — :func:`add_points`, :func:`add_error_vectors`, :func:`add_lines`,
  :func:`add_cylinder`, :func:`add_frame`, and the input checks.
- ``robot`` — :func:`add_robot`, :func:`robot_scene`.
"""

from calibkit.viz.colors import _NAMED_COLORS as _NAMED_COLORS
from calibkit.viz.colors import AXIS_COLOR as AXIS_COLOR
from calibkit.viz.colors import BASE_COLOR as BASE_COLOR
from calibkit.viz.colors import LINK_COLOR as LINK_COLOR
from calibkit.viz.colors import POINT_COLOR as POINT_COLOR
from calibkit.viz.colors import PRISMATIC_COLOR as PRISMATIC_COLOR
from calibkit.viz.colors import TOOL_COLOR as TOOL_COLOR
from calibkit.viz.colors import _color_int as _color_int
from calibkit.viz.colors import _rgb as _rgb
from calibkit.viz.colors import error_colors
from calibkit.viz.page import _MAIN_JS_CACHE as _MAIN_JS_CACHE
from calibkit.viz.page import _main_min_js as _main_min_js
from calibkit.viz.page import _meshcat as _meshcat
from calibkit.viz.page import _page_html as _page_html
from calibkit.viz.page import _RecordingWindow as _RecordingWindow
from calibkit.viz.primitives import _cylinder_between as _cylinder_between
from calibkit.viz.primitives import _points3 as _points3
from calibkit.viz.primitives import _rot_y_to as _rot_y_to
from calibkit.viz.primitives import _transform as _transform
from calibkit.viz.primitives import _triad as _triad
from calibkit.viz.primitives import add_cylinder as add_cylinder
from calibkit.viz.primitives import add_error_vectors, add_frame, add_points
from calibkit.viz.primitives import add_lines as add_lines
from calibkit.viz.robot import _zero_pose as _zero_pose
from calibkit.viz.robot import add_robot, robot_scene
from calibkit.viz.scene import Scene

__all__ = [
    "Scene",
    "robot_scene",
    "add_robot",
    "add_points",
    "add_error_vectors",
    "add_frame",
    "error_colors",
]
