"""TCP and frames on the virtual cell: accuracy against known truth, with baselines in the run.

1. **N-point TCP, nominal vs calibrated model** — jog error σ = 0.1 mm per touch, 6 touches
   ≥ 45° apart, on the virtual UR10e (seed 7, warmed up). The true tip touches the point
   (pinocchio truth, the virtual operator's IK); the fit uses the controller's model: the nominal
   one (baseline) or the one identified (``full+compliance``) from 60 tracker poses. Scored
   against the true TCP *as that model sees it* (``TouchOperator.effective_truth``: the true tip
   placed on the point at 12 other orientations, no jog error). Goal: ≤ 0.15 mm. Also printed:
   the predicted 1σ, how far the model's tips spread with the true TCP (what no TCP can fix),
   the rotate-about-TCP sweep and the distance to the TCP on the *physical* flange (a constant
   that no touch can see and the controller does not need).
2. **Error vs number of touches and vs orientation spread** (calibrated model), ratios to the
   4-touch / 45° baseline.
3. **Frames** — tracker2world from 7 reference nests vs the truth, against the tracker's own
   accuracy; the 3-point work-object frame's error vs the touch noise, against its predicted σ.

Run::

    .venv/bin/python benchmarks/bench_tcp.py [--reps 20] [--seed 7]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core import frames as F
from calibkit.core import se3
from calibkit.steps import tcp_frames as T
from calibkit.core.identification import identify
from calibkit.core.kinematics import load_model
from calibkit.sim import VirtualCell
from calibkit.sim.touch import TouchOperator, VirtualFixture, VirtualWorld

TOOL = se3.matrix_from_xyz_rpy([0.012, -0.008, 0.185], np.radians([0.0, 20.0, 0.0]))
POINT = np.array([-0.70, -0.25, 0.30])


def setup(seed: int):
    model = load_model("ur10e")
    vc = VirtualCell(model, seed=seed)
    vc.warm_up()
    ms = vc.measurement_set(vc.measure_poses(vc.random_reachable_poses(60)))
    cal = identify(model, ms, "full+compliance")
    models = {"nominal": T.ControllerModel(model),
              "calibrated": T.ControllerModel(cal.model, "calibrated (full+compliance)",
                                              cal.compliance, model)}
    return vc, models


def tcp_runs(vc, cm, reps, n_touches=6, tilt=45.0, jog=0.1e-3, seed=0, sweep=True):
    truth_op = TouchOperator(vc, TOOL, cm, jog_sigma=0.0)
    truth = truth_op.effective_truth(POINT, T.touch_orientations(
        12, tilt_deg=35, spin_deg=140, rng=np.random.default_rng(999)))
    t_eff = truth["tcp2flange"][:3, 3]
    out = {"err": [], "std": [], "phys": [], "sweep": [], "gain": [], "min_angle": []}
    for r in range(reps):
        op = TouchOperator(vc, TOOL, cm, jog_sigma=jog, rng=np.random.default_rng([seed, r]))
        R = T.touch_orientations(n_touches, tilt_deg=tilt, rng=np.random.default_rng([seed, r, 1]))
        q = op.touches(POINT, R)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", T.TcpWarning)
            fit = T.tcp_from_joints(cm, q, touch_sigma=jog)
        out["err"].append(np.linalg.norm(fit.xyz - t_eff) * 1e3)
        out["std"].append(fit.tcp_std_mm)
        out["phys"].append(np.linalg.norm(fit.xyz - TOOL[:3, 3]) * 1e3)
        out["gain"].append(fit.noise_gain)
        out["min_angle"].append(fit.min_angle_deg)
        if sweep and r < 5:
            qs, _ = T.rotate_about_tcp_poses(cm, q[0], fit.tcp2flange, 20.0)
            out["sweep"].append(T.tip_sweep(op.measure_tip(qs))["sweep_mm"])
    res = {k: np.array(v) for k, v in out.items()}
    res["spread"] = truth["spread_mm"]
    return res


def part1(vc, models, reps):
    print("\n1. N-point TCP, jog sigma 0.1 mm, 6 touches >= 45 deg apart "
          f"({reps} touch sets per model); errors in mm")
    print(f"{'model':<11} {'err mean':>9} {'err rms':>8} {'err max':>8} {'pred 1s':>8} "
          f"{'spread':>7} {'sweep':>6} {'vs phys.':>9}")
    rows = {}
    for name, cm in models.items():
        r = tcp_runs(vc, cm, reps)
        rows[name] = r
        print(f"{name:<11} {r['err'].mean():9.3f} {np.sqrt(np.mean(r['err'] ** 2)):8.3f} "
              f"{r['err'].max():8.3f} {r['std'].mean():8.3f} {r['spread']:7.3f} "
              f"{r['sweep'].mean():6.3f} {r['phys'].mean():9.3f}")
    n, c = rows["nominal"], rows["calibrated"]
    print(f"ratio calibrated/nominal: error rms "
          f"{np.sqrt(np.mean(c['err'] ** 2) / np.mean(n['err'] ** 2)):.2f}, predicted 1s "
          f"{c['std'].mean() / n['std'].mean():.2f}, model tip spread "
          f"{c['spread'] / n['spread']:.3f}, sweep {c['sweep'].mean() / n['sweep'].mean():.2f}")
    ok = np.sqrt(np.mean(c["err"] ** 2)) <= 0.15
    print(f"goal (calibrated, RMS error <= 0.15 mm): {'met' if ok else 'NOT met'}")


def part2(vc, cm, reps):
    print(f"\n2. Error vs number of touches (tilt 45 deg) and vs tilt (6 touches), calibrated "
          f"model, jog sigma 0.1 mm, {reps} sets each; mm")
    head = f"{'err rms':>8} {'pred 1s':>8} {'gain':>6} {'min angle':>10} {'ratio':>6}"
    print(f"{'touches':>8} {head}")
    base = None
    for n in (4, 5, 6, 8, 10):
        r = tcp_runs(vc, cm, reps, n_touches=n, seed=n, sweep=False)
        e = np.sqrt(np.mean(r["err"] ** 2))
        base = base or e
        print(f"{n:>8} {e:8.3f} {r['std'].mean():8.3f} {r['gain'].mean():6.2f} "
              f"{r['min_angle'].mean():10.1f} {e / base:6.2f}")
    print(f"{'tilt deg':>8} {head}")
    ref = None
    rows = []
    for tilt in (10.0, 20.0, 30.0, 45.0, 60.0):
        try:
            r = tcp_runs(vc, cm, reps, tilt=tilt, seed=int(tilt), sweep=False)
        except Exception as e:  # a refused set is a result too
            print(f"{tilt:>8.0f} refused: {str(e)[:70]}")
            continue
        rows.append((tilt, np.sqrt(np.mean(r["err"] ** 2)), r))
        if tilt == 45.0:
            ref = rows[-1][1]
    for tilt, e, r in rows:
        print(f"{tilt:>8.0f} {e:8.3f} {r['std'].mean():8.3f} {r['gain'].mean():6.2f} "
              f"{r['min_angle'].mean():10.1f} {e / ref:6.2f}")


def part3(vc, cm, reps):
    print("\n3a. tracker2world from 7 reference nests (CAD, 20 um manufacturing error) vs truth")
    errs, nest_err, stds = [], [], []
    for r in range(reps):
        world = VirtualWorld.default(np.random.default_rng([7, r]))
        est = F.register_points(world.measure_nests(vc.tracker), world.nests_world,
                                "tracker2world",
                                sigma=float(np.hypot(vc.tracker.sigma(3.0), world.nest_sigma)))
        truth = world.base2world @ vc.tracker.tracker2base
        errs.append(np.linalg.norm(est.T[:3, 3] - truth[:3, 3]) * 1e3)
        p = world.nests_world @ se3.inverse(est.T)[:3, :3].T + se3.inverse(est.T)[:3, 3]
        pt = world.nests_world @ se3.inverse(truth)[:3, :3].T + se3.inverse(truth)[:3, 3]
        nest_err.append(np.sqrt(np.mean(np.sum((p - pt) ** 2, 1))) * 1e3)
        stds.append(est.std_mm)
    trk = float(np.sqrt(3) * vc.tracker.sigma(3.0) * 1e3)
    print(f"  tracker's own accuracy at 3 m (1s radial): {trk:.4f} mm;  frame mapping error at "
          f"the nests (RMS) {np.mean(nest_err):.4f} mm (ratio {np.mean(nest_err) / trk:.2f}); "
          f"origin error {np.mean(errs):.4f} mm vs predicted 1s {np.mean(stds):.4f} mm (ratio "
          f"{np.sqrt(np.mean(np.square(errs))) / np.mean(stds):.2f})")
    print("\n3b. 3-point work-object frame vs touch noise (calibrated model, marks 250 x 180 mm); "
          "error vs the same frame taught with no jog error")
    fx = VirtualFixture(se3.trans([-0.85, -0.35, 0.12]) @ se3.rot_z(np.radians(15)))
    op0 = TouchOperator(vc, TOOL, cm, jog_sigma=0.0)
    X = TOOL  # taught frames are compared with each other: the TCP used cancels
    ref = op0.teach_wobj(fx, tcp2flange_fit=X, point_sigma=1e-6)
    print(f"{'jog um':>7} {'origin err':>11} {'pred 1s':>8} {'ratio':>6} {'rot err deg':>12} "
          f"{'pred 1s':>8} {'ratio':>6}")
    for jog in (0.02e-3, 0.05e-3, 0.1e-3, 0.2e-3):
        pe, re, ps, rs = [], [], [], []
        for r in range(reps):
            op = TouchOperator(vc, TOOL, cm, jog_sigma=jog, rng=np.random.default_rng([3, r]))
            w = op.teach_wobj(fx, tcp2flange_fit=X, point_sigma=jog)
            pe.append(np.linalg.norm(w.T[:3, 3] - ref.T[:3, 3]) * 1e3)
            re.append(np.degrees(np.linalg.norm(Rotation.from_matrix(
                ref.T[:3, :3].T @ w.T[:3, :3]).as_rotvec())))
            ps.append(w.std_mm)
            rs.append(w.std_deg)
        pe, re = np.sqrt(np.mean(np.square(pe))), np.sqrt(np.mean(np.square(re)))
        print(f"{jog * 1e6:7.0f} {pe:11.4f} {np.mean(ps):8.4f} {pe / np.mean(ps):6.2f} "
              f"{re:12.5f} {np.mean(rs):8.5f} {re / np.mean(rs):6.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    t0 = time.perf_counter()
    vc, models = setup(args.seed)
    part1(vc, models, args.reps)
    part2(vc, models["calibrated"], args.reps)
    part3(vc, models["calibrated"], args.reps)
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
