"""Figures of the mastering step.

:func:`plot_circles`: each sweep's points on its fitted circle and the residuals along the
sweep (matplotlib, through :func:`calibkit.plots.pyplot`). :func:`scene_circles`: the nominal
robot at ``q_ref`` with the measured sweep points and axis lines (meshcat, :mod:`calibkit.viz`),
drawn in the base frame through the registration of
:func:`~calibkit.steps.master.nominal.compare_with_nominal`.

Units: the plots in mm and µm, the scene in m.
"""

from __future__ import annotations

import numpy as np

from calibkit.steps.master.circle_point import CirclePointResult
from calibkit.steps.master.fits import CircleFit
from calibkit.steps.master.nominal import NominalComparison, compare_with_nominal


def plot_circles(cpa: CirclePointResult, path=None):
    """Sweep circles: each sweep's points on its fitted circle (unrolled), and the residuals.

    Left: the SMR positions of every sweep projected on its circle's plane, centred on the
    circle's centre (mm). Right: radial and axial residuals along the sweep (µm).

    Parameters
    ----------
    cpa : CirclePointResult
    path : path-like, optional
        Save the figure there (PNG).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from calibkit.plots import pyplot

    plt = pyplot(headless=path is not None)
    names = list(cpa.axis_model.joint_names)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4.2))
    cmap = plt.get_cmap("tab10")
    for k, j in enumerate(names):
        f = cpa.fits[j]
        s = cpa.sweeps[j]
        col = cmap(k % 10)
        i = names.index(j)
        if isinstance(f, CircleFit):
            d = s["points"] - f.centre
            x, y = (d @ f.basis_u) * 1e3, (d @ f.basis_v) * 1e3
            t = np.linspace(0, 2 * np.pi, 200)
            ax1.plot(f.radius * 1e3 * np.cos(t), f.radius * 1e3 * np.sin(t), color=col, lw=0.6,
                     alpha=0.5)
            ax1.plot(x, y, ".", color=col, ms=4, label=f"{j} (r {f.radius * 1e3:.0f} mm)")
            deg = np.degrees(s["q"][:, i] - s["q"][:, i].mean())
            ax2.plot(deg, f.radial * 1e6, "-", color=col, lw=1, label=f"{j} radial")
            ax2.plot(deg, f.axial * 1e6, ":", color=col, lw=1)
        else:
            t = (s["points"] - f.point) @ f.direction
            ax1.plot(t * 1e3, np.zeros_like(t), ".", color=col, ms=4, label=f"{j} (line)")
    ax1.set_aspect("equal")
    ax1.set_xlabel("in-plane u (mm)")
    ax1.set_ylabel("in-plane v (mm)")
    ax1.set_title("sweeps on their fitted circles")
    from calibkit.plots import legend_beside

    legend_beside(ax1, "below", ncol=2)
    ax2.set_xlabel("joint travel from mid-sweep (deg)")
    ax2.set_ylabel("residual (µm): radial —, axial ···")
    noise = cpa.noise_mm * 1e3 if cpa.noise_mm is not None else float("nan")
    ax2.set_title("circle residuals" + (f" (tracker σ ≈ {noise:.0f} µm)" if np.isfinite(noise)
                                        else ""))
    ax2.axhline(0, color="k", lw=0.5)
    from calibkit.plots import for_a4

    for_a4(fig)
    if path is not None:
        fig.savefig(path, dpi=130)
    return fig


def scene_circles(model, cpa: CirclePointResult, nominal: NominalComparison | None = None,
                  half_length: float = 0.25):
    """3D view: the nominal robot at ``q_ref``, the measured sweep points and axis lines.

    Measured data are drawn in the base frame through the best-fit registration of
    :func:`compare_with_nominal` (computed here when not given).

    Parameters
    ----------
    model : KinematicModel
    cpa : CirclePointResult
    nominal : NominalComparison, optional
    half_length : float
        Half length of each drawn axis line, m.

    Returns
    -------
    calibkit.viz.Scene
    """
    from calibkit import viz

    nominal = compare_with_nominal(model, cpa) if nominal is None else nominal
    T = nominal.tracker2base
    am = cpa.axis_model.transformed(T)
    scene = viz.robot_scene(model, am.q_ref, title=f"{model.name}: circle-point sweeps")
    names = list(am.joint_names)
    palette = ["red", "green", "blue", "orange", "purple", "cyan", "magenta", "yellow"]
    for k, j in enumerate(names):
        P = cpa.sweeps[j]["points"] @ T[:3, :3].T + T[:3, 3]
        viz.add_points(scene, f"sweeps/{j}", P, color=palette[k % len(palette)], size=0.012)
        s = np.linspace(-half_length, half_length, 41)
        line = am.points[k] + np.outer(s, am.directions[k])
        viz.add_points(scene, f"axes/{j}", line, color=palette[k % len(palette)], size=0.006)
    scene.legend = list(getattr(scene, "legend", [])) + [
        "coloured dots: measured SMR positions of each sweep; dotted lines: measured axes "
        "(registered onto the nominal robot)"]
    return scene
