"""Sparse bundle adjustment of the hand-eye loop: analytic Jacobians, Schur complement, robust
loss and variance components estimated from the data.

Unknowns: X and Y (6 each, right perturbations ``X·E(ξ)``), optionally camera intrinsics
(additive), and the error δ_i (6) of every robot pose (``F_i·E(δ_i)``, rotation vector then
translation in the flange frame) with a Gaussian prior. Residuals: the reprojection error of
every detected corner ("reprojection") or the board pose error in the camera frame ("pose"),
then δ_i / σ_robot. View i's residuals depend on the globals and on δ_i only, so the normal
matrix is block-arrow shaped: the 6×6 blocks of the views are eliminated (Schur complement)
and only the small global system is solved; every Jacobian is analytic and vectorised over all
corners. Levenberg-Marquardt on that system converges in a few iterations (≈ 10 ms for 100
views of 50 corners).

Weights from the data: the noise levels (σ_px, σ_robot translation and rotation — or the
board pose σ per camera axis for pose pairs) are variance components estimated by Förstner's
method (σ_k² ← σ_k² · vᵀPv / r_k with r_k the redundancy of group k, from the leverages of its
residuals). Bad detections are down-weighted by a robust loss (Huber or soft-L1 on each
corner's reprojection error, iteratively reweighted).

Shapes and units: robot poses (N, 4, 4) m; corners (K, 3) m / (K, 2) px; δ (N, 6) rad, m.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.spatial.transform import Rotation

from calibkit.steps.handeye.data import _exp
from calibkit.core.threads import small_problem

LOSSES = ("linear", "huber", "soft_l1")


def _skew(v):
    v = np.asarray(v, float)
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def _so3_jac(w, kind: str):
    """Right Jacobian ``J_r(w)`` or inverse left Jacobian ``J_l⁻¹(w)`` of SO(3), (..., 3, 3)."""
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = _skew(w)
    W2 = W @ W
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    eye = np.broadcast_to(np.eye(3), W.shape)
    if kind == "right":
        a = np.where(small, 0.5, (1 - np.cos(ths)) / ths ** 2)
        b = np.where(small, 1 / 6, (ths - np.sin(ths)) / ths ** 3)
        return eye - a * W + b * W2
    c = np.where(small, 1 / 12, 1 / ths ** 2 - (1 + np.cos(ths)) / (2 * ths * np.sin(ths)))
    return eye - 0.5 * W + c * W2


def project_with_jacobian(pc, K, d, free=()):
    """OpenCV's pinhole + distortion projection with its Jacobians.

    Parameters
    ----------
    pc : (M, 3) array
        Points in the camera frame, m.
    K : (3, 3) array
    d : (5,) array
        k1, k2, p1, p2, k3.
    free : sequence of str
        Intrinsic names (:data:`calibkit.steps.handeye.refinement.INTRINSIC_NAMES`) to differentiate.

    Returns
    -------
    uv : (M, 2) array, px
    duv_dp : (M, 2, 3) array, px / m
    duv_dk : (M, 2, len(free)) array
    """
    k1, k2, p1, p2, k3 = np.asarray(d, float)[:5]
    fx, fy, s = K[0, 0], K[1, 1], K[0, 1]
    Z = pc[:, 2]
    iz = 1.0 / Z
    x, y = pc[:, 0] * iz, pc[:, 1] * iz
    r2 = x * x + y * y
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    uv = np.stack([fx * xd + s * yd + K[0, 2], fy * yd + K[1, 2]], -1)
    dxx = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
    dxy = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
    dyy = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
    D = np.empty((len(pc), 2, 2))  # d(u, v) / d(x, y)
    D[:, 0, 0] = fx * dxx + s * dxy
    D[:, 0, 1] = fx * dxy + s * dyy
    D[:, 1, 0] = fy * dxy
    D[:, 1, 1] = fy * dyy
    P = np.zeros((len(pc), 2, 3))  # d(x, y) / d(p)
    P[:, 0, 0] = iz
    P[:, 1, 1] = iz
    P[:, 0, 2] = -x * iz
    P[:, 1, 2] = -y * iz
    duv_dp = D @ P
    cols = []
    zero, one = np.zeros_like(x), np.ones_like(x)
    for name in free:
        if name == "fx":
            du, dv = xd, zero
        elif name == "fy":
            du, dv = zero, yd
        elif name == "cx":
            du, dv = one, zero
        elif name == "cy":
            du, dv = zero, one
        else:
            if name in ("k1", "k2", "k3"):
                pw = {"k1": r2, "k2": r2 ** 2, "k3": r2 ** 3}[name]
                dxd, dyd = x * pw, y * pw
            elif name == "p1":
                dxd, dyd = 2 * x * y, r2 + 2 * y * y
            else:  # p2
                dxd, dyd = r2 + 2 * x * x, 2 * x * y
            du, dv = fx * dxd + s * dyd, fy * dyd
        cols.append(np.stack([du, dv], -1))
    duv_dk = np.stack(cols, -1) if cols else np.zeros((len(pc), 2, 0))
    return uv, duv_dp, duv_dk


class BundleState:
    """Current estimate: X, Y (4, 4), intrinsics (K, d), robot pose errors δ (N, 6) and the
    kinematic parameter errors θ (P,) (empty without a kinematic model)."""

    def __init__(self, X, Y, K, d, delta, theta=None):
        self.X, self.Y = np.asarray(X, float), np.asarray(Y, float)
        self.K = None if K is None else np.asarray(K, float).copy()
        self.d = None if d is None else np.asarray(d, float).copy()
        self.delta = np.asarray(delta, float).copy()
        self.theta = np.zeros(0) if theta is None else np.asarray(theta, float).copy()

    def step(self, dg, dd, free):
        K, d = (None, None) if self.K is None else (self.K.copy(), self.d.copy())
        from calibkit.steps.handeye.refinement import _INTRINSIC_SLOTS

        nf = len(free)
        for name, v in zip(free, dg[12:12 + nf]):
            r, c = _INTRINSIC_SLOTS[name]
            if r is None:
                d[c] += v
            else:
                K[r, c] += v
        return BundleState(self.X @ _exp(dg[:6]), self.Y @ _exp(dg[6:12]), K, d,
                           self.delta + dd, self.theta + dg[12 + nf:])


class BundleProblem:
    """The hand-eye loop as a block-sparse least-squares problem (see the module docstring).

    Parameters
    ----------
    setup : {"eye_in_hand", "eye_to_hand"}
    F : (N, 4, 4) array
        Robot poses as measured.
    kind : {"reprojection", "pose"}
    views : list of (object_points (K, 3), image_points (K, 2)), optional
    C : (N, 4, 4) array, optional
        Board poses (pose model).
    point : (3,) array, optional
        Board point of the pose model's translation error, m.
    free : sequence of str
        Intrinsics to refine (reprojection model).
    loss : {"linear", "huber", "soft_l1"}
    f_scale : float
        Residual (in σ) where the robust loss starts to down-weight.
    kin_jacobian : (N, 6, P) array, optional
        How the kinematic parameters move each flange pose, in δ's coordinates (rotation
        vector, translation, flange frame): the robot pose errors are then
        ``δ_i = J_i θ + ε_i`` with θ a global unknown of prior σ ``sig["kin"]`` (the robot's
        error is mostly systematic: its kinematic error) and ε_i the white rest.
    """

    def __init__(self, setup, F, kind, views=None, C=None, point=None, free=(),
                 loss="huber", f_scale=3.0, kin_jacobian=None):
        self.setup, self.kind = setup, kind
        self.F = np.asarray(F, float)
        self.N = len(self.F)
        self.free = list(free) if kind == "reprojection" else []
        self.Jk = (np.zeros((self.N, 6, 0)) if kin_jacobian is None
                   else np.asarray(kin_jacobian, float))
        self.nk = self.Jk.shape[2]
        self.ng = 12 + len(self.free) + self.nk
        self.loss, self.f_scale = loss, float(f_scale)
        self.point = np.zeros(3) if point is None else np.asarray(point, float)
        if kind == "reprojection":
            self.obj = np.vstack([v[0] for v in views]).astype(float)
            self.img = np.vstack([v[1] for v in views]).astype(float)
            self.vid = np.concatenate([np.full(len(v[0]), i) for i, v in enumerate(views)])
            data_view = np.repeat(self.vid, 2)
            self.data_group = np.zeros(len(data_view), int)  # one σ: px
        else:
            self.C = np.asarray(C, float)
            data_view = np.repeat(np.arange(self.N), 6)
            self.data_group = np.tile(np.arange(6), self.N)  # one σ per camera axis
        self.n_data = len(data_view)
        self.row_view = np.concatenate([data_view, np.repeat(np.arange(self.N), 6),
                                        np.zeros(self.nk, int)])
        R = len(self.row_view)
        self.agg = sparse.csr_matrix((np.ones(R), (self.row_view, np.arange(R))),
                                     shape=(self.N, R))
        order = np.argsort(self.row_view, kind="stable")
        bounds = np.searchsorted(self.row_view[order], np.arange(self.N + 1))
        self.view_rows = [order[bounds[i]:bounds[i + 1]] for i in range(self.N)]

    # -------------------------------------------------------------- model and Jacobians
    def _poses(self, s: BundleState):
        G = self.F @ _exp(s.delta)
        Rw = Rotation.from_rotvec(s.delta[:, :3]).as_matrix()
        # d(ε_G)/d(δ): rotation through J_r(ω), translation through R(ω)ᵀ
        T = (_so3_jac(s.delta[:, :3], "right"), np.swapaxes(Rw, 1, 2))
        RX = s.X[:3, :3]
        Xinv = np.linalg.inv(s.X)
        Q = None
        if self.setup == "eye_in_hand":
            Q = np.linalg.inv(G) @ s.Y                   # target2flange per view
            A = Xinv @ Q
        else:
            A = Xinv @ G @ s.Y
        return G, A, T, RX, Q

    @staticmethod
    def _points(A, o, v):
        Av = A[v]
        return np.einsum("mij,mj->mi", Av[:, :3, :3], o) + Av[:, :3, 3]

    def _point_jac(self, s, G, A, T, RX, Q, o, v, p, dp):
        """Rows ``dp`` (M, k, 3) of d(p)/d[ξ_X, ξ_Y, δ_v], p = A_v o: three (M, k, 6) arrays.

        With ``[w]×`` the cross-product matrix, ``a·[w]× = a × w`` row by row: the products
        by the skew matrices are cross products.
        """
        JX = np.concatenate([np.cross(dp, p[:, None, :]), -dp], -1)
        e = dp @ A[v, :3, :3]
        JY = np.concatenate([-np.cross(e, o[:, None, :]), e], -1)
        if self.setup == "eye_in_hand":
            qo = self._points(Q, o, v)
            f = dp @ RX.T
            JG = np.concatenate([np.cross(f, qo[:, None, :]), -f], -1)
        else:
            qo = o @ s.Y[:3, :3].T + s.Y[:3, 3]
            f = dp @ (RX.T @ G[v, :3, :3])
            JG = np.concatenate([-np.cross(f, qo[:, None, :]), f], -1)
        Jr, Rt = T
        JD = np.concatenate([JG[..., :3] @ Jr[v], JG[..., 3:] @ Rt[v]], -1)
        return JX, JY, JD

    def linearize(self, s: BundleState, sig, jac=True):
        """Whitened residuals (R,) and Jacobian blocks (R, ng), (R, 6) (rows: data, then δ).

        ``sig``: dict with ``data`` (σ per data group) and ``robot`` (6,) σ of δ.
        """
        G, A, T, RX, Q = self._poses(s)
        sd = np.asarray(sig["data"], float)[self.data_group]
        if self.kind == "reprojection":
            p = self._points(A, self.obj, self.vid)
            if jac:
                uv, dp, dk = project_with_jacobian(p, s.K, s.d, self.free)
                JX, JY, JD = self._point_jac(s, G, A, T, RX, Q, self.obj, self.vid, p, dp)
                Jg = np.concatenate([JX, JY, dk], -1).reshape(-1, self.ng - self.nk)
                Jd = JD.reshape(-1, 6)
            else:
                uv = project_with_jacobian(p, s.K, s.d)[0]
            r = (uv - self.img).ravel()
        else:
            v = np.arange(self.N)
            o = np.broadcast_to(self.point, (self.N, 3))
            p = self._points(A, o, v)
            JX, JY, JD = self._point_jac(s, G, A, T, RX, Q, o, v, p,
                                         np.broadcast_to(np.eye(3), (self.N, 3, 3)))
            pc = self.C[:, :3, :3] @ self.point + self.C[:, :3, 3]
            e = Rotation.from_matrix(A[:, :3, :3] @ np.swapaxes(self.C[:, :3, :3], 1, 2)
                                     ).as_rotvec()
            r = np.hstack([e, p - pc]).ravel()
            if jac:
                Jl = _so3_jac(e, "left_inv")
                RA = A[:, :3, :3]
                Z = np.zeros((self.N, 3, 3))
                phiX = np.concatenate([np.broadcast_to(-np.eye(3), (self.N, 3, 3)), Z], -1)
                phiY = np.concatenate([RA, Z], -1)
                if self.setup == "eye_in_hand":
                    phiG = np.concatenate([np.broadcast_to(-RX.T, (self.N, 3, 3)), Z], -1)
                else:
                    phiG = np.concatenate([RX.T @ G[:, :3, :3], Z], -1)
                phiD = np.concatenate([phiG[..., :3] @ T[0], phiG[..., 3:] @ T[1]], -1)
                Jg = np.concatenate([np.concatenate([Jl @ phiX, JX], 1),
                                     np.concatenate([Jl @ phiY, JY], 1)], -1).reshape(-1, 12)
                Jd = np.concatenate([Jl @ phiD, JD], 1).reshape(-1, 6)
        r = r / sd
        rob = np.asarray(sig["robot"], float)
        prior = ((s.delta - self.Jk @ s.theta) / rob).ravel()
        kin = s.theta / sig["kin"] if self.nk else np.zeros(0)
        if not jac:
            return np.concatenate([r, prior, kin])
        Jg = np.hstack([Jg / sd[:, None], np.zeros((len(r), self.nk))])
        Jd = Jd / sd[:, None]
        Pd = np.tile(np.diag(1.0 / rob), (self.N, 1))
        Pg = np.zeros((6 * self.N, self.ng))
        if self.nk:
            Pg[:, self.ng - self.nk:] = -(self.Jk / rob[None, :, None]).reshape(-1, self.nk)
        Kg = np.zeros((self.nk, self.ng))
        Kg[:, self.ng - self.nk:] = np.diag(1.0 / np.asarray(sig.get("kin", 1.0)) *
                                            np.ones(self.nk))
        return (np.concatenate([r, prior, kin]), np.vstack([Jg, Pg, Kg]),
                np.vstack([Jd, Pd, np.zeros((self.nk, 6))]))

    # ------------------------------------------------------------------- robust weights
    def weights(self, r):
        """IRLS weights (R,) of the whitened residuals and the robust cost."""
        w = np.ones(len(r))
        nd = self.n_data
        if self.kind == "reprojection":
            s2 = np.repeat(np.sum(r[:nd].reshape(-1, 2) ** 2, axis=1), 2)
        else:
            s2 = r[:nd] ** 2
        c2 = self.f_scale ** 2
        if self.loss == "huber":
            big = s2 > c2
            w[:nd][big] = np.sqrt(c2 / s2[big])
            rho = np.where(big, 2 * np.sqrt(c2 * s2) - c2, s2)
        elif self.loss == "soft_l1":
            w[:nd] = 1 / np.sqrt(1 + s2 / c2)
            rho = 2 * c2 * (np.sqrt(1 + s2 / c2) - 1)
        else:
            rho = s2
        if self.kind == "reprojection":
            rho = rho / 2  # each corner counted once (its two rows carry the same s2)
        return w, float(np.sum(rho) + np.sum(r[nd:] ** 2))

    # ---------------------------------------------------------------------- normal eqs
    def normal(self, r, Jg, Jd, w):
        """Blocks of JᵀJ and Jᵀr: U (ng, ng), V (N, 6, 6), W (N, ng, 6), bg (ng,), bd (N, 6)."""
        sw = np.sqrt(w)
        Jg, Jd, r = Jg * sw[:, None], Jd * sw[:, None], r * sw
        U = Jg.T @ Jg
        V = np.empty((self.N, 6, 6))
        W = np.empty((self.N, self.ng, 6))
        for i, rows in enumerate(self.view_rows):  # small products per view (BLAS)
            d = Jd[rows]
            V[i] = d.T @ d
            W[i] = Jg[rows].T @ d
        bg = Jg.T @ r
        bd = self.agg @ (Jd * r[:, None])
        return U, V, W, bg, bd

    def solve(self, U, V, W, bg, bd, lam=0.0):
        """Damped Gauss-Newton step (Schur complement on the view blocks)."""
        if lam:
            U = U + lam * np.diag(np.diag(U))
            V = V + lam * np.einsum("nii->ni", V)[:, :, None] * np.eye(6)
        Vinv = np.linalg.inv(V)
        WV = W @ Vinv
        S = U - np.einsum("nga,nha->gh", WV, W)
        rhs = bg - np.einsum("nga,na->g", WV, bd)
        dg = -_solve_psd(S, rhs)
        dd = -np.einsum("nab,nb->na", Vinv, bd + np.einsum("nga,g->na", W, dg))
        return dg, dd

    def covariance(self, U, V, W):
        """Q_gg (ng, ng), the view blocks Q_ii (N, 6, 6) and Q_gi (N, ng, 6) of (JᵀJ)⁻¹."""
        Vinv = np.linalg.inv(V)
        WV = W @ Vinv
        S = U - np.einsum("nga,nha->gh", WV, W)
        Sinv = _pinv_psd(S)
        Qgi = -np.einsum("gh,nha->nga", Sinv, WV)
        Qii = Vinv - np.einsum("nga,ngb->nab", WV, Qgi)
        return Sinv, Qii, Qgi

    def leverages(self, Jg, Jd, w, Q):
        """Diagonal of the hat matrix (R,): each residual's share of the parameters."""
        Sinv, Qii, Qgi = Q
        sw = np.sqrt(w)
        Jg, Jd = Jg * sw[:, None], Jd * sw[:, None]
        h = np.sum((Jg @ Sinv) * Jg, axis=1)
        for i, rows in enumerate(self.view_rows):
            g, d = Jg[rows], Jd[rows]
            h[rows] += np.sum((2.0 * (g @ Qgi[i]) + d @ Qii[i]) * d, axis=1)
        return h

    def information(self, U, V, W):
        """The full normal matrix (ng + 6N)², parameters [globals, δ_1 … δ_N]."""
        n = self.ng + 6 * self.N
        M = np.zeros((n, n))
        M[:self.ng, :self.ng] = U
        for i in range(self.N):
            a = self.ng + 6 * i
            M[a:a + 6, a:a + 6] = V[i]
            M[:self.ng, a:a + 6] = W[i]
            M[a:a + 6, :self.ng] = W[i].T
        return M


def _solve_psd(S, b):
    d = np.sqrt(np.clip(np.diag(S), 1e-300, None))
    Sn = S / d[:, None] / d[None, :]
    try:
        return np.linalg.solve(Sn + 1e-12 * np.eye(len(S)), b / d) / d
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(Sn, b / d, rcond=None)[0] / d


def _pinv_psd(S):
    d = np.sqrt(np.clip(np.diag(S), 1e-300, None))
    return np.linalg.pinv(S / d[:, None] / d[None, :], rcond=1e-12) / d[:, None] / d[None, :]


def levenberg_marquardt(prob: BundleProblem, s: BundleState, sig, max_iter: int = 50,
                        tol: float = 1e-8, lam: float = 1e-3):
    """Minimise the robust cost over the state; returns (state, iterations, linearisation).

    Stops when a step would lower the cost by less than ``tol`` (relative) or its
    Mahalanobis length is below 1e-4 (a step far inside the estimate's uncertainty).
    """
    r, Jg, Jd = prob.linearize(s, sig)
    w, cost = prob.weights(r)
    it = 0
    for it in range(1, max_iter + 1):
        N = prob.normal(r, Jg, Jd, w)
        improved = False
        for _ in range(12):
            dg, dd = prob.solve(*N, lam=lam)
            s2 = s.step(dg, dd, prob.free)
            r2 = prob.linearize(s2, sig, jac=False)
            w2, c2 = prob.weights(r2)
            if np.isfinite(c2) and c2 <= cost:
                improved = True
                break
            lam *= 4.0
        if not improved:
            break
        decrement = -(dg @ N[3] + np.sum(dd * N[4]))  # Δᵀ(JᵀJ)Δ of the Gauss-Newton step
        rel = (cost - c2) / max(cost, 1e-300)
        s = s2
        lam = max(lam / 5.0, 1e-9)
        r, Jg, Jd = prob.linearize(s, sig)
        w, cost = prob.weights(r)
        if rel < tol or decrement < 1e-8:
            break
    return s, it, (r, Jg, Jd, w, cost)

def _redundancy(prob, r, Jg, Jd, w):
    """Weighted square sums and redundancies of the residual rows, and the covariance."""
    U, V, W, _, _ = prob.normal(r, Jg, Jd, w)
    Q = prob.covariance(U, V, W)
    h = prob.leverages(Jg, Jd, w, Q)
    return w * r ** 2, 1.0 - h, (U, V, W), Q


@small_problem
def bundle_refine(flange2base, X0, Y0, setup="eye_in_hand", views=None, intrinsics=None,
                  target2cam=None, robot_sigma=(1e-4, np.radians(0.01)), sigma_px=None,
                  sigma_cam=None, point=None, free=(), loss="huber", f_scale=3.0,
                  estimate_robot_sigma=True, rounds=10, kin_jacobian=None, kin_sigma=None):
    """Hand-eye bundle adjustment from a closed-form start (the engine of
    :func:`calibkit.steps.handeye.refinement.refine`; see there for the parameters).

    Variance components: σ_px (or the board pose σ per camera axis) always, σ_robot
    (translation, rotation) when ``estimate_robot_sigma`` and the views make them redundant
    enough (a reprojection model: the images fix each camera pose, so the loop residual is
    the robot's error). ``loss`` / ``f_scale`` (in σ): the robust loss of the data rows.
    ``kin_jacobian`` (N, 6, P) and ``kin_sigma`` (P,): the robot's systematic error as
    kinematic parameter errors θ (see :class:`BundleProblem`), their prior scaled by a
    variance component of its own; θ is in ``RefineResult.kinematic_theta``.

    Returns
    -------
    RefineResult
    """
    import time

    from calibkit.steps.handeye.refinement import RefineResult, _Problem, _std6

    t0 = time.perf_counter()
    F = np.asarray(flange2base, float)
    kind = "reprojection" if views is not None else "pose"
    N = len(F)
    prob = BundleProblem(setup, F, kind, views, target2cam, point, free, loss, f_scale,
                         kin_jacobian)
    nk = prob.nk
    kin0 = np.ones(nk) if kin_sigma is None else np.asarray(kin_sigma, float)
    kscale = 1.0
    st, sr = (float(v) for v in robot_sigma)
    rob = np.array([sr] * 3 + [st] * 3)
    if kind == "reprojection":
        data = np.array([0.2 if sigma_px is None else float(sigma_px)])
        state = BundleState(X0, Y0, intrinsics.camera_matrix, intrinsics.dist_coeffs,
                            np.zeros((N, 6)), np.zeros(nk))
    else:
        data = (np.array([np.radians(0.05)] * 3 + [0.5e-3, 0.5e-3, 2e-3])
                if sigma_cam is None else np.asarray(sigma_cam, float).copy())
        state = BundleState(X0, Y0, None, None, np.zeros((N, 6)), np.zeros(nk))
    fix_data = kind == "reprojection" and sigma_px is not None
    est_rob = estimate_robot_sigma and kind == "reprojection"
    nit = 0
    for _ in range(max(1, rounds)):
        sig = {"data": data, "robot": rob, "kin": kscale * kin0}
        state, it, (r, Jg, Jd, w, _) = levenberg_marquardt(prob, state, sig,
                                                            lam=1e-3 if nit == 0 else 1e-7)
        nit += it
        wr2, red, _, _ = _redundancy(prob, r, Jg, Jd, w)
        nd = prob.n_data
        new_data, new_rob = data.copy(), rob.copy()
        if not fix_data:
            for g in range(len(data)):
                m = prob.data_group == g
                rk = red[:nd][m].sum()
                if rk > 1:
                    new_data[g] = data[g] * np.sqrt(wr2[:nd][m].sum() / rk)
            floor = 1e-4 if kind == "reprojection" else 1e-7
            new_data = np.maximum(new_data, floor)
        new_k = kscale
        if nk:
            rk = red[nd + 6 * N:].sum()
            if rk > 1:
                new_k = float(np.clip(kscale * np.sqrt(wr2[nd + 6 * N:].sum() / rk), 0.02, 50))
        if est_rob:
            rr, wp = red[nd:nd + 6 * N].reshape(N, 6), wr2[nd:nd + 6 * N].reshape(N, 6)
            for sl in (slice(0, 3), slice(3, 6)):
                rk = rr[:, sl].sum()
                if rk > 0.25 * 3 * N and rk > 3:  # the data say enough about the robot
                    new_rob[sl] = rob[sl] * np.sqrt(wp[:, sl].sum() / rk)
            new_rob = np.maximum(new_rob, 1e-8)
        change = max(np.max(np.abs(new_data / data - 1)), np.max(np.abs(new_rob / rob - 1)),
                     abs(new_k / kscale - 1))
        data, rob, kscale = new_data, new_rob, new_k
        if change < 0.02:
            break
    sig = {"data": data, "robot": rob, "kin": kscale * kin0}
    r, Jg, Jd = prob.linearize(state, sig)
    w, _ = prob.weights(r)
    wr2, red, (U, V, W), Q = _redundancy(prob, r, Jg, Jd, w)
    n_par = prob.ng + 6 * N
    chi2 = float(wr2.sum()) / max(len(r) - n_par, 1)
    cov = Q[0][:12, :12] * max(1.0, chi2)
    nd = prob.n_data
    raw = r[:nd] * np.asarray(data)[prob.data_group]
    if kind == "reprojection":
        e2 = np.sum(raw.reshape(-1, 2) ** 2, axis=1)
        per = np.sqrt(np.bincount(prob.vid, e2, N) / np.maximum(np.bincount(prob.vid, None, N), 1))
        rms = float(np.sqrt(np.mean(e2)))
        s_px, s_cam = float(data[0]), None
    else:
        per = np.sqrt(np.mean(r[:nd].reshape(N, 6) ** 2, axis=1))
        rms = float(np.sqrt(np.mean(r[:nd] ** 2)))
        s_px, s_cam = np.nan, data
    new_intr = None
    if prob.free:
        from calibkit.core.vision import CameraIntrinsics

        new_intr = CameraIntrinsics(intrinsics.width, intrinsics.height, state.K, state.d)
    rs = (float(np.sqrt(np.mean(rob[3:] ** 2))), float(np.sqrt(np.mean(rob[:3] ** 2))))
    # the refinement's problem object at the solution (x = [0 globals, δ]): what
    # recommend_views and the report use
    compat = _Problem(setup, F, state.X, state.Y, rs, kind, views, new_intr or intrinsics,
                      target2cam, s_px, s_cam, point, prob.free)
    info = prob.information(U, V, W)
    ga = prob.ng - nk
    x = np.concatenate([np.zeros(ga), state.delta.ravel()])
    if nk:  # the kinematic errors marginalised out: the information of [globals, δ]
        keep = np.r_[np.arange(ga), np.arange(prob.ng, prob.ng + 6 * N)]
        kk = np.arange(ga, prob.ng)
        info = info[np.ix_(keep, keep)] - info[np.ix_(keep, kk)] @ np.linalg.solve(
            info[np.ix_(kk, kk)], info[np.ix_(kk, keep)])
    res = RefineResult(state.X, state.Y, _std6(cov[:6, :6]), _std6(cov[6:, 6:]), cov, rms,
                       s_px, s_cam, state.delta.copy(), kind, per, new_intr, nit,
                       time.perf_counter() - t0, compat, info, x, rs)
    res.weights = w[:nd]
    res.redundancy = {"data": float(red[:nd].sum()),
                      "robot": float(red[nd:nd + 6 * N].sum()),
                      "kinematic": float(red[nd + 6 * N:].sum())}
    res.kinematic_theta = state.theta.copy()
    res.kinematic_scale = kscale
    return res
