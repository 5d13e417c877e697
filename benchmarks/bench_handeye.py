"""Hand-eye benchmark: OpenCV's closed forms vs calibkit's refinement, against the truth.

Part 1 — rendered virtual cell. For each seed a UR10e (error-free kinematics, so that the robot
pose noise is exactly the one stated) carries a camera on its flange (or holds a board in front
of a fixed camera); ``plan_views`` picks the poses, the virtual camera renders every image
(supersampling, blur, shot and read noise), OpenCV detects the ChArUco corners, calibrates the
intrinsics and solves the board poses, and the robot poses handed to the solvers carry Gaussian
noise (default 0.1 mm and 0.01° per axis). Every method is compared with the true X; the figure
of merit is the median error over the seeds, and the ratio of calibkit's to the best OpenCV
method's. Side by side in the same run: the refinement before (the finite-difference solver,
same start) and after (the bundle adjustment), the pose-only refinement (board poses, no
corners), an oracle with the camera's true intrinsics, the "robot-noise floor" (the best closed
form fed the *true* board poses) and the maximum-likelihood floor (the bundle adjustment on the
true board poses), seconds per refinement, and the 4-fold hold-out ratios. The same sessions
are also solved with a 10x more accurate robot. Then: seconds per refinement for 25 and 100
views (before / after); the systematic robot error (a UR10e with kinematic errors through the
nominal model: white vs kinematic robot errors); the recorded sample session (images and
pose-only, truth of seed 7); degenerate sets (rotation about one axis only, pure translations)
must be detected every time. Real data: the FIGAROH UR10e flange camera (23 poses, direction
of the board pose unknown, joint readings) and the IPA UR10 tracker/T-Mac pairs (the same
AX = YB geometry, no joints): the conventions found, the loop consistency per method, and the
4-fold hold-out loop error of every method on the same folds.

Run::

    .venv/bin/python benchmarks/bench_handeye.py                # 20 seeds, 15 views, 1280x960
    .venv/bin/python benchmarks/bench_handeye.py --seeds 5 --size 640x480 --setup eye_to_hand
    .venv/bin/python benchmarks/bench_handeye.py --only timing  # or systematic, sample

Not a timed test; prints tables.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

import calibkit
from calibkit.steps import handeye as he
from calibkit.core import vision as vi
from calibkit.sim import SimConfig, VirtualCell
from calibkit.sim.camera import capture_session, default_intrinsics, make_rig

DATASETS = Path(__file__).resolve().parent.parent / "sample_data" / "public"


def _free_intrinsics(intr_result):
    import cv2

    return [n for n in he.INTRINSIC_NAMES
            if n != "k3" or not intr_result.flags & cv2.CALIB_FIX_K3]


def one_seed(seed: int, setup: str, n_views: int, size, noise_levels):
    """Render one session, then solve it with each robot noise level; errors against the truth.

    Rows per method: every OpenCV closed form, ``calibkit refined`` (the step: bundle
    adjustment), ``calibkit before (finite-difference)`` (the previous refinement from the same
    start), ``calibkit pose-only`` (the step on the board poses alone, no corners) and
    ``oracle: true intrinsics`` (the bundle adjustment with the camera's true intrinsics, fixed:
    what the estimator reaches when the intrinsics are not estimated from the same images).
    """
    model = calibkit.load_model("ur10e")
    cell = VirtualCell(model, seed=seed, config=SimConfig.error_free())
    rig = make_rig(cell, setup, intrinsics=default_intrinsics(*size), seed=seed)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 11]))
    plan = he.plan_views(model, n_views, rig.X_nominal, rig.target_nominal, rig.board,
                         rig.intrinsics_nominal, setup, rng=rng)
    session, truth = capture_session(cell, rig, plan["q"])
    dets = vi.detect_boards(session.images, rig.board)
    intr = vi.calibrate_intrinsics(dets, rig.board)
    free = _free_intrinsics(intr)
    rows, infos = [], []
    for label, robot_noise in noise_levels:
        st, sr = robot_noise
        rs = (max(st, 1e-7), max(sr, 1e-7))
        noise = np.hstack([rng.normal(0, sr, (n_views, 3)), rng.normal(0, st, (n_views, 3))])
        F = truth["flange2base"] @ he.data._exp(noise)
        t0 = time.perf_counter()
        res = he.calibrate_handeye(F, setup=setup, detections=dets, intrinsics=intr.intrinsics,
                                   board=rig.board, robot_sigma=rs, intrinsics_result=intr)
        dt = time.perf_counter() - t0
        idx = np.flatnonzero(res.used)
        Fu, Cu = F[idx], res.board_poses.target2cam[idx]
        views = [(dets[i].object_points, dets[i].image_points) for i in idx]
        start = next(m for m in res.methods if m.name == res.start)
        before = he.refine(Fu, start.X, start.Y, setup, views=views, intrinsics=intr.intrinsics,
                           target2cam=Cu, robot_sigma=rs, point=rig.board.center,
                           refine_intrinsics=free, solver="finite-difference")
        oracle = he.refine(Fu, start.X, start.Y, setup, views=views,
                           intrinsics=rig.camera.intrinsics, target2cam=Cu, robot_sigma=rs,
                           point=rig.board.center, refine_intrinsics=False)
        pose_only = he.calibrate_handeye(F, res.board_poses.target2cam, setup, board=rig.board,
                                         robot_sigma=rs, holdout_folds=0)
        # the robot-noise floor: the same robot poses with perfect board poses (no image noise)
        Ct = truth["target2cam"][idx]
        floor = he.closed_form(Fu, Ct, setup, point=rig.board.center)
        e = np.array([he.transform_error(m.X, rig.X_true) for m in floor if m.ok], float)
        ml = he.refine(Fu, start.X, start.Y, setup, target2cam=Ct, robot_sigma=rs,
                       sigma_cam=np.full(6, 1e-8), point=rig.board.center, iterations=1)
        e_ml = he.transform_error(ml.X, rig.X_true)
        extra = [("calibkit before (finite-difference)", before), ("calibkit pose-only",
                                                                     pose_only.refined),
                 ("oracle: true intrinsics", oracle)]
        for m in list(res.methods) + [he.MethodResult(n, "refined", r.X, r.Y, True, "", np.nan,
                                                      np.nan, np.nan, r.seconds)
                                      for n, r in extra]:
            rot, tr = he.transform_error(m.X, rig.X_true) if m.ok else (np.nan, np.nan)
            rows.append({"noise": label, "seed": seed, "method": m.name, "ok": m.ok,
                         "rot_deg": float(rot), "trans_mm": float(tr), "seconds": m.seconds})
        hr = res.holdout.ratios() if res.holdout is not None else (np.nan, np.nan)
        # what no estimator can remove from the hold-out loop error: the truth's own loop error
        # (each held-out view's robot and board pose noise)
        t_rot, t_pos = he.transform_error(_predict(Fu, rig.X_true, rig.target_true, setup), Cu,
                                          rig.board.center)
        ht = res.holdout.table
        h_floor = (np.median(t_pos) / ht.loc[res.holdout.best_position, "position_median_mm"],
                   np.median(t_rot) / ht.loc[res.holdout.best_rotation, "rotation_median_deg"])
        infos.append({"noise": label, "seed": seed, "intr_rms_px": intr.rms_px,
                      "n_used": int(res.used.sum()), "solve_s": dt,
                      "refine_s": res.refined.seconds, "before_s": before.seconds,
                      "std_rot_deg": float(np.linalg.norm(res.X_std[:3])),
                      "std_trans_mm": float(np.linalg.norm(res.X_std[3:])),
                      "cx_err_px": intr.intrinsics.cx - rig.camera.intrinsics.cx,
                      "cy_err_px": intr.intrinsics.cy - rig.camera.intrinsics.cy,
                      "start": res.start, "floor_rot_deg": float(e[:, 0].min()),
                      "floor_trans_mm": float(e[:, 1].min()),
                      "ml_floor_rot_deg": float(e_ml[0]), "ml_floor_trans_mm": float(e_ml[1]),
                      "holdout_ratio_position": hr[0], "holdout_ratio_rotation": hr[1],
                      "holdout_truth_position": h_floor[0], "holdout_truth_rotation": h_floor[1],
                      "robot_sigma_mm": res.refined.robot_sigma[0] * 1e3,
                      "robot_sigma_deg": float(np.degrees(res.refined.robot_sigma[1]))})
    return rows, infos


def timing(setup: str = "eye_in_hand", sizes=(25, 100), seed: int = 0) -> pd.DataFrame:
    """Seconds per refinement, before (finite-difference) and after (bundle adjustment), for
    sessions of ``sizes`` views: the board corners of the virtual rig projected (true
    intrinsics, 0.03 px noise) from poses around the planned ones, robot noise 0.1 mm / 0.01°."""
    model = calibkit.load_model("ur10e")
    cell = VirtualCell(model, seed=seed, config=SimConfig.error_free())
    rig = make_rig(cell, setup, intrinsics=default_intrinsics(1280, 960), seed=seed)
    rng = np.random.default_rng(seed)
    plan = he.plan_views(model, 15, rig.X_nominal, rig.target_nominal, rig.board,
                         rig.intrinsics_nominal, setup, rng=rng)
    F0 = model.fk(plan["q"])
    X = rig.X_true
    Y = rig.target_true
    K = rig.camera.intrinsics
    rows = []
    for n in sizes:
        F = F0[rng.integers(0, len(F0), n)] @ he.data._exp(
            np.hstack([rng.normal(0, 0.05, (n, 3)), rng.normal(0, 0.01, (n, 3))]))
        C = _predict(F, X, Y, setup)
        views = []
        for c in C:
            p = rig.board.corners @ c[:3, :3].T + c[:3, 3]
            uv = vi.project_points(p, K.camera_matrix, K.dist_coeffs)
            uv += rng.normal(0, 0.03, uv.shape)
            ok = (p[:, 2] > 0) & (uv[:, 0] > 0) & (uv[:, 0] < K.width) & (uv[:, 1] > 0) & (
                uv[:, 1] < K.height)
            views.append((rig.board.corners[ok], uv[ok]))
        Fn = F @ he.data._exp(np.hstack([rng.normal(0, np.radians(0.01), (n, 3)),
                                         rng.normal(0, 1e-4, (n, 3))]))
        X0 = X @ he.data._exp(rng.normal(0, 1e-3, 6))
        Y0 = Y @ he.data._exp(rng.normal(0, 1e-3, 6))
        for solver in ("finite-difference", "bundle"):
            best = np.inf
            for _ in range(1 if solver == "finite-difference" else 3):
                r = he.refine(Fn, X0, Y0, setup, views=views, intrinsics=K, target2cam=C,
                              point=rig.board.center, solver=solver,
                              refine_intrinsics=["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"])
                best = min(best, r.seconds)
            rot, tr = he.transform_error(r.X, X)
            rows.append({"views": n, "corners": sum(len(v[0]) for v in views), "solver": solver,
                         "seconds": best, "rot_err_deg": float(rot), "trans_err_mm": float(tr)})
    return pd.DataFrame(rows).set_index(["views", "solver"])


def systematic(seeds: int, n_views: int = 15, setup: str = "eye_in_hand") -> pd.DataFrame:
    """The robot's error as on a real cell: a virtual UR10e with kinematic errors (the default
    virtual cell), its joint readings turned into flange poses with the *nominal* model. The
    corners are projected from the true board poses (true intrinsics, 0.05 px noise), so the
    robot's error is the only one. Per seed: X against the truth and the 4-fold hold-out loop
    error, for the best closed form, the refinement with white robot errors and the refinement
    that estimates the kinematic errors with X and Y (:mod:`calibkit.steps.handeye.robot_errors`)."""
    from calibkit.steps.handeye.holdout import CALIBKIT, kfold_loop_error
    from calibkit.steps.handeye.robot_errors import kinematic_prior
    from calibkit.steps.handeye.solvers import _best_closed_form

    model = calibkit.load_model("ur10e")
    rows = []
    for seed in range(seeds):
        cell = VirtualCell(model, seed=100 + seed)
        rig = make_rig(cell, setup, intrinsics=default_intrinsics(1280, 960), seed=seed)
        rng = np.random.default_rng(seed)
        plan = he.plan_views(model, n_views, rig.X_nominal, rig.target_nominal, rig.board,
                             rig.intrinsics_nominal, setup, rng=rng)
        q, Ft = [], []
        for qc in plan["q"]:
            df = cell.measure_poses(qc[None])
            q.append(df[cell.joint_names].to_numpy(float)[0])
            Ft.append(cell.robot.true_tool2base(cell.robot.actual()))
        q, Ft = np.array(q), np.array(Ft).reshape(-1, 4, 4)
        C = _predict(Ft, rig.X_true, rig.target_true, setup)
        K = rig.camera.intrinsics
        views = []
        for c in C:
            p = rig.board.corners @ c[:3, :3].T + c[:3, 3]
            uv = vi.project_points(p, K.camera_matrix, K.dist_coeffs) + rng.normal(
                0, 0.05, (len(p), 2))
            views.append((rig.board.corners, uv))
        F = model.fk(q)
        Jk, sk, _ = kinematic_prior(model, q)
        cf = he.closed_form(F, C, setup, point=rig.board.center, views=views, intrinsics=K)
        best = _best_closed_form(cf)
        rs = he.robot_sigma_from_accuracy(None)
        kw = dict(views=views, intrinsics=K, target2cam=C, point=rig.board.center,
                  robot_sigma=rs, refine_intrinsics=False)
        white = he.refine(F, best.X, best.Y, setup, **kw)
        kin = he.refine(F, best.X, best.Y, setup, kin_jacobian=Jk, kin_sigma=sk, **kw)
        hw = kfold_loop_error(F, C, setup, 4, rig.board.center, views, K,
                              refine_kwargs={"robot_sigma": rs, "refine_intrinsics": False})
        hk = kfold_loop_error(F, C, setup, 4, rig.board.center, views, K,
                              refine_kwargs={"robot_sigma": rs, "refine_intrinsics": False},
                              kin_jacobian=Jk, kin_sigma=sk)
        ocv = [m for m in cf if m.ok]
        e_cf = np.array([he.transform_error(m.X, rig.X_true) for m in ocv])
        for name, r, h in (("best closed form (per metric)", None, hw),
                           ("calibkit, white robot errors", white, hw),
                           ("calibkit, kinematic errors", kin, hk)):
            if r is None:
                rot, tr = e_cf[:, 0].min(), e_cf[:, 1].min()
                hp = h.table.loc[h.best_position, "position_median_mm"]
                hr = h.table.loc[h.best_rotation, "rotation_median_deg"]
                sec = np.nan
            else:
                rot, tr = he.transform_error(r.X, rig.X_true)
                hp = h.table.loc[CALIBKIT, "position_median_mm"]
                hr = h.table.loc[CALIBKIT, "rotation_median_deg"]
                sec = r.seconds
            rows.append({"seed": seed, "method": name, "rot_deg": float(rot),
                         "trans_mm": float(tr), "holdout_mm": float(hp),
                         "holdout_deg": float(hr), "seconds": sec})
    df = pd.DataFrame(rows)
    med = df.groupby("method", sort=False)[["rot_deg", "trans_mm", "holdout_mm", "holdout_deg",
                                            "seconds"]].median()
    ref = med.loc["best closed form (per metric)"]
    for c, name in (("rot_deg", "rot_ratio"), ("trans_mm", "trans_ratio"),
                    ("holdout_mm", "holdout_trans_ratio"), ("holdout_deg", "holdout_rot_ratio")):
        med[name] = med[c] / ref[c]
    return med


def sample_session() -> pd.DataFrame:
    """The recorded sample session (``sample_data/07_handeye``: virtual UR10e of seed 7 with
    kinematic errors, 12 images, joint readings through the nominal model) solved from its
    images and as a pose-only split (the PnP board poses + the joint readings, no corners),
    with white or kinematic robot errors: X against the truth of seed 7 and the 4-fold
    hold-out ratios to the best closed form on the same folds."""
    import tempfile

    from calibkit.cell import Cell
    from calibkit.io.camera import read_image
    from calibkit.io.handeye import read_handeye_poses
    from calibkit.workflow.virtual.collect import open_plain

    folder = DATASETS.parent / "07_handeye"
    model = calibkit.load_model("ur10e")
    poses = read_handeye_poses(folder / "poses.csv")
    board = he.config.board_from_config({"squares_x": 9, "squares_y": 7, "square_mm": 30,
                                         "marker_mm": 22, "dictionary": "DICT_5X5_100"})
    dets = vi.detect_boards([read_image(folder / n) for n in poses.images], board)
    intr = vi.calibrate_intrinsics(dets, board)
    vc = Cell.create(Path(tempfile.mkdtemp()) / "v", robot="ur10e", virtual_seed=7)
    X_true = make_rig(open_plain(vc), "eye_in_hand").X_true
    F = model.fk(poses.q)
    C = vi.board_poses(dets, intr.intrinsics).target2cam
    rows = []
    for inp in ("images", "pose-only"):
        for robot in ("white", "kinematic"):
            kin = {"joints": poses.q, "model": model} if robot == "kinematic" else {}
            if inp == "images":
                r = he.calibrate_handeye(F, setup="eye_in_hand", detections=dets,
                                         intrinsics=intr.intrinsics, board=board,
                                         intrinsics_result=intr,
                                         robot_sigma=he.robot_sigma_from_accuracy(None), **kin)
            else:
                r = he.calibrate_handeye(F, C, "eye_in_hand", board=board,
                                         robot_sigma=he.robot_sigma_from_accuracy(None), **kin)
            rot, tr = he.transform_error(r.X, X_true)
            e = np.array([he.transform_error(m.X, X_true) for m in r.methods
                          if m.ok and m.name in he.ALL_METHODS])
            hp, hr = r.holdout.ratios()
            rows.append({"input": inp, "robot errors": robot, "X_rot_deg": float(rot),
                         "X_trans_mm": float(tr), "best_closed_form_rot_deg": e[:, 0].min(),
                         "best_closed_form_trans_mm": e[:, 1].min(),
                         "holdout_mm": r.holdout.summary()["holdout_position_mm"],
                         "holdout_ratio_trans": hp, "holdout_ratio_rot": hr,
                         "refine_s": r.refined.seconds})
    return pd.DataFrame(rows).set_index(["input", "robot errors"])


def _predict(F, X, Y, setup):
    from calibkit.core import se3

    if setup == "eye_in_hand":
        return se3.inverse(X) @ se3.inverse(F) @ Y
    return se3.inverse(X) @ F @ Y


def degenerate_sets(seeds: int) -> pd.DataFrame:
    """Single-axis and pure-translation pose sets: is the degeneracy detected?"""
    rows = []
    model = calibkit.load_model("ur10e")
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        q0 = np.array([0.2, -1.3, 1.6, -1.8, -1.57, 0.0]) + rng.normal(0, 0.1, 6)
        n = 12
        q_axis = np.repeat(q0[None], n, 0)
        q_axis[:, 5] += rng.uniform(-1.5, 1.5, n)  # only the last joint turns
        F_axis = model.fk(q_axis)
        F0 = model.fk(q0[None])[0]
        F_trans = np.repeat(F0[None], n, 0)
        F_trans[:, :3, 3] += rng.uniform(-0.15, 0.15, (n, 3))  # translations only
        for name, F in (("one axis (joint 6 only)", F_axis), ("pure translations", F_trans)):
            d = he.diagnose_motions(F, "eye_in_hand")
            try:
                he.require_observable(d)
                raised = False
            except calibkit.CalibkitError:
                raised = True
            rows.append({"set": name, "seed": seed, "detected": d.degenerate is not None,
                         "raised": raised, "kind": d.degenerate})
    return pd.DataFrame(rows)


def real_figaroh() -> pd.DataFrame | None:
    """FIGAROH UR10e flange camera: conventions and loop consistency per method."""
    folder = DATASETS / "figaroh-ur10"
    if not folder.is_dir():
        print(f"(real data not found at {folder}; skipped)")
        return None
    res = he.figaroh_ur10_handeye(folder)
    print(f"\nFIGAROH UR10e ({res.model_used}): convention check")
    print(res.conventions.table.round(3).to_string())
    print(res.conventions.message or "as given: consistent")
    return res.methods_table()[["kind", "ok", "position_scatter_mm", "rotation_scatter_deg",
                                "vs_refined_deg", "vs_refined_mm"]]


def real_ipa() -> list:
    """IPA UR10 tracker / T-Mac pairs (AX = YB, 'eye-to-hand' geometry); series C is a byte
    copy of B (same file), so B and D only."""
    folder = DATASETS / "ipa-ur10"
    out = []
    if not folder.is_dir():
        return out
    for series in ("B", "D"):
        path = folder / f"calibration_handeye_{series}.csv"
        if path.is_file():
            out.append((series, he.ipa_handeye(path)))
    return out


def _print_holdout(name: str, res) -> None:
    h = res.holdout
    if h is None:
        return
    rp, rr = h.ratios()
    print(f"{name}: {h.k}-fold hold-out loop error (median over the held-out views)")
    print(res.holdout_table()[["position_median_mm", "rotation_median_deg", "ratio_position",
                               "ratio_rotation"]].round(4).to_string())
    print(f"calibkit / best closed form on the same folds: translation {rp:.2f}x "
          f"({h.best_position}), rotation {rr:.2f}x ({h.best_rotation}); goal <= 0.7x in both: "
          f"{'MET' if rp <= 0.7 and rr <= 0.7 else 'NOT MET'}")


def _table(df: pd.DataFrame) -> pd.DataFrame:
    med = df.groupby("method", sort=False).agg(
        ok=("ok", "mean"), median_rot_deg=("rot_deg", "median"),
        median_trans_mm=("trans_mm", "median"),
        p90_rot_deg=("rot_deg", lambda v: np.nanpercentile(v, 90)),
        p90_trans_mm=("trans_mm", lambda v: np.nanpercentile(v, 90)))
    ocv = med.loc[[m for m in med.index if m in he.ALL_METHODS]]
    med["rot_ratio"] = med["median_rot_deg"] / ocv["median_rot_deg"].min()
    med["trans_ratio"] = med["median_trans_mm"] / ocv["median_trans_mm"].min()
    return med


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--views", type=int, default=15)
    ap.add_argument("--size", default="1280x960")
    ap.add_argument("--setup", default="eye_in_hand", choices=he.SETUPS)
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--only", choices=("systematic", "sample", "timing"),
                    help="run one part only")
    args = ap.parse_args(argv)
    size = tuple(int(v) for v in args.size.lower().split("x"))
    pd.set_option("display.width", 160)
    if args.only:
        part = {"systematic": lambda: systematic(min(args.seeds, 10)), "sample": sample_session,
                "timing": lambda: timing(args.setup)}[args.only]
        print(part().round(4).to_string())
        return 0
    levels = [("spec: robot 0.1 mm / 0.01°", (1e-4, np.radians(0.01))),
              ("accurate robot 0.01 mm / 0.001°", (1e-5, np.radians(0.001)))]
    print(f"Rendered virtual cell: {args.setup}, {args.views} views, {size[0]}x{size[1]} px, "
          f"{args.seeds} seeds; intrinsics from the same images")
    rows, infos = [], []
    t0 = time.perf_counter()
    for seed in range(args.seeds):
        r, info = one_seed(seed, args.setup, args.views, size, levels)
        rows += r
        infos += info
        print(f"\rseed {seed + 1}/{args.seeds} ({time.perf_counter() - t0:.0f} s)", end="",
              file=sys.stderr, flush=True)
    print(file=sys.stderr)
    df, inf = pd.DataFrame(rows), pd.DataFrame(infos)
    for label, _ in levels:
        med = _table(df[df["noise"] == label])
        k = med.loc["calibkit refined"]
        sub = inf[inf["noise"] == label]
        print(f"\n== {label}: error of X against the truth (median over seeds; ratio to the best "
              "OpenCV method of the same runs)")
        print(med.round(4).to_string())
        ocv = med.loc[[m for m in med.index if m in he.ALL_METHODS]]
        goal = k["rot_ratio"] <= 0.5 and k["trans_ratio"] <= 0.5
        b = med.loc["calibkit before (finite-difference)"]
        o = med.loc["oracle: true intrinsics"]
        p = med.loc["calibkit pose-only"]
        print(f"before (finite-difference refinement, same start): rotation {b['rot_ratio']:.2f}x, "
              f"translation {b['trans_ratio']:.2f}x; pose-only (board poses, no corners): "
              f"{p['rot_ratio']:.2f}x / {p['trans_ratio']:.2f}x; oracle with the true intrinsics: "
              f"{o['rot_ratio']:.2f}x / {o['trans_ratio']:.2f}x")
        print(f"calibkit refined / best OpenCV: rotation {k['rot_ratio']:.2f}x (best "
              f"{ocv['median_rot_deg'].idxmin()}), translation {k['trans_ratio']:.2f}x (best "
              f"{ocv['median_trans_mm'].idxmin()}); goal <= 0.5x in both: "
              f"{'MET' if goal else 'NOT MET'}")
        print(f"robot-noise floor (best closed form on the true board poses, per seed): "
              f"{sub['floor_rot_deg'].median():.4f}° / {sub['floor_trans_mm'].median():.4f} mm "
              f"= {sub['floor_rot_deg'].median() / ocv['median_rot_deg'].min():.2f}x / "
              f"{sub['floor_trans_mm'].median() / ocv['median_trans_mm'].min():.2f}x of the best "
              "OpenCV method on the images")
        mlr, mlt = sub["ml_floor_rot_deg"].median(), sub["ml_floor_trans_mm"].median()
        print(f"maximum-likelihood floor (the bundle adjustment on the true board poses): "
              f"{mlr:.4f}° / {mlt:.4f} mm = {mlr / ocv['median_rot_deg'].min():.2f}x / "
              f"{mlt / ocv['median_trans_mm'].min():.2f}x; calibkit refined / floor: "
              f"{k['median_rot_deg'] / sub['floor_rot_deg'].median():.2f}x / "
              f"{k['median_trans_mm'] / sub['floor_trans_mm'].median():.2f}x (closed-form floor), "
              f"{k['median_rot_deg'] / mlr:.2f}x / {k['median_trans_mm'] / mlt:.2f}x (ML floor)")
        print(f"refined 1-sigma predicted (median norm): {sub['std_rot_deg'].median():.4f}° / "
              f"{sub['std_trans_mm'].median():.4f} mm; robot σ estimated (median) "
              f"{sub['robot_sigma_mm'].median():.4f} mm / {sub['robot_sigma_deg'].median():.4f}°")
        print(f"seconds per refinement (median): bundle {sub['refine_s'].median():.3f} s, "
              f"before (finite-difference) {sub['before_s'].median():.3f} s; whole step "
              f"{sub['solve_s'].median():.2f} s (7 closed forms, refinement, 4-fold hold-out)")
        print(f"4-fold hold-out loop error, calibkit / best closed form on the same folds "
              f"(median over seeds): translation {sub['holdout_ratio_position'].median():.2f}x, "
              f"rotation {sub['holdout_ratio_rotation'].median():.2f}x; the true X, Y score "
              f"{sub['holdout_truth_position'].median():.2f}x / "
              f"{sub['holdout_truth_rotation'].median():.2f}x (the held-out views' own noise)")
    i0 = inf[inf["noise"] == levels[0][0]]
    print(f"\nintrinsics RMS {i0['intr_rms_px'].median():.3f} px; principal point error "
          f"median |cx| {i0['cx_err_px'].abs().median():.3f} px, |cy| "
          f"{i0['cy_err_px'].abs().median():.3f} px (the principal point trades with the "
          "camera's rotation on the flange)")
    print("\nSeconds per refinement, 8 intrinsics free (projected corners, best of 3; "
          "before: one run):")
    print(timing(args.setup).round(4).to_string())
    print(f"\nSystematic robot error (virtual UR10e with kinematic errors, nominal model, "
          f"{min(args.seeds, 10)} seeds, 15 views, true intrinsics): X against the truth and the "
          "4-fold hold-out loop error (median over seeds; ratios to the best closed form, "
          "chosen per metric against the truth / on the folds)")
    print(systematic(min(args.seeds, 10)).round(4).to_string())
    print("\nThe sample session (sample_data/07_handeye, truth of seed 7), from its images and "
          "as pose-only pairs:")
    print(sample_session().round(4).to_string())
    deg = degenerate_sets(args.seeds)
    rate = deg.groupby("set")[["detected", "raised"]].mean()
    print("\nDegenerate sets detected (share of seeds):")
    print(rate.to_string())
    if not args.no_real:
        t = real_figaroh()
        if t is not None:
            print("\nFIGAROH UR10e, loop consistency per method (scatter of the board pose in the "
                  "base frame):")
            print(t.round(3).to_string())
            _print_holdout("FIGAROH UR10e", he.figaroh_ur10_handeye(DATASETS / "figaroh-ur10"))
        for series, r in real_ipa():
            print(f"\nIPA UR10 series {series}: tracker2base / T-Mac2flange "
                  f"({r.conventions.message or 'conventions as given'})")
            print(r.methods_table()[["ok", "position_scatter_mm", "rotation_scatter_deg",
                                     "vs_refined_deg", "vs_refined_mm"]].round(3).to_string())
            _print_holdout(f"IPA {series}", r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
