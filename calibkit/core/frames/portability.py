"""The "re-teach only the work object" demonstration on a fixture that can be moved.

:func:`portability_check`: points taught in a work object on a fixture, the fixture moved, the
points driven with the old work object and with the one re-taught by three touches; the true
tip is compared with the moved fixture's true features (a simulation can see them: the
virtual operator uses it). :func:`portability_from_touches`: the same judged from touches only,
as on a real cell (the features touched again after the move).

Units: points (K, 3) m in the base frame; errors reported in mm.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core import se3
from calibkit.core.errors import DataError


def portability_check(teach_wobj, touch, land, fixture, moved) -> dict:
    """Re-teach only the work object and check every taught point comes back.

    The program's points are taught by touching the fixture's features and stored in the work
    object taught on ``fixture``. The fixture is then moved; the points are driven to (a) with the
    old work object and (b) with the work object re-taught by three touches on the moved fixture.
    The true tip is compared with the true features of the moved fixture.

    Parameters
    ----------
    teach_wobj : callable(fixture) -> FrameEstimate
        Touches the fixture's three marks and returns ``wobj2base`` (e.g.
        :meth:`calibkit.sim.touch.TouchOperator.teach_wobj`).
    touch : callable((K, 3) true points in base) -> (K, 3) taught points in base
        Touches each point and returns the controller's TCP position (model and TCP) there.
    land : callable((K, 3) points in base) -> (K, 3) true tip positions in base
        Drives the robot's TCP to the given points (through the controller's model and TCP) and
        returns where the true tip lands (e.g. :meth:`calibkit.sim.touch.TouchOperator.land`).
    fixture, moved : calibkit.sim.touch.VirtualFixture
        Before and after the move (anything with ``features_in_base()``, (K, 3) m).

    Returns
    -------
    dict
        ``before_mm`` (K,): landing error on the original fixture; ``not_reteached_mm`` (K,):
        after the move with the old work object; ``reteached_mm`` (K,): after re-teaching only the
        work object; their maxima ``*_max_mm``; ``program_wobj_m`` (K, 3) the program points in the
        work object; ``wobj_before`` / ``wobj_after`` (FrameEstimate); ``shift_mm`` and
        ``angle_deg`` of the move as the two work objects see it.
    """
    w0 = teach_wobj(fixture)
    truth0 = fixture.features_in_base()
    taught = np.asarray(touch(truth0), float)
    inv0 = se3.inverse(w0.T)
    prog = taught @ inv0[:3, :3].T + inv0[:3, 3]  # program points, work-object coordinates

    def in_base(w):
        return prog @ w.T[:3, :3].T + w.T[:3, 3]

    before = np.linalg.norm(land(in_base(w0)) - truth0, axis=1)
    truth1 = moved.features_in_base()
    stale = np.linalg.norm(land(in_base(w0)) - truth1, axis=1)
    w1 = teach_wobj(moved)
    after = np.linalg.norm(land(in_base(w1)) - truth1, axis=1)
    d = inv0 @ w1.T
    return {"before_mm": before * 1e3, "not_reteached_mm": stale * 1e3,
            "reteached_mm": after * 1e3, "before_max_mm": float(before.max() * 1e3),
            "not_reteached_max_mm": float(stale.max() * 1e3),
            "reteached_max_mm": float(after.max() * 1e3), "program_wobj_m": prog,
            "wobj_before": w0, "wobj_after": w1,
            "shift_mm": float(np.linalg.norm(w1.T[:3, 3] - w0.T[:3, 3]) * 1e3),
            "angle_deg": float(np.degrees(np.linalg.norm(
                Rotation.from_matrix(d[:3, :3]).as_rotvec())))}


def portability_from_touches(wobj_before, wobj_after, program_wobj, taught, check) -> dict:
    """Re-teaching only the work object, judged from touches (what a real cell can measure).

    The program points were taught by touching the fixture's features (``taught``, base) and
    stored in the work object ``wobj_before``; the fixture moved, the work object was re-taught
    (``wobj_after``) and the features were touched again (``check``, base). The program run with
    the old work object misses the moved features by ``not_reteached_mm``; with the re-taught one
    by ``reteached_mm`` (jog and robot error of two touches and of the 3-point frames).

    Parameters
    ----------
    wobj_before, wobj_after : FrameEstimate
        ``wobj2base`` before and after the move.
    program_wobj : (K, 3) array_like
        The program points in the work object, m.
    taught, check : (K, 3) array_like
        The features as touched before and after the move (controller's TCP positions), m.

    Returns
    -------
    dict
        ``not_reteached_mm``, ``reteached_mm`` (K,), their maxima ``*_max_mm``, ``moved_mm``
        (K,) how far each feature moved, ``program_wobj_m``, ``wobj_before`` / ``wobj_after``,
        ``shift_mm`` and ``angle_deg`` of the move as the two work objects see it.
    """
    prog = np.asarray(program_wobj, float).reshape(-1, 3)
    check = np.asarray(check, float).reshape(-1, 3)
    taught = np.asarray(taught, float).reshape(-1, 3)
    if len(check) != len(prog) or len(taught) != len(prog):
        raise DataError(f"{len(prog)} program points but {len(taught)} taught and {len(check)} "
                        "re-touched features.", where="portability_from_touches",
                        fix="touch the same features, in the same order, before and after.")

    def in_base(w):
        return prog @ w.T[:3, :3].T + w.T[:3, 3]

    stale = np.linalg.norm(in_base(wobj_before) - check, axis=1)
    after = np.linalg.norm(in_base(wobj_after) - check, axis=1)
    d = se3.inverse(wobj_before.T) @ wobj_after.T
    return {"moved_mm": np.linalg.norm(check - taught, axis=1) * 1e3,
            "not_reteached_mm": stale * 1e3, "reteached_mm": after * 1e3,
            "not_reteached_max_mm": float(stale.max() * 1e3),
            "reteached_max_mm": float(after.max() * 1e3), "program_wobj_m": prog,
            "wobj_before": wobj_before, "wobj_after": wobj_after,
            "shift_mm": float(np.linalg.norm(wobj_after.T[:3, 3] - wobj_before.T[:3, 3]) * 1e3),
            "angle_deg": float(np.degrees(np.linalg.norm(
                Rotation.from_matrix(d[:3, :3]).as_rotvec())))}
