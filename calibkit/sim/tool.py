"""The virtual cell's tool: the truth (TCP on the flange, inertial parameters) and what the
engineer declares for it (the TCP of the tool drawing, the payload from its data sheet).

The declarations are what a fault-free cell would declare: the drawing's TCP is off the real one
by the tool's manufacturing tolerance (0.1–0.3 mm, :data:`TCP_TOLERANCE_MM`), and the payload is
the data sheet's mass to 0.1 kg and centre of mass to 1 mm. The training scenarios
(:mod:`calibkit.workflow.scenarios`: ``bad_tcp``, ``wrong_payload``) override these declarations with
wrong ones; the analysis never reads the truth.
"""

from __future__ import annotations

import numpy as np

from calibkit.sim.dynamics import demo_tool

__all__ = ["TCP_XYZ_MM", "TCP_RPY_DEG", "TCP_TOLERANCE_MM", "true_tool", "declared_tool"]

#: The virtual tool's true TCP in the flange frame, mm (notebook 05 touches it).
TCP_XYZ_MM = (12.0, -8.0, 185.0)
#: ... and its orientation (roll, pitch, yaw), deg.
TCP_RPY_DEG = (0.0, 20.0, 0.0)
#: Range of the distance between the drawing's TCP and the real one (manufacturing tolerance
#: of a machined tool), mm.
TCP_TOLERANCE_MM = (0.1, 0.3)


def true_tool(seed: int = 7) -> dict:
    """The tool the virtual cell's robot carries (truth: for the simulation and the checks).

    Returns
    -------
    dict
        ``tcp_xyz_mm`` (3,), ``tcp_rpy_deg`` (3,), and the payload of
        :func:`calibkit.sim.dynamics.demo_tool` (``mass_kg``, ``com`` (3,) m, ``inertia`` (3, 3)
        kg·m²).
    """
    return {"tcp_xyz_mm": list(TCP_XYZ_MM), "tcp_rpy_deg": list(TCP_RPY_DEG), **demo_tool(seed)}


def declared_tool(seed: int = 7) -> dict:
    """What a fault-free virtual cell declares for its tool.

    Parameters
    ----------
    seed : int
        The virtual cell's seed (the drawing's tolerance is drawn from it).

    Returns
    -------
    dict
        ``tcp_xyz_mm`` (the drawing's TCP: the true one off by 0.1–0.3 mm in a random
        direction, to 0.01 mm), ``tcp_rpy_deg`` (the drawing's angles), ``mass_kg`` (data
        sheet, to 0.1 kg), ``com_mm`` (to 1 mm, tool frame), ``source``.
    """
    rng = np.random.default_rng([int(seed), 13])
    d = rng.normal(size=3)
    off = d / np.linalg.norm(d) * rng.uniform(*TCP_TOLERANCE_MM)
    tool = demo_tool(seed)
    return {"tcp_xyz_mm": np.round(np.asarray(TCP_XYZ_MM) + off, 2).tolist(),
            "tcp_rpy_deg": list(TCP_RPY_DEG),
            "mass_kg": round(float(tool["mass_kg"]), 1),
            "com_mm": np.round(np.asarray(tool["com"]) * 1e3, 0).tolist(),
            "source": "virtual cell: the tool drawing and its data sheet"}
