"""The drift figure: displacement per axis and pose against time, with the fitted model.

:func:`plot_drift` of a :class:`~calibkit.steps.warmup.analysis.WarmupAnalysis` (µm against min,
the tolerance band and the warm time marked); matplotlib through :mod:`calibkit.plots`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from calibkit.steps.warmup.analysis import WarmupAnalysis
from calibkit.steps.warmup.table import AXES


def plot_drift(a: WarmupAnalysis, path=None):
    """Drift curve: displacement of each reference pose per axis vs time, with the fitted model.

    Parameters
    ----------
    a : WarmupAnalysis
    path : path-like, optional
        Save the figure there (PNG).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from calibkit.plots import pyplot

    plt = pyplot(headless=path is not None)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4.0))
    d = a.data
    poses = list(pd.unique(d["pose"]))
    colors = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}
    t_fine = np.linspace(a.t_start_s, max(a.t_end_s, a.t_start_s + 1), 300)
    for pi, p in enumerate(poses):
        g = d[d["pose"] == p]
        tm = (g["t"].to_numpy() - a.t_start_s) / 60
        for k, ax in enumerate(AXES):
            y = g[f"d{ax}"].to_numpy() * 1e3
            ax1.plot(tm, y, ".", ms=3, color=colors[ax], alpha=0.6,
                     label=f"{ax}" if pi == 0 else None)
            s = 3 * pi + k
            if a.shared is not None:
                ax1.plot((t_fine - a.t_start_s) / 60, a.shared.predict(s, t_fine) * 1e3, "-",
                         color=colors[ax], lw=1)
        norm = np.linalg.norm(g[["dx", "dy", "dz"]].to_numpy(), axis=1) * 1e3
        ax2.plot(tm, norm, ".", ms=3, label=f"pose {p}")
    ax2.axhline(a.total_drift_mm, color="k", lw=0.4)
    ax1.set_xlabel("time (min)")
    ax1.set_ylabel("displacement from first sample (mm)")
    tau = (f"τ = {a.tau_min:.1f} ± {a.tau_std_min:.1f} min" if a.shared is not None else "")
    ax1.set_title(f"drift per tracker axis, first-order fit {tau}")
    from calibkit.plots import legend_beside

    legend_beside(ax1, "below", ncol=3)
    ax2.set_xlabel("time (min)")
    ax2.set_ylabel("|displacement| (mm)")
    ax2.set_title(f"{'warm' if a.warm else 'not warm'}: remaining {a.remaining_mm:.4f} mm, "
                  f"rate {a.rate_mm_per_min:.4f} mm/min")
    if d["temperature_c"].notna().any():
        ax3 = ax2.twinx()
        tt = d.groupby("t")["temperature_c"].mean()
        ax3.plot((tt.index.to_numpy() - a.t_start_s) / 60, tt.to_numpy(), color="tab:orange",
                 lw=0.8, alpha=0.8)
        ax3.set_ylabel("temperature (°C)", color="tab:orange")
    legend_beside(ax2, "below", ncol=3)
    from calibkit.plots import for_a4

    for_a4(fig)
    if path is not None:
        fig.savefig(path, dpi=130)
    return fig
