"""Real data, UR10 + Leica laser tracker (Fraunhofer IPA): nominal vs calibrated (Identify benchmark 3).

Train on a random subset of series C (random poses), evaluate on the rest of C (same session,
same tracker placement: the fitted frames apply), and on series B (joint configurations) and D
(ISO cubes), which were recorded in other sessions: their tracker and probe frames are
re-registered (``reregister=True``: only instrument2base and the probe offset are refitted, the
kinematics stay as identified). Then, for B and D, the frames and the joint offsets refitted on
``--check`` poses of the session, on the nominal model and on the C calibration, against the
session's own full calibration on those poses. Last, the PRESS parameter selection against
fitting every identifiable parameter, on small training sets of C. Position error norm of the T-Mac probe, mm. The baseline in the
same run is the nominal UR10 model with the same registration.

Run::

    .venv/bin/python benchmarks/bench_ipa.py [--train 500] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from calibkit.core.identification import identify
from calibkit.io import read_measurements
from calibkit.core.kinematics import load_model


def _data_dir():
    env = os.environ.get("CALIBKIT_DATASETS")
    base = Path(env) if env else Path(__file__).resolve().parents[1] / "sample_data" / "public"
    return base / "ipa-ur10"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--check", type=int, default=40,
                    help="poses of sessions B and D used to refit the frames / joint offsets")
    args = ap.parse_args(argv)
    d = _data_dir()
    if not d.exists():
        sys.exit(f"dataset not found in {d}")
    model = load_model("ur10")
    _, C = read_measurements(d / "measurements_random_poses_C.csv")
    _, B = read_measurements(d / "measurements_joint_configurations_B.csv")
    _, D = read_measurements(d / "measurements_iso_cubes_D.csv")
    idx = np.random.default_rng(args.seed).permutation(C.n_poses)
    train, rest = C.subset(idx[:args.train]), C.subset(idx[args.train:])
    print(f"UR10 + laser tracker: train {train.n_poses} poses of series C, evaluate on the other "
          f"{rest.n_poses} of C, on B ({B.n_poses}) and D ({D.n_poses}) re-registered; "
          "RMS (max) of the probe position error, mm")
    print(f"{'level':<10}{'params':>7}{'cond':>9}{'solve s':>9}{'train C':>15}{'rest of C':>15}"
          f"{'B rereg':>15}{'D rereg':>15}")
    base = None
    for level in ("frames", "offsets", "full"):
        t0 = time.perf_counter()
        res = identify(model, train, level)
        dt = time.perf_counter() - t0
        cols = [res.train, res.evaluate(rest), res.evaluate(B, reregister=True),
                res.evaluate(D, reregister=True)]
        if base is None:
            base = cols
        print(f"{level:<10}{len(res.estimated):>7d}{res.condition_number:>9.0f}{dt:>9.2f}"
              + "".join(f"{c['rms_mm']:>8.3f} ({c['max_mm']:4.2f})" for c in cols))
        print(f"{'  ratio to nominal':<35}"
              + "".join(f"{c['rms_mm'] / b['rms_mm']:>15.2f}" for c, b in zip(cols, base)))
    # Sessions B and D: re-registering the frames is not enough (D gets worse than nominal).
    # Re-identifying the joint offsets too, on a few of the session's own poses, on top of the
    # C calibration: if the geometry transfers and only the zeros moved between sessions
    # (re-mastering, encoder re-homing), this recovers most of the calibration.
    print(f"\nother sessions: frames (+ joint offsets) refitted on {args.check} poses of the "
          "session, RMS (max) mm on the session's other poses")
    print(f"{'model':<26}{'refit':<18}{'B':>15}{'D':>15}")
    rng = np.random.default_rng(args.seed + 1)
    splits = {}
    for name, S in (("B", B), ("D", D)):
        p = rng.permutation(S.n_poses)
        splits[name] = (S.subset(p[:args.check]), S.subset(p[args.check:]))
    rows = [("nominal", model, "frames"), ("nominal", model, "offsets"),
            ("C calibration (full)", res.model, "frames"),
            ("C calibration (full)", res.model, "offsets")]
    for label, start, lv in rows:
        cells = []
        for name in ("B", "D"):
            fit, other = splits[name]
            ev = identify(start, fit, lv).evaluate(other)
            cells.append(f"{ev['rms_mm']:>8.3f} ({ev['max_mm']:4.2f})")
        print(f"{label:<26}{lv + ' refit':<18}" + "".join(cells))
    own = []
    for name in ("B", "D"):
        fit, other = splits[name]
        own.append(identify(model, fit, "full").evaluate(other))
    print(f"{'nominal':<26}{'full, own session':<18}"
          + "".join(f"{ev['rms_mm']:>8.3f} ({ev['max_mm']:4.2f})" for ev in own))
    press_vs_all(model, C)


def press_vs_all(model, C, sizes=(30, 60, 120, 250), seeds=5) -> None:
    """Same-session validation of the PRESS selection: few training poses of C, the rest of C."""
    print("\nparameter selection on small training sets of C (5 random draws each), full level: "
          "RMS mm on the rest of C, median over draws")
    print(f"{'poses':>6}{'all identifiable':>20}{'PRESS':>16}{'ratio median':>14}{'worst':>8}")
    for n in sizes:
        rows = []
        for seed in range(seeds):
            idx = np.random.default_rng(seed).permutation(C.n_poses)
            tr, rest = C.subset(idx[:n]), C.subset(idx[n:])
            a = identify(model, tr, "full", select=None)
            b = identify(model, tr, "full", select="press")
            rows.append((a.evaluate(rest)["rms_mm"], b.evaluate(rest)["rms_mm"],
                         len(a.estimated), len(b.estimated)))
        r = np.array(rows)
        print(f"{n:>6d}{np.median(r[:, 0]):>12.3f} ({int(np.median(r[:, 2]))} p)"
              f"{np.median(r[:, 1]):>9.3f} ({int(np.median(r[:, 3]))} p)"
              f"{np.median(r[:, 1] / r[:, 0]):>14.3f}{np.max(r[:, 1] / r[:, 0]):>8.3f}")


if __name__ == "__main__":
    main()
