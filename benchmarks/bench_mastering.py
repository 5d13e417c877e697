"""Mastering and warm-up benchmarks: figures against the virtual cell's ground truth, and the
drift analysis on the real IPA UR10 series.

Each figure is printed beside a baseline computed in the same run:

1. **Reference marks** — |mark correction − true encoder-zero error| per joint, against the
   error left without mastering (the true zero error itself).
2. **Zero change after a motor replacement** (circle-point against the previous mastering,
   default tracker, 20 points per sweep; goal ≤ 0.005° per joint) —
   :func:`calibkit.steps.master.zero_shifts` (all-joint fit, then the changed joints refitted with
   the others held), against the naive estimate from the swept joint's own circle (phase
   change of its SMR points), each joint shifted in turn; with the cell's SMR and with an SMR
   100 mm off the flange axis.
3. **Axis directions** — angle between measured and true (pinocchio) axes: the joint
   product-of-exponentials refinement against the single-circle plane fits.
4. **Time constant** (goal within 10 %) — the shared-τ first-order fit against the best single
   axis's own fit.
5. **Real data** — :func:`calibkit.steps.warmup.drift_from_log` on the IPA UR10 series B, C, D
   (temperature column, no repeated pose, mangled timestamps), after a frames-only
   registration and after a full identification.
6. **Files** — the sample session (``sample_data/01_master``) through the readers and the step
   on a real-type cell, against the truth of its seed (no public real mastering data exists).

Run::

    .venv/bin/python benchmarks/bench_mastering.py [--seeds 4] [--points 20] [--quick]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

import calibkit
from calibkit.steps import master as M
from calibkit.steps import warmup as TH
from calibkit.sim import SimConfig, VirtualCell
from calibkit.workflow.virtual import master as V
from calibkit.workflow.virtual.warmup import drift_series

UR = calibkit.load_model("ur10e")

#: UR10 (CB-series) nominal kinematics in calibkit's MDH form (UR's published DH: d1 0.1273,
#: a2 -0.612, a3 -0.5723, d4 0.163941, d5 0.1157, d6 0.0922), for the IPA UR10 series.
UR10_MDH = """name: ur10
joints:
  - {name: shoulder_pan_joint, type: revolute, alpha: 0.0, a: 0.0, d: 0.1273, theta: 0.0, lower: -6.28, upper: 6.28}
  - {name: shoulder_lift_joint, type: revolute, alpha: 1.5707963267948966, a: 0.0, d: 0.0, theta: 0.0, lower: -6.28, upper: 6.28}
  - {name: elbow_joint, type: revolute, alpha: 0.0, a: -0.612, d: 0.0, theta: 0.0, lower: -6.28, upper: 6.28}
  - {name: wrist_1_joint, type: revolute, alpha: 0.0, a: -0.5723, d: 0.163941, theta: 0.0, lower: -6.28, upper: 6.28}
  - {name: wrist_2_joint, type: revolute, alpha: 1.5707963267948966, a: 0.0, d: 0.1157, theta: 0.0, lower: -6.28, upper: 6.28}
  - {name: wrist_3_joint, type: revolute, alpha: -1.5707963267948966, a: 0.0, d: 0.0922, theta: 0.0, lower: -6.28, upper: 6.28}
"""  # noqa: E501


def _true_axes(vc, sweeps):
    """Pinocchio joint axes (tracker frame) at the middle of each joint's own sweep."""
    r = vc.robot
    b2t = np.linalg.inv(vc.tracker.tracker2base)
    q_true = vc.last_truth["q_true"]
    dirs = []
    for i, jid in enumerate(r._jid):
        rows = np.flatnonzero(sweeps["sweep"].to_numpy() == vc.joint_names[i])
        r._fk(q_true[rows[len(rows) // 2]])
        dirs.append(b2t[:3, :3] @ r.data.oMi[jid].rotation[:, 2])
    return np.array(dirs)


def _angle_deg(a, b):
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def _naive_shift(cpa_old, new_sweeps, joint):
    """Zero change of ``joint`` from its own circle: mean change of the SMR angle."""
    f = cpa_old.fits[joint]
    new = M.split_sweeps(new_sweeps, UR.joint_names, UR.joint_types)[joint]
    old = cpa_old.sweeps[joint]
    i = UR.joint_names.index(joint)

    def ang(P):
        d = P - f.centre
        return np.unwrap(np.arctan2(d @ f.basis_v, d @ f.basis_u))

    return float(np.mean((ang(new["points"]) - new["q"][:, i])
                         - (ang(old["points"]) - old["q"][:, i])))


def offset_nest():
    """An SMR nest 100 mm off the flange axis, normal along the tool z axis."""
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 0.03]
    return T


def bench_marks(seeds):
    rows = []
    for s in seeds:
        vc = VirtualCell(UR, seed=s)
        z = vc.robot.zero_offsets.copy()
        chk = M.mastering_from_marks(UR, V.read_reference_marks(vc))
        rows.append((np.degrees(np.abs(chk.corrections - z)), np.degrees(np.abs(z))))
    err = np.array([r[0] for r in rows])
    base = np.array([r[1] for r in rows])
    print("\n1. Reference marks: zero error left, deg (mean over seeds)")
    print(f"{'joint':22s} {'after marks':>12s} {'no mastering':>13s} {'ratio':>7s}")
    for i, j in enumerate(UR.joint_names):
        print(f"{j:22s} {err[:, i].mean():12.4f} {base[:, i].mean():13.4f} "
              f"{err[:, i].mean() / base[:, i].mean():7.3f}")
    print("   (after marks: what is left is backlash/2 and the gravity sag at the mastering "
          "pose, which the mastering pose defines into the zero)")


def bench_zero_shifts(seeds, n_points, nest=None, label=""):
    shift = np.deg2rad(0.25)
    errs, naive, flagged_ok = [], [], 0
    t0 = time.perf_counter()
    for s in seeds:
        vc = VirtualCell(UR, seed=s, target2tool=nest)
        vc.warm_up(3 * 3600)
        plan = V.sweep_plan(vc, UR, n_points=n_points)
        cpa = M.circle_point_analysis(UR, V.measure_sweeps(vc, plan))
        e_row, n_row = [], []
        for i, j in enumerate(UR.joint_names):
            z0 = vc.robot.zero_offsets.copy()
            V.simulate_motor_replacement(vc, j, shift)
            new = V.measure_sweeps(vc, plan)
            zs = M.zero_shifts(cpa, new)
            vc.robot.zero_offsets = z0
            e_row.append(np.degrees(abs(zs.shifts[i] - shift)))
            n_row.append(np.degrees(abs(_naive_shift(cpa, new, j) - shift)))
            flagged_ok += zs.changed == [j]
        errs.append(e_row)
        naive.append(n_row)
    errs, naive = np.array(errs), np.array(naive)
    n = len(seeds) * len(UR.joint_names)
    print(f"\n2{label}. Zero change of 0.25° recovered by circle-point, |error| deg "
          f"({n_points} points per sweep, {len(seeds)} seeds, {time.perf_counter() - t0:.1f} s)")
    print(f"{'joint':22s} {'zero_shifts':>10s} {'max':>8s} {'own circle':>11s} {'ratio':>7s}"
          f" {'goal 0.005°':>12s}")
    for i, j in enumerate(UR.joint_names):
        print(f"{j:22s} {errs[:, i].mean():10.4f} {errs[:, i].max():8.4f} "
              f"{naive[:, i].mean():11.4f} {errs[:, i].mean() / naive[:, i].mean():7.3f} "
              f"{'met' if errs[:, i].max() <= 0.005 else 'missed':>12s}")
    print(f"   only the replaced joint flagged in {flagged_ok}/{n} cases")


def bench_axes(seeds, n_points):
    poe, single, stated = [], [], []
    for s in seeds:
        vc = VirtualCell(UR, seed=s, config=SimConfig().with_(compliance=False))
        vc.warm_up(3 * 3600)
        plan = V.sweep_plan(vc, UR, n_points=n_points)
        sweeps = V.measure_sweeps(vc, plan)
        truth = _true_axes(vc, sweeps)
        cpa = M.circle_point_analysis(UR, sweeps)
        poe.append([_angle_deg(cpa.axis_model.directions[i], truth[i]) for i in range(6)])
        single.append([_angle_deg(cpa.fits[j].normal, truth[i])
                       for i, j in enumerate(UR.joint_names)])
        stated.append(cpa.axes["direction_std_deg"].to_numpy())
    poe, single, stated = map(np.array, (poe, single, stated))
    print(f"\n3. Axis direction error vs pinocchio truth, deg (mean over {len(seeds)} seeds; "
          "rigid joints)")
    print(f"{'joint':22s} {'joint POE fit':>14s} {'single circle':>14s} {'ratio':>7s} "
          f"{'stated σ':>9s}")
    for i, j in enumerate(UR.joint_names):
        print(f"{j:22s} {poe[:, i].mean():14.4f} {single[:, i].mean():14.4f} "
              f"{poe[:, i].mean() / single[:, i].mean():7.3f} {stated[:, i].mean():9.4f}")


def bench_tau(seeds):
    shared_err, single_err = [], []
    for s in seeds:
        vc = VirtualCell(UR, seed=s)
        rng = np.random.default_rng(s)
        q = vc.random_reachable_poses(2, rng=rng)
        df = drift_series(vc, q, duration_s=150 * 60, interval_s=60,
                          cycle=vc.random_reachable_poses(4, rng=rng))
        a = TH.analyse_drift(df)
        tau = vc.config.thermal_tau / 60
        shared_err.append(abs(a.tau_min - tau) / tau)
        best = a.per_axis.loc[a.per_axis["amplitude_mm"].abs().idxmax()]
        single_err.append(abs(best["tau_min"] - tau) / tau)
    se, si = np.array(shared_err) * 100, np.array(single_err) * 100
    print(f"\n4. Thermal time constant (true 35 min), |error| % over {len(seeds)} seeds, "
          "150 min at 1-min visits, 2 poses")
    print(f"{'shared-τ fit':>14s} {'best single axis':>17s} {'ratio':>7s} {'goal 10 %':>10s}")
    print(f"{se.mean():14.2f} {si.mean():17.2f} {se.mean() / si.mean():7.3f} "
          f"{'met' if se.max() <= 10 else 'missed':>10s}   (max {se.max():.2f} %)")


def bench_ipa():
    d = Path(os.environ.get("CALIBKIT_DATASETS",
                            Path(__file__).resolve().parents[1] / "sample_data" / "public"))
    d = d / "ipa-ur10"
    print("\n5. Real data: IPA UR10 series (laser tracker, temperature column, no repeated pose)")
    if not d.is_dir():
        print(f"   skipped: {d} not found (set CALIBKIT_DATASETS)")
        return
    from calibkit.io.ipa import read_ipa

    tmp = Path(tempfile.mkdtemp()) / "ur10.yaml"
    tmp.write_text(UR10_MDH)
    model = calibkit.load_model(tmp)
    for name in ("measurements_joint_configurations_B.csv", "measurements_random_poses_C.csv",
                 "measurements_iso_cubes_D.csv"):
        path = d / name
        if not path.exists():
            continue
        _, ms = read_ipa(path)
        for level in ("frames", "full"):
            t0 = time.perf_counter()
            r = TH.drift_from_log(ms, model, level=level)
            print(f"   {name} ({ms.n_poses} rows, {level}, {time.perf_counter() - t0:.1f} s): "
                  f"{'DRIFT FOUND' if r.found else 'no drift found'}")
            print(f"      {r.message}")


def bench_files(seed: int = 7):
    """6. The file path: the sample session's files (sample_data/01_master) through the readers
    and the step on a real-type cell, against the truth of the seed that wrote them."""
    from calibkit import inputs
    from calibkit.cell import Cell

    sample = Path(__file__).resolve().parents[1] / "sample_data" / "01_master"
    print("\n6. Files: sample_data/01_master imported into a real-type cell (no simulator)")
    if not sample.is_dir():
        print(f"   skipped: {sample} not found")
        return
    cell = Cell.create(Path(tempfile.mkdtemp()) / "c", robot="ur10e")
    for name, role in (("marks_as_found.csv", "as_found"),
                       ("marks_after_correction.csv", "after_correction"), ("sweeps.csv", None)):
        inputs.import_file(cell, "master", sample / name, role=role)
    t0 = time.perf_counter()
    run = M.run(cell)
    dt = time.perf_counter() - t0
    truth = VirtualCell(UR, seed=seed).robot.zero_offsets
    err = np.degrees(np.abs(run.check.corrections - truth))
    print(f"   |mark correction - true zero error|: max {err.max():.4f} deg "
          f"(no mastering: {np.degrees(np.abs(truth)).max():.4f} deg); circle RMS "
          f"{run.cpa.summary()['circle_rms_mm'] * 1e3:.1f} um; step {dt:.2f} s")
    print("   No public real data set of reference-mark readings or circle-point sweeps exists;"
          " for your own: calibkit import CELL master FILE, then M.run(cell).")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--points", type=int, default=20)
    p.add_argument("--quick", action="store_true", help="2 seeds, skip the real data")
    a = p.parse_args(argv)
    seeds = list(range(1, (2 if a.quick else a.seeds) + 1))
    bench_marks(seeds)
    bench_zero_shifts(seeds, a.points, label="a")
    bench_zero_shifts(seeds, a.points, nest=offset_nest(), label="b (SMR 100 mm off-axis)")
    bench_axes(seeds, a.points)
    bench_tau(seeds)
    bench_files()
    if not a.quick:
        bench_ipa()


if __name__ == "__main__":
    main()
