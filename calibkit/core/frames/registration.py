"""A frame from points known in both frames, with a scale check that catches unit mistakes.

:func:`umeyama` — closed-form similarity/rigid registration of point pairs (Umeyama 1991,
"Least-squares estimation of transformation parameters between two point patterns", IEEE PAMI
13(4)); :func:`unit_hint` names the unit mistake a scale far from 1 points to (mm vs m,
inches); :func:`register_points` — a frame from points known in both frames (e.g. reference
nests given in world/CAD coordinates and measured by the tracker), with its covariance.

Shapes and units: points (N, 3) m; frames 4×4; covariance 6×6 in the frame's own axes.
"""

from __future__ import annotations

import warnings

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.core.frames.estimate import FrameEstimate, FrameWarning
from calibkit.core.frames.lie import adjoint, hat

#: Ratios dst/src a wrong unit produces (calibkit expects metres on both sides), and what they
#: say: {a} is the set that is too large, {b} the other.
_UNIT_RATIOS = [
    (1000.0, "{a} are probably in millimetres where metres are expected"),
    (1e6, "{a} are probably in micrometres where metres are expected"),
    (100.0, "{a} are probably in centimetres where metres are expected"),
    (1 / 0.0254, "{a} are probably in inches where metres are expected"),
    (25.4, "{a} are probably in millimetres and {b} in inches"),
]


def unit_hint(scale: float, src: str = "the first points",
              dst: str = "the second points") -> str | None:
    """What unit mistake a registration scale suggests (``scale`` = size of dst / size of src).

    Parameters
    ----------
    scale : float
        Umeyama scale of ``dst ≈ s R src + t``.
    src, dst : str
        How to name the two point sets in the message.

    Returns
    -------
    str or None
        e.g. ``"the second points are probably in millimetres where metres are expected"``, or None
        when the scale is no known unit ratio.
    """
    if not np.isfinite(scale) or scale <= 0:
        return None
    for ratio, text in _UNIT_RATIOS:
        if abs(np.log(scale / ratio)) < 0.03:
            return text.format(a=dst, b=src)
        if abs(np.log(scale * ratio)) < 0.03:
            return text.format(a=src, b=dst)
    return None


def umeyama(src, dst, with_scale: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity ``dst ≈ s R src + t`` between paired points (Umeyama 1991).

    Parameters
    ----------
    src, dst : (N, 3) array_like
        Paired points, N ≥ 3 not collinear.
    with_scale : bool
        Estimate the scale s (else s = 1: the Kabsch rigid fit).

    Returns
    -------
    R : (3, 3) array
        Proper rotation (det +1, reflections excluded).
    t : (3,) array
    s : float
    """
    a, b = np.asarray(src, float), np.asarray(dst, float)
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    A, B = a - ma, b - mb
    n = len(a)
    C = B.T @ A / n
    U, S, Vt = np.linalg.svd(C)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    var_a = float(np.sum(A ** 2) / n)
    s = float(np.trace(np.diag(S) @ D) / var_a) if with_scale and var_a > 0 else 1.0
    t = mb - s * R @ ma
    return R, t, s


def _check_pairs(src, dst, where: str, min_points: int = 3):
    a, b = np.asarray(src, float), np.asarray(dst, float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise DataError(f"Point sets have shapes {a.shape} and {b.shape}; expected two (N, 3) "
                        "arrays of paired points.", where=where,
                        fix="pass one row per point, x y z in m, in the same order in both sets.")
    bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1) | ~np.all(np.isfinite(b), axis=1))
    if bad.size:
        raise DataError(f"Points {bad.tolist()} are not finite (NaN: a drop-out?).", where=where,
                        fix="remove those rows (or re-measure them).")
    if len(a) < min_points:
        raise DataError(f"{len(a)} point pairs; a frame needs at least {min_points}.", where=where,
                        fix="measure more reference points (4–6 spread over the cell are usual).")
    for name, P in (("first", a), ("second", b)):
        sv = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
        if sv[0] < 1e-9 or sv[1] < 1e-3 * sv[0]:
            raise DataError(f"The {name} point set is (nearly) collinear: the rotation about their "
                            "line is undetermined.", where=where,
                            fix="use reference points that span a plane (not in a line).")
    return a, b


def _registration_cov(points_b: np.ndarray, T: np.ndarray, sigma: float) -> np.ndarray:
    """Covariance of a rigid registration a→b from isotropic noise σ on the points (right pert.)."""
    # left perturbation in b: δ(dst) = ρ − [q]× φ  →  J_k = [I, −[q_k]×]
    J = np.vstack([np.hstack([np.eye(3), -hat(q)]) for q in points_b])
    left = sigma ** 2 * np.linalg.inv(J.T @ J)
    Adi = adjoint(se3.inverse(T))
    return Adi @ left @ Adi.T


def register_points(src, dst, name: str = "src2dst", *, sigma: float | None = None,
                    scale_tol: float = 5e-4, method: str = "umeyama",
                    labels=None) -> FrameEstimate:
    """The frame src→dst from paired points (rigid Umeyama), with a scale check.

    The similarity scale s is estimated first. ``s`` near 1000, 1/1000, 25.4 ... is a unit
    mistake and raises; another ``|s − 1| > scale_tol`` is a warning (a tracker's weather
    compensation, thermal growth of the part, or points paired wrongly). The frame itself is the
    rigid fit (s = 1).

    Parameters
    ----------
    src : (N, 3) array_like
        Points in frame src (e.g. measured by the tracker), m.
    dst : (N, 3) array_like
        The same points in frame dst (e.g. world/CAD coordinates), m.
    name : str
        Frame name ``src2dst``, e.g. ``"tracker2world"``.
    sigma : float, optional
        Stated σ per axis of the points, m. The covariance uses ``max(σ, σ̂)``, σ̂ from the
        residuals (3N − 6 degrees of freedom).
    scale_tol : float
        Relative scale deviation that triggers a warning.
    labels : list of str, optional
        Point names for messages (default ``"point k"``).

    Returns
    -------
    FrameEstimate
        ``info``: ``scale``, ``scale_ppm``, ``sigma_hat_m``, ``max_residual_mm``, ``worst``.

    Raises
    ------
    DataError
        Bad shapes, fewer than 3 points, collinear points, or a scale that is a unit mistake
        (the message names the likely units).
    """
    a, b = _check_pairs(src, dst, f"register_points({name})")
    labels = list(labels) if labels is not None else [f"point {k}" for k in range(len(a))]
    R, t, s = umeyama(a, b, with_scale=True)
    hint = unit_hint(s, "the first points (src)", "the second points (dst)")
    if hint is not None or not (0.5 < s < 2.0):
        raise DataError(f"The two point sets differ in scale by a factor {s:.6g}: "
                        f"{hint or 'they are not in the same units, or not paired'}.",
                        where=f"register_points({name})",
                        fix="convert both sets to metres at the reader (calibkit works in SI), "
                            "and check the points are listed in the same order.")
    R, t, _ = umeyama(a, b, with_scale=False)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    res = b - (a @ R.T + t)
    dof = 3 * len(a) - 6
    sig_hat = float(np.sqrt(np.sum(res ** 2) / dof)) if dof > 0 else float("nan")
    sig = max(sigma or 0.0, sig_hat if np.isfinite(sig_hat) else 0.0)
    warn = []
    if abs(s - 1.0) > scale_tol:
        warn.append(f"{name}: the point sets differ in scale by {(s - 1) * 1e6:+.0f} ppm "
                    f"({(s - 1) * 1e3:+.3f} mm per m): check the tracker's weather compensation "
                    "and the part's temperature, or a wrongly paired point.")
    norms = np.linalg.norm(res, axis=1)
    worst = int(np.argmax(norms))
    if sigma and dof > 0 and sig_hat > 3 * sigma:
        warn.append(f"{name}: residuals ({sig_hat * 1e3:.3f} mm per axis) are over 3× the stated "
                    f"σ ({sigma * 1e3:.3f} mm); the worst is {labels[worst]} "
                    f"({norms[worst] * 1e3:.3f} mm): re-measure it or check its CAD value.")
    for w in warn:
        warnings.warn(w, FrameWarning, stacklevel=2)
    cov = _registration_cov(b, T, sig) if sig > 0 else np.zeros((6, 6))
    return FrameEstimate(name, T, cov, method=method, residuals=res, warnings=warn,
                         info={"scale": s, "scale_ppm": (s - 1) * 1e6, "sigma_hat_m": sig_hat,
                               "max_residual_mm": float(norms.max() * 1e3),
                               "worst": labels[worst], "n_points": len(a)})
