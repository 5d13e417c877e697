"""Feasible candidate poses: inside the limits, free of collision, target in sight.

Joint positions are drawn uniformly inside the joint limits shrunk by a margin (the margin must
leave room for the unidirectional approach from below), and kept when

* the arm is free of **self-collision**: every link is a *capsule* (a segment between
  consecutive frame origins of the nominal model's ``joint_frames`` — base, MDH frames 1..n,
  tool — swollen by ``link_radius``), plus a thin capsule for the target nest (tool origin to
  the target); every pair of non-adjacent capsules must be apart. Pairs that touch in almost
  every configuration (≥ 95 % of random samples, like MoveIt's "always in collision" pairs:
  consecutive wrist bodies) are structural and not tested. This is a mesh-free geometric check
  on the kinematic skeleton, not the robot's CAD: keep ``link_radius`` generous;
* every moving capsule and the target stay above the floor (``floor_z`` in the base frame);
* the target is **in range and in line of sight** of the tracker (range limits, beam inside the
  SMR's acceptance cone less ``cone_margin``, beam clear of every link capsule by
  ``beam_clearance``) — or, for a camera, inside its field of view and facing it.

:func:`check_poses` gives the reason of each pose (:data:`REASONS`, in the order the tests
run, cheap ones first), :func:`candidate_poses` draws feasible ones in vectorised batches.
Segment–segment distance: Ericson, "Real-Time Collision Detection" (2005), §5.1.9.

Shapes and units: joint positions (N, n) rad / m, capsule end points (N, S, 3) m in the base
frame, radii and clearances m, margins rad / m.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from calibkit.core.errors import CalibkitError
from calibkit.core.kinematics import KinematicModel

# reason codes of :func:`check_poses`, in the order they are tested
REASONS = ("ok", "joint_limits", "floor", "self_collision", "range", "incidence", "occluded")
_OK, _LIMITS, _FLOOR, _SELF, _RANGE, _INCIDENCE, _OCCLUDED = range(len(REASONS))


def _rng(rng) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise CalibkitError(f"rng must be a numpy Generator or an integer seed, not {type(rng)}.",
                        fix="Pass numpy.random.default_rng(seed).")


def _points(v, where: str) -> np.ndarray:
    p = np.atleast_2d(np.asarray(v, float))
    if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
        raise CalibkitError(f"{where} must be (3,) or (K, 3) finite values in m, got shape "
                            f"{np.shape(v)}.", where=where,
                            fix="give points as (3,) or (K, 3) finite values in metres.")
    if np.abs(p).max() > 2.0:
        raise CalibkitError(f"{where} is {np.abs(p).max():.0f} from the flange: it looks like "
                            "millimetres where metres are expected.", where=where,
                            fix="Give the target offset in metres.")
    return p


def segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Shortest distance between segments p0–p1 and q0–q1, batched.

    Ericson, "Real-Time Collision Detection", §5.1.9; degenerate segments are points.

    Parameters
    ----------
    p0, p1, q0, q1 : (..., 3) arrays (broadcast together), m

    Returns
    -------
    (...) array, m
    """
    p0, p1, q0, q1 = np.broadcast_arrays(*(np.asarray(a, float) for a in (p0, p1, q0, q1)))
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    eps = 1e-14
    a_ok, e_ok = a > eps, e > eps
    denom = a * e - b * b
    safe = np.where(denom > eps * np.maximum(a * e, eps), denom, 1.0)
    s = np.where(denom > eps * np.maximum(a * e, eps), np.clip((b * f - c * e) / safe, 0, 1), 0.0)
    s = np.where(e_ok, s, np.clip(-c / np.where(a_ok, a, 1.0), 0, 1))
    t = np.where(e_ok, (b * s + f) / np.where(e_ok, e, 1.0), 0.0)
    a_safe = np.where(a_ok, a, 1.0)
    s = np.where(t < 0, np.clip(-c / a_safe, 0, 1),
                 np.where(t > 1, np.clip((b - c) / a_safe, 0, 1), s))
    t = np.clip(t, 0, 1)
    s = np.where(a_ok, s, 0.0)
    t = np.where(a_ok, t, np.where(e_ok, np.clip(f / np.where(e_ok, e, 1.0), 0, 1), 0.0))
    diff = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    return np.linalg.norm(diff, axis=-1)


class CollisionModel:
    """Capsule self-collision and floor model of a serial arm, built on its nominal frames.

    Capsule ``k`` (k = 0..n) joins the origins of frames k and k + 1 of
    :meth:`~calibkit.core.kinematics.KinematicModel.joint_frames` (base, MDH frames 1..n, tool);
    capsule n + 1 + j is the nest from the tool origin to target point j. Pairs that are
    adjacent in the chain, or that touch in at least ``always_fraction`` of random
    configurations (structural contact, e.g. consecutive wrist bodies), are not tested.

    Parameters
    ----------
    model : KinematicModel
    target_offset : (K, 3) array_like, optional
        Target points in the tool frame, m (adds the nest capsules).
    link_radius : float or (n + 1,) array_like
        Capsule radius of each link, m.
    nest_radius : float
        Radius of the target nest capsules, m.
    floor_z : float or None
        Height of the floor in the base frame, m: every capsule from the shoulder on, and
        every target, must stay above it. None: no floor.
    clearance : float
        Extra distance required between capsules and to the floor, m.
    always_fraction : float
        Pairs touching in at least this fraction of samples are structural.
    n_samples : int
        Random configurations used to find structural pairs (a fixed-seed generator).
    mount_links : int
        The last links, which carry the target (wrist body and flange), are not tested for
        occluding the instrument's line of sight: the target sits inside their capsules, and
        the acceptance cone already rules out a beam through them.
    """

    def __init__(self, model: KinematicModel, target_offset=None, link_radius=0.07,
                 nest_radius: float = 0.015, floor_z: float | None = 0.0,
                 clearance: float = 0.0, always_fraction: float = 0.95, n_samples: int = 2000,
                 mount_links: int = 2):
        self.model = model
        self.mount_links = int(mount_links)
        n = model.n_joints
        self.target_offset = (np.zeros((0, 3)) if target_offset is None
                              else _points(target_offset, "target_offset"))
        K = len(self.target_offset)
        r = np.broadcast_to(np.asarray(link_radius, float), (n + 1,)).copy()
        if np.any(r < 0) or not np.all(np.isfinite(r)):
            raise CalibkitError("link_radius must be non-negative (m).", where="CollisionModel",
                                fix="give link_radius as a length >= 0 in metres.")
        self.radius = np.concatenate([r, np.full(K, float(nest_radius))])
        self.n_links = n + 1
        self.floor_z = None if floor_z is None else float(floor_z)
        self.clearance = float(clearance)
        # links i < j - 1; each nest against every link but the one it sits on (link n)
        pairs = [(i, j) for i in range(n + 1) for j in range(i + 2, n + 1)]
        pairs += [(i, n + 1 + k) for k in range(K) for i in range(n)]
        self._all_pairs = np.array(pairs, int).reshape(-1, 2)
        rng = np.random.default_rng(0)
        qs = rng.uniform(model.lower, model.upper, (n_samples, n))
        touch = self._pair_distance(qs, self._all_pairs) <= 0
        frac = touch.mean(axis=0) if len(qs) else np.zeros(len(self._all_pairs))
        self.structural = [tuple(p) for p, f in zip(self._all_pairs, frac) if f >= always_fraction]
        self.pairs = self._all_pairs[frac < always_fraction]

    def segments(self, q, frames=None) -> tuple[np.ndarray, np.ndarray]:
        """Capsule end points, each (N, S, 3) m in base (``frames``: joint_frames of q)."""
        F = self.model.joint_frames(q) if frames is None else frames
        P = F[:, :, :3, 3]
        a, b = P[:, :-1], P[:, 1:]
        if len(self.target_offset):
            tool = F[:, -1]
            tgt = (np.einsum("nij,kj->nki", tool[:, :3, :3], self.target_offset)
                   + tool[:, None, :3, 3])
            a = np.concatenate([a, np.repeat(tool[:, None, :3, 3], len(self.target_offset), 1)], 1)
            b = np.concatenate([b, tgt], 1)
        return a, b

    def _pair_distance(self, q, pairs, seg=None):
        a, b = self.segments(q) if seg is None else seg
        i, j = pairs[:, 0], pairs[:, 1]
        d = segment_distance(a[:, i], b[:, i], a[:, j], b[:, j])
        return d - self.radius[i] - self.radius[j] - self.clearance

    def floor_hit(self, seg) -> np.ndarray:
        """(N,) bool: a moving capsule (from the shoulder on) or a target below the floor."""
        a, b = seg
        if self.floor_z is None:
            return np.zeros(a.shape[0], bool)
        low = np.minimum(a[:, 1:, 2], b[:, 1:, 2]) - self.radius[1:] - self.clearance
        return np.any(low < self.floor_z, axis=1)

    def self_hit(self, seg) -> np.ndarray:
        """(N,) bool: two non-adjacent, non-structural capsules overlap."""
        if not len(self.pairs):
            return np.zeros(seg[0].shape[0], bool)
        return np.any(self._pair_distance(None, self.pairs, seg) < 0, axis=1)

    def check(self, q, seg=None) -> np.ndarray:
        """Codes per pose: 0 free, ``floor`` or ``self_collision`` (see :data:`REASONS`)."""
        seg = self.segments(q) if seg is None else seg
        code = np.where(self.floor_hit(seg), _FLOOR, _OK)
        free = np.flatnonzero(code == _OK)
        if free.size:
            hit = self.self_hit((seg[0][free], seg[1][free]))
            code[free[hit]] = _SELF
        return code

    def describe(self) -> dict:
        return {"method": "capsules on the nominal kinematic skeleton (joint_frames origins)",
                "link_radius_m": self.radius[:self.n_links].tolist(),
                "floor_z_m": self.floor_z, "pairs_tested": int(len(self.pairs)),
                "structural_pairs": [list(map(int, p)) for p in self.structural]}


def _check(model, q, instrument, collision, margin, margin_prismatic, cone_margin,
           beam_clearance) -> np.ndarray:
    """Reason codes for poses q (N, n): see :data:`REASONS`. Cheap tests first; each test
    runs only on the poses that passed the previous ones."""
    q = np.atleast_2d(np.asarray(q, float))
    N = len(q)
    rev = np.array([t == "revolute" for t in model.joint_types])
    mg = np.where(rev, margin, margin_prismatic)
    code = np.zeros(N, int)
    bad = np.any((q < model.lower + mg - 1e-12) | (q > model.upper - mg + 1e-12), axis=1)
    code[bad] = _LIMITS
    F = model.joint_frames(q)
    a, b = collision.segments(q, F)
    code[(code == _OK) & collision.floor_hit((a, b))] = _FLOOR
    if instrument is not None:
        tool = F[:, -1]
        p = (np.einsum("nij,kj->nki", tool[:, :3, :3], instrument.target_offset)
             + tool[:, None, :3, 3])
        normal = tool[:, :3, :3] @ instrument.target_normal
        for k in range(len(instrument.target_offset)):
            ok = np.flatnonzero(code == _OK)
            sc = instrument.sight(p[ok, k], normal[ok], cone_margin)
            code[ok] = sc
    ok = np.flatnonzero(code == _OK)
    if ok.size:
        code[ok[collision.self_hit((a[ok], b[ok]))]] = _SELF
    if instrument is None:
        return code
    head = instrument.origin
    n_arm = collision.n_links - collision.mount_links  # links that can occlude the beam
    for k in range(len(instrument.target_offset)):
        ok = np.flatnonzero(code == _OK)
        if not ok.size:
            break
        pk = p[ok, k]
        u = head - pk
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        start = pk + u * getattr(instrument, "smr_radius", 0.0)
        d = segment_distance(start[:, None], head, a[ok, :n_arm], b[ok, :n_arm])
        occ = np.any(d < collision.radius[:n_arm] + beam_clearance, axis=1)
        code[ok[occ]] = _OCCLUDED
    return code


def check_poses(model: KinematicModel, q, instrument=None, collision: CollisionModel | None = None,
                *, margin: float = 0.1, margin_prismatic: float = 0.01,
                cone_margin: float = math.radians(5.0), beam_clearance: float = 0.02) -> list[str]:
    """Why each pose is or is not fit for a plan (limits, floor, self-collision, sight).

    Parameters
    ----------
    model : KinematicModel
        Nominal model.
    q : (N, n) array_like
        Joint positions, rad / m.
    instrument : TrackerSetup or CameraSetup, optional
        Without one, only the robot's own constraints are tested.
    collision : CollisionModel, optional
        Default: ``CollisionModel(model, instrument.target_offset)``.
    margin, margin_prismatic : float
        Distance to keep from the joint limits, rad and m.
    cone_margin : float
        Margin on the acceptance cone / field of view, rad.
    beam_clearance : float
        Clearance between the beam and the link capsules, m.

    Returns
    -------
    list of str, one of :data:`REASONS` per pose.
    """
    q = model._check_q(q)
    if collision is None:
        collision = CollisionModel(model, None if instrument is None else instrument.target_offset)
    codes = _check(model, q, instrument, collision, margin, margin_prismatic, cone_margin,
                   beam_clearance)
    return [REASONS[c] for c in codes]


@dataclass
class Candidates:
    """Feasible candidate poses.

    Attributes
    ----------
    q : (C, n) array
        Joint positions, rad / m.
    n_sampled : int
        Random configurations drawn to find them.
    rejected : dict
        Reason → number of rejected samples.
    settings : dict
        The margins and radii used (for the report).
    seconds : float
    """

    q: np.ndarray
    n_sampled: int
    rejected: dict
    settings: dict
    seconds: float

    def __len__(self):
        return len(self.q)


def candidate_poses(model: KinematicModel, instrument, n: int = 5000, rng=None, *,
                    collision: CollisionModel | None = None, margin: float = 0.1,
                    margin_prismatic: float = 0.01, cone_margin: float = math.radians(5.0),
                    beam_clearance: float = 0.02, batch: int = 20000,
                    max_samples: int = 5_000_000) -> Candidates:
    """Random feasible poses: inside the limits, collision-free, target in sight.

    Parameters
    ----------
    model : KinematicModel
        Nominal model.
    instrument : TrackerSetup or CameraSetup
    n : int
        Number of candidates.
    rng : numpy.random.Generator or int
    collision : CollisionModel, optional
    margin, margin_prismatic, cone_margin, beam_clearance
        See :func:`check_poses`.
    batch : int
        Configurations drawn per vectorised batch.
    max_samples : int
        Give up after this many (after a tenth of them if none is feasible).

    Returns
    -------
    Candidates

    Raises
    ------
    CalibkitError
        Too few feasible poses, with the count of rejections per reason.
    """
    rng = _rng(rng)
    t0 = time.perf_counter()
    if collision is None:
        collision = CollisionModel(model, instrument.target_offset)
    rev = np.array([t == "revolute" for t in model.joint_types])
    mg = np.where(rev, margin, margin_prismatic)
    lo, hi = model.lower + mg, model.upper - mg
    if np.any(lo >= hi):
        raise CalibkitError("The joint-limit margin leaves no room on some joint.",
                            where=f"joints {np.array(model.joint_names)[lo >= hi].tolist()}",
                            fix="Use a smaller margin.")
    out, counts, drawn = [], np.zeros(len(REASONS), int), 0
    while sum(len(o) for o in out) < n:
        got = sum(len(o) for o in out)
        if drawn >= max_samples or (got == 0 and drawn >= max_samples // 10):
            raise CalibkitError(
                f"Found only {got} feasible poses in {drawn} samples "
                f"(rejected: { {REASONS[k]: int(c) for k, c in enumerate(counts) if k and c} }).",
                where="candidate_poses",
                fix="Check the tracker position and target offset/normal (metres, base and tool "
                    "frames), or relax cone_margin / link_radius / floor_z.")
        q = rng.uniform(lo, hi, (batch, model.n_joints))
        drawn += batch
        code = _check(model, q, instrument, collision, margin, margin_prismatic, cone_margin,
                      beam_clearance)
        counts += np.bincount(code, minlength=len(REASONS))
        out.append(q[code == _OK])
    q = np.concatenate(out)[:n]
    settings = {"margin": margin, "margin_prismatic": margin_prismatic,
                "cone_margin_deg": math.degrees(cone_margin), "beam_clearance_m": beam_clearance,
                "collision": collision.describe()}
    return Candidates(q, drawn, {REASONS[k]: int(c) for k, c in enumerate(counts) if k},
                      settings, time.perf_counter() - t0)
