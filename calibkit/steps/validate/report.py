"""Report section of the ISO 9283 validation step (08): the page a customer signs.

Every number comes from ``steps/08_validate/result.json`` (written by
:meth:`calibkit.steps.validate.ValidationRun.write`), formatted here with :func:`calibkit.report.fmt`.
"""

from __future__ import annotations

from calibkit.core.numbers import limit
from calibkit.report import Markup, escape, fmt, generic_section, image, register_section, table
from calibkit.report import verdict

STEP = "08_validate"


def _pose_rows(tests: list, condition: str) -> list:
    by_model = {t["model"]: t for t in tests if t["condition"] == condition}
    b, a = by_model.get("nominal"), by_model.get("calibrated")
    if b is None or a is None:
        return []
    rows = []
    for k in ("P1", "P2", "P3", "P4", "P5"):
        pb, pa = b["poses"][k], a["poses"][k]
        rows.append((k, fmt(pb["AP_p_mm"], "mm"), fmt(pa["AP_p_mm"], "mm"),
                     fmt(pa["AP_x_mm"], "mm"), fmt(pa["AP_y_mm"], "mm"), fmt(pa["AP_z_mm"], "mm"),
                     fmt(pb["RP_l_mm"], "mm"), fmt(pa["RP_l_mm"], "mm"), fmt(pa["n"])))
    return rows


def _condition_rows(tests: list) -> list:
    rows, seen = [], []
    for t in tests:
        if t["condition"] not in seen:
            seen.append(t["condition"])
    for c in seen:
        by = {t["model"]: t for t in tests if t["condition"] == c}
        b, a = by.get("nominal"), by.get("calibrated")
        if b is None or a is None:
            continue
        label = f"{fmt(b['load_pct'], '%', 0)} / {fmt(b['speed_pct'], '%', 0)}"
        rows.append((label, fmt(b["AP_max_mm"], "mm"), fmt(a["AP_max_mm"], "mm"),
                     fmt(b["RP_max_mm"], "mm"), fmt(a["RP_max_mm"], "mm"),
                     fmt(b["AD_P2_P4_mm"], "mm"), fmt(a["AD_P2_P4_mm"], "mm", 4),
                     fmt(a["RD_P2_P4_mm"], "mm"), fmt(a["error_mean_mm"], "mm")))
    return rows


@register_section(STEP)
def validate_section(cell, result) -> Markup:
    s, d = result.summary, result.data
    if "ap_after_mm" not in s or "pose_tests" not in d:  # written by something else
        return generic_section(cell, result)
    ident, cube = d.get("identification", {}), d.get("cube", {})
    tests = d["pose_tests"]
    ref = tests[0]["condition"] if tests else ""
    out = []
    # The overall verdict first: a failed validation is recorded and reported, with its numbers.
    passed = s.get("verdict", "pass" if s.get("meets_accuracy_goal")
                   and s.get("meets_repeatability_goal") else "fail") == "pass"
    failed = [t for ok, t in ((s.get("meets_accuracy_goal"), "mean position error above the "
                               "accuracy goal"),
                              (s.get("meets_repeatability_goal"), "repeatability RP above its "
                               "goal")) if not ok]
    out.append(verdict(passed, "ISO 9283 validation of the calibration: "
                       + ("every goal met" if passed else "; ".join(failed) or "failed")
                       + f" (mean error after {fmt(s.get('mean_error_after_mm'), 'mm')}, goal "
                       f"{limit(s.get('accuracy_goal_mm'), 'mm')}; RP "
                       f"{fmt(s.get('rp_after_mm'), 'mm')}, goal "
                       f"{limit(s.get('repeatability_goal_mm'), 'mm')})"))
    out.append("\n")
    origin = ("the cell's identification (04_identify)" if ident.get("origin") == "04_identify"
              else "an identification that is not the cell's 04_identify (written by an "
                   "earlier calibkit)")
    c = cube.get("centre_m", [None] * 3)
    out.append(
        f"Calibration under test: {escape(origin)}, level *{escape(ident.get('level', '?'))}*; "
        f"its fitting residual {fmt(ident.get('train_rms_mm'), 'mm')} RMS and hold-out "
        f"{fmt(ident.get('validation_rms_mm'), 'mm')} RMS. "
        f"Test cube (ISO 9283): side {fmt(s.get('cube_side_mm'), 'mm', 1)}, centre "
        f"({fmt(c[0] * 1e3 if c[0] is not None else None, digits=1)}, "
        f"{fmt(c[1] * 1e3 if c[1] is not None else None, digits=1)}, "
        f"{fmt(c[2] * 1e3 if c[2] is not None else None, digits=1)}) mm in the robot base, "
        f"measuring plane C1–C2–C7–C8, P1 at the centre and P2–P5 at 10 % of the diagonal "
        f"from the corners; {fmt(s.get('n_cycles'))} cycles P1 → P5 → P4 → P3 → P2. Rated load "
        f"{fmt(d.get('rated_load_kg'), 'kg', 2)}. The same Cartesian targets are commanded with "
        f"the nominal model (before) and with the calibrated model (after, compensated "
        f"targets); none of these poses was used to fit the model.\n\n")
    out.append(image(cell, STEP, "cube.png", width="55%",
                     caption="The ISO 9283 test cube in the robot's workspace, the measuring "
                             "plane and the poses P1–P5."))
    out.append(verdict(bool(s.get("meets_accuracy_goal")),
                       f"mean position error after calibration "
                       f"{fmt(s.get('mean_error_after_mm'), 'mm')} (before "
                       f"{fmt(s.get('mean_error_before_mm'), 'mm')}) against the goal "
                       f"{limit(s.get('accuracy_goal_mm'), 'mm')}, at {ref}"))
    out.append("\n")
    out.append(verdict(bool(s.get("meets_repeatability_goal")),
                       f"pose repeatability RP {fmt(s.get('rp_after_mm'), 'mm')} (largest of "
                       f"P1–P5) against {limit(s.get('repeatability_goal_mm'), 'mm')}"))
    out.append("\n")
    gap = d.get("gap", {})
    out.append(verdict(not bool(s.get("gap_flagged")), gap.get("message", "")))
    out.append("\n== Pose accuracy and repeatability (ISO 9283 §7.2), " + escape(ref) + "\n")
    rows = _pose_rows(tests, ref)
    if rows:
        out.append(table(["Pose", "AP_p before", "AP_p after", "AP_x after", "AP_y after",
                          "AP_z after", "RP_l before", "RP_l after", "n"], rows))
    out.append("\n== Before vs after, per test condition\n")
    out.append("#text(size: 8.5pt)[")
    out.append(table(["Load / speed", "AP before", "AP after", "RP before", "RP after",
                      "AD before", "AD after", "RD after", "Mean error after"],
                     _condition_rows(tests)))
    out.append("]\n")
    out.append(f"\nLoad in % of the rated {fmt(d.get('rated_load_kg'), 'kg', 2)}, speed in % of "
               "the rated speed. Before: nominal model; after: calibrated. AP and RP: largest "
               "over P1–P5; AD, "
               "RD: distance P2–P4 (§7.4); mean error: mean distance of every attained pose from "
               "its command.\n\n")
    out.append(image(cell, STEP, "before_after.png", width="100%",
                     caption="Pose accuracy AP and repeatability RP, nominal against calibrated, "
                             "for each load and speed condition."))
    out.append(image(cell, STEP, "clusters.png", width="100%",
                     caption="Attained minus commanded position at P1–P5 on the measuring plane, "
                             "nominal (top) and calibrated (bottom); +: command, x: barycentre."))
    more = []
    if "load_shift_mm" in d:
        ls = d["load_shift_mm"]
        more.append((f"Shift of the poses {ls['between'][0]} → {ls['between'][1]} (mean P1–P5)",
                     fmt(sum(ls["before"]) / len(ls["before"]), "mm"),
                     fmt(sum(ls["after"]) / len(ls["after"]), "mm")))
    if "vAP_mm" in d:
        v = d["vAP_mm"]
        for k in ("P1", "P2", "P4"):
            more.append((f"vAP_p at {k} (§7.3, three approach directions)",
                         fmt(v.get("before", {}).get(k), "mm"),
                         fmt(v.get("after", {}).get(k), "mm")))
    if "paths" in d:
        for name, pd_ in d["paths"].items():
            b, a = pd_.get("before", {}), pd_.get("after", {})
            label = {"line": "straight line P2–P4", "circle_large": "large circle",
                     "circle_small": "small circle"}.get(name, name)
            more.append((f"AT_p, {label} (§8.2)", fmt(b.get("AT_p"), "mm"),
                         fmt(a.get("AT_p"), "mm")))
            more.append((f"RT_l, {label} (§8.3)", fmt(b.get("RT_l"), "mm"),
                         fmt(a.get("RT_l"), "mm")))
    if "drift" in d:
        dr = d["drift"]
        span = dr.get("after", dr.get("before", {})).get("t_h", [0])[-1]
        more.append((f"dAP_p at P1 over {fmt(span, digits=1)} h from cold (§7.7)",
                     fmt(dr.get("before", {}).get("dAP_mm"), "mm"),
                     fmt(dr.get("after", {}).get("dAP_mm"), "mm")))
        more.append((f"dRP_l at P1 over {fmt(span, digits=1)} h from cold (§7.7)",
                     fmt(dr.get("before", {}).get("dRP_mm"), "mm"),
                     fmt(dr.get("after", {}).get("dRP_mm"), "mm")))
    if more:
        out.append("\n== Further characteristics\n")
        out.append(table(["Characteristic", "Nominal", "Calibrated"], more,
                         columns="(1fr, auto, auto)"))
    if "settling" in d:
        out.append("\n== Pose stabilisation and overshoot (§7.5, §7.6)\n")
        rows = [(lab, fmt(v["stabilization_time_s"], "s", 3), fmt(v["overshoot_mm"], "mm"),
                 fmt(v.get("peak_after_mm"), "mm"), fmt(v["band_mm"], "mm"), fmt(v["cycles"]))
                for lab, v in d["settling"].items()]
        out.append(table(["Condition", "Stabilisation time", "Overshoot", "Peak after in-position",
                          "Limit band", "Cycles"], rows))
        out.append("\nVirtual-cell settling scenario (joint elasticity with the true inertia, "
                   "damping ratio assumed); the peak includes the tracker's noise.\n\n")
        out.append(image(cell, STEP, "settling.png", width="80%",
                     caption="Distance from the attained pose after the in-position instant, per "
                             "speed, with the limit band (virtual-cell settling scenario)."))
    if "drift" in d:
        out.append(image(cell, STEP, "drift.png", width="80%",
                     caption="Pose accuracy and repeatability at P1 against the time from a cold "
                             "start, nominal and calibrated (ISO 9283 §7.7)."))
    if "real_data" in d:
        rd = d["real_data"]
        cubes = rd.get("cubes", [])
        out.append("\n== Real data: IPA UR10 ISO cubes\n")
        if cubes:
            ap = [r["AP_max_mm"] for r in cubes]
            rows = [("nominal", fmt(min(ap), "mm"), fmt(sum(ap) / len(ap), "mm"),
                     fmt(max(ap), "mm"))]
            if "AP_max_mm_after" in cubes[0]:
                apa = [r["AP_max_mm_after"] for r in cubes]
                rows.append(("calibrated (prediction)", fmt(min(apa), "mm"),
                             fmt(sum(apa) / len(apa), "mm"), fmt(max(apa), "mm")))
            out.append(f"{fmt(rd.get('n_rows'))} measured poses, {fmt(rd.get('n_cubes'))} cubes "
                       f"({fmt(rd.get('n_runs'))} runs), tracker registered to the base on the "
                       "other cubes (leave one cube out). AP_p, largest over each cube's 9 "
                       "poses:\n\n")
            out.append(table(["Model", "Best cube", "Mean over cubes", "Worst cube"], rows))
            if "AP_max_mm_after" in cubes[0]:
                ratio = (sum(r["AP_max_mm_after"] for r in cubes)
                         / sum(r["AP_max_mm"] for r in cubes))
                cal = rd.get("calibration") or "a calibration on other data"
                out.append(f"\nCalibrated: {escape(cal)}; its prediction error on these cubes "
                           f"is {fmt(ratio, digits=2)}× the nominal model's"
                           + (" — it does not transfer to this session, which is what a "
                              "validation on poses it did not see is for.\n"
                              if ratio > 0.8 else ".\n"))
        for line in rd.get("cannot", []):
            out.append(f"\n- The data cannot give {escape(line)}.")
        out.append("\n")
    out.append("\n== Notes and interpretations\n")
    for n in d.get("notes", []):
        out.append(f"- {escape(n)}\n")
    return Markup("".join(out))
