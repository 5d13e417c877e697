"""The identified payload in the controllers' own formats.

KUKA load data (M, X, Y, Z, A, B, C, JX, JY, JZ relative to FLANGE), ABB ``loaddata``, UR
``set_target_payload`` and a URDF ``<inertial>``; :func:`controller_formats` gives them all.
Input in SI units at the flange (:class:`~calibkit.steps.payload.inertia.InertialParameters`); each
format converts to its controller's units (mm, degrees where the controller takes them).
"""

from __future__ import annotations

import math

import numpy as np

from calibkit.steps.payload.inertia import InertialParameters


def kuka_load_data(p: InertialParameters) -> dict:
    """KUKA load data (``$LOAD`` / ``LOAD_DATA[n]``), relative to the FLANGE frame.

    Returns
    -------
    dict
        ``M`` kg; ``X, Y, Z`` CoM mm; ``A, B, C`` orientation of the principal inertia axes,
        degrees (``Rz(A)·Ry(B)·Rx(C)``); ``JX, JY, JZ`` principal moments about the CoM,
        kg·m²; ``text`` the KRL aggregate.
    """
    moments, R = p.principal_axes()
    B = math.degrees(math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0])))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:
        A, C = 0.0, math.degrees(math.atan2(-R[1, 2], R[1, 1]))
    else:
        A = math.degrees(math.atan2(R[1, 0], R[0, 0]))
        C = math.degrees(math.atan2(R[2, 1], R[2, 2]))
    x, y, z = (float(v) * 1e3 for v in p.com)
    out = {"M": p.mass, "X": x, "Y": y, "Z": z, "A": A, "B": B, "C": C,
           "JX": float(moments[0]), "JY": float(moments[1]), "JZ": float(moments[2])}
    out["text"] = (f"{{M {out['M']:.3f}, CM {{X {x:.2f}, Y {y:.2f}, Z {z:.2f}, A {A:.2f}, "
                   f"B {B:.2f}, C {C:.2f}}}, J {{X {out['JX']:.5f}, Y {out['JY']:.5f}, "
                   f"Z {out['JZ']:.5f}}}}}")
    return out


def abb_loaddata(p: InertialParameters, name: str = "tool_load") -> dict:
    """ABB ``loaddata`` (the ``tload`` of a tooldata), relative to tool0 (the flange).

    Returns
    -------
    dict
        ``mass`` kg, ``cog`` mm, ``aom`` quaternion ``[q1, q2, q3, q4]`` (q1 scalar, ≥ 0) of
        the axes of moment in tool0, ``ix, iy, iz`` kg·m² about them, and ``text`` (RAPID
        declaration).
    """
    from scipy.spatial.transform import Rotation

    moments, R = p.principal_axes()
    qx, qy, qz, qw = Rotation.from_matrix(R).as_quat()
    q = np.array([qw, qx, qy, qz])
    if q[0] < 0:
        q = -q
    cog = (p.com * 1e3).tolist()
    out = {"mass": p.mass, "cog": cog, "aom": q.tolist(), "ix": float(moments[0]),
           "iy": float(moments[1]), "iz": float(moments[2])}
    out["text"] = (f"PERS loaddata {name} := [{p.mass:.3f}, [{cog[0]:.2f}, {cog[1]:.2f}, "
                   f"{cog[2]:.2f}], [{q[0]:.6f}, {q[1]:.6f}, {q[2]:.6f}, {q[3]:.6f}], "
                   f"{moments[0]:.5f}, {moments[1]:.5f}, {moments[2]:.5f}];")
    return out


def ur_payload(p: InertialParameters) -> dict:
    """UR payload: ``set_target_payload(m, cog, inertia)`` (PolyScope 5.10+ / e-Series).

    Returns
    -------
    dict
        ``mass`` kg, ``cog`` m from the tool flange, ``inertia`` ``[Ixx, Iyy, Izz, Ixy, Ixz,
        Iyz]`` kg·m² about the CoG in tool-flange axes (matrix entries), and ``text``
        (URScript line).
    """
    I = p.inertia
    six = [float(I[0, 0]), float(I[1, 1]), float(I[2, 2]), float(I[0, 1]), float(I[0, 2]),
           float(I[1, 2])]
    cog = p.com.tolist()
    out = {"mass": p.mass, "cog": cog, "inertia": six}
    out["text"] = (f"set_target_payload({p.mass:.3f}, [{cog[0]:.5f}, {cog[1]:.5f}, "
                   f"{cog[2]:.5f}], [{', '.join(f'{v:.6f}' for v in six)}])")
    return out


def urdf_inertial(p: InertialParameters) -> str:
    """A URDF ``<inertial>`` element of the tool link (origin at the CoM, flange axes)."""
    I = p.inertia
    return (f'<inertial><origin xyz="{p.com[0]:.6g} {p.com[1]:.6g} {p.com[2]:.6g}" '
            f'rpy="0 0 0"/><mass value="{p.mass:.6g}"/><inertia ixx="{I[0, 0]:.6g}" '
            f'ixy="{I[0, 1]:.6g}" ixz="{I[0, 2]:.6g}" iyy="{I[1, 1]:.6g}" iyz="{I[1, 2]:.6g}" '
            f'izz="{I[2, 2]:.6g}"/></inertial>')


def controller_formats(p: InertialParameters) -> dict:
    """All controller formats of ``p``: ``{"kuka": ..., "abb": ..., "ur": ..., "urdf": str}``."""
    return {"kuka": kuka_load_data(p), "abb": abb_loaddata(p), "ur": ur_payload(p),
            "urdf": urdf_inertial(p)}
