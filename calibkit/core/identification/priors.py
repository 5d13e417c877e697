"""Tolerance priors (maximum a posteriori identification) and what came from the data.

Each model parameter gets a Gaussian prior around its nominal value whose standard deviation is
a manufacturing tolerance: what the poses do not excite then stays at the nominal instead of
absorbing noise and unmodelled error. The prior enters the least-squares problem as one extra
residual row per parameter, ``(p − p_nominal) / σ_prior``, next to the weighted measurement
rows (Tikhonov / ridge towards the nominal).

Defaults (:data:`DEFAULT_PRIORS`), in the units a drawing gives them:

``length_mm``       1.0   link lengths and offsets (MDH a, d; base/tool translations)
``angle_deg``       0.1   twists and Hayati β (α, β; base/tool rotations)
``joint_zero_deg``  0.5   zero offsets of revolute joints (θ)
``joint_zero_mm``   1.0   zero offsets of prismatic joints (d)

A cell overrides them in ``cell.yaml``::

    identify:
      priors: {length_mm: 1.0, angle_deg: 0.1, joint_zero_deg: 0.5,
               parameters: {arm_5_joint.theta: 2.0}}   # one parameter, in its kind's unit

``priors: off`` fits plain least squares. ``scale`` multiplies every tolerance (default 1);
``scale: evidence`` (or ``priors: evidence``) tries the scales :data:`EVIDENCE_SCALES` and keeps
the fit of highest model evidence (Laplace marginal likelihood, :func:`log_evidence`): the
tolerances' shape from the drawing, their size from the data (type-II maximum likelihood). The
CLI takes ``--priors off|default|evidence|FILE`` (a YAML file with the same keys).

What came from the data
-----------------------
With the weighted data Jacobian J and the prior precision Λ = diag(1/σ_prior²), the posterior
covariance (in the units the weights make unit-variance) is ``(JᵀJ + Λ)⁻¹``. Per parameter,
``ratio = σ²_post / σ²_prior`` and the **data share** ``1 − ratio``: 1 = determined by the
poses alone, 0 = the prior alone (the poses say nothing about it)
(:func:`data_share`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from calibkit.core.errors import CalibkitError, CellError

#: Manufacturing-tolerance priors (1σ), in drawing units.
DEFAULT_PRIORS = {"length_mm": 1.0, "angle_deg": 0.1, "joint_zero_deg": 0.5,
                  "joint_zero_mm": 1.0}
#: Scales of the tolerances tried by ``scale: evidence`` (the one of highest evidence is used).
EVIDENCE_SCALES = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)
_KEYS = tuple(DEFAULT_PRIORS) + ("parameters", "scale")
_ANGLES = ("alpha", "beta", "theta", "rx", "ry", "rz")


def resolve_priors(spec, where: str = "priors") -> dict | None:
    """The prior tolerances from a specification, merged over :data:`DEFAULT_PRIORS`.

    Parameters
    ----------
    spec : None, bool, str, Path or dict
        None, False, ``"off"`` or ``"none"``: no prior (plain least squares). True or
        ``"default"``: :data:`DEFAULT_PRIORS`. A dict (``length_mm``, ``angle_deg``,
        ``joint_zero_deg``, ``joint_zero_mm``, ``parameters`` {name: value in its kind's
        unit}); missing keys take the defaults. A path: a YAML file holding such a dict (or
        ``{identify: {priors: ...}}``, a cell.yaml).
    where : str
        Where the specification came from (for the error message).

    Returns
    -------
    dict or None
        The merged tolerances (drawing units), None for no prior.
    """
    if spec is None or spec is False:
        return None
    if spec is True:
        return dict(DEFAULT_PRIORS, parameters={})
    if isinstance(spec, (str, Path)):
        text = str(spec).strip()
        if text.lower() in ("off", "none", "no", "false"):
            return None
        if text.lower() in ("default", "on", "yes", "true"):
            return dict(DEFAULT_PRIORS, parameters={})
        if text.lower() == "evidence":
            return dict(DEFAULT_PRIORS, parameters={}, scale="evidence")
        return resolve_priors(_read_file(Path(text)), where=text)
    if not isinstance(spec, dict):
        raise CellError(f"The priors {spec!r} are neither off, default, a file nor a mapping.",
                        where=where, fix="Give e.g. {length_mm: 1.0, angle_deg: 0.1, "
                                         "joint_zero_deg: 0.5}, 'default' or 'off'.")
    unknown = [k for k in spec if k not in _KEYS]
    if unknown:
        raise CellError(f"Unknown prior keys {unknown}.", where=where,
                        fix=f"Use only {list(_KEYS)}.")
    out = dict(DEFAULT_PRIORS, parameters={})
    for k in DEFAULT_PRIORS:
        if k in spec:
            out[k] = _positive(spec[k], f"{where}: {k}")
    params = spec.get("parameters") or {}
    if not isinstance(params, dict):
        raise CellError("The per-parameter priors are not a mapping.", where=f"{where}: parameters",
                        fix="Give {parameter name: tolerance in mm or deg}.")
    out["parameters"] = {str(nm): _positive(v, f"{where}: parameters: {nm}")
                         for nm, v in params.items()}
    if "scale" in spec and spec["scale"] != 1:
        sc = spec["scale"]
        out["scale"] = "evidence" if str(sc).lower() == "evidence" else \
            _positive(sc, f"{where}: scale")
    return out


def _read_file(path: Path) -> dict:
    import yaml

    if not path.is_file():
        raise CellError(f"Prior file {path} does not exist.", where="--priors",
                        fix="Give off, default or a YAML file of {length_mm, angle_deg, "
                            "joint_zero_deg}.")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise CellError(f"Prior file {path} is not valid YAML: {e}.", where=str(path),
                        fix="Write a mapping such as {length_mm: 1.0, angle_deg: 0.1}.") from None
    if isinstance(data, dict) and isinstance(data.get("identify"), dict) \
            and "priors" in data["identify"]:
        data = data["identify"]["priors"]
    if isinstance(data, str) or data is None or isinstance(data, bool):
        return resolve_priors(data, where=str(path)) or {}
    if not isinstance(data, dict):
        raise CellError(f"Prior file {path} holds no mapping.", where=str(path),
                        fix="Write a mapping such as {length_mm: 1.0, angle_deg: 0.1}.")
    return data


def _positive(v, where) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        x = float("nan")
    if not (math.isfinite(x) and x > 0):
        raise CellError(f"The prior tolerance {v!r} is not a positive number.", where=where,
                        fix="Give a tolerance > 0 (mm for lengths, degrees for angles), or "
                            "priors: off.")
    return x


def param_kind(model, name: str) -> str:
    """The tolerance kind of a model parameter: ``length``, ``angle`` or ``joint_zero``."""
    head, _, p = name.rpartition(".")
    types = {j.name: j.type for j in model.joints}  # every chain joint, coupled ones too
    if head in types:
        prismatic = types[head] == "prismatic"
        if (p == "theta" and not prismatic) or (p == "d" and prismatic):
            return "joint_zero"
    return "angle" if p in _ANGLES else "length"


def prior_sigmas(model, names, priors: dict) -> np.ndarray:
    """Prior standard deviations (SI: m, rad) of the model parameters ``names``.

    Parameters
    ----------
    model : KinematicModel
    names : sequence of str
        Model parameter names (``joint.alpha`` …, ``base.x`` …).
    priors : dict
        From :func:`resolve_priors`.

    Returns
    -------
    (len(names),) array
    """
    per = priors.get("parameters") or {}
    scale = priors.get("scale", 1.0)
    if not isinstance(scale, (int, float)):
        raise CalibkitError(f"Prior scale {scale!r} is not a number here.",
                            fix="identify() resolves scale: evidence itself; give a number.")
    unknown = [nm for nm in per if nm not in model.param_names]
    if unknown:
        raise CellError(f"Priors given for unknown parameters {unknown}.",
                        where="identify: priors: parameters",
                        fix=f"Use names of the model's parameters, e.g. {model.param_names[:3]}.")
    out = np.empty(len(names))
    for k, nm in enumerate(names):
        kind = param_kind(model, nm)
        angle = nm.rsplit(".", 1)[1] in _ANGLES
        if nm in per:
            v = per[nm]
        elif kind == "joint_zero":
            v = priors["joint_zero_deg"] if angle else priors["joint_zero_mm"]
        else:
            v = priors[f"{kind}_deg" if angle else f"{kind}_mm"]
        out[k] = scale * (math.radians(v) if angle else v * 1e-3)
    return out


def from_prior_std(prior_std: dict) -> dict:
    """The older ``prior_std={"length": m, "angle": rad}`` as a :func:`resolve_priors` dict."""
    try:
        length, angle = float(prior_std["length"]), float(prior_std["angle"])
    except (KeyError, TypeError, ValueError):
        raise CalibkitError(f"prior_std {prior_std!r} is not {{'length': m, 'angle': rad}}.",
                            fix="Use priors={'length_mm': …, 'angle_deg': …} instead.") from None
    return resolve_priors({"length_mm": length * 1e3, "angle_deg": math.degrees(angle),
                           "joint_zero_deg": math.degrees(angle),
                           "joint_zero_mm": length * 1e3}, where="prior_std")


def data_share(J: np.ndarray, prior_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Posterior-to-prior variance ratio and data share of each unknown.

    Parameters
    ----------
    J : (M, P) array
        Weighted data Jacobian (rows of unit variance), the estimated unknowns' columns.
    prior_w : (P,) array
        Prior weights 1/σ_prior (0: no prior on that unknown, e.g. the instrument frame).

    Returns
    -------
    ratio : (P,) array
        σ²_post / σ²_prior in [0, 1]; nan where there is no prior.
    share : (P,) array
        1 − ratio: how much of the estimate came from the data (nan without prior).
    """
    lam = np.asarray(prior_w, float) ** 2
    # scaled to unit columns so that m and rad columns do not ruin the conditioning
    H = J.T @ J + np.diag(lam)
    s = np.sqrt(np.clip(np.diag(H), 1e-300, None))
    Hs = H / np.outer(s, s)
    cov = np.linalg.pinv(Hs, rcond=1e-15) / np.outer(s, s)
    ratio = np.where(lam > 0, np.clip(np.diag(cov) * lam, 0.0, 1.0), np.nan)
    return ratio, 1.0 - ratio


def log_evidence(e, J, prior_w, dx, w) -> float:
    """Laplace approximation of the log marginal likelihood (model evidence) of a MAP fit, nats.

    ``log p(data) ≈ Σ log wᵢ − ½ Σ eᵢ² − ½ Σ (λⱼ·Δxⱼ)² + Σ log λⱼ − ½ log det(JᵀJ + Λ)``
    (constants dropped; unknowns without a prior, the frames, have a flat prior: their constant
    is the same for every prior scale). Compares prior scales on the same data and weights.

    Parameters
    ----------
    e : (M,) array
        Weighted residuals at the solution.
    J : (M, P) array
        Weighted Jacobian of the estimated unknowns.
    prior_w : (P,) array
        1/σ_prior (0: no prior).
    dx : (P,) array
        Estimate − nominal.
    w : (M,) array
        The residuals' weights 1/σ (their normalisation term).
    """
    lam = np.asarray(prior_w, float)
    H = J.T @ J + np.diag(lam ** 2)
    s = np.sqrt(np.clip(np.diag(H), 1e-300, None))
    sign, logdet = np.linalg.slogdet(H / np.outer(s, s))
    logdet += 2 * np.sum(np.log(s))
    has = lam > 0
    return float(np.sum(np.log(w)) - 0.5 * float(e @ e) - 0.5 * float(np.sum((lam * dx) ** 2))
                 + float(np.sum(np.log(lam[has]))) - 0.5 * logdet) if sign > 0 else float("-inf")
