"""Which parameters an identification fits: the rank test at the start (unobservable ones
removed with a reason) and the PRESS forward selection among the identifiable ones."""

from __future__ import annotations

import numpy as np

from calibkit.core import observability
from calibkit.core.identification.levels import NOT_SELECTED_REASON, describe_param


class _Selection:
    """Parameter-selection stages of :class:`~calibkit.core.identification.problem._Problem` (a mixin)."""

    def identifiable(self, rtol):
        """Rank test at x0: keep mask and removal reasons; J0 (at the prediction) for PRESS."""
        if self.frames_only:  # nothing to choose: the frames are always estimated
            return np.ones(len(self.names), bool), {}, None
        _, J0 = self.residuals(self.x0, at_prediction=True)
        magnitude = np.array([1e-5 if nm.endswith(".compliance") else 1.0 for nm in self.names])
        keep, removed = observability.identifiable_subset(J0, self.names, rtol=rtol,
                                                          always_keep=self.frames_mask,
                                                          describe=describe_param,
                                                          magnitude=magnitude)
        return keep, removed, J0

    def select_press(self, keep, J0, removed, robust, max_nfev):
        """PRESS selection among the identifiable parameters, and the chosen fit.

        Selection on the problem linearised at the start. Where that linearisation was rough
        (large nominal errors: the fit's residual differs from the linear prediction by more
        than 5 %), it is repeated at the chosen fit's solution, at most three times. Adds a
        reason to ``removed`` for each identifiable parameter left out.

        Returns
        -------
        keep, x, nfev, status, (e, J) at x, selection (the forward path)
        """
        n, K, x0, fr = self.n, self.K, self.x0, self.frames_mask
        rows = np.concatenate([np.repeat(np.arange(n), 3 * K),
                               np.repeat(np.arange(n), 3) if self.use_rot else np.zeros(0, int)])
        fitted = ~fr
        x_lin, J_lin, chosen, nfev = x0, J0, None, 0
        e_lin = self.residuals(x0, False)[0]
        for _round in range(3):
            e_start = e_lin - J_lin[:, fitted] @ (x_lin[fitted] - x0[fitted])  # frames only
            new, selection, _ = observability.select_by_press(J_lin, e_start, rows, keep, fr,
                                                              self.names)
            if chosen is not None and np.array_equal(new, chosen):
                break
            chosen = new
            Jc = J_lin[:, chosen]
            predicted = np.linalg.norm(e_start - Jc @ np.linalg.lstsq(Jc, e_start, rcond=None)[0])
            x, nf, status, at_sol = self.solve(chosen, np.where(chosen, x_lin, x0), robust,
                                               max_nfev)
            nfev += nf
            x_lin = x
            e_lin, J_lin = at_sol if at_sol is not None else self.residuals(x)
            if abs(np.linalg.norm(e_lin) - predicted) <= 0.05 * predicted:
                break
        names = self.names
        for k in np.flatnonzero(keep & ~chosen):
            removed[names[k]] = f"{describe_param(names[k])}: {NOT_SELECTED_REASON}"
        return chosen, x, nfev, status, (e_lin, J_lin), selection
