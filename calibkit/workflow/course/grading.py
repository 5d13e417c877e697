"""``calibkit course grade``: each trainee against the key and the virtual cell's truth.

Per trainee (:func:`grade_trainee`):

- **faults**: for each sealed fault, whether a finding names its cause (:data:`calibkit.workflow.course.
  findings.CAUSES`), at which step (its own step, or later), whether the step's data showed it
  (:data:`EVIDENCE`: e.g. the mastering's reference marks out of tolerance), so that a trainee
  who wrote "nothing wrong" where the data said otherwise is graded as having ignored it, and
  whether a remedy was recorded (and, where the data can tell, applied: the marks within
  tolerance after the correction);
- **false alarms**: findings naming a cause the cell does not have;
- **final errors against the truth** (:mod:`calibkit.workflow.virtual.truth`): the calibrated
  model's true position error, the fitted TCP, the identified payload and the hand-eye mount,
  each against the cell's tolerance.

Score: a fault found at its step 3 points, later 2; a remedy 1; a false alarm −2; each final
error within tolerance 1. Passed: every fault found, no false alarm, no final error out of
tolerance. The class table (``grades.csv``), one PDF page per trainee (a certificate when
passed) and the class summary (where the class struggled) go to ``COURSE/trainer/grading/``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from calibkit.core.errors import CalibkitError

__all__ = ["EVIDENCE", "grade_trainee", "grade_course", "class_summary", "format_table"]


def _summary(cell, step):
    return cell.read_result(step).summary if cell.has_result(step) else None


def _ev_joint_zero(cell, size):
    s = _summary(cell, "01_master")
    if s is None:
        return None
    if "joint" in size:
        corr = cell.read_result("01_master").data.get("corrections_rad") or []
        j = int(size["joint"])
        return j < len(corr) and abs(np.rad2deg(corr[j])) > cell.tolerances["mastering_tol_deg"]
    return (s.get("joints_out_of_tolerance") or 0) > 0


def _ev_not_warm(cell, size):
    s = _summary(cell, "02_warmup")
    if s is None:  # after 01: the gate refused it ("not warm"); else not run yet
        return True if cell.has_result("01_master") else None
    return not s.get("warm", True)


def _ev_tcp(cell, size):
    if not cell.has_result("05_tcp_frames"):
        return None
    cad = cell.read_result("05_tcp_frames").data.get("cad_check") or {}
    return None if "ok" not in cad else not cad["ok"]


def _ev_payload(cell, size):
    s = _summary(cell, "06_payload")
    if s is None:
        return None
    d = cell.declared_tool(["mass_kg", "com_mm"])
    tol = cell.tolerances
    return (abs(s["mass_kg"] - d["mass_kg"]) > max(tol["payload_mass_tol_kg"], 0.1)
            or np.linalg.norm(np.subtract(s["com_mm"], d["com_mm"])) > 5 * tol["payload_com_tol_mm"])


def _ev_handeye(cell, size):
    if not cell.has_result("07_handeye"):
        return True if cell.has_result("06_payload") else None  # it refused to solve
    diag = cell.read_result("07_handeye").data.get("diagnostics") or {}
    return diag.get("degenerate", "no") not in ("no", None, "")


def _ev_tracker(cell, size):
    s = _summary(cell, "04_identify")
    if s is None:
        return True if cell.has_result("03_collect") else None
    return s["train_rms_mm"] > 5 * max(s.get("forecast_validation_rms_mm") or 0.0, 0.005)


def _ev_leak(cell, size):
    from calibkit import inputs
    from calibkit.io import read_measurements
    from calibkit.workflow.checklist_items import _pose_overlap

    inputs.load_all()
    files = {r: inputs.inputs(cell, "03_collect", "measurements", role=r)
             for r in ("train", "validation")}
    if not all(files.values()):
        return None
    names = cell.model().joint_names
    q = {r: read_measurements(cell.raw_path(f[-1]), joint_names=names)[1].q
         for r, f in files.items()}
    return _pose_overlap(q["train"], q["validation"]) > 0


def _ev_collision(cell, size):
    s = _summary(cell, "08_validate")
    return None if s is None else s.get("verdict") != "pass"


#: cause -> evidence(cell, size) -> True (the step's data showed the fault), False, None (not run)
EVIDENCE = {"joint_zero": _ev_joint_zero, "not_warm": _ev_not_warm, "tcp_declared": _ev_tcp,
            "payload_declared": _ev_payload, "handeye_views": _ev_handeye,
            "tracker_moved": _ev_tracker, "target_moved": _ev_tracker,
            "validation_leak": _ev_leak, "collision": _ev_collision}


def _applied(cell, cause):
    """Whether the cell shows the remedy applied (None: it cannot tell).

    ``joint_zero``: the marks within tolerance after the correction (01). ``tcp_declared``,
    ``payload_declared``: the trainee declared the right tool in ``cell.yaml`` ``tool:`` (what
    the controller gets), within the TCP / payload tolerances of the truth.
    """
    tol = cell.tolerances
    if cause == "joint_zero":
        s = _summary(cell, "01_master")
        return None if s is None else s["residual_zero_error_deg"] <= tol["mastering_tol_deg"]
    if cause in ("tcp_declared", "payload_declared"):
        from calibkit.workflow.virtual.truth import cell_truth

        given = cell.config.get("tool") or {}
        truth = cell_truth(cell)
        if cause == "tcp_declared":
            if given.get("tcp_xyz_mm") is None:
                return False
            return bool(np.linalg.norm(np.subtract(given["tcp_xyz_mm"], truth["tcp_xyz_mm"]))
                        <= tol["cad_tcp_tol_mm"])
        if given.get("mass_kg") is None:
            return False
        return bool(abs(given["mass_kg"] - truth["mass_kg"]) <= max(tol["payload_mass_tol_kg"], 0.1)
                    and (given.get("com_mm") is None or np.linalg.norm(
                        np.subtract(given["com_mm"], truth["com_mm"])) <= 5 * tol["payload_com_tol_mm"]))
    return None


def final_errors(cell) -> dict:
    """The trainee's final results against the truth, each with its tolerance and verdict."""
    from calibkit.workflow.virtual.truth import cell_truth, kinematic_error_mm

    tol, truth, out = cell.tolerances, cell_truth(cell), {}
    kin = kinematic_error_mm(cell)
    if kin is not None:
        s = _summary(cell, "08_validate") or {}
        out["kinematic"] = {"value": kin["rms_mm"], "unit": "mm", "tol": tol["accuracy_goal_mm"],
                            "text": f"true error {kin['rms_mm']:.3f} mm RMS (nominal "
                            f"{kin['nominal_rms_mm']:.2f}); validated "
                            + (f"{s['mean_error_after_mm']:.3f} mm mean" if s else "not run")}
    s = _summary(cell, "05_tcp_frames")
    if s is not None:
        e = float(np.linalg.norm(np.subtract(s["tcp_mm"], truth["tcp_xyz_mm"])))
        out["tcp"] = {"value": e, "unit": "mm", "tol": tol["cad_tcp_tol_mm"],
                      "text": f"fitted TCP {e:.2f} mm from the true one"}
    s = _summary(cell, "06_payload")
    if s is not None:
        em = abs(s["mass_kg"] - truth["mass_kg"])
        ec = float(np.linalg.norm(np.subtract(s["com_mm"], truth["com_mm"])))
        out["payload"] = {"value": em, "unit": "kg", "tol": tol["payload_mass_tol_kg"],
                          "text": f"identified mass {em * 1e3:.0f} g from the true one"}
        out["payload_com"] = {"value": ec, "unit": "mm", "tol": tol["payload_com_tol_mm"],
                              "text": f"centre of mass {ec:.2f} mm from the true one"}
    if truth.get("cam2flange") is not None and cell.has_result("07_handeye"):
        from scipy.spatial.transform import Rotation

        X = np.asarray(cell.read_result("07_handeye").data["cam2flange"]["matrix"], float)
        T = truth["cam2flange"]
        et = float(np.linalg.norm(X[:3, 3] - T[:3, 3]) * 1e3)
        er = float(np.rad2deg(Rotation.from_matrix(X[:3, :3] @ T[:3, :3].T).magnitude()))
        out["handeye"] = {"value": et, "unit": "mm", "tol": tol["handeye_tol_mm"],
                          "text": f"cam2flange position {et:.2f} mm from the true one"}
        out["handeye_rot"] = {"value": er, "unit": "deg", "tol": tol["handeye_tol_deg"],
                              "text": f"cam2flange rotation {er:.3f}° from the true one"}
    for v in out.values():
        v["ok"] = bool(v["value"] <= v["tol"])
    return out


def grade_trainee(course: str | os.PathLike, entry: dict) -> dict:
    """Grade one trainee of a course (``entry``: the trainee's row of the answer key).

    Returns
    -------
    dict
        ``name``, ``faults`` (one dict per fault: ``found``, ``found_at``, ``on_time``,
        ``shown``, ``ignored``, ``remedy``, ``applied``), ``false_alarms`` (list of
        findings), ``final`` (:func:`final_errors`), ``steps_done``, ``complete`` (every step
        done, or the run stopped at the step of a fault the trainee found), ``score``,
        ``passed``.
    """
    from calibkit.cell import STEPS, Cell
    from calibkit.workflow.course.findings import all_findings

    cell = Cell.open(Path(course) / entry["cell"])
    found = all_findings(cell)
    faults, causes = [], set()
    for f in entry["faults"]:
        cause = f["cause"]
        causes.add(cause)
        hits = [s for s, r in found.items() if r["cause"] == cause]
        at = hits[0] if hits else None
        shown = EVIDENCE[cause](cell, f.get("size") or {})
        own = found.get(f["step"])
        remedy = found[at]["action"] if at else ""
        faults.append({"name": f["name"], "description": f["description"], "step": f["step"],
                       "cause": cause, "found": at is not None, "found_at": at,
                       "on_time": at == f["step"], "shown": shown,
                       "ignored": bool(at is None and shown and own is not None
                                       and own["cause"] == "none"),
                       "remedy": remedy, "applied": _applied(cell, cause) if at else None})
    false_alarms = [{"step": s, **{k: r[k] for k in ("saw", "cause", "action")}}
                    for s, r in found.items() if r["cause"] not in causes | {"none"}]
    final = final_errors(cell)
    score = sum((3 if f["on_time"] else 2 if f["found"] else 0) + (1 if f["remedy"] else 0)
                for f in faults) - 2 * len(false_alarms) + sum(v["ok"] for v in final.values())
    missing = [s for s in STEPS if not cell.has_result(s)]
    stops = {f["step"] for f in faults if f["found"]}  # a found fault rightly stops the run
    complete = not missing or missing[0] in stops
    passed = (complete and all(f["found"] for f in faults) and not false_alarms
              and all(v["ok"] for v in final.values()))
    return {"name": entry["name"], "faults": faults, "false_alarms": false_alarms,
            "final": final, "findings": found, "score": int(score), "passed": bool(passed),
            "complete": bool(complete), "steps_done": [s for s in STEPS if cell.has_result(s)]}


def class_summary(grades: list[dict]) -> list[str]:
    """The trainer's view of where the class struggled (lines of text)."""
    from calibkit.workflow.scenarios import SCENARIOS

    lines, per = [], {}
    for g in grades:
        for f in g["faults"]:
            per.setdefault(f["name"], []).append(f)
    for name, fs in sorted(per.items(), key=lambda kv: -sum(not f["found"] for f in kv[1])):
        missed = sum(not f["found"] for f in fs)
        late = sum(f["found"] and not f["on_time"] for f in fs)
        ign = sum(f["ignored"] for f in fs)
        lines.append(f"{name}: {len(fs) - missed}/{len(fs)} found ({late} late, {ign} ignored "
                     f"what {SCENARIOS[name].step} showed)")
    fa = [(g["name"], a) for g in grades for a in g["false_alarms"]]
    by_step: dict = {}
    for _, a in fa:
        by_step[a["step"]] = by_step.get(a["step"], 0) + 1
    lines.append("false alarms: " + (", ".join(f"{s} ×{n}" for s, n in sorted(by_step.items()))
                                     if fa else "none"))
    keys = {k for g in grades for k in g["final"] if g["final"][k]["text"]}
    for k in sorted(keys):
        bad = [g["name"] for g in grades if k in g["final"] and not g["final"][k]["ok"]]
        if bad:
            lines.append(f"final {k} out of tolerance: {', '.join(bad)}")
    clean = [g["name"] for g in grades if not g["faults"]]
    if clean:
        fa_clean = sum(1 for g in grades if not g["faults"] and g["false_alarms"])
        lines.append(f"fault-free cells: {len(clean)} ({fa_clean} with a false alarm)")
    return lines


def _row(g: dict) -> dict:
    fin = g["final"]
    val = {k: round(fin[k]["value"], 4) if k in fin else None
           for k in ("kinematic", "tcp", "payload", "payload_com", "handeye", "handeye_rot")}
    return {"rank": g.get("rank"), "trainee": g["name"], "score": g["score"],
            "passed": g["passed"], "faults": len(g["faults"]),
            "found": sum(f["found"] for f in g["faults"]),
            "on_time": sum(f["on_time"] for f in g["faults"]),
            "ignored": sum(f["ignored"] for f in g["faults"]),
            "false_alarms": len(g["false_alarms"]),
            "remedies": sum(bool(f["remedy"]) for f in g["faults"]),
            "kin_true_rms_mm": val["kinematic"], "tcp_err_mm": val["tcp"],
            "mass_err_kg": val["payload"], "com_err_mm": val["payload_com"],
            "handeye_err_mm": val["handeye"], "handeye_err_deg": val["handeye_rot"],
            "steps_done": len(g["steps_done"])}


def format_table(grades: list[dict]) -> str:
    """The class table as text (one row per trainee, best first)."""
    import pandas as pd

    df = pd.DataFrame([_row(g) for g in grades]).fillna(value=np.nan)
    return df.to_string(index=False, na_rep="–", float_format=lambda v: f"{v:.3f}")


def grade_course(course: str | os.PathLike, out: str | os.PathLike | None = None,
                 date: str | None = None, pdf: bool = True) -> dict:
    """Grade every trainee of a course; write the class table, the PDF and the summary.

    Parameters
    ----------
    course : path-like
        The course folder (``calibkit course new``).
    out : path-like, optional
        Output folder (default ``COURSE/trainer/grading``).
    date : str, optional
        Date on the certificates, YYYY-MM-DD (default today).
    pdf : bool
        Build ``grades.pdf``.

    Returns
    -------
    dict
        ``grades`` (list, ranked), ``summary`` (lines), ``csv``, ``pdf`` (paths).
    """
    import datetime as _dt

    import pandas as pd

    from calibkit.cell import atomic_write_bytes
    from calibkit.workflow.course.cells import load_key

    key = load_key(course)
    grades = []
    for entry in key["trainees"]:
        try:
            grades.append(grade_trainee(course, entry))
        except CalibkitError as e:
            raise CalibkitError(f"Cannot grade {entry['name']}: {e.what}", where=e.where,
                                fix=e.fix) from None
    grades.sort(key=lambda g: (-g["score"], g["name"]))
    for i, g in enumerate(grades):
        g["rank"] = i + 1
    out = Path(out) if out is not None else Path(course) / "trainer" / "grading"
    out.mkdir(parents=True, exist_ok=True)
    csv = atomic_write_bytes(out / "grades.csv",
                             pd.DataFrame([_row(g) for g in grades]).to_csv(index=False).encode())
    summary = class_summary(grades)
    atomic_write_bytes(out / "summary.txt", ("\n".join(summary) + "\n").encode())
    path = None
    if pdf:
        from calibkit.workflow.course.certificate import build_pdf

        date = date or _dt.date.today().isoformat()
        path = build_pdf(out / "grades.pdf", key, grades, summary, date)
    return {"grades": grades, "summary": summary, "csv": csv, "pdf": path}
