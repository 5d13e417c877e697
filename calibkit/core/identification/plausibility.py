"""Plausibility gates of an identification: a fit that converged is not yet a calibration.

:func:`check_plausible` runs once at the end of :func:`calibkit.core.identification.identify`. It looks
for the plausible mistakes that give a confidently wrong calibration with a clean exit:

- **scale**: the measured points span a workspace 10× (or 1000×, 25.4×) smaller or larger
  than the nominal model's — a length unit read as another (cm as mm, m as mm, inch as mm);
- **residual far above the instrument**: the fitted residual RMS exceeds both
  :data:`ABOVE_FACTOR` × the instrument's stated σ and :data:`ABOVE_MM` (the stated σ of a
  laser tracker is its repeatability, µm, so the absolute floor matters). The cause is
  searched for: a few poses with gross residuals (rows in another unit: their values ×1000 or
  ×10 would fit), two joint columns swapped (each pair is swapped back and a frames-only fit
  tried: the pair whose swap makes the residual collapse is named), or else the model;
- **parameters far from nominal**: a length moved by more than :data:`MAX_LENGTH_M` or an
  angle by more than :data:`MAX_ANGLE_RAD` (wrong robot variant, units, swapped columns);
- **residual implausibly below the instrument**: RMS < :data:`BELOW_FACTOR` × the stated σ
  (the noise cannot be fitted away: the σ is stated in another unit than the points, or the
  model has as many parameters as the data).

Each finding raises a :class:`~calibkit.core.errors.DataError` naming the likely cause and the file,
or (``check=False``) is appended to ``result.warnings``.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from calibkit.core.errors import DataError

ABOVE_FACTOR = 10.0  # × the stated σ (norm of the 3-D error)
ABOVE_MM = 10.0  # mm: a fitted residual above this on any instrument is not a calibration
BELOW_FACTOR = 0.2  # × the stated σ
MAX_LENGTH_M = 0.02  # a length parameter moving 2 cm from nominal is another robot
MAX_ANGLE_RAD = np.deg2rad(10.0)  # an encoder issue can be a few degrees (TIAGo arm_5: 3.6°)
SCALE_LIMIT = 3.0  # workspace scale measured / nominal outside [1/3, 3]: a unit mix-up
#: the unit mix-ups a scale factor (measured / true) points to
_UNIT_FACTORS = {1e-3: "metres read as millimetres", 1e-1: "centimetres read as millimetres",
                 1e-2: "metres read as centimetres", 1 / 25.4: "inches read as millimetres",
                 10.0: "millimetres read as centimetres", 1e3: "millimetres read as metres",
                 25.4: "millimetres read as inches", 100.0: "centimetres read as metres"}
_ROW_FACTORS = (1e3, 1e-3, 10.0, 0.1, 25.4, 1 / 25.4, 100.0, 0.01)


def _unit_name(factor: float) -> str:
    best = min(_UNIT_FACTORS, key=lambda f: abs(np.log(factor / f)))
    if abs(np.log(factor / best)) < np.log(1.6):
        return _UNIT_FACTORS[best]
    return "a length unit read as another"


def workspace_scale(model, ms) -> float:
    """Spread of the measured points over the spread of the nominal flange positions (≈1)."""
    f = model.fk(ms.q)[:, :3, 3]
    m = ms.points[:, 0]
    sf = np.sqrt(((f - f.mean(0)) ** 2).sum(1).mean())
    sm = np.sqrt(((m - m.mean(0)) ** 2).sum(1).mean())
    return float(sm / sf) if sf > 0 else 1.0


def _sigma_mm(ms) -> float | None:
    """The stated per-point σ as the RMS of a 3-D error norm, mm (None when not stated)."""
    if ms.point_std is None:
        return None
    s = np.asarray(ms.point_std, float)[:, 0]
    s = s[np.isfinite(s) & (s > 0)]
    return float(np.median(s) * np.sqrt(3.0) * 1e3) if s.size else None


def _frames_rms(model, ms) -> float:
    from calibkit.core.identification.api import identify  # api calls this module

    try:
        r = identify(model, ms, "frames", orientation=False, select=None, check=None)
    except Exception:  # noqa: BLE001 - a diagnosis attempt only
        return float("inf")
    return float(r.train["rms_mm"])


def _gross_rows(model, ms, result) -> tuple[str, str] | None:
    """A few poses with gross residuals: name them, with the unit factor that fits them."""
    pose_res = np.linalg.norm(result.residuals, axis=2).max(axis=1) * 1e3  # mm
    med = float(np.median(pose_res))
    gross = pose_res > max(ABOVE_MM, 20.0 * med)
    n = int(gross.sum())
    if n == 0 or n > max(3, 0.1 * ms.n_poses):
        return None
    rest = _frames_rms(model, ms.subset(np.flatnonzero(~gross)))
    pred = result.predict_points(ms.q[gross])[:, 0]
    meas = ms.points[gross, 0]
    factors = []
    for p, m in zip(pred, meas):
        e1 = np.linalg.norm(p - m)
        best = min(_ROW_FACTORS, key=lambda k: np.linalg.norm(p - k * m))
        factors.append(best if np.linalg.norm(p - best * m) < 0.2 * e1 else None)
    ids = ms.pose_ids[gross].tolist()
    text = (f"{n} pose(s) have gross residuals ({', '.join(f'pose {i}: {r:.0f} mm' for i, r in zip(ids, pose_res[gross]))}; "
            f"median {med:.2f} mm)")
    known = [f for f in factors if f is not None]
    if known and len(set(known)) == 1:
        k = known[0]
        text += (f"; their measured values ×{k:g} would fit: rows in another unit inside the "
                 f"column (mixed units, e.g. {'m inside a mm column' if k == 1e3 else f'a factor {k:g}'})")
    if np.isfinite(rest):
        text += f"; without them the frames-only fit gives {rest:.2f} mm"
    return text, (f"Convert those rows (pose ids {ids[:10]}) to the file's unit, or remove them, "
                  "then identify again.")


def _swapped_columns(model, ms, ref_rms: float) -> tuple[str, str] | None:
    """Try each pair of joint columns swapped back: the pair whose swap collapses the residual."""
    n = ms.q.shape[1]
    if n > 9:
        return None
    base = _frames_rms(model, ms)
    best = None
    for i, j in itertools.combinations(range(n), 2):
        q = ms.q.copy()
        q[:, [i, j]] = q[:, [j, i]]
        rms = _frames_rms(model, dataclasses.replace(ms, q=q))
        if best is None or rms < best[0]:
            best = (rms, i, j)
    if best and best[0] < 0.2 * min(base, ref_rms) and best[0] < ABOVE_MM:
        a, b = ms.joint_names[best[1]], ms.joint_names[best[2]]
        return (f"the joint columns {a!r} and {b!r} look swapped: with them exchanged the "
                f"frames-only fit gives {best[0]:.2f} mm instead of {base:.1f} mm",
                f"Exchange the names of the columns {a!r} and {b!r} in the file's header (or "
                "fix the export's joint order), then identify again.")
    return None


def findings(model, ms, result) -> list[tuple[str, str]]:
    """The implausibilities of a fit, as (what, fix) pairs (empty when it is plausible)."""
    out = []
    scale = workspace_scale(model, ms)
    if not (1 / SCALE_LIMIT < scale < SCALE_LIMIT):
        out.append((f"The measured points span a workspace {scale:.3g}× the nominal model's: "
                    f"{_unit_name(scale)}?",
                    "Check the length unit of the point columns (and of the model file); "
                    "convert the file to the unit its format documents (docs/formats/), then identify again."))
        return out  # the rest follows from it
    rms = float(result.train.get("rms_mm", 0.0))
    sigma = _sigma_mm(ms)
    if rms > max(ABOVE_MM, ABOVE_FACTOR * (sigma or 0.0)):
        cause = _gross_rows(model, ms, result) or _swapped_columns(model, ms, rms)
        stated = f" (the instrument states {sigma:.3g} mm)" if sigma else ""
        if cause:
            out.append((f"The fit leaves a residual RMS of {rms:.1f} mm{stated}: {cause[0]}.",
                        cause[1]))
        else:
            out.append((f"The fit leaves a residual RMS of {rms:.1f} mm{stated}, far above any "
                        "instrument: the data do not belong to this model.",
                        "Check the model (robot variant, base/tool frame, --joints order), the "
                        "joint units (deg vs rad) and sign conventions, and that the points "
                        "are of the target on this robot's tool."))
    moved = []
    nominal = model.params_dict()
    for name in result.estimated:
        if name not in nominal:
            continue
        d = float(result.values[name] - nominal[name])
        angle = name.rpartition(".")[2] in ("alpha", "beta", "theta")
        lim = MAX_ANGLE_RAD if angle else MAX_LENGTH_M
        if abs(d) > lim:
            moved.append(f"{name} by {np.rad2deg(d):+.1f}°" if angle else
                         f"{name} by {d * 1e3:+.1f} mm")
    if moved and not out:
        out.append((f"Identified parameters moved far from nominal: {', '.join(moved[:6])} "
                    f"(limits {MAX_LENGTH_M * 1e3:.0f} mm, {np.rad2deg(MAX_ANGLE_RAD):.0f}°).",
                    "Such a change is another robot, not a calibration: check the model "
                    "(variant, frames), the length and angle units, and the joint column order."))
    if sigma and rms < BELOW_FACTOR * sigma and ms.n_poses > 2 * len(result.estimated):
        out.append((f"The fit leaves a residual RMS of {rms:.3g} mm, implausibly below the "
                    f"instrument's stated σ ({sigma:.3g} mm): the points and their σ are not in "
                    "the same unit, or the points are not measured (copied from a model).",
                    "Check the units of the point and std columns."))
    return out


def check_plausible(model, ms, result, check: bool | None = True) -> None:
    """Raise a :class:`DataError` on an implausible fit (``check=False``: warn instead).

    Parameters
    ----------
    model : KinematicModel
        The nominal model the fit started from.
    ms : MeasurementSet
        The training poses.
    result : IdentificationResult
        The fit; with ``check=False`` its ``warnings`` receive the findings.
    check : bool or None
        None: no gates (the diagnoses' own fits).
    """
    if check is None:
        return
    found = findings(model, ms, result)
    if not found:
        return
    if check:
        what = " ".join(w for w, _ in found)
        raise DataError(what, where=ms.source or "measurement set", fix=found[0][1])
    result.warnings.extend(f"implausible fit: {w}" for w, _ in found)
