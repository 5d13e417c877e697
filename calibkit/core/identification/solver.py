"""Solving an identification: the frames-only pre-fit, the prior (MAP) and the LM /
trust-region solve on a subset of the unknowns (scipy ``least_squares``)."""

from __future__ import annotations

import numpy as np
import scipy.optimize

from calibkit.core.errors import CalibkitError
from calibkit.core.identification.priors import prior_sigmas


class _Solver:
    """Solve stages of :class:`~calibkit.core.identification.problem._Problem` (a mixin)."""

    def prefit_frames(self, max_nfev):
        """Fit the frames alone with the model held at nominal: x0's frames from here."""
        x0, m = self.x0, self.frames_mask
        self.frozen = self.T_nominal  # model held fixed
        xf = _solve(lambda x: self.residuals(_embed(x, x0, m), False)[0],
                    lambda x: self.residuals(_embed(x, x0, m))[1][:, m],
                    x0[m], None, max_nfev, tol=1e-6)[0]
        self.frozen = None
        self.x0 = _embed(xf, x0, m)

    def set_prior(self, priors):
        """Prior weights 1/σ of the model parameters (MAP), 0 elsewhere.

        ``priors``: the tolerances of :func:`calibkit.core.identification.priors.resolve_priors`, or None.
        """
        if priors is not None:
            sig = prior_sigmas(self.model, self.model_names, priors)
            self.prior_full[:len(self.model_names)] = 1.0 / sig

    def solve(self, mask, x_start, robust, max_nfev):
        """LM on the unknowns in ``mask`` (the others at x0) → x, nfev, status, (e, J) at x."""
        x0 = self.x0
        prior_w, x_nom = self.prior_full[mask], x0[mask]
        has_prior = bool(np.any(prior_w))
        # MINPACK asks for the Jacobian at the point it has just evaluated: computing both in
        # one pass along the chain (and keeping J for that call) is cheaper than two passes
        last = {"x": None, "e": None, "J": None}

        def fun(xk):
            e, J = self.residuals(_embed(xk, x0, mask))
            last.update(x=xk.copy(), e=e, J=J)
            return np.concatenate([e, prior_w * (xk - x_nom)]) if has_prior else e

        def jac(xk):
            J = last["J"] if last["x"] is not None and np.array_equal(xk, last["x"]) else \
                self.residuals(_embed(xk, x0, mask))[1]
            J = J[:, mask]
            return np.vstack([J, np.diag(prior_w)]) if has_prior else J

        sol, nfev, status = _solve(fun, jac, x_start[mask], robust, max_nfev)
        at_sol = (last["e"], last["J"]) if np.array_equal(sol, last["x"]) else None
        return _embed(sol, x0, mask), nfev, status, at_sol


def _embed(xs, x_full, mask):
    x = x_full.copy()
    x[mask] = xs
    return x


def _solve(fun, jac, x0, robust, max_nfev, tol=1e-10):
    if robust is None:
        r = scipy.optimize.least_squares(fun, x0, jac=jac, method="lm", x_scale="jac",
                                         max_nfev=max_nfev, xtol=tol, ftol=tol, gtol=tol)
    else:
        if robust not in ("huber", "soft_l1", "cauchy"):
            raise CalibkitError(f"Unknown robust loss {robust!r}.", fix="Use 'huber' or 'soft_l1'.")
        r = scipy.optimize.least_squares(fun, x0, jac=jac, method="trf", x_scale="jac",
                                         loss=robust, f_scale=3.0, max_nfev=max_nfev,
                                         xtol=1e-12, ftol=1e-12, gtol=1e-12)
    return r.x, int(r.nfev), str(r.message)
