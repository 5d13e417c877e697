"""Report section, figures and 3-D view of step 07_handeye.

Every number of the section is read from the step's result (``summary`` / ``data``, written by
:func:`calibkit.steps.handeye.step_record`) and formatted with :func:`calibkit.report.fmt`, so the
report shows exactly what result.json holds. The figures are PNGs in ``steps/07_handeye/``
written by :func:`save_figures`.
"""

from __future__ import annotations

import math

import numpy as np

from calibkit.core.numbers import limit
from calibkit.report import Markup, escape, fmt, image, register_section, table, verdict

STEP = "07_handeye"

#: Figures of the step (file name -> caption), in report order.
FIGURES = {"detections.png": "Images with the detected ChArUco corners (green) and the corners "
                             "reprojected with the refined result (red).",
           "coverage.png": "Image coverage of the detected corners over all views, and "
                           "reprojection RMS per view.",
           "methods.png": "Loop consistency of every method (scatter of the board pose implied "
                          "by each view).",
           "scene.png": "Robot, board and camera frustums at each view (base frame)."}


# --------------------------------------------------------------------------- figures


def plot_detections(images, detections, result=None, max_images: int = 8, cols: int = 4):
    """Thumbnails of the images with the detected corners (and reprojections).

    Parameters
    ----------
    images : list of arrays or None
    detections : list of BoardDetection
    result : calibkit.steps.handeye.HandEyeResult, optional
        Adds the corners reprojected with the refined X, Y and intrinsics (red crosses).
    max_images, cols : int

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    from calibkit.core import vision

    n = min(len(images), max_images)
    rows = max(1, int(math.ceil(n / cols)))
    fig = Figure(figsize=(3.0 * cols, 2.35 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    reproj = _reprojections(result, detections) if result is not None else {}
    for k, ax in enumerate(axes):
        ax.set_axis_off()
        if k >= n:
            continue
        img, det = images[k], detections[k]
        if img is None:
            ax.text(0.5, 0.5, f"#{k}: no image", ha="center", va="center")
            continue
        drawn = vision.draw_detection(img, det, reproj.get(k))
        ax.imshow(drawn[..., ::-1])
        ax.set_title(f"#{k} {det.status} ({det.n_corners})", fontsize=8)
    return fig


def _reprojections(result, detections) -> dict:
    from calibkit.core import vision
    from calibkit.steps.handeye.solvers import _predict_target2cam

    out = {}
    if result is None or result.refined.kind != "reprojection" or result.intrinsics is None:
        return out
    intr = result.refined.intrinsics or result.intrinsics.intrinsics
    idx = np.flatnonzero(result.used)
    F = result.refined.problem.F
    A = _predict_target2cam(F, result.X, result.Y, result.setup)
    for k, i in enumerate(idx):
        obj = detections[i].object_points
        pc = obj @ A[k, :3, :3].T + A[k, :3, 3]
        out[int(i)] = vision.project_points(pc, intr.camera_matrix, intr.dist_coeffs)
    return out


def plot_coverage(intrinsics_result, result=None):
    """Corner coverage of the image (counts per cell) and the reprojection RMS per view."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2, width_ratios=(1.2, 1))
    cov = intrinsics_result.coverage
    im = ax1.imshow(cov["counts"], cmap="viridis", aspect="auto")
    fig.colorbar(im, ax=ax1, label="corners")
    ax1.set_title(f"coverage {100 * cov['grid_fraction']:.0f} % of cells, radial "
                  f"{100 * cov['radial_fraction']:.0f} %", fontsize=9)
    ax1.set_xticks([])
    ax1.set_yticks([])
    k = np.arange(len(intrinsics_result.per_view_rms_px))
    ax2.bar(k - 0.2, intrinsics_result.per_view_rms_px, 0.4, label="calibrateCamera")
    if result is not None and result.refined.kind == "reprojection":
        per = np.full(len(k), np.nan)
        per[np.flatnonzero(result.used)] = result.refined.per_view_rms
        ax2.bar(k + 0.2, per, 0.4, label="hand-eye refined")
    for h in intrinsics_result.hurting:
        ax2.annotate("hurts", (h["index"], h["rms_px"]), fontsize=7, color="red",
                     ha="center", va="bottom")
    ax2.set_xlabel("image")
    ax2.set_ylabel("reprojection RMS (px)")
    from calibkit.plots import legend_outside

    legend_outside(fig, ax2, ncol=2)
    ax2.grid(alpha=0.3, axis="y")
    from calibkit.plots import for_a4

    return for_a4(fig)


def plot_methods(result, reference=None):
    """Board-pose scatter (mm, deg) of each method; with ``reference`` (the truth, in a virtual
    cell) also the error of X."""
    from matplotlib.figure import Figure

    t = result.methods_table(reference=reference)
    ok = t[t["ok"]]
    cols = 3 if reference is not None else 2
    fig = Figure(figsize=(3.3 * cols, 3.0), layout="constrained")
    axes = fig.subplots(1, cols)
    colors = ["#1f77b4" if m != "calibkit refined" else "#d62728" for m in ok.index]
    axes[0].barh(ok.index, ok["position_scatter_mm"], color=colors)
    axes[0].set_xlabel("board position scatter (mm)")
    axes[1].barh(ok.index, ok["rotation_scatter_deg"], color=colors)
    axes[1].set_xlabel("board rotation scatter (°)")
    axes[1].set_yticklabels([])
    if reference is not None:
        axes[2].barh(ok.index, ok["vs_reference_mm"], color=colors)
        axes[2].set_xlabel("|X − truth| (mm)")
        axes[2].set_yticklabels([])
    from matplotlib.ticker import MaxNLocator

    for ax in axes:
        ax.grid(alpha=0.3, axis="x")
        ax.invert_yaxis()
        ax.xaxis.set_major_locator(MaxNLocator(4))  # tick labels of a narrow panel overlap
        ax.tick_params(labelsize=7)
    from calibkit.plots import for_a4

    return for_a4(fig)


def _frustum_lines(cam2base, intrinsics, depth: float):
    k = intrinsics
    corners = np.array([[0, 0], [k.width - 1, 0], [k.width - 1, k.height - 1], [0, k.height - 1]],
                       float)
    rays = np.column_stack([(corners[:, 0] - k.cx) / k.fx, (corners[:, 1] - k.cy) / k.fy,
                            np.ones(4)]) * depth
    pts = rays @ cam2base[:3, :3].T + cam2base[:3, 3]
    o = cam2base[:3, 3]
    a = [o, o, o, o, pts[0], pts[1], pts[2], pts[3]]
    b = [pts[0], pts[1], pts[2], pts[3], pts[1], pts[2], pts[3], pts[0]]
    return np.array(a), np.array(b)


def handeye_scene(model, q, result, board, intrinsics=None, title: str | None = None,
                  depth: float = 0.12, robot_view: int = 0):
    """Meshcat view: the robot at one view, the board, and a camera frustum at every view.

    Parameters
    ----------
    model : KinematicModel
        The model whose flange poses were used.
    q : (N, n) array
        Joint readings of the session.
    result : calibkit.steps.handeye.HandEyeResult
    board : CharucoBoardSpec
    intrinsics : CameraIntrinsics, optional
        For the frustum shape (default: from the result).
    depth : float
        Frustum length, m.
    robot_view : int
        Which view the robot is drawn at.

    Returns
    -------
    calibkit.viz.Scene
    """
    from calibkit import viz

    q = np.asarray(q, float)
    intr = intrinsics or (result.intrinsics.intrinsics if result.intrinsics is not None
                          else None)
    scene = viz.robot_scene(model, q[robot_view:robot_view + 1][0],
                            title=title or f"{model.name}: hand-eye ({result.setup})")
    F = model.fk(q)
    if result.setup == "eye_in_hand":
        cams = F @ result.X
        target2base = result.Y
    else:
        cams = np.repeat(result.X[None], len(F), 0)
        target2base = F[robot_view] @ result.Y
    w, h = board.size
    outline = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]]) @ target2base[:3, :3].T \
        + target2base[:3, 3]
    viz.add_lines(scene, "board/outline", outline, np.roll(outline, -1, axis=0))
    viz.add_points(scene, "board/corners", board.corners @ target2base[:3, :3].T
                   + target2base[:3, 3], color="black", size=0.004)
    viz.add_frame(scene, "board/target", target2base, scale=0.06)
    used = result.used
    for i, T in enumerate(cams):
        if intr is None:
            viz.add_frame(scene, f"cameras/{i}", T, scale=0.04)
            continue
        a, b = _frustum_lines(T, intr, depth)
        viz.add_lines(scene, f"cameras/{i}", a, b,
                      [0.84, 0.15, 0.16] if used[i] else [0.6, 0.6, 0.6])
        if result.setup == "eye_to_hand":
            break
    scene.legend = [f"red frustums: views used ({int(used.sum())}), grey: left out; "
                    f"{result.X_name} refined"]
    return scene


def save_figures(cell, result, images=None, detections=None, model=None, q=None, board=None,
                 reference=None) -> dict:
    """Write the step's figures into ``steps/07_handeye/``; returns {file name: path}."""
    d = cell.step_dir(STEP)
    out = {}
    if images is not None and detections is not None:
        p = d / "detections.png"
        plot_detections(images, detections, result).savefig(p, dpi=110)
        out[p.name] = p
    if result.intrinsics is not None:
        p = d / "coverage.png"
        plot_coverage(result.intrinsics, result).savefig(p, dpi=110)
        out[p.name] = p
    p = d / "methods.png"
    plot_methods(result, reference).savefig(p, dpi=110)
    out[p.name] = p
    if model is not None and q is not None and board is not None:
        p = d / "scene.png"
        handeye_scene(model, q, result, board).save_png(p)
        out[p.name] = p
    return out


# --------------------------------------------------------------------------- the section


def _std_text(std) -> str:
    return fmt(std, None, 3) if std is not None else "–"


@register_section(STEP)
def handeye_section(cell, result) -> str:
    """typst markup of the hand-eye section (see the module docstring)."""
    s, d = result.summary, result.data
    x_name = d.get("X_name", "X")
    X = d.get(x_name) or {}
    out: list[str] = []
    setup = {"eye_in_hand": "eye-in-hand (camera on the flange)",
             "eye_to_hand": "eye-to-hand (camera fixed in the cell)"}.get(s.get("setup"),
                                                                            s.get("setup"))
    out.append(escape(
        f"Setup: {setup}. Robot poses from the {d.get('model') or 'robot'} model; "
        f"{fmt(s.get('n_used'))} of {fmt(s.get('n_poses'))} views used "
        f"({fmt(s.get('n_failed_images'))} without a board pose, {fmt(s.get('n_outliers'))} "
        f"rejected as outliers). Result: {s.get('method')}, started from "
        f"{s.get('start_method')}."))
    out.append("\n\n")
    if d.get("board"):
        out.append(escape(f"Board: {d['board'].get('description', '')}.") + "\n\n")
    if d.get("inputs_read"):  # units and directions as read, detected or stated
        out.append(escape("Inputs read: " + "; ".join(d["inputs_read"]) + ".") + "\n\n")

    # ---- the answer
    out.append(f"=== {escape(x_name)}\n")
    if X:
        xyz = np.asarray(X.get("xyz_m", [np.nan] * 3), float) * 1e3
        rpy = np.degrees(np.asarray(X.get("rpy_rad", [np.nan] * 3), float))
        st, sr = X.get("std_trans_mm") or [None] * 3, X.get("std_rot_deg") or [None] * 3
        rows = [["x, y, z", fmt(list(xyz), "mm"), fmt(st, "mm")],
                ["roll, pitch, yaw (URDF rpy)", fmt(list(rpy), "°"), fmt(sr, "°")]]
        out.append(table(["", "value", "1σ (about / along its own axes)"], rows))
    tol = d.get("tolerances") or {}
    v = d.get("verdicts") or {}
    if "position" in v:
        out.append(verdict(v["position"], f"hand-eye translation residual (board position "
                                          f"scatter) {fmt(s.get('position_scatter_mm'), 'mm')}, "
                                          f"tolerance {limit(tol.get('handeye_tol_mm'), 'mm')}"))
    if "rotation" in v:
        out.append(verdict(v["rotation"], f"hand-eye rotation residual (board rotation "
                                          f"scatter) {fmt(s.get('rotation_scatter_deg'), '°')}, "
                                          f"tolerance {limit(tol.get('handeye_tol_deg'), '°')}"))
    out.append("\n")

    # ---- methods side by side
    out.append("=== Methods side by side\n")
    rows = []
    for m in d.get("methods", []):
        rows.append([m["method"], m["kind"], fmt(m.get("position_scatter_mm"), "mm"),
                     fmt(m.get("rotation_scatter_deg"), "°"),
                     fmt(m.get("reprojection_rms_px"), "px"), fmt(m.get("vs_refined_mm"), "mm"),
                     fmt(m.get("vs_refined_deg"), "°"), m.get("problem") or ""])
    if rows:
        out.append(table(["method", "kind", "position scatter", "rotation scatter",
                          "reprojection (robot as measured)", "Δ position vs refined",
                          "Δ rotation vs refined", "problem"], rows))
    rf = d.get("refine") or {}
    if rf:
        out.append(escape(
            f"Refinement ({rf.get('kind')}, {rf.get('solver', 'bundle')}): corner noise "
            f"{fmt(rf.get('sigma_px'), 'px')}, robot pose error "
            f"{fmt(rf.get('robot_sigma_mm'), 'mm')} and {fmt(rf.get('robot_sigma_deg'), '°')} "
            f"per axis (estimated from the data); robot errors modelled as "
            f"{rf.get('robot_errors', 'white per view')}.") + "\n\n")
    ho = d.get("holdout") or {}
    if ho.get("methods"):
        out.append(escape(f"{ho.get('k')}-fold hold-out: the board pose of each held-out view "
                          "predicted through X, Y and its robot pose, solved on the other "
                          "folds (median over the held-out views):") + "\n\n")
        rows = [[m, fmt(v.get("position_median_mm"), "mm"),
                 fmt(v.get("rotation_median_deg"), "°"), fmt(v.get("position_rms_mm"), "mm"),
                 fmt(v.get("rotation_rms_deg"), "°")] for m, v in ho["methods"].items()]
        out.append(table(["method", "position (median)", "rotation (median)", "position (RMS)",
                          "rotation (RMS)"], rows))
    out.append(image(cell, STEP, "methods.png", width="90%", caption=FIGURES["methods.png"]))

    # ---- diagnostics
    out.append("=== Motion diagnostics and conventions\n")
    dg = d.get("diagnostics") or {}
    rows = [["smallest / median / largest motion",
             f"{fmt(dg.get('min_motion_deg'), '°', 1)} / {fmt(dg.get('median_motion_deg'), '°', 1)}"
             f" / {fmt(dg.get('max_motion_deg'), '°', 1)}"],
            ["largest angle between rotation axes", fmt(dg.get("max_axis_angle_deg"), "°", 1)],
            ["degenerate", dg.get("degenerate", "–")]]
    cv = d.get("conventions") or {}
    for hyp, r in (cv.get("axis_residual_deg") or {}).items():
        rows.append([f"rotation-axis misfit, {hyp}", fmt(r, "°", 3)])
    out.append(table(["", ""], rows, columns="(auto, auto)"))
    if cv.get("message"):
        out.append(escape(f"Convention check: {cv['message']}") + "\n\n")
    for w in dg.get("warnings") or []:
        out.append(escape(f"Warning: {w}.") + "\n\n")

    # ---- views: detections, outliers
    out.append("=== Views\n")
    dets = d.get("detections") or []
    bad = [x for x in dets if x.get("status") != "ok"]
    if bad:
        out.append(table(["image", "status", "corners", "reason"],
                         [[x["image"], x["status"], x["n_corners"], x["reason"]] for x in bad]))
    elif dets:
        out.append(escape(f"All {len(dets)} images show the whole board.") + "\n\n")
    outl = d.get("outliers") or []
    if outl:
        out.append(table(["pose left out", "why (screw congruence)"],
                         [[o["pose"], o["why"]] for o in outl], columns="(auto, 1fr)"))
    else:
        out.append(escape("No pose broke screw congruence (rotation angle and translation "
                          "along the screw axis of robot and camera motions agree).") + "\n\n")
    it = d.get("intrinsics")
    if it:
        out.append("=== Camera intrinsics\n")
        K = np.asarray(it["camera_matrix"], float)
        std = it.get("std") or {}
        rows = [[n, fmt(val, "px"), fmt(std.get(n), "px")] for n, val in
                (("fx", K[0, 0]), ("fy", K[1, 1]), ("cx", K[0, 2]), ("cy", K[1, 2]))]
        for n, val in zip(("k1", "k2", "p1", "p2", "k3"), it["dist_coeffs"]):
            rows.append([n, fmt(val, None, 5), fmt(std.get(n), None, 5)])
        out.append(table(["parameter", "value", "1σ"], rows))
        out.append(escape(
            f"{it['width']} x {it['height']} px, reprojection RMS {fmt(it.get('rms_px'), 'px')}; "
            f"corners cover {fmt(it.get('coverage_pct'), '%', 0)} of the image "
            f"(radially {fmt(it.get('radial_coverage_pct'), '%', 0)} of the half-diagonal)"
            + (f"; no corner in: {', '.join(it['empty_regions'])}" if it.get("empty_regions")
               else "") + ".") + "\n\n")
        for h in it.get("hurting") or []:
            out.append(escape(f"View {h['index']} hurts the calibration: {h['why']}.") + "\n\n")
        for w in it.get("warnings") or []:
            out.append(escape(f"Warning: {w}.") + "\n\n")
        out.append(image(cell, STEP, "coverage.png", width="90%", caption=FIGURES["coverage.png"]))
    out.append(image(cell, STEP, "detections.png", width="100%",
                     caption=FIGURES["detections.png"]))
    rec = d.get("next_views") or []
    if rec:
        out.append("=== Next view\n")
        out.append(escape("Candidate poses ranked by how much one more view there would shrink "
                          f"the uncertainty of {x_name}:") + "\n")
        out.append(table(["candidate", "information gain", "rotation 1σ after",
                          "translation 1σ after"],
                         [[r["candidate"], fmt(r["gain"], None, 3),
                           fmt(r["rotation_std_deg"], "°"), fmt(r["translation_std_mm"], "mm")]
                          for r in rec]))
    out.append(image(cell, STEP, "scene.png", width="60%", caption=FIGURES["scene.png"]))
    for w in d.get("warnings") or []:
        out.append(escape(f"Note: {w}.") + "\n\n")
    return Markup("".join(out))
