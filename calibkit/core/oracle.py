"""Fast re-calibration against a factory-calibrated controller used as an "oracle".

Kana, S., Gurnani, J., Ramanathan, V., Turlapati, S. H., Ariffin, M. Z., Campolo, D. (2022).
"Fast Kinematic Re-Calibration for Industrial Robot Arms", *Sensors* 22(6), 2295,
https://doi.org/10.3390/s22062295.

The robot's controller holds a factory-calibrated model and reports the tool pose for the
commanded joint angles; the nominal (datasheet) model predicts another pose. The paper closes the
gap with two *linear* regressions instead of a nonlinear identification:

1. **Angular offsets from the orientation error.** The small rotation between the oracle's and
   the model's tool orientations, ``φ = rotvec(R_oracle · R_modelᵀ)`` (base frame, rad), is
   regressed on the orientation rows of the identification Jacobian with respect to the joint
   zero offsets (the ``<joint>.theta`` MDH parameters of the revolute joints — the joint axes
   ``z_i`` in the base frame). Translations do not change the orientation, so this stage sees
   the joint offsets alone.
2. **Link offsets from the position error.** With those offsets applied, the position error
   ``p_oracle − p_model`` (m) is regressed on the position rows of the Jacobian with respect to
   the translational parameters of the chain. The tool position is exactly linear in them (they
   never rotate anything), so this stage is one exact least-squares solve.

"Link offsets" here are the translation parameters of the MDH table: every active ``<joint>.a``
and ``<joint>.d`` plus the base and tool frame translations (``base.x/y/z``, ``tool.x/y/z``).
For a chain whose consecutive axes are perpendicular (the Kinova Gen3: every α = ±90°), these
span exactly the same tool-position corrections as a free xyz offset on every joint frame (the
paper's frame-table view, ``p_n + Δp_n``): a link's body translation along ``x_{i-1}`` is
``a_{i-1}``, along ``z_{i-1}`` is ``d_{i-1}`` and along ``±y_{i-1} = ∓z_i`` is ``d_i``. The
redundant directions (e.g. ``joint_1.d`` vs ``base.z``) are resolved by the minimum-norm
least-squares solution; the calibrated model's forward kinematics do not depend on that choice.

Both stages are linearisations around the current model. Stage 2 is exact; stage 1 has an
O(δ²) linearisation error (δ the joint offsets, ~1e-5 rad for δ ≈ 0.5°). ``iterations > 1``
repeats both stages around the updated model (the paper's optional second pass), which drives
stage 1 to the nonlinear least-squares optimum.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import DataError, ModelError
from calibkit.core.kinematics import KinematicModel

__all__ = ["OracleCalibration", "identify_from_oracle", "link_offset_parameters",
           "virtual_oracle"]

_TRANSLATION_SUFFIXES = (".a", ".d")
_FRAME_TRANSLATIONS = ("base.x", "base.y", "base.z", "tool.x", "tool.y", "tool.z")
_RANK_RTOL = 1e-8  # relative singular-value threshold of both regressions


def link_offset_parameters(model: KinematicModel) -> list[str]:
    """Names of the translational ("link offset") parameters of ``model``, stage 2's unknowns.

    Every active ``<joint>.a`` and ``<joint>.d`` (for a prismatic joint ``d`` is also its zero
    offset) and the base and tool translations ``base.x/y/z``, ``tool.x/y/z``.

    Parameters
    ----------
    model : KinematicModel

    Returns
    -------
    list of str, in ``model.param_names`` order.
    """
    return [n for n in model.param_names
            if (n.endswith(_TRANSLATION_SUFFIXES) and not n.startswith(("base.", "tool.")))
            or n in _FRAME_TRANSLATIONS]


def _angular_parameters(model: KinematicModel) -> list[str]:
    return [f"{j.name}.theta" for j in model.joints if j.type == "revolute"]


@dataclass
class OracleCalibration:
    """Result of :func:`identify_from_oracle`. Lengths m, angles rad unless a key says ``_mm``.

    Attributes
    ----------
    nominal : KinematicModel
        The model the calibration started from.
    model : KinematicModel
        Calibrated model: nominal + angular offsets + link offsets (``model.fk`` predicts the
        oracle).
    angular_model : KinematicModel
        Nominal + angular offsets only (the paper's intermediate model).
    params : (P,) array
        Active parameters of the calibrated model, in ``nominal.param_names`` order.
    joint_names : list of str, length n
    angular_offsets : (n,) array, rad
        Identified joint zero offsets (added to the MDH θ of each revolute joint; 0 for a
        prismatic joint, whose offset is the link offset ``<joint>.d``). The robot's true joint
        angle is ``q_reading + angular_offsets``.
    link_names : list of str, length L
        Stage 2's unknowns (:func:`link_offset_parameters`).
    link_offsets : (L,) array, m
        Identified corrections to those parameters (minimum-norm where they are redundant).
    link_rank : int
        Rank of stage 2's regression (``L - link_rank`` directions are redundant).
    angular_condition : float
        Condition number of stage 1's regression (last pass).
    stages : list of dict
        One entry per pass and stage: ``pass`` (1-based), ``stage`` (``"angular"`` or
        ``"linear"``), ``n_poses``, and before/after statistics of that stage's own residual —
        ``rot_rms_before_mrad`` / ``rot_rms_after_mrad`` (orientation-error norm) for stage 1,
        ``pos_rms_before_mm`` / ``pos_rms_after_mm`` / ``pos_max_after_mm`` for stage 2 — plus
        the position RMS after stage 1 (``pos_rms_after_mm``) for reference.
    iterations : int
    """

    nominal: KinematicModel
    model: KinematicModel
    angular_model: KinematicModel
    params: np.ndarray
    joint_names: list
    angular_offsets: np.ndarray
    link_names: list
    link_offsets: np.ndarray
    link_rank: int
    angular_condition: float
    stages: list = field(default_factory=list)
    iterations: int = 1

    def angular_offsets_dict(self) -> dict[str, float]:
        """``{joint name: zero offset (rad)}``."""
        return dict(zip(self.joint_names, map(float, self.angular_offsets)))

    def link_offsets_dict(self) -> dict[str, float]:
        """``{parameter name: correction (m)}`` of the link offsets."""
        return dict(zip(self.link_names, map(float, self.link_offsets)))

    def errors(self, q, oracle_tool2base, which: str = "calibrated") -> np.ndarray:
        """Pose errors of a model against oracle poses, ``[p_oracle − p_model, φ]``.

        Parameters
        ----------
        q : (N, n) array
            Joint readings (rad / m).
        oracle_tool2base : (N, 4, 4) array
            Poses the oracle reports for ``q``.
        which : {"calibrated", "angular", "nominal"}
            The model to compare: :attr:`model`, :attr:`angular_model` or :attr:`nominal`.

        Returns
        -------
        (N, 6) array
            Position error (m) and small-rotation error (rad, base frame) per pose.
        """
        models = {"calibrated": self.model, "angular": self.angular_model,
                  "nominal": self.nominal}
        if which not in models:
            raise DataError(f"Unknown model {which!r}.", where="OracleCalibration.errors",
                            fix=f"Use one of {list(models)}.")
        m = models[which]
        q, T = _check_inputs(m, q, oracle_tool2base)
        return se3.pose_error(T, m.fk(q))

    def evaluate(self, q, oracle_tool2base, which: str = "calibrated") -> dict:
        """Position-error statistics on (hold-out) oracle poses.

        Parameters
        ----------
        q, oracle_tool2base, which
            As in :meth:`errors`.

        Returns
        -------
        dict
            :func:`calibkit.core.identification.position_error_stats` of the position error (``mean_mm``,
            ``std_mm``, ``max_mm``, ``rms_mm``...), plus ``rot_rms_mrad`` and ``rot_max_mrad``
            of the orientation-error norm.
        """
        from calibkit.core.identification import position_error_stats

        e = self.errors(q, oracle_tool2base, which)
        out = position_error_stats(e[:, :3])
        rot = np.linalg.norm(e[:, 3:], axis=1) * 1e3
        out["rot_rms_mrad"] = float(np.sqrt(np.mean(rot ** 2)))
        out["rot_max_mrad"] = float(rot.max())
        return out

    def summary(self) -> dict:
        """JSON-ready headline: offsets, stage residuals, rank and conditioning."""
        return {"method": "Kana et al. 2022 (oracle, two linear regressions)",
                "iterations": self.iterations,
                "angular_offsets_rad": self.angular_offsets_dict(),
                "link_offsets_m": self.link_offsets_dict(),
                "link_rank": self.link_rank, "n_link_params": len(self.link_names),
                "angular_condition": self.angular_condition,
                "stages": [dict(s) for s in self.stages]}


# ---------------------------------------------------------------------- input checks
def _check_inputs(model, q, oracle_tool2base):
    if not isinstance(model, KinematicModel):
        raise ModelError(f"Expected a KinematicModel, got {type(model).__name__}.",
                         where="identify_from_oracle(model=...)",
                         fix="Load one with calibkit.load_model(...).")
    where = f"oracle data for model {model.name} (joints {model.joint_names})"
    try:
        q = np.asarray(q, dtype=float)
        T = np.asarray(oracle_tool2base, dtype=float)
    except (TypeError, ValueError):
        raise DataError("Joint readings and oracle poses must be numeric arrays.",
                        where=where,
                        fix=("pass joint readings (N, n) in rad and oracle poses (N, 4, 4) as "
                             "numbers.")) from None
    if q.ndim == 1:
        q = q[None, :]
    if T.ndim == 2:
        T = T[None]
    if q.ndim != 2 or q.shape[1] != model.n_joints:
        raise DataError(f"Joint array has shape {q.shape}, expected (N, {model.n_joints}).",
                        where=where, fix="Pass one row per pose, one column per joint "
                        "(rad / m), in model.joint_names order.")
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise DataError(f"Oracle poses have shape {T.shape}, expected (N, 4, 4) tool2base.",
                        where=where, fix="Pass one homogeneous 4x4 tool2base matrix per pose.")
    if T.shape[0] != q.shape[0]:
        raise DataError(f"{q.shape[0]} joint rows but {T.shape[0]} oracle poses.",
                        where=where, fix="Give exactly one oracle pose per joint row.")
    bad = np.flatnonzero(~np.isfinite(q).all(axis=1) | ~np.isfinite(T).all(axis=(1, 2)))
    if bad.size:
        raise DataError(f"{bad.size} poses have NaN or infinite values (pose indices "
                        f"{bad[:10].tolist()}).", where=where,
                        fix="Drop those poses (failed controller reads) before calibrating.")
    R = T[:, :3, :3]
    orth = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.flatnonzero((orth > 1e-6) | (np.abs(det - 1.0) > 1e-6)
                         | (np.abs(T[:, 3] - [0, 0, 0, 1]).max(axis=1) > 1e-12))
    if bad.size:
        raise DataError(f"{bad.size} oracle poses are not rigid transforms (rotation not "
                        f"orthonormal with det +1, or last row not [0 0 0 1]); pose indices "
                        f"{bad[:10].tolist()}.", where=where,
                        fix="Convert the controller's pose (e.g. xyz + Euler angles) to a 4x4 "
                        "matrix with full precision, in metres.")
    spread = np.ptp(T[:, :3, 3], axis=0).max() if len(T) > 1 else 0.0
    if spread > 50:
        raise DataError(f"Oracle positions span {spread:.0f} units: they look like millimetres.",
                        where=where, fix="Convert the controller's positions to metres.")
    return q, T


def _lstsq(A, b, rtol=_RANK_RTOL):
    """Minimum-norm least squares by SVD; returns (x, rank, singular values)."""
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    keep = s > rtol * (s[0] if s.size else 0.0)
    x = Vt[keep].T @ ((U[:, keep].T @ b) / s[keep])
    return x, int(keep.sum()), s


def _rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2))) if np.size(x) else 0.0


# ---------------------------------------------------------------------- the method
def identify_from_oracle(model: KinematicModel, q, oracle_tool2base, iterations: int = 1,
                         link_params=None) -> OracleCalibration:
    """Joint angular offsets and link offsets from oracle poses (Kana et al. 2022).

    Parameters
    ----------
    model : KinematicModel
        Nominal model (datasheet). Not modified.
    q : (N, n) array
        Commanded joint angles / readings, rad (revolute) or m (prismatic), columns in
        ``model.joint_names`` order.
    oracle_tool2base : (N, 4, 4) array
        The tool2base pose the factory-calibrated controller reports for each row of ``q``
        (full 6-D pose; m). Same base and tool frames as ``model``.
    iterations : int, optional
        Passes of (stage 1, stage 2), each linearised around the previous pass's model. 1 is
        the paper's method; 2 is "iterate once".
    link_params : list of str, optional
        Stage 2's unknowns; default :func:`link_offset_parameters` (every translation
        parameter). Each must be a translation (``.a``, ``.d``, ``base./tool.x|y|z``).

    Returns
    -------
    OracleCalibration
        Angular offsets (n,) rad, link offsets (L,) m, calibrated and angular-only models and
        the residuals of every stage.

    Raises
    ------
    DataError
        Mismatched shapes, NaN/inf, non-rigid oracle poses, millimetres, or poses that do not
        separate the joint offsets (stage 1 rank-deficient: sweep each joint alone, as in the
        paper's Fig. 2).
    ModelError
        Not a KinematicModel, unknown or non-translational ``link_params``.

    Notes
    -----
    Stage 1 solves ``J_ω Δθ ≈ φ`` with ``φ_k = rotvec(R_oracle,k · R_model,kᵀ)`` and ``J_ω`` the
    orientation rows of :meth:`KinematicModel.identification_jacobian` (``kind="pose"``)
    restricted to the revolute ``<joint>.theta`` columns (3N × n). Stage 2 solves
    ``J_v Δt ≈ p_oracle − p_model`` on the translation columns (3N × L) with the minimum-norm
    SVD solution. Neither stage weights the rows (the oracle is noise-free to the paper).
    """
    q, T = _check_inputs(model, q, oracle_tool2base)
    if not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise DataError(f"iterations = {iterations!r} is not a positive integer.",
                        where="identify_from_oracle(iterations=...)", fix="Use 1 or 2.")
    index = {n: k for k, n in enumerate(model.param_names)}
    ang_names = _angular_parameters(model)
    if not ang_names:
        raise ModelError("The model has no revolute joint, so there is no angular offset.",
                         where=f"model {model.name}",
                         fix="use the oracle on a model with revolute joints only.")
    if link_params is None:
        link_names = link_offset_parameters(model)
    else:
        link_names = list(link_params)
        allowed = set(link_offset_parameters(model))
        bad = [n for n in link_names if n not in allowed]
        if bad:
            raise ModelError(f"Not translational parameters of this model: {bad}.",
                             where="identify_from_oracle(link_params=...)",
                             fix=f"Choose among link_offset_parameters(model) "
                             f"({len(allowed)} names).")
    ang_idx = np.array([index[n] for n in ang_names])
    lin_idx = np.array([index[n] for n in link_names], dtype=int)
    rev_joint = np.array([j.type == "revolute" for j in model.joints])

    N = q.shape[0]
    p = model.nominal_params.copy()
    stages = []
    cond = float("nan")
    link_rank = 0
    for it in range(1, iterations + 1):
        # ---- stage 1: angular offsets from the orientation error
        F = model.fk(q, p)
        e = se3.pose_error(T, F)
        J = model.identification_jacobian(q, p, kind="pose").reshape(N, 6, -1)
        Jw = J[:, 3:, :][:, :, ang_idx].reshape(3 * N, -1)
        rot_before = np.linalg.norm(e[:, 3:], axis=1)
        dtheta, rank, s = _lstsq(Jw, e[:, 3:].ravel())
        cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
        if rank < len(ang_names):
            _, _, Vt = np.linalg.svd(Jw, full_matrices=False)
            null = Vt[-1]
            worst = [ang_names[k].split(".")[0] for k in np.argsort(-np.abs(null))[:2]]
            raise DataError(
                f"The poses cannot separate the joint offsets (orientation regression has rank "
                f"{rank} of {len(ang_names)}; hardest to tell apart: {worst}).",
                where=f"pass {it}, stage 1 (angular offsets), {N} poses",
                fix="Add poses that sweep each joint alone (odd joints over ±π, even joints "
                "over ±π/2), as in Kana et al. 2022, Fig. 2.")
        p[ang_idx] += dtheta
        F = model.fk(q, p)
        e = se3.pose_error(T, F)
        stages.append({"pass": it, "stage": "angular", "n_poses": N,
                       "rot_rms_before_mrad": _rms(rot_before) * 1e3,
                       "rot_rms_after_mrad": _rms(np.linalg.norm(e[:, 3:], axis=1)) * 1e3,
                       "pos_rms_after_mm": _rms(np.linalg.norm(e[:, :3], axis=1)) * 1e3,
                       "condition_number": cond})
        # ---- stage 2: link offsets from the position error (exactly linear)
        if lin_idx.size:
            pos_before = np.linalg.norm(e[:, :3], axis=1)
            Jv = model.identification_jacobian(q, p, kind="position")[:, lin_idx]
            dt, link_rank, _ = _lstsq(Jv, e[:, :3].ravel())
            p[lin_idx] += dt
            e = se3.pose_error(T, model.fk(q, p))
            pos_after = np.linalg.norm(e[:, :3], axis=1)
            stages.append({"pass": it, "stage": "linear", "n_poses": N,
                           "pos_rms_before_mm": _rms(pos_before) * 1e3,
                           "pos_rms_after_mm": _rms(pos_after) * 1e3,
                           "pos_max_after_mm": float(pos_after.max()) * 1e3,
                           "rank": link_rank, "n_params": int(lin_idx.size)})

    p_ang = model.nominal_params.copy()
    p_ang[ang_idx] = p[ang_idx]
    angular = np.zeros(model.n_joints)
    angular[rev_joint] = p[ang_idx] - model.nominal_params[ang_idx]
    return OracleCalibration(
        nominal=model, model=model.with_params(p), angular_model=model.with_params(p_ang),
        params=p, joint_names=list(model.joint_names), angular_offsets=angular,
        link_names=link_names, link_offsets=p[lin_idx] - model.nominal_params[lin_idx],
        link_rank=link_rank, angular_condition=cond, stages=stages, iterations=int(iterations))


# ---------------------------------------------------------------------- the virtual oracle
def virtual_oracle(robot, q_cmd) -> np.ndarray:
    """The pose a factory-calibrated controller would report, from the virtual cell's truth.

    Moves the true robot (:class:`calibkit.sim.TrueRobot`, or anything with ``move_to`` and
    ``true_tool2base``) to each command and returns pinocchio's true tool pose at the true joint
    angles. For tests and benchmarks: it reads ground truth. Use a noise-free ``SimConfig``
    (no compliance, backlash, quantisation or repeatability noise) for a deterministic oracle.

    Parameters
    ----------
    robot : calibkit.sim.TrueRobot
    q_cmd : (N, n) array
        Commanded joint readings, rad / m.

    Returns
    -------
    (N, 4, 4) array
        True tool2base per command.
    """
    q_cmd = np.atleast_2d(np.asarray(q_cmd, dtype=float))
    out = np.empty((q_cmd.shape[0], 4, 4))
    for k, qc in enumerate(q_cmd):
        out[k] = robot.true_tool2base(robot.move_to(qc))
    return out
