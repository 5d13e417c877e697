"""Identification levels and their unknowns: the level names, the parameters each estimates,
the instrument / target-frame unknowns, readable parameter names and the PRESS "not selected"
reason."""

from __future__ import annotations

from calibkit.core.errors import CalibkitError
from calibkit.core.kinematics import KinematicModel

LEVELS = ("frames", "offsets", "full", "full+compliance")
INSTRUMENT_PARAMS = tuple(f"instrument.{p}" for p in ("x", "y", "z", "rx", "ry", "rz"))
TARGET_ROTATION_PARAMS = ("target_frame.rx", "target_frame.ry", "target_frame.rz")
DEFAULT_POINT_STD = 1e-4  # m, used when the data states none (mocap-grade); trackers state theirs
DEFAULT_ROT_STD = 1e-4  # rad, likewise for a 6-DoF probe's orientation


#: Why a parameter that the rank test kept is not fitted (``select="press"``).
NOT_SELECTED_REASON = ("identifiable, but fitting it does not lower the leave-one-pose-out "
                       "prediction error (PRESS) on these poses")


def not_selected(removed: dict) -> list[str]:
    """The parameters of a result's ``removed`` that the PRESS selection left out (the others
    are unobservable)."""
    return [nm for nm, why in removed.items() if why.endswith(NOT_SELECTED_REASON)]


def describe_param(name: str) -> str:
    """Human-readable name of a parameter (for observability reasons and reports)."""
    head, _, p = name.rpartition(".")
    if head == "instrument":
        return {"x": "instrument frame x", "y": "instrument frame y", "z": "instrument frame z",
                "rx": "instrument frame rotation about x", "ry": "instrument frame rotation about y",
                "rz": "instrument frame rotation about z"}[p]
    if head == "target_frame":
        return f"target orientation about {p[1]}"
    if head.startswith("target"):
        return f"{head.replace('target', 'target point ')} offset {p}"
    if head in ("base", "tool"):
        return f"{head} frame {p}"
    if p == "compliance":
        return f"compliance of joint {head}"
    sym = {"alpha": "α", "a": "a", "beta": "Hayati β", "theta": "θ-offset", "d": "d"}.get(p, p)
    return f"{sym} of joint {head}"


def level_parameters(model: KinematicModel, level: str) -> list[str]:
    """Model parameters a level estimates (before observability removal)."""
    if level not in LEVELS:
        raise CalibkitError(f"Unknown identification level {level!r}.",
                            fix=f"Use one of {list(LEVELS)}.")
    if level == "frames":
        return []
    names = set(model.param_names)
    if level == "offsets":
        out = []
        for j in model.joints:
            key = f"{j.name}.theta" if j.type == "revolute" else f"{j.name}.d"
            if key in names:
                out.append(key)
        return out
    # full: every joint parameter; base/tool are the instrument frame and target offsets here
    return [n for n in model.param_names if not n.startswith(("base.", "tool."))]


def _model_unknowns(model, level, params, moved):
    """The level's model parameters (or the chosen ``params``) less the zero offsets of joints
    that never moved → names, {removed name: reason}."""
    model_names = level_parameters(model, level)
    if params is not None:
        unknown = [nm for nm in params if nm not in model_names]
        if unknown:
            raise CalibkitError(f"Parameters {unknown} are not estimated at level {level!r}.",
                                fix=f"Choose among the level's parameters: {model_names}.")
        model_names = [nm for nm in model_names if nm in set(params)]
    never = {}  # a joint that never moved: its zero offset is certainly unobservable
    by_name = {j.name: j for j in model.joints}  # moved: per independent (measured) joint
    for j, mv in zip([by_name[nm] for nm in model.joint_names], moved):
        key = f"{j.name}.theta" if j.type == "revolute" else f"{j.name}.d"
        if mv < 1e-4 and key in model_names:
            model_names.remove(key)
            never[key] = f"{describe_param(key)}: joint {j.name} never moved, so its offset is " \
                         "unobservable"
    return model_names, never


def _is_prismatic(model, name):
    j = name.rsplit(".", 1)[0]
    return {jj.name: jj.type for jj in model.joints}[j] == "prismatic"
