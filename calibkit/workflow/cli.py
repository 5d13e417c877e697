"""The ``calibkit`` command line.

::

    calibkit new CELL --robot ur10e --virtual [--seed N]
    calibkit new CELL --urdf FILE [--base-frame B] [--tool-frame T] [--joints a,b,c]
    calibkit new CELL --mdh FILE
    calibkit status CELL
    calibkit import CELL STEP FILE... [--kind K] [--role R]
    calibkit run CELL [--step S | --from S] [--skip S,...] [--smoke] [--confirm ITEM,...|all]
                 [--operator NAME] [--no-report]
    calibkit report CELL [--out FILE] [--date YYYY-MM-DD] [--customer C] [--serial S] [--operator O]
    calibkit demo [--out DIR] [--smoke]
    calibkit new CELL --robot ur10e --scenario NAME      (a training cell with a deliberate fault)
    calibkit course new COURSE --trainees N [--faults none,one,two|NAME,...] [--seed S]
    calibkit course grade COURSE [--out DIR]
    calibkit findings CELL STEP --saw TEXT --cause KEY --action TEXT
    calibkit sample-data [--out sample_data/03_collect] [--seed 7]
    calibkit identify --model (URDF | MDH file | robot) [--base-frame B] [--tool-frame T]
                      [--joints j1,j2,...] --data TRAIN.csv [--eval A.csv B.csv ...]
                      [--level frames|offsets|full|full+compliance] [--points first|all]
                      [--reregister-eval] [--eval-point [SET=]X,Y,Z (mm, tool frame)]
                      [--priors off|default|evidence|FILE]
                      [--select auto|press|none]
                      [--weighting auto|instrument|uniform] [--json OUT.json]
                      (--level a,b,c: several levels in one run, with a summary table)

Subcommands live in :data:`SUBCOMMANDS`; add one with the :func:`subcommand` decorator (import
heavy modules inside the ``run`` function so that ``calibkit --help`` stays fast)::

    def _configure(p):
        p.add_argument("cell")

    @subcommand("identify", "run the kinematic identification on a cell", _configure)
    def _identify(args):
        from calibkit.core.identification import ...
        return 0

Errors from calibkit (:class:`~calibkit.core.errors.CalibkitError`) are printed as ``error: ...`` on
stderr with exit code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from calibkit.core.errors import CalibkitError


@dataclass(frozen=True)
class Subcommand:
    """A subcommand: ``configure(parser)`` adds its arguments, ``run(args)`` -> exit code."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int | None]


SUBCOMMANDS: dict[str, Subcommand] = {}


def subcommand(name: str, help: str,
               configure: Callable[[argparse.ArgumentParser], None] | None = None):
    """Decorator registering ``run(args) -> int`` as the subcommand ``name``."""

    def deco(run):
        SUBCOMMANDS[name] = Subcommand(name, help, configure or (lambda p: None), run)
        return run

    return deco


# ---- new ------------------------------------------------------------------------------------
def _configure_new(p: argparse.ArgumentParser) -> None:
    p.add_argument("cell", help="folder of the new cell")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--robot", help="built-in robot model (ur10e, irb2600, kinova_gen3)")
    src.add_argument("--urdf", metavar="FILE", help="URDF of the robot (copied into the cell)")
    src.add_argument("--mdh", metavar="FILE", help="MDH table (.yaml) of the robot (copied in)")
    p.add_argument("--base-frame", help="model frame the calibration starts from")
    p.add_argument("--tool-frame", help="model frame the calibration ends at (flange or tool)")
    p.add_argument("--joints", help="comma-separated active joints (default: all movable joints)")
    p.add_argument("--virtual", action="store_true", help="virtual cell (calibkit.sim)")
    p.add_argument("--seed", type=int, help="virtual cell seed (implies --virtual; default 0)")
    p.add_argument("--name", help="cell name (default: folder name)")
    p.add_argument("--scenario", help="training scenario with a deliberate fault (implies "
                   "--virtual); see docs/training.md")
    p.add_argument("--force", action="store_true", help="replace an existing cell at CELL")
    g = p.add_argument_group("a real cell's own settings (docs/cell_yaml.md; not given: blank)")
    g.add_argument("--goal-mm", type=float, help="accuracy goal: mean error on hold-out poses, mm")
    g.add_argument("--instrument", help="laser_tracker | mocap | camera | probe | cmm | other")
    g.add_argument("--instrument-mpe-um", type=float, help="instrument MPE, constant term, µm")
    g.add_argument("--instrument-mpe-um-per-m", type=float, help="instrument MPE per metre, µm/m")
    g.add_argument("--payload-kg", type=float, help="payload the controller declares, kg")
    g.add_argument("--payload-com-mm", metavar="X,Y,Z", help="its centre of mass, tool frame, mm")
    g.add_argument("--tcp-mm", metavar="X,Y,Z", help="declared TCP in the flange frame, mm")
    g.add_argument("--tcp-rpy-deg", metavar="R,P,Y", help="declared TCP orientation, deg")
    g.add_argument("--board", help="hand-eye ChArUco board: SXxSY,SQUARE_MM,MARKER_MM,DICT "
                   "(e.g. 5x7,30,22,DICT_5X5_100)")
    g.add_argument("--customer", help="customer (report)")
    g.add_argument("--serial", help="robot serial number (report)")
    g.add_argument("--operator", help="commissioning engineer (report)")


def _settings(args) -> dict:
    from calibkit.cell_config import parse_board, parse_xyz

    xyz = {k: parse_xyz(getattr(args, k), "--" + k.replace("_", "-")) if getattr(args, k)
           else None for k in ("payload_com_mm", "tcp_mm", "tcp_rpy_deg")}
    if args.tcp_mm and not args.tcp_rpy_deg:
        xyz["tcp_rpy_deg"] = [0.0, 0.0, 0.0]
    return {"goal_mm": args.goal_mm, "instrument": args.instrument,
            "mpe_um": args.instrument_mpe_um, "mpe_um_per_m": args.instrument_mpe_um_per_m,
            "payload_kg": args.payload_kg, **xyz,
            "board": (parse_board(args.board), args.board)[1] if args.board else None,
            "customer": args.customer, "serial": args.serial, "operator": args.operator}


def _tool_frame_candidates(urdf) -> list[str]:
    """Leaf links of a URDF (links no joint starts from): the usual tool frames."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError):
        return []
    up = {j.find("child").get("link"): j.find("parent").get("link") for j in root.iter("joint")
          if j.find("parent") is not None and j.find("child") is not None}

    def depth(link):
        d = 0
        while link in up and d < 1000:
            link, d = up[link], d + 1
        return d

    leaves = [ln.get("name") for ln in root.iter("link") if ln.get("name") not in up.values()]
    return sorted(leaves, key=depth, reverse=True)  # the ends of the longest chains first


@subcommand("new", "create a cell folder", _configure_new)
def _new(args: argparse.Namespace) -> int:
    from calibkit.cell import Cell

    joints = [j.strip() for j in args.joints.split(",") if j.strip()] if args.joints else None
    if args.scenario:
        from calibkit.workflow.scenarios import SCENARIOS

        if args.scenario not in SCENARIOS:
            raise CalibkitError(f"Unknown training scenario {args.scenario!r}.",
                                fix=f"Use one of {sorted(SCENARIOS)} (docs/training.md).")
    virtual = args.virtual or args.seed is not None or bool(args.scenario)
    source = args.robot or args.urdf or args.mdh
    has_model = args.robot is not None or Path(source).is_file()  # else Cell.create: "not found"
    if has_model and importlib.util.find_spec("calibkit.core.kinematics") is not None:
        from calibkit.core.kinematics import load_model

        # catch a bad model file or frame name now, before anything is written
        try:
            load_model(source, base_frame=args.base_frame, tool_frame=args.tool_frame,
                       joints=joints)
        except CalibkitError as e:
            if not (args.urdf and not args.tool_frame):
                raise
            cands = _tool_frame_candidates(args.urdf)
            raise CalibkitError(f"Which frame is the tool? The URDF's default end ({e.what}) "
                                "does not work.", where=args.urdf,
                                fix="give --tool-frame, one of: " + ", ".join(cands[:30])
                                + ("" if len(cands) <= 30 else ", …")) from None
    cell = Cell.create(args.cell, robot=args.robot, model_file=args.urdf or args.mdh,
                       base_frame=args.base_frame, tool_frame=args.tool_frame, joints=joints,
                       virtual_seed=(args.seed or 0) if virtual else None,
                       name=args.name, overwrite=args.force,
                       settings=None if virtual else _settings(args))
    if args.scenario:
        from calibkit.workflow.scenarios import apply_scenario

        apply_scenario(cell, args.scenario)
    kind = f"virtual, seed {cell.virtual_seed}" if cell.virtual_seed is not None else "real cell"
    if args.scenario:
        kind += f", training scenario {args.scenario}"
    print(f"created cell {cell.name!r} at {cell.path} (robot {cell.robot['source']}, {kind})")
    print(f"next: {cell.next_action()}")
    return 0


# ---- status ---------------------------------------------------------------------------------
def _configure_cell(p: argparse.ArgumentParser) -> None:
    p.add_argument("cell", help="cell folder")


def format_status(cell) -> str:
    """The ``calibkit status`` table of a cell, as text."""
    from calibkit import inputs
    from calibkit.headlines import headline
    from calibkit.core.numbers import plain

    inputs.load_all()
    rows = cell.status()
    if cell.sealed:  # a course cell: its seed and faults stay sealed (no key needed here)
        kind = "virtual, training course"
    else:
        kind = f"virtual, seed {cell.virtual_seed}" if cell.virtual_seed is not None else "real cell"
    if cell.scenario:
        kind += f", training scenario {cell.scenario}"
    lines = [f"cell {cell.name} ({cell.robot['source']}, {kind}): {cell.path}", ""]
    from calibkit.seal import model_problem

    if model_problem(cell):  # said once, above the table, not only as each step's reason
        lines.insert(1, f"warning: {model_problem(cell)}")
    w = max(len(r.step) for r in rows)
    lines.append(f"{'step':<{w}}  {'state':<7}  headline")
    for r in rows:
        head = plain(headline(r.step, r.summary)) if r.summary else ""
        lines.append(f"{r.step:<{w}}  {r.state:<7}  {head}".rstrip())
        if r.reason:
            lines.append(f"{'':<{w}}  {'':<7}  why: {r.reason}")
        rows_in = inputs.input_rows(cell, r.step)
        if rows_in:
            have = ", ".join(f"{x['kind']} ({x['files']})" for x in rows_in if x["files"])
            need = ", ".join(x["kind"] + ("" if x["required"] else " (optional)")
                             for x in rows_in if not x["files"])
            lines.append(f"{'':<{w}}  {'':<7}  inputs: {have or 'none'}"
                         + (f"; missing: {need}" if need else ""))
    lines += ["", f"next: {cell.next_action()}"]
    return "\n".join(lines)


@subcommand("status", "show which steps are done, stale or not run", _configure_cell)
def _status(args: argparse.Namespace) -> int:
    from calibkit.cell import Cell

    print(format_status(Cell.open(args.cell)))
    return 0


# ---- import ---------------------------------------------------------------------------------
def _configure_import(p: argparse.ArgumentParser) -> None:
    p.add_argument("cell", help="cell folder")
    p.add_argument("step", help="the step that reads the files: 01_master or master, 02_warmup "
                   "or warmup, collect, tcp_frames, payload, handeye, validate")
    p.add_argument("files", nargs="+", metavar="FILE", help="files exactly as exported")
    p.add_argument("--kind", help="the files' kind (default: detected from each header)")
    p.add_argument("--role", help="the files' role where the kind has roles "
                   "(collect: train or validation)")


@subcommand("import", "check a real cell's exported files and store them in the cell",
            _configure_import)
def _import(args: argparse.Namespace) -> int:
    from calibkit import inputs
    from calibkit.cell import Cell

    cell = Cell.open(args.cell)
    inputs.load_all()
    step = inputs.step_name(args.step)
    for f in args.files:
        name, summary = inputs.import_file(cell, step, f, kind_name=args.kind, role=args.role)
        print(f"stored raw/{name}: {summary}")
    miss = inputs.missing(cell, step)
    if miss:
        print(f"{step} still needs: " + "; ".join(
            f"{k.title} (--kind {k.name}, {k.doc})" for k in miss))
    else:
        print(f"{step} has its required inputs: `calibkit run {cell.path} --step "
              f"{inputs.SHORT_NAMES[step]}` (or its notebook) runs it")
    return 0


# ---- run ------------------------------------------------------------------------------------
def _configure_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("cell", help="cell folder (real or virtual)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--step", help="run only this step")
    which.add_argument("--from", dest="from_step", help="run this step and the later ones")
    p.add_argument("--skip", default="", help="comma-separated steps not applicable to this "
                   "cell (e.g. handeye without a camera); reported as not run")
    p.add_argument("--smoke", action="store_true", help="small, fast sizes")
    p.add_argument("--confirm", default="", help="manual safety items the operator confirms "
                   "(comma-separated keys, or 'all'); recorded with --operator")
    p.add_argument("--operator", help="who confirms (default: cell.yaml site.operator)")
    p.add_argument("--no-report", action="store_true", help="do not build the PDF at the end")


@subcommand("run", "execute the notebooks headless on a cell and build its report", _configure_run)
def _run(args: argparse.Namespace) -> int:
    from calibkit.workflow.run import run_cell, select_steps

    steps = select_steps(args.step, args.from_step, [s for s in args.skip.split(",") if s])
    run_cell(args.cell, steps, smoke=args.smoke, confirm=args.confirm.split(","),
             operator=args.operator, report=not args.no_report)
    return 0


# ---- report ---------------------------------------------------------------------------------
def _configure_report(p: argparse.ArgumentParser) -> None:
    _configure_cell(p)
    p.add_argument("--out", metavar="FILE", help="PDF to write (default CELL/report/report.pdf)")
    p.add_argument("--date", help="date of the run shown in the report, YYYY-MM-DD (default today)")
    p.add_argument("--customer", help="customer on the first page (default: cell.yaml site)")
    p.add_argument("--serial", help="robot serial number (default: cell.yaml site)")
    p.add_argument("--operator", help="commissioning engineer (default: cell.yaml site)")


@subcommand("report", "build the PDF report of a cell", _configure_report)
def _report(args: argparse.Namespace) -> int:
    from calibkit.cell import Cell
    from calibkit.workflow.report_builder import build_report

    site = {"customer": args.customer, "robot_serial": args.serial, "operator": args.operator}
    print(build_report(Cell.open(args.cell), output=args.out, date=args.date, site=site))
    return 0


# ---- demo -----------------------------------------------------------------------------------
def _configure_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", metavar="DIR", default="calibkit-demo",
                   help="folder of the demo cell (default ./calibkit-demo)")
    p.add_argument("--smoke", action="store_true", help="small, fast sizes")


@subcommand("demo", "run the whole workflow on a virtual cell", _configure_demo)
def _demo(args: argparse.Namespace) -> int:
    from calibkit.workflow.demo import run_demo

    run_demo(Path(args.out), smoke=args.smoke)  # prints where the notebooks and PDF are
    return 0


# ---- course (training courses: calibkit/workflow/course/cli.py) ---------------------------------------
def _configure_course(p: argparse.ArgumentParser) -> None:
    from calibkit.workflow.course.cli import configure

    configure(p)


@subcommand("course", "a training course: trainee cells with sealed faults, grading",
            _configure_course)
def _course(args: argparse.Namespace) -> int:
    from calibkit.workflow.course.cli import run

    return run(args)


def _configure_findings(p: argparse.ArgumentParser) -> None:
    from calibkit.workflow.course.cli import configure_findings

    configure_findings(p)


@subcommand("findings", "record a step's findings (what looked wrong, cause, action)",
            _configure_findings)
def _findings(args: argparse.Namespace) -> int:
    from calibkit.workflow.course.cli import run_findings

    return run_findings(args)


# ---- main -----------------------------------------------------------------------------------
def _configure_identify(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, help="URDF, MDH table (.yaml) or built-in robot name")
    p.add_argument("--base-frame", help="URDF base frame")
    p.add_argument("--tool-frame", help="URDF tool frame")
    p.add_argument("--joints", help="comma-separated active joints (URDF)")
    p.add_argument("--data", required=True, help="training measurements (ipa, FIGAROH or "
                   "calibkit CSV)")
    p.add_argument("--eval", nargs="*", default=[], metavar="CSV", help="hold-out sets")
    p.add_argument("--level", default="full",
                   help="frames | offsets | full | full+compliance, or several comma-separated "
                        "(e.g. frames,offsets,full: one table each and a summary)")
    p.add_argument("--points", choices=("first", "all"), default="first",
                   help="use the first target point only, or every point of the rigid body")
    p.add_argument("--reregister-eval", action="store_true",
                   help="refit the instrument frame and target offsets on each evaluation set")
    p.add_argument("--eval-point", action="append", type=_eval_point, metavar="[SET=]X,Y,Z",
                   help="an --eval set's own target point, known in the tool frame, mm "
                        "(separate from the training targets; repeat for each measured point); "
                        "SET= (the eval file's name) gives it to that set only, without it to "
                        "every --eval set")
    p.add_argument("--payload-kg", type=float, default=0.0, help="declared payload (compliance)")
    p.add_argument("--robust", choices=("huber", "soft_l1"), help="robust loss")
    p.add_argument("--select", choices=("auto", "press", "none"), default="auto",
                   help="parameter selection: fit only the parameters that lower the "
                        "leave-one-pose-out error (press), all identifiable ones (none), or "
                        "press when poses are few (auto, default)")
    p.add_argument("--weighting", choices=("auto", "instrument", "uniform"), default="auto",
                   help="residual weights: the instrument's stated σ combined with the model's "
                        "residual level (auto, default), the stated σ alone, or equal")
    p.add_argument("--priors", default="off", metavar="off|default|evidence|FILE",
                   help="tolerance priors (MAP identification): each parameter held near its "
                        "nominal by a Gaussian prior; default = ±1 mm lengths, ±0.1° angles, "
                        "±0.5° joint zeros; evidence = those tolerances scaled by the factor "
                        "of highest model evidence (0.1…20); FILE = YAML {length_mm, "
                        "angle_deg, joint_zero_deg, joint_zero_mm, scale, parameters: {name: "
                        "value}}; off (default) = plain least squares")
    p.add_argument("--json", metavar="OUT.json", help="write the full result as JSON")


def _eval_point(text: str):
    """``[SET=]X,Y,Z`` (mm) → (set name or None, (3,) m) (argparse type of ``--eval-point``)."""
    name, _, xyz = text.rpartition("=")
    return (name.strip() or None), _xyz_mm(xyz)


def _xyz_mm(text: str):
    """``X,Y,Z`` in mm → (3,) m (argparse type of ``--eval-point``)."""
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 3 or not all(abs(x) < 1e5 for x in v):
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,Z in mm (e.g. 0,0,150)")
    return [x * 1e-3 for x in v]


@subcommand("identify", "identify a kinematic model from measurement files", _configure_identify)
def _identify(args: argparse.Namespace) -> int:
    from calibkit.cell import atomic_write_json, to_jsonable
    from calibkit.core.identification import format_summary, format_table, identify_and_evaluate
    from calibkit.core.identification.priors import resolve_priors
    from calibkit.io import read_measurements
    from calibkit.core.kinematics import load_model

    joints = [j.strip() for j in args.joints.split(",")] if args.joints else None
    levels = [lv.strip() for lv in args.level.split(",") if lv.strip()]
    if not levels:
        raise CalibkitError(f"--level {args.level!r} names no identification level.",
                            where="command line, --level", fix="Use frames, offsets, full or full+compliance (or several, "
                                "comma-separated).")
    if not (args.payload_kg >= 0 and args.payload_kg < 1e4):  # also refuses nan
        raise CalibkitError(f"--payload-kg {args.payload_kg} is not a payload mass.",
                            where="command line, --payload-kg", fix="Give the payload in kg, 0 or more (0 = none).")
    priors = resolve_priors(args.priors, where="command line, --priors")
    model = load_model(args.model, base_frame=args.base_frame, tool_frame=args.tool_frame,
                       joints=joints)

    def read(path):
        _, ms = read_measurements(path, joint_names=model.joint_names)
        ms.source = Path(path).name
        return ms if args.points == "all" else ms.with_points([0])

    train = read(args.data)
    evals = {Path(p).name: read(p) for p in args.eval}
    eval_points = None
    if args.eval_point:  # the eval sets' own point(s): their first len(points) points
        named = {nm for nm, _ in args.eval_point if nm is not None}
        unknown = sorted(nm for nm in named if nm not in evals)
        if unknown:
            raise CalibkitError(f"--eval-point names {unknown}, which are not --eval sets.",
                                where="command line, --eval-point",
                                fix=f"Use SET= with one of {sorted(evals)} (the file name), "
                                    "or no SET= for every set.")
        common = [xyz for nm, xyz in args.eval_point if nm is None]
        eval_points = {}
        for n in evals:
            own = [xyz for nm, xyz in args.eval_point if nm == n] or common
            if own:
                eval_points[n] = own
                k = len(own)
                if evals[n].n_points >= k:
                    evals[n] = evals[n].with_points(list(range(k)))
    reports = {}
    for level in levels:
        _, report = identify_and_evaluate(model, train, evals, level=level,
                                          reregister_eval=args.reregister_eval,
                                          eval_points=eval_points, payload_kg=args.payload_kg, robust=args.robust,
                                          select=None if args.select == "none" else args.select,
                                          weighting=args.weighting, priors=priors)
        report["model"] = {"source": str(args.model), "joints": model.joint_names}
        reports[level] = report
        print(format_table(report))
        print()
    if len(levels) > 1:
        print(format_summary(reports))
    if args.json:
        out = reports[levels[0]] if len(levels) == 1 else {"levels": reports}
        atomic_write_json(Path(args.json), to_jsonable(out, args.json))
        print(f"wrote {args.json}")
    return 0


def _configure_sample(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="sample_data/03_collect", help="output folder")
    p.add_argument("--seed", type=int, default=7, help="virtual cell seed")


@subcommand("sample-data", "regenerate the recorded demo cell (sample_data/)", _configure_sample)
def _sample_data(args: argparse.Namespace) -> int:
    from calibkit.workflow.sample import main as sample_main

    return sample_main(["--out", args.out, "--seed", str(args.seed)])


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    import calibkit

    parser = argparse.ArgumentParser(prog="calibkit", description="Guided robot calibration.")
    parser.add_argument("--version", action="version", version=f"calibkit {calibkit.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for cmd in SUBCOMMANDS.values():
        cmd.configure(sub.add_parser(cmd.name, help=cmd.help, description=cmd.help))
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``calibkit`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, usage errors (argparse already printed them)
        return e.code if isinstance(e.code, int) else 2
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(SUBCOMMANDS[args.command].run(args) or 0)
    except CalibkitError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
