"""Weights of an identification: the instrument's stated σ (or a default), and the variance
components (σ0, what the model leaves unexplained) at the start and at the solution."""

from __future__ import annotations

import numpy as np

from calibkit.core.identification.levels import DEFAULT_POINT_STD, DEFAULT_ROT_STD


class _Weights:
    """Re-weighting stages of :class:`~calibkit.core.identification.problem._Problem` (a mixin)."""

    def weight_vector(self):
        """The weights 1/σ of every residual row, in residual order (positions, rotations)."""
        w = self.w.ravel()
        return np.concatenate([w, self.w_rot.ravel()]) if self.use_rot else w

    def reweight_at_start(self):
        """Weights from the variance components of the residual at x0 (no warning: it is the
        nominal model's residual)."""
        e0 = self.residuals(self.x0, False)[0]
        n_pos = self.n_pos
        self.w[:] = _combined_weights(e0[:n_pos], self.w, self.std, int(self.frames_mask.sum()), [])
        if self.use_rot:
            self.w_rot[:] = _combined_weights(e0[n_pos:], self.w_rot, self.rstd, 3, [],
                                              "orientation", "mrad")

    def reweight_at(self, x, keep, at_sol, warnings):
        """σ0 again, at the solution x: new weights in place; did they change (beyond scale)?"""
        e_f = at_sol[0] if at_sol is not None else self.residuals(x, False)[0]
        n_fit, n_pos = int(keep.sum()), self.n_pos
        r_pos = e_f[:n_pos] / self.w.ravel() * self.w_instr.ravel()  # in instrument weights
        w_new = _combined_weights(r_pos, self.w_instr, self.std, n_fit, warnings)
        # with a prior, the weights' overall scale sets the balance data : prior, so it matters
        absolute = bool(np.any(self.prior_full))
        changed = _weights_differ(w_new, self.w, absolute=absolute)
        if self.use_rot:
            r_rot = e_f[n_pos:] / self.w_rot.ravel() * self.w_rot_instr.ravel()
            w_rot_new = _combined_weights(r_rot, self.w_rot_instr, self.rstd, n_fit, warnings,
                                          "orientation", "mrad")
            changed = changed or _weights_differ(w_rot_new, self.w_rot, absolute=absolute)
        if changed:
            self.w[:] = w_new
            if self.use_rot:
                self.w_rot[:] = w_rot_new
        return changed


def _default_rot_std(ms):
    if ms.rotation_std is not None:
        r = np.where(np.isfinite(ms.rotation_std) & (ms.rotation_std > 0), ms.rotation_std, np.nan)
        fill = np.nanmedian(r) if np.isfinite(r).any() else DEFAULT_ROT_STD
        return np.where(np.isfinite(r), r, fill)
    return np.full(ms.n_poses, DEFAULT_ROT_STD)


def _default_std(ms):
    if ms.point_std is not None:
        std = np.where(np.isfinite(ms.point_std) & (ms.point_std > 0), ms.point_std, np.nan)
        fill = np.nanmedian(std) if np.isfinite(std).any() else DEFAULT_POINT_STD
        return np.where(np.isfinite(std), std, fill)
    return np.full((ms.n_poses, ms.n_points), DEFAULT_POINT_STD)


def _combined_weights(e, w, std, n_params, warnings, what="position", unit="mm"):
    """Weights 1/√(σ_i² + σ0²) with σ0² the residual variance the instrument does not explain.

    With several target points (w of shape (N, K, 3)), each point gets its own σ0: markers on
    one rigid body differ in how well they are seen and how firmly they sit.
    """
    r = e.reshape(w.shape) / w
    groups = [np.s_[:, k] for k in range(w.shape[1])] if w.ndim == 3 and w.shape[1] > 1 \
        else [np.s_[...]]
    s0_2 = np.zeros(std.shape)
    for g in groups:
        dof = max(r[g].size - n_params / len(groups), 1)
        s0_2[g] = max(0.0, float(np.sum(r[g] ** 2)) / dof - float(np.mean(std[g] ** 2)))
    if np.all(s0_2 <= 0.25 * float(np.mean(std ** 2))):
        return w
    s0 = np.sqrt(np.unique(s0_2)) * 1e3
    warnings.append(f"model {what} residual σ0 = {', '.join(f'{v:.3f}' for v in s0)} {unit} per "
                    "axis exceeds the instrument's stated noise: weights combine both")
    return np.broadcast_to((1.0 / np.sqrt(std ** 2 + s0_2))[..., None], w.shape).copy()


def _weights_differ(a, b, rtol: float = 0.1, absolute: bool = False) -> bool:
    """Do two weightings differ in more than their overall scale (which does not change a
    plain least-squares fit)? ``absolute``: in scale too (it changes a MAP fit)."""
    ra, rb = (a, b) if absolute else (a / a.mean(), b / b.mean())
    return bool(np.max(np.abs(ra / rb - 1.0)) > rtol)
