"""Offline compensation on the virtual cell: where compensated targets land (Identify step).

Desired tool poses (what a CAD program asks for: nominal FK of reachable joints) are sent
(a) as they are, to a controller running the nominal model, and (b) compensated with
:func:`calibkit.core.compensate.compensate_targets` (IK on the calibrated model, FK on the nominal).
The virtual robot executes them; the tracker measures where the target really lands, compared
with where it was wanted (base frame of the identification). Goal: compensated RMS within 1.2×
the identification's hold-out RMS.

Run::

    .venv/bin/python benchmarks/bench_compensation.py [--seeds 21 22 23]
"""

from __future__ import annotations

import argparse

import numpy as np

from calibkit.core.compensate import compensate_targets
from calibkit.core.identification import identify
from calibkit.core.kinematics import load_model
from calibkit.sim import SimConfig, VirtualCell


def landing_rms(cell, res, q_cmd, desired):
    ms = cell.measurement_set(cell.measure_poses(q_cmd))
    want = np.einsum("nij,j->ni", desired[:, :3, :3], res.target2tool[0]) + desired[:, :3, 3]
    inst = res.instrument2base
    got = ms.points[:, 0] @ inst[:3, :3].T + inst[:3, 3]
    return float(np.sqrt(np.mean(np.sum((got - want[ms.pose_ids]) ** 2, axis=1)))) * 1e3


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[21, 22, 23])
    args = ap.parse_args(argv)
    m = load_model("ur10e")
    print(f"{'seed':>5}{'level':>17}{'hold-out RMS':>14}{'sent as is':>12}{'compensated':>13}"
          f"{'comp / hold-out':>17}")
    for seed in args.seeds:
        for level, cfg in (("full", SimConfig().with_(compliance=False)),
                           ("full+compliance", SimConfig())):
            cell = VirtualCell(m, seed=seed, config=cfg, payload_kg=8.0, payload_com=(0, 0, 0))
            cell.warm_up()
            tr = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(60)))
            va = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(100)))
            res = identify(m, tr, level, payload_kg=8.0)
            val = res.evaluate(va)["rms_mm"]
            q_plan = cell.random_reachable_poses(60)
            desired = m.fk(q_plan)
            comp = compensate_targets(res, desired, q_plan, strict=False)
            ok = comp["converged"]
            before = landing_rms(cell, res, q_plan[ok], desired[ok])
            after = landing_rms(cell, res, comp["q"][ok], desired[ok])
            note = "" if ok.all() else f"  ({int((~ok).sum())} target(s) out of the real reach)"
            print(f"{seed:>5}{level:>17}{val:>14.4f}{before:>12.4f}{after:>13.4f}"
                  f"{after / val:>17.2f}{note}")


if __name__ == "__main__":
    main()
