"""Tool centre point (step 05): N-point position, orientation, checks and uncertainty.

"A bad TCP makes a perfectly calibrated arm look broken." The TCP (``tcp2flange``) is found the
way the field does it: the tool tip touches one fixed point from very different orientations,
the orientation is jogged (XYZ+Z, XYZ+X+Z) or measured with a 6-DoF target, and the result is
checked by rotating about it. One module per concept; this package re-exports their public
names (``from calibkit.steps.tcp_frames import X`` as before):

- ``position`` — :func:`tcp_from_touches`: the N-point fit of the tool offset and the touched
  point, with its covariance, weak direction and outlier test (:class:`TcpResult`,
  :class:`TcpWarning`).
- ``orientation`` — :func:`tcp_orientation` (XYZ+Z, XYZ+X+Z), :func:`tcp_from_6dof` (a 6-DoF
  target on the tool), :class:`OrientationResult`.
- ``cad`` — :func:`tcp_from_cad` (a drawing's value, checked), :func:`touch_check` (do its tips
  meet in one point?).
- ``rotate`` — "rotate about TCP": :func:`rotate_about_tcp_poses`, :func:`tip_sweep`.
- ``controller`` — :class:`ControllerModel`, the robot model the fits use (nominal or
  calibrated, with compliance), :func:`model_for_cell`.
- ``touches`` — :func:`touch_orientations` (planning the touches), :func:`read_joint_readings`
  (a controller's export).
- ``result`` — :func:`tcp_frame` (the TCP as a frame estimate), :func:`result_record` (what
  05_tcp_frames writes).
- ``inputs`` — the files the step reads (``raw/05_tcp_frames/<kind>/``), registered on import;
  ``step`` — the touch plan, the rotate-about-TCP programmes, :func:`calibkit.steps.tcp_frames.step.run` (the
  step on its files).

Units: m and rad inside; results carry ``_mm`` / ``_deg`` where they are for reading.
"""

from calibkit.steps.tcp_frames.cad import tcp_from_cad, touch_check
from calibkit.controller import ControllerModel, model_for_cell
from calibkit.steps.tcp_frames.orientation import OrientationResult, tcp_from_6dof, tcp_orientation
from calibkit.steps.tcp_frames.position import (TcpResult, TcpWarning, relative_angles_deg, tcp_from_joints,
                                   tcp_from_touches)
from calibkit.steps.tcp_frames.result import result_record, tcp_frame
from calibkit.steps.tcp_frames.rotate import rotate_about_tcp_poses, tip_sweep
from calibkit.steps.tcp_frames.touches import read_joint_readings, touch_orientations
from calibkit.steps.tcp_frames import inputs as _inputs  # noqa: F401,E402 - registers the step's input kinds
from calibkit.steps.tcp_frames import step  # noqa: E402

__all__ = [
    "TcpResult", "OrientationResult", "ControllerModel", "TcpWarning",
    "tcp_from_touches", "tcp_from_joints", "tcp_orientation", "tcp_from_6dof", "tcp_from_cad",
    "touch_check", "rotate_about_tcp_poses", "tip_sweep", "touch_orientations",
    "relative_angles_deg", "model_for_cell", "tcp_frame", "result_record", "read_joint_readings", "step",
]
