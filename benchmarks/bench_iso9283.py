"""ISO 9283 validation: estimator quality, before vs after on the virtual cell, real UR10 cubes.

Figures printed side by side with their baseline in the same run:

1. RP_l of an isotropic Gaussian at the standard's n = 30 cycles (Monte Carlo) against the
   closed form σ(√(8/π) + 3√(3 − 8/π)): bias and spread of the estimate.
2. Virtual ur10e (several seeds): nominal vs calibrated AP and RP on the ISO cube (30 cycles,
   100 % load), the calibrated AP against the identification's own hold-out RMS (baseline), and
   RP after / RP before (calibration cannot improve repeatability: ≈ 1).
3. Real data, IPA UR10 series D (ISO cubes), tracker registered on the other cubes: nominal AP
   per cube against a calibration fitted on series C (another session).

Run::

    .venv/bin/python benchmarks/bench_iso9283.py [--seeds 7 11 21] [--cycles 30]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

import calibkit
from calibkit.core import iso9283
from calibkit.steps import validate as V
from calibkit.workflow.virtual import validate as W
from calibkit.sim import VirtualCell


def estimator(n: int = 30, trials: int = 20_000, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    expect = np.sqrt(8 / np.pi) + 3 * np.sqrt(3 - 8 / np.pi)
    rp = np.array([iso9283.pose_repeatability_rp(rng.normal(0, 1, (n, 3)))["RP_l"]
                   for _ in range(trials)])
    print(f"1. RP_l / σ of an isotropic Gaussian, n = {n} cycles, {trials} trials")
    print(f"   closed form (n → ∞) {expect:.4f}   mean estimate {rp.mean():.4f} "
          f"(ratio {rp.mean() / expect:.4f})   5–95 % {np.percentile(rp, 5):.3f}–"
          f"{np.percentile(rp, 95):.3f}")


def virtual(seeds, cycles: int) -> None:
    print(f"\n2. Virtual ur10e, ISO cube, {cycles} cycles, 100 % load (12.5 kg), 100 % speed; "
          "mm")
    print(f"   {'seed':>4} {'side':>6} {'AP nom':>8} {'AP cal':>8} {'val RMS':>8} "
          f"{'AP cal/val':>10} {'RP nom':>8} {'RP cal':>8} {'RP cal/nom':>10} "
          f"{'test s':>7} {'ident s':>7}")
    m = calibkit.load_model("ur10e")
    for seed in seeds:
        vc = VirtualCell(m, seed=seed)
        vc.warm_up()
        t0 = time.perf_counter()
        src = W.quick_identification(vc, m)  # no cell: a stand-alone calibration (60 + 40 poses)
        t_id = time.perf_counter() - t0
        plan = V.plan_test_cube(m, src.result.instrument2base, src.result.target2tool[0],
                                target_normal=vc.tracker.target2tool[:3, 2],
                                verify=lambda p, vc=vc: W.dry_run(vc, p))
        vv = W.VirtualValidation(vc, src.result, plan)
        t0 = time.perf_counter()
        b = vv.pose_test("before", V.Condition(1.0, 1.0), cycles).characteristics()
        a = vv.pose_test("after", V.Condition(1.0, 1.0), cycles).characteristics()
        t_test = time.perf_counter() - t0
        print(f"   {seed:>4} {plan.cube.side * 1e3:>6.0f} {b['AP_p_max'] * 1e3:>8.3f} "
              f"{a['AP_p_max'] * 1e3:>8.4f} {src.validation_rms_mm:>8.4f} "
              f"{a['AP_p_max'] * 1e3 / src.validation_rms_mm:>10.2f} "
              f"{b['RP_l_max'] * 1e3:>8.4f} {a['RP_l_max'] * 1e3:>8.4f} "
              f"{a['RP_l_max'] / b['RP_l_max']:>10.2f} {t_test:>7.2f} {t_id:>7.2f}")


def real(train: int = 500) -> None:
    env = os.environ.get("CALIBKIT_DATASETS")
    base = Path(env) if env else Path(__file__).resolve().parents[1] / "sample_data" / "public"
    d = base / "ipa-ur10"
    if not (d / "measurements_iso_cubes_D.csv").is_file():
        print("\n3. IPA UR10: dataset not found, skipped")
        return
    from calibkit.core.identification import identify
    from calibkit.io import read_ipa

    m = calibkit.load_model("ur10")
    raw, D = read_ipa(d / "measurements_iso_cubes_D.csv")
    _, C = read_ipa(d / "measurements_random_poses_C.csv")
    ok = np.flatnonzero(np.isfinite(C.points[:, 0]).all(axis=1))
    res = identify(m, C.subset(np.random.default_rng(0).permutation(ok)[:train]), "full")
    t0 = time.perf_counter()
    out = V.ipa_iso_cubes(raw, D, m, calibrated=res)
    dt = time.perf_counter() - t0
    c = out["cubes"]
    print(f"\n3. IPA UR10 series D: {out['n_cubes']} cubes, {out['n_runs']} runs, leave-one-cube-"
          f"out registration ({dt:.1f} s); 'after' = full calibration on {train} poses of C "
          f"(train RMS {res.train['rms_mm']:.3f} mm)")
    for col, unit in (("AP_max_mm", "mm"), ("AP_mean_mm", "mm"), ("AD_max_mm", "mm"),
                      ("APabc_max_deg", "deg")):
        bm, am = c[col].mean(), c[f"{col}_after"].mean()
        print(f"   mean over cubes of {col:<14} nominal {bm:7.3f} {unit}   calibrated on C "
              f"{am:7.3f} {unit}   ratio {am / bm:5.2f}")
    print(f"   registration RMS: nominal {out['registration_rms_mm']['_before']:.3f} mm, "
          f"calibrated {out['registration_rms_mm']['_after']:.3f} mm")
    cen = out["centres"]
    print(f"   RP_l at {len(cen)} cube centres visited 3–5 times: median "
          f"{cen['RP_l_mm'].median():.3f} mm (max {cen['RP_l_mm'].max():.3f}); "
          "UR10 data sheet: ±0.1 mm")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[7, 11, 21])
    ap.add_argument("--cycles", type=int, default=iso9283.POSE_CYCLES)
    args = ap.parse_args(argv)
    estimator()
    virtual(args.seeds, args.cycles)
    real()


if __name__ == "__main__":
    main()
