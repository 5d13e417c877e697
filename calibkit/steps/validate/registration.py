"""Registration of an instrument to the robot base from tool poses and measured target poses.

:func:`register_pose` solves ``tool2base_i · target2tool = instrument2base ·
target2instrument_i`` (the AX = YB problem) in closed-form steps — with orientations (a 6-DoF
probe), or from positions alone — for validations on data whose instrument was not registered
by an identification (the IPA ISO cubes, :mod:`~calibkit.steps.validate.ipa_cubes`).

Shapes and units: tool poses (N, 4, 4), points (N, 3) m, rotations (N, 3, 3); RMS in mm and deg.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import DataError


def register_pose(tool2base, points, rotations=None, iterations: int = 30,
                  min_spread: float = 1e-4) -> dict:
    """Register an instrument to the robot base from tool poses and measured target poses.

    Solves ``tool2base_i · target2tool = instrument2base · target2instrument_i`` (the AX = YB
    problem) in closed-form steps: with orientations (6-DoF probe), the rotations by
    alternating chordal means, then both translations by one linear least-squares solve; with
    positions only, alternating Kabsch (instrument frame) and linear least squares (target
    offset) — which needs varied tool orientations to fix the offset. With orientations, a
    direction of the target offset that the tool orientations leave undetermined (a probe that
    always faces the tracker: its offset along the tool z axis and the instrument position
    trade off exactly) is set to zero (truncated SVD, singular values² / N below
    ``min_spread``, about 0.6° RMS of orientation change): it changes no residual, but keeps
    registrations on different subsets in the same frame; it is reported.

    Parameters
    ----------
    tool2base : (N, 4, 4) array_like
        Tool poses from the robot model (nominal or calibrated).
    points : (N, 3) array_like
        Measured target positions in the instrument frame, m.
    rotations : (N, 3, 3) array_like, optional
        Measured target orientations (target2instrument).

    Returns
    -------
    dict
        ``instrument2base`` (4, 4), ``target2tool`` (4, 4) (rotation identity without
        orientations), ``rms_mm`` (position residual), ``rot_rms_deg`` (or None),
        ``undetermined`` (k, 3) tool-frame directions of the offset set to zero.
    """
    from scipy.spatial.transform import Rotation

    T = np.asarray(tool2base, float).reshape(-1, 4, 4)
    p = np.asarray(points, float).reshape(-1, 3)
    ok = np.isfinite(p).all(axis=1) & np.isfinite(T).all(axis=(1, 2))
    if rotations is not None:
        Rm = np.asarray(rotations, float).reshape(-1, 3, 3)
        ok &= np.isfinite(Rm).all(axis=(1, 2))
        Rm = Rm[ok]
    T, p = T[ok], p[ok]
    if len(T) < 4:
        raise DataError(f"Registration needs at least 4 poses, got {len(T)}.",
                        where="register_pose", fix="Measure more poses.")
    Rf, pf = T[:, :3, :3], T[:, :3, 3]

    def kabsch(a, b):  # R, t minimising |R a + t - b|
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        R = Rotation.align_vectors(b - cb, a - ca)[0].as_matrix()
        return R, cb - R @ ca

    def chordal_mean(Rs):  # the rotation nearest the mean matrix (chordal L2 mean)
        U, _, Vt = np.linalg.svd(Rs.sum(axis=0))
        return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt

    RY, tY = kabsch(p, pf)
    RX = np.eye(3)
    undetermined = np.zeros((0, 3))
    if rotations is not None:
        RmT = np.swapaxes(Rm, 1, 2)
        for _ in range(iterations):
            RX = chordal_mean(np.swapaxes(Rf, 1, 2) @ RY @ Rm)
            RY_new = chordal_mean(Rf @ RX @ RmT)
            done = np.abs(RY_new - RY).max() < 1e-13
            RY = RY_new
            if done:
                break
        # R_f t_X − t_Y = R_Y p_m − p_f; t_Y eliminated (it is the mean), then t_X by a
        # truncated SVD: directions the tool orientations leave undetermined get t_X = 0
        b = p @ RY.T - pf
        Rc = Rf - Rf.mean(axis=0)
        A = Rc.reshape(-1, 3)
        U, s, Vt = np.linalg.svd(A, full_matrices=False)
        keep = s ** 2 / len(T) > min_spread
        tX = Vt[keep].T @ ((U[:, keep].T @ (b - b.mean(axis=0)).reshape(-1)) / s[keep])
        tY = (np.einsum("nij,j->ni", Rf, tX) - b).mean(axis=0)
        undetermined = Vt[~keep]
    else:
        tX = np.zeros(3)
        for _ in range(iterations):
            RY, tY = kabsch(p, np.einsum("nij,j->ni", Rf, tX) + pf)
            A = Rf.reshape(-1, 3)
            tX = np.linalg.lstsq(A, (p @ RY.T + tY - pf).reshape(-1), rcond=None)[0]
    Y, X = np.eye(4), np.eye(4)
    Y[:3, :3], Y[:3, 3] = RY, tY
    X[:3, :3], X[:3, 3] = RX, tX
    e = np.einsum("nij,j->ni", Rf, tX) + pf - (p @ RY.T + tY)
    out = {"instrument2base": Y, "target2tool": X,
           "rms_mm": float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))) * 1e3), "rot_rms_deg": None,
           "undetermined": undetermined}
    if rotations is not None:
        er = Rotation.from_matrix(Rf @ RX @ np.swapaxes(RY @ Rm, 1, 2)).magnitude()
        out["rot_rms_deg"] = float(np.degrees(np.sqrt(np.mean(er ** 2))))
    return out
