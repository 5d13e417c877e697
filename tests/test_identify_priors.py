"""Tolerance priors (MAP identification): known answers from a linear problem, the virtual
cell and the limits (a very tight prior holds the nominal, a very loose one is plain LS)."""

import math

import numpy as np
import pytest

import calibkit
from calibkit.core.errors import CellError
from calibkit.core.identification import identify
from calibkit.core.identification.priors import (DEFAULT_PRIORS, data_share, param_kind, prior_sigmas,
                                      resolve_priors)
from calibkit.sim import SimConfig, VirtualCell


@pytest.fixture(scope="module")
def ur10e():
    return calibkit.load_model("ur10e")


@pytest.fixture(scope="module")
def few_poses(ur10e):
    """6 training poses (18 residuals for 31 unknowns at ``full``), 150 hold-out poses."""
    cell = VirtualCell(ur10e, seed=5, config=SimConfig().with_(compliance=False))
    cell.warm_up()
    tr = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(6)))
    va = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(150)))
    t2b = cell.last_truth["target2base"][va.pose_ids]
    b2t = np.linalg.inv(cell.tracker.tracker2base)
    truth = t2b[:, :3, 3] @ b2t[:3, :3].T + b2t[:3, 3]  # noise-free hold-out points
    return tr, va, truth


def test_data_share_known_answer():
    """One unknown, J = [a], prior σ: σ²_post/σ²_prior = λ/(a²+λ); a free unknown has none."""
    a, sig = 3.0, 0.5
    ratio, share = data_share(np.array([[a, 0.0], [0.0, 2.0]]), np.array([1 / sig, 0.0]))
    lam = 1 / sig ** 2
    assert ratio[0] == pytest.approx(lam / (a ** 2 + lam)) and share[0] == pytest.approx(
        a ** 2 / (a ** 2 + lam))
    assert np.isnan(ratio[1]) and np.isnan(share[1])
    # a column the data do not see at all: everything from the prior
    assert data_share(np.zeros((4, 1)), np.array([2.0]))[1][0] == pytest.approx(0.0)


def test_prior_sigmas_by_kind_and_override(ur10e):
    """Lengths 1 mm, twists 0.1°, revolute zeros 0.5°, one parameter overridden (its unit)."""
    pri = resolve_priors({"parameters": {"elbow_joint.theta": 2.0}})
    names = ["shoulder_lift_joint.a", "shoulder_lift_joint.alpha", "wrist_1_joint.theta",
             "elbow_joint.theta", "base.rz"]
    sig = prior_sigmas(ur10e, names, pri)
    assert sig == pytest.approx([1e-3, math.radians(0.1), math.radians(0.5), math.radians(2.0),
                                 math.radians(0.1)])
    assert prior_sigmas(ur10e, names, resolve_priors({"scale": 2.0,
                        "parameters": {"elbow_joint.theta": 2.0}})) == pytest.approx(2 * sig)
    assert resolve_priors("evidence")["scale"] == "evidence"
    assert param_kind(ur10e, "wrist_1_joint.theta") == "joint_zero"
    assert param_kind(ur10e, "wrist_1_joint.d") == "length"
    with pytest.raises(CellError, match="unknown parameters"):
        prior_sigmas(ur10e, names, resolve_priors({"parameters": {"nope.a": 1.0}}))


def test_resolve_priors_forms_and_errors(tmp_path):
    assert resolve_priors(None) is None and resolve_priors("off") is None
    assert resolve_priors(False) is None  # YAML's `off`
    assert resolve_priors("default") == dict(DEFAULT_PRIORS, parameters={})
    assert resolve_priors({"angle_deg": 0.2})["angle_deg"] == 0.2
    f = tmp_path / "p.yaml"
    f.write_text("length_mm: 0.5\njoint_zero_deg: 1.0\n")
    assert resolve_priors(str(f))["length_mm"] == 0.5
    cell_yaml = tmp_path / "cell.yaml"  # a cell.yaml's identify: priors section
    cell_yaml.write_text("identify:\n  priors: {angle_deg: 0.05}\n")
    assert resolve_priors(cell_yaml)["angle_deg"] == 0.05
    for bad, msg in (({"length_mm": -1}, "positive"), ({"lenght_mm": 1}, "Unknown prior keys"),
                     ({"angle_deg": "x"}, "positive"), (tmp_path / "missing.yaml", "not exist"),
                     (3.0, "neither")):
        with pytest.raises(CellError, match=msg):
            resolve_priors(bad)


def test_priors_keep_a_small_data_set_at_least_as_good_as_nominal(ur10e, few_poses):
    """6 poses for 31 unknowns: plain least squares (every identifiable parameter) is worse
    than the nominal model on the hold-out poses, against the noise-free truth; with the
    tolerance priors it is better than nominal. Every model parameter reports a data share in
    [0, 1], and the poorly excited ones lean on the prior."""
    tr, va, truth = few_poses

    def err(res):
        return 1e3 * np.sqrt(np.mean(np.sum((res.predict_points(va.q)[:, 0] - truth)
                                             ** 2, axis=1)))

    nominal = err(identify(ur10e, tr, "frames", check=False))
    plain = err(identify(ur10e, tr, "full", select=None, check=False))
    res = identify(ur10e, tr, "full", priors="default", check=False)
    with_p = err(res)
    print(f"\nhold-out vs truth, mm: nominal {nominal:.3f}, full LS {plain:.3f}, "
          f"full MAP {with_p:.3f}")
    assert with_p < nominal < plain
    model_est = [nm for nm in res.estimated if not nm.startswith(("instrument.", "target"))]
    assert set(res.data_share) == set(model_est) and set(res.prior_std) == set(model_est)
    shares = np.array(list(res.data_share.values()))
    assert np.all((shares >= 0) & (shares <= 1)) and shares.min() < 0.5 < shares.max()
    from calibkit.steps.identify.step import parameter_table

    t = parameter_table(res)
    assert {"prior_std", "data_share"} <= set(t.columns)
    assert np.allclose(t.loc[model_est, "prior_std"], 1e3 * prior_sigmas(
        ur10e, model_est, resolve_priors("default")))  # mm and mrad
    assert np.allclose(t.loc[model_est, "data_share"], [res.data_share[nm] for nm in model_est])


def test_tight_prior_holds_nominal_loose_prior_is_least_squares(ur10e, few_poses):
    """σ_prior → 0: the parameters stay at nominal (data share → 0); σ_prior → ∞: the MAP
    estimate is the least-squares one (data share → 1)."""
    tr = few_poses[0]
    nominal = ur10e.params_dict()
    tight = identify(ur10e, tr, "offsets", check=False, priors={"length_mm": 1e-6, "angle_deg": 1e-7,
                                                   "joint_zero_deg": 1e-7})
    moved = max(abs(tight.values[nm] - nominal[nm]) for nm in tight.data_share)
    assert moved < 1e-8 and max(tight.data_share.values()) < 1e-3
    loose = identify(ur10e, tr, "offsets", check=False, weighting="instrument", priors={"length_mm": 1e6, "angle_deg": 1e5,
                                                   "joint_zero_deg": 1e5})
    ls = identify(ur10e, tr, "offsets", select=None, check=False, weighting="instrument")
    for nm in loose.data_share:
        assert loose.values[nm] == pytest.approx(ls.values[nm], abs=1e-7)
    assert min(loose.data_share.values()) > 0.999


def test_cli_priors_option(tmp_path, capsys):
    """--priors default prints the data share line; a bad FILE is an error with exit code 2."""
    from pathlib import Path

    from calibkit.workflow.cli import main

    sample = Path(__file__).resolve().parent.parent / "sample_data" / "03_collect"
    fit = sample / "ur10e_seed7_fit.csv"
    if not fit.exists():
        pytest.skip("sample data not present")
    assert main(["identify", "--model", "ur10e", "--data", str(fit), "--level", "offsets",
                 "--priors", "default"]) == 0
    assert "tolerance priors (x1): data share" in capsys.readouterr().out
    assert main(["identify", "--model", "ur10e", "--data", str(fit), "--priors",
                 str(tmp_path / "none.yaml")]) == 2
    assert "Prior file" in capsys.readouterr().err


def test_map_weights_settle_with_variance_components(ur10e):
    """With "auto" weighting the start's σ0 is the nominal model's error; with a prior the
    weights are iterated, so a well-determined fit is not pulled to the nominal: on 12 poses
    the MAP and least-squares hold-out errors agree (data shares ≈ 1)."""
    cell = VirtualCell(ur10e, seed=5, config=SimConfig().with_(compliance=False))
    cell.warm_up()
    tr = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(12)))
    va = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(100)))
    ls = identify(ur10e, tr, "full", select=None).evaluate(va)["rms_mm"]
    res = identify(ur10e, tr, "full", priors="default")
    assert res.evaluate(va)["rms_mm"] < 1.1 * ls
    assert np.median(list(res.data_share.values())) > 0.95


def test_identify_step_takes_the_priors_from_cell_yaml(tmp_path):
    """cell.yaml ``identify: {priors: …}`` reaches the Identify step: the result records the
    tolerances, each parameter's prior σ and data share, and the parameter table shows them."""
    from pathlib import Path

    import yaml

    from calibkit import inputs
    from calibkit.steps.collect import step as collect
    from calibkit.steps.identify import step as identify_step
    from calibkit.cell import Cell

    sample = Path(__file__).resolve().parent.parent / "sample_data" / "03_collect"
    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    cfg = yaml.safe_load((cell.path / "cell.yaml").read_text())
    cfg["identify"] = {"priors": {"angle_deg": 0.2}}
    cfg["tool"] = {**(cfg.get("tool") or {}), "mass_kg": 0.0, "com_mm": [0, 0, 0]}
    cfg["tolerances"] = {**(cfg.get("tolerances") or {}), "accuracy_goal_mm": 0.2}
    (cell.path / "cell.yaml").write_text(yaml.safe_dump(cfg))
    cell = Cell.open(cell.path)
    inputs.import_file(cell, "collect", sample / "ur10e_seed7_fit.csv", role="train")
    inputs.import_file(cell, "collect", sample / "ur10e_seed7_holdout.csv", role="validation")
    collect.write_result(cell, collect.load_sets(cell))
    out = identify_step.run(cell, levels=("frames", "offsets"), folds=3)
    assert out["priors"]["angle_deg"] == 0.2 and out["priors"]["joint_zero_deg"] == 0.5
    res = out["results"]["offsets"]
    assert res.data_share and all(0 <= v <= 1 for v in res.data_share.values())
    assert "data_share" in identify_step.parameter_table(res).columns
    identify_step.write(cell, out)
    assert "angle_deg 0.2" in cell.read_result("04_identify").summary["priors"]
    data = cell.read_result("04_identify").data
    assert data["priors"]["angle_deg"] == 0.2 and set(data["data_share"]) == set(res.data_share)
    off = identify_step.run(cell, levels=("frames", "offsets"), folds=3, priors="off")
    assert off["priors"] is None and not off["results"]["offsets"].data_share


def test_log_evidence_is_the_exact_marginal_likelihood_of_a_linear_problem():
    """y = J·x + ε, ε ~ N(0, I), x ~ N(0, diag(σ²)): the Laplace evidence at the MAP estimate
    equals log N(y; 0, I + J·diag(σ²)·Jᵀ) up to −M/2·log 2π, for any prior scale."""
    from scipy.stats import multivariate_normal

    from calibkit.core.identification.priors import log_evidence

    rng = np.random.default_rng(0)
    M, P = 30, 4
    J = rng.normal(size=(M, P))
    y = J @ rng.normal(0, 0.7, P) + rng.normal(size=M)
    for s in (0.2, 1.0, 5.0):
        lam = np.full(P, 1.0 / s)
        x = np.linalg.solve(J.T @ J + np.diag(lam ** 2), J.T @ y)
        exact = multivariate_normal(np.zeros(M), np.eye(M) + s ** 2 * J @ J.T).logpdf(y)
        ours = log_evidence(y - J @ x, J, lam, x, np.ones(M))
        assert ours - M / 2 * np.log(2 * np.pi) == pytest.approx(exact, abs=1e-9)


def test_evidence_scale_picks_the_tolerance_size_from_the_data(ur10e):
    """The virtual robot's geometry errors are ~5–10x smaller than the default tolerances
    (0.2 mm, 0.3 mrad, 1 mrad zeros): with 40 poses, ``priors="evidence"`` chooses a scale
    below 1, records the evidence of every scale tried, and is at the noise floor."""
    from calibkit.core.identification.priors import EVIDENCE_SCALES

    cell = VirtualCell(ur10e, seed=5, config=SimConfig().with_(compliance=False))
    cell.warm_up()
    tr = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(40)))
    va = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(100)))
    res = identify(ur10e, tr, "full", priors="evidence")
    assert res.priors["scale_chosen_by"] == "evidence" and res.priors["scale"] < 1
    ev = res.priors["evidence"]
    assert set(ev) == {str(s) for s in EVIDENCE_SCALES}
    assert ev[str(res.priors["scale"])] == max(ev.values()) == res.log_evidence
    ls = identify(ur10e, tr, "full", select=None).evaluate(va)["rms_mm"]
    assert res.evaluate(va)["rms_mm"] < 1.1 * ls
