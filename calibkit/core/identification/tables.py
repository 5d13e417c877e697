"""Plain-text tables of identification reports (the CLI's output)."""

from __future__ import annotations

from calibkit.core.identification.levels import not_selected


def format_table(report: dict) -> str:
    """Plain-text table of :func:`identify_and_evaluate`'s report (mm)."""
    n_press = len(not_selected(report["removed"]))
    lines = [f"level {report['level']}: {report['n_params']} parameters estimated, "
             f"{len(report['removed']) - n_press} removed as unobservable, "
             + (f"{n_press} not worth fitting (PRESS), " if n_press else "")
             + f"condition number "
             f"{report['condition_number']:.1f}, solve {report['solve_seconds'] * 1e3:.1f} ms "
             f"({report['iterations']} evaluations)"]
    lines.append(f"{'set':<44}{'role':<12}{'n':>5}{'nominal rms':>13}{'rms':>9}{'mean':>9}"
                 f"{'max':>9}")
    for name, s in report["sets"].items():
        nom = report.get("nominal_sets", {}).get(name, {})
        lines.append(f"{name[-44:]:<44}{s['role']:<12}{s['n']:>5}{nom.get('rms_mm', float('nan')):>13.3f}"
                     f"{s['rms_mm']:>9.3f}{s['mean_mm']:>9.3f}{s['max_mm']:>9.3f}")
        if "rms_mm_all_points" in s:
            lines.append(f"{'':<44}{'all points':<12}{'':>5}"
                         f"{nom.get('rms_mm_all_points', float('nan')):>13.3f}"
                         f"{s['rms_mm_all_points']:>9.3f}")
    shares = report.get("data_share") or {}
    if shares:
        v = sorted(shares.values())
        mostly_prior = [nm for nm, sh in shares.items() if sh < 0.5]
        pri = report.get("priors") or {}
        scale = pri.get("scale", 1.0)
        lines.append(f"tolerance priors (x{scale:g}"
                     + (", scale of highest evidence" if pri.get("scale_chosen_by") else "")
                     + f"): data share (1 − σ²_post/σ²_prior) median "
                     f"{v[len(v) // 2]:.2f}, min {v[0]:.2f}; {len(mostly_prior)} of {len(v)} "
                     "parameters mostly from the prior (share < 0.5)"
                     + (": " + ", ".join(mostly_prior[:8]) + (" …" if len(mostly_prior) > 8
                                                              else "") if mostly_prior else ""))
    for w in report.get("warnings", []):
        lines.append(f"warning: {w}")
    out = report.get("outliers") or []
    if out:  # named here, not only in the JSON
        lines.append(f"outliers ({len(out)} poses; pose id: residual mm): " + ", ".join(
            f"{o['pose']}: {o['residual_mm']:.2f}" for o in out[:20]) + (" …" if len(out) > 20 else ""))
    return "\n".join(lines)


def format_summary(reports: dict) -> str:
    """One line per level of several :func:`identify_and_evaluate` reports: parameters, RMS of
    every set (mm) and solve time, side by side."""
    first = next(iter(reports.values()))
    sets = list(first["sets"])
    wd = min(max(len(nm) for nm in sets) + 2, 42)
    head = f"{'level':<17}{'params':>7}" + "".join(f"{nm[-(wd - 2):]:>{wd}}" for nm in sets) + \
        f"{'solve ms':>10}"
    lines = [head]
    nominal = first.get("nominal_sets", {})
    lines.append(f"{'nominal':<17}{'':>7}" + "".join(
        f"{nominal.get(nm, {}).get('rms_mm', float('nan')):>{wd}.3f}" for nm in sets))
    for level, rep in reports.items():
        lines.append(f"{level:<17}{rep['n_params']:>7d}" + "".join(
            f"{rep['sets'][nm]['rms_mm']:>{wd}.3f}" for nm in sets)
            + f"{rep['solve_seconds'] * 1e3:>10.1f}")
    return "\n".join(lines)
