"""The frame chain: world → base → work object → TCP, with the error budget per link.

"Each frame inherits the error of the frames above it": a program point taught in a work object
is ``base2world · wobj2base · tcp2wobj``, and its uncertainty is the sum of what every link
contributes. :class:`FrameChain` composes the links and splits the budget
(:meth:`FrameChain.budget`); :func:`teaching_chain` builds the chain of a taught point.
Composition and inversion of covariances follow :mod:`calibkit.core.frames.estimate` (first order,
independent links).
"""

from __future__ import annotations

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import CalibkitError
from calibkit.core.frames.estimate import FrameEstimate, _parse_name
from calibkit.core.frames.lie import adjoint, hat


class FrameChain:
    """A chain of frames from a root to a leaf, e.g. world → base → work object → TCP.

    Parameters
    ----------
    links : list of FrameEstimate
        In order from the root: ``[base2world, wobj2base, tcp2wobj, ...]``; each link's child
        frame is the next link's parent. Pure uncertainty terms (a transform of identity whose
        covariance is an error acting in the leaf's frame, e.g. "robot accuracy") are links too:
        give them a name without "2" (e.g. ``"robot accuracy"``).

    Notes
    -----
    First-order propagation with independent links; checked against Monte Carlo in the tests.
    """

    def __init__(self, links):
        self.links = list(links)
        if not self.links:
            raise CalibkitError("A frame chain needs at least one link.", where="FrameChain",
                                fix="build the chain from at least one FrameEstimate.")
        prev = None
        for L in self.links:
            parts = _parse_name(L.name)
            if parts and prev and parts[1] != prev:
                raise CalibkitError(f"Link {L.name} does not continue the chain: the previous "
                                    f"link ends in frame {prev!r}.", where="FrameChain",
                                    fix="order the links root first, each child2parent.")
            if parts:
                prev = parts[0]

    @property
    def names(self) -> list[str]:
        return [L.name for L in self.links]

    def transform(self) -> np.ndarray:
        """Leaf→root transform (4, 4)."""
        T = np.eye(4)
        for L in self.links:
            T = T @ L.T
        return T

    def _jacobians(self, p_leaf):
        """Per link: (3, 6) Jacobian of the leaf point's root position w.r.t. that link's ξ."""
        p_leaf = np.asarray(p_leaf, float).reshape(3)
        out = []
        prefix = np.eye(4)
        for i, L in enumerate(self.links):
            suffix = np.eye(4)
            for M in self.links[i + 1:]:
                suffix = suffix @ M.T
            p_i = suffix[:3, :3] @ p_leaf + suffix[:3, 3]  # point in link i's child frame
            R = (prefix @ L.T)[:3, :3]
            out.append(R @ np.hstack([np.eye(3), -hat(p_i)]))
            prefix = prefix @ L.T
        return out

    def point_cov(self, p_leaf=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Covariance (3, 3) in the root frame of a point given in the leaf frame, m²."""
        return sum(J @ L.cov @ J.T for J, L in zip(self._jacobians(p_leaf), self.links))

    def leaf(self) -> FrameEstimate:
        """The composed leaf→root frame with its 6×6 covariance."""
        out = None
        for L in self.links:
            L2 = L if _parse_name(L.name) else FrameEstimate("x2x", L.T, L.cov)
            out = L2 if out is None else _compose_loose(out, L2)
        root = next((_parse_name(L.name)[1] for L in self.links if _parse_name(L.name)), "root")
        leafn = next((_parse_name(L.name)[0] for L in reversed(self.links)
                      if _parse_name(L.name)), "leaf")
        return FrameEstimate(f"{leafn}2{root}", out.T, out.cov, method="frame chain")

    def budget(self, p_leaf=(0.0, 0.0, 0.0)):
        """Error budget at a point of the leaf frame: what each link contributes.

        Parameters
        ----------
        p_leaf : (3,) array_like
            The point in the leaf frame (default its origin, e.g. the TCP), m.

        Returns
        -------
        pandas.DataFrame
            One row per link plus ``total``: ``link``, ``std_mm`` (1σ radial at the point),
            ``share_pct`` (share of the total variance), ``frame_std_mm``, ``frame_std_deg``
            (the link's own uncertainty), ``method``.
        """
        import pandas as pd

        rows, total = [], 0.0
        for J, L in zip(self._jacobians(p_leaf), self.links):
            v = float(np.trace(J @ L.cov @ J.T))
            total += v
            rows.append({"link": L.name, "std_mm": np.sqrt(max(v, 0.0)) * 1e3, "var": v,
                         "frame_std_mm": L.std_mm, "frame_std_deg": L.std_deg,
                         "method": L.method})
        for r in rows:
            r["share_pct"] = 100.0 * r.pop("var") / total if total > 0 else 0.0
        rows.append({"link": "total", "std_mm": np.sqrt(total) * 1e3, "share_pct": 100.0,
                     "frame_std_mm": np.nan, "frame_std_deg": np.nan, "method": "RSS"})
        return pd.DataFrame(rows)[["link", "std_mm", "share_pct", "frame_std_mm",
                                   "frame_std_deg", "method"]]

    def sample_points(self, rng: np.random.Generator, n: int, p_leaf=(0.0, 0.0, 0.0)):
        """Monte Carlo: ``n`` root-frame positions of the leaf point with every link perturbed."""
        p = np.append(np.asarray(p_leaf, float), 1.0)
        draws = [L.sample(rng, n) for L in self.links]
        out = np.empty((n, 3))
        for k in range(n):
            T = np.eye(4)
            for d in draws:
                T = T @ d[k]
            out[k] = (T @ p)[:3]
        return out


def teaching_chain(base2world: FrameEstimate, wobj2base: FrameEstimate, target2wobj,
                   tcp2flange: FrameEstimate | None = None,
                   robot_sigma: float | None = None) -> FrameChain:
    """The chain world → base → work object → TCP of a program point, with its error sources.

    Parameters
    ----------
    base2world, wobj2base : FrameEstimate
    target2wobj : (4, 4) array_like or (3,) array_like
        The programmed TCP pose (or point) in the work object.
    tcp2flange : FrameEstimate, optional
        The TCP with its covariance (:func:`calibkit.steps.tcp_frames.tcp_frame`); enters as the link
        "TCP calibration" (its error acts in the TCP frame at the target).
    robot_sigma : float, optional
        The robot's positioning accuracy, σ per axis, m; enters as the link "robot accuracy".

    Returns
    -------
    FrameChain
        Links ``base2world``, ``wobj2base``, ``tcp2wobj`` (exact), then the error terms.
    """
    P = np.asarray(target2wobj, float)
    if P.shape == (3,):
        P = se3.trans(P)
    links = [base2world, wobj2base, FrameEstimate("tcp2wobj", P, method="program point")]
    if robot_sigma is not None:
        links.append(FrameEstimate("robot accuracy", np.eye(4),
                                   np.diag([float(robot_sigma) ** 2] * 3 + [0.0] * 3),
                                   method="positioning accuracy of the model in use"))
    if tcp2flange is not None:
        links.append(FrameEstimate("TCP calibration", np.eye(4), tcp2flange.cov,
                                   method=tcp2flange.method))
    return FrameChain(links)


def _compose_loose(a: FrameEstimate, b: FrameEstimate) -> FrameEstimate:
    Ad = adjoint(se3.inverse(b.T))
    return FrameEstimate("x2x", a.T @ b.T, Ad @ a.cov @ Ad.T + b.cov)
