"""Reading an MDH table (YAML): joint rows with limits and link inertials, or fixed joint
frames at zero; base / tool frames; value checks (finite, radians not degrees, metres not
millimetres, rotations)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import ModelError, yaml_problem
from calibkit.core.kinematics.axes import _assign_hayati, _auto_hayati_from_rows, mdh_from_axes
from calibkit.core.kinematics.model import Joint, KinematicModel, LinkInertial


def _load_yaml(path: Path, hayati, parallel_tol) -> KinematicModel:
    import yaml

    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ModelError(f"Cannot read the MDH table: {e.strerror}.", where=str(path),
                         fix="Check the path and that the file is readable.") from None
    except (UnicodeDecodeError, yaml.YAMLError) as e:
        what, at = yaml_problem(e, path)
        raise ModelError(f"The MDH table is not valid YAML: {what}.", where=at,
                         fix="Correct the file at that line (format: README.md, 'MDH table file "
                         "format').") from None
    if not isinstance(doc, dict):
        raise ModelError("The MDH table is not a YAML mapping.", where=str(path),
                         fix="Start the file with 'name:' and 'joints:' keys (see README).")
    if "frames" in doc and "joints" not in doc:
        return _load_frames_yaml(doc, path, hayati, parallel_tol)
    if "joints" not in doc or not isinstance(doc["joints"], list) or not doc["joints"]:
        raise ModelError("The MDH table has no 'joints' list.", where=str(path),
                         fix="Add 'joints:' with one entry per joint (see README).")
    name = str(doc.get("name", path.stem))
    rows, inertials = [], []
    seen = set()
    for k, row in enumerate(doc["joints"]):
        where = f"{path}, joints[{k}]"
        if not isinstance(row, dict):
            raise ModelError("A joint entry is not a mapping.", where=where,
                             fix="Write each joint as {name: ..., alpha: ..., a: ..., d: ..., theta: ...}.")
        jname = str(row.get("name", f"j{k + 1}"))
        if jname in seen:
            raise ModelError(f"Joint name {jname!r} is used twice.", where=where,
                             fix="give every joint a different name.")
        seen.add(jname)
        jtype = str(row.get("type", "revolute"))
        if jtype not in ("revolute", "prismatic"):
            raise ModelError(f"Joint type {jtype!r} is not 'revolute' or 'prismatic'.", where=where,
                             fix="set the joint's type to revolute or prismatic.")
        vals = {}
        for key in ("alpha", "a", "d", "theta"):
            if key not in row:
                raise ModelError(f"Joint {jname!r} has no '{key}'.", where=where,
                                 fix="Give alpha, a, d, theta for every joint (m, rad).")
        for key in ("alpha", "a", "d", "theta", "beta", "lower", "upper"):
            if key in row:
                vals[key] = _number(row[key], f"{where}.{key}")
        for key in ("alpha", "theta", "beta"):
            if key in vals and abs(vals[key]) > 2 * math.pi + 1e-9:
                raise ModelError(
                    f"Joint {jname!r}: {key} = {vals[key]} is larger than 2π; it looks like degrees.",
                    where=where, fix="Write angles in radians (e.g. 90° = 1.5708).")
        for key in ("a", "d"):
            if key in vals and abs(vals[key]) > 20:
                raise ModelError(f"Joint {jname!r}: {key} = {vals[key]} m is implausibly long; it "
                                 "looks like millimetres.", where=where, fix="Write lengths in metres.")
        lower = vals.get("lower", -math.pi if jtype == "revolute" else -1.0)
        upper = vals.get("upper", math.pi if jtype == "revolute" else 1.0)
        if lower >= upper:
            raise ModelError(f"Joint {jname!r}: lower limit {lower} is not below upper {upper}.",
                             where=where,
                             fix="correct the joint's limits (lower < upper, rad or m).")
        if jtype == "revolute" and max(abs(lower), abs(upper)) > 4 * math.pi:
            raise ModelError(f"Joint {jname!r}: limits {lower}, {upper} look like degrees.",
                             where=where, fix="Write joint limits in radians.")
        rows.append(Joint(name=jname, type=jtype, alpha=vals["alpha"], a=vals["a"],
                          beta=vals.get("beta", 0.0), theta=vals["theta"], d=vals["d"],
                          lower=lower, upper=upper))
        if "mass" in row:
            inertials.append(_inertial(row, where))
        else:
            inertials.append(None)
    if hayati is None and isinstance(doc.get("hayati"), list):  # as written by to_mdh
        hayati = [str(h) for h in doc["hayati"]]
    _assign_hayati(rows, hayati, _auto_hayati_from_rows(rows, parallel_tol), str(path))
    base = _frame_entry(doc.get("base"), f"{path}, base")
    tool = _frame_entry(doc.get("tool"), f"{path}, tool")
    li = inertials if any(x is not None for x in inertials) else None
    # linear joint coupling (calibkit.core.kinematics.coupling): {joint: {joints: {src: c}, offset}}
    return KinematicModel(name, rows, base, tool, li, source=str(path),
                          coupling=doc.get("coupling"))


def _load_frames_yaml(doc, path, hayati, parallel_tol) -> KinematicModel:
    """A chain given as fixed joint-frame transforms at zero, each joint rotating about its z."""
    frames = doc["frames"]
    if not isinstance(frames, list) or not frames:
        raise ModelError("'frames' is not a non-empty list.", where=str(path),
                         fix=("list the frames (base, tool) as a non-empty list in the MDH file "
                              "(README.md, 'MDH table file format')."))
    T = np.eye(4)
    names, points, dirs, lims = [], [], [], []
    tool = None
    for k, fr in enumerate(frames):
        where = f"{path}, frames[{k}]"
        if not isinstance(fr, dict) or "R0" not in fr or "p" not in fr:
            raise ModelError("A frame entry needs 'R0' (3x3) and 'p' (3).", where=where,
                             fix="give the frame entry 'R0' (3x3 rotation) and 'p' (3 values, m).")
        R = _matrix(fr["R0"], (3, 3), f"{where}.R0")
        if not se3.is_rotation(R, 1e-6):
            raise ModelError(f"R0 is not a rotation matrix (det = {np.linalg.det(R):.3f}).",
                             where=where, fix="Correct the matrix (orthonormal, determinant +1).")
        p = _matrix(fr["p"], (3,), f"{where}.p")
        A = np.eye(4)
        A[:3, :3], A[:3, 3] = R, p
        T = T @ A
        if fr.get("fixed", False):
            tool = T.copy()
            continue
        names.append(str(fr.get("joint", f"joint_{len(names) + 1}")))
        points.append(T[:3, 3].copy())
        dirs.append(T[:3, 2].copy())
        lims.append((_number(fr.get("lower", -math.pi), where), _number(fr.get("upper", math.pi), where)))
    if tool is None:
        tool = T
    lims = np.array(lims)
    joints, base, tool_nom, _ = mdh_from_axes(names, ["revolute"] * len(names), points, dirs, tool,
                                              lims[:, 0], lims[:, 1], parallel_tol, hayati)
    return KinematicModel(str(doc.get("robot", doc.get("name", path.stem))), joints, base, tool_nom,
                          source=str(path))


def _number(v, where) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ModelError(f"{v!r} is not a number.", where=where,
                         fix="replace the value with a number (SI units: m, rad).") from None
    if not math.isfinite(x):
        raise ModelError(f"Value {v!r} is not finite.", where=where, fix="Give a finite number.")
    return x


def _matrix(v, shape, where) -> np.ndarray:
    try:
        m = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"Expected a numeric array of shape {shape}.", where=where,
                         fix="give a list of numbers of the shape named.") from None
    if m.shape != shape:
        raise ModelError(f"Expected shape {shape}, got {m.shape}.", where=where,
                         fix="correct the value in the MDH file to the shape named.")
    if not np.all(np.isfinite(m)):
        raise ModelError("Array has NaN or infinite values.", where=where,
                         fix="replace the NaN or infinite value in the MDH file with a number.")
    return m


def _frame_entry(entry, where) -> np.ndarray:
    if entry is None:
        return np.eye(4)
    if not isinstance(entry, dict):
        raise ModelError("Frame entry must be {xyz: [x, y, z], rpy: [r, p, y]}.", where=where,
                         fix="write the frame as {xyz: [x, y, z], rpy: [r, p, y]} (m, rad).")
    xyz = _matrix(entry.get("xyz", [0, 0, 0]), (3,), f"{where}.xyz")
    if np.any(np.abs(xyz) > 50):
        raise ModelError(f"xyz {xyz.tolist()} is implausibly far; it looks like millimetres.",
                         where=where, fix="Write lengths in metres.")
    if "rotation" in entry:
        R = _matrix(entry["rotation"], (3, 3), f"{where}.rotation")
        if not se3.is_rotation(R, 1e-6):
            raise ModelError("'rotation' is not a rotation matrix (orthonormal, det +1).",
                             where=where, fix="Give an orthonormal matrix, or use rpy.")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, xyz
        return T
    rpy = _matrix(entry.get("rpy", [0, 0, 0]), (3,), f"{where}.rpy")
    if np.any(np.abs(rpy) > 2 * math.pi + 1e-9):
        raise ModelError(f"rpy {rpy.tolist()} has angles above 2π; it looks like degrees.",
                         where=where, fix="Write angles in radians.")
    return se3.matrix_from_xyz_rpy(xyz, rpy)


def _inertial(row, where) -> LinkInertial:
    mass = _number(row["mass"], f"{where}.mass")
    if mass < 0:
        raise ModelError(f"Negative link mass {mass}.", where=where,
                         fix="give the link mass in kg (>= 0).")
    com = _matrix(row.get("com", [0, 0, 0]), (3,), f"{where}.com")
    inertia = row.get("inertia", np.zeros((3, 3)))
    inertia = np.array(inertia, dtype=float) if not isinstance(inertia, np.ndarray) else inertia
    if inertia.shape == (6,):  # ixx iyy izz ixy ixz iyz
        ixx, iyy, izz, ixy, ixz, iyz = inertia
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    inertia = _matrix(inertia.tolist(), (3, 3), f"{where}.inertia")
    return LinkInertial(mass, com, inertia)
