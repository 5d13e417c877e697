"""Corner deviations: corner rounding error CR and corner overshoot CO (§8.5).

**Corner overshoot** is the largest distance of the attained path, after its closest approach
to the corner, *outside* the outgoing command segment (on the side the incoming segment comes
from); an attained path that rounds the corner on the inside has CO = 0.

Known answer the tests check: a corner rounded by a fillet of radius r has ``CR = r·(√2 − 1)``
and ``CO = 0``.

Shapes and units: the attained path (M, 3) m; the corner (3,) m; incoming and outgoing
directions (3,); results in m.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import DataError


def _point_polyline_distance(c, A):
    a, b = A[:-1], A[1:]
    ab = b - a
    L2 = np.einsum("ij,ij->i", ab, ab)
    f = np.clip(np.einsum("ij,ij->i", c - a, ab) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    Q = a + f[:, None] * ab
    d = np.linalg.norm(Q - c, axis=1)
    k = int(np.argmin(d))
    return float(d[k]), k


def corner_deviations_cr_co(attained_path, corner, incoming, outgoing) -> dict:
    """Corner rounding error CR and corner overshoot CO (ISO 9283:1998 §8.5).

    - CR (§8.5.2): the smallest distance between the corner point and the attained path.
    - CO (§8.5.3): the largest deviation of the attained path from the outgoing command segment
      after the path has passed the corner, on the outer side (where the incoming segment
      would continue); 0 for a path that rounds the corner on the inside.

    A fillet of radius r tangent to both segments of a right-angle corner has
    ``CR = r·(√2 − 1)`` and ``CO = 0``.

    Parameters
    ----------
    attained_path : (m, 3) array_like
        The attained path through the corner, in order, m.
    corner : (3,) array_like
        The command corner point, m.
    incoming, outgoing : (3,) array_like
        Directions of the command segments into and out of the corner.

    Returns
    -------
    dict
        ``CR``, ``CO`` (m).
    """
    A = np.asarray(attained_path, float).reshape(-1, 3)
    A = A[np.isfinite(A).all(axis=1)]
    if len(A) < 2:
        raise DataError("The attained corner path needs at least 2 points.",
                        where="corner_deviations_cr_co",
                        fix="log the attained path through the corner at a higher rate.")
    c = np.asarray(corner, float).reshape(3)
    u_in = np.asarray(incoming, float).reshape(3)
    u_out = np.asarray(outgoing, float).reshape(3)
    u_in, u_out = u_in / np.linalg.norm(u_in), u_out / np.linalg.norm(u_out)
    n = u_in - (u_in @ u_out) * u_out
    if np.linalg.norm(n) < 1e-9:
        raise DataError("The incoming and outgoing directions are parallel: there is no corner.",
                        where="corner_deviations_cr_co",
                        fix="check the corner's command points: the path must turn at the corner.")
    n /= np.linalg.norm(n)
    cr, k = _point_polyline_distance(c, A)
    after = A[k + 1:]
    after = after[(after - c) @ u_out >= 0.0] if len(after) else after
    co = float(max(0.0, np.max((after - c) @ n))) if len(after) else 0.0
    return {"CR": cr, "CO": co}
