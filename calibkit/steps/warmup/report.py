"""Report section of step 02_warmup: drift of the reference poses, fitted model, verdict."""

from __future__ import annotations

from calibkit.core.numbers import limit
from calibkit.report import Markup, escape, fmt, image, register_section, table, verdict

_MODEL_NAMES = {"first_order": "first order in time", "linear_temperature":
                "linear in temperature", "constant": "no drift"}


@register_section("02_warmup")
def warmup_section(cell, result) -> str:
    """Typst markup of the warm-up result (numbers exactly as stored in result.json)."""
    s, d = result.summary, result.data
    method = d.get("method") or "reference poses"
    out = ["The tracker measured the reference pose(s) while the robot ran its warm-up "
           "program; the displacement from the first sample is fitted per axis."
           + ("" if method == "reference poses" else f" Series from: {escape(method)}.")
           + "\n"]
    out.append(table(["Quantity", "Value"], [
        ["Series length", fmt(s.get("series_length_min"), "min")],
        ["Total drift over the series", fmt(s.get("total_drift_mm"), "mm")],
        ["Model chosen (by residuals)", _MODEL_NAMES.get(s.get("model"), s.get("model"))],
        ["Time constant τ", fmt(s.get("time_constant_min"), "min",
                                std=s.get("time_constant_std_min"))],
        ["Remaining drift", f"{fmt(s.get('remaining_drift_mm'), 'mm')} (tolerance "
                            f"{limit(s.get('drift_tol_mm'), 'mm')})"],
        ["Drift rate", f"{fmt(s.get('drift_rate_per_min_mm'), 'mm', 4)}/min (tolerance "
                       f"{limit(s.get('rate_tol_per_min_mm'), 'mm')}/min)"],
        ["Time to warm from a cold start", fmt(s.get("time_to_warm_min"), "min")],
        ["Observed drift rate (end of series)",
         f"{fmt(s.get('observed_rate_per_min_mm'), 'mm', 4)}/min"],
        ["Temperature time constant", fmt(s.get("temperature_time_constant_min"), "min")],
    ], columns="(auto, auto)"))
    models = d.get("models") or []
    if models:
        out.append(table(["Model", "Parameters", "RMS residual", "AIC", ""],
                         [[_MODEL_NAMES.get(m["model"], m["model"]), str(m["n_params"]),
                           fmt(m["rms_um"], "µm"), fmt(m["aic"], None, 1),
                           "chosen" if m["chosen"] else ""] for m in models]))
    per_axis = d.get("per_axis") or []
    if per_axis:
        out.append("Per pose and axis (an uncertainty larger than its value means the series "
                   "does not determine that axis's drift: it barely moved):\n")
        out.append(table(["Pose", "Axis", "Amplitude ± 1σ", "τ (own fit) ± 1σ", "RMS"],
                         [[str(r["pose"]), r["axis"],
                           fmt(r["amplitude_mm"], "mm", std=r.get("amplitude_std_mm")),
                           fmt(r["tau_min"], "min", std=r.get("tau_std_min")),
                           fmt(r["rms_um"], "µm")] for r in per_axis]))
    out.append(image(cell, "02_warmup", "drift.png", width="100%",
                     caption="Warm-up drift of the reference pose(s) per tracker axis with the "
                             "fitted model (left) and its magnitude with the temperature (right)."))
    out.append(verdict(bool(s.get("warm")), "robot warm" if s.get("warm") else "robot not warm"))
    if d.get("recommendation"):
        out.append(Markup(f"{escape(d['recommendation'])}\n"))
    for w in d.get("warnings") or []:
        out.append(Markup(f"- {escape(w)}\n"))
    for a in d.get("assumptions") or []:
        out.append(Markup(f"- assumed: {escape(a)}\n"))
    return Markup("\n".join(out))
