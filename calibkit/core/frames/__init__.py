"""Frames of the cell (step 05): base/world, work-object (user) frames, and the chain between them.

"Each frame inherits the error of the frames above it": a program point taught in a work object
is ``base2world · wobj2base · tcp2wobj``, and its uncertainty is the sum of what every link
contributes. The frames are estimated each with a 6×6 covariance (right / body perturbation in
the frame's own axes) and propagated. One module per concept; this package re-exports their
public names (``from calibkit.core.frames import X`` as before):

- ``lie`` — SE(3) helpers: :func:`hat`, :func:`adjoint`, :func:`exp6`, :func:`log6`.
- ``estimate`` — :class:`FrameEstimate` (a frame with its covariance, the ``a2b`` naming and
  the covariance conventions), :func:`check_frame`, :class:`FrameWarning`.
- ``registration`` — :func:`umeyama` (Umeyama 1991) with :func:`unit_hint`'s scale check,
  :func:`register_points`.
- ``base_frame`` — :func:`base_from_tracker`: tracker2base and the SMR offset on the flange.
- ``three_points`` — :func:`frame_from_3_points`, :func:`frame_from_points_touched`.
- ``chain`` — :class:`FrameChain` (world → base → work object → TCP, the budget per link),
  :func:`teaching_chain`.
- ``portability`` — :func:`portability_check`: re-teach only the work object on a moved
  fixture.

Units: m, rad inside; one-number standard deviations are 1σ radial, in mm and degrees.
"""

from calibkit.core.frames.base_frame import base_from_tracker
from calibkit.core.frames.chain import FrameChain, teaching_chain
from calibkit.core.frames.estimate import FrameEstimate, FrameWarning, check_frame
from calibkit.core.frames.lie import adjoint, exp6, hat, log6
from calibkit.core.frames.portability import portability_check, portability_from_touches
from calibkit.core.frames.registration import register_points, umeyama, unit_hint
from calibkit.core.frames.three_points import frame_from_3_points, frame_from_points_touched

__all__ = [
    "FrameEstimate", "FrameChain", "FrameWarning", "adjoint", "exp6", "log6", "hat",
    "check_frame", "umeyama", "register_points", "base_from_tracker", "frame_from_3_points",
    "frame_from_points_touched", "unit_hint", "teaching_chain", "portability_check",
    "portability_from_touches",
]
