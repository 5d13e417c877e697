"""Path characteristics: path accuracy AT (§8.2) and path repeatability RT (§8.3).

They are evaluated in the planes normal to the command path at its sample points: each attained
path (one per cycle, a polyline) is intersected with each plane (the crossing nearest the
command point, :func:`normal_plane_intersections`). Position only; the orientation path
characteristics are not implemented.

Known answer the tests check: a 2-D scatter of σ in the normal plane gives the Rayleigh values
``σ·√(π/2)`` and ``σ·√(2 − π/2)`` for RT.

Shapes and units: attained paths (M, 3) m each, one per cycle; the command path (K, 3) m;
results in m.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import DataError


def _tangents(path, closed):
    P = np.asarray(path, float)
    if closed:
        T = np.roll(P, -1, axis=0) - np.roll(P, 1, axis=0)
    else:
        T = np.gradient(P, axis=0)
    n = np.linalg.norm(T, axis=1)
    if np.any(n == 0):
        raise DataError("The command path has repeated points (no tangent).",
                        where="path characteristics", fix="Remove duplicated path points.")
    return T / n[:, None]


def normal_plane_intersections(attained_path, points, tangents, closed: bool = False,
                               max_distance: float | None = None) -> np.ndarray:
    """Where an attained path crosses the normal planes of a command path.

    Parameters
    ----------
    attained_path : (m, 3) array_like
        One attained path (polyline, in order), m.
    points : (M, 3) array_like
        Command path points, m; the plane i passes through ``points[i]``.
    tangents : (M, 3) array_like
        Unit tangents of the command path (the plane normals).
    closed : bool
        The attained path is closed (its last point joins the first).
    max_distance : float, optional
        Ignore crossings farther than this from the command point, m (default: no limit).

    Returns
    -------
    (M, 3) array
        The crossing nearest each command point (linear interpolation); NaN where the attained
        path does not cross the plane.
    """
    A = np.asarray(attained_path, float).reshape(-1, 3)
    A = A[np.isfinite(A).all(axis=1)]
    if closed:
        A = np.vstack([A, A[:1]])
    C = np.asarray(points, float).reshape(-1, 3)
    U = np.asarray(tangents, float).reshape(-1, 3)
    out = np.full_like(C, np.nan)
    if len(A) < 2:
        return out
    s = np.einsum("mk,ik->im", A, U) - np.einsum("ik,ik->i", C, U)[:, None]  # (M, m)
    a, b = s[:, :-1], s[:, 1:]
    cross = ((a <= 0) & (b >= 0) | (a >= 0) & (b <= 0)) & (a != b)
    for i in range(len(C)):
        ks = np.flatnonzero(cross[i])
        if not ks.size:
            continue
        f = a[i, ks] / (a[i, ks] - b[i, ks])
        X = A[ks] + f[:, None] * (A[ks + 1] - A[ks])
        dist = np.linalg.norm(X - C[i], axis=1)
        j = int(np.argmin(dist))
        if max_distance is None or dist[j] <= max_distance:
            out[i] = X[j]
    return out


def _plane_points(attained_paths, commanded, closed, max_distance):
    C = np.asarray(commanded, float).reshape(-1, 3)
    if len(C) < 2:
        raise DataError("The command path needs at least 2 points.", where="path characteristics",
                        fix="give the command path as 2 or more points.")
    U = _tangents(C, closed)
    X = np.array([normal_plane_intersections(a, C, U, closed, max_distance)
                  for a in attained_paths])  # (n, M, 3)
    return C, X


def path_accuracy_at(attained_paths, commanded, closed: bool = False,
                     max_distance: float | None = None) -> dict:
    """Path accuracy AT (ISO 9283:1998 §8.2), position.

    In each plane i normal to the command path at its point i, the barycentre of the n attained
    paths' crossings is compared with the command point; AT is the largest deviation::

        AT_p = max_i √((x̄_i − x_ci)² + (ȳ_i − y_ci)² + (z̄_i − z_ci)²)

    Parameters
    ----------
    attained_paths : sequence of (m_j, 3) array_like
        The attained path of each cycle (polyline, in order), m.
    commanded : (M, 3) array_like
        The command path sampled at the evaluation planes, m.
    closed : bool
        A closed path (circle).
    max_distance : float, optional
        See :func:`normal_plane_intersections`.

    Returns
    -------
    dict
        ``AT_p`` (m), ``deviation`` (M,) m per plane, ``barycentres`` (M, 3), ``i_max``,
        ``n_cycles``; planes that no cycle crosses are NaN and left out of the maximum.
    """
    C, X = _plane_points(attained_paths, commanded, closed, max_distance)
    cnt = np.isfinite(X[..., 0]).sum(axis=0)
    if not cnt.any():
        raise DataError("No attained path crosses any normal plane of the command path.",
                        where="path_accuracy_at", fix="Check the paths are in the same frame.")
    with np.errstate(invalid="ignore"):
        bary = np.nanmean(np.where(cnt[None, :, None] > 0, X, 0.0), axis=0)
    bary[cnt == 0] = np.nan
    dev = np.linalg.norm(bary - C, axis=1)
    i = int(np.nanargmax(dev))
    return {"AT_p": float(dev[i]), "deviation": dev, "barycentres": bary, "i_max": i,
            "n_cycles": int(len(X))}


def path_repeatability_rt(attained_paths, commanded, closed: bool = False,
                          max_distance: float | None = None) -> dict:
    """Path repeatability RT (ISO 9283:1998 §8.3), position.

    In each normal plane i, the crossings' distances l_ij from their barycentre::

        RT_l = max_i (l̄_i + 3·S_li),  S_li = √(Σ_j (l_ij − l̄_i)² / (n − 1))

    For crossings scattered as a 2-D Gaussian of σ per axis in the plane, ``l`` is Rayleigh:
    ``E[l] = σ·√(π/2)``, ``S_l → σ·√(2 − π/2)``.

    Parameters
    ----------
    attained_paths : sequence of (m_j, 3) array_like
        At least two cycles.
    commanded : (M, 3) array_like
    closed : bool
    max_distance : float, optional

    Returns
    -------
    dict
        ``RT_l`` (m), ``per_plane`` (M,) m, ``i_max``, ``n_cycles``.
    """
    if len(attained_paths) < 2:
        raise DataError("Path repeatability needs at least two cycles.",
                        where="path_repeatability_rt", fix="The standard uses 10 cycles.")
    C, X = _plane_points(attained_paths, commanded, closed, max_distance)
    per = np.full(len(C), np.nan)
    for i in range(len(C)):
        x = X[:, i]
        x = x[np.isfinite(x).all(axis=1)]
        if len(x) >= 2:
            l = np.linalg.norm(x - x.mean(axis=0), axis=1)
            per[i] = l.mean() + 3 * l.std(ddof=1)
    if not np.isfinite(per).any():
        raise DataError("No normal plane is crossed by two cycles.",
                        where="path_repeatability_rt", fix="Check the paths.")
    i = int(np.nanargmax(per))
    return {"RT_l": float(per[i]), "per_plane": per, "i_max": i, "n_cycles": int(len(X))}
