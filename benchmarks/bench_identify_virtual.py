"""Identification on the virtual cell: each level against the noise floor (Identify benchmark 1).

For the virtual ``ur10e`` and ``irb2600`` (10 kg payload, warmed up, laser tracker), 50 training
and 200 validation poses: validation RMS of the nominal model (frames-only registration), of
each identification level, and of the noise floor. The floor is measured, not assumed: the
error of the *true* robot's own kinematics against the same validation measurements (tracker
noise, repeatability, backlash), inflated by the fit's expected variance √(1 + p/(3N)).

Two truths: with joint compliance (the default virtual robot) and without it (rigid), so the
"full leaves the deflection, full+compliance closes it" story is measured both ways.

Run::

    .venv/bin/python benchmarks/bench_identify_virtual.py [--seeds 7 8 9] [--train 50]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from calibkit.core.identification import LEVELS, identify
from calibkit.core.kinematics import load_model
from calibkit.sim import SimConfig, VirtualCell


def truth_floor(cell: VirtualCell, ms) -> float:
    """RMS (mm) of measured minus true target positions: what no model can remove."""
    t2b = cell.last_truth["target2base"][np.isin(np.arange(len(cell.last_truth["target2base"])),
                                                 ms.pose_ids)]
    base2tracker = np.linalg.inv(cell.tracker.tracker2base)
    p_true = t2b[:, :3, 3] @ base2tracker[:3, :3].T + base2tracker[:3, 3]
    err = ms.points[:, 0] - p_true
    return float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))) * 1e3)


def run(robot: str, seed: int, config: SimConfig, n_train: int, n_val: int, payload: float):
    model = load_model(robot)
    cell = VirtualCell(model, seed=seed, config=config, payload_kg=payload)
    cell.warm_up()
    train = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(n_train)))
    val = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(n_val)))
    floor_raw = truth_floor(cell, val)
    rows = {}
    for level in LEVELS:
        t0 = time.perf_counter()
        res = identify(model, train, level, payload_kg=payload, payload_com=(0.0, 0.0, 0.05))
        dt = time.perf_counter() - t0
        rows[level] = dict(p=len(res.estimated), train=res.train["rms_mm"],
                           val=res.evaluate(val)["rms_mm"], cond=res.condition_number, s=dt)
    p_right = rows["full+compliance"]["p"] if config.compliance else rows["full"]["p"]
    floor = floor_raw * np.sqrt(1 + p_right / (3 * train.n_poses))
    return rows, floor_raw, floor


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[7])
    ap.add_argument("--train", type=int, default=50)
    ap.add_argument("--val", type=int, default=200)
    ap.add_argument("--payload", type=float, default=10.0)
    args = ap.parse_args(argv)
    truths = {"compliant truth": SimConfig(), "rigid truth": SimConfig().with_(compliance=False)}
    print(f"{args.train} training / {args.val} validation poses, payload {args.payload} kg, "
          "validation RMS of the position-error norm (mm)")
    for robot in ("ur10e", "irb2600"):
        for tname, cfg in truths.items():
            right = "full+compliance" if cfg.compliance else "full"
            for seed in args.seeds:
                rows, floor_raw, floor = run(robot, seed, cfg, args.train, args.val, args.payload)
                print(f"\n{robot}, {tname}, seed {seed}: measurement noise {floor_raw:.4f} mm, "
                      f"noise floor {floor:.4f} mm (right level: {right})")
                print(f"  {'level':<17}{'params':>7}{'train':>9}{'valid.':>9}{'valid/floor':>12}"
                      f"{'cond':>8}{'solve s':>9}")
                for level, r in rows.items():
                    print(f"  {level:<17}{r['p']:>7d}{r['train']:>9.4f}{r['val']:>9.4f}"
                          f"{r['val'] / floor:>12.2f}{r['cond']:>8.1f}{r['s']:>9.3f}")
                print(f"  goal: {right} within 1.15x of the floor -> "
                      f"{rows[right]['val'] / floor:.2f}x")


if __name__ == "__main__":
    main()
