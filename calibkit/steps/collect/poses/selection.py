"""Choosing the poses: greedy forward selection, then Fedorov exchange and DETMAX excursions.

Poses are chosen by a greedy forward selection and then improved by exchange — Fedorov's best
single swap (one pose out, one candidate in, every pair evaluated at once) while one helps,
then Mitchell's DETMAX excursions (add k candidates, remove k poses, keep the excursion if the
design improved) to leave a local optimum — on one of

* ``"D"``: D-optimality, log det(JᵀJ) — maximising it maximises the observability index O1
  (Borm & Menq 1991) at a fixed number of poses;
* ``"A"``: A-optimality, the trace of the covariance of the (column-scaled) model parameters;
* ``"I"``: I-optimality (an A-optimality weighted by the workspace), the mean predicted
  variance of the position error over the forecast's workspace poses — the forecast itself.

A pose adds a rank-3 term (3 rank-one rows) to the information matrix, so gains and losses are
evaluated for all candidates at once by the matrix determinant lemma and Woodbury's identity
(a swap is a rank-6 update): planning 5,000 candidates → 30 poses takes about a second.

References
----------
Borm & Menq, "Determination of optimal measurement configurations for robot calibration based
on observability measure", IJRR 1991. Mitchell, "An algorithm for the construction of
'D-optimal' experimental designs", Technometrics 1974. Sun & Hollerbach, "Observability index
selection for robot calibration", ICRA 2008.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from calibkit.core.errors import CalibkitError
from calibkit.steps.collect.poses.design import IdentificationDesign
from calibkit.core.feasibility import Candidates


@dataclass
class Selection:
    """Outcome of :func:`select_poses`.

    Attributes
    ----------
    index : (N,) int array
        Chosen rows of the candidate array (in the plan's visiting order once
        :func:`plan_poses` has ordered them).
    criterion : str
    greedy_value, value : float
        Criterion after the greedy step and after the exchange (D: log det of the scaled
        information; A, I: the negative trace, so higher is better in every case).
    exchanges : int
        Accepted exchanges (Fedorov swaps and DETMAX excursions).
    seconds : float
    """

    index: np.ndarray
    criterion: str
    greedy_value: float
    value: float
    exchanges: int
    seconds: float


class _Designer:
    """Rank-3 updates of the information matrix over all candidates at once."""

    def __init__(self, G, criterion, W, ridge):
        self.G = G  # (C, r, U)
        self.C, self.r, self.U = G.shape
        self.crit = criterion
        self.W = W
        self.ridge = ridge
        self.eye = np.eye(self.r)

    def minv(self, sel):
        M = self.ridge * np.eye(self.U)
        if len(sel):
            Gs = self.G[sel].reshape(-1, self.U)
            M = M + Gs.T @ Gs
        return np.linalg.inv(M), M

    def value(self, sel):
        Minv, M = self.minv(sel)
        if self.crit == "D":
            return float(np.linalg.slogdet(M)[1])
        return float(-np.trace(self.W @ Minv))

    def _terms(self, Minv, idx):
        Gc = self.G[idx]
        H = Gc @ Minv  # (c, r, U)
        S = np.einsum("cru,csu->crs", H, Gc)
        return Gc, H, S

    def gains(self, Minv, idx, sign):
        """Criterion change for adding (sign=+1) or removing (-1) each of rows ``idx``."""
        _, H, S = self._terms(Minv, idx)
        A = self.eye + sign * S
        if self.crit == "D":
            sgn, ld = np.linalg.slogdet(A)
            return np.where(sgn > 0, sign * ld, -np.inf)
        B = np.einsum("cru,uv,csv->crs", H, self.W, H)
        try:
            tr = np.trace(np.linalg.solve(A, B), axis1=1, axis2=2)
        except np.linalg.LinAlgError:
            return np.full(len(idx), -np.inf)
        return sign * tr

    def swap_gains(self, Minv, sel, cand):
        """Criterion change for every exchange (sel[n] out, cand[c] in), (N, C) — Fedorov's
        exchange, by the rank-2r update ``M + Uᵀ D U`` with ``U = [G_c; G_n]``, D = diag(I, −I).
        """
        Gs, Gc = self.G[sel], self.G[cand]
        Hs, Hc = Gs @ Minv, Gc @ Minv
        N, C, r = len(sel), len(cand), self.r
        Scc = np.einsum("cru,csu->crs", Hc, Gc)
        Sss = np.einsum("nru,nsu->nrs", Hs, Gs)
        # G_n M⁻¹ G_cᵀ for all pairs in one product, (N, C, r, r)
        Ssc = (Hs.reshape(N * r, -1) @ Gc.reshape(C * r, -1).T).reshape(N, r, C, r)
        Ssc = Ssc.transpose(0, 2, 1, 3)
        if self.crit == "D":
            A = self.eye + Scc
            sa, lda = np.linalg.slogdet(A)
            SscT = Ssc.transpose(0, 1, 3, 2)
            inner = self.eye - Sss[:, None] + Ssc @ np.linalg.inv(A)[None] @ SscT
            si, ldi = _slogdet(inner)
            return np.where((sa[None] > 0) & (si > 0), lda[None] + ldi, -np.inf)
        HsW = Hs @ self.W
        Bcc = np.einsum("cru,csu->crs", Hc @ self.W, Hc)
        Bsc = (HsW.reshape(N * r, -1) @ Hc.reshape(C * r, -1).T).reshape(N, r, C, r)
        Bsc = Bsc.transpose(0, 2, 1, 3)
        Bss = np.einsum("nru,nsu->nrs", HsW, Hs)
        K = np.empty((N, C, 2 * r, 2 * r))
        K[:, :, :r, :r], K[:, :, :r, r:] = Scc[None], Ssc.transpose(0, 1, 3, 2)
        K[:, :, r:, :r], K[:, :, r:, r:] = Ssc, Sss[:, None]
        K += np.diag(np.r_[np.ones(r), -np.ones(r)])
        Y = np.empty_like(K)
        Y[:, :, :r, :r], Y[:, :, :r, r:] = Bcc[None], Bsc.transpose(0, 1, 3, 2)
        Y[:, :, r:, :r], Y[:, :, r:, r:] = Bsc, Bss[:, None]
        try:
            return np.trace(np.linalg.solve(K, Y), axis1=2, axis2=3)
        except np.linalg.LinAlgError:
            return np.full((N, C), -np.inf)

    def update(self, Minv, c, sign):
        Gc = self.G[c]
        H = Gc @ Minv
        A = self.eye + sign * (H @ Gc.T)
        return Minv - sign * H.T @ np.linalg.solve(A, H)


def _slogdet(A):
    """slogdet of a batch of small matrices (closed form for 3×3)."""
    if A.shape[-1] != 3:
        return np.linalg.slogdet(A)
    d = (A[..., 0, 0] * (A[..., 1, 1] * A[..., 2, 2] - A[..., 1, 2] * A[..., 2, 1])
         - A[..., 0, 1] * (A[..., 1, 0] * A[..., 2, 2] - A[..., 1, 2] * A[..., 2, 0])
         + A[..., 0, 2] * (A[..., 1, 0] * A[..., 2, 1] - A[..., 1, 1] * A[..., 2, 0]))
    with np.errstate(divide="ignore"):
        return np.sign(d), np.log(np.abs(d))


def _eligible(qc, sel, min_sep):
    ok = np.ones(len(qc), bool)
    ok[sel] = False
    if min_sep > 0 and len(sel):
        d = np.linalg.norm(qc[:, None, :] - qc[None, sel, :], axis=2)
        ok &= d.min(axis=1) >= min_sep
    return ok


def select_poses(design: IdentificationDesign, candidates, n_poses: int, criterion: str = "D",
                 *, exchange: bool = True, min_separation: float = 0.1, workspace_q=None,
                 max_excursion: int = 4, max_iter: int = 200, ridge: float = 1e-8,
                 swap_pool: int = 500, initial=None) -> Selection:
    """Greedy selection then exchange (Fedorov swaps + DETMAX excursions) of the poses.

    The exchange repeats the best single swap (one pose out, one candidate in, all pairs
    evaluated at once) while one improves the criterion; when none does, DETMAX excursions
    (add k best, remove k worst, k ≤ ``max_excursion``) try to leave the local optimum.

    Parameters
    ----------
    design : IdentificationDesign
        With :meth:`~IdentificationDesign.fit_identifiable` already called.
    candidates : Candidates or (C, n) array
    n_poses : int
    criterion : {"D", "A", "I"}
        See the module docstring.
    exchange : bool
        Run the exchange after the greedy step.
    min_separation : float
        Minimum joint-space distance (Euclidean, rad) between two chosen poses, so the plan
        does not cluster.
    workspace_q : (W, n) array, optional
        Workspace poses of the I criterion (default: 300 of the candidates).
    max_excursion : int
        Largest DETMAX excursion (poses added then removed together).
    max_iter : int
        Maximum accepted exchanges.
    swap_pool : int
        The Fedorov swaps consider the candidates whose addition alone would help most
        (this many), against every chosen pose.
    ridge : float
        Ridge on the scaled information matrix while it is still singular.
    initial : (N,) int array, optional
        Starting design instead of the greedy one (its size is n_poses).

    Returns
    -------
    Selection
    """
    t0 = time.perf_counter()
    qc = candidates.q if isinstance(candidates, Candidates) else np.asarray(candidates, float)
    if criterion not in ("D", "A", "I"):
        raise CalibkitError(f"Unknown design criterion {criterion!r}.",
                            fix="Use 'D' (D-optimal, O1), 'A' (trace of the covariance) or "
                                "'I' (mean predicted error over the workspace).")
    n_unknown = int(design.keep.sum())
    r = 3 * design.n_points
    n_min = math.ceil(n_unknown / r) + 1
    if n_poses < n_min:
        raise CalibkitError(f"{n_poses} poses cannot identify {n_unknown} unknowns "
                            f"({r} equations per pose).", where="select_poses",
                            fix=f"Plan at least {n_min} poses (3–5× that is usual).")
    if n_poses > len(qc):
        raise CalibkitError(f"{n_poses} poses asked from {len(qc)} candidates.",
                            where="select_poses", fix="Generate more candidates.")
    G = design.scaled(qc)
    W = None
    if criterion == "A":
        W = np.diag(np.array([not m for m in design.frames_mask[design.keep]], float))
    elif criterion == "I":
        if workspace_q is None:
            workspace_q = qc[np.linspace(0, len(qc) - 1, min(300, len(qc))).astype(int)]
        W = design.workspace_weight(workspace_q)
    dz = _Designer(G, criterion, W, ridge)

    d_start = _Designer(G, "D", None, ridge)
    if initial is None:  # greedy forward selection
        sel = []
        Minv = np.eye(dz.U) / ridge
        for k in range(n_poses):
            ok = np.flatnonzero(_eligible(qc, sel, min_separation))
            if ok.size == 0:
                raise CalibkitError(f"Only {k} candidates are {min_separation} rad apart.",
                                    where="select_poses", fix="Lower min_separation or add "
                                    "candidates.")
            # D-optimal gains while the information is singular (A/I need an inverse)
            g = (dz if criterion == "D" or k >= n_min else d_start).gains(Minv, ok, +1)
            c = int(ok[np.argmax(g)])
            Minv = dz.update(Minv, c, +1)
            sel.append(c)
            if (k + 1) % 10 == 0 or k + 1 == n_min:  # fresh inverse: no drift from the ridge
                Minv = dz.minv(sel)[0]
    else:
        sel = [int(i) for i in initial]
    greedy_value = dz.value(sel)

    # exchange: Fedorov's best single swap while one improves, then DETMAX (Mitchell 1974)
    # excursions of size k — add k best, remove k worst — to leave a local optimum
    best, n_acc, failures = greedy_value, 0, set()

    def better(v):
        return v > best + 1e-9 * abs(best) + 1e-300

    while exchange and n_acc < max_iter:
        improved = False
        Minv = dz.minv(sel)[0]
        ok = np.flatnonzero(_eligible(qc, sel, min_separation))
        if ok.size > swap_pool:  # the candidates that would add most are the ones worth a swap
            ok = ok[np.argsort(-dz.gains(Minv, ok, +1))[:swap_pool]]
        if ok.size:
            g = dz.swap_gains(Minv, np.array(sel), ok)
            n_out, c_in = np.unravel_index(np.argmax(g), g.shape)
            trial = list(sel)
            trial[n_out] = int(ok[c_in])
            v = dz.value(trial) if np.isfinite(g[n_out, c_in]) and g[n_out, c_in] > 0 else -np.inf
            if better(v):
                sel, best, improved = trial, v, True
                n_acc += 1
                continue
        for k in range(1, max_excursion + 1):
            for first in ("add", "remove"):
                trial = list(sel)
                Minv = dz.minv(trial)[0]

                def add():
                    nonlocal Minv
                    ok = np.flatnonzero(_eligible(qc, trial, min_separation))
                    if ok.size == 0:
                        return False
                    c = int(ok[np.argmax(dz.gains(Minv, ok, +1))])
                    Minv = dz.update(Minv, c, +1)
                    trial.append(c)
                    return True

                def remove():
                    nonlocal Minv
                    idx = np.array(trial)
                    g = dz.gains(Minv, idx, -1)
                    j = int(np.argmax(g))
                    Minv = dz.update(Minv, int(idx[j]), -1)
                    trial.pop(j)

                steps = [add] * k + [remove] * k if first == "add" else [remove] * k + [add] * k
                if not all(s() is not False for s in steps):
                    continue
                key = tuple(sorted(trial))
                if key in failures:
                    continue
                v = dz.value(trial)
                if better(v):
                    sel, best, improved = trial, v, True
                    n_acc += 1
                    break
                failures.add(key)
            if improved:
                break
        if not improved:
            break
    return Selection(np.array(sel, int), criterion, greedy_value,
                     best if exchange else greedy_value, n_acc, time.perf_counter() - t0)
