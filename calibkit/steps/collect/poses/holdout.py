"""Validation poses: a hold-out set that never overlaps the fitting plan, and the ISO cube.

:func:`holdout_poses` draws feasible poses (the same checks as the plan) at least
``min_distance`` (Euclidean joint-space distance) from every fitting pose, so a validation can
never re-measure a fitting pose. :func:`iso_cube_points` and :func:`iso_cube_poses` put target
point 1 on the ISO 9283 §6.2 measurement points P1–P5 of a test cube at one tool orientation
(nominal inverse kinematics).

Shapes and units: joint positions (N, n) rad / m, distances rad, cube points (5, 3) m in the
base frame.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import CalibkitError
from calibkit.core.kinematics import KinematicModel
from calibkit.core.feasibility import CollisionModel, _rng, candidate_poses, check_poses


def min_joint_distance(a, b) -> np.ndarray:
    """For each pose of ``a`` (N, n), the Euclidean joint-space distance to the nearest of ``b``."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    out = np.empty(len(a))
    for s in range(0, len(a), 2048):
        out[s:s + 2048] = np.linalg.norm(a[s:s + 2048, None] - b[None], axis=2).min(axis=1)
    return out


def holdout_poses(model: KinematicModel, instrument, fit_q, n: int = 200, rng=None, *,
                  min_distance: float = 0.3, collision: CollisionModel | None = None,
                  **candidate_kw) -> np.ndarray:
    """Random hold-out validation poses that never overlap the fitting plan.

    Every returned pose is feasible (limits, collision, sight — the same checks as the plan)
    and at least ``min_distance`` (Euclidean joint-space distance, rad) from every fitting pose
    and from the other hold-out poses' duplicates, so a validation can never re-measure a
    fitting pose.

    Parameters
    ----------
    model, instrument
        As for :func:`plan_poses`.
    fit_q : (N, n) array
        The fitting plan.
    n : int
    rng : numpy.random.Generator or int
        Use a different stream from the plan's candidates.
    min_distance : float
        rad.
    collision : CollisionModel, optional
    **candidate_kw
        Passed to :func:`candidate_poses`.

    Returns
    -------
    (n, n_joints) array
    """
    rng = _rng(rng)
    fit_q = np.atleast_2d(np.asarray(fit_q, float))
    out = np.zeros((0, model.n_joints))
    for _ in range(20):
        c = candidate_poses(model, instrument, max(2 * (n - len(out)), 50), rng,
                            collision=collision, **candidate_kw).q
        c = c[min_joint_distance(c, fit_q) >= min_distance]
        out = np.concatenate([out, c])[:n]
        if len(out) == n:
            return out
    raise CalibkitError(f"Could not find {n} hold-out poses {min_distance} rad away from the "
                        "plan.", where="holdout_poses", fix="Lower min_distance or n.")


def iso_cube_points(center, side: float) -> np.ndarray:
    """ISO 9283 §6.2 measurement points P1–P5 on the cube's diagonal plane, (5, 3) m.

    The cube (axis-aligned in the base frame, centre ``center``, edge ``side``) is cut by the
    plane through its edges C1–C2 (bottom, y = −a/2) and C7–C8 (top, y = +a/2); P1 is the
    centre and P2–P5 lie on the plane's diagonals at 10 % of the diagonal length from the
    corners (``P = centre + 0.8 · (corner − centre)``).
    """
    c = np.asarray(center, float).reshape(3)
    h = side / 2.0
    corners = np.array([[-h, -h, -h], [h, -h, -h], [h, h, h], [-h, h, h]])
    return np.vstack([c, c + 0.8 * corners])


def iso_cube_poses(model: KinematicModel, instrument, center, side: float, q_seed, *,
                   collision: CollisionModel | None = None, check: bool = True,
                   **check_kw) -> np.ndarray:
    """Joint positions that put target point 1 on the ISO 9283 cube points, same orientation.

    The tool keeps the orientation it has at the seed pose (a well-conditioned pose whose
    target faces the instrument, e.g. a candidate near the cube centre); the nominal inverse
    kinematics (:func:`calibkit.core.compensate.inverse_kinematics`) is seeded there and the
    solutions are wrapped to the seed's turn. Several seeds are tried in order until all five
    poses are reachable and (with ``check``) pass :func:`check_poses`.

    Parameters
    ----------
    model, instrument
    center : (3,) array_like
        Cube centre in the base frame, m.
    side : float
        Cube edge, m.
    q_seed : (n,) or (S, n) array_like
        Seed pose(s), rad / m.
    collision : CollisionModel, optional
    check : bool
        Refuse poses that fail :func:`check_poses`.
    **check_kw
        Margins for :func:`check_poses`.

    Returns
    -------
    (5, n) array, rad / m — P1..P5.
    """
    from calibkit.core.compensate import inverse_kinematics

    seeds = np.atleast_2d(np.asarray(q_seed, float))
    pts = iso_cube_points(center, side)
    t = instrument.target_offset[0]
    rev = np.array([tp == "revolute" for tp in model.joint_types])
    why_not = []
    for k, seed in enumerate(seeds):
        s0 = seed[None]
        sv = np.linalg.svd(model.joint_jacobian(s0)[0], compute_uv=False)
        if sv[-1] < 0.02 * sv[0]:
            why_not.append(f"seed {k}: close to a singularity (smallest singular value "
                           f"{sv[-1] / sv[0]:.1e} of the largest)")
            continue
        T0 = model.fk(s0)[0]
        T = np.repeat(T0[None], 5, axis=0)
        T[:, :3, 3] = pts - T0[:3, :3] @ t
        q, ok = inverse_kinematics(model, T, np.repeat(s0, 5, axis=0), max_iter=100)
        q[:, rev] = s0[:, rev] + (q[:, rev] - s0[:, rev] + np.pi) % (2 * np.pi) - np.pi
        if not ok.all():
            why_not.append(f"seed {k}: points {(np.flatnonzero(~ok) + 1).tolist()} out of reach")
            continue
        if check:
            why = check_poses(model, q, instrument, collision, **check_kw)
            bad = [f"P{i + 1} {w}" for i, w in enumerate(why) if w != "ok"]
            if bad:
                why_not.append(f"seed {k}: {', '.join(bad)}")
                continue
        return q
    raise CalibkitError(f"No feasible ISO cube poses ({'; '.join(why_not[:5])}).",
                        where="iso_cube_poses",
                        fix="Use a smaller cube, another centre, or more / other seed poses "
                            "(well-conditioned, target facing the instrument).")
