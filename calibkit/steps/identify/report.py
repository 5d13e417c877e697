"""Report sections of the Collect (03) and Identify (04) steps."""

from __future__ import annotations

from calibkit.core.identification import describe_param
from calibkit.core.numbers import limit
from calibkit.report import (Markup, escape, fmt, generic_section, image, register_section,
                             table, verdict)


@register_section("03_collect")
def collect_section(cell, result) -> Markup:
    s, d = result.summary, result.data
    out = [f"Poses measured for fitting: {fmt(s.get('n_train'))}, held out for validation: "
           f"{fmt(s.get('n_validation'))}. Raw files (kept as received): "]
    out.append(escape(", ".join(d.get("raw", {}).values())) + ".\n\n")
    if "forecast_rms_mm" in s:
        out.append(f"Accuracy forecast of the plan (before measuring): RMS "
                   f"{fmt(s['forecast_rms_mm'], 'mm')}.\n\n")
    rows = [(role, r["pose_id"], r["reason"]) for role, rs in d.get("excluded", {}).items()
            for r in rs]
    if rows:
        out.append("Poses excluded by cleaning (kept in the raw data):\n\n")
        out.append(table(["Set", "Pose", "Reason"], rows[:40], columns="(auto, auto, 1fr)"))
    else:
        out.append("Cleaning excluded no pose.\n")
    return Markup("".join(out))


@register_section("04_identify")
def identify_section(cell, result) -> Markup:
    s, d = result.summary, result.data
    if "level" not in s:  # a result written by something else than steps.identify.step.write
        return generic_section(cell, result)
    out = [f"Chosen level: *{escape(s['level'])}* ({fmt(s['n_params'])} parameters estimated, "
           f"condition number {fmt(s['condition_number'], digits=1)}), chosen by cross-validation "
           "on the training poses; the validation poses were not used to fit or to choose.\n\n"]
    rows = [(r["level"], fmt(r["params"]), fmt(r["train_rms_mm"], "mm"),
             fmt(r.get("cv_rms_mm"), "mm"), fmt(r["validation_rms_mm"], "mm"),
             fmt(r["validation_max_mm"], "mm")) for r in d.get("levels", [])]
    out.append(table(["Level", "Parameters", "Train RMS", "CV RMS", "Validation RMS",
                      "Validation max"], rows))
    nv, v = d.get("nominal_validation", {}), d.get("validation", {})
    out.append("\n")
    out.append(table(["Hold-out poses", "n", "RMS", "Mean", "Max"], [
        ("nominal model", fmt(nv.get("n")), fmt(nv.get("rms_mm"), "mm"), fmt(nv.get("mean_mm"), "mm"),
         fmt(nv.get("max_mm"), "mm")),
        ("calibrated", fmt(v.get("n")), fmt(v.get("rms_mm"), "mm"), fmt(v.get("mean_mm"), "mm"),
         fmt(v.get("max_mm"), "mm"))]))
    out.append("\n")
    out.append(image(cell, "04_identify", "errors.png", width="100%",
                     caption="Position error on the hold-out poses: nominal against calibrated "
                             "(left, log scale) and the calibrated model's error per axis and "
                             "pose (right)."))
    if s.get("forecast_validation_rms_mm") is not None:
        out.append(f"\nThe Collect step forecast a hold-out RMS of "
                   f"{fmt(s['forecast_validation_rms_mm'], 'mm')} for this plan; achieved "
                   f"{fmt(v.get('rms_mm'), 'mm')}.\n")
    goal = s.get("accuracy_goal_mm")
    out.append("\n")
    out.append(verdict(bool(s.get("meets_goal")),
                       f"mean hold-out error {fmt(v.get('mean_mm'), 'mm')} against the goal "
                       f"{limit(goal, 'mm')}"))
    removed = d.get("removed", {})
    if removed:
        out.append("\nParameters not identified, kept at nominal (unobservable from these poses, "
                   "or not lowering the leave-one-pose-out error on the training poses):\n\n")
        out.append(table(["Parameter", "Reason"],
                         [(describe_param(k), r.split(": ", 1)[-1]) for k, r in removed.items()],
                         columns="(auto, 1fr)"))
    for w in d.get("warnings", []):
        out.append(f"\n_Warning:_ {escape(w)}\n")
    return Markup("".join(out))
