"""The physically consistent weighted least-squares solve of the payload's φ.

φ is parametrised by the log-Cholesky factor of the 4×4 pseudo-inertia (Rucker & Wensing 2022,
pinocchio's ``LogCholeskyParameters``), so every iterate has m > 0, a positive-definite inertia
and the triangle inequalities — there is no clipping afterwards. A plain unconstrained weighted
least-squares solution is kept beside it as the baseline. The linear nuisance parameters
(friction, offsets, rotor inertia) are solved alongside on a thin-QR reduction of the tall
system.

Uncertainties come from the weighted least-squares covariance: noise levels estimated per joint
from the residuals, inflated by ``1 + 2 Σ ρ_k`` for the residuals' correlation after filtering
(checked against the scatter over noise realisations). They cover the measurement noise, not
kinematic model errors. Directions of φ that the trajectory does not excite (a SCARA cannot
identify the tilting inertias, for instance) are found from the regressor's singular value
decomposition and reported as *not excited* instead of printing noise; parameters whose σ is
large are *poorly excited* (``_status_and_std``, the delta method on
:data:`~calibkit.steps.payload.inertia.PARAMETER_NAMES`).
"""

from __future__ import annotations

import numpy as np

from calibkit.steps.payload.inertia import PARAMETER_NAMES, InertialParameters, _phi_consistency


def _phi_of_theta(theta):
    import pinocchio as pin

    L = pin.LogCholeskyParameters(np.asarray(theta, float))
    return np.asarray(L.toDynamicParameters(), float), np.asarray(L.calculateJacobian(), float)


def _theta_of_phi(phi, min_eig_rel: float = 1e-9) -> np.ndarray:
    """Log-Cholesky parameters of the pseudo-inertia of ``phi`` — first projected onto the
    positive-definite cone (eigenvalues floored) if needed. Used only as a starting point."""
    import pinocchio as pin

    phi = np.asarray(phi, float).copy()
    if not phi[0] > 0:
        phi[0] = 1e-3
    J = np.asarray(pin.PseudoInertia.FromDynamicParameters(phi).toMatrix(), float)
    w, V = np.linalg.eigh(J)
    w = np.maximum(w, min_eig_rel * max(abs(w).max(), 1e-9))
    J = (V * w) @ V.T
    P = np.eye(4)[::-1]
    Lc = np.linalg.cholesky(P @ J @ P)
    U = P @ Lc @ P  # upper triangular with J = U Uᵀ
    alpha = np.log(U[3, 3])
    U = U / U[3, 3]
    return np.array([alpha, np.log(U[0, 0]), np.log(U[1, 1]), np.log(U[2, 2]), U[0, 1], U[1, 2],
                     U[0, 2], U[0, 3], U[1, 3], U[2, 3]])


def _derived(phi) -> np.ndarray:
    """:data:`PARAMETER_NAMES` values of a φ (mass, CoM, inertia about the CoM)."""
    return InertialParameters.from_phi(phi).values


def _derived_jacobian(phi, scale) -> np.ndarray:
    J = np.zeros((10, 10))
    for k in range(10):
        h = 1e-6 * (phi[0] if k == 0 else max(abs(phi[k]), 1e-3 * scale[k]))
        p1, p2 = phi.copy(), phi.copy()
        p1[k] += h
        p2[k] -= h
        J[:, k] = (_derived(p1) - _derived(p2)) / (2 * h)
    return J

def _reduce(M: np.ndarray, y: np.ndarray):
    """Thin QR of the tall system [M | y]: (R, Qᵀy, residual sum of squares of the full LS).

    Every least-squares solve below then works on the small triangular system, which has the
    same normal equations (and is far cheaper for the iterative constrained solve).
    """
    Rf = np.linalg.qr(np.column_stack([M, y]), mode="r")
    k = M.shape[1]
    return Rf[:k, :k], Rf[:k, k], float(Rf[k, k] ** 2) if Rf.shape[0] > k else 0.0


def _solve_payload(A, B, y, row_joint, n):
    """Weighted LS with a log-Cholesky-parametrised φ and linear nuisance parameters.

    Returns a dict with phi, cov, nuisance, their std, unconstrained phi, sigma, null info.
    """
    from scipy.optimize import least_squares

    R_rows, p = B.shape
    X = np.hstack([A, B])
    P = X.shape[1]
    # ---- 1. ordinary LS, to estimate each joint's noise level
    cn = np.linalg.norm(X, axis=0)
    used = cn > 1e-12 * cn.max()
    Rr, qy, _ = _reduce(X[:, used] / cn[used], y)
    x_ols = np.zeros(P)
    x_ols[used] = np.linalg.lstsq(Rr, qy, rcond=None)[0] / cn[used]
    res = y - X @ x_ols
    sigma = np.array([np.sqrt(np.mean(res[row_joint == j] ** 2)) if np.any(row_joint == j)
                      else np.nan for j in range(n)])
    floor = max(1e-6 * float(np.max(np.abs(y))), 1e-9)
    sigma = np.where(np.isfinite(sigma), np.maximum(sigma, floor), 1.0)
    # the filtered residuals are correlated over a few samples: inflate each joint's variance
    # by 1 + 2 Σ ρ_k (the effective-sample-size factor) so the covariance is not optimistic
    inflation = np.ones(n)
    for j in range(n):
        r_j = res[row_joint == j]
        if r_j.size > 20:
            r0 = float(r_j @ r_j)
            acc = 0.0
            for k in range(1, 11):
                rho = float(r_j[:-k] @ r_j[k:]) / r0 if r0 > 0 else 0.0
                if rho < 0.05:
                    break
                acc += rho
            inflation[j] = 1.0 + 2.0 * acc
    w = 1.0 / (sigma * np.sqrt(inflation))[row_joint]
    Xw, yw = X * w[:, None], y * w
    # ---- 2. weighted LS (unconstrained baseline) and the excited subspace
    cn = np.linalg.norm(Xw, axis=0)
    used = cn > 1e-12 * cn.max()
    Rs, qs, rss_full = _reduce(Xw[:, used] / cn[used], yw)
    U_, s, Vt = np.linalg.svd(Rs)
    r = int(np.sum(s > 1e-7 * s[0]))  # below: round-off, a direction no data can see
    x_u = np.zeros(P)
    x_u[used] = (Vt[:r].T @ ((U_[:, :r].T @ qs) / s[:r])) / cn[used]
    dof = max(R_rows - r, 1)
    # the row weights already hold each joint's (inflated) noise level: no further scaling
    # by the weighted residual variance, except when the fit is worse than those levels
    rss_u = float(np.sum((yw - Xw @ x_u) ** 2))
    s2 = max(1.0, rss_u / dof * float(np.mean(inflation)))
    cov = np.zeros((P, P))
    Cs = (Vt[:r].T / s[:r] ** 2) @ Vt[:r] * s2
    cov[np.ix_(used, used)] = Cs / np.outer(cn[used], cn[used])
    null_cols = []
    for v in Vt[r:]:
        col = np.zeros(P)
        col[used] = v / cn[used]
        null_cols.append(col / np.linalg.norm(col))
    for i in np.flatnonzero(~used):
        col = np.zeros(P)
        col[i] = 1.0
        null_cols.append(col)
    null = np.array(null_cols).T if null_cols else np.zeros((P, 0))
    cond = float(s[0] / s[r - 1])
    phi_u = x_u[:10]
    # ---- 3. physically consistent solve (log-Cholesky) on the reduced system, with a faint
    #         prior for the directions the data leave free
    m0 = float(phi_u[0]) if phi_u[0] > 0 else max(abs(float(phi_u[0])), 1e-2)
    scale = np.array([m0] + [0.1 * m0] * 3 + [0.01 * m0] * 6)
    c0 = phi_u[1:4] / m0 if phi_u[0] > 0 else np.zeros(3)
    if null.shape[1]:  # a CoM component the data cannot see gets the prior 0
        Ns = null[:10] / scale[:, None]
        Ns = Ns / np.maximum(np.linalg.norm(Ns, axis=0), 1e-300)
        c0 = np.where(np.max(np.abs(Ns[1:4]), axis=1) > 1e-3, 0.0, c0)
    if np.linalg.norm(c0) > 0.5:
        c0 = c0 / np.linalg.norm(c0) * 0.5
    prior = InertialParameters(m0, c0, np.eye(3) * 0.4 * m0 * 0.05 ** 2).phi
    Rfull = np.zeros((Rs.shape[0], P))
    Rfull[:, used] = Rs * cn[used]  # reduced system in parameter units: ‖qs − Rfull x‖
    RA, RB = Rfull[:, :10], Rfull[:, 10:]
    sA = np.linalg.norm(RA * scale, 2)
    sq_lam = 1e-5 * sA

    def fun(z):
        phi, _ = _phi_of_theta(z[:10])
        return np.concatenate([qs - RA @ phi - RB @ z[10:], sq_lam * (phi - prior) / scale])

    def jac(z):
        _, Jp = _phi_of_theta(z[:10])
        top = np.hstack([-RA @ Jp, -RB])
        bot = np.hstack([sq_lam * Jp / scale[:, None], np.zeros((10, p))])
        return np.vstack([top, bot])

    best = None
    starts = [prior]
    if _phi_consistency(phi_u)["consistent"]:
        starts.insert(0, phi_u)
    for phi0 in starts:
        z0 = np.concatenate([_theta_of_phi(phi0), x_u[10:]])
        with np.errstate(over="ignore", invalid="ignore"):  # trial steps may overflow exp()
            sol = least_squares(fun, z0, jac=jac, method="trf", x_scale="jac", max_nfev=2000,
                                xtol=1e-14, ftol=1e-14, gtol=1e-14)
        if best is None or sol.cost < best.cost:
            best = sol
    phi, _ = _phi_of_theta(best.x[:10])
    nu = best.x[10:]
    return {"phi": phi, "nuisance": nu, "cov": cov, "phi_u": phi_u, "x_u": x_u,
            "sigma": sigma, "inflation": inflation, "null": null, "cond": cond, "scale": scale,
            "rank": r, "n_params": P, "nfev": int(best.nfev)}


def _status_and_std(phi, cov_phi, null_phi, scale):
    """Per-parameter std (delta method) and excitation status."""
    G = _derived_jacobian(phi, scale)
    cov_g = G @ cov_phi @ G.T
    std = np.sqrt(np.maximum(np.diag(cov_g), 0.0))
    p = InertialParameters.from_phi(phi)
    moments = np.linalg.eigvalsh(p.inertia)
    ref_I = max(float(moments.max()), 1e-6)
    out_std, status = {}, {}
    Gs = G * scale  # in scaled coordinates
    Ns = null_phi / scale[:, None] if null_phi.size else null_phi
    if Ns.size:
        Ns = Ns / np.maximum(np.linalg.norm(Ns, axis=0), 1e-300)
    for i, name in enumerate(PARAMETER_NAMES):
        g = Gs[i]
        excited = True
        if Ns.size and np.linalg.norm(g) > 0:
            excited = bool(np.max(np.abs(g @ Ns)) <= 1e-3 * np.linalg.norm(g))
        if not excited:
            status[name], out_std[name] = "not excited", None
            continue
        out_std[name] = float(std[i])
        if name == "mass":
            poor = std[i] > 0.1 * p.mass
        elif name.startswith("com"):
            poor = std[i] > 0.005
        else:
            poor = std[i] > 0.25 * ref_I
        status[name] = "poorly excited" if poor else "identified"
    return out_std, status
