"""The visiting order of a plan: short moves that stay free of collision.

:func:`order_for_travel` orders the poses by nearest neighbour in joint-move time (the largest
joint motion, max |Δq|), and avoids a move whose joint-space straight line (a movej) collides
when another near neighbour is free (:func:`path_is_free`: floor and self-collision of
:class:`~calibkit.core.feasibility.CollisionModel`, sampled along the move). ``_move_time``
is a trapezoidal-profile estimate of a move's duration for the plan's running time.

Units: joint positions rad / m, speed rad/s, acceleration rad/s², time s.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.feasibility import _OK, CollisionModel


def path_is_free(collision: CollisionModel, q_from, q_to, step: float = 0.05) -> bool:
    """Whether the joint-space straight line (a movej) from q_from to q_to is collision-free.

    Sampled every ``step`` rad of the largest joint motion (floor and self-collision only).
    """
    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    k = max(2, int(np.ceil(np.max(np.abs(q_to - q_from)) / step)) + 1)
    s = np.linspace(0, 1, k)[:, None]
    return bool(np.all(collision.check(q_from + s * (q_to - q_from)) == _OK))


def order_for_travel(q, collision: CollisionModel | None = None, start=None,
                     approach_offset: float = 0.0) -> tuple[np.ndarray, list[str]]:
    """Visit order with short moves: nearest neighbour in joint-move time (max |Δq|).

    Moves whose joint-space path collides (sampled, see :func:`path_is_free`) are avoided when
    another neighbour is free; the pre-position ``q - approach_offset`` is included.

    Parameters
    ----------
    q : (N, n) array
    collision : CollisionModel, optional
        Checks the moves when given.
    start : (n,) array, optional
        Where the robot starts (default: the first pose).
    approach_offset : float
        Unidirectional approach offset of the pre-positions, rad / m.

    Returns
    -------
    order : (N,) int array
    warnings : list of str
        Moves no free neighbour could replace.
    """
    q = np.asarray(q, float)
    N = len(q)
    left = list(range(N))
    cur = q[0] if start is None else np.asarray(start, float)
    order, warnings = [], []
    while left:
        d = np.max(np.abs(q[left] - cur), axis=1)
        ranked = [left[i] for i in np.argsort(d, kind="stable")]
        pick = ranked[0]
        if collision is not None and (order or start is not None):
            for cand in ranked[:10]:
                if path_is_free(collision, cur, q[cand] - approach_offset):
                    pick = cand
                    break
            else:
                warnings.append(f"the move to pose {pick} may collide (no free neighbour among "
                                "the 10 nearest)")
        order.append(pick)
        left.remove(pick)
        cur = q[pick]
    return np.array(order, int), warnings


def _move_time(dq, v=1.0, a=2.0):
    d = np.max(np.abs(dq), axis=-1)
    return np.where(d > v * v / a, d / v + v / a, 2.0 * np.sqrt(d / a))
