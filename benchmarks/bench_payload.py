"""Payload identification on the virtual cell: recovered vs true, over seeds (issue 7).

For the virtual ``ur10e`` with default noise (joint torques: true link inertias ±3 % / ±5 mm /
±10 % off nominal, friction, rotor inertia, ripple, 0.3 %-of-rating current noise at 500 Hz,
20-bit encoders; wrist F/T sensor with offsets and noise) and a 5–10 kg tool per seed
(:func:`calibkit.sim.dynamics.demo_tool`), each configuration is run on every seed:

* ``short`` / ``thorough`` — the two excitation presets (designed once for the robot);
* ``calibrated`` / ``nominal`` kinematics — step 04's identified model (calibkit's own
  identification, level ``full+compliance``, from 50 tracker poses of the same cell) or the
  nominal one;
* ``difference`` (loaded − unloaded run) / ``known`` (nominal robot dynamics subtracted);
* poor data: a single 10 s period with three times the current noise (where a plain
  least-squares fit starts to return unphysical inertias);
* the wrist F/T sensor at 6 static poses (mass and CoM only).

Figures per configuration: median and worst over the seeds of the mass error (%), the CoM
error (mm, norm), the largest principal-inertia error (%, sorted moments), whether the
estimate is physically consistent, and the time to identify. Beside each, the baseline of the
same run: plain *unconstrained* weighted least squares on the same equations, with the ratio
constrained / unconstrained, and how many seeds its solution is physically inconsistent on.

Run::

    .venv/bin/python benchmarks/bench_payload.py [--seeds 10] [--quick]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from calibkit.steps.payload.excitation import design_excitation
from calibkit.core.identification import identify
from calibkit.core.kinematics import load_model
from calibkit.steps.payload import (InertialParameters, PayloadWarning, ft_pose_plan, identify_payload,
                              identify_payload_ft)
from calibkit.steps.payload.inertia import _phi_consistency
from calibkit.sim import VirtualCell
from calibkit.sim.dynamics import (DynamicsConfig, FTSensor, JointTorqueSensor, demo_tool,
                                   measure_static_wrenches)


def errors(phi, true: InertialParameters) -> dict:
    """mass %, CoM mm, worst principal-inertia %, consistency of a φ (may be unphysical)."""
    cons = _phi_consistency(phi)["consistent"]
    if not phi[0] > 0:
        return {"mass_pct": abs(phi[0] - true.mass) / true.mass * 100, "com_mm": np.nan,
                "inertia_pct": np.nan, "consistent": False}
    p = InertialParameters.from_phi(phi)
    mt, me = np.linalg.eigvalsh(true.inertia), np.linalg.eigvalsh(p.inertia)
    return {"mass_pct": abs(p.mass - true.mass) / true.mass * 100,
            "com_mm": float(np.linalg.norm(p.com - true.com) * 1e3),
            "inertia_pct": float(np.max(np.abs(me - mt) / mt) * 100), "consistent": cons}


def run_seed(model, seed: int, designs: dict) -> dict:
    tool = demo_tool(seed)
    true = InertialParameters(tool["mass_kg"], tool["com"], tool["inertia"])
    cell = VirtualCell(model, seed=seed)
    cell.warm_up(3600)
    ms = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(50)))
    # what step 04 gives on this (compliant) robot: full+compliance is its right level
    # (bench_identify_virtual); the geometry of a plain `full` fit absorbs the deflection
    calibrated = identify(model, ms, level="full+compliance").model
    sensor = JointTorqueSensor(cell)
    logs = {}
    for name, d in designs.items():
        cell.set_payload(0.0)
        unloaded = sensor.record(d.trajectory)
        cell.set_payload(tool["mass_kg"], tool["com"], tool["inertia"])
        logs[name] = (sensor.record(d.trajectory), unloaded)
    # poor data: one 10 s period of the short trajectory with 3x the current noise
    noisy = JointTorqueSensor(cell, config=DynamicsConfig().with_(torque_noise_per_rated=0.009))
    one = designs["short"].trajectory.with_periods(1)
    cell.set_payload(0.0)
    unloaded = noisy.record(one)
    cell.set_payload(tool["mass_kg"], tool["com"], tool["inertia"])
    logs["poor"] = (noisy.record(one), unloaded)
    configs = {
        "short, calibrated, difference": ("short", calibrated, "difference"),
        "thorough, calibrated, difference": ("thorough", calibrated, "difference"),
        "short, nominal, difference": ("short", model, "difference"),
        "short, calibrated, known": ("short", calibrated, "known"),
        "short, nominal, known": ("short", model, "known"),
        "10 s, 3x noise, calibrated, diff.": ("poor", calibrated, "difference"),
    }
    out = {}
    for label, (traj, kin, method) in configs.items():
        loaded, unloaded = logs[traj]
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PayloadWarning)
            r = identify_payload(kin, loaded, unloaded if method == "difference" else None,
                                 method=method)
        dt = time.perf_counter() - t0
        out[label] = {"constrained": {**errors(r.phi, true), "s": dt},
                      "unconstrained": errors(r.unconstrained_phi, true)}
    # wrist F/T sensor, 6 static poses, 200 readings each
    ft = FTSensor(cell)
    wrenches = measure_static_wrenches(cell, ft, ft_pose_plan(model, 6), samples=200)
    t0 = time.perf_counter()
    f = identify_payload_ft(calibrated, wrenches)
    dt = time.perf_counter() - t0
    out["F/T sensor, 6 static poses"] = {"constrained": {
        "mass_pct": abs(f.params.mass - true.mass) / true.mass * 100,
        "com_mm": float(np.linalg.norm(f.params.com - true.com) * 1e3), "inertia_pct": np.nan,
        "consistent": True, "s": dt}}
    return out


def fmt_stat(values, digits=2) -> str:
    v = np.asarray(values, float)
    if np.all(np.isnan(v)):
        return "–".center(15)
    return f"{np.nanmedian(v):6.{digits}f} / {np.nanmax(v):6.{digits}f}"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="number of seeds (0 … N-1)")
    ap.add_argument("--quick", action="store_true",
                    help="fewer optimiser iterations for the thorough trajectory")
    args = ap.parse_args(argv)
    model = load_model("ur10e")
    designs = {}
    for preset in ("short", "thorough"):
        t0 = time.perf_counter()
        kw = {"max_iter": 30, "n_starts": 1} if (args.quick and preset == "thorough") else {}
        designs[preset] = design_excitation(model, preset, **kw)
        d = designs[preset]
        print(f"{preset:9s} trajectory: {d.trajectory.duration_s:.0f} s per run, "
              f"{d.trajectory.harmonics} harmonics of {d.trajectory.base_frequency_hz} Hz, "
              f"condition number {d.condition_number:.2f} (random start "
              f"{d.initial_condition_number:.1f}), designed in {time.perf_counter() - t0:.0f} s")
    results = []
    for seed in range(args.seeds):
        t0 = time.perf_counter()
        results.append(run_seed(model, seed, designs))
        print(f"seed {seed}: {time.perf_counter() - t0:.1f} s", flush=True)
    labels = list(results[0])
    print()
    print(f"ur10e virtual cell, {args.seeds} seeds, 5-10 kg tools; median / worst over seeds")
    head = (f"{'configuration':34s} {'mass err %':>15s} {'CoM err mm':>15s} "
            f"{'principal I %':>15s} {'consistent':>10s} {'identify s':>15s}")
    print(head)
    print("-" * len(head))
    for lab in labels:
        for kind in ("constrained", "unconstrained"):
            rows = [r[lab].get(kind) for r in results]
            if rows[0] is None:
                continue
            name = lab if kind == "constrained" else "  baseline: unconstrained LS"
            cons = sum(bool(x["consistent"]) for x in rows)
            t = fmt_stat([x["s"] for x in rows], 2) if "s" in rows[0] else "".center(15)
            print(f"{name:34s} {fmt_stat([x['mass_pct'] for x in rows], 3):>15s} "
                  f"{fmt_stat([x['com_mm'] for x in rows], 3):>15s} "
                  f"{fmt_stat([x['inertia_pct'] for x in rows], 1):>15s} "
                  f"{cons:>4d}/{len(rows):<5d} {t:>15s}")
        if "unconstrained" in results[0][lab]:
            ratio = []
            for key in ("mass_pct", "com_mm", "inertia_pct"):
                c = np.nanmedian([r[lab]["constrained"][key] for r in results])
                u = np.nanmedian([r[lab]["unconstrained"][key] for r in results])
                ratio.append(c / u if u > 0 else np.nan)
            print(f"{'  ratio constrained / baseline':34s} {ratio[0]:15.2f} {ratio[1]:15.2f} "
                  f"{ratio[2]:15.2f}")
    print()
    print("Targets (issue 7): mass <= 1 %, CoM <= 2 mm, principal inertias <= 10 %, physically "
          "consistent on every seed.")


if __name__ == "__main__":
    main()
