"""Which directions of the inputs make the data consistent, and are images and poses aligned?

OpenCV gives no warning when an input is inverted (the result is off by up to 180°). The
rotation angle of a motion does not change when an input is inverted, but the rotation *axes*
do: with the right directions every axis of A is the same rotation of the matching axis of B.
:func:`check_conventions` fits each of the four hypotheses (``flange2base`` / ``target2cam`` as
given or inverted), tells the mirror hypothesis (X and Y swapped) apart by what sits near the
flange, and shifts the images against the robot poses by ±1, ±2 to test the alignment (a
dropped image shifts every later pose).

Shapes and units: valid pose pairs (N, 4, 4), m; residuals deg.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calibkit.core import se3
from calibkit.steps.handeye.data import _NAMES, _check_setup, _screw, relative_motions, rotation_angle_deg
from calibkit.steps.handeye.solvers import loop_residuals, solve_opencv


@dataclass
class ConventionCheck:
    """Which directions of the inputs make the motions consistent.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per hypothesis (``flange2base`` as given / inverted × ``target2cam`` as given /
        inverted): ``axis_residual_deg`` (median angle between the rotation axes of A and the
        best-rotated axes of B), ``consistent``, ``flange_offset_m`` (for the consistent
        ones: how far from the flange the flange-mounted camera or board would be; of a
        consistent pair that swaps X and Y, the nearer one wins).
    best : str
        The best hypothesis, e.g. ``"target2cam inverted"``.
    given_ok : bool
        The inputs as given are (among) the consistent ones.
    message : str
        What is wrong and what to do ('' when the inputs are fine).
    angle_residual_deg : float
        Median |angle(A) - angle(B)| (invariant to inversions: large means the data do not
        pair up at all).
    shift : int
        Image-to-pose shift that fits best (0: aligned).
    shift_table : pandas.DataFrame
        Angle congruence for shifts -2..2.
    """

    table: object
    best: str
    given_ok: bool
    message: str
    angle_residual_deg: float
    shift: int
    shift_table: object
    invert_flange2base: bool = False
    invert_target2cam: bool = False


def _axis_fit(A, B, min_angle=np.radians(3.0)) -> tuple[float, np.ndarray]:
    tha, aa, _ = _screw(A)
    thb, ab, _ = _screw(B)
    use = (tha > min_angle) & (thb > min_angle)
    if use.sum() < 2:
        return np.nan, np.eye(3)
    w = np.sin(tha[use] / 2)
    H = np.einsum("k,ki,kj->ij", w, ab[use], aa[use])
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T  # aa ≈ R ab
    res = np.degrees(np.arccos(np.clip(np.einsum("ki,ki->k", aa[use], ab[use] @ R.T), -1, 1)))
    return float(np.median(res)), R


def _angle_congruence(F, C, setup) -> float:
    A, B, _ = relative_motions(F, C, setup)
    return float(np.median(np.abs(rotation_angle_deg(A[:, :3, :3])
                                  - rotation_angle_deg(B[:, :3, :3]))))


def check_conventions(flange2base, target2cam, setup: str = "eye_in_hand",
                      max_shift: int = 2) -> ConventionCheck:
    """Find which transform directions make the data consistent, and check the alignment.

    The rotation angle of a motion does not change when an input is inverted, but the
    rotation *axes* do: with the right directions every axis of A is the same rotation of the
    matching axis of B. Each of the four hypotheses is fitted (closed form) and the median
    axis misfit compared. Shifting the images against the robot poses by ±1, ±2 tests the
    alignment (a dropped image shifts every later pose).

    Parameters
    ----------
    flange2base, target2cam : (N, 4, 4) arrays
        Valid pairs (no NaN).
    setup : {"eye_in_hand", "eye_to_hand"}
    max_shift : int

    Returns
    -------
    ConventionCheck
    """
    import pandas as pd

    _check_setup(setup)
    F = np.asarray(flange2base, float)
    C = np.asarray(target2cam, float)
    rows = []
    for inv_f in (False, True):
        for inv_c in (False, True):
            Fh = se3.inverse(F) if inv_f else F
            Ch = se3.inverse(C) if inv_c else C
            A, B, _ = relative_motions(Fh, Ch, setup)
            res, _ = _axis_fit(A, B)
            label = ("as given" if not (inv_f or inv_c) else
                     " and ".join([s for s, f in (("flange2base inverted", inv_f),
                                                  ("target2cam inverted", inv_c)) if f]))
            rows.append({"hypothesis": label, "invert_flange2base": inv_f,
                         "invert_target2cam": inv_c, "axis_residual_deg": res})
    tab = pd.DataFrame(rows).set_index("hypothesis")
    r = tab["axis_residual_deg"].to_numpy()
    finite = np.isfinite(r)
    ang = _angle_congruence(F, C, setup) if len(F) >= 2 else np.nan
    shifts = []
    n = len(F)
    for s in range(-max_shift, max_shift + 1):
        if n - abs(s) < 4:
            continue
        Fs = F[max(0, s): n + min(0, s)]
        Cs = C[max(0, -s): n + min(0, -s)]
        shifts.append({"shift": s, "angle_residual_deg": _angle_congruence(Fs, Cs, setup)})
    shift_tab = pd.DataFrame(shifts).set_index("shift") if shifts else pd.DataFrame()
    best_shift = 0
    if len(shift_tab):
        sr = shift_tab["angle_residual_deg"]
        cand = int(sr.idxmin())
        if cand != 0 and sr.loc[cand] < 0.3 * sr.loc[0] and sr.loc[0] > 0.5:
            best_shift = cand
    if not finite.any():
        tab["consistent"] = False
        return ConventionCheck(tab, "as given", True, "too few rotating motions to check the "
                               "transform directions", ang, best_shift, shift_tab)
    best_r = float(np.nanmin(r))
    limit = max(3.0 * best_r, best_r + 1.0)
    tab["consistent"] = r <= limit
    given_ok = bool(tab["consistent"].iloc[0])
    # Inverting both inputs is always as consistent as the right answer (it swaps the roles of
    # X and Y), so among the consistent hypotheses the simplest wins: as given, then the camera
    # pose inverted (the usual mistake), then the robot pose, then both.
    # The mirror hypothesis solves for the other unknown (X and Y swap roles); tell the two
    # apart by what is mounted on the flange (the camera eye-in-hand, the board eye-to-hand):
    # it sits near the flange, whereas the other one is somewhere in the cell.
    cons = np.flatnonzero(tab["consistent"].to_numpy())
    offset = np.full(len(tab), np.nan)
    for k in cons:
        inv_f = bool(tab["invert_flange2base"].iloc[k])
        inv_c = bool(tab["invert_target2cam"].iloc[k])
        Fh = se3.inverse(F) if inv_f else F
        Ch = se3.inverse(C) if inv_c else C
        try:
            Xh, _ = solve_opencv(Fh, Ch, setup, "PARK")
            if not np.all(np.isfinite(Xh)):
                continue
            Yh = loop_residuals(Fh, Ch, Xh, None, setup)["Y"]
        except (cv2.error, ValueError, np.linalg.LinAlgError):
            continue
        offset[k] = np.linalg.norm((Xh if setup == "eye_in_hand" else Yh)[:3, 3])
    tab["flange_offset_m"] = offset
    best_k = int(cons[0])
    if np.isfinite(offset[cons]).any():
        o = offset[cons]
        closest = int(cons[int(np.nanargmin(o))])
        if offset[best_k] > 1.2 * offset[closest] + 0.02 or not np.isfinite(offset[best_k]):
            best_k = closest
    given_ok = given_ok and best_k == 0
    best = tab.index[best_k]
    msg = ""
    X_name = _NAMES[setup][0]
    if best_shift:
        msg = (f"The images look shifted by {best_shift:+d} against the robot poses (motion "
               f"angles match {shift_tab['angle_residual_deg'].loc[best_shift]:.2f}° shifted vs "
               f"{shift_tab['angle_residual_deg'].loc[0]:.2f}° as given): an image was dropped "
               "or duplicated. Re-pair images and poses by their pose index.")
    elif not given_ok:
        what = []
        if tab["invert_target2cam"].iloc[best_k]:
            what.append("target2cam is really cam2target (the camera pose in the board frame)")
        if tab["invert_flange2base"].iloc[best_k]:
            what.append("flange2base is really base2flange" + (
                " — or the camera is not on the flange (eye_to_hand)" if setup == "eye_in_hand"
                else " — or the camera is on the flange (eye_in_hand)"))
        msg = (f"The inputs are inconsistent as given (rotation axes misfit "
               f"{r[0]:.2f}° vs {r[best_k]:.2f}° with {best}): {'; '.join(what)}. Solving as "
               f"given would give a wrong {X_name} (errors up to 180°) without any warning "
               "from OpenCV. Invert that input, or pass the right setup.")
    elif ang > 2.0:
        msg = (f"Robot and camera motions do not pair up (median rotation-angle mismatch "
               f"{ang:.2f}°): check that image i belongs to robot pose i and that both poses "
               "are of the same instant.")
    return ConventionCheck(tab, str(best), given_ok and not best_shift, msg, ang, best_shift,
                           shift_tab, bool(tab["invert_flange2base"].iloc[best_k]),
                           bool(tab["invert_target2cam"].iloc[best_k]))
