"""Observability of identification parameters: indices, rank-revealing QR, covariance.

The identification Jacobian is scaled column-wise to unit norm before any of this, so that
parameters in metres and radians are compared on their effect, not their units.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg



def scale_columns(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale each column of ``J`` (M, P) to unit 2-norm; zero columns keep scale 1.

    Returns
    -------
    Js : (M, P) array
    scale : (P,) array, ``Js = J / scale``
    """
    scale = np.linalg.norm(J, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    return J / scale, scale


def observability_indices(singular_values: np.ndarray, n_poses: int) -> dict[str, float]:
    """Observability indices O1–O5 of a scaled identification Jacobian.

    Definitions as compared in Sun & Hollerbach, "Observability index selection for robot
    calibration", ICRA 2008, with σ_1 ≥ … ≥ σ_L the singular values and m the number of poses:

    - O1 = (σ_1 ··· σ_L)^(1/L) / √m  (Borm & Menq 1991; D-optimality)
    - O2 = σ_L / σ_1  (Driels & Pathre 1990; inverse condition number)
    - O3 = σ_L  (Nahvi et al. 1994; minimum singular value, E-optimality)
    - O4 = σ_L² / σ_1  (Nahvi & Hollerbach 1996; noise amplification index)
    - O5 = 1 / Σ 1/σ_i  (Sun & Hollerbach 2008)

    Parameters
    ----------
    singular_values : (L,) array
    n_poses : int

    Returns
    -------
    dict with keys ``O1`` … ``O5``
    """
    s = np.sort(np.asarray(singular_values, float))[::-1]
    if s.size == 0 or s[-1] <= 0:
        return {k: 0.0 for k in ("O1", "O2", "O3", "O4", "O5")}
    return {
        "O1": float(np.exp(np.mean(np.log(s))) / np.sqrt(n_poses)),
        "O2": float(s[-1] / s[0]),
        "O3": float(s[-1]),
        "O4": float(s[-1] ** 2 / s[0]),
        "O5": float(1.0 / np.sum(1.0 / s)),
    }


def identifiable_subset(J: np.ndarray, names: list[str], rtol: float = 1e-6,
                        always_keep=None, describe=None, magnitude=None,
                        min_effect: float = 1e-6) -> tuple[np.ndarray, dict[str, str]]:
    """Choose the identifiable parameters by QR with column pivoting of the scaled Jacobian.

    Columns in ``always_keep`` (e.g. the instrument frame and target offsets, which must be
    estimated anyway) are projected out first; the others are then pivoted greedily: column k
    is kept while the norm of what it adds, beyond the kept columns, exceeds ``rtol`` (columns
    are scaled to unit norm, so ``rtol`` is the sine of its angle to their span).

    Parameters
    ----------
    J : (M, P) array
        Identification Jacobian (any units).
    names : list of str, length P
    rtol : float
    always_keep : (P,) bool array, optional
    describe : callable(name) -> str, optional
        Human-readable name of a parameter, for the reasons.
    magnitude : (P,) array, optional
        A plausible size of each parameter (1 for m and rad; e.g. 1e-5 for a compliance in
        rad/(N·m)). A column whose effect ``|J_k| · magnitude_k`` is below ``min_effect`` (in
        units of the weighted residual, i.e. of the measurement noise) has no effect: scaling
        it to unit norm would otherwise turn round-off into a parameter.
    min_effect : float

    Returns
    -------
    keep : (P,) bool array
    removed : dict name -> reason, e.g. ``"θ-offset of joint j1: same effect as instrument
        frame rotation about z"`` — naming the kept parameters whose combination reproduces it.
    """
    describe = describe or (lambda n: n)
    P = J.shape[1]
    always = np.zeros(P, bool) if always_keep is None else np.asarray(always_keep, bool)
    Js, _ = scale_columns(J)
    mag = np.ones(P) if magnitude is None else np.asarray(magnitude, float)
    zero = np.linalg.norm(J, axis=0) * mag < min_effect
    keep = always & ~zero
    cand = np.flatnonzero(~always & ~zero)
    G = Js[:, cand]
    if keep.any():
        Qf, _ = np.linalg.qr(Js[:, keep])
        G = G - Qf @ (Qf.T @ G)
    if cand.size:
        _, R, piv = scipy.linalg.qr(G, mode="economic", pivoting=True)
        diag = np.abs(np.diag(R))
        for k in range(diag.size):
            if diag[k] > rtol:
                keep[cand[piv[k]]] = True
    removed = {}
    kept_idx = np.flatnonzero(keep)
    dependent = np.flatnonzero(~keep & ~zero)
    coefs = (np.linalg.lstsq(Js[:, kept_idx], Js[:, dependent], rcond=None)[0]
             if dependent.size else np.zeros((kept_idx.size, 0)))
    for k in np.flatnonzero(~keep):
        if zero[k]:
            removed[names[k]] = f"{describe(names[k])}: has no effect on the measurements"
            continue
        coef = coefs[:, int(np.flatnonzero(dependent == k)[0])]
        order = np.argsort(-np.abs(coef))
        big = [kept_idx[o] for o in order[:3] if abs(coef[o]) > 0.2 * np.abs(coef).max()]
        who = ", ".join(describe(names[j]) for j in big)
        removed[names[k]] = (f"{describe(names[k])}: same effect as {who}" if who else
                             f"{describe(names[k])}: not observable from these poses")
    return keep, removed


def covariance(J: np.ndarray, residual: np.ndarray, n_fixed: int = 0) -> tuple[np.ndarray, float]:
    """Parameter covariance ``σ̂² (JᵀJ)⁻¹`` of a weighted least-squares fit.

    Parameters
    ----------
    J : (M, P) array
        Weighted Jacobian at the solution.
    residual : (M,) array
        Weighted residuals at the solution.

    Returns
    -------
    cov : (P, P) array
    sigma2 : float, the a-posteriori variance factor (1 when the weights are right)
    """
    M, P = J.shape
    dof = max(M - P - n_fixed, 1)
    sigma2 = float(residual @ residual / dof)
    Js, scale = scale_columns(J)
    inv = np.linalg.pinv(Js.T @ Js)
    cov = sigma2 * inv / np.outer(scale, scale)
    return cov, sigma2


def correlated_pairs(cov: np.ndarray, names: list[str], threshold: float = 0.9):
    """Pairs of parameters with |ρ| above ``threshold``: list of (name_a, name_b, ρ)."""
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = cov / np.outer(sd, sd)
    out = []
    P = len(names)
    for i in range(P):
        for j in range(i + 1, P):
            if np.isfinite(rho[i, j]) and abs(rho[i, j]) > threshold:
                out.append((names[i], names[j], float(rho[i, j])))
    return out


def select_by_press(J: np.ndarray, residual: np.ndarray, pose_of_row: np.ndarray,
                    keep: np.ndarray, always_keep: np.ndarray, names: list[str],
                    tol: float = 1e-4) -> tuple[np.ndarray, list[tuple[str, float]], int]:
    """Forward selection of parameters by the leave-one-pose-out prediction error (PRESS).

    "Identifiable" (:func:`identifiable_subset`) is not "worth fitting": with few poses a
    parameter whose effect is small against the model's residual level fits noise and
    unmodelled error, and the calibration predicts new poses worse. This is stepwise regression
    on the linearised problem at the start point: starting from the ``always_keep`` columns (the
    instrument frame and target offsets), add the parameter that most lowers PRESS, the
    leave-one-pose-out error predicted in closed form from the hat matrix (for pose i with
    residual block e_i and hat block H_ii: e_i,loo = (I − H_ii)⁻¹ e_i), until every candidate
    has been added; keep the set with the lowest PRESS along the path. Only the training poses
    are used. Written here because no maintained library does grouped (per-pose) PRESS on a
    given Jacobian.

    Parameters
    ----------
    J : (M, P) array
        Weighted identification Jacobian at the start point.
    residual : (M,) array
        Weighted residuals at the start point (after the frames-only fit).
    pose_of_row : (M,) int array
        The pose each residual row belongs to; every pose must own the same number of rows.
    keep : (P,) bool array
        Identifiable parameters (candidates are ``keep & ~always_keep``).
    always_keep : (P,) bool array
    names : list of str, length P
    tol : float
        A candidate is skipped while the sine of its angle to the chosen columns is below this.

    Returns
    -------
    chosen : (P,) bool array
        ``always_keep`` columns plus the selected ones.
    path : list of (name, press_rms)
        The forward path, starting with ``("", PRESS of always_keep alone)``; ``press_rms`` is
        the RMS over poses of the norm of the left-out weighted residual block (units of σ).
    n_chosen : int
        How many of ``path[1:]`` are in ``chosen``.
    """
    M, P = J.shape
    order = np.argsort(pose_of_row, kind="stable")
    counts = np.bincount(pose_of_row)
    counts = counts[counts > 0]
    if counts.min() != counts.max():
        raise ValueError("every pose must own the same number of residual rows")
    n, b = counts.size, int(counts[0])
    A, _ = scale_columns(J[order])
    e = residual[order].copy()
    base = np.flatnonzero(always_keep & keep)
    Q = np.linalg.qr(A[:, base])[0] if base.size else np.zeros((M, 0))
    e -= Q @ (Q.T @ e)
    Qb = Q.reshape(n, b, -1)
    H = np.einsum("nik,njk->nij", Qb, Qb)
    eye = np.eye(b)

    def press(Hb, eb):
        """PRESS RMS for hat blocks Hb (..., n, b, b) and residual blocks eb (..., n, b)."""
        IH = eye - Hb
        # eigenvalues of I − H lie in [0, 1], so det ≤ the smallest: near 0, one pose alone
        # determines a direction and cannot be predicted from the others
        ok = np.linalg.det(IH) > 1e-10  # (..., n)
        IH[~ok] = eye
        loo = np.linalg.solve(IH, eb[..., None])[..., 0]
        return np.where(ok.all(axis=-1), np.sqrt(np.mean(np.sum(loo ** 2, axis=-1), axis=-1)),
                        np.inf)

    path = [("", float(press(H, e.reshape(n, b))))]
    cand = list(np.flatnonzero(keep & ~always_keep))
    added = []
    chunk = max(1, int(4e6 // (n * b * b)))  # candidates scored at once (memory bound)
    while cand:
        G = A[:, cand] - Q @ (Q.T @ A[:, cand])
        g = np.linalg.norm(G, axis=0)
        ok = np.flatnonzero(g >= tol)
        if not ok.size:
            break
        U = G[:, ok] / g[ok]  # (M, c) new orthonormal directions
        scores = np.empty(ok.size)
        for s0 in range(0, ok.size, chunk):
            Uc = U[:, s0:s0 + chunk]
            Ub = Uc.T.reshape(-1, n, b)
            Ec = (e[:, None] - Uc * (e @ Uc)).T.reshape(-1, n, b)
            scores[s0:s0 + chunk] = press(H[None] + Ub[..., :, None] * Ub[..., None, :], Ec)
        i = int(np.argmin(scores))
        c, u = int(ok[i]), U[:, i]
        e = e - u * (u @ e)
        Q = np.column_stack([Q, u])
        ub = u.reshape(n, b)
        H = H + ub[:, :, None] * ub[:, None, :]
        path.append((names[cand[c]], float(scores[i])))
        added.append(cand.pop(c))
    values = np.array([p for _, p in path])
    n_chosen = int(np.argmin(values)) if np.isfinite(values).any() else len(added)
    chosen = always_keep & keep
    chosen[added[:n_chosen]] = True
    return chosen, path, n_chosen
