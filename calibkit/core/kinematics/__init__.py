"""Kinematic model for identification: modified-DH (Craig) with Hayati β, base and tool frames.

The chain, its parameters and the analytic identification Jacobian are described in
:mod:`calibkit.core.kinematics.model`. One module per concept; this package re-exports their names
(``from calibkit.core.kinematics import X`` as before):

- ``model`` — :class:`KinematicModel` (parameters, FK, identification and joint Jacobians),
  :class:`Joint` (one MDH/Hayati row), :class:`LinkInertial`.
- ``transforms`` — :func:`delta_transform` (the 6-vector frame correction δ), the closed-form
  row constant, a fast row-wise cross product.
- ``export`` — the model out: URDF (:meth:`KinematicModel.to_urdf`) and MDH table
  (:meth:`KinematicModel.to_mdh`).
- ``axes`` — :func:`mdh_from_axes` (joint axis lines → MDH/Hayati), the choice of Hayati rows.
- ``mdh`` — reading an MDH table (YAML) with its checks.
- ``from_urdf`` — a URDF through :class:`calibkit.core.urdf.PinocchioChain` → :class:`KinematicModel`.
- ``load`` — :func:`load_model` (built-in robot, MDH table or URDF), :func:`load_model_from_text`.

Dependencies go one way: this package imports :mod:`calibkit.core.urdf` (lazily, for URDF files),
which imports nothing from here.
"""

from calibkit.core.kinematics.axes import _assign_hayati as _assign_hayati
from calibkit.core.kinematics.axes import _auto_hayati_from_rows as _auto_hayati_from_rows
from calibkit.core.kinematics.axes import _frame as _frame
from calibkit.core.kinematics.axes import _perpendicular as _perpendicular
from calibkit.core.kinematics.axes import mdh_from_axes
from calibkit.core.kinematics.export import _atomic_write_text as _atomic_write_text
from calibkit.core.kinematics.export import _fmt as _fmt
from calibkit.core.kinematics.export import _urdf_origin as _urdf_origin
from calibkit.core.kinematics.load import BUILTIN_ROBOTS, load_model, load_model_from_text
from calibkit.core.kinematics.mdh import _frame_entry as _frame_entry
from calibkit.core.kinematics.mdh import _inertial as _inertial
from calibkit.core.kinematics.mdh import _load_frames_yaml as _load_frames_yaml
from calibkit.core.kinematics.mdh import _load_yaml as _load_yaml
from calibkit.core.kinematics.mdh import _matrix as _matrix
from calibkit.core.kinematics.mdh import _number as _number
from calibkit.core.kinematics.model import (DEFAULT_PARALLEL_TOL, FRAME_PARAMS, JOINT_PARAMS, Joint,
                                       KinematicModel, LinkInertial)
from calibkit.core.kinematics.transforms import _cross as _cross
from calibkit.core.kinematics.transforms import _row_constant as _row_constant
from calibkit.core.kinematics.transforms import delta_transform

__all__ = [
    "KinematicModel", "Joint", "LinkInertial", "JOINT_PARAMS", "FRAME_PARAMS", "BUILTIN_ROBOTS",
    "DEFAULT_PARALLEL_TOL", "delta_transform", "mdh_from_axes", "load_model",
    "load_model_from_text",
]
