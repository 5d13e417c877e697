"""Rotation diversity of the robot motions, and what a degenerate set leaves undetermined.

Only the robot poses are needed, so a plan can be checked before any image is taken
(:func:`diagnose_motions`): smallest / largest motion angle, angles between the rotation axes,
the spread of the axes and how well the translation of X is determined; degenerate sets (too
few poses, pure translations, one rotation axis only) are named with exactly what cannot be
determined and what to do. :func:`require_observable` turns a degenerate set into a
:class:`~calibkit.core.errors.DataError`.

Shapes and units: robot poses (N, 4, 4), m; angles deg.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibkit.core.errors import DataError
from calibkit.steps.handeye.data import _NAMES, _check_batch, _check_setup, _screw, relative_motions


@dataclass
class MotionDiagnostics:
    """How well a set of robot poses determines X (before solving).

    Attributes
    ----------
    n_poses, n_motions : int
    angles_deg : (K,) array
        Rotation angle of each robot motion (all pairs), deg.
    min_angle_deg, max_angle_deg, median_angle_deg : float
    max_axis_angle_deg : float
        Largest angle between two motion rotation axes (0–90°, sign ignored); near 0: one axis.
    axis_spread : (3,) array
        Eigenvalues (descending, sum 1) of the weighted scatter of the rotation axes.
    translation_singular_values : (3,) array
        Of the stacked ``R_A - I``: how well the translation of X is determined (0: not at all).
    degenerate : str or None
        ``"too_few"``, ``"pure_translation"``, ``"single_axis"`` or None.
    unobservable : str
        What cannot be determined, and what to do (empty when fine).
    warnings : list of str
        Weak but not degenerate (small motions, narrow axis spread).
    common_axis : (3,) array or None
        The common rotation axis of a single-axis set, in the flange (eye-in-hand) or base
        (eye-to-hand) frame.
    """

    setup: str
    n_poses: int
    n_motions: int
    angles_deg: np.ndarray
    min_angle_deg: float
    max_angle_deg: float
    median_angle_deg: float
    max_axis_angle_deg: float
    axis_spread: np.ndarray
    translation_singular_values: np.ndarray
    degenerate: str | None
    unobservable: str
    warnings: list
    common_axis: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.degenerate is None

    def summary(self) -> dict:
        return {"n_poses": self.n_poses, "n_motions": self.n_motions,
                "min_motion_deg": self.min_angle_deg, "max_motion_deg": self.max_angle_deg,
                "median_motion_deg": self.median_angle_deg,
                "max_axis_angle_deg": self.max_axis_angle_deg,
                "degenerate": self.degenerate or "no"}

    def table(self):
        import pandas as pd

        s = self.summary()
        rows = [("poses", s["n_poses"], ""), ("motions (pairs)", s["n_motions"], ""),
                ("smallest motion", self.min_angle_deg, "deg"),
                ("largest motion", self.max_angle_deg, "deg"),
                ("median motion", self.median_angle_deg, "deg"),
                ("largest angle between rotation axes", self.max_axis_angle_deg, "deg"),
                ("axis spread (2nd / 1st eigenvalue)",
                 float(self.axis_spread[1] / max(self.axis_spread[0], 1e-12)), ""),
                ("translation observability (smallest singular value of R_A - I)",
                 float(self.translation_singular_values[-1]), ""),
                ("degenerate", s["degenerate"], "")]
        return pd.DataFrame(rows, columns=["quantity", "value", "unit"]).set_index("quantity")


def _axis_name(axis: np.ndarray, frame: str) -> str:
    k = int(np.argmax(np.abs(axis)))
    if abs(axis[k]) > 0.97:
        return f"{frame} {'xyz'[k]} axis"
    return f"{frame} axis ({axis[0]:+.2f}, {axis[1]:+.2f}, {axis[2]:+.2f})"


def diagnose_motions(flange2base, setup: str = "eye_in_hand", min_angle_deg: float = 1.0,
                     single_axis_deg: float = 3.0) -> MotionDiagnostics:
    """Rotation diversity of the robot motions, and what they leave undetermined.

    Only the robot poses are needed: a plan can be checked before any image is taken.

    Parameters
    ----------
    flange2base : (N, 4, 4) array
        Valid robot poses, m.
    setup : {"eye_in_hand", "eye_to_hand"}
    min_angle_deg : float
        Motions rotating less than this count as pure translations.
    single_axis_deg : float
        When every rotation axis lies within this of one line, the set is "one axis only".

    Returns
    -------
    MotionDiagnostics
    """
    _check_setup(setup)
    F = _check_batch(flange2base, "flange2base", "diagnose_motions")
    n = len(F)
    X_name, _, frame, _ = _NAMES[setup]
    if n < 3:
        return MotionDiagnostics(setup, n, max(0, n * (n - 1) // 2), np.zeros(0), np.nan, np.nan,
                                 np.nan, np.nan, np.zeros(3), np.zeros(3), "too_few",
                                 f"{n} valid pose(s): X needs at least 3 poses (2 motions with "
                                 "different rotation axes); use 10 to 20.",
                                 [], None)
    A, _, _ = relative_motions(F, F, setup)
    th, axis, _ = _screw(A)
    deg = np.degrees(th)
    rot = th > np.radians(min_angle_deg)
    w = np.sin(th / 2) ** 2
    S = np.einsum("k,ki,kj->ij", w * rot, axis, axis)
    ev, evec = np.linalg.eigh(S)
    ev, evec = ev[::-1], evec[:, ::-1]
    spread = ev / max(ev.sum(), 1e-15)
    if rot.sum() >= 2:
        ax = axis[rot]
        cosang = np.clip(np.abs(ax @ ax.T), 0, 1)
        max_axis = float(np.degrees(np.arccos(cosang.min())))
    else:
        max_axis = 0.0
    RmI = A[:, :3, :3] - np.eye(3)
    sv = np.linalg.svd(RmI.reshape(-1, 3), compute_uv=False) / np.sqrt(len(A))
    degenerate, text, common = None, "", None
    if rot.sum() == 0:
        degenerate = "pure_translation"
        text = (f"No motion rotates the {frame} by more than {min_angle_deg:g}° (largest "
                f"{deg.max():.2f}°): pure translations. The rotation of X ({X_name}) could only "
                f"come from the translations, and the translation of X is not observable at "
                f"all. Tilt the {frame} between views: rotations of 20° or more about at least "
                "two different axes.")
    elif max_axis < single_axis_deg or spread[1] < np.sin(np.radians(single_axis_deg)) ** 2:
        degenerate = "single_axis"
        common = evec[:, 0] * np.sign(evec[np.argmax(np.abs(evec[:, 0])), 0])
        name = _axis_name(common, frame)
        text = (f"Every motion rotates about one axis ({name}, axes within {max_axis:.1f}°): "
                f"the rotation of X ({X_name}) about that axis and the translation of X along "
                "it are not observable (e.g. only the last joint moved). Add views that tilt "
                f"the {frame} about other axes (≥ 20°).")
    warns = []
    if degenerate is None:
        if np.percentile(deg, 90) < 10:
            warns.append(f"the motions are small (90 % below {np.percentile(deg, 90):.1f}°): "
                         "rotation errors of the board pose are amplified; use 20–60° motions")
        if max_axis < 20:
            warns.append(f"the rotation axes span only {max_axis:.1f}°: the rotation of X about "
                         "their mean direction is weakly determined")
        if sv[-1] < 0.05:
            warns.append("the translation of X is weakly determined along one direction "
                         f"(singular value {sv[-1]:.3f}); add rotations about other axes")
    return MotionDiagnostics(setup, n, len(A), deg, float(deg.min()), float(deg.max()),
                             float(np.median(deg)), max_axis, spread, sv, degenerate, text,
                             warns, common)


def require_observable(diag: MotionDiagnostics) -> None:
    """Raise a DataError saying what is unobservable when ``diag`` is degenerate."""
    if diag.degenerate is not None:
        raise DataError(f"Hand-eye motions are degenerate ({diag.degenerate}): "
                        f"{diag.unobservable}", where=f"{diag.n_poses} poses",
                        fix="plan new poses (calibkit.steps.handeye.plan_views) with tilts about "
                            "several axes.")
