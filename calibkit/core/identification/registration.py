"""Closed-form start of the frames: instrument2base and the target offsets on the nominal
kinematics (linear least squares, then alternating Kabsch and offsets)."""

from __future__ import annotations

import numpy as np

from calibkit.core import se3


def closed_form_registration(tool2base: np.ndarray, points: np.ndarray, max_iter: int = 50):
    """Closed-form start of the frames: instrument2base and target offsets, nominal kinematics.

    ``R·m_ik + p = R_i·t_k + p_i`` is linear in the entries of R (as a general 3×3 matrix), p
    and the offsets t_k: one linear least-squares solve, R projected onto SO(3), then
    alternating Kabsch (measured points onto the predicted target points) and the linear
    least-squares offsets until the cost settles (a few rounds; measured points on a plane or
    a line leave the general matrix undetermined, and the alternation then starts from
    offsets at 0, the flange origin).

    Parameters
    ----------
    tool2base : (N, 4, 4) array
    points : (N, K, 3) array, instrument frame
    max_iter : int
        Alternation rounds at most.

    Returns
    -------
    instrument2base : (4, 4) array
    target2tool : (K, 3) array
    """
    Rt, pt = tool2base[:, :3, :3], tool2base[:, :3, 3]
    N, K = points.shape[:2]
    t_k = np.zeros((K, 3))
    # rows (i, k, axis a): Σ_b m_ikb R_ab + p_a − (R_i t_k)_a = p_ia
    A = np.zeros((N, K, 3, 12 + 3 * K))
    for a in range(3):
        A[:, :, a, 3 * a:3 * a + 3] = points
        A[:, :, a, 9 + a] = 1.0
    for k in range(K):
        A[:, k, :, 12 + 3 * k:15 + 3 * k] = -Rt
    A = A.reshape(3 * N * K, -1)
    b = np.broadcast_to(pt[:, None, :], (N, K, 3)).reshape(-1)
    scale = np.linalg.norm(A, axis=0) + 1e-300
    sol, _, rank, sv = np.linalg.lstsq(A / scale, b, rcond=None)
    if rank == A.shape[1] and sv[-1] > 1e-8 * sv[0]:
        t_k = (sol / scale)[12:].reshape(K, 3)
    src = points.reshape(-1, 3)
    prev = np.inf
    for _ in range(max(1, max_iter)):
        dst = (np.einsum("nij,kj->nki", Rt, t_k) + pt[:, None, :]).reshape(-1, 3)
        T = se3.kabsch(src, dst)
        meas_b = points @ T[:3, :3].T + T[:3, 3]
        t_k = np.einsum("nji,nkj->kni", Rt, meas_b - pt[:, None, :]).mean(axis=1)
        r = meas_b - (np.einsum("nij,kj->nki", Rt, t_k) + pt[:, None, :])
        cost = float(np.sum(r * r))
        if prev - cost <= 1e-9 * max(cost, 1e-30) + 1e-18:
            break
        prev = cost
    return T, t_k
