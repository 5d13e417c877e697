"""The identification pose plan: candidates, optimal selection, visiting order and forecast.

:func:`plan_poses` is the planner's one call: feasible candidates
(:mod:`~calibkit.core.feasibility`), the identification problem
(:mod:`~calibkit.steps.collect.poses.design`), the selection (:mod:`~calibkit.steps.collect.poses.selection`) — of a given
size, or the smallest that reaches a target forecast RMS — the visiting order
(:mod:`~calibkit.steps.collect.poses.travel`) and the accuracy forecast
(:mod:`~calibkit.steps.collect.poses.forecasting`). The :class:`PosePlan` it returns holds all of it and
exports the joint targets (CSV, URScript). The planner never looks at a virtual cell's truth.

Shapes and units: joint targets (N, n) rad / m in visiting order; forecasts in mm; times s.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from calibkit.core import observability
from calibkit.core.errors import CalibkitError
from calibkit.core.kinematics import KinematicModel
from calibkit.steps.collect.poses.design import IdentificationDesign
from calibkit.core.feasibility import Candidates, CollisionModel, _rng, candidate_poses
from calibkit.steps.collect.poses.forecasting import Forecast, forecast
from calibkit.io.plan_csv import write_plan_csv
from calibkit.steps.collect.poses.robot_noise import RobotNoise
from calibkit.steps.collect.poses.selection import Selection, select_poses
from calibkit.steps.collect.poses.travel import _move_time, order_for_travel


@dataclass
class PosePlan:
    """An identification pose plan, ready to run or export.

    Attributes
    ----------
    q : (N, n) array
        Joint targets in visiting order, rad / m.
    joint_names : list of str
    level, criterion : str
    estimated : list of str
        Unknowns identification will estimate from it.
    removed : dict
        Unknowns no pose can tell apart from others, with reasons.
    values : dict
        Criterion values of the plan (``logdet``, O1–O5 of the scaled Jacobian as
        :func:`calibkit.core.observability.observability_indices` defines them, ``a_trace``,
        greedy vs exchange values).
    forecast : Forecast
    design : IdentificationDesign
    candidates : Candidates
    selection : Selection
    instrument : TrackerSetup or CameraSetup
    collision : CollisionModel
    approach_offset, settle_s : float
        Unidirectional approach offset (rad / m) and settle time (s) of the plan.
    seconds : dict
        Time spent on candidates, selection and the forecast, s.
    warnings : list of str
    """

    q: np.ndarray
    joint_names: list
    level: str
    criterion: str
    estimated: list
    removed: dict
    values: dict
    forecast: Forecast
    design: IdentificationDesign
    candidates: Candidates
    selection: Selection
    instrument: object
    collision: CollisionModel
    approach_offset: float
    settle_s: float
    seconds: dict
    warnings: list = field(default_factory=list)

    @property
    def n_poses(self) -> int:
        return len(self.q)

    def spread(self) -> dict:
        """How widely the plan covers the workspace: reach, height, orientations, separation."""
        m = self.design.model
        T = m.fk(self.q)
        p = T[:, :3, 3]
        z = T[:, :3, 2]
        d = np.linalg.norm(self.q[:, None] - self.q[None], axis=2)
        d[np.diag_indices(len(d))] = np.inf
        return {"reach_min_m": float(np.linalg.norm(p, axis=1).min()),
                "reach_max_m": float(np.linalg.norm(p, axis=1).max()),
                "height_range_m": float(np.ptp(p[:, 2])),
                "tool_z_resultant": float(np.linalg.norm(z.mean(axis=0))),
                "joint_range_deg": np.degrees(np.ptp(self.q, axis=0)).tolist(),
                "min_pose_distance_rad": float(d.min())}

    def estimated_duration_s(self, joint_speed: float = 1.0, joint_accel: float = 2.0) -> float:
        """Time to run the plan: moves (via the pre-positions) plus settle times, s."""
        pre = self.q - self.approach_offset
        t = _move_time(pre[1:] - self.q[:-1], joint_speed, joint_accel).sum()
        t += _move_time(self.q - pre, joint_speed, joint_accel).sum()
        return float(t + self.settle_s * len(self.q))

    def summary(self) -> dict:
        """JSON-ready headline for the step result."""
        return {"n_poses": self.n_poses, "level": self.level, "criterion": self.criterion,
                "n_estimated": len(self.estimated), "estimated": list(self.estimated),
                "removed": dict(self.removed),
                "criterion_values": {k: float(v) for k, v in self.values.items()},
                "predicted_rms_mm": self.forecast.rms_mm, "predicted_p95_mm": self.forecast.p95_mm,
                "predicted_validation_rms_mm": self.forecast.validation_rms_mm,
                "predicted_validation_p95_mm": self.forecast.validation_p95_mm,
                "n_candidates": len(self.candidates),
                "candidates_sampled": self.candidates.n_sampled,
                "candidates_rejected": dict(self.candidates.rejected),
                "exchanges": self.selection.exchanges, "spread": self.spread(),
                "approach_offset": self.approach_offset, "settle_s": self.settle_s,
                "estimated_duration_s": self.estimated_duration_s(),
                "instrument": self.instrument.describe(),
                "robot_noise": self.design.robot_noise.describe(),
                "planning_s": {k: float(v) for k, v in self.seconds.items()},
                "warnings": list(self.warnings)}

    def to_csv(self, path, role: str = "fit"):
        """Write the joint targets (see :func:`write_plan_csv`)."""
        return write_plan_csv(path, self.q, self.joint_names, role=role,
                              meta={"robot": self.design.model.name, "level": self.level,
                                    "criterion": self.criterion,
                                    "approach_offset": self.approach_offset,
                                    "settle_s": self.settle_s})

    def to_urscript(self, path=None, **kw) -> str:
        """URScript program visiting the plan (see :func:`calibkit.io.urscript.plan_program`)."""
        from calibkit.io import urscript

        m = self.design.model
        kw.setdefault("approach_offset", self.approach_offset)
        kw.setdefault("settle_s", self.settle_s)
        kw.setdefault("title", f"calibkit pose plan: {m.name}, level {self.level}, "
                               f"criterion {self.criterion}, {self.n_poses} poses")
        text = urscript.plan_program(self.q, lower=m.lower, upper=m.upper,
                                     name=kw.pop("name", "calibkit_plan"), **kw)
        if path is not None:
            urscript.write(path, text)
        return text


def plan_poses(model: KinematicModel, instrument, level: str = "full", n_poses: int | None = 30,
               *, target_rms_mm: float | None = None, criterion: str = "D",
               n_candidates: int = 5000,
               rng=None, candidates: Candidates | None = None, workspace_q=None,
               payload_kg: float = 0.0, payload_com=(0.0, 0.0, 0.0),
               robot_noise: RobotNoise | None = None, exchange: bool = True,
               min_separation: float = 0.1, approach_offset: float = 0.01, settle_s: float = 2.0,
               max_poses: int = 200, order: bool = True, rtol: float = 1e-6,
               collision: CollisionModel | None = None, **candidate_kw) -> PosePlan:
    """Plan the poses of an identification: candidates, optimal selection, forecast.

    Parameters
    ----------
    model : KinematicModel
        The robot's nominal model.
    instrument : TrackerSetup or CameraSetup
        Roughly where the instrument is and where the target sits on the tool.
    level : str
        Identification level (:data:`calibkit.core.identification.LEVELS`).
    n_poses : int or None
        Number of poses; None with ``target_rms_mm``: the smallest plan that reaches it.
    target_rms_mm : float, optional
        Required predicted RMS model error over the workspace (:attr:`Forecast.rms_mm`), mm.
    criterion : {"D", "A", "I"}
    n_candidates : int
    rng : numpy.random.Generator or int
    candidates : Candidates, optional
        Reuse candidates (then ``n_candidates`` and ``candidate_kw`` are ignored).
    workspace_q : (W, n) array, optional
        Poses of the forecast map (and of the I criterion); default: 300 candidates the plan
        does not use.
    payload_kg, payload_com
        Declared payload (compliance level), kg and m in the tool frame.
    robot_noise : RobotNoise, optional
        The robot's own non-repeatable error (from a repeatability test or the data sheet);
        counted by the selection and the forecast.
    exchange : bool
        Exchange (Fedorov + DETMAX) after the greedy selection.
    min_separation : float
        Minimum joint distance between chosen poses, rad.
    approach_offset : float
        Unidirectional approach offset, rad / m; the joint-limit margin must exceed it.
    settle_s : float
        Settle (and measure) time per pose, s.
    max_poses : int
        Upper bound when searching the smallest plan.
    order : bool
        Reorder the chosen poses for short, collision-free moves.
    rtol : float
        Observability threshold (as identify's).
    collision : CollisionModel, optional
    **candidate_kw
        Passed to :func:`candidate_poses` (margin, cone_margin, beam_clearance, ...).

    Returns
    -------
    PosePlan
    """
    rng = _rng(rng)
    margin = candidate_kw.get("margin", 0.1)
    if approach_offset > margin:
        raise CalibkitError(f"The approach offset {approach_offset} exceeds the joint-limit margin "
                            f"{margin}: pre-positions could fall outside the limits.",
                            where="plan_poses", fix="Use margin >= approach_offset.")
    if n_poses is None and target_rms_mm is None:
        raise CalibkitError("Give n_poses or target_rms_mm.", where="plan_poses",
                            fix="pass n_poses=N or target_rms_mm=E (calibkit then picks N).")
    if collision is None:
        collision = CollisionModel(model, instrument.target_offset)
    if candidates is None:
        candidates = candidate_poses(model, instrument, n_candidates, rng, collision=collision,
                                     **candidate_kw)
    t0 = time.perf_counter()
    design = IdentificationDesign(model, level, instrument, payload_kg, payload_com, robot_noise)
    design.fit_identifiable(candidates.q, rtol=rtol)
    t_design = time.perf_counter() - t0
    if workspace_q is None:
        pick = rng.choice(len(candidates), size=min(300, len(candidates)), replace=False)
        workspace_q = candidates.q[pick]
    warnings = []
    if n_poses is not None:
        sel = select_poses(design, candidates, n_poses, criterion, exchange=exchange,
                           min_separation=min_separation, workspace_q=workspace_q)
    else:
        sel = _smallest_plan(design, candidates, target_rms_mm, criterion, exchange,
                             min_separation, workspace_q, max_poses)
    q = candidates.q[sel.index]
    t1 = time.perf_counter()
    if order:
        idx, w = order_for_travel(q, collision, approach_offset=approach_offset)
        q, sel.index = q[idx], sel.index[idx]
        warnings += w
    t_order = time.perf_counter() - t1
    t2 = time.perf_counter()
    fc = forecast(design, q, workspace_q)
    t_fc = time.perf_counter() - t2
    if target_rms_mm is not None and fc.rms_mm > target_rms_mm:
        warnings.append(f"predicted RMS {fc.rms_mm:.4f} mm exceeds the target {target_rms_mm} mm")
    values = _plan_values(design, q, sel)
    return PosePlan(q=q, joint_names=list(model.joint_names), level=level, criterion=criterion,
                    estimated=design.names, removed=dict(design.removed), values=values,
                    forecast=fc, design=design, candidates=candidates, selection=sel,
                    instrument=instrument, collision=collision, approach_offset=approach_offset,
                    settle_s=settle_s,
                    seconds={"candidates_s": candidates.seconds, "design_s": t_design,
                             "select_s": sel.seconds, "order_s": t_order, "forecast_s": t_fc},
                    warnings=warnings)


def _plan_values(design, q, sel) -> dict:
    J = design.jacobian(q) / design.sigma_stated(q)[:, :, None, None]
    J = J.reshape(-1, len(design.names))
    s = np.linalg.svd(observability.scale_columns(J)[0], compute_uv=False)
    out = dict(observability.observability_indices(s, len(q)))
    Gs = design.scaled(q).reshape(-1, len(design.names))
    M = Gs.T @ Gs
    out["logdet"] = float(np.linalg.slogdet(M)[1])
    model_mask = ~design.frames_mask[design.keep]
    Minv = np.linalg.pinv(M, hermitian=True)
    if not model_mask.any():
        model_mask[:] = True
    out["a_trace"] = float(np.trace(Minv[np.ix_(model_mask, model_mask)]))
    out["condition_number"] = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    out["greedy_value"] = sel.greedy_value
    out["exchange_value"] = sel.value
    return out


def _smallest_plan(design, candidates, target_rms_mm, criterion, exchange, min_sep, ws, max_poses):
    """The fewest poses whose forecast reaches the target.

    The greedy path is sequential, so one greedy run of ``max_poses`` gives every size's
    greedy plan: the first size whose forecast reaches the target starts the search; the
    exchanged plan of that size is then shrunk one pose at a time while it still reaches it.
    """
    qc = candidates.q if isinstance(candidates, Candidates) else np.asarray(candidates, float)
    n_min = math.ceil(int(design.keep.sum()) / (3 * design.n_points)) + 1
    n_max = min(max_poses, len(qc))
    path = select_poses(design, qc, n_max, criterion, exchange=False, min_separation=min_sep,
                        workspace_q=ws).index

    def rms(idx):
        return forecast(design, qc[idx], ws).rms_mm

    n0 = next((n for n in range(n_min, n_max + 1) if rms(path[:n]) <= target_rms_mm), None)
    if n0 is None:
        raise CalibkitError(f"Even {n_max} poses do not reach a predicted RMS of "
                            f"{target_rms_mm} mm (best {rms(path):.4f} mm).",
                            where="plan_poses", fix="Relax the target, use a better "
                            "instrument, or raise max_poses / the number of candidates.")
    best = select_poses(design, qc, n0, criterion, exchange=exchange, min_separation=min_sep,
                        workspace_q=ws)
    if rms(best.index) > target_rms_mm:  # the exchange optimised another criterion
        best = select_poses(design, qc, n0, criterion, exchange=False, min_separation=min_sep,
                            workspace_q=ws)
    n = n0
    while n - 1 >= n_min:
        s = select_poses(design, qc, n - 1, criterion, exchange=exchange,
                         min_separation=min_sep, workspace_q=ws)
        if rms(s.index) > target_rms_mm:
            break
        best, n = s, n - 1
    return best
