"""The report's first page: the one a manager reads and signs.

Who and what (robot, serial, customer, operator from ``cell.yaml`` ``site:``, date), the overall
verdict, the accuracy before → after on poses the fit never saw with the goal and the
instrument's own uncertainty, one verdict per step in words, what was not done and why, and the
files the customer keeps (with short hashes; the full ones are in ``provenance.json``).

The overall verdict is PASS only when the ISO 9283 validation (08_validate) passed and no step
failed or is stale: without a validation the page says the calibration is *not validated*,
whatever the identification's hold-out estimate says.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from calibkit.cell import PREREQUISITES, STEP_TITLES, Cell
from calibkit.core.errors import CellError
from calibkit.headlines import headline, step_verdict
from calibkit.core.numbers import count, fmt, limit
from calibkit.report import Markup, code, escape, table, typst_str
from calibkit.workflow.report_builder import checklist_rows

__all__ = ["overall_verdict", "summary_page", "kept_files", "not_done", "accuracy_rows",
           "not_run_section"]

VALIDATE, IDENTIFY = "08_validate", "04_identify"


def _results(cell: Cell, rows) -> dict:
    """step -> Result of every step that ran and can be read."""
    out = {}
    for r in rows:
        if r.state == "not run":
            continue
        try:
            out[r.step] = cell.read_result(r.step)
        except CellError:
            pass
    return out


def overall_verdict(cell: Cell, rows, results: dict | None = None) -> tuple[str, str]:
    """(word, sentence): "PASS", "FAIL", "NOT VALIDATED", "NOT CALIBRATED" or "STALE".

    PASS needs a current 08_validate result whose verdict is pass and no step failing or stale.
    """
    results = _results(cell, rows) if results is None else results
    state = {r.step: r.state for r in rows}
    failed = []
    for step, res in results.items():
        ok, words = step_verdict(step, res.summary, res.data, cell.tolerances)
        if ok is False:
            failed.append(f"{step} ({words})")
    stale = [r.step for r in rows if r.state == "stale"]
    if state.get(IDENTIFY) == "not run":
        return "NOT CALIBRATED", ("No kinematic identification (04_identify) has been run: the "
                                  "robot is not calibrated.")
    if state.get(VALIDATE) == "not run" or VALIDATE not in results:
        extra = f" Failed: {', '.join(failed)}." if failed else ""
        return "NOT VALIDATED", ("The validation (08_validate, ISO 9283 on poses the fit never "
                                 "saw) has not been run: this calibration is not validated. The "
                                 "accuracy below is the identification's own hold-out estimate."
                                 + extra)
    if stale:
        return "STALE", (f"{', '.join(stale)} no longer match(es) the data or upstream results "
                         "they were computed from: run them again before signing.")
    if failed:
        return "FAIL", "Failed: " + "; ".join(failed) + "."
    return "PASS", ("Validated: the ISO 9283 test on poses not used for fitting meets the accuracy "
                    "and repeatability goals, and every step passed its own checks.")


def _instrument_text(cell: Cell, results: dict) -> str:
    inst = ((cell.config.get("instruments") or {}).get("tracker") or {})
    kind = inst.get("kind")
    if not kind:
        return "instrument not declared in cell.yaml (instruments.tracker)"
    text = str(kind).replace("_", " ")
    if inst.get("mpe_um") is not None:
        text += f", MPE {limit(inst['mpe_um'], 'µm')}"
        if inst.get("mpe_um_per_m"):
            text += f" + {limit(inst['mpe_um_per_m'], 'µm')}/m"
    else:
        text += ", MPE not declared (instruments.tracker.mpe_um)"
    sig = (results[VALIDATE].data.get("instrument_sigma_mm") if VALIDATE in results else None)
    if sig is not None:
        text += f" (σ {fmt(sig * 1e3, 'µm')} per axis at the test cube)"
    elif inst.get("mpe_um") is not None:
        r = 3.0
        mpe = float(inst["mpe_um"]) + float(inst.get("mpe_um_per_m") or 0.0) * r
        text += f" (σ ≈ {fmt(mpe / (2 * 3 ** 0.5), 'µm')} per axis at {limit(r, 'm')})"
    return text


def accuracy_rows(cell: Cell, results: dict) -> tuple[list, str]:
    """Rows (measure, before, after, goal) and a sentence saying on which poses."""
    goal = cell.tolerances.get("accuracy_goal_mm")
    rgoal = cell.tolerances.get("repeatability_goal_mm")
    if VALIDATE in results and "mean_error_after_mm" in results[VALIDATE].summary:
        s = results[VALIDATE].summary
        rows = [("Mean position error", fmt(s.get("mean_error_before_mm"), "mm"),
                 fmt(s.get("mean_error_after_mm"), "mm"),
                 limit(s.get("accuracy_goal_mm", goal), "mm")),
                ("Pose accuracy AP (worst of P1–P5)", fmt(s.get("ap_before_mm"), "mm"),
                 fmt(s.get("ap_after_mm"), "mm"), "–"),
                ("Pose repeatability RP", fmt(s.get("rp_before_mm"), "mm"),
                 fmt(s.get("rp_after_mm"), "mm"), limit(s.get("repeatability_goal_mm", rgoal),
                                                        "mm"))]
        where = (f"ISO 9283 pose test (08_validate): {count(s.get('n_cycles'), 'cycle')} over "
                 f"P1–P5 in a {fmt(s.get('cube_side_mm'), 'mm', 0)} cube, none of these poses "
                 "used to fit. Before: nominal model; after: calibrated.")
        return rows, where
    if IDENTIFY in results and "validation_mean_mm" in results[IDENTIFY].summary:
        s = results[IDENTIFY].summary
        v = results[IDENTIFY].data.get("validation", {})
        nv = results[IDENTIFY].data.get("nominal_validation", {})
        rows = [("Mean position error", fmt(s.get("nominal_validation_mean_mm"), "mm"),
                 fmt(s.get("validation_mean_mm"), "mm"), limit(s.get("accuracy_goal_mm", goal),
                                                               "mm")),
                ("RMS position error", fmt(s.get("nominal_validation_rms_mm"), "mm"),
                 fmt(s.get("validation_rms_mm"), "mm"), "–"),
                ("Largest position error", fmt(nv.get("max_mm"), "mm"),
                 fmt(s.get("validation_max_mm"), "mm"), "–")]
        where = (f"Identification hold-out poses (04_identify): {count(v.get('n'), 'pose')} "
                 "measured but not used to fit. This is not an ISO 9283 validation.")
        return rows, where
    return [], "No accuracy was measured on poses the fit did not use."


def not_done(cell: Cell, rows) -> list[tuple[str, str]]:
    """(step, why) of every step not run, and of every stale step."""
    from calibkit import inputs as _inputs

    _inputs.load_all()
    state = {r.step: r.state for r in rows}
    out = []
    for r in rows:
        if r.state == "stale":  # the direct cause only: the section has the whole chain
            first = re.sub(r"\s*\(.*$", "", str(r.reason or "").split(";")[0]).strip()
            out.append((r.step, f"stale: {first or 'an upstream result changed'}"))
            continue
        if r.state != "not run":
            continue
        try:
            kinds = _inputs.kinds(r.step)
            have = [k for k in kinds if _inputs.inputs(cell, r.step, k.name)]
            miss = _inputs.missing(cell, r.step)
        except Exception:  # noqa: BLE001 - an input registry problem must not break the report
            kinds, have, miss = [], [], []
        need = [p for p in PREREQUISITES[r.step].required if state.get(p) == "not run"]
        if need:
            why = f"needs {', '.join(need)} first"
        elif miss:
            why = "not imported: " + ", ".join(k.title for k in miss)
        elif kinds and not have:
            why = "no input imported (any of: " + "; ".join(k.title for k in kinds) + ")"
        else:
            why = "its inputs are imported; the step has not been run"
        out.append((r.step, why))
    return out


def _sha(path: Path, seal: dict) -> str:
    h = seal.get(path.name)
    if h:
        return h
    return hashlib.sha256(path.read_bytes()).hexdigest()


def kept_files(cell: Cell, results: dict) -> list[tuple[str, str, str]]:
    """(file relative to the cell, what it is, sha256) of the deliverables: calibrated models."""
    import json

    out = []
    for step in results:
        d = cell.step_dir(step)
        try:
            seal = json.loads((d / "seal.json").read_text(encoding="utf-8")).get("files") or {}
        except (OSError, ValueError):
            seal = {}
        for p in sorted(d.glob("calibrated*")):
            what = {".urdf": "calibrated robot model (URDF)",
                    ".yaml": "calibrated parameter table (MDH)"}.get(p.suffix, "calibrated model")
            out.append((f"steps/{step}/{p.name}", what, _sha(p, seal)))
    return out


def _site_rows(cell: Cell, site: dict) -> list:
    seed = None if cell.sealed else cell.virtual_seed  # a course cell: the seed stays sealed
    kind = ("virtual cell (calibkit.sim, training course): a simulation, not a physical robot"
            if cell.sealed else "real cell" if seed is None else
            f"virtual cell (calibkit.sim, seed {seed}): a simulation, not a physical robot")
    return [("Robot model", cell.robot["source"]),
            ("Robot serial number", site.get("robot_serial")),
            ("Customer", site.get("customer")), ("Operator", site.get("operator")),
            ("Cell", f"{cell.name}, {kind}")]


def summary_page(cell: Cell, rows, day: str, version: str, site: dict) -> str:
    """Typst markup of the first page (``site``: customer, robot_serial, operator, or None)."""
    results = _results(cell, rows)
    word, why = overall_verdict(cell, rows, results)
    if cell.virtual_seed is not None:
        why += " This is a virtual cell (a simulation): no physical robot was calibrated."
    info = ", ".join(f"([{escape(k)}], {f'[{escape(v)}]' if v else 'none'})"
                     for k, v in _site_rows(cell, site)
                     + [("Date of the run", day), ("calibkit version", version)])
    out = [f"#front-page(title: [Robot calibration report], name: [{escape(cell.name)}], "
           f"info: ({info},), verdict: {typst_str(word)}, why: [{escape(why)}])\n"]
    acc, where = accuracy_rows(cell, results)
    out.append("#[#set table(inset: (x: 4pt, y: 2.6pt))\n")  # page 1 holds it all
    out.append("== How accurate is the robot now\n")
    if acc:
        out.append(table(["Measured", "Before (nominal)", "After (calibrated)", "Goal"], acc,
                         columns="(1fr, auto, auto, auto)"))
    inst = _instrument_text(cell, results)
    out.append(f"#small[{escape(where)} Measured with: {escape(inst)}.]\n")
    why_not = dict(not_done(cell, rows))
    out.append("== Steps" + (": done, and not done with why" if why_not else "") + "\n")
    srows = []
    for r in rows:
        res = results.get(r.step)
        if r.state == "not run":
            v = Markup("#state-label(\"not run\")")
            line = Markup(f"#text(fill: luma(70))[{escape(why_not.get(r.step, 'not run'))}]")
        elif res is None:
            v = Markup("#state-label(\"fail\")")
            line = "its result could not be read (see its section)"
        else:
            ok, words = step_verdict(r.step, res.summary, res.data, cell.tolerances)
            tag = "stale" if r.state == "stale" else {True: "pass", False: "fail",
                                                       None: "done"}[ok]
            v = Markup(f"#state-label({typst_str(tag)})")
            head = headline(r.step, res.summary) if res.summary else ""
            line = head if ok is None and head else words + (f": {head}" if head else "")
            if r.state == "stale":
                line = Markup(f"#text(fill: luma(70))[{escape(why_not.get(r.step, 'stale'))}.] "
                              f"{escape(line)}")
        srows.append((f"{r.step[:2]} {STEP_TITLES[r.step]}", v, line))
    steps_table = table(["Step", "State", "Verdict and result"], srows,
                        columns="(auto, auto, 1fr)")
    out.append(f"#small[{steps_table}]\n")

    ticked = checklist_rows(cell, rows)
    n_script = sum(1 for t in ticked if t[2].startswith("a script"))
    if n_script:
        out.append(f"#small[*{n_script} of {len(ticked)} manual checklist items were ticked by a "
                   "script in a headless run, not by a person* (see Checklists).]\n")
    kept = kept_files(cell, results)
    out.append("== Files to keep\n")
    if kept:
        out.append("#small[" + table(["File", "What", "sha256 (first 12)"],
                                     [(f, w, code(h[:12])) for f, w, h in kept],
                                     columns="(auto, 1fr, auto)") + "]\n")
    out.append("#small[" + escape(
        ("" if kept else "No calibrated model was written (04_identify not run). ")
        + "Keep the whole cell folder: raw data as received and sealed results; "
          "report/provenance.json holds every file's full sha256.") + "]\n")
    out.append("]\n#sign-off()\n#pagebreak()\n")
    return "".join(out)


def not_run_section(cell: Cell, rows) -> str:
    """Typst markup of the body's section on the steps that did not run: why, and what to do
    (import the missing files / run the step), in one table; "" when every step ran."""
    from calibkit import inputs as _inputs
    from calibkit.cell import notebook_for

    why = dict(not_done(cell, rows))
    todo = []
    for r in rows:
        if r.state != "not run":
            continue
        try:
            miss = _inputs.missing(cell, r.step)
            kinds = _inputs.kinds(r.step)
        except Exception:  # noqa: BLE001 - an input registry problem must not break the report
            miss, kinds = [], []
        k = miss[0] if miss else (kinds[0] if kinds and not any(
            _inputs.inputs(cell, r.step, x.name) for x in kinds) else None)
        if k is not None:
            action = f"export it and run calibkit import CELL {_inputs.SHORT_NAMES[r.step]} FILE"
            if len(kinds) > 1:
                action += f" --kind {k.name}"
            action += f" (format: {k.doc}); then run {notebook_for(r.step)}"
        else:
            short = _inputs.SHORT_NAMES.get(r.step, r.step)
            action = f"run {notebook_for(r.step)} (or calibkit run CELL --step {short})"
        todo.append((f"{r.step} {STEP_TITLES[r.step]}", why.get(r.step, "not run"), action))
    if not todo:
        return ""
    return ("= Steps not run\nThese steps have no result in this cell, so the report says nothing "
            "about what they check. Each row says what is missing and what to do.\n\n"
            + "#text(size: 8.5pt)[" + table(["Step", "Missing", "To do"], todo,
                                            columns="(auto, 1fr, 1.2fr)") + "]\n")
