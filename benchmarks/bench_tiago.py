"""Real data, TIAGo + motion capture: calibkit side by side with FIGAROH 1.0.2 (Identify benchmark 2).

Train on the 2021-11-30 postures, validate on the 2021-11-26 ones (another day), FIGAROH's own
protocol: the training frames (base2mocap, marker offset) are applied unchanged to the
validation day. Position error norm of point 1, RMS in mm; solve time of each in the same run
(calibkit: the whole ``identify`` call — registration start, rank test, PRESS parameter
selection, LM, covariance;
FIGAROH: ``solve()``), both with one BLAS thread (calibkit sets that itself, see
``calibkit.core.threads``; FIGAROH is run under the same limit so that the ratio compares the
methods, not the BLAS configuration). Then calibkit with all four hand points (the full 6-D
pose FIGAROH discards), and with the validation frames re-registered (``--reregister-eval``).
Last, the tolerance priors (MAP) side by side with plain least squares, at ``full`` and
``full+compliance``, with point 1 and with all four points. Without FIGAROH installed, its
columns are the figures recorded with FIGAROH 1.0.2 on this machine (benchmarks/README.md),
labelled as such.

Run (FIGAROH from ``pip install -r benchmarks/requirements.txt``; without it only calibkit runs)::

    .venv/bin/python benchmarks/bench_tiago.py [--data-dir sample_data/public/figaroh-tiago]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from calibkit.core.identification import identify, not_selected
from calibkit.io import read_measurements
from calibkit.core.kinematics import load_model

JOINTS = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]
PUBLISHED = {"frames": (3.37, 4.87), "offsets": (2.88, 4.23), "full": (1.68, 3.22)}
#: FIGAROH 1.0.2 on this data, recorded on this machine (benchmarks/README.md): params, train
#: RMS, validation RMS mm, solve() s. Used only when FIGAROH is not installed, and then labelled.
RECORDED = {"frames": (9, 3.368, 4.875, 0.07), "offsets": (14, 2.876, 4.229, 0.22),
            "full": (30, 1.677, 3.219, 0.45)}


def _data_dir(arg):
    if arg:
        return Path(arg)
    env = os.environ.get("CALIBKIT_DATASETS")
    base = Path(env) if env else Path(__file__).resolve().parents[1] / "sample_data" / "public"
    return base / "figaroh-tiago"


def calibkit_run(model, train, val, level, repeats=5):
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = identify(model, train, level)
        times.append(time.perf_counter() - t0)
    return res, statistics.median(times), res.evaluate(val)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    d = _data_dir(args.data_dir)
    train_csv = d / "qualisys_2021-11-30_static_postures.csv"
    val_csv = d / "qualisys_2021-11-26_static_postures.csv"
    urdf = d / "tiago_48_schunk_nomesh.urdf"
    if not train_csv.exists():
        sys.exit(f"dataset not found in {d}")
    model = load_model(urdf, joints=JOINTS, tool_frame="wrist_ft_tool_link")
    _, tr4 = read_measurements(train_csv, joint_names=JOINTS)
    _, va4 = read_measurements(val_csv, joint_names=JOINTS)
    tr1, va1 = tr4.with_points([0]), va4.with_points([0])
    import importlib.util

    sys.path.insert(0, str(Path(__file__).parent))
    from figaroh_baseline import run_figaroh
    have_figaroh = importlib.util.find_spec("figaroh") is not None

    print("TIAGo, train 2021-11-30 (37 postures), validate 2021-11-26 (62), point 1, RMS mm")
    head = (f"{'level':<9}{'params':>12}{'train':>16}{'validation':>18}{'solve ms':>20}"
            f"{'speed-up':>10}{'published val':>15}")
    print(head)
    print(f"{'':<9}{'ck / fig':>12}{'ck / fig':>16}{'ck / fig':>18}{'ck / fig':>20}")
    for level in ("frames", "offsets", "full"):
        res, t_ck, ev = calibkit_run(model, tr1, va1, level, args.repeats)
        if have_figaroh:
            with threadpool_limits(limits=1, user_api="blas"):  # same BLAS setting as calibkit
                fig = run_figaroh(level, train_csv, val_csv, urdf, repeats=3)
            fp, ft, fv, fs = fig["n_params"], fig["train_rms_mm"], fig["val_rms_mm"], fig["solve_seconds"]
            if level == "full":
                fig_val_full = fv
            ratio = f"{fs / t_ck:>9.1f}x"
        else:  # the figures recorded with FIGAROH 1.0.2 on this machine (README), labelled
            fp, ft, fv, fs = RECORDED[level]
            ratio = f"{fs / t_ck:>8.1f}x*"
        print(f"{level:<9}{len(res.estimated):>6d} /{fp:>3d}{res.train['rms_mm']:>9.3f} /{ft:>6.3f}"
              f"{ev['rms_mm']:>11.3f} /{fv:>6.3f}{t_ck * 1e3:>11.1f} /{fs * 1e3:>7.1f}{ratio}"
              f"{PUBLISHED[level][1]:>15.2f}")
    uni = {lv: identify(model, tr1, lv, weighting="uniform").evaluate(va1)["rms_mm"]
           for lv in ("frames", "offsets", "full")}
    print("\nwith FIGAROH's equal weights (weighting='uniform'), validation RMS mm: "
          + ", ".join(f"{lv} {v:.3f}" for lv, v in uni.items()))
    res_all = identify(model, tr1, "full", select=None)
    res_sel = identify(model, tr1, "full")
    n_press = len(not_selected(res_sel.removed))
    print(f"\nfull, parameter selection: PRESS (leave-one-pose-out on the training poses) keeps "
          f"{len(res_sel.estimated)} of {len(res_sel.estimated) + n_press} identifiable "
          f"unknowns; fitting all of them (select=None): train {res_all.train['rms_mm']:.3f}, "
          f"validation {res_all.evaluate(va1)['rms_mm']:.3f} mm")
    print("\ncalibkit with all four hand points (full 6-D pose) and with re-registered validation:")
    print(f"{'level':<9}{'params':>7}{'train p1':>10}{'val p1':>9}{'val all':>9}"
          f"{'val p1 rereg':>14}")
    for level in ("frames", "offsets", "full"):
        res, _, ev = calibkit_run(model, tr4, va4, level, 1)
        rr = res.evaluate(va4, reregister=True)
        print(f"{level:<9}{len(res.estimated):>7d}{res.train['rms_mm']:>10.3f}{ev['rms_mm']:>9.3f}"
              f"{ev['rms_mm_all_points']:>9.3f}{rr['rms_mm']:>14.3f}")
    # the other direction: train on 11-26 (62 postures), validate on 11-30 — the selection and
    # the comparison are not tuned to one pair
    print("\nthe other way round: train 2021-11-26 (62), validate 2021-11-30 (37), point 1, "
          "validation RMS mm")
    print(f"{'level':<9}{'calibkit':>10}{'params':>8}{'FIGAROH':>10}{'params':>8}"
          f"{'all identifiable':>18}")
    for level in ("frames", "offsets", "full"):
        res = identify(model, va1, level)
        res_all = identify(model, va1, level, select=None)
        if have_figaroh:
            with threadpool_limits(limits=1, user_api="blas"):
                fig = run_figaroh(level, val_csv, train_csv, urdf)
            fv, fp = fig["val_rms_mm"], fig["n_params"]
        else:
            fv, fp = float("nan"), 0  # not recorded for this direction
        print(f"{level:<9}{res.evaluate(tr1)['rms_mm']:>10.3f}{len(res.estimated):>8d}{fv:>10.3f}"
              f"{fp:>8d}{res_all.evaluate(tr1)['rms_mm']:>12.3f} ({len(res_all.estimated)})")
    fig_full = fig_val_full if have_figaroh else RECORDED["full"][2]
    print("\ntolerance priors (MAP, calibkit.core.identification.priors; default: ±1 mm lengths, ±0.1° "
          "angles, ±0.5° joint zeros), train 11-30, validate 11-26, point-1 validation RMS mm "
          f"and its ratio to FIGAROH full ({fig_full:.3f} mm"
          f"{'' if have_figaroh else ', recorded'}); goal: full, all points, ≤ 0.85x")
    print(f"{'level':<17}{'points':<8}{'priors':<14}{'params':>7}{'train':>9}{'val p1':>9}"
          f"{'val all':>9}{'/ FIGAROH':>11}{'median data share':>19}")
    x3 = {"length_mm": 3.0, "angle_deg": 0.3, "joint_zero_deg": 1.5}
    for level in ("full", "full+compliance"):
        for pts, (tr, va) in (("1", (tr1, va1)), ("all", (tr4, va4))):
            for label, pr in (("off", None), ("default", "default"), ("default x3", x3),
                              ("evidence", "evidence")):
                res = identify(model, tr, level, priors=pr)
                if pr == "evidence":
                    label = f"evidence x{res.priors['scale']:g}"
                ev = res.evaluate(va)
                sh = sorted(res.data_share.values())
                print(f"{level:<17}{pts:<8}{label:<14}{len(res.estimated):>7d}"
                      f"{res.train['rms_mm']:>9.3f}{ev['rms_mm']:>9.3f}"
                      f"{ev.get('rms_mm_all_points', ev['rms_mm']):>9.3f}"
                      f"{ev['rms_mm'] / fig_full:>10.2f}x"
                      + (f"{sh[len(sh) // 2]:>19.2f}" if sh else f"{'—':>19}"))
    if not have_figaroh:
        print("\n(FIGAROH not installed: pip install -r benchmarks/requirements.txt; FIGAROH "
              "columns are the figures recorded on this machine, benchmarks/README.md; * speed-up "
              "against the recorded solve() time)")


if __name__ == "__main__":
    main()
