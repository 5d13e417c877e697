"""The virtual cell's truth, for grading a training course (:mod:`calibkit.workflow.course.grading`).

Only the trainer's grading reads this: it rebuilds the trainee's virtual cell (its sealed seed
and faults, then the mastering corrections the trainee entered) and returns what the steps
were meant to find — the true TCP, payload and camera mount — and the true position error of
the trainee's calibrated model.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cell_truth", "kinematic_error_mm"]


def _kabsch(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Residuals of Q fitted rigidly onto P, (N, 3) each."""
    pc, qc = P.mean(0), Q.mean(0)
    U, _, Vt = np.linalg.svd((Q - qc).T @ (P - pc))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return (Q - qc) @ R.T + pc - P


def kinematic_error_mm(cell, n_poses: int = 60, seed: int = 0) -> dict | None:
    """True position error of the cell's calibrated model (step 04), mm.

    On ``n_poses`` random reachable poses of the warm virtual robot (as the trainee left its
    mastering; approached from below, as the measurements were), the identified target point (step 04's ``target2tool``) predicted by the
    calibrated model from the joint readings against the true target point, after the best
    rigid alignment (the base frame is not observable by a tracker: the identification puts it
    in ``instrument2base``). Also the nominal model's, for scale.

    Returns
    -------
    dict or None
        ``rms_mm``, ``max_mm``, ``nominal_rms_mm``; None without a step 04 result.
    """
    from calibkit.calibrated import calibration
    from calibkit.core.identification.compliance import gravity_torques
    from calibkit.workflow.virtual.collect import open_plain

    cal = calibration(cell)
    if cal is None:
        return None
    vcell = open_plain(cell)
    vcell.warm_up()
    q_cmd = vcell.random_reachable_poses(n_poses, rng=np.random.default_rng([seed, 404]))
    p_tool = np.asarray(cal.data["target2tool"], float).reshape(-1, 3)[0]  # first target, m
    t2t = np.asarray(vcell.tracker.target2tool, float)
    p_true_tool = t2t[:3, 3] if t2t.shape == (4, 4) else t2t.reshape(-1, 3)[0]
    true, pred, nom = [], [], []
    nominal = cell.model()
    for q in q_cmd:
        vcell.robot.move_to(np.clip(q - vcell.approach_offset, vcell.model.lower,
                                    vcell.model.upper))  # unidirectional, as measured
        qa = vcell.robot.move_to(q)
        r = vcell.robot.reading()
        T = vcell.robot.true_tool2base(qa)
        true.append(T[:3, :3] @ p_true_tool + T[:3, 3])
        re = r if cal.compliance is None else r + cal.compliance * gravity_torques(
            cal.model, r[None])[0]  # the gravity sag the calibration models (nothing mounted)
        C = np.asarray(cal.model.fk(re)).reshape(-1, 4, 4)[0]
        pred.append(C[:3, :3] @ p_tool + C[:3, 3])
        N = np.asarray(nominal.fk(r)).reshape(-1, 4, 4)[0]
        nom.append(N[:3, :3] @ p_tool + N[:3, 3])
    true, pred, nom = map(np.asarray, (true, pred, nom))
    e = np.linalg.norm(_kabsch(true, pred), axis=1) * 1e3
    en = np.linalg.norm(_kabsch(true, nom), axis=1) * 1e3
    return {"rms_mm": float(np.sqrt(np.mean(e ** 2))), "max_mm": float(e.max()),
            "nominal_rms_mm": float(np.sqrt(np.mean(en ** 2)))}


def cell_truth(cell) -> dict:
    """What the steps of a virtual cell were meant to find.

    Returns
    -------
    dict
        ``tcp_xyz_mm`` (3,) in the flange frame, ``mass_kg``, ``com_mm`` (3,) in the tool frame,
        ``cam2flange`` (4, 4) of the eye-in-hand camera, m (None if the rig cannot be built).
    """
    from calibkit.sim.tool import true_tool

    tool = true_tool(cell.virtual_seed)
    out = {"tcp_xyz_mm": np.asarray(tool["tcp_xyz_mm"], float),
           "mass_kg": float(tool["mass_kg"]), "com_mm": np.asarray(tool["com"], float) * 1e3,
           "cam2flange": None}
    if cell.has_result("07_handeye"):
        from calibkit.steps.handeye.config import board_for_cell, setup_for_cell
        from calibkit.sim.camera import default_intrinsics, make_rig
        from calibkit.workflow.virtual.collect import open_plain

        d = cell.read_result("07_handeye").data
        setup = setup_for_cell(cell, None)
        vcell = open_plain(cell)
        intr = d.get("intrinsics") or {}
        size = (int(intr.get("width", 640)), int(intr.get("height", 480)))
        rig = make_rig(vcell, setup, board=board_for_cell(cell, required=False),
                       intrinsics=default_intrinsics(*size))
        out["cam2flange"] = np.asarray(rig.X_true, float)
        out["setup"] = setup
    return out


#: Largest tracker-to-base distance of a course cell, m: the tracker placed as the guide says
#: (within ~3 m of the robot), so that its MPE at the farthest target stays 10× below the
#: accuracy goal (the 03 collect checklist's instrument check).
MAX_TRACKER_DISTANCE_M = 3.0


def usable_seed(robot: str, seed: int) -> bool:
    """Whether the virtual cell of ``seed`` places its tracker within
    :data:`MAX_TRACKER_DISTANCE_M` of the robot base (``calibkit course new`` draws seeds
    until one is)."""
    from calibkit.core.kinematics import load_model
    from calibkit.sim import VirtualCell

    v = VirtualCell(load_model(robot), seed=int(seed))
    return float(np.linalg.norm(v.tracker.tracker2base[:3, 3])) <= MAX_TRACKER_DISTANCE_M
