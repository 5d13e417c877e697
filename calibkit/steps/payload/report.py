"""Payload step (06): report section, figures and the animated trajectory view.

The figures are written into ``steps/06_payload/`` by :func:`save_figures` (the notebook calls
it) and included in the PDF by :func:`payload_section`; every number in the section comes from
the step's ``result.json`` (summary and data written from :meth:`PayloadResult.summary` /
:func:`calibkit.steps.payload.step_record`).
"""

from __future__ import annotations

import numpy as np

from calibkit.core.numbers import limit
from calibkit.report import Markup, code, escape, fmt, image, register_section, table, verdict

__all__ = ["payload_section", "plot_trajectory", "plot_torque_fit", "plot_deflection",
           "trajectory_scene", "save_figures", "FIGURES"]

STEP = "06_payload"
#: Figure files of the step, as written by :func:`save_figures`.
FIGURES = {"trajectory": "trajectory.png", "torque_fit": "torque_fit.png",
           "deflection": "deflection.png", "scene": "trajectory_scene.png"}
#: Captions of the figures in the report.
CAPTIONS = {"trajectory": "The excitation trajectory: joint positions, velocities and "
                          "accelerations over time.",
            "torque_fit": "Measured against predicted payload torques per joint (first 30 s); "
                          "the residual σ of each joint at its lower right.",
            "deflection": "Tool sag of the real payload per pose, and what a wrongly declared "
                          "payload would leave uncompensated."}


# ---------------------------------------------------------------------- figures
def plot_trajectory(trajectory, limits=None, joint_names=None, n: int | None = None,
                    title: str | None = None):
    """Positions, velocities and accelerations of an excitation trajectory over one period
    (a designed :class:`~calibkit.steps.payload.excitation.FourierTrajectory`, or the trajectory in a log:
    :func:`calibkit.steps.payload.logged_trajectory`, over its whole duration).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    n = n or max(400, int(40 * trajectory.period_s))
    t = np.linspace(0.0, trajectory.period_s, n)
    q, qd, qdd = trajectory.evaluate(t)
    names = joint_names or [f"joint {j + 1}" for j in range(q.shape[1])]
    fig = Figure(figsize=(8.0, 6.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for ax, y, label, lim in ((axes[0], np.degrees(q), "position (°)", None),
                              (axes[1], np.degrees(qd), "velocity (°/s)", "max_velocity"),
                              (axes[2], np.degrees(qdd), "acceleration (°/s²)",
                               "max_acceleration")):
        for j in range(y.shape[1]):
            line, = ax.plot(t, y[:, j], lw=1.2, label=names[j])
            if limits is not None and lim is not None:
                v = np.degrees(getattr(limits, lim)[j])
                ax.axhline(v, color=line.get_color(), lw=0.6, ls=":")
                ax.axhline(-v, color=line.get_color(), lw=0.6, ls=":")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    from calibkit.plots import legend_outside

    legend_outside(fig, axes[0], ncol=6)
    if hasattr(trajectory, "harmonics"):
        axes[-1].set_xlabel(f"time (s), one period of {trajectory.period_s:.3g} s "
                            f"(run {trajectory.periods}×)")
        title = title or (f"Excitation trajectory: {trajectory.harmonics} harmonics of "
                          f"{trajectory.base_frequency_hz:.3g} Hz (dotted: limits)")
    else:
        axes[-1].set_xlabel("time (s) from the log's first row")
    fig.suptitle(title or "Trajectory")
    from calibkit.plots import for_a4

    return for_a4(fig)


def plot_torque_fit(result, seconds: float | None = 30.0):
    """Measured vs predicted regressed torques per joint (payload + friction model).

    ``result`` is a :class:`calibkit.steps.payload.PayloadResult`; ``seconds`` limits the time span
    shown (None: all).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    fit = result.fit
    t, y, yh, yp = fit["t"], fit["measured"], fit["predicted"], fit["payload"]
    sel = t <= (t[0] + seconds) if seconds is not None else np.ones_like(t, bool)
    n = y.shape[1]
    fig = Figure(figsize=(8.0, 1.5 * n + 0.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True))
    what = ("loaded − unloaded" if result.method == "difference"
            else "measured − nominal robot dynamics")
    for j, ax in enumerate(axes):
        ax.plot(t[sel], y[sel, j], ".", ms=2, color="0.45", label=what)
        ax.plot(t[sel], yp[sel, j], "--", lw=0.9, color="C1", label="payload part")
        ax.plot(t[sel], yh[sel, j], "-", lw=0.9, color="C0", label="payload + friction model")
        ax.set_ylabel(f"{result.joint_names[j]}\n(N·m)", fontsize=7)
        ax.text(0.995, 0.05, f"residual σ {result.sigma[j]:.3g} N·m", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=7)
        ax.grid(alpha=0.3)
    from calibkit.plots import legend_outside

    legend_outside(fig, axes[0], ncol=3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"Torque fit ({result.method} method)")
    from calibkit.plots import for_a4

    return for_a4(fig)


def plot_deflection(effect: dict, title: str = "Wrongly declared payload"):
    """Tool error per pose when the controller compensates the sag with a wrong payload."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 3.0), layout="constrained")
    ax = fig.subplots()
    k = np.arange(effect["error_mm"].size)
    ax.bar(k - 0.2, effect["deflection_mm"], 0.4, label="sag of the real payload")
    ax.bar(k + 0.2, effect["error_mm"], 0.4, label="left uncompensated (wrong declaration)")
    ax.set_xlabel("pose")
    ax.set_ylabel("tool position (mm)")
    from calibkit.plots import legend_outside

    legend_outside(fig, ax, ncol=2)
    ax.grid(alpha=0.3, axis="y")
    ax.set_title(title, fontsize=10)
    from calibkit.plots import for_a4

    return for_a4(fig)


def trajectory_scene(model, trajectory, n_frames: int = 120, title: str | None = None):
    """An animated meshcat scene of the robot running one period of the trajectory.

    Each rigid body (the links between joint frames, the joint axes, the flange) is drawn at
    the start pose under its own group node, and a meshcat animation moves each group by
    ``frame_k(q(t)) · frame_k(q(0))⁻¹``; the flange path is drawn as points. Press *play* in
    the viewer's Animations menu (it plays once when the page opens).

    Returns
    -------
    calibkit.viz.Scene
    """
    from calibkit import viz
    from calibkit.viz import AXIS_COLOR, LINK_COLOR, TOOL_COLOR, add_cylinder, add_frame

    import meshcat.animation as mca

    scene = viz.Scene(title or f"{model.name}: excitation trajectory", height=480)
    q0 = trajectory.start
    F0 = model.joint_frames(q0[None])[0]
    n = F0.shape[0] - 2
    origins = F0[:, :3, 3]
    extent = float(np.max(np.linalg.norm(origins - origins[0], axis=1)))
    r = max(0.025 * extent, 0.005)
    # body k holds what is rigid with frame k: link k+1 legs and axis k+1 (frame k+1 turns about
    # its own z, so its origin and axis do not depend on q_{k+1}); body n holds the flange
    for i in range(1, n + 1):
        o_prev, o_i, z_i = origins[i - 1], origins[i], F0[i, :3, 2]
        m = o_i - ((o_i - o_prev) @ z_i) * z_i
        for k, (a, b) in enumerate(((o_prev, m), (m, o_i))):
            if np.linalg.norm(b - a) > 1e-4:
                add_cylinder(scene, f"traj/body{i - 1}/link{i}_{'ad'[k]}", a, b, r,
                                  LINK_COLOR, 1.0)
        add_cylinder(scene, f"traj/body{i - 1}/axis{i}", o_i - 1.6 * r * z_i,
                          o_i + 1.6 * r * z_i, 1.35 * r, AXIS_COLOR, 1.0)
    if np.linalg.norm(origins[n + 1] - origins[n]) > 1e-4:
        add_cylinder(scene, f"traj/body{n}/tool_offset", origins[n], origins[n + 1],
                          0.5 * r, TOOL_COLOR, 1.0)
    add_frame(scene, f"traj/body{n}/tool_frame", F0[n + 1], scale=max(4 * r, 0.05))
    add_frame(scene, "traj/base_frame", F0[0], scale=max(4 * r, 0.05))
    t = np.linspace(0.0, trajectory.period_s, n_frames + 1)
    q = trajectory.evaluate(t)[0]
    F = model.joint_frames(q)
    viz.add_points(scene, "traj/flange_path", F[:, -1, :3, 3], color="orange", size=0.008)
    fps = max(1, int(round(n_frames / trajectory.period_s)))
    anim = mca.Animation(default_framerate=fps)
    inv0 = [np.linalg.inv(F0[k]) for k in range(n + 1)]
    for f in range(t.size):
        with anim.at_frame(scene.vis, f) as frame:
            for k in range(1, n + 1):  # body 0 (the base) does not move
                frame[f"traj/body{k}"].set_transform(F[f, k] @ inv0[k])
    scene.vis.set_animation(anim, play=True, repetitions=1)
    pts = origins
    target = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    size = max(float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))), 0.3)
    scene.set_camera(target + 1.4 * size * np.array([1.0, -1.0, 0.5]) / 1.5, target=target)
    scene.legend = [f"{trajectory.period_s:.3g} s period, flange path in orange"]
    return scene


def save_figures(cell, result=None, design=None, effect=None, model=None,
                 trajectory=None) -> dict:
    """Write the step's figures as PNG into ``steps/06_payload/``; returns {key: path}.

    ``trajectory``: the trajectory in the logs (:func:`calibkit.steps.payload.logged_trajectory`),
    shown instead of a ``design`` (what ran, not what was planned)."""
    d = cell.step_dir(STEP)
    out = {}
    if trajectory is not None:
        cond = f", condition number {result.condition_number:.3g}" if result is not None else ""
        fig = plot_trajectory(trajectory, None, list(model.joint_names) if model is not None
                              else None, title=f"Trajectory in the loaded log: "
                              f"{trajectory.duration_s:.0f} s{cond}")
        fig.savefig(d / FIGURES["trajectory"], dpi=110)
        out["trajectory"] = d / FIGURES["trajectory"]
        if model is not None:
            trajectory_scene(model, trajectory, n_frames=24).save_png(d / FIGURES["scene"])
            out["scene"] = d / FIGURES["scene"]
    elif design is not None:
        names = list(model.joint_names) if model is not None else None
        fig = plot_trajectory(design.trajectory, design.limits, names)
        fig.savefig(d / FIGURES["trajectory"], dpi=110)
        out["trajectory"] = d / FIGURES["trajectory"]
        if model is not None:
            sc = trajectory_scene(model, design.trajectory, n_frames=24)
            sc.save_png(d / FIGURES["scene"])
            out["scene"] = d / FIGURES["scene"]
    if result is not None:
        plot_torque_fit(result).savefig(d / FIGURES["torque_fit"], dpi=110)
        out["torque_fit"] = d / FIGURES["torque_fit"]
    if effect is not None:
        plot_deflection(effect).savefig(d / FIGURES["deflection"], dpi=110)
        out["deflection"] = d / FIGURES["deflection"]
    return out


# ---------------------------------------------------------------------- report section
_LABELS = {"mass": ("mass", "kg", 1.0, 4), "com_x": ("CoM x", "mm", 1e3, 2),
           "com_y": ("CoM y", "mm", 1e3, 2), "com_z": ("CoM z", "mm", 1e3, 2),
           "Ixx": ("Ixx (about CoM)", "kg·m²", 1.0, 5), "Iyy": ("Iyy", "kg·m²", 1.0, 5),
           "Izz": ("Izz", "kg·m²", 1.0, 5), "Ixy": ("Ixy", "kg·m²", 1.0, 5),
           "Ixz": ("Ixz", "kg·m²", 1.0, 5), "Iyz": ("Iyz", "kg·m²", 1.0, 5)}


def _param_rows(data: dict):
    p = data.get("params") or {}
    mass, com = p.get("mass_kg"), p.get("com_m") or [None] * 3
    I = p.get("inertia_kgm2") or [[None] * 3] * 3
    values = {"mass": mass, "com_x": com[0], "com_y": com[1], "com_z": com[2],
              "Ixx": I[0][0], "Iyy": I[1][1], "Izz": I[2][2], "Ixy": I[0][1], "Ixz": I[0][2],
              "Iyz": I[1][2]}
    std, status = data.get("std") or {}, data.get("status") or {}
    rows = []
    for key, (label, unit, scale, digits) in _LABELS.items():
        v, s = values.get(key), std.get(key)
        from calibkit.core.numbers import undetermined

        val = None if v is None else v * scale
        sd = None if s is None else s * scale
        st = status.get(key, "–")
        if undetermined(sd, val) and st == "identified":
            st = "not determined (σ > value)"
        rows.append((label, fmt(val, unit, digits, std=sd), st))
    return rows


def payload_section(cell, result) -> Markup:
    """Typst markup of the payload step: parameters with uncertainties, consistency, the
    controller formats, the F/T cross-check and the figures."""
    s, d = result.summary, result.data
    out = []
    method = {"difference": "loaded minus unloaded run of the same trajectory",
              "known": "nominal robot dynamics subtracted"}.get(s.get("method"), s.get("method"))
    intro = (f"Payload identified from joint torques along an excitation trajectory "
             f"({method}); kinematics: {d.get('model_source', 'nominal model')}. "
             "Parameters at the flange; inertia about the centre of mass in flange axes; "
             "uncertainties are 1σ from the torque noise (they do not include kinematic "
             "model errors).")
    out.append(f"{escape(intro)}\n\n")
    if d.get("params"):
        out.append(table(["Parameter", "Value ± 1σ", "Status"], _param_rows(d),
                         columns="(auto, auto, 1fr)"))
    tol = cell.tolerances.get("payload_mass_tol_kg")
    m_std = s.get("mass_std_kg")
    if tol is not None and m_std is not None:
        out.append(verdict(m_std <= tol, f"Mass uncertainty {fmt(m_std, 'kg', 4)} "
                                         f"(tolerance {limit(tol, 'kg')})."))
    if "physically_consistent" in s:
        cons = d.get("consistency") or {}
        out.append(verdict(bool(s["physically_consistent"]),
                           "Physically consistent (m > 0, positive-definite inertia, triangle "
                           "inequalities; pseudo-inertia min. eigenvalue "
                           f"{fmt(cons.get('pseudo_inertia_min_eig'), None, 6)}), enforced in "
                           "the solve by a log-Cholesky parametrisation. The unconstrained "
                           "least-squares estimate was "
                           + ("consistent too." if s.get("unconstrained_consistent")
                              else "NOT consistent.")))
    if s.get("not_excited"):
        out.append(escape("Not excited by this trajectory (values are a prior, not "
                          "measurements): " + ", ".join(s["not_excited"]) + ".") + "\n\n")
    if s.get("poorly_excited"):
        out.append(escape("Poorly excited (large uncertainty): "
                          + ", ".join(s["poorly_excited"]) + ".") + "\n\n")
    ts = d.get("trajectory_summary") or {}
    prog = (d.get("programme") or {}).get("summary") or {}
    rows = [("Excitation (the loaded log)", f"{fmt(s.get('trajectory_s'), 's', 0)} at "
             f"{fmt(ts.get('sample_rate_hz'), 'Hz', 0)}, condition number "
             f"{fmt(s.get('condition_number'), None, 1)} (from the logs)"),
            ("Programme designed by the step", f"preset {prog['preset']}, "
             f"{fmt(prog.get('duration_s'), 's', 0)}" if prog else "none (logs of another "
             "excitation, analysed as recorded)"),
            ("Torque constants", str(d.get("torque_constants_source", "–"))),
            ("Equations used", fmt(s.get("n_rows"))),
            ("Torque residual RMS", fmt(s.get("residual_rms_Nm"), "N·m", 3))]
    out.append(table(["", ""], rows, columns="(auto, 1fr)"))
    fm = d.get("formats") or {}
    if fm:
        out.append("*Controller formats*\n\n")
        k, a, u = fm.get("kuka", {}), fm.get("abb", {}), fm.get("ur", {})
        out.append(table(["Controller", "Declaration"],
                         [("KUKA load data (FLANGE)", code(k.get("text", "–"))),
                          ("ABB loaddata (tool0)", code(a.get("text", "–"))),
                          ("UR (tool flange)", code(u.get("text", "–"))),
                          ("URDF tool link", code(fm.get("urdf", "–")))],
                         columns="(auto, 1fr)"))
    ft = d.get("ft")
    if ft:
        out.append("*Cross-check with the wrist F/T sensor (static poses)*\n\n")
        com_ft = ft.get("ft_com_mm") or [None] * 3
        com_tq = s.get("com_mm") or [None] * 3
        out.append(table(["", "joint torques", "F/T sensor"],
                         [("mass", fmt(s.get("mass_kg"), "kg", 4), fmt(ft.get("ft_mass_kg"),
                                                                       "kg", 4)),
                          ("CoM (mm)", fmt(com_tq, None, 2), fmt(com_ft, None, 2)),
                          ("poses / condition (force, torque)", "–",
                           f"{ft.get('ft_n_poses')} / {fmt(ft.get('ft_condition_force'), None, 2)}"
                           f", {fmt(ft.get('ft_condition_torque'), None, 2)}"),
                          ("gravity directions span", "–",
                           fmt(ft.get("ft_gravity_spread_deg"), "°", 1))],
                         columns="(auto, auto, auto)"))
    de = d.get("deflection")
    if de:
        out.append(escape(
            f"A payload declared as {fmt(de.get('declared_mass_kg'), 'kg', 2)} at "
            f"{fmt(de.get('declared_com_mm'), 'mm', 0)} instead of the identified one leaves "
            f"up to {fmt(de.get('max_error_mm'), 'mm', 3)} of tool deflection uncompensated "
            f"(compliance: {de.get('compliance_source', 'typical')}).") + "\n\n")
    for key in ("trajectory", "torque_fit", "deflection"):
        if (cell.path / "steps" / STEP / FIGURES[key]).is_file():
            out.append(image(cell, STEP, FIGURES[key], width="100%", caption=CAPTIONS[key]))
    for w in (d.get("warnings") or [])[:6]:
        out.append(escape("Note: " + w) + "\n\n")
    return Markup("\n".join(out))


register_section(STEP)(payload_section)
