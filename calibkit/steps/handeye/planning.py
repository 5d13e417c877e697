"""View planning: joint poses that show the whole board, and the next views worth taking.

:func:`plan_views` draws board views on a spherical cap above the printed side, turns them into
flange poses with guesses of X and of the board's place, solves the inverse kinematics and keeps
the reachable ones that show every corner, picked greedily for rotation diversity.
:func:`recommend_views` ranks candidate robot poses by how much one more view there would shrink
X's uncertainty (D-optimal gain on the refinement's information matrix).

Shapes and units: joint positions (n, n_joints) rad / m; poses (n, 4, 4), m; distances m,
angles deg; predicted 1-σ deg and mm.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.steps.handeye.data import _check_setup, _exp, rotation_angle_deg
from calibkit.steps.handeye.refinement import _Problem, RefineResult, _std6
from calibkit.steps.handeye.solvers import _predict_target2cam


def _view_target2cam(rng, board, n, distance, tilt_deg, roll_deg, aim_jitter):
    """Random board poses as seen by the camera: camera on a cap above the printed side,
    aiming at a point up to ``aim_jitter`` of the board size off its centre."""
    out = np.zeros((n, 4, 4))
    c = board.center
    w, h = board.size
    for k in range(n):
        d = rng.uniform(*distance)
        th = np.radians(rng.uniform(*tilt_deg))
        ph = rng.uniform(0, 2 * np.pi)
        eye = c + d * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), -np.cos(th)])
        aim = c + np.array([rng.uniform(-1, 1) * aim_jitter * w,
                            rng.uniform(-1, 1) * aim_jitter * h, 0.0])
        z = aim - eye
        z /= np.linalg.norm(z)
        ref = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x = np.cross(ref, z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.column_stack([x, y, z])
        roll = np.radians(rng.uniform(*roll_deg))
        R = R @ Rotation.from_rotvec([0, 0, roll]).as_matrix()
        cam2target = np.eye(4)
        cam2target[:3, :3] = R
        cam2target[:3, 3] = eye
        out[k] = se3.inverse(cam2target)
    return out


def plan_views(model, n: int, X_guess, target_guess, board, intrinsics, setup="eye_in_hand",
               rng: np.random.Generator | None = None, distance=(0.35, 0.6),
               tilt_deg=(10.0, 40.0), roll_deg=(-90.0, 90.0), margin: float = 0.03,
               aim_jitter: float = 0.5,
               q_seed=None, candidates_per_view: int = 6, z_min: float = 0.05) -> dict:
    """Joint poses that show the whole board from diverse orientations.

    Board views are drawn on a spherical cap above the printed side (distance, tilt from the
    board normal, roll about the optical axis), turned into flange poses with the guesses of X
    and of the board's place, solved by inverse kinematics (calibkit's model, several seeds),
    and kept when the IK converges inside the joint limits, the elbow, wrist and flange stay
    above ``z_min``, and every board corner projects inside the image with ``margin``.

    Parameters
    ----------
    model : KinematicModel
    n : int
        Views wanted.
    X_guess, target_guess : (4, 4) arrays
        ``cam2flange`` & ``target2base`` (eye-in-hand) or ``cam2base`` & ``target2flange``.
    board : CharucoBoardSpec
    intrinsics : CameraIntrinsics
        Nominal intrinsics (the lens data sheet is enough).
    setup : {"eye_in_hand", "eye_to_hand"}
    rng : numpy.random.Generator
    distance : (float, float)
        Camera-to-board-centre distance range, m.
    tilt_deg, roll_deg : (float, float)
        Tilt of the viewing direction from the board normal, and roll about the optical axis.
    margin : float
        Share of the image size kept free at the borders.
    aim_jitter : float
        The camera aims at a point up to this share of the board size off its centre, so that
        the board also shows away from the image centre (distortion is learnt there).
    q_seed : (n_joints,) array, optional
        A joint configuration near the work area (chooses the IK branch).
    candidates_per_view : int
        Candidates drawn per view wanted.

    Returns
    -------
    dict
        ``q`` (n, n_joints) rad; ``target2cam`` (n, 4, 4) predicted; ``flange2base`` (n, 4, 4);
        ``tried`` (int).
    """
    from calibkit.core.compensate import inverse_kinematics
    from calibkit.core.vision import project_points

    _check_setup(setup)
    rng = np.random.default_rng(0) if rng is None else rng
    X_guess, target_guess = np.asarray(X_guess, float), np.asarray(target_guess, float)
    nj = model.n_joints
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    n_cand = max(n * candidates_per_view, 8)
    revolute = np.array([t == "revolute" for t in model.joint_types])

    def wrap(q):  # IK may land a revolute joint a turn away from its range
        q = q.copy()
        q[:, revolute] = (q[:, revolute] + np.pi) % (2 * np.pi) - np.pi
        return q

    C = _view_target2cam(rng, board, n_cand, distance, tilt_deg, roll_deg, aim_jitter)
    if setup == "eye_in_hand":
        Fd = target_guess @ se3.inverse(C) @ se3.inverse(X_guess)
    else:
        Fd = X_guess @ C @ se3.inverse(target_guess)
    pc = np.einsum("nij,kj->nki", C[:, :3, :3], board.corners) + C[:, None, :3, 3]
    uv = project_points(pc, intrinsics.camera_matrix, intrinsics.dist_coeffs)
    mw, mh = margin * intrinsics.width, margin * intrinsics.height
    in_view = np.all((uv[..., 0] > mw) & (uv[..., 0] < intrinsics.width - 1 - mw)
                     & (uv[..., 1] > mh) & (uv[..., 1] < intrinsics.height - 1 - mh)
                     & (pc[..., 2] > 0), axis=1)
    # seeds: the given one, else the best of random configurations for the central view
    if q_seed is None:
        centre = Fd[np.argmin(np.abs(C[:, 2, 3] - np.mean(distance)))][None]
        seeds = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), size=(48, nj))
        qs, ok = inverse_kinematics(model, np.repeat(centre, len(seeds), 0), seeds,
                                    max_iter=200)
        qs = wrap(qs)
        ok &= np.all((qs >= lo) & (qs <= hi), axis=1)
        if not ok.any():
            raise DataError("No joint solution reaches the central view of the board.",
                            where="plan_views", fix="move the board into the robot's reach, "
                            "or give q_seed and a distance range the robot can reach.")
        good = qs[ok]
        q_seed = good[np.argmin(np.sum(good ** 2, axis=1))]
    q_seed = np.asarray(q_seed, float)
    qs, ok = inverse_kinematics(model, Fd, np.repeat(q_seed[None], len(Fd), 0), max_iter=200)
    qs = wrap(qs)
    ok &= in_view & np.all((qs >= lo) & (qs <= hi), axis=1)
    if ok.any():
        fr = model.joint_frames(qs)
        ok &= np.all(fr[:, 2:, 2, 3] > z_min, axis=1)
    idx = np.flatnonzero(ok)
    if len(idx) < n:
        raise DataError(f"Only {len(idx)} of {len(Fd)} candidate views are reachable and show "
                        f"the whole board; {n} wanted.", where="plan_views",
                        fix="widen the distance / tilt ranges, move the board closer to the "
                            "robot, or ask for fewer views.")
    # greedy pick for rotation diversity: maximise the smallest angle to the views chosen
    pick = [int(idx[0])]
    R = Fd[:, :3, :3]
    while len(pick) < n:
        rest = [i for i in idx if i not in pick]
        d = np.array([min(rotation_angle_deg(R[i] @ R[j].T) for j in pick) for i in rest])
        pick.append(int(rest[int(np.argmax(d))]))
    pick = np.array(pick)
    return {"q": qs[pick], "target2cam": C[pick], "flange2base": Fd[pick], "tried": len(Fd)}


def recommend_views(refined: RefineResult, candidates_flange2base, board, intrinsics=None,
                    top: int = 5) -> object:
    """Rank candidate robot poses by how much one more view there would shrink X's uncertainty.

    For each candidate the Jacobian of its (predicted) corner reprojections — or board pose
    error — with respect to X, Y and the candidate's own robot pose error is added to the
    current information matrix (the new robot error marginalised out). The score is the
    D-optimal gain ``log det Σ_X - log det Σ_X'`` (unit-free); the predicted 1-σ of X after
    the view is given in deg and mm.

    Parameters
    ----------
    refined : RefineResult
    candidates_flange2base : (M, 4, 4) array
        Candidate robot poses (e.g. ``plan_views(...)["flange2base"]``).
    board : CharucoBoardSpec
    intrinsics : CameraIntrinsics, optional
        Needed for the reprojection model (default: the refined or original ones).
    top : int

    Returns
    -------
    pandas.DataFrame
        Sorted best first: ``candidate``, ``gain``, ``rotation_std_deg`` and
        ``translation_std_mm`` (largest axis, after), ``visible_corners``.
    """
    import pandas as pd
    from calibkit.core.vision import project_points

    prob: _Problem = refined.problem
    x = refined.x
    Fc = np.asarray(candidates_flange2base, float).reshape(-1, 4, 4)
    info = refined.information
    cov = np.linalg.pinv(info)
    g, B = prob.n_glob, prob.B
    cov_g = cov[:g, :g]
    info_g = np.linalg.pinv(cov_g)
    base_logdet = np.linalg.slogdet(cov_g[:6, :6])[1]
    X, Y, K, d, _ = prob.unpack(x)
    rows = []
    for m, Fm in enumerate(Fc):

        def res(xg_delta):
            xg, dl = xg_delta[:g], xg_delta[g:]
            xx = np.concatenate([xg, np.zeros(B * prob.N)])
            Xs, Ys, Ks, ds, _ = prob.unpack(xx)
            A = _predict_target2cam((Fm @ _exp(dl[:6]))[None], Xs, Ys, prob.setup)[0]
            if prob.kind == "reprojection":
                pc = board.corners @ A[:3, :3].T + A[:3, 3]
                uv = project_points(pc, Ks, ds)
                return (uv[vis].ravel() / prob.sigma_px)
            rot = Rotation.from_matrix(A[:3, :3]).as_rotvec()
            p = A[:3, :3] @ prob.point + A[:3, 3]
            return np.concatenate([rot, p]) / prob.sigma_cam

        A0 = _predict_target2cam(Fm[None], X, Y, prob.setup)[0]
        if prob.kind == "reprojection":
            pc = board.corners @ A0[:3, :3].T + A0[:3, 3]
            uv = project_points(pc, K, d)
            W, H = (intrinsics or refined.intrinsics).image_size if (
                intrinsics or refined.intrinsics) else (prob.img[:, 0].max(), prob.img[:, 1].max())
            vis = (pc[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (
                uv[:, 1] < H)
            if vis.sum() < 6:
                rows.append({"candidate": m, "gain": 0.0, "rotation_std_deg": np.nan,
                             "translation_std_mm": np.nan, "visible_corners": int(vis.sum())})
                continue
        else:
            vis = None
        z0 = np.concatenate([x[:g], np.zeros(B)])
        r0 = res(z0)
        J = np.zeros((len(r0) + B, g + B))
        for k in range(g + B):
            z = z0.copy()
            z[k] += 1e-7
            J[:len(r0), k] = (res(z) - r0) / 1e-7
        J[len(r0):, g:] = np.diag(1.0 / prob.prior_sigma)
        Jg, Jd = J[:, :g], J[:, g:]
        Idd = Jd.T @ Jd
        Ic = Jg.T @ Jg - Jg.T @ Jd @ np.linalg.solve(Idd, Jd.T @ Jg)
        cov_new = np.linalg.pinv(info_g + Ic)
        std = _std6(cov_new[:6, :6])
        rows.append({"candidate": m,
                     "gain": float(base_logdet - np.linalg.slogdet(cov_new[:6, :6])[1]),
                     "rotation_std_deg": float(std[:3].max()),
                     "translation_std_mm": float(std[3:].max()),
                     "visible_corners": int(vis.sum()) if vis is not None else 0})
    return pd.DataFrame(rows).sort_values("gain", ascending=False).head(top).reset_index(
        drop=True)
