"""The ``calibkit course`` and ``calibkit findings`` subcommands (registered in
:mod:`calibkit.workflow.cli`)::

    calibkit course new COURSE --trainees N|NAME,... [--faults none,one,two|NAME,...] [--seed S]
    calibkit course grade COURSE [--out DIR] [--date YYYY-MM-DD] [--no-pdf]
    calibkit findings CELL STEP [--saw TEXT] --cause KEY [--action TEXT]
"""

from __future__ import annotations

import argparse

from calibkit.core.errors import DataError

__all__ = ["configure", "run", "configure_findings", "run_findings"]


def configure(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="course_command", metavar="ACTION")
    n = sub.add_parser("new", help="one sealed virtual cell per trainee, and the trainer's key")
    n.add_argument("course", help="course folder")
    n.add_argument("--trainees", required=True,
                   help="number of trainees, or comma-separated names (folder names)")
    n.add_argument("--faults", default="none,one,two",
                   help="fault counts (none, one, two) and/or scenario names to draw from "
                        "(default none,one,two from every scenario; docs/training.md)")
    n.add_argument("--seed", type=int, help="seed of the draw (default random)")
    n.add_argument("--robot", default="ur10e", help="built-in robot (default ur10e)")
    n.add_argument("--robot-seeds", help="comma-separated virtual robot seeds, one per trainee "
                   "(default drawn)")
    n.add_argument("--force", action="store_true", help="start an existing course again")
    g = sub.add_parser("grade", help="grade every trainee against the key and the truth")
    g.add_argument("course", help="course folder")
    g.add_argument("--out", help="output folder (default COURSE/trainer/grading)")
    g.add_argument("--date", help="date on the certificates, YYYY-MM-DD (default today)")
    g.add_argument("--no-pdf", action="store_true", help="table and summary only")


def run(args: argparse.Namespace) -> int:
    if args.course_command == "new":
        from calibkit.workflow.course.cells import new_course

        t = args.trainees.strip()
        trainees = int(t) if t.isdigit() else [x.strip() for x in t.split(",") if x.strip()]
        key = new_course(args.course, trainees, faults=args.faults, seed=args.seed,
                         robot=args.robot, force=args.force,
                         robot_seeds=_ints(args.robot_seeds, "--robot-seeds"))
        n = {k: sum(len(e["faults"]) == k for e in key["trainees"]) for k in (0, 1, 2)}
        print(f"course {key['course']}: {len(key['trainees'])} trainee cells in "
              f"{args.course}/trainees/ ({n[0]} fault-free, {n[1]} with one fault, {n[2]} "
              "with two)")
        print(f"trainer's key: {args.course}/trainer/ (key.json, course.key) — keep it away "
              "from the trainees; their notebooks find course.key in the course folder or "
              "through $CALIBKIT_COURSE_KEY")
        print(f"grade with: calibkit course grade {args.course}")
        return 0
    if args.course_command == "grade":
        from calibkit.workflow.course.grading import format_table, grade_course

        res = grade_course(args.course, out=args.out, date=args.date, pdf=not args.no_pdf)
        print(format_table(res["grades"]))
        print()
        print("where the class struggled:")
        for line in res["summary"]:
            print(f"  {line}")
        print(f"\nwrote {res['csv']}" + (f" and {res['pdf']}" if res["pdf"] else ""))
        return 0
    raise DataError("calibkit course needs an action.", where="command line",
                    fix="`calibkit course new COURSE --trainees N` or `calibkit course grade "
                        "COURSE`.")


def _ints(text, flag):
    if not text:
        return None
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise DataError(f"{flag} {text!r} is not comma-separated whole numbers.",
                        where="command line", fix=f"e.g. {flag} 7,11,23.") from None


def configure_findings(p: argparse.ArgumentParser) -> None:
    from calibkit.workflow.course.findings import CAUSES

    p.add_argument("cell", help="cell folder")
    p.add_argument("step", help="the step (01_master or master, ...)")
    p.add_argument("--saw", default="", help="what looked wrong (free text)")
    p.add_argument("--cause", default="none", help="suspected cause: " + ", ".join(CAUSES))
    p.add_argument("--action", default="", help="action taken (free text)")
    p.add_argument("--by", help="who writes them (default cell.yaml site.operator)")


def run_findings(args: argparse.Namespace) -> int:
    from calibkit.cell import Cell
    from calibkit.workflow.course.findings import record

    cell = Cell.open(args.cell)
    rec = record(cell, args.step, {"saw": args.saw, "cause": args.cause,
                                   "action": args.action}, by=args.by)
    note = "" if rec["result_sha256"] else " (the step has no result yet)"
    print(f"findings of {rec['step']} recorded in {cell.step_dir(rec['step'])}/findings.json"
          f"{note}: cause {rec['cause']}")
    return 0
