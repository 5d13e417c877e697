"""Figures of the validation step: the test cube in 3D, clusters, before vs after, settling, drift.

:func:`cube_scene` (meshcat, :mod:`calibkit.viz`): the robot at P1, the cube's edges, the
measuring plane's P1..P5 and the attained clusters as magnified error vectors. The matplotlib
figures (:func:`plot_clusters`, :func:`plot_before_after`, :func:`plot_settling`,
:func:`plot_drift`) are built on ``matplotlib.figure.Figure`` (no pyplot state), and
:func:`save_figures` writes them as PNG into ``steps/08_validate`` for the report.

Units: the plots in mm, s and h; the scene in m.
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from calibkit.core import iso9283
from calibkit.plots import for_a4, legend_beside
from calibkit.steps.validate.cube import CubePlan
from calibkit.steps.validate.result import ValidationRun


def cube_scene(model, plan: CubePlan, q=None, instrument2base=None, attained=None,
               commanded=None, magnify: float = 100.0, title: str = "ISO 9283 test cube"):
    """Meshcat scene: the robot at P1, the cube edges, the measuring plane's P1..P5, and
    optionally the attained clusters as magnified error vectors.

    Parameters
    ----------
    attained : (n_cycles, 5, 3) array, optional
    commanded : (5, 3) array, optional
    """
    from calibkit import viz

    scene = viz.robot_scene(model, plan.q_nominal[0] if q is None else q, title=title)
    C = plan.cube.corners
    names = list(iso9283.CORNERS)
    a, b = [], []
    for i, j in [(i, j) for i in range(8) for j in range(i + 1, 8)]:
        if np.abs(np.array(iso9283.CORNERS[names[i]]) - iso9283.CORNERS[names[j]]).sum() == 2:
            a.append(C[i])
            b.append(C[j])
    P = plan.cube.plane
    for i in range(4):
        a.append(P[i])
        b.append(P[(i + 1) % 4])
    viz.add_error_vectors(scene, "cube", np.array(a), np.array(b), magnify=1.0, vmax=1e9,
                          show_points=False)
    scene.legend = [s for s in scene.legend if not s.startswith("cube:")]
    viz.add_points(scene, "cube/corners", C, color="grey", size=0.02)
    viz.add_points(scene, "cube/P", plan.cube.points, color="blue", size=0.03)
    if instrument2base is not None:
        viz.add_frame(scene, "instrument", instrument2base, scale=0.2)
    if attained is not None and commanded is not None:
        att = np.asarray(attained, float).reshape(-1, 3)
        cmd = np.repeat(np.asarray(commanded, float)[None], len(attained), axis=0).reshape(-1, 3)
        ok = np.isfinite(att).all(axis=1)
        viz.add_error_vectors(scene, "errors", cmd[ok], att[ok], magnify=magnify)
    return scene


def plot_clusters(tests, cube: iso9283.TestCube | None = None):
    """Attained-pose clusters of P1..P5 around their command point: one row per model (own
    scale), one panel per pose.

    Parameters
    ----------
    tests : sequence of PoseTest
        E.g. (before, after) of one condition.
    cube : iso9283.TestCube, optional
        Project on the measuring plane (u along C1→C2, v in the plane); default base x and z.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    if cube is not None:
        P = cube.plane
        u = (P[1] - P[0]) / np.linalg.norm(P[1] - P[0])
        w = np.cross(cube.normal, u)
        labels = ("along C1→C2", "in plane, ⊥")
    else:
        u, w = np.eye(3)[0], np.eye(3)[2]
        labels = ("x", "z")
    fig = Figure(figsize=(12, 2.6 * len(tests)), dpi=110)
    axes = np.atleast_2d(fig.subplots(len(tests), 5))
    colours = {"before": "#d62728", "after": "#1f77b4"}
    for row, t in zip(axes, tests):
        name = {"before": "nominal", "after": "calibrated"}.get(t.which, t.which)
        for k, ax in enumerate(row):
            d = (t.attained[:, k] - t.commanded[k]) * 1e3
            x, y = d @ u, d @ w
            ax.scatter(x, y, s=8, alpha=0.6, color=colours.get(t.which, "k"))
            ax.plot(np.nanmean(x), np.nanmean(y), "kx", markersize=8)
            ax.plot(0, 0, "k+", markersize=10)
            ax.set_title(f"P{k + 1}, {name}", fontsize=8)
            ax.set_xlabel(f"{labels[0]} [mm]", fontsize=7)
            ax.set_aspect("equal", adjustable="datalim")
            ax.tick_params(labelsize=6)
        row[0].set_ylabel(f"{labels[1]} [mm]", fontsize=7)
    fig.suptitle("Attained minus command position on the measuring plane (+: command, "
                 "x: barycentre)", fontsize=9)
    return for_a4(fig)


def plot_before_after(table: pd.DataFrame):
    """Bar chart of AP_max and RP_max before and after for each condition (mm)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.4), dpi=110)
    ax1, ax2 = fig.subplots(1, 2)
    x = np.arange(len(table))
    for ax, key, title in ((ax1, "AP_max", "Pose accuracy AP (max over P1..P5)"),
                           (ax2, "RP_max", "Pose repeatability RP (max over P1..P5)")):
        ax.bar(x - 0.2, table[f"{key}_before"], 0.4, color="#d62728", label="nominal")
        ax.bar(x + 0.2, table[f"{key}_after"], 0.4, color="#1f77b4", label="calibrated")
        # "100% load, 50% speed" -> "100 %\n50 %": the words go to the axis label, so that
        # the tick labels of a narrow A4 panel do not run together
        ticks = [re.sub(r"\s*(load|speed)\b", "", str(c)).replace(", ", "\n").replace("%", " %")
                 .replace("  ", " ") for c in table.index]
        ax.set_xticks(x, ticks, fontsize=7)
        ax.set_xlabel("load (top) / speed (bottom), % of rated", fontsize=7)
        ax.set_ylabel("mm")
        ax.set_title(title, fontsize=9)
    legend_beside(ax2)
    return for_a4(fig)


def plot_settling(settling: dict):
    """Distance from the attained pose vs time after the move, one curve per speed.

    Parameters
    ----------
    settling : dict
        Condition label → result of :meth:`VirtualValidation.settling_test`.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 3.2), dpi=110)
    ax = fig.subplots()
    band = None
    for label, s in settling.items():
        rec = s["records"][0]
        p = rec["points"]
        final = np.nanmean(p[-max(3, len(p) // 10):], axis=0)
        d = np.linalg.norm(p - final, axis=1) * 1e3
        ax.plot(rec["t"] - rec["t_attained"], d, lw=0.8,
                label=f"{label}: t_s {s['stabilization_time_s']:.3f} s, "
                      f"OV {s['overshoot_m'] * 1e3:.3f} mm")
        band = s["band_m"]
    if band is not None:
        ax.axhline(band * 1e3, color="k", ls="--", lw=0.8, label="limit band")
    ax.set_xlabel("time after the in-position instant [s]")
    ax.set_ylabel("distance from attained pose [mm]")
    ax.set_yscale("log")
    legend_beside(ax, "below")
    ax.set_title("Pose stabilisation (virtual-cell settling scenario)", fontsize=9)
    return for_a4(fig)


def plot_drift(drifts: dict):
    """AP_p and RP_l at P1 vs time from cold (one curve per model)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 3.0), dpi=110)
    ax1, ax2 = fig.subplots(1, 2)
    for label, d in drifts.items():
        ax1.plot(np.asarray(d["t_s"]) / 3600, np.asarray(d["AP_p"]) * 1e3, ".-", label=label)
        ax2.plot(np.asarray(d["t_s"]) / 3600, np.asarray(d["RP_l"]) * 1e3, ".-", label=label)
    ax1.set_title("AP_p at P1", fontsize=9)
    ax2.set_title("RP_l at P1", fontsize=9)
    for ax in (ax1, ax2):
        ax.set_xlabel("time from cold [h]")
        ax.set_ylabel("mm")
    legend_beside(ax2)
    return for_a4(fig)


def save_figures(cell, run: ValidationRun, model) -> dict:
    """Write the step's figures into ``steps/08_validate`` (PNG, for the report).

    Returns
    -------
    dict
        Figure name → path: ``cube.png``, ``clusters.png``, ``before_after.png`` and, when
        measured, ``settling.png`` and ``drift.png``.
    """
    d = cell.step_dir("08_validate")
    out, figs = {}, {}
    if run.pose_tests:
        b, a = run.reference
        scene = cube_scene(model, run.plan, attained=a.attained, commanded=a.commanded,
                           magnify=1000.0)
        out["cube.png"] = scene.save_png(d / "cube.png")
        figs = {"clusters.png": plot_clusters(run.reference, run.plan.cube),
                "before_after.png": plot_before_after(run.table())}
    if run.settling:
        figs["settling.png"] = plot_settling(run.settling)
    if run.drift:
        figs["drift.png"] = plot_drift({{"before": "nominal", "after": "calibrated"}[w]: dd
                                        for w, dd in run.drift.items()})
    for name, fig in figs.items():
        fig.savefig(d / name)
        out[name] = d / name
    return out
