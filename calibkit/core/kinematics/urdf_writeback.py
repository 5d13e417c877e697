"""Calibrated values written back into the user's own URDF (not calibkit's chain URDF).

A model loaded from a URDF remembers where it came from (:func:`remember_urdf`): the URDF, the
base / tool frames and active joints, and for each active joint the constant transform
``X_k = F_k⁻¹ · U_k`` between its MDH frame F_k and its URDF joint frame U_k at zero (both in
the base frame). A calibrated model's MDH frames F'_k then give the calibrated joint frames
``U'_k = F'_k · X_k`` (the joint axis keeps its relation to the frame, so the joint moves the
same way), and each active joint's ``<origin>`` becomes ``P'_k⁻¹ · U'_k``, P'_k its parent
link's calibrated pose (a link rides rigidly on its nearest active ancestor joint).

Everything else is kept as it is: link and joint names, every other branch (its links move
with the calibrated link they hang on), inertials, meshes, limits, comments. Two fixed frames
are added on the tool frame and documented in the file:

* ``<tool>_calibrated`` — the calibrated tool frame (``fixed`` joint ``<tool>_calibration``).
  When the tool frame hangs on a fixed joint, that joint's origin takes the tool correction
  (the tool frame itself then has the calibrated forward kinematics) and this frame is the
  identity; when the tool frame is an active joint's own link, the correction of the tool's
  pose relative to the last joint can only go here.
* ``calibkit_target`` — the fitted target point (probe, marker, SMR) on the tool, when given.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import ModelError


def remember_urdf(model, chain) -> None:
    """Store on ``model`` what writing back into the URDF needs (``model.urdf_origin``)."""
    pin = chain.pin
    m, d = chain.model, chain.data
    qp = chain.configuration(np.zeros(len(chain.joint_ids)))
    pin.framesForwardKinematics(m, d, qp)
    base_inv = d.oMf[chain.base_fid].inverse()
    F = model.joint_frames(np.zeros((1, len(model.joints))), chain=True)[0]
    X = [np.linalg.inv(F[k + 1]) @ (base_inv * d.oMi[jid]).homogeneous
         for k, jid in enumerate(chain.joint_ids)]
    model.urdf_origin = {"source": chain.where if chain.where != "URDF text" else None,
                         "text": None, "base_frame": chain.base_frame,
                         "tool_frame": chain.tool_frame, "joints": list(chain.joint_names),
                         "X": np.array(X)}


def write_back_urdf_string(model, params=None, target2tool=None) -> str:
    """The user's URDF with the calibrated joint origins of ``model`` (with ``params``).

    Parameters
    ----------
    model : KinematicModel
        Loaded from a URDF file (``model.urdf_origin``), possibly calibrated
        (:meth:`~calibkit.core.kinematics.KinematicModel.with_params`).
    params : (P,) array, optional
        Parameters to write (default the model's own).
    target2tool : (3,) array, optional
        The fitted target point on the tool, m: written as the fixed frame ``calibkit_target``.

    Returns
    -------
    str
        URDF text; ``load_model(text_or_file, tool_frame=<the same tool frame>)`` has the
        calibrated forward kinematics.
    """
    import pinocchio as pin

    from calibkit.core.urdf import PinocchioChain

    info = getattr(model, "urdf_origin", None)
    if not info or not info.get("source"):
        raise ModelError("This model was not loaded from a URDF file, so there is no URDF to "
                         "write back into.", where=model.name,
                         fix="Use to_urdf(path, own_urdf=False) for calibkit's chain URDF.")
    src = Path(info["source"])
    chain = PinocchioChain(src, info["base_frame"], info["tool_frame"], info["joints"])
    m, d = chain.model, chain.data
    qp = chain.configuration(np.zeros(len(chain.joint_ids)))
    pin.framesForwardKinematics(m, d, qp)
    base_inv = d.oMf[chain.base_fid].inverse()
    F = model.joint_frames(np.zeros((1, len(model.joints))), params, chain=True)[0]
    U_nom = {jid: (base_inv * d.oMi[jid]).homogeneous for jid in chain.joint_ids}
    U_cal = {jid: F[k + 1] @ info["X"][k] for k, jid in enumerate(chain.joint_ids)}
    active = set(chain.joint_ids)

    def calibrated_pose(frame_name):
        """Calibrated pose (base frame, at zero) of a link, riding on its active ancestor."""
        fid = m.getFrameId(frame_name)
        nom = (base_inv * d.oMf[fid]).homogeneous
        a = m.frames[fid].parentJoint
        while a > 0 and a not in active:
            a = m.parents[a]
        if a == 0:
            return nom
        return U_cal[a] @ np.linalg.inv(U_nom[a]) @ nom

    tree = ET.parse(src, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    root = tree.getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    for k, (name, jid) in enumerate(zip(chain.joint_names, chain.joint_ids)):
        el = joints.get(name)
        if el is None:
            raise ModelError(f"Joint {name!r} is not a <joint> of the URDF.", where=str(src),
                             fix=("write back into the URDF the model was loaded from (same joint "
                                  "names)."))
        parent = el.find("parent").get("link")
        origin = np.linalg.inv(calibrated_pose(parent)) @ U_cal[jid]
        _set_origin(el, origin)
    # the tool: calibrated tool pose vs where the written URDF puts the tool frame
    tool = info["tool_frame"]
    T_cal = model.joint_frames(np.zeros((1, len(model.joints))), params, chain=True)[0][-1]
    C = np.linalg.inv(calibrated_pose(tool)) @ T_cal
    mount = next((j for j in joints.values() if j.find("child") is not None
                  and j.find("child").get("link") == tool and j.get("type") == "fixed"), None)
    if mount is not None and not np.allclose(C, np.eye(4), atol=1e-12):
        # the tool hangs on a fixed joint: its origin takes the tool correction, so that the
        # tool frame itself has the calibrated forward kinematics
        _set_origin(mount, np.linalg.inv(calibrated_pose(mount.find("parent").get("link")))
                    @ T_cal)
        C = np.eye(4)
    root.append(ET.Comment(
        f" calibkit: calibrated joint origins of {', '.join(chain.joint_names)} (everything "
        f"else as in {src.name}); {tool}_calibrated is the calibrated tool frame (identity "
        "unless the calibration moved the tool relative to the last joint); calibkit_target is "
        "the fitted target point on the tool "))
    _fixed(root, f"{tool}_calibration", tool, f"{tool}_calibrated", C)
    if target2tool is not None:
        T = np.eye(4)
        T[:3, 3] = np.asarray(target2tool, float).reshape(3)
        _fixed(root, "calibkit_target_joint", f"{tool}_calibrated", "calibkit_target", T)
    ET.indent(tree, space="  ")
    return ET.tostring(root, encoding="unicode", xml_declaration=False) + "\n"


def corrections(model, params=None) -> dict:
    """The corrections written back: per active joint (and the tool's fixed mount when it
    changed), its URDF origin after and before (xyz m, rpy rad) and the change (mm, mrad) — the
    YAML companion of the calibrated URDF."""
    info = model.urdf_origin
    nominal_text = Path(info["source"]).read_text(encoding="utf-8")
    before = ET.fromstring(nominal_text)
    after = ET.fromstring(write_back_urdf_string(model, params))
    out = {"urdf": str(info["source"]), "tool_frame": info["tool_frame"], "joints": {}}
    for el in before.findall("joint"):
        name = el.get("name")
        xyz0, rpy0 = _xyz_rpy(el.find("origin"))
        xyz1, rpy1 = _xyz_rpy(after.find(f"joint[@name='{name}']/origin"))
        if name not in info["joints"] and (xyz0, rpy0) == (xyz1, rpy1):
            continue  # only the active joints and what the tool correction moved
        out["joints"][name] = {"xyz_m": xyz1, "rpy_rad": rpy1,
                               "nominal_xyz_m": xyz0, "nominal_rpy_rad": rpy0,
                               "change_xyz_mm": [1e3 * (a - b) for a, b in zip(xyz1, xyz0)],
                               "change_rpy_mrad": [1e3 * (a - b) for a, b in zip(rpy1, rpy0)]}
    return out


def _xyz_rpy(origin):
    if origin is None:
        return [0.0] * 3, [0.0] * 3
    return ([float(v) for v in origin.get("xyz", "0 0 0").split()],
            [float(v) for v in origin.get("rpy", "0 0 0").split()])


def _rpy(r, p, y):
    return se3.rot_z(y)[:3, :3] @ se3.rot_y(p)[:3, :3] @ se3.rot_x(r)[:3, :3]


def _xyz_rpy_exact(T):
    """xyz and URDF rpy of T, the rpy refined by Gauss–Newton on the rotation matrix: near
    pitch ±90° (common in URDFs) the closed form loses ~1e-5 rad, the refined one reproduces
    the rotation to rounding (the individual angles there are arbitrary, their effect is not)."""
    xyz, rpy = se3.xyz_rpy_from_matrix(T)
    R, rpy = T[:3, :3], np.asarray(rpy, float)
    for _ in range(6):
        e = (_rpy(*rpy) - R).ravel()
        if np.abs(e).max() < 1e-15:
            break
        J = np.empty((9, 3))
        for k in range(3):
            h = np.zeros(3)
            h[k] = 1e-6
            J[:, k] = ((_rpy(*(rpy + h)) - _rpy(*(rpy - h))) / 2e-6).ravel()
        rpy = rpy - np.linalg.lstsq(J, e, rcond=1e-10)[0]
    return xyz, rpy


def _set_origin(el, T):
    xyz, rpy = _xyz_rpy_exact(T)
    o = el.find("origin")
    if o is None:
        o = ET.SubElement(el, "origin")
    o.set("xyz", " ".join(repr(float(v)) for v in xyz))
    o.set("rpy", " ".join(repr(float(v)) for v in rpy))


def _fixed(root, name, parent, child, T):
    ET.SubElement(root, "link", name=child)
    j = ET.SubElement(root, "joint", name=name, type="fixed")
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    xyz, rpy = _xyz_rpy_exact(T)
    ET.SubElement(j, "origin", xyz=" ".join(repr(float(v)) for v in xyz),
                  rpy=" ".join(repr(float(v)) for v in rpy))

