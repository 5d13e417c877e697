"""Coupled joints: the configuration map from the independent (measured) joints to every joint
of the chain.

A coupled joint's position is a linear function of independent joints::

    q_coupled = Σ_s  c_s · q_s  +  offset            (rad or m)

— a URDF ``<mimic joint="s" multiplier="c" offset="o"/>`` (one source), or a linear coupling in
the MDH table (several sources, e.g. a torso joint held level, q4 = −(q2 + q3))::

    coupling:
      j4: {joints: {j2: -1.0, j3: -1.0}, offset: 0.0}

The whole map is ``q_chain = C · q + c0`` with ``C`` (n_chain, n) and ``c0`` (n_chain,); the
measurements and every joint-space quantity of :class:`~calibkit.core.kinematics.KinematicModel`
(``joint_names``, ``n_joints``, limits, :meth:`joint_jacobian`) are in the independent joints,
and Jacobians chain through: ``∂x/∂q = ∂x/∂q_chain · C``. The coupled joint's own geometry
(its MDH row, its zero offset θ) is identified like any other row; the coupling's multiplier and
offset are held as given (the offset is redundant with the row's θ).
"""

from __future__ import annotations

import math

import numpy as np

from calibkit.core.errors import ModelError


def check_coupling(chain_names, coupling, where: str = "coupling") -> dict:
    """Validate a coupling ``{coupled: {"joints": {source: coeff}, "offset": v}}``.

    Parameters
    ----------
    chain_names : sequence of str
        Every joint of the chain, base to tip.
    coupling : dict or None
    where : str
        Where it came from (file, URDF), for the messages.

    Returns
    -------
    dict
        The normalised coupling (floats), ``{}`` when none.
    """
    if not coupling:
        return {}
    if not isinstance(coupling, dict):
        raise ModelError("The joint coupling is not a mapping.", where=where,
                         fix="Write coupling: {coupled joint: {joints: {source: coefficient}, "
                             "offset: value}}.")
    names = list(chain_names)
    out = {}
    for cj, spec in coupling.items():
        cj = str(cj)
        if cj not in names:
            raise ModelError(f"Coupled joint {cj!r} is not a joint of the chain {names}.",
                             where=where, fix="Name a joint of the table / chain.")
        if not isinstance(spec, dict) or not isinstance(spec.get("joints"), dict) \
                or not spec["joints"]:
            raise ModelError(f"The coupling of {cj!r} has no source joints.", where=where,
                             fix=f"Write {cj}: {{joints: {{source: coefficient}}, offset: 0.0}}.")
        src = {}
        for s, c in spec["joints"].items():
            s = str(s)
            if s not in names or s == cj:
                raise ModelError(f"Joint {cj!r} is coupled to {s!r}, which is not another joint "
                                 "of the chain.", where=where,
                                 fix=f"Use source joints among {[n for n in names if n != cj]}.")
            src[s] = _finite(c, f"{where}: {cj}: {s}")
        out[cj] = {"joints": src, "offset": _finite(spec.get("offset", 0.0),
                                                     f"{where}: {cj}: offset")}
    chained = [s for v in out.values() for s in v["joints"] if s in out]
    if chained:
        raise ModelError(f"Joints {sorted(set(chained))} are coupled and also drive another "
                         "coupled joint.", where=where,
                         fix="Express every coupled joint in independent joints only.")
    return out


def _finite(v, where) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        x = float("nan")
    if not math.isfinite(x):
        raise ModelError(f"Coupling value {v!r} is not a finite number.", where=where,
                         fix="give each coupling coefficient and offset as a plain number.")
    return x


def coupling_map(chain_names, coupling: dict) -> tuple[list, np.ndarray, np.ndarray]:
    """The configuration map of a (checked) coupling.

    Returns
    -------
    independent : list of str
        The independent joints, in chain order.
    C : (n_chain, n) array
    c0 : (n_chain,) array
    """
    names = list(chain_names)
    ind = [n for n in names if n not in coupling]
    col = {n: k for k, n in enumerate(ind)}
    C = np.zeros((len(names), len(ind)))
    c0 = np.zeros(len(names))
    for i, n in enumerate(names):
        if n in coupling:
            for s, c in coupling[n]["joints"].items():
                C[i, col[s]] = c
            c0[i] = coupling[n]["offset"]
        else:
            C[i, col[n]] = 1.0
    return ind, C, c0


def urdf_mimic_coupling(urdf_text: str, chain_names, path_joints=None) -> dict:
    """The ``<mimic>`` tags of a URDF's chain joints as a coupling (see :func:`check_coupling`).

    A chain joint that mimics a joint off the chain is refused (its motion would be unknown),
    and so is a joint on the path ``path_joints`` (between base and tool) that mimics a chain
    joint but was left out of the chain (it would be held at zero instead of following).
    """
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError:
        return {}
    names = set(chain_names)
    out = {}
    for j in root.iter("joint"):
        m = j.find("mimic")
        if m is not None and j.get("name") not in names and m.get("joint") in names \
                and j.get("name") in set(path_joints or ()):
            raise ModelError(f"URDF joint {j.get('name')!r} mimics {m.get('joint')!r} and moves "
                             "the tool, but is not in the chain's joints.", where="URDF <mimic>",
                             fix=f"Add {j.get('name')!r} to the joints (--joints): it is then "
                                 "coupled, not measured.")
        if m is None or j.get("name") not in names:
            continue
        src = m.get("joint")
        if src not in names:
            raise ModelError(f"URDF joint {j.get('name')!r} mimics {src!r}, which is not on the "
                             "calibrated chain.", where="URDF <mimic>",
                             fix=f"Include {src!r} in the chain (--joints) or leave "
                                 f"{j.get('name')!r} out.")
        out[j.get("name")] = {"joints": {src: float(m.get("multiplier", 1.0))},
                              "offset": float(m.get("offset", 0.0))}
    return out
