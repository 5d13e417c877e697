"""The test set-up: the largest ISO 9283 test cube in the workspace of interest (§6.8).

:func:`plan_test_cube` finds the largest ISO cube in the workspace of interest with the test
orientation (the SMR nest facing the instrument, :func:`facing_rotation`) reachable by the
nominal inverse kinematics on one configuration branch (:class:`Reachability`), with the
instrument's line of sight checked on the nominal model, and shrinks it while a dry run on the
cell (a dry run: ``verify``) misses a pose. Planning uses only the nominal model and the estimated
instrument position, never the virtual cell's truth.

Shapes and units: tool poses (M, 4, 4) in the base frame, m; joint positions (M, n) rad / m;
the workspace (2, 3) m (lower and upper corner).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibkit.core import iso9283
from calibkit.core.compensate import inverse_kinematics
from calibkit.core.errors import CalibkitError


def _reach(model, rng=None) -> float:
    rng = np.random.default_rng(0) if rng is None else rng
    q = rng.uniform(model.lower, model.upper, size=(2000, model.n_joints))
    p = model.fk(q)[:, :3, 3]
    return float(np.max(np.hypot(p[:, 0], p[:, 1])))


def default_workspace(model, toward=None, rng=None) -> tuple[np.ndarray, np.ndarray]:
    """A workspace of interest in front of the robot (for demos; give your own in a real cell).

    A box of half-size 0.3·reach centred 0.55·reach from the base axis (in the direction of
    ``toward``, e.g. the instrument, else +x), 0.45·reach above the base (so its floor is
    0.15·reach above the base plane).

    Returns
    -------
    lower, upper : (3,) arrays, m
    """
    R = _reach(model, rng)
    d = np.array([1.0, 0.0]) if toward is None else np.asarray(toward, float)[:2]
    d = d / np.linalg.norm(d) if np.linalg.norm(d) > 0 else np.array([1.0, 0.0])
    c = np.array([0.55 * R * d[0], 0.55 * R * d[1], 0.45 * R])
    h = 0.3 * R
    return c - h, c + h


def facing_rotation(position, target, normal=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Tool orientation (3, 3) whose ``normal`` (tool frame) points from position to target.

    With the default normal the tool z axis faces the target, the tool y axis is horizontal
    (z × base z) and x completes the frame; another normal (an SMR nest tilted on the tool)
    turns that frame by the rotation taking the normal onto the tool z axis.
    """
    from scipy.spatial.transform import Rotation

    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    y = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(y) < 1e-6:
        y = np.array([0.0, 1.0, 0.0])
    y /= np.linalg.norm(y)
    R0 = np.column_stack([np.cross(y, z), y, z])
    n = np.asarray(normal, float).reshape(3)
    n /= np.linalg.norm(n)
    Rn = Rotation.align_vectors([[0.0, 0.0, 1.0]], [n])[0].as_matrix()  # Rn n = z
    return R0 @ Rn


class Reachability:
    """Can the robot hold a tool pose on one configuration branch, in sight of the instrument?

    Planning uses only the nominal model and the estimated instrument position (never the
    virtual cell's truth).

    Parameters
    ----------
    model : KinematicModel
        Nominal model.
    q_ref : (n,) array
        A configuration on the branch to stay on (e.g. the solution at the cube centre).
    target2tool : (3,) array_like, optional
        The measuring point (SMR) on the tool, m.
    instrument_position : (3,) array_like, optional
        Where the instrument is, in base, m: enables the line-of-sight test.
    limit_margin : float
        Distance kept from each joint limit, rad / m.
    max_branch_step : float
        Largest joint change from ``q_ref``, rad (staying on the branch).
    cone_half_angle : float
        Largest angle between the target normal and the beam, rad.
    link_radius : float
        Capsule radius of the links for occlusion, m.
    target_normal : (3,) array_like
        The target's normal (SMR nest axis) in the tool frame (roughly known).
    """

    def __init__(self, model, q_ref, target2tool=(0.0, 0.0, 0.0), instrument_position=None,
                 limit_margin: float = 0.05, max_branch_step: float = 0.5 * np.pi,
                 cone_half_angle: float = np.deg2rad(25.0), link_radius: float = 0.06,
                 target_normal=(0.0, 0.0, 1.0)):
        self.model = model
        self.q_ref = np.asarray(q_ref, float).reshape(-1)
        self.t = np.asarray(target2tool, float).reshape(3)
        self.instrument = None if instrument_position is None else np.asarray(
            instrument_position, float).reshape(3)
        self.margin = float(limit_margin)
        self.max_step = float(max_branch_step)
        self.cone = float(cone_half_angle)
        self.radius = float(link_radius)
        n = np.asarray(target_normal, float).reshape(3)
        self.normal = n / np.linalg.norm(n)

    def ik(self, tool2base, q_seed=None):
        """Nominal inverse kinematics from ``q_seed`` (default ``q_ref``): (q (M, n), ok (M,))."""
        T = np.asarray(tool2base, float).reshape(-1, 4, 4)
        seed = np.tile(self.q_ref, (len(T), 1)) if q_seed is None else np.asarray(q_seed, float)
        q, ok = inverse_kinematics(self.model, T, seed)
        ok &= np.all((q >= self.model.lower + self.margin) & (q <= self.model.upper - self.margin),
                     axis=1)
        ok &= np.max(np.abs(q - self.q_ref), axis=1) <= self.max_step
        return q, ok

    def visible(self, q) -> np.ndarray:
        """Line of sight of the measuring point at joint positions q (M, n), nominal model."""
        q = np.atleast_2d(q)
        if self.instrument is None:
            return np.ones(len(q), bool)
        from calibkit.core.feasibility import segment_distance

        F = self.model.joint_frames(q)
        out = np.ones(len(q), bool)
        for k in range(len(q)):
            tool = F[k, -1]
            p = tool[:3, :3] @ self.t + tool[:3, 3]
            beam = self.instrument - p
            r = np.linalg.norm(beam)
            if beam @ (tool[:3, :3] @ self.normal) < np.cos(self.cone) * r:
                out[k] = False
                continue
            pts = F[k, 1:, :3, 3]
            a, b = pts[:-2], pts[1:-1]
            start = p + beam / r * 0.02  # the SMR's radius
            if len(a) and np.any(segment_distance(start, self.instrument, a, b) < self.radius):
                out[k] = False
        return out

    def __call__(self, tool2base) -> np.ndarray:
        q, ok = self.ik(tool2base)
        if ok.any():
            vis = self.visible(q[ok])
            ok[np.flatnonzero(ok)] = vis
        return ok


@dataclass
class CubePlan:
    """A planned ISO test: the cube, its command poses and their nominal joint solutions.

    Attributes
    ----------
    cube : iso9283.TestCube
    poses : (5, 4, 4) array
        Command tool poses of P1..P5 (base).
    q_nominal : (5, n) array
        Nominal inverse kinematics of ``poses`` (what the controller commands by itself).
    reach : Reachability
        The predicate used (also solves further targets on the same branch).
    workspace : (2, 3) array
        The workspace of interest, m.
    """

    cube: iso9283.TestCube
    poses: np.ndarray
    q_nominal: np.ndarray
    reach: Reachability
    workspace: np.ndarray

    def summary(self) -> dict:
        return {**self.cube.summary(), "workspace_m": self.workspace.tolist(),
                "q_nominal_rad": self.q_nominal.tolist()}


def _centre_solution(model, T, target2tool, instrument, rng, normal, n_seeds=64, margin=0.05):
    seeds = rng.uniform(model.lower + margin, model.upper - margin,
                        size=(n_seeds, model.n_joints))
    q, ok = inverse_kinematics(model, np.repeat(T[None], n_seeds, axis=0), seeds)
    ok &= np.all((q >= model.lower + margin) & (q <= model.upper - margin), axis=1)
    if not ok.any():
        return None
    q = q[ok]
    probe = Reachability(model, q[0], target2tool, instrument, margin, target_normal=normal)
    vis = probe.visible(q)
    if not vis.any():
        return None
    q = q[vis]
    J = model.joint_jacobian(q)
    manip = np.sqrt(np.abs(np.linalg.det(J @ np.swapaxes(J, 1, 2))))
    room = np.min(np.minimum(q - model.lower, model.upper - q), axis=1)
    return q[int(np.argmax(manip * np.minimum(room, 1.0)))]


def plan_test_cube(model, instrument2base=None, target2tool=(0.0, 0.0, 0.0), workspace=None,
                   rotation=None, rng=None, n_grid: int = 2, min_side: float = 0.1,
                   tol: float = 0.01, verify=None, target_normal=(0.0, 0.0, 1.0)) -> CubePlan:
    """Plan the ISO 9283 test: the largest test cube with the orientation reachable (§6.8).

    Parameters
    ----------
    model : KinematicModel
        Nominal model.
    instrument2base : (4, 4) array_like, optional
        Tracker registration (from the identification): the test orientation faces it and the
        line of sight is checked. None: no visibility test, tool z along base −z.
    target2tool : (3,) array_like
        The measuring point on the tool, m.
    workspace : (2, 3) array_like, optional
        Lower and upper corner of the workspace of interest, m (default
        :func:`default_workspace`).
    rotation : (3, 3) array_like, optional
        The test orientation (default: tool z from the workspace centre to the instrument).
    rng : numpy.random.Generator, optional
        Seeds of the inverse kinematics at the cube centre (default seeded 0).
    n_grid, min_side, tol :
        See :func:`calibkit.core.iso9283.largest_test_cube`.
    verify : callable, optional
        ``verify(plan) -> bool``, e.g. a dry run on the cell: while it fails, the cube
        shrinks by 10 % about its centre.
    target_normal : (3,) array_like
        The target's normal in the tool frame (roughly known, e.g.
        :func:`calibkit.steps.collect.step.tracker_setup`); the test orientation points it at the
        instrument.

    Returns
    -------
    CubePlan

    Raises
    ------
    CalibkitError
        No reachable cube (with the reason).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    inst = None if instrument2base is None else np.asarray(instrument2base, float)[:3, 3]
    if workspace is None:
        lo, hi = default_workspace(model, toward=inst)
    else:
        ws = np.asarray(workspace, float)
        if ws.shape != (2, 3):
            raise CalibkitError(f"workspace has shape {ws.shape}; expected (2, 3): lower and "
                                "upper corner, m.", where="plan_test_cube",
                                fix="give workspace as [[x, y, z] lower, [x, y, z] upper] in m.")
        lo, hi = ws
    mid = (lo + hi) / 2
    facing = rotation is None and inst is not None
    if rotation is None:
        rotation = (facing_rotation(mid, inst, target_normal) if inst is not None
                    else np.diag([1.0, -1.0, -1.0]))
    cube, reach = _search_cube(model, lo, hi, np.asarray(rotation, float), target2tool, inst,
                               rng, n_grid, min_side, tol, target_normal)
    if facing:  # face the instrument from the cube's own centre, and search again
        cube, reach = _search_cube(model, lo, hi,
                                   facing_rotation(cube.centre, inst, target_normal),
                                   target2tool, inst, rng, n_grid, min_side, tol, target_normal)
    plan = _plan(cube, reach, lo, hi)
    if verify is not None:
        while not verify(plan):
            side = 0.9 * plan.cube.side
            if side < min_side:
                raise CalibkitError("The instrument does not see every test pose even on a "
                                    f"{min_side * 1e3:.0f} mm cube.", where="plan_test_cube",
                                    fix="Move the instrument or the workspace of interest, or "
                                        "turn the target towards the instrument.")
            plan = _plan(iso9283.TestCube(plan.cube.centre, side, plan.cube.rotation,
                                          plan.cube.axes), reach, lo, hi)
    return plan


def _search_cube(model, lo, hi, rotation, target2tool, inst, rng, n_grid, min_side, tol, normal):
    mid = (lo + hi) / 2
    T_mid = np.eye(4)
    T_mid[:3, :3], T_mid[:3, 3] = rotation, mid
    q_ref = _centre_solution(model, T_mid, target2tool, inst, rng, normal)
    if q_ref is None:
        raise CalibkitError("The test orientation is not reachable (in sight of the instrument) "
                            "at the centre of the workspace of interest.",
                            where=f"centre {mid.round(3).tolist()} m",
                            fix="Move the workspace of interest or give another rotation.")
    reach = Reachability(model, q_ref, target2tool, inst, target_normal=normal)
    cube = iso9283.largest_test_cube(reach, lo, hi, rotation, n_grid=n_grid, min_side=min_side,
                                     tol=tol)
    return cube, reach


def _plan(cube, reach, lo, hi) -> CubePlan:
    poses = cube.poses()
    q, ok = reach.ik(poses)
    if not ok.all():  # pragma: no cover - the search checked these poses
        raise CalibkitError("The planned cube's poses are not reachable.", where="plan_test_cube",
                            fix="choose a smaller cube or move its centre into the robot's reach.")
    return CubePlan(cube, poses, q, reach, np.array([lo, hi]))
