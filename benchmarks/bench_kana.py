"""Kana et al. 2022 ("Fast Kinematic Re-Calibration for Industrial Robot Arms", Sensors 22,
2295) reproduced on the virtual Kinova Gen3, against the full LM identification.

The oracle
    The "factory-calibrated controller" is the virtual cell's true robot
    (:class:`calibkit.sim.TrueRobot`, pinocchio on perturbed joint placements): for a commanded
    joint vector it reports the true 6-D tool pose (:func:`calibkit.core.oracle.virtual_oracle`). No
    tracker, no noise: the controller's internal model is deterministic.

The true robot (``SimConfig.error_free()`` plus three geometric errors, documented here)
    * encoder-zero errors, σ = 0.7° per joint (``--zero-sigma-deg``);
    * joint-placement translation errors, σ = 1.5 mm per axis on each of the 7 joint placements
      and the tool frame (``--link-sigma-mm``);
    * joint-placement rotation errors, σ = 2.5 mrad per axis per placement
      (``--rot-sigma-mrad``).
    The first two are what Kana's model can represent (angular and link offsets); the rotations
    about axes other than the joint axes are not (the paper's model has no twist errors), so they
    are what is left "after", like the real arm's 1.47 mm. These σ were chosen (over 20 true
    robots) so that the median test-set errors resemble the paper's: ~10 mm before, ratios
    ~0.6 after the angular offsets and ~0.1 after both. Individual robots vary a lot (the
    summary prints the spread). No compliance, backlash, thermal growth or quantisation.

Training data (paper's Fig. 2)
    Model 1: each joint swept alone from the zero (candle) configuration — odd joints over
    ±π (clipped to the limits), even joints over ±π/2 — ``--samples`` samples per sweep.
    Model 2: model 1 plus 58 goal positions drawn uniformly in the work volume.

Work volume and test set
    A box in front of the robot, x ∈ [0.35, 0.60] m, y ∈ [−0.25, 0.25] m, z ∈ [0.10, 0.40] m
    (base frame), tool pointing straight down (tool z = −base z, tool x = −base x). Goal and test
    joint vectors come from inverse kinematics on the NOMINAL model for target positions with
    that fixed orientation (what a programmer's targets give). The test set is a 5 × 2 × 2
    raster of 20 points (y in 5 steps, x and z at 2 levels each, 2.5 cm inside the box).

Errors are tool-position errors |p_oracle − p_model| at the test joint vectors (mm).

Full identification (baseline in the same run)
    ``calibkit.core.identification.identify(nominal, ms, level="full")`` on the same training poses, with
    a MeasurementSet whose instrument frame is the base frame and whose points are the oracle
    tool origin plus three points 0.1 m along the tool's x, y, z axes (they carry the
    orientation). Its test figures use ``IdentificationResult.evaluate`` on the same 20 poses
    (point 1 = tool origin).

Run::

    .venv/bin/python benchmarks/bench_kana.py [--seed 0] [--seeds 20] [--samples 7]
        [--zero-sigma-deg 0.7] [--link-sigma-mm 1.5] [--rot-sigma-mrad 2.5] [--iterations 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import least_squares

from calibkit.core import se3
from calibkit.core.identification import identify
from calibkit.core.kinematics import load_model
from calibkit.core.measurements import MeasurementSet
from calibkit.core.oracle import identify_from_oracle, virtual_oracle
from calibkit.sim import SimConfig, TrueRobot

PAPER = {"before": (13.52, 11.44, 1.21), "angular": (8.52, 7.08, 0.80),
         "angular+linear": (2.87, 1.47, 0.66)}  # max, mean, std (mm), Kana et al. 2022
BOX = np.array([[0.35, 0.60], [-0.25, 0.25], [0.10, 0.40]])  # m, base frame
R_DOWN = np.diag([-1.0, 1.0, -1.0])  # tool z down, tool x = -base x
IK_SEED_DEG = (0.0, 35.0, 0.0, 97.0, 0.0, 47.0, 0.0)  # tool down at (0.48, -0.01, 0.25) m
N_GOALS = 58
TOOL_POINTS = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]])  # m, in tool


# ---------------------------------------------------------------------- poses
def joint_sweeps(model, samples: int) -> np.ndarray:
    """Fig. 2 of the paper: each joint alone from zero, odd joints over ±π, even over ±π/2.

    Returns (n_joints · samples, n_joints) joint vectors, rad.
    """
    out = []
    for i in range(model.n_joints):
        amp = np.pi if i % 2 == 0 else np.pi / 2  # joint_1, 3, 5, 7 are "odd"
        lo, hi = max(-amp, model.lower[i]), min(amp, model.upper[i])
        for v in np.linspace(lo, hi, samples):
            q = np.zeros(model.n_joints)
            q[i] = v
            out.append(q)
    return np.array(out)


def ik_nominal(model, p: np.ndarray, R: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Joint vector putting the nominal tool at position p (m) with orientation R.

    Bounded least squares on the pose error, first regularised towards ``seed`` (picks one
    branch of the 7-DoF arm's self-motion), then polished on the pose error alone.
    """
    lo, hi = model.lower + 0.05, model.upper - 0.05

    def f(q, w):
        T = model.fk(q)[0]
        return np.r_[T[:3, 3] - p, 0.2 * se3.rotvec_from_matrix(T[:3, :3] @ R.T), w * (q - seed)]

    x = least_squares(f, seed, bounds=(lo, hi), args=(1e-2,)).x
    x = least_squares(f, x, bounds=(lo, hi), args=(0.0,), xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    err = np.linalg.norm(f(x, 0.0))
    if err > 1e-6:
        raise RuntimeError(f"IK did not reach {p} (residual {err:.2e})")
    return x


def test_raster() -> np.ndarray:
    """20 target positions: y in 5 steps × x, z at 2 levels, 2.5 cm inside the box, (20, 3) m."""
    inset = BOX + [[0.025, -0.025]]
    xs, zs = inset[0], inset[2]
    ys = np.linspace(*inset[1], 5)
    return np.array([[x, y, z] for x in xs for z in zs for y in ys])


def goal_positions(rng: np.random.Generator, n: int = N_GOALS) -> np.ndarray:
    return rng.uniform(BOX[:, 0], BOX[:, 1], (n, 3))


def ik_all(model, targets: np.ndarray) -> np.ndarray:
    seed = np.deg2rad(IK_SEED_DEG)
    return np.array([ik_nominal(model, p, R_DOWN, seed) for p in targets])


# ---------------------------------------------------------------------- one experiment
def oracle_measurements(model, q, T) -> MeasurementSet:
    """Oracle poses as a MeasurementSet: 4 tool points in an instrument frame = base frame."""
    pts = np.einsum("nij,kj->nki", T[:, :3, :3], TOOL_POINTS) + T[:, None, :3, 3]
    return MeasurementSet(list(model.joint_names), q, pts, source="virtual oracle")


def run(model, seed: int, args, q_test, q_goals) -> dict:
    cfg = SimConfig.error_free().with_(zero_offset_sigma=np.deg2rad(args.zero_sigma_deg),
                                       placement_translation_sigma=args.link_sigma_mm * 1e-3,
                                       placement_rotation_sigma=args.rot_sigma_mrad * 1e-3)
    robot = TrueRobot(model, np.random.default_rng(seed), cfg)
    q_sweep = joint_sweeps(model, args.samples)
    T_test = virtual_oracle(robot, q_test)
    out = {"seed": seed}
    for name, q_train in (("model 1", q_sweep), ("model 2", np.vstack([q_sweep, q_goals]))):
        T_train = virtual_oracle(robot, q_train)
        t0 = time.perf_counter()
        cal = identify_from_oracle(model, q_train, T_train, iterations=args.iterations)
        t_kana = time.perf_counter() - t0
        rows = {w: cal.evaluate(q_test, T_test, which=w)
                for w in ("nominal", "angular", "calibrated")}
        t0 = time.perf_counter()
        lm = identify(model, oracle_measurements(model, q_train, T_train), level="full")
        t_lm = time.perf_counter() - t0
        rows["lm"] = lm.evaluate(oracle_measurements(model, q_test, T_test))
        out[name] = {"rows": rows, "n_train": len(q_train), "t_kana": t_kana, "t_lm": t_lm,
                     "offset_err": float(np.abs(cal.angular_offsets - robot.zero_offsets).max()),
                     "link_rank": cal.link_rank, "n_link": len(cal.link_names),
                     "lm_params": len(lm.estimated), "lm_removed": len(lm.removed)}
    return out


# ---------------------------------------------------------------------- printing
def _cell(s):
    return f"{s['max_mm']:6.2f}  {s['mean_mm']:6.2f} ± {s['std_mm']:4.2f}"


def print_table(title, res):
    r = res["rows"]
    before = r["nominal"]["mean_mm"]
    pb = PAPER["before"][1]
    print(f"\n{title}: {res['n_train']} training poses, 20 test poses (position error, mm)")
    print(f"{'':22s} {'virtual Gen3':>24s} {'ratio':>6s}   {'Kana et al. 2022':>24s} {'ratio':>6s}")
    print(f"{'':22s} {'max    mean ± std':>24s} {'':6s}   {'max    mean ± std':>24s}")
    labels = (("nominal", "before"), ("angular", "angular offsets only"),
              ("calibrated", "angular + linear"))
    for key, label in labels:
        pmax, pmean, pstd = PAPER["before" if key == "nominal" else
                                  ("angular" if key == "angular" else "angular+linear")]
        print(f"{label:22s} {_cell(r[key]):>24s} {r[key]['mean_mm'] / before:6.3f}   "
              f"{pmax:6.2f}  {pmean:6.2f} ± {pstd:4.2f} {pmean / pb:6.3f}")
    print(f"{'full LM identify':22s} {_cell(r['lm']):>24s} {r['lm']['mean_mm'] / before:6.3f}   "
          f"{'—':>24s}")
    print(f"  Kana: {res['t_kana'] * 1e3:.0f} ms, link-offset rank {res['link_rank']}/"
          f"{res['n_link']}, max |angular offset − true zero offset| "
          f"{np.rad2deg(res['offset_err']) * 3600:.0f}″ (placement rotations about the joint "
          f"axes alias into it); "
          f"full LM: test mean {r['lm']['mean_mm'] * 1e3:.2g} µm, {res['t_lm'] * 1e3:.0f} ms, "
          f"{res['lm_params']} unknowns "
          f"({res['lm_removed']} unobservable removed); time ratio LM/Kana "
          f"{res['t_lm'] / max(res['t_kana'], 1e-9):.0f}×")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0, help="true-robot seed of the main table")
    ap.add_argument("--seeds", type=int, default=20, help="true robots in the summary")
    ap.add_argument("--samples", type=int, default=7, help="samples per joint sweep")
    ap.add_argument("--zero-sigma-deg", type=float, default=0.7)
    ap.add_argument("--link-sigma-mm", type=float, default=1.5)
    ap.add_argument("--rot-sigma-mrad", type=float, default=2.5)
    ap.add_argument("--iterations", type=int, default=1, help="passes of the two regressions")
    args = ap.parse_args(argv)

    model = load_model("kinova_gen3")
    q_test = ik_all(model, test_raster())
    q_goals = ik_all(model, goal_positions(np.random.default_rng(2022)))
    print("Kana et al. 2022 on the virtual Kinova Gen3 (oracle = true robot's 6-D pose)")
    print(f"true robot: zero offsets σ {args.zero_sigma_deg}°, placement translations σ "
          f"{args.link_sigma_mm} mm, placement rotations σ {args.rot_sigma_mrad} mrad; "
          f"{args.samples} samples per sweep; iterations {args.iterations}")
    main_run = run(model, args.seed, args, q_test, q_goals)
    for name, what in (("model 1", "sweeps"), ("model 2", "sweeps + 58 goals")):
        print_table(f"seed {args.seed}, {name} ({what})", main_run[name])

    if args.seeds > 1:
        runs = [main_run] + [run(model, s, args, q_test, q_goals)
                             for s in range(args.seed + 1, args.seed + args.seeds)]
        print(f"\nOver {len(runs)} true robots (seeds {args.seed}..{args.seed + len(runs) - 1}): "
              "test-set mean error, mm — median [min, max] — and median ratio to before")
        print(f"{'':22s} {'model 1':>28s} {'model 2':>28s}   paper ratio")
        for key, label, pk in (("nominal", "before", "before"),
                               ("angular", "angular offsets only", "angular"),
                               ("calibrated", "angular + linear", "angular+linear"),
                               ("lm", "full LM identify", None)):
            cells = []
            for name in ("model 1", "model 2"):
                v = np.array([r[name]["rows"][key]["mean_mm"] for r in runs])
                b = np.array([r[name]["rows"]["nominal"]["mean_mm"] for r in runs])
                cells.append(f"{np.median(v):6.2f} [{v.min():5.2f}, {v.max():5.2f}] "
                             f"{np.median(v / b):5.3f}")
            paper = f"{PAPER[pk][1] / PAPER['before'][1]:.3f}" if pk else "—"
            print(f"{label:22s} {cells[0]:>28s} {cells[1]:>28s}   {paper}")


if __name__ == "__main__":
    main()
