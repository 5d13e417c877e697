"""Report section of step 01_master: reference marks, circle-point analysis, zero shifts."""

from __future__ import annotations

from calibkit.core.numbers import limit
from calibkit.report import Markup, fmt, image, register_section, table, verdict


def _num(v, unit=None, digits=None):
    return fmt(v, unit, digits)


@register_section("01_master")
def master_section(cell, result) -> str:
    """Typst markup of the mastering result (numbers exactly as stored in result.json)."""
    s, d = result.summary, result.data
    out = []
    tol = d.get("tol_deg", cell.tolerances.get("mastering_tol_deg"))
    marks = d.get("marks")
    if marks:
        after = {r["joint"]: r for r in d.get("marks_after_correction") or []}
        applied = d.get("corrections_rad") or [0.0] * len(marks)
        out.append(f"== Reference marks\nEach joint jogged to its reference mark; the "
                   f"correction is reference − reading, its effect at the tool "
                   f"|correction| × lever arm. Tolerance {limit(tol, '°')}.\n")
        rows = []
        for k, r in enumerate(marks):
            a = after.get(r["joint"])
            shown = r["correction_deg"] if r["type"] == "revolute" else r["correction_mm"]
            unit = "°" if r["type"] == "revolute" else "mm"
            res = None if a is None else (a["correction_deg"] if r["type"] == "revolute"
                                          else a["correction_mm"])
            rows.append([r["joint"], _num(shown, unit), _num(r["lever_arm_m"] * 1e3, "mm", 0),
                         _num(r["tool_effect_mm"], "mm"),
                         "ok" if r["ok"] else "OUT", "yes" if applied[k] else "no",
                         _num(res, unit) if a is not None else "–"])
        out.append(table(["Joint", "Zero error as found", "Lever arm", "Tool effect", "Verdict",
                          "Corrected", "After correction"], rows))
        ok = bool(s.get("mastered"))
        text = (f"largest zero error {fmt(s.get('max_zero_error_deg'), '°')} as found"
                + (f", {fmt(s.get('residual_zero_error_deg'), '°')} after correcting "
                   f"{s.get('joints_corrected', 0)} joint(s)"
                   if s.get("residual_zero_error_deg") is not None else ""))
        out.append(verdict(ok, text))
    cp = d.get("circle_point")
    if cp:
        out.append("== Circle-point analysis\nEach joint swept alone while the tracker measured "
                   "the SMR: plane, centre and radius of each circle (least squares), the axis "
                   "line of each joint in the tracker frame.\n")
        rows = []
        for r in cp["axes"]:
            travel = (fmt(r.get("arc_deg"), "°", 1) if r["type"] == "revolute"
                      else fmt(r.get("travel_mm"), "mm", 1))
            rows.append([r["joint"], fmt(r.get("radius_mm"), "mm", 1), travel,
                         str(r.get("n_points")), fmt(r.get("rms_mm") * 1e3, "µm"),
                         fmt(r.get("direction_std_deg"), "°"),
                         fmt(r.get("centre_std_mm"), "mm")])
        out.append(table(["Joint", "Radius", "Sweep", "Points", "Circle RMS",
                          "Axis σ (direction)", "Axis σ (position)"], rows))
        if cp.get("consecutive"):
            rows = [[r["pair"], fmt(r["angle_deg"], "°"), fmt(r["common_normal_mm"], "mm"),
                     "parallel" if r["parallel"] else ""] for r in cp["consecutive"]]
            out.append(table(["Axes", "Angle between", "Common normal", ""], rows))
        out.append(image(cell, "01_master", "circles.png", width="100%",
                           caption="Each joint's sweep on its fitted circle (left) and the circle"
                                   " residuals, radial and axial, against the joint travel "
                                   "(right)."))
        for w in cp.get("warnings") or []:
            out.append(Markup(f"- {_esc(w)}\n"))
    nc = d.get("nominal_comparison")
    if nc:
        out.append("== Measured axes against the nominal model\nAfter a best-fit registration "
                   "of the measured axis lines onto the nominal ones. θ error: measured − "
                   "nominal θ offset of the joints between two axes (zero error plus link "
                   "geometry); the first and last joint's zeros are not observable from axis "
                   "lines (reference marks).\n")
        rows = [[r["joint"], fmt(r["axis_direction_error_deg"], "°"),
                 fmt(r.get("axis_position_error_mm"), "mm"), fmt(r.get("theta_error_deg"), "°"),
                 fmt(r.get("zero_effect_mm"), "mm"), r.get("flag") or "ok"]
                for r in nc["table"]]
        out.append(table(["Joint", "Axis tilt", "Axis offset", "θ error", "Effect at tool",
                          "Flag"], rows))
    zs = d.get("zero_shifts")
    if zs:
        svc = d.get("after_service") or {}
        out.append("== Zero changes since the previous mastering\nThe same sweeps measured "
                   "again (tracker not moved); the change of each joint's zero fitted from the "
                   "SMR displacements.\n")
        rows = []
        for r in zs["table"]:
            shown = (fmt(r.get("shift_deg"), "°") if r["type"] == "revolute"
                     else fmt(r.get("shift_mm"), "mm"))
            std = r.get("std_rad")
            std_s = (fmt(None if std is None else std * 57.29577951308232, "°")
                     if r["type"] == "revolute" else fmt(None if std is None else std * 1e3, "mm"))
            rows.append([r["joint"], shown, std_s, fmt(r["tool_effect_mm"], "mm"),
                         "CHANGED" if r["significant"] else ""])
        out.append(table(["Joint", "Zero change", "1σ", "Effect at SMR", ""], rows))
        ok = bool(zs.get("consistent"))
        out.append(verdict(ok, f"fit residual {fmt(zs['residual_rms_mm'], 'mm')} against "
                               f"{fmt(zs['expected_rms_mm'], 'mm')} expected from tracker noise"
                               + ("" if ok else ": something besides the zeros moved")))
        if svc:
            out.append(Markup(f"After service: {_esc(svc.get('text', ''))}\n"))
    if not out:
        return Markup("_This mastering result recorded no measurements._\n")
    return Markup("\n".join(out))


def _esc(text):
    from calibkit.report import escape
    return escape(text)
