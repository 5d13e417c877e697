"""Extrapolation: training poses that move only 2–3 joints, test poses over the workspace.

The failure reported in issue 16 (an MA2010 whose training poses moved mainly two joints: the
hold-out RMS went 0.69 mm frames → 1.48 offsets → 2.63 mm full, with no warning). Reproduced on

* the virtual ``ur10e`` (rigid truth, laser tracker): training poses with joints 4–6 held at one
  wrist configuration (± ``--band`` rad), so only joints 1–3 move; test poses random over the
  workspace;
* the real IPA UR10 series C (laser tracker): training poses drawn from those where joints 4–6
  lie within a narrow band around their median; the test poses are the others of C.

Per level: parameters, condition number, training, cross-validated and hold-out RMS (mm), then
calibkit's choice (:func:`calibkit.core.identification.choice.choose_level`: never worse than frames-only
on hold-out, one-SE rule on CV) beside the unguarded ``full`` fit, and the warnings raised.

The hold-out column "priors" is the same fit with the default tolerance priors
(:mod:`calibkit.core.identification.priors`), "evidence" with those tolerances scaled by the factor of
highest model evidence (``priors="evidence"``). The plausibility gates are off here, so that a fit that runs
away shows its numbers instead of stopping the benchmark.

Run::

    .venv/bin/python benchmarks/bench_extrapolation.py [--train 60] [--seed 0] [--band 0.15]
    .venv/bin/python benchmarks/bench_extrapolation.py --train 20 --band 0.05   # harsher
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from calibkit.core.identification import cross_validate, identify_and_evaluate
from calibkit.core.identification.choice import choose_level, describe_choice
from calibkit.io import read_measurements
from calibkit.core.kinematics import load_model

LEVELS = ("frames", "offsets", "full")


def compare(model, train, test, folds=5, title=""):
    """Fit every level on ``train``, evaluate on ``test``; print the table and the choice,
    without and with the tolerance priors (:mod:`calibkit.core.identification.priors`, defaults)."""
    rows, cv, warnings = {}, {}, []
    for lv in LEVELS:
        t0 = time.perf_counter()
        # plausibility gates off (check=False): a fit that runs away is shown as its numbers
        res, rep = identify_and_evaluate(model, train, {"workspace": test}, level=lv,
                                         check=False)
        cv[lv] = cross_validate(model, train, lv, k=folds, check=False)
        rows[lv] = dict(p=len(res.estimated), cond=res.condition_number,
                        train=res.train["rms_mm"], cv=cv[lv]["rms_mm"],
                        test=rep["sets"]["workspace"]["rms_mm"], s=time.perf_counter() - t0)
        warnings += [w for w in rep["warnings"] if w not in warnings]
        res_p, rep_p = identify_and_evaluate(model, train, {"workspace": test}, level=lv,
                                             priors="default", check=False)
        rows[lv]["test_prior"] = rep_p["sets"]["workspace"]["rms_mm"]
        rows[lv]["train_prior"] = res_p.train["rms_mm"]
        res_e, rep_e = identify_and_evaluate(model, train, {"workspace": test}, level=lv,
                                             priors="evidence", check=False)
        rows[lv]["test_evid"] = rep_e["sets"]["workspace"]["rms_mm"]
        rows[lv]["scale"] = (res_e.priors or {}).get("scale", 1.0)
    choice = choose_level(LEVELS, cv, holdout={lv: r["test"] for lv, r in rows.items()})
    cv_only = choose_level(LEVELS, cv)
    print(f"\n{title}: train {train.n_poses} poses, test {test.n_poses} (RMS mm)")
    print(f"  {'level':<9}{'params':>7}{'cond':>10}{'train':>9}{'cv':>9}{'hold-out':>10}"
          f"{'s':>7}{'priors: train':>15}{'hold-out':>10}{'evidence: hold-out':>20}")
    for lv, r in rows.items():
        print(f"  {lv:<9}{r['p']:>7d}{r['cond']:>10.0f}{r['train']:>9.3f}{r['cv']:>9.3f}"
              f"{r['test']:>10.3f}{r['s']:>7.1f}{r['train_prior']:>15.3f}{r['test_prior']:>10.3f}"
              f"{r['test_evid']:>13.3f} (x{r['scale']:g})")
    ch = choice["chosen"]
    print(f"  calibkit's choice: {ch} {rows[ch]['test']:.3f} mm on hold-out | unguarded full "
          f"{rows['full']['test']:.3f} mm | nominal (frames-only) {rows['frames']['test']:.3f} mm"
          f" | CV-only choice (no hold-out veto): {cv_only['chosen']} "
          f"{rows[cv_only['chosen']]['test']:.3f} mm")
    for line in describe_choice(choice):
        print("   ", line)
    extra = [w for w in warnings if "outside the joint ranges" in w]
    print(f"  extrapolation warning raised: {bool(extra)}")
    for w in extra + [w for w in warnings if w.startswith("condition number")][:1]:
        print("    warning:", w)
    ok = rows[ch]["test"] <= rows["frames"]["test"] and bool(extra)
    print(f"  goal (chosen ≤ nominal on hold-out, warning raised): {'met' if ok else 'NOT met'}")
    worse = [lv for lv in LEVELS[1:] if rows[lv]["test_prior"] > rows["frames"]["test"]]
    print(f"  with the default tolerance priors, every calibrated level ≤ nominal on hold-out: "
          f"{'met' if not worse else 'NOT met (' + ', '.join(worse) + ')'}")
    worse = [lv for lv in LEVELS[1:] if rows[lv]["test_evid"] > rows["frames"]["test"]]
    print(f"  with the evidence-scaled priors, every calibrated level ≤ nominal on hold-out: "
          f"{'met' if not worse else 'NOT met (' + ', '.join(worse) + ')'}")
    return rows, choice


def virtual(n_train, seed, band):
    from calibkit.sim import SimConfig, VirtualCell

    model = load_model("ur10e")
    cell = VirtualCell(model, seed=seed, config=SimConfig().with_(compliance=False))
    cell.warm_up()
    q0 = cell.random_reachable_poses(6 * n_train)
    rng = np.random.default_rng(seed)
    best = None
    for ref in range(10):  # a wrist configuration from which enough poses keep the SMR in sight
        q = q0.copy()
        q[:, 3:] = q0[ref, 3:] + rng.uniform(-band, band, (len(q), 3))
        ms = cell.measurement_set(cell.measure_poses(q))
        if best is None or ms.n_poses > best.n_poses:
            best = ms
        if ms.n_poses >= n_train:
            break
    train = best.subset(np.arange(min(n_train, best.n_poses)))
    test = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(200)))
    return model, train, test


def ipa(n_train, seed, band):
    env = os.environ.get("CALIBKIT_DATASETS")
    base = Path(env) if env else Path(__file__).resolve().parents[1] / "sample_data" / "public"
    _, C = read_measurements(base / "ipa-ur10" / "measurements_random_poses_C.csv")
    q = C.q
    inside = np.all(np.abs(q[:, 3:] - np.median(q[:, 3:], axis=0)) < band, axis=1)
    idx = np.random.default_rng(seed).permutation(np.flatnonzero(inside))[:n_train]
    return load_model("ur10"), C.subset(idx), C.subset(np.flatnonzero(~inside))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--band", type=float, default=0.15, help="half-width of the held joints, rad")
    args = ap.parse_args(argv)
    compare(*virtual(args.train, args.seed, args.band),
            title=f"virtual ur10e (rigid), joints 4-6 held ±{args.band} rad")
    compare(*ipa(args.train, args.seed, args.band),
            title=f"IPA UR10 series C, training poses with joints 4-6 within ±{args.band} rad "
                  "of their median, test the others")


if __name__ == "__main__":
    main()
