"""The ISO 9283 test set-up (§6.8): the test cube, its measuring plane, the test poses and paths.

:class:`TestCube` is the standard's test cube: edges parallel to the base axes, the measuring
plane C1–C2–C7–C8 (a diagonal plane of the cube), P1 at the centre and P2–P5 on the plane's
diagonals at 10 % of the diagonal length from the corners; :data:`POSE_CYCLE` is the cycle
P1 → P5 → P4 → P3 → P2, repeated :data:`POSE_CYCLES` = 30 times for the pose characteristics
(:func:`pose_sequence`). :func:`largest_test_cube` searches the largest such cube inside a
workspace of interest with the required (constant) orientation reachable at every point checked.
The paths of the path characteristics (a straight line on a diagonal of the measuring plane and
two circles in it) are :meth:`TestCube.line_path` and :meth:`TestCube.circle_path`.

Corner labels: C1 (−,−,−), C2 (+,−,−), C3 (+,+,−), C4 (−,+,−), C5 (−,−,+), C6 (+,−,+),
C7 (+,+,+), C8 (−,+,+) in the cube's axes; the measuring plane C1–C2–C7–C8 contains the
bottom-front x edge and the top-back x edge. P2, P3, P4, P5 sit near C1, C2, C7, C8 in that
order, so the cycle P1 → P5 → P4 → P3 → P2 goes round the plane; P2–P4 and P3–P5 are on the
diagonals (the cube's body diagonals, length side·√3).

Shapes and units: positions (3,) / (N, 3) m in the base frame; poses (N, 4, 4).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from calibkit.core.errors import CalibkitError

#: The pose-test cycle of ISO 9283 (indices of P1..P5 are 0..4): P1 → P5 → P4 → P3 → P2.
POSE_CYCLE = (1, 5, 4, 3, 2)
#: Number of cycles for the pose characteristics (ISO 9283 §6.9).
POSE_CYCLES = 30
#: Number of cycles for the path characteristics (ISO 9283 §6.9).
PATH_CYCLES = 10
#: Corner signs in the cube's axes, C1..C8 (see the module docstring).
CORNERS = {
    "C1": (-1, -1, -1), "C2": (1, -1, -1), "C3": (1, 1, -1), "C4": (-1, 1, -1),
    "C5": (-1, -1, 1), "C6": (1, -1, 1), "C7": (1, 1, 1), "C8": (-1, 1, 1),
}
_PLANE = ("C1", "C2", "C7", "C8")
_NEAR = {"P2": "C1", "P3": "C2", "P4": "C7", "P5": "C8"}


@dataclass(frozen=True)
class TestCube:
    """The ISO 9283 test cube (§6.8) and its measuring plane C1–C2–C7–C8.

    Parameters
    ----------
    centre : (3,) array_like
        Centre of the cube in the base frame, m (P1).
    side : float
        Edge length, m.
    rotation : (3, 3) array_like
        The tool orientation (tool2base rotation) held at every test pose.
    axes : (3, 3) array_like, optional
        The cube's edge directions as columns, in base (default: the base axes, as the standard
        asks).
    fraction : float, optional
        Distance of P2..P5 from the corners as a fraction of the diagonal (0.1 = 10 %).
    """

    __test__ = False  # not a pytest test class

    centre: np.ndarray
    side: float
    rotation: np.ndarray
    axes: np.ndarray | None = None
    fraction: float = 0.1

    def __post_init__(self):
        c = np.asarray(self.centre, float).reshape(3)
        R = np.asarray(self.rotation, float).reshape(3, 3)
        A = np.eye(3) if self.axes is None else np.asarray(self.axes, float).reshape(3, 3)
        if not (np.isfinite(c).all() and np.isfinite(R).all() and np.isfinite(self.side)):
            raise CalibkitError("The test cube has a non-finite centre, side or orientation.",
                                where="TestCube", fix="Give finite values in m.")
        if self.side <= 0:
            raise CalibkitError(f"The test cube side must be positive, got {self.side!r} m.",
                                where="TestCube", fix="Give the edge length in m.")
        for name, M in (("rotation", R), ("axes", A)):
            if not np.allclose(M @ M.T, np.eye(3), atol=1e-6) or np.linalg.det(M) < 0:
                raise CalibkitError(f"TestCube.{name} is not a rotation matrix.",
                                    where="TestCube", fix="Pass an orthonormal 3×3 matrix.")
        if not 0 < self.fraction < 0.5:
            raise CalibkitError(f"fraction {self.fraction!r} is not in (0, 0.5).",
                                where="TestCube", fix="The standard uses 0.1 (10 %).")
        object.__setattr__(self, "centre", c)
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "axes", A)
        object.__setattr__(self, "side", float(self.side))

    # ---- geometry
    def corner(self, name: str) -> np.ndarray:
        """Position of corner ``"C1"`` … ``"C8"`` in base, m, shape (3,)."""
        if name not in CORNERS:
            raise CalibkitError(f"Unknown corner {name!r}.", fix="Use C1 … C8.")
        return self.centre + self.axes @ (0.5 * self.side * np.array(CORNERS[name], float))

    @property
    def corners(self) -> np.ndarray:
        """C1..C8 in base, (8, 3) m."""
        return np.array([self.corner(k) for k in CORNERS])

    @property
    def plane(self) -> np.ndarray:
        """The measuring plane's corners C1, C2, C7, C8 in base, (4, 3) m."""
        return np.array([self.corner(k) for k in _PLANE])

    @property
    def diagonal(self) -> float:
        """Length of a diagonal of the measuring plane (a body diagonal of the cube), m."""
        return self.side * np.sqrt(3.0)

    @property
    def normal(self) -> np.ndarray:
        """Unit normal of the measuring plane in base, (3,)."""
        p = self.plane
        n = np.cross(p[1] - p[0], p[3] - p[0])
        return n / np.linalg.norm(n)

    @property
    def points(self) -> np.ndarray:
        """P1..P5 in base, (5, 3) m: P1 the centre, P2..P5 near C1, C2, C7, C8."""
        out = [self.centre]
        for k in ("P2", "P3", "P4", "P5"):
            c = self.corner(_NEAR[k])
            out.append(c + self.fraction * (self.centre - c) * 2.0)  # 10 % of the diagonal
        return np.array(out)

    def poses(self) -> np.ndarray:
        """Command poses of P1..P5 (tool2base, constant orientation), (5, 4, 4)."""
        return self._poses(self.points)

    def _poses(self, pts) -> np.ndarray:
        T = np.tile(np.eye(4), (len(pts), 1, 1))
        T[:, :3, :3] = self.rotation
        T[:, :3, 3] = pts
        return T

    def check_points(self, n_edge: int = 3) -> np.ndarray:
        """Poses whose reachability makes the cube usable: the 8 corners, ``n_edge`` points
        inside each of the 12 edges, P1..P5 and the test paths, (M, 4, 4)."""
        pts = [self.corners, self.points]
        C = self.corners
        names = list(CORNERS)
        s = np.linspace(0, 1, n_edge + 2)[1:-1]
        for a, b in itertools.combinations(range(8), 2):
            diff = np.abs(np.array(CORNERS[names[a]]) - np.array(CORNERS[names[b]]))
            if diff.sum() == 2:  # the two corners differ in one coordinate: an edge
                pts.append(C[a] + s[:, None] * (C[b] - C[a]))
        pts.append(self.line_path(9)[0])
        pts.append(self.circle_path(large=True, n=12)[0])
        return self._poses(np.vstack(pts))

    # ---- paths (§6.8.3)
    def line_path(self, n: int = 50) -> tuple[np.ndarray, bool]:
        """The straight test path P2 → P4 on a diagonal of the measuring plane.

        Its length is 80 % of the diagonal (P2 and P4 sit at 10 % from the corners).

        Returns
        -------
        points : (n, 3) array, m
        closed : bool
            False.
        """
        p = self.points
        s = np.linspace(0.0, 1.0, int(n))
        return p[1] + s[:, None] * (p[3] - p[1]), False

    def circle_path(self, large: bool = True, n: int = 72) -> tuple[np.ndarray, bool]:
        """A test circle in the measuring plane centred on P1.

        The large circle's diameter is 80 % of the cube side, the small one's 10 % of the
        large one's (the standard's two circles).

        Returns
        -------
        points : (n, 3) array, m (first point not repeated at the end)
        closed : bool
            True.
        """
        d = 0.8 * self.side * (1.0 if large else 0.1)
        p = self.plane
        u = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
        v = np.cross(self.normal, u)
        a = np.linspace(0.0, 2 * np.pi, int(n), endpoint=False)
        pts = self.centre + 0.5 * d * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
        return pts, True

    def rectangle_path(self, n_per_side: int = 20) -> tuple[np.ndarray, list[int]]:
        """The rectangle P2 → P3 → P4 → P5 → P2 in the measuring plane, for corner deviations.

        Returns
        -------
        points : (M, 3) array, m
        corner_index : list of int
            Indices of P3, P4, P5 in ``points`` (the corners turned).
        """
        p = self.points[[1, 2, 3, 4, 1]]
        s = np.linspace(0, 1, int(n_per_side), endpoint=False)
        pts = [p[k] + s[:, None] * (p[k + 1] - p[k]) for k in range(4)] + [p[-1:]]
        return np.vstack(pts), [k * len(s) for k in (1, 2, 3)]

    def summary(self) -> dict:
        """JSON-ready description (m)."""
        return {"centre_m": self.centre.tolist(), "side_m": self.side,
                "diagonal_m": self.diagonal, "fraction": self.fraction,
                "rotation": self.rotation.tolist(), "axes": self.axes.tolist(),
                "points_m": {f"P{k + 1}": p.tolist() for k, p in enumerate(self.points)},
                "plane": list(_PLANE)}


def largest_test_cube(reachable: Callable[[np.ndarray], np.ndarray], lower, upper,
                      rotation, centres=None, n_grid: int = 3, min_side: float = 0.05,
                      tol: float = 0.005, axes=None, n_edge: int = 3) -> TestCube:
    """The largest test cube inside a workspace box with the orientation reachable (§6.8).

    For each candidate centre (a grid in the box, or ``centres``), the side is bisected between
    ``min_side`` and the largest cube that fits in the box, keeping the largest side for which
    every check pose (:meth:`TestCube.check_points`) is reachable. Reachability need not be
    monotonic in the side, so this finds a large cube, not provably the largest.

    Parameters
    ----------
    reachable : callable
        ``reachable(tool2base (M, 4, 4)) -> (M,) bool``: the robot can hold each pose (inverse
        kinematics within the joint limits, the instrument's line of sight ...).
    lower, upper : (3,) array_like
        The workspace of interest, an axis-aligned box in base, m.
    rotation : (3, 3) array_like
        The required tool orientation.
    centres : (K, 3) array_like, optional
        Candidate centres (default: an ``n_grid``³ grid in the middle half of the box).
    n_grid : int
    min_side, tol : float
        Smallest useful side and bisection tolerance, m.
    axes : (3, 3) array_like, optional
        Cube edge directions (default: base axes).
    n_edge : int
        Points checked inside each edge.

    Returns
    -------
    TestCube

    Raises
    ------
    CalibkitError
        When no cube of ``min_side`` is reachable anywhere in the box.
    """
    lo, hi = np.asarray(lower, float).reshape(3), np.asarray(upper, float).reshape(3)
    if np.any(hi <= lo):
        raise CalibkitError(f"The workspace box is empty (lower {lo.tolist()}, upper "
                            f"{hi.tolist()}).", where="largest_test_cube",
                            fix="Give lower < upper on every axis, in m.")
    if centres is None:
        g = [np.linspace(a + 0.25 * (b - a), b - 0.25 * (b - a), n_grid) if n_grid > 1
             else np.array([(a + b) / 2]) for a, b in zip(lo, hi)]
        centres = np.array(list(itertools.product(*g)))
    centres = np.atleast_2d(np.asarray(centres, float))
    mid = (lo + hi) / 2
    order = np.argsort(np.linalg.norm(centres - mid, axis=1))  # ties: nearest the box centre
    best = None
    for c in centres[order]:
        s_max = float(2 * np.min(np.minimum(c - lo, hi - c)))
        if axes is not None:  # a rotated cube: fit its bounding box
            s_max /= float(np.max(np.abs(np.asarray(axes, float)).sum(axis=1)))
        if s_max < min_side or (best is not None and s_max <= best.side):
            continue

        def ok(s):
            cube = TestCube(c, s, rotation, axes)
            return bool(np.all(reachable(cube.check_points(n_edge))))

        if ok(s_max):
            s_ok = s_max
        elif not ok(min_side):
            continue
        else:
            a, b = min_side, s_max
            while b - a > tol:
                m = 0.5 * (a + b)
                a, b = (m, b) if ok(m) else (a, m)
            s_ok = a
        if best is None or s_ok > best.side:
            best = TestCube(c, s_ok, rotation, axes)
    if best is None:
        raise CalibkitError(f"No test cube of side {min_side * 1e3:.0f} mm with the required "
                            "orientation is reachable in the workspace box.",
                            where=f"box {lo.round(3).tolist()} – {hi.round(3).tolist()} m",
                            fix="Move or enlarge the workspace of interest, or change the "
                                "test orientation.")
    return best


def pose_sequence(n_cycles: int = POSE_CYCLES, cycle: Sequence[int] = POSE_CYCLE) -> np.ndarray:
    """The pose test's visiting order: ``n_cycles`` repetitions of the cycle.

    Returns
    -------
    (n_cycles · 5, 2) int array
        Columns: cycle number (0-based), point index (0 = P1 … 4 = P5).
    """
    if n_cycles < 1:
        raise CalibkitError(f"n_cycles must be at least 1, got {n_cycles}.",
                            fix=f"The standard uses {POSE_CYCLES}.")
    pts = np.asarray(cycle, int) - 1
    return np.array([(c, p) for c in range(int(n_cycles)) for p in pts], dtype=int)
