"""Colours of the 3D views: the one palette (0xRRGGBB), colour parsing (int, name, '#rrggbb',
RGB triple) and green → yellow → red error colours."""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import CalibkitError

# Colours (0xRRGGBB), one palette for all views.
LINK_COLOR = 0xB8BEC6
AXIS_COLOR = 0x3A6EA5
PRISMATIC_COLOR = 0x8E5EA2
TOOL_COLOR = 0xE08A1E
BASE_COLOR = 0x5A6270
POINT_COLOR = 0x1F77B4

_NAMED_COLORS = {
    "red": 0xD62728, "green": 0x2CA02C, "blue": 0x1F77B4, "orange": 0xFF7F0E,
    "purple": 0x9467BD, "grey": 0x7F7F7F, "gray": 0x7F7F7F, "black": 0x000000,
    "white": 0xFFFFFF, "yellow": 0xE6C700, "cyan": 0x17BECF, "magenta": 0xE377C2,
}


def _color_int(color) -> int:
    """0xRRGGBB from an int, a name, '#rrggbb' or an RGB triple in [0, 1]."""
    if isinstance(color, (int, np.integer)):
        return int(color)
    if isinstance(color, str):
        c = color.strip().lower()
        if c in _NAMED_COLORS:
            return _NAMED_COLORS[c]
        if c.startswith("#") and len(c) == 7:
            return int(c[1:], 16)
        raise CalibkitError(f"Unknown colour {color!r}.", where="calibkit.viz",
                            fix=f"use one of {sorted(_NAMED_COLORS)}, '#rrggbb' or 0xRRGGBB.")
    rgb = np.asarray(color, dtype=float).ravel()
    if rgb.shape != (3,):
        raise CalibkitError(f"A colour must be 3 values in [0, 1], got shape {rgb.shape}.",
                            where="calibkit.viz")
    r, g, b = (int(round(255 * float(np.clip(v, 0, 1)))) for v in rgb)
    return (r << 16) | (g << 8) | b


def _rgb(color) -> np.ndarray:
    c = _color_int(color)
    return np.array([(c >> 16) & 255, (c >> 8) & 255, c & 255], dtype=float) / 255.0


def error_colors(errors, vmax: float | None = None) -> np.ndarray:
    """Green → yellow → red RGB colours for error sizes.

    Parameters
    ----------
    errors : (N,) array_like
        Error magnitudes, m.
    vmax : float, optional
        Size that maps to full red, m (default: the largest error).

    Returns
    -------
    (N, 3) ndarray
        RGB in [0, 1].
    """
    e = np.abs(np.asarray(errors, dtype=float).ravel())
    top = float(np.max(e)) if (vmax is None and e.size) else float(vmax or 0.0)
    t = np.clip(e / top, 0.0, 1.0) if top > 0 else np.zeros_like(e)
    green = np.array([0.17, 0.63, 0.17])
    yellow = np.array([0.95, 0.80, 0.05])
    red = np.array([0.84, 0.15, 0.16])
    lo = t[:, None] < 0.5
    s = np.where(lo, t[:, None] * 2, (t[:, None] - 0.5) * 2)
    return np.where(lo, green + s * (yellow - green), yellow + s * (red - yellow))
