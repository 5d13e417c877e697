"""Trees: several end effectors (arms, targets) sharing a trunk, identified in one fit.

Each branch is a :class:`~calibkit.core.kinematics.KinematicModel` from the common base to its own
tool (e.g. one URDF loaded with each arm's tool frame), with its own measurement set; one
instrument measures them all. The unknowns are

- the **shared** parameters: those of the trunk joints (the joints every branch has, base
  first) — one value for the whole tree, fitted from every branch's poses;
- per branch (named ``<branch>:<parameter>``): the last trunk joint's θ and d, which in MDH
  place the common normal to the branch's next axis and so are the branch's attachment, and
  the target offsets ``<branch>:target<k>.x/y/z``; the branch's own joints keep their names
  (they are the branch's alone);
- the instrument frame ``instrument.x … rz``, shared.

The residuals of every branch (:class:`~calibkit.core.identification.problem._Problem`, positions,
weighted by the instrument's σ) are stacked with the optional tolerance priors
(:mod:`calibkit.core.identification.priors`); the rank test runs on the stacked Jacobian. The outcome is
one :class:`~calibkit.core.identification.result.IdentificationResult` per branch (its calibrated model
holds the shared values) and the joint covariance's standard deviations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from calibkit.core import observability
from calibkit.core.errors import CalibkitError, ModelError
from calibkit.core.identification.checks import _check_data
from calibkit.core.identification.levels import describe_param, level_parameters
from calibkit.core.identification.priors import prior_sigmas, resolve_priors
from calibkit.core.identification.problem import _Problem
from calibkit.core.identification.registration import closed_form_registration


@dataclass
class TreeResult:
    """Outcome of :func:`identify_tree`. Lengths m, angles rad."""

    level: str
    branches: dict  # branch -> IdentificationResult (calibrated branch model, frames)
    shared: list  # names of the shared (trunk) parameters estimated once
    trunk: list  # the trunk joints
    values: dict  # global name -> value
    std: dict  # global name -> σ from the joint covariance
    removed: dict  # global name -> reason
    condition_number: float
    train: dict = field(default_factory=dict)  # branch -> training statistics
    data_share: dict = field(default_factory=dict)

    def evaluate(self, sets: dict) -> dict:
        """Per branch, the position-error statistics on its hold-out set ``sets[branch]``."""
        return {b: self.branches[b].evaluate(ms) for b, ms in sets.items()}


def _trunk(models: dict) -> list:
    """The joints every branch shares, from the base (a common prefix of the chains)."""
    chains = [m.chain_joint_names for m in models.values()]
    trunk = []
    for names in zip(*chains):
        if len(set(names)) != 1:
            break
        trunk.append(names[0])
    return trunk


def _global_name(branch, name, trunk_set, last):
    head, _, p = name.rpartition(".")
    if head in trunk_set and not (head == last and p in ("theta", "d")):
        return name  # shared trunk parameter
    if head in trunk_set or name.startswith("target"):
        return f"{branch}:{name}"  # the branch's attachment to the trunk, its targets
    return name  # the branch's own joints


def identify_tree(models: dict, sets: dict, level: str = "full", *, priors=None,
                  rtol: float = 1e-6, max_nfev: int = 200) -> TreeResult:
    """Identify a tree of chains sharing a trunk in one fit (see the module docstring).

    Parameters
    ----------
    models : dict branch -> KinematicModel
        Each branch from the common base to its tool; the trunk joints (same names, base
        first) must have the same nominal geometry in every branch.
    sets : dict branch -> MeasurementSet
        Each branch's training poses (its model's joints), measured by one instrument (one
        instrument frame), positions only.
    level : {"frames", "offsets", "full"}
    priors : None, "off", "default", dict or path
        Tolerance priors (:func:`calibkit.core.identification.priors.resolve_priors`).

    Returns
    -------
    TreeResult
    """
    if set(models) != set(sets) or len(models) < 2:
        raise CalibkitError(f"A tree needs two or more branches, each with a model and a set "
                            f"(models {sorted(models)}, sets {sorted(sets)}).",
                            fix="Give the same branch names in models and sets.")
    if level not in ("frames", "offsets", "full"):
        raise CalibkitError(f"Level {level!r} is not available for trees.",
                            fix="Use frames, offsets or full.")
    for b in models:
        _check_data(models[b], sets[b])
    trunk = _trunk(models)
    if not trunk:
        raise ModelError("The branches share no joint: nothing to fit together.",
                         where=f"branches {sorted(models)}",
                         fix="Fit them separately, or give chains from a common trunk.")
    tset, last = set(trunk), trunk[-1]
    branches = list(models)
    # every shared parameter has the same nominal value in every branch
    shared_nom = {}
    for b in branches:
        for nm, v in models[b].params_dict().items():
            g = _global_name(b, nm, tset, last)
            if g == nm and nm.rpartition(".")[0] in tset:
                if nm in shared_nom and abs(shared_nom[nm] - v) > 1e-9:
                    raise ModelError(f"Trunk parameter {nm} is {shared_nom[nm]!r} in one branch "
                                     f"and {v!r} in {b!r}.", where=f"branch {b}",
                                     fix="Load every branch from the same description (URDF).")
                shared_nom[nm] = v
    tol = resolve_priors(priors)
    if tol is not None and tol.get("scale") == "evidence":
        raise CalibkitError("The evidence-chosen prior scale is not available for trees.",
                            where="identify_tree(priors=...)",
                            fix="Give the tolerances (or a numeric scale), e.g. "
                                "priors='default'.")
    # the shared instrument frame: closed form on the largest branch, offsets of the others
    big = max(branches, key=lambda b: sets[b].n_poses)
    T0, _ = closed_form_registration(models[big].fk(sets[big].q), sets[big].points, max_iter=5)
    probs, maps = {}, {}
    for b in branches:
        m, ms = models[b], sets[b]
        names = level_parameters(m, level)
        pb = _Problem(m, ms, level, names, m, None, 0.0, (0, 0, 0), False, "instrument", T0)
        T = pb.T_nominal
        y = ms.points @ T0[:3, :3].T + T0[:3, 3]  # measured points in the base frame
        t = np.einsum("nji,nkj->nki", T[:, :3, :3], y - T[:, None, :3, 3]).mean(axis=0)
        pb.x0[pb.frames_mask & np.array([nm.startswith("target") for nm in pb.names])] = t.ravel()
        probs[b] = pb
        maps[b] = [_global_name(b, nm, tset, last) for nm in pb.names]
    gnames = []
    for b in branches:
        gnames += [g for g in maps[b] if g not in gnames]
    gidx = {g: k for k, g in enumerate(gnames)}
    cols = {b: np.array([gidx[g] for g in maps[b]]) for b in branches}
    x0 = np.zeros(len(gnames))
    for b in branches:
        x0[cols[b]] = probs[b].x0
    frames = np.array([g.startswith("instrument.") or ":target" in g for g in gnames])
    prior_w = np.zeros(len(gnames))
    if tol is not None:
        for b in branches:
            pb = probs[b]
            nm_model = pb.model_names
            sig = prior_sigmas(models[b], nm_model, tol)
            prior_w[cols[b][:len(nm_model)]] = 1.0 / sig

    def stacked(x, at_prediction=False):
        es, Js = [], []
        for b in branches:
            e, J = probs[b].residuals(x[cols[b]], at_prediction=at_prediction)
            G = np.zeros((len(e), len(gnames)))
            G[:, cols[b]] = J  # a branch's unknowns are distinct columns
            es.append(e)
            Js.append(G)
        return np.concatenate(es), np.vstack(Js)

    _, J0 = stacked(x0, at_prediction=True)  # exact redundancies stay exact (rank test)
    keep, removed = observability.identifiable_subset(J0, gnames, rtol=rtol, always_keep=frames,
                                                      describe=describe_param)
    pw, xn = prior_w[keep], x0[keep]
    has_prior = bool(np.any(pw))
    cache = {}

    def full_x(xk):
        x = x0.copy()
        x[keep] = xk
        return x

    def fun(xk):
        e, J = stacked(full_x(xk))
        cache.update(x=xk.copy(), J=J)
        return np.concatenate([e, pw * (xk - xn)]) if has_prior else e

    def jac(xk):
        J = cache["J"] if "x" in cache and np.array_equal(cache["x"], xk) else \
            stacked(full_x(xk))[1]
        J = J[:, keep]
        return np.vstack([J, np.diag(pw)]) if has_prior else J

    sol = scipy.optimize.least_squares(fun, x0[keep], jac=jac, method="lm", x_scale="jac",
                                       max_nfev=max_nfev, xtol=1e-10, ftol=1e-10, gtol=1e-10)
    x = full_x(sol.x)
    e, J = stacked(x)
    Jk = np.vstack([J[:, keep], np.diag(pw)]) if has_prior else J[:, keep]
    e_cov = np.concatenate([e, pw * (x[keep] - xn)]) if has_prior else e
    cov, _ = observability.covariance(Jk, e_cov)
    s = np.linalg.svd(observability.scale_columns(Jk)[0], compute_uv=False)
    est = [g for g, k in zip(gnames, keep) if k]
    std = dict(zip(est, np.sqrt(np.clip(np.diag(cov), 0, None)).tolist()))
    shares = {}
    if has_prior:
        from calibkit.core.identification.priors import data_share

        sh = data_share(J[:, keep], pw)[1]
        shares = {g: float(v) for g, v, w in zip(est, sh, pw) if w > 0}
    results = {}
    for b in branches:
        pb = probs[b]
        kb = keep[cols[b]]
        res = pb.result(x[cols[b]], kb, None, level=level, nominal=models[b],
                        removed={}, outlier_sigma=4.0, payload_kg=0.0, payload_com=(0, 0, 0),
                        nfev=int(sol.nfev), status=str(sol.message), warnings=[], selection=[],
                        priors=tol)
        res.std = {nm: std.get(g, np.nan) for nm, g in zip(pb.names, maps[b]) if g in std}
        res.removed = {nm: removed[g] for nm, g in zip(pb.names, maps[b]) if g in removed}
        res.data_share = {nm: shares[g] for nm, g in zip(pb.names, maps[b]) if g in shares}
        res.prior_std = {nm: 1.0 / prior_w[gidx[g]] for nm, g in zip(pb.names, maps[b])
                         if g in shares}
        results[b] = res
    shared = [g for g in est if g.rpartition(".")[0] in tset and ":" not in g]
    return TreeResult(level=level, branches=results, shared=shared, trunk=trunk,
                      values=dict(zip(est, x[keep].tolist())), std=std, removed=removed,
                      condition_number=float(s[0] / s[-1]) if s[-1] > 0 else float("inf"),
                      train={b: r.train for b, r in results.items()}, data_share=shares)
