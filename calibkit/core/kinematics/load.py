"""Loading a nominal model: :func:`load_model` (built-in robot, MDH table or URDF) and
:func:`load_model_from_text` (URDF text)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from calibkit.core.errors import ModelError
from calibkit.core.kinematics.mdh import _load_yaml
from calibkit.core.kinematics.model import DEFAULT_PARALLEL_TOL, KinematicModel

BUILTIN_ROBOTS = ("ur10e", "ur10", "irb2600", "kinova_gen3")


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
        from calibkit.core.kinematics.from_urdf import load_urdf

        return load_urdf(path, base_frame, tool_frame, joints, hayati, parallel_tol)
    raise ModelError(f"Unknown model file type {suffix!r}.", where=src,
                     fix="Give an MDH table (.yaml) or a URDF (.urdf).")


def load_model_from_text(urdf_text: str, base_frame=None, tool_frame=None, joints=None,
                         hayati=None, parallel_tol: float = DEFAULT_PARALLEL_TOL) -> KinematicModel:
    """Like :func:`load_model` for a URDF given as text (e.g. a generated or fetched description)."""
    from calibkit.core.kinematics.from_urdf import load_urdf

    return load_urdf(urdf_text, base_frame, tool_frame, joints, hayati, parallel_tol)
