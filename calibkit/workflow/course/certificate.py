"""The course's PDF (typst): the class page, then one page per trainee, a certificate when
passed."""

from __future__ import annotations

from pathlib import Path

from calibkit.core.errors import CalibkitError

__all__ = ["build_pdf", "typst_source"]

_HEAD = """#set page(paper: "a4", margin: 2cm)
#set text(size: 10pt)
#let ok(b) = if b { text(fill: rgb("#1a7f37"))[✔] } else { text(fill: rgb("#b00"))[✘] }
"""


def _cells(rows) -> str:
    from calibkit.report import escape

    return ", ".join(f"[{escape(c)}]" for r in rows for c in r)


def _fault_rows(g) -> list[list[str]]:
    rows = []
    for f in g["faults"]:
        state = ("found at its step" if f["on_time"] else
                 f"found late ({f['found_at']})" if f["found"] else
                 "ignored: the step showed it" if f["ignored"] else "missed")
        applied = {True: " (applied)", False: " (not applied)", None: ""}[f["applied"]]
        rows.append([f["description"], f["step"], state,
                     (f["remedy"] or "none recorded") + (applied if f["remedy"] else "")])
    return rows


def _trainee_page(g: dict, course: str, date: str) -> str:
    from calibkit.report import escape

    out = [f"#pagebreak()\n= {escape(g['name'])} — rank {g['rank']}, score {g['score']}"]
    if g["passed"]:
        out.append(f"#align(center, block(stroke: 2pt + rgb(\"#1a7f37\"), inset: 14pt, radius: 6pt)[\n"
                   f"#text(size: 18pt, weight: \"bold\")[Certificate]\\\n"
                   f"{escape(g['name'])} completed the calibration course "
                   f"#emph[{escape(course)}] on {escape(date)}:\\\n"
                   "every fault found, no false alarm, every final result within tolerance.])")
    else:
        out.append("#text(fill: rgb(\"#b00\"))[Not passed yet: see the faults, false alarms and "
                   "final errors below.]")
    out.append("== Faults")
    rows = _fault_rows(g) or [["no fault: a fault-free cell", "–", "–", "–"]]
    out.append("#table(columns: (auto, auto, auto, 1fr), [*fault (key)*], [*step*], "
               f"[*trainee*], [*remedy recorded*], {_cells(rows)})")
    out.append("== False alarms")
    fa = [[a["step"], a["cause"], a["saw"], a["action"]] for a in g["false_alarms"]]
    out.append("none" if not fa else "#table(columns: (auto, auto, 1fr, 1fr), [*step*], "
               f"[*cause named*], [*saw*], [*action*], {_cells(fa)})")
    out.append("== Final results against the truth")
    fin = [[k, v["text"], f"{v['tol']:g} {v['unit']}", "✔" if v["ok"] else "✘"]
           for k, v in g["final"].items() if v["text"]]
    out.append("no step with a final result" if not fin else
               "#table(columns: (auto, 1fr, auto, auto), [*result*], [*error*], [*tolerance*], "
               f"[*ok*], {_cells(fin)})")
    out.append("== Findings written")
    fr = [[s, r["cause"], r["saw"], r["action"]] for s, r in g["findings"].items()]
    out.append("none" if not fr else "#table(columns: (auto, auto, 1fr, 1fr), [*step*], "
               f"[*cause*], [*saw*], [*action*], {_cells(fr)})")
    out.append(f"Steps with a result: {escape(', '.join(g['steps_done']) or 'none')}.")
    return "\n\n".join(out)


def typst_source(key: dict, grades: list[dict], summary: list[str], date: str) -> str:
    """The typst markup of the course PDF."""
    from calibkit.workflow.course.grading import _row
    from calibkit.report import escape

    rows = [_row(g) for g in grades]
    cols = ["rank", "trainee", "score", "passed", "found", "faults", "false_alarms",
            "kin_true_rms_mm", "tcp_err_mm", "mass_err_kg", "handeye_err_mm"]

    def f(v):
        return "–" if v is None else f"{v:.3f}" if isinstance(v, float) else str(v)

    table = [[f(r[c]) for c in cols] for r in rows]
    names = ["rank", "trainee", "score", "passed", "found", "faults", "false alarms",
             "true kin. error mm", "TCP error mm", "mass error kg", "hand-eye error mm"]
    head = ", ".join(f"[*{escape(c)}*]" for c in names)
    parts = [_HEAD, f"= Course {escape(key['course'])}: grades ({escape(date)})",
             f"{len(grades)} trainees, robot {escape(key['robot'])}.",
             f"#text(size: 8pt, table(columns: {len(cols)}, {head}, {_cells(table)}))",
             "== Where the class struggled",
             "\n".join(f"- {escape(s)}" for s in summary)]
    parts += [_trainee_page(g, key["course"], date) for g in grades]
    return "\n\n".join(parts) + "\n"


def build_pdf(path, key: dict, grades: list[dict], summary: list[str], date: str) -> Path:
    """Compile :func:`typst_source` to ``path`` (the ``.typ`` source beside it)."""
    import typst

    from calibkit.cell import atomic_write_bytes

    path = Path(path)
    src = typst_source(key, grades, summary, date)
    atomic_write_bytes(path.with_suffix(".typ"), src.encode())
    try:
        pdf = typst.compile(src.encode(), ignore_system_fonts=True)
    except typst.TypstError as e:
        raise CalibkitError(f"typst could not compile the course grades: {e.message}.",
                            where=str(path.with_suffix(".typ")),
                            fix="a trainee or scenario name with typst markup can cause this: "
                                "rename it, or compile the .typ beside the PDF to see where.") from None
    return atomic_write_bytes(path, pdf)
