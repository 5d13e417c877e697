"""Report section of step 05_tcp_frames: the TCP, its checks, the frames and the chain budget.

Every number is taken from the step's result (``summary`` / ``data``) and formatted with
:func:`calibkit.report.fmt`, so the report shows exactly what result.json holds.
"""

from __future__ import annotations

import math

from calibkit.core.numbers import limit
from calibkit.report import Markup, escape, fmt, image, register_section, table, verdict

STEP = "05_tcp_frames"


def _deg(v):
    return None if v is None else math.degrees(v)


def _mm3(v):
    return fmt([None if x is None else x for x in v], "mm") if v is not None else "–"


@register_section(STEP)
def tcp_frames_section(cell, result) -> str:
    """typst markup of the TCP-and-frames section (see the module docstring)."""
    s, d = result.summary, result.data
    tcp = d.get("tcp") or {}
    tol = d.get("tolerances") or {}
    model = d.get("model") or {}
    out: list[str] = []
    out.append(escape(
        f"The tool centre point was taught by {s.get('n_touches', '?')} touches on one fixed "
        "point, "
        f"evaluated with the {model.get('source', s.get('model', '?'))} robot model"
        + (f" (positioning accuracy {fmt(model['accuracy_mm'], 'mm')} RMS)"
           if model.get("accuracy_mm") is not None else "")
        + (f"; orientation by the {tcp['orientation_method'].upper()} method"
           if tcp.get("orientation_method") else "") + "."))
    out.append("\n\n")

    # ---- the TCP
    out.append("=== Tool centre point (tcp2flange)\n")
    rows = [["position x, y, z", fmt(s.get("tcp_mm"), "mm"),
             fmt(s.get("tcp_std_mm"), "mm"), fmt(tcp.get("tcp_std_xyz_mm"), "mm")]]
    if s.get("tcp_rpy_deg") is not None:
        rows.append(["orientation roll, pitch, yaw", fmt(s.get("tcp_rpy_deg"), "°"),
                     fmt(s.get("tcp_rot_std_deg"), "°"), ""])
    out.append(table(["", "value", "1σ (radial)", "1σ per flange axis"], rows))
    geo = [["touches", fmt(s.get("n_touches"))],
           ["smallest / largest angle between touches",
            f"{fmt(s.get('min_angle_deg'), '°', 1)} / {fmt(tcp.get('max_angle_deg'), '°', 1)}"],
           ["condition number", fmt(s.get("condition_number"), None, 2)],
           ["noise gain (TCP σ per unit jog σ)", fmt(tcp.get("noise_gain"), None, 2)],
           ["touch σ from the residuals", fmt(tcp.get("sigma_mm"), "mm")],
           ["largest residual", fmt(s.get("max_residual_mm"), "mm")]]
    out.append(table(["Touch geometry", ""], geo, columns="(auto, auto)"))
    touches = tcp.get("touches") or {}
    if touches.get("touch"):
        trows = []
        for k, name in enumerate(touches["touch"]):
            trows.append([name, fmt(touches["dx_mm"][k], "mm"), fmt(touches["dy_mm"][k], "mm"),
                          fmt(touches["dz_mm"][k], "mm"), fmt(touches["residual_mm"][k], "mm"),
                          fmt(touches["loo_mm"][k], "mm"),
                          fmt(touches["nearest_touch_deg"][k], "°", 1), touches["flag"][k]])
        out.append(table(["touch", "dx", "dy", "dz", "|residual|", "leave-one-out",
                          "nearest touch", ""], trows))
    out.append("\n")
    v = d.get("verdicts") or {}
    if "tcp_position" in v:
        out.append(verdict(v["tcp_position"], f"TCP position uncertainty "
                           f"{fmt(s.get('tcp_std_mm'), 'mm')} (tolerance "
                           f"{limit(tol.get('tcp_tol_mm'), 'mm')}, 1σ)"))
    if "tcp_orientation" in v:
        out.append(verdict(v["tcp_orientation"], f"TCP orientation uncertainty "
                           f"{fmt(s.get('tcp_rot_std_deg'), '°')} (tolerance "
                           f"{limit(tol.get('tcp_tol_deg'), '°')}, 1σ)"))
    if "touches" in v:
        out.append(verdict(v["touches"], "touch set: "
                           + ("no warnings" if v["touches"] else "see the warnings below")))
    out.append(image(cell, STEP, "touches.png", width="60%",
                     caption="The touches: robot at each touch pose, the TCP frames and the "
                             "residual of each touch from the fixed point (magnified)."))

    # ---- checks
    out.append("=== Checks\n")
    crow = []
    if s.get("sweep_mm") is not None:
        crow.append(["rotate about the identified TCP: tip sweep", fmt(s["sweep_mm"], "mm")])
    if s.get("sweep_wrong_tcp_mm") is not None:
        wrong = (d.get("sweep_wrong") or {}).get("tcp_offset_mm")
        crow.append(["rotate about a deliberately wrong TCP: tip sweep"
                     + (f" ({fmt(wrong, 'mm')} off)" if wrong is not None else ""),
                     fmt(s["sweep_wrong_tcp_mm"], "mm")])
    cad = d.get("cad_check")
    if cad:
        crow.append(["CAD TCP: spread of its tips over the touches",
                     fmt(cad.get("spread_mm"), "mm")])
        if cad.get("offset_norm_mm") is not None:
            crow.append(["CAD TCP − taught TCP", f"{fmt(cad['offset_norm_mm'], 'mm')} "
                         f"({fmt(cad.get('offset_sigma'), None, 1)} σ)"])
    six = d.get("sixdof")
    if six:
        crow.append(["6-DoF target TCP − touched TCP", fmt(six.get("vs_touches_mm"), "mm")])
    if "tcp_error_mm" in s:
        crow.append(["virtual cell: TCP error vs the true TCP (as the model sees it)",
                     fmt(s["tcp_error_mm"], "mm")])
    if "tcp_rot_error_deg" in s:
        crow.append(["virtual cell: TCP orientation error", fmt(s["tcp_rot_error_deg"], "°")])
    if crow:
        out.append(table(["Check", "Result"], crow, columns="(1fr, auto)"))
    if "sweep" in v:
        out.append(verdict(v["sweep"], f"rotate-about-TCP sweep {fmt(s.get('sweep_mm'), 'mm')}"))
    if cad:
        out.append(verdict(bool(cad.get("ok")), f"CAD TCP touch-check (tolerance "
                           f"{fmt(cad.get('tol_mm'), 'mm')})"))
    out.append(image(cell, STEP, "sweep.png", width="80%",
                     caption="Rotate-about-TCP check: tip positions about their mean from above "
                             "(x–y) and the side (x–z), with the identified TCP and a "
                             "deliberately wrong one."))

    # ---- frames
    frames = d.get("frames") or {}
    if frames:
        out.append("=== Frames\n")
        frows = []
        for name, f in frames.items():
            frows.append([name, _mm3([x * 1e3 for x in f["xyz_m"]]),
                          fmt([_deg(x) for x in f["rpy_rad"]], "°", 3), fmt(f.get("std_mm"), "mm"),
                          fmt(f.get("std_deg"), "°"), f.get("method", "")])
        out.append(table(["frame", "origin x, y, z", "roll, pitch, yaw", "1σ", "1σ rot.",
                          "method"], frows))
        for key in ("base2world", "wobj2base"):
            if key in v:
                out.append(verdict(v[key], f"{key} uncertainty {fmt(frames[key]['std_mm'], 'mm')}"
                                   f" (tolerance {limit(tol.get('frame_tol_mm'), 'mm')})"))
    budget = d.get("budget")
    if budget and budget.get("link"):
        out.append("=== Error budget of the frame chain (at the TCP)\n")
        brows = [[budget["link"][k], fmt(budget["std_mm"][k], "mm"),
                  fmt(budget["share_pct"][k], "%")] for k in range(len(budget["link"]))]
        out.append(table(["link", "1σ at the TCP", "share of variance"], brows))
    port = d.get("portability")
    if port:
        out.append("=== Portability: the fixture moved, only the work object re-taught\n")
        first = (["on the original fixture", fmt(port.get("before_max_mm"), "mm")]
                 if port.get("before_max_mm") is not None else
                 ["how far the features moved (touched again)",
                  fmt(max(port.get("moved_mm") or [float("nan")]), "mm")])
        prow = [first,
                [f"fixture moved {fmt(port.get('shift_mm'), 'mm', 1)} and "
                 f"{fmt(port.get('angle_deg'), '°', 2)}, old work object",
                 fmt(port.get("not_reteached_max_mm"), "mm")],
                ["work object re-taught (3 touches)", fmt(port.get("reteached_max_mm"), "mm")]]
        out.append(table(["every taught point: largest landing error", ""], prow,
                         columns="(1fr, auto)"))
    warns = d.get("warnings") or []
    if warns:
        out.append("=== Warnings\n")
        out.append(Markup("".join(f"- {escape(w)}\n" for w in warns)))
    return "\n".join(str(x) for x in out)


# ---------------------------------------------------------------------------- figures and views
def touch_scene(model, q, fit, magnify: float = 500.0, title: str = "TCP touches"):
    """3D view of the touches: the robot at each touch (first opaque, others faint), the TCP
    frame at each touch, the fitted fixed point and the residual vectors (magnified).

    Parameters
    ----------
    model : KinematicModel or calibkit.steps.tcp_frames.ControllerModel
        The model the touches were evaluated with.
    q : (N, n) array
        Joint readings of the touches (the touches ``fit`` used).
    fit : calibkit.steps.tcp_frames.TcpResult

    Returns
    -------
    calibkit.viz.Scene
    """
    import numpy as np

    from calibkit import viz

    km = getattr(model, "model", model)
    flange = getattr(model, "flange2base", km.fk)
    q = np.atleast_2d(q)
    scene = viz.robot_scene(km, q[0], title=title)
    for k in range(1, len(q)):
        viz.add_robot(scene, km, q[k], name=f"touch{k + 1}", opacity=0.25, show_axes=False)
    P = flange(q) @ fit.tcp2flange
    for k, Pk in enumerate(P):
        viz.add_frame(scene, f"tcp/{fit.labels[k] if k < len(fit.labels) else k}", Pk,
                      scale=0.04)
    viz.add_points(scene, "fixed_point", fit.fixed_point[None], color="black", size=0.02)
    viz.add_error_vectors(scene, "residuals", np.repeat(fit.fixed_point[None], len(P), 0),
                          P[:, :3, 3], magnify=magnify)
    c = fit.fixed_point
    scene.set_camera(c + np.array([0.9, -0.9, 0.6]), target=c)
    return scene


def frames_scene(model, q, frames: dict, title: str = "Frame chain", scale: float = 0.15):
    """3D view of the frames (each a 4×4 pose in the robot base) with the robot at ``q``."""
    from calibkit import viz

    km = getattr(model, "model", model)
    scene = viz.robot_scene(km, q, title=title)
    for name, T in frames.items():
        viz.add_frame(scene, f"frames/{name}", T, scale=scale)
    scene.legend.append("frames: " + ", ".join(frames))
    return scene


def sweep_figure(sweep: dict, sweep_wrong: dict | None = None, title: str = "Rotate about TCP"):
    """Tip positions during the rotate-about-TCP check, about their mean (mm), seen from above
    and from the side; with a deliberately wrong TCP for comparison.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import numpy as np
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 3.4), dpi=120, layout="constrained")
    axs = fig.subplots(1, 2)
    sets = [("identified TCP", sweep, "#2ca02c")]
    if sweep_wrong is not None:
        sets.append(("wrong TCP", sweep_wrong, "#d62728"))
    for label, s, color in sets:
        P = np.asarray(s["points_mm"], float)
        P = P - P.mean(axis=0)
        for ax, (i, j, names) in zip(axs, [(0, 1, "xy"), (0, 2, "xz")]):
            ax.plot(P[:, i], P[:, j], "o", color=color, ms=4,
                    label=f"{label}: sweep {s['sweep_mm']:.3f} mm")
            ax.set_xlabel(f"{names[0]} [mm]")
            ax.set_ylabel(f"{names[1]} [mm]")
    for ax in axs:
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    from calibkit.plots import legend_outside, tidy_ticks

    for ax in axs:
        tidy_ticks(ax, 5)
    fig.suptitle(f"{title}: tip positions about their mean", fontsize=9)
    legend_outside(fig, axs[0], ncol=2)
    return fig


def rotate_check_view(run: dict, step_dir=None):
    """The rotate-about-TCP result of :func:`calibkit.steps.tcp_frames.step.run`: the sweep figure (saved as
    ``sweep.png`` in ``step_dir``) and a one-line summary; without a measurement, what to do."""
    sweep, wrong, fit = run.get("sweep"), run.get("sweep_wrong"), run["fit"]
    plan = run.get("plan")
    angle = plan.sweep_angle_deg if plan is not None else 20.0
    if sweep is None:
        return None, ("rotate-about-TCP not measured yet: run "
                      f"{run['rotate_plans']['fitted']} with a tracker SMR at the tip, then "
                      "import the measurement (--kind rotate_check --role fitted)")
    fig = sweep_figure(sweep, wrong)
    if step_dir is not None:
        fig.savefig(f"{step_dir}/sweep.png")
    text = f"sweep {sweep['sweep_mm']:.3f} mm with the identified TCP"
    if wrong is not None:
        text += (f", {wrong['sweep_mm']:.3f} mm with a TCP {wrong['tcp_offset_mm']:.2f} mm off")
    text += f" (expected from the TCP's own uncertainty: {fit.tip_effect_mm(angle):.3f} mm)"
    return fig, text


def portability_table(run: dict):
    """Per program point: how far the feature moved, the miss with the old and with the re-taught
    work object, mm (None without the touches after the move)."""
    import pandas as pd

    port = run.get("portability")
    if port is None:
        return None
    keys = [k for k in ("before_mm", "moved_mm", "not_reteached_mm", "reteached_mm") if k in port]
    return pd.DataFrame({k: port[k] for k in keys}).round(3)


def orientation_and_cad(run: dict):
    """The taught TCP orientation (XYZ+X+Z) and the drawing's TCP checked against the touches, as
    one table (pandas Series)."""
    import pandas as pd

    o, cad = run.get("orientation"), run["cad_check"]
    rows = {}
    if o is not None:
        rows.update({"orientation rpy_deg": o.rpy_deg.round(4), "orientation 1 sigma_deg":
                     round(o.std_deg, 4), "X-Z non-orthogonality_deg":
                     round(o.info["non_orthogonality_deg"], 4)})
    else:
        rows["orientation"] = "not taught (no orientation jogs)"
    rows["drawing TCP_mm"] = run["cad_xyz_mm"]
    rows.update({f"drawing {k}": v for k, v in cad.items() if k != "tips_mm"})
    return pd.Series(rows, dtype=object)
