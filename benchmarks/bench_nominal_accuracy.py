"""How far the NOMINAL model of a virtual robot misses tracker-measured points.

A real arm's nominal model misses by 0.5–2 mm; this benchmark checks the virtual cell does too.
The tracker pose and the SMR offset are unknown, so "misses" is measured after a frames-only
registration: tracker2base (6) and the SMR position in the tool (3) are fitted with the nominal
kinematics (``calibkit.core.identification.identify(level="frames")``); the residual norms are what the
kinematic errors leave. The baseline in the same run is the tracker noise floor: the same fit
on a cell whose robot *is* its nominal model (``SimConfig.error_free()``).

Run::

    .venv/bin/python benchmarks/bench_nominal_accuracy.py [--robot ur10e] [--poses 200]
                                                          [--seed 7] [--warm-up-s 7200]
"""

from __future__ import annotations

import argparse

from calibkit.core.identification import identify
from calibkit.core.kinematics import load_model
from calibkit.sim import SimConfig, VirtualCell


def nominal_accuracy(robot: str = "ur10e", n_poses: int = 200, seed: int = 7,
                     config: SimConfig | None = None, warm_up_s: float = 2 * 3600.0) -> dict:
    """Measure ``n_poses`` random reachable poses on a virtual cell and register frames only.

    Returns
    -------
    dict
        ``rms``, ``mean``, ``max`` of the position-error norm after registration (m),
        ``tracker2base`` (4, 4), ``target_in_tool`` (3,), ``n_visible``, ``n_poses``,
        ``tracker_sigma_mean`` (mean σ per axis of the tracker, m), ``cell``.
    """
    model = load_model(robot)
    cell = VirtualCell(model, seed=seed, config=config)
    cell.warm_up(warm_up_s)
    q_cmd = cell.random_reachable_poses(n_poses)
    df = cell.measure_poses(q_cmd)
    ms = cell.measurement_set(df)
    fit = identify(model, ms, level="frames")
    return {"rms": fit.train["rms_mm"] / 1e3, "mean": fit.train["mean_mm"] / 1e3,
            "max": fit.train["max_mm"] / 1e3, "tracker2base": fit.instrument2base,
            "target_in_tool": fit.target2tool[0], "n_visible": ms.n_poses, "n_poses": n_poses,
            "tracker_sigma_mean": float(ms.point_std.mean()), "cell": cell}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="ur10e")
    ap.add_argument("--poses", type=int, default=200)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--warm-up-s", type=float, default=2 * 3600.0)
    args = ap.parse_args(argv)
    real = nominal_accuracy(args.robot, args.poses, args.seed, SimConfig(), args.warm_up_s)
    floor = nominal_accuracy(args.robot, args.poses, args.seed, SimConfig.error_free(),
                             args.warm_up_s)
    print(f"virtual {args.robot}, seed {args.seed}, {args.poses} random reachable poses, "
          f"frames-only registration (tracker2base + SMR offset, 9 parameters), "
          f"warm-up {args.warm_up_s / 60:.0f} min")
    print(f"{'position error (mm)':<22}{'nominal model':>15}{'noise floor':>14}{'ratio':>9}")
    for key in ("rms", "mean", "max"):
        a, b = real[key] * 1e3, floor[key] * 1e3
        print(f"{key:<22}{a:>15.3f}{b:>14.3f}{a / b:>9.1f}")
    print(f"{'visible poses':<22}{real['n_visible']:>15d}{floor['n_visible']:>14d}")
    print(f"tracker sigma per axis (mean over poses): {floor['tracker_sigma_mean'] * 1e6:.1f} um")


if __name__ == "__main__":
    main()
