"""One identification problem, :class:`_Problem`: its unknowns, weights and start.

The stages are methods of mixins, one module each: :mod:`~calibkit.core.identification.residuals`
(residual and Jacobian), :mod:`~calibkit.core.identification.weights` (variance components),
:mod:`~calibkit.core.identification.selection` (rank test, PRESS), :mod:`~calibkit.core.identification.solver`
(pre-fit, prior, solve) and :mod:`~calibkit.core.identification.result` (the result at the solution).
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import CalibkitError, DataError
from calibkit.core.identification.compliance import gravity_torques
from calibkit.core.identification.levels import (DEFAULT_POINT_STD, DEFAULT_ROT_STD, INSTRUMENT_PARAMS,
                                      TARGET_ROTATION_PARAMS)
from calibkit.core.identification.registration import closed_form_registration
from calibkit.core.identification.residuals import _Residuals
from calibkit.core.identification.result import _ResultStage
from calibkit.core.identification.selection import _Selection
from calibkit.core.identification.solver import _Solver
from calibkit.core.identification.weights import _Weights, _default_rot_std, _default_std


class _Problem(_Residuals, _Weights, _Selection, _Solver, _ResultStage):
    """One identification problem: the unknowns, the weighted residual and its Jacobian, the stages.

    Holds the model, the measurements, the weights (mutated in place when the variance
    components are re-estimated), the instrument start ``T0``, the frozen chain (while only the
    frames are fitted) and the index maps of the unknown vector
    ``x = [model params, compliances, instrument δ (6), target offsets (3K), target rotation (3)]``.
    """

    def __init__(self, model, ms, level, model_names, nominal, compliance, payload_kg,
                 payload_com, orientation, weighting, instrument2base):
        self.model, self.ms = model, ms
        self.n, self.K = n, K = ms.n_poses, ms.n_points
        self.model_names = model_names
        self.use_compliance = use_compliance = level == "full+compliance"
        self.tau = None
        if use_compliance or compliance is not None:
            self.tau = gravity_torques(nominal, ms.q, payload_kg, payload_com)
        self.comp_fixed = None if compliance is None else np.asarray(compliance, float)
        index = {nm: k for k, nm in enumerate(model.param_names)}
        self.model_idx = np.array([index[nm] for nm in model_names], dtype=int)
        target_names = [f"target{k + 1}.{a}" for k in range(K) for a in "xyz"]
        self.comp_names = [f"{j}.compliance" for j in model.joint_names] if use_compliance else []
        self.use_rot = use_rot = ms.rotations is not None if orientation is None else bool(orientation)
        if use_rot and ms.rotations is None:
            raise DataError("orientation=True but the measurements have no orientations.",
                            where=ms.source or "measurement set",
                            fix="Use a 6-DoF probe's data, or orientation=False.")
        rot_names = list(TARGET_ROTATION_PARAMS) if use_rot else []
        self.names = (model_names + self.comp_names + list(INSTRUMENT_PARAMS) + target_names
                      + rot_names)
        self.frames_mask = np.array([nm.startswith(("instrument.", "target"))
                                     for nm in self.names])
        self.frames_only = not (len(model_names) or use_compliance)

        if weighting not in ("auto", "instrument", "uniform"):
            raise CalibkitError(f"Unknown weighting {weighting!r}.",
                                fix="Use 'auto', 'instrument' or 'uniform'.")
        self.std = _default_std(ms) if weighting != "uniform" else np.full((n, K), DEFAULT_POINT_STD)
        self.w = (1.0 / self.std)[:, :, None] * np.ones(3)  # (N, K, 3)
        self.n_pos = n * K * 3
        self.rstd = self.w_rot = None
        if use_rot:
            self.rstd = _default_rot_std(ms) if weighting != "uniform" else \
                np.full(n, DEFAULT_ROT_STD)
            self.w_rot = (1.0 / self.rstd)[:, None] * np.ones(3)  # (N, 3)

        # closed-form start: flange positions (nominal) vs measured point 1
        t_start0 = np.zeros(3 * K)
        self.T_nominal = model.fk(self.q_eff(np.zeros(model.n_joints)))  # no deflection
        if instrument2base is None:  # a start: LM converges from it. When nothing else is
            # fitted before the final solve, σ0 is estimated from it: its residual is within a
            # few % of the optimum's, less than σ0's own sampling error (≈ 1/√(2·dof), 7 % for
            # 100 residuals)
            self.T0, t_off = closed_form_registration(self.T_nominal, ms.points, max_iter=2)
            t_start0 = t_off.ravel()
        else:
            self.T0 = np.asarray(instrument2base, float)
        self.p_all = model.nominal_params.copy()
        self.R_t0 = np.eye(3)
        if use_rot:  # start: chordal mean of the target's rotation in the tool frame
            M = np.einsum("nji,jk,nkl->il", self.T_nominal[:, :3, :3], self.T0[:3, :3],
                          ms.rotations)
            U, _, Vt = np.linalg.svd(M)
            self.R_t0 = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
        # the chain the residuals use instead of the model's while the model is held fixed
        self.frozen = self.T_nominal if self.frames_only else None
        self.x0 = np.concatenate([self.p_all[self.model_idx], np.zeros(len(self.comp_names)),
                                  np.zeros(6), t_start0, np.zeros(len(rot_names))])
        self.prior_full = np.zeros(len(self.names))
        # the instrument's own weights, for the variance components at the solution
        self.w_instr = self.w.copy()
        self.w_rot_instr = self.w_rot.copy() if use_rot else None
