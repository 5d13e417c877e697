"""Static snapshot of a scene for the PDF report: the recorded primitives drawn with
matplotlib (3D), saved as PNG — no browser needed."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


class _Snapshot:
    """matplotlib drawing of a :class:`~calibkit.viz.Scene`'s primitives (a mixin: the scene's
    ``_prims``, ``_points``, ``legend`` and ``title``)."""

    def to_figure(self, elev: float = 22.0, azim: float = -55.0, size: tuple = (6.0, 5.0)):
        """A matplotlib 3D drawing of the same primitives (links, points, vectors, triads).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from matplotlib.figure import Figure

        fig = Figure(figsize=size, dpi=120)
        ax = fig.add_subplot(111, projection="3d")
        for prims in self._prims.values():
            for p, _ in prims:
                kind = p[0]
                if kind == "segment":
                    _, a, b, radius, rgb, alpha = p
                    ax.plot(*np.c_[a, b], color=rgb, alpha=alpha,
                            linewidth=max(1.0, radius * 120), solid_capstyle="round")
                elif kind == "points":
                    _, pts, rgb, size_m = p
                    ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=rgb, s=6, depthshade=False)
                elif kind == "lines":
                    _, a, b, rgb = p
                    for k in range(len(a)):
                        ax.plot(*np.c_[a[k], b[k]], color=rgb[k], linewidth=1.0)
                elif kind == "triad":
                    _, T, scale = p
                    for axis, c in enumerate(("#d62728", "#2ca02c", "#1f77b4")):
                        ax.plot(*np.c_[T[:3, 3], T[:3, 3] + scale * T[:3, axis]],
                                color=c, linewidth=1.2)
        pts = self._points()
        if len(pts):
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            c, r = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-3)
            ax.set_xlim(c[0] - r, c[0] + r)
            ax.set_ylim(c[1] - r, c[1] + r)
            ax.set_zlim(c[2] - r, c[2] + r)
        ax.set_box_aspect((1, 1, 1))
        from calibkit.plots import tidy_ticks

        tidy_ticks(ax, 4)  # 3-D tick labels run together otherwise
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        if self.legend:
            fig.text(0.01, 0.01, "\n".join(self.legend), fontsize=7, va="bottom")
        ax.set_title(self.title, fontsize=10)
        return fig

    def save_png(self, path: str | os.PathLike, **kwargs) -> Path:
        """Write :meth:`to_figure` as a PNG (for the report) and return the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.to_figure(**kwargs).savefig(path)
        return path
