"""Pose planning: an optimised 30-pose plan vs random plans of 30 and 100 poses (Collect bench).

On the virtual ``ur10e`` with its laser tracker, for each seed:

1. the engineer's knowledge: the tracker head and the SMR offset "measured with a tape" — the
   cell's values plus 20 mm / 2 mm / 3° of error (this benchmark is the only place that looks
   at the cell's truth, to play the tape measure; the planner never sees it);
2. a repeatability test (ISO 9283 style, 5 poses x 30 cycles: joint and tracker readings)
   gives the joint noise σ the encoders do not see, for the selection and the forecast
   (--no-rp-test: instrument noise only);
3. 5,000 feasible candidates (limits, capsule self-collision, floor, tracker line of sight)
   on the nominal model, then an optimised plan of 30 poses (greedy + DETMAX) and random
   plans of 30 and of 100 poses drawn from the same candidates;
4. a 200-pose hold-out validation plan at least 0.3 rad (joint space) from every fitting pose;
5. every plan measured on the virtual cell (``measure_poses``, unidirectional approach) and
   identified (``identify(model, ms, level, select=None)``: the unknowns the plan was designed
   for); validation RMS on the hold-out set; the
   forecast (made before measuring) against the achieved validation RMS, and — benchmark only —
   the calibrated model's true error (prediction minus the true SMR position) against the
   forecast's model-error part.

Two truths: rigid (``SimConfig().with_(compliance=False)``, level ``full``) and compliant (the
default robot, 10 kg payload, level ``full+compliance``).

A reference bound is printed too: the continuous (approximate-design) optimum of the mean
predicted variance over the candidates, found by the multiplicative algorithm, scaled to 30
poses — no 30-pose plan drawn from these candidates can have a lower forecast model error.

Run::

    .venv/bin/python benchmarks/bench_pose_planning.py [--seeds 0 1 ... 9] [--criterion D]
        [--truth rigid compliant]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from calibkit.steps.collect import poses
from calibkit.core.identification import identify
from calibkit.core.kinematics import load_model
from calibkit.sim import SimConfig, VirtualCell


def tape_measured_setup(cell: VirtualCell, rng: np.random.Generator,
                        position_err: float = 0.02, offset_err: float = 0.002,
                        normal_err_deg: float = 3.0) -> poses.TrackerSetup:
    """The tracker as an engineer knows it before measuring: truth + tape-measure error."""
    tr = cell.tracker
    n = tr.target2tool[:3, 2] + rng.normal(0, np.deg2rad(normal_err_deg) / np.sqrt(2), 3)
    return poses.TrackerSetup(position=tr.tracker2base[:3, 3] + rng.normal(0, position_err, 3),
                              target_offset=tr.target2tool[:3, 3] + rng.normal(0, offset_err, 3),
                              target_normal=n / np.linalg.norm(n),
                              mpe_const=15e-6, mpe_per_m=6e-6)


def repeatability_test(cell: VirtualCell, model, inst, rng, n_poses: int = 5,
                       cycles: int = 30) -> poses.RobotNoise:
    """ISO 9283-style repeatability test on the cell (5 poses x 30 cycles) → the robot's noise.

    Uses only what the cell exports: joint readings and tracker readings. The encoder
    resolution is the smallest step seen between readings of the same joint.
    """
    q5 = poses.candidate_poses(model, inst, n_poses, rng).q
    df = cell.measure_poses(np.tile(q5, (cycles, 1)))
    pts = df[["tracker_x", "tracker_y", "tracker_z"]].to_numpy().reshape(cycles, n_poses, 3)
    qr = df[list(model.joint_names)].to_numpy().reshape(cycles, n_poses, -1)
    std = df["tracker_std"].to_numpy().reshape(cycles, n_poses)
    steps = np.abs(np.diff(np.sort(qr, axis=0), axis=0))
    res = float(steps[steps > 1e-9].min()) if np.any(steps > 1e-9) else 0.0
    js = poses.joint_repeatability_std(model, qr.transpose(1, 0, 2), pts.transpose(1, 0, 2),
                                       std.T, inst.target_offset[0], encoder_resolution=res)
    return poses.RobotNoise(joint_std=js)


def true_points(cell: VirtualCell, ms) -> np.ndarray:
    """True SMR positions of a measured set in the tracker frame (benchmark only), (N, 3) m."""
    t2b = cell.last_truth["target2base"][ms.pose_ids]
    b2t = np.linalg.inv(cell.tracker.tracker2base)
    return t2b[:, :3, 3] @ b2t[:3, :3].T + b2t[:3, 3]


def continuous_bound(design: poses.IdentificationDesign, q_cand, q_ws, n_poses: int,
                     iters: int = 2000) -> float:
    """Lower bound of the forecast model-error RMS (mm) of any n-pose plan from q_cand."""
    G = design.scaled(q_cand)
    Mi = np.einsum("cru,crv->cuv", G, G)
    W = design.workspace_weight(q_ws)
    w = np.full(len(G), 1.0 / len(G))
    for _ in range(iters):  # multiplicative algorithm for linear (L-) optimality
        Minv = np.linalg.inv(np.einsum("c,cuv->uv", w, Mi))
        g = np.einsum("cuv,uv->c", Mi, Minv @ W @ Minv)
        w *= np.sqrt(g / np.trace(W @ Minv))
        w /= w.sum()
    Minv = np.linalg.inv(np.einsum("c,cuv->uv", w, Mi))
    return float(np.sqrt(np.trace(W @ Minv) / n_poses) * 1e3)


def run_seed(seed: int, truth: str, criterion: str, n_opt: int, n_val: int,
             payload: float, rp_test: bool = True, rp_poses: int = 5) -> dict:
    model = load_model("ur10e")
    rigid = truth == "rigid"
    cfg = SimConfig().with_(compliance=False) if rigid else SimConfig()
    level = "full" if rigid else "full+compliance"
    pl = 0.0 if rigid else payload
    com = (0.0, 0.0, 0.05)
    cell = VirtualCell(model, seed=seed, config=cfg, payload_kg=pl, payload_com=com)
    cell.warm_up()
    rng = np.random.default_rng(1000 + seed)
    inst = tape_measured_setup(cell, rng)
    noise = poses.RobotNoise()
    if rp_test:
        noise = repeatability_test(cell, model, inst, rng, n_poses=rp_poses)
    t0 = time.perf_counter()
    plan = poses.plan_poses(model, inst, level, n_opt, criterion=criterion, rng=rng,
                            n_candidates=5000, payload_kg=pl, payload_com=com, robot_noise=noise)
    t_plan = time.perf_counter() - t0
    cand = plan.candidates.q
    rand = {n: cand[rng.choice(len(cand), n, replace=False)] for n in (n_opt, 100)}
    fit_all = np.vstack([plan.q, *rand.values()])
    q_val = poses.holdout_poses(model, inst, fit_all, n_val, rng, min_distance=0.3,
                                collision=plan.collision)
    val = cell.measurement_set(cell.measure_poses(q_val))
    p_val_true = true_points(cell, val)
    out = {"plan_s": t_plan, "rp_urad": float(noise.joint_std) * 1e6,
           "select_s": plan.selection.seconds,
           "cand_s": plan.candidates.seconds,
           "bound_mm": continuous_bound(plan.design, cand, val.q, n_opt),
           "min_dist": float(poses.min_joint_distance(q_val, fit_all).min())}
    plans = {f"optimised {n_opt}": plan.q, f"random {n_opt}": rand[n_opt], "random 100": rand[100]}
    for name, q in plans.items():
        df = cell.measure_poses(q)
        ms = cell.measurement_set(df)
        # every planned unknown (select=None): the design and its forecast are for that fit
        res = identify(model, ms, level, payload_kg=pl, payload_com=com, select=None)
        fc = poses.forecast(plan.design, ms.q, val.q)
        ev = res.evaluate(val)
        err_true = res.predict_points(val.q)[:, 0] - p_val_true
        out[name] = {"val_rms": ev["rms_mm"], "val_p95": ev["p95_mm"],
                     "fc_val_rms": fc.validation_rms_mm, "fc_val_p95": fc.validation_p95_mm,
                     "fc_model_rms": fc.rms_mm,
                     "fc_true_rms": float(np.hypot(fc.rms_mm, fc.robot_noise_rms_mm)),
                     "true_model_rms": float(np.sqrt(np.mean(np.sum(err_true ** 2, 1))) * 1e3),
                     "visible": int(df["visible"].sum()), "n": len(q),
                     "same_unknowns": sorted(res.estimated) == sorted(plan.estimated)}
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--criterion", default="D", choices=["D", "A", "I"])
    ap.add_argument("--truth", nargs="+", default=["rigid", "compliant"],
                    choices=["rigid", "compliant"])
    ap.add_argument("--poses", type=int, default=30)
    ap.add_argument("--val", type=int, default=200)
    ap.add_argument("--payload", type=float, default=10.0)
    ap.add_argument("--rp-poses", type=int, default=5,
                    help="poses of the repeatability test (30 cycles each)")
    ap.add_argument("--no-rp-test", action="store_true",
                    help="plan without the repeatability test (instrument noise only)")
    args = ap.parse_args(argv)
    n = args.poses
    names = [f"optimised {n}", f"random {n}", "random 100"]
    for truth in args.truth:
        level = "full" if truth == "rigid" else "full+compliance"
        rows = []
        print(f"\n== ur10e, {truth} truth, level {level}, criterion {args.criterion}, "
              f"{len(args.seeds)} seeds, {args.val} hold-out poses ==")
        print(f"{'seed':>4}" + "".join(f"{nm + ' val':>17}" for nm in names)
              + f"{'opt/r100':>9}{'fc/ach':>8}{'σq µrad':>8}{'visible':>9}{'plan s':>8}")
        for seed in args.seeds:
            r = run_seed(seed, truth, args.criterion, n, args.val, args.payload,
                         not args.no_rp_test, args.rp_poses)
            rows.append(r)
            o = r[names[0]]
            print(f"{seed:>4}" + "".join(f"{r[nm]['val_rms']:>17.4f}" for nm in names)
                  + f"{o['val_rms'] / r['random 100']['val_rms']:>9.3f}"
                  + f"{o['fc_val_rms'] / o['val_rms']:>8.3f}{r['rp_urad']:>7.1f}"
                  + f"{sum(r[nm]['visible'] for nm in names):>5d}/"
                  f"{sum(r[nm]['n'] for nm in names):<3d}{r['plan_s']:>8.2f}", flush=True)

        def med(key, nm):
            return float(np.median([r[nm][key] for r in rows]))

        print("\nmedians (mm)            " + "".join(f"{nm:>14}" for nm in names))
        for key, label in (("val_rms", "validation RMS"), ("val_p95", "validation p95"),
                           ("fc_val_rms", "forecast val. RMS"), ("fc_val_p95", "forecast val. p95"),
                           ("fc_model_rms", "forecast model err"),
                           ("fc_true_rms", "forecast err vs truth"),
                           ("true_model_rms", "true err*")):
            print(f"  {label:<22}" + "".join(f"{med(key, nm):>14.4f}" for nm in names))
        ratio_r100 = med("val_rms", names[0]) / med("val_rms", "random 100")
        ratio_r30 = med("val_rms", names[0]) / med("val_rms", names[1])
        fc_err = [abs(r[nm]["fc_val_rms"] / r[nm]["val_rms"] - 1) for r in rows for nm in names]
        # the best any 30-pose plan could forecast vs random 100: the bound's model error on
        # top of random 100's validation noise (its forecast without the model error)
        r100 = [r["random 100"] for r in rows]
        best_ratio = [np.sqrt(x["fc_val_rms"] ** 2 - x["fc_model_rms"] ** 2 + r["bound_mm"] ** 2)
                      / x["fc_val_rms"] for x, r in zip(r100, rows)]
        fc_ratio = [r[names[0]]["fc_val_rms"] / r["random 100"]["fc_val_rms"] for r in rows]
        fc_model = [r[nm]["true_model_rms"] / r[nm]["fc_true_rms"] for r in rows for nm in names]
        print(f"  * benchmark only: calibrated model minus the true SMR position at the hold-out "
              f"poses (model error + the robot's own noise there, forecast: 'err vs truth')\n"
              f"  optimised {n} / random 100 validation RMS: {ratio_r100:.3f}  (goal <= 1.05)\n"
              f"  optimised {n} / random {n}  validation RMS: {ratio_r30:.3f}\n"
              f"  forecast ratio optimised {n} / random 100: {np.median(fc_ratio):.3f}; best "
              f"possible for any {n}-pose plan of these candidates (bound): "
              f"{np.median(best_ratio):.3f}\n"
              f"  forecast vs achieved validation RMS: median |error| "
              f"{np.median(fc_err) * 100:.1f} %, worst {np.max(fc_err) * 100:.1f} % "
              f"(goal <= 20 %)\n"
              f"  true / forecast error vs truth: median {np.median(fc_model):.2f}, "
              f"range {np.min(fc_model):.2f}-{np.max(fc_model):.2f}\n"
              f"  continuous-design bound of the model error at {n} poses: "
              f"{np.median([r['bound_mm'] for r in rows]):.4f} mm (optimised plan's forecast "
              f"{med('fc_model_rms', names[0]):.4f} mm)\n"
              f"  identify estimated the planned unknowns: "
              f"{all(r[names[0]]['same_unknowns'] for r in rows)}; hold-out min joint distance "
              f"{min(r['min_dist'] for r in rows):.3f} rad\n"
              f"  planning time 5,000 candidates -> {n} poses: selection median "
              f"{np.median([r['select_s'] for r in rows]):.2f} s, candidate generation median "
              f"{np.median([r['cand_s'] for r in rows]):.2f} s, whole plan_poses median "
              f"{np.median([r['plan_s'] for r in rows]):.2f} s")


if __name__ == "__main__":
    main()
