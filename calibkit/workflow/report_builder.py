"""Assemble the typst source of a cell's report and compile it to PDF."""

from __future__ import annotations

import datetime as _dt
import importlib
import importlib.metadata
import importlib.util
import os
import pkgutil
import platform
from pathlib import Path

from calibkit.cell import STEP_TITLES, Cell, atomic_write_bytes
from calibkit.core.errors import CalibkitError, CellError

TEMPLATE = Path(__file__).resolve().parents[1] / "report" / "report.typ"
_SOFTWARE = ("numpy", "scipy", "pin", "pyyaml", "typst")


def load_section_modules() -> None:
    """Import every step's ``report`` module (``calibkit.steps.<step>.report``) so that their
    sections are registered."""
    import calibkit.steps as pkg

    for info in pkgutil.iter_modules(pkg.__path__):
        if info.ispkg and importlib.util.find_spec(f"calibkit.steps.{info.name}.report"):
            importlib.import_module(f"calibkit.steps.{info.name}.report")


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _robot_text(cell: Cell) -> str:
    r = cell.robot
    text = str(r["source"])
    frames = [f for f in (r.get("base_frame"), r.get("tool_frame")) if f]
    if len(frames) == 2:
        text += f" ({frames[0]} → {frames[1]})"
    if r.get("joints"):
        text += f", joints {', '.join(r['joints'])}"
    return text


def _cover(cell: Cell, date: str, version: str) -> str:
    from calibkit.report import escape, typst_str

    site = cell.config.get("site") or {}
    fields = [("Customer", site.get("customer")), ("Robot serial number", site.get("robot_serial")),
              ("Operator", site.get("operator"))]
    seed = cell.virtual_seed
    kind = "real cell" if seed is None else f"virtual cell (calibkit.sim, seed {seed})"
    farg = ", ".join(f"({typst_str(k)}, {f'[{escape(v)}]' if v else 'none'})" for k, v in fields)
    return (f"#cover(title: [Robot calibration report], name: [{escape(cell.name)}], "
            f"robot: [{escape(_robot_text(cell))}], kind: [{escape(kind)}], "
            f"date: [{escape(date)}], "
            f"version: [{escape(version)}], fields: ({farg},))\n")


def _summary(rows) -> str:
    from calibkit.report import escape, headline, typst_str

    items = []
    for r in rows:
        line = headline(r.summary) if r.state != "not run" else ""
        items.append(f"([{escape(r.step)}], [{escape(STEP_TITLES[r.step])}], {typst_str(r.state)}, "
                     f"[{escape(line)}])")
    return "= Summary\n#summary-table((\n  " + ",\n  ".join(items) + ",\n))\n"


def _section(cell: Cell, row) -> str:
    from calibkit.report import escape, section_for, typst_str

    try:
        result = cell.read_result(row.step)
    except CellError as e:
        body, meta = escape(f"This result could not be read: {e}"), "none"
    else:
        prov = result.provenance
        meta_text = (f"Result {result.sha256[:12]}, recorded {str(prov.get('created', ''))[:10]} "
                     f"with calibkit {prov.get('calibkit_version', '?')}.")
        meta = f"[{escape(meta_text)}]"
        body = section_for(row.step)(cell, result)
    reason = f"[{escape(row.reason)}]" if row.reason else "none"
    return (f"#step-section(step: [{escape(row.step)}], title: [{escape(STEP_TITLES[row.step])}], "
            f"state: {typst_str(row.state)}, reason: {reason}, meta: {meta})[\n{body}\n]\n")


def _checklists(cell: Cell, rows) -> str:
    """Who ticked each manual checklist item: the engineer, a headless script (said so), or
    the operator's confirmation of a safety item for a headless run."""
    import json

    from calibkit.report import table

    out = []
    for r in rows:
        path = cell.step_dir(r.step) / "checklist.json"
        if r.state == "not run" or not path.is_file():
            continue
        try:
            items = json.loads(path.read_text(encoding="utf-8")).get("items") or {}
        except (OSError, ValueError):
            continue
        for key, rec in items.items():
            if not isinstance(rec, dict) or not rec.get("ticked"):
                continue
            by = str(rec.get("by", ""))
            who = ("a script (headless run), not a person" if by == "headless" else
                   f"{by.split(':', 1)[1] or 'the operator'}, confirmed for a headless run"
                   if by.startswith("operator:") else by or "?")
            out.append((r.step, key.replace("_", " "), who, str(rec.get("time", ""))[:16]))
    if not out:
        return ""
    n_script = sum(1 for o in out if o[2].startswith("a script"))
    lead = (f"{n_script} of {len(out)} manual items were ticked by a script in a headless run: "
            "nobody attested them.\n" if n_script else "")
    return ("== Checklists: who ticked the manual items\n" + lead
            + table(["Step", "Item", "Ticked by", "When (UTC)"], out,
                    columns="(auto, 1fr, auto, auto)"))


def _provenance(cell: Cell, rows, version: str) -> str:
    from calibkit.report import code, table

    out = ["#pagebreak(weak: true)\n= Provenance\n", "== Software\n",
           table(["Package", "Version"],
                 [("calibkit", version), ("python", platform.python_version())]
                 + [(d, _version(d)) for d in _SOFTWARE], columns="(auto, auto)"),
           "== Robot model\n",
           table(["Source", "sha256 of spec and file"],
                 [(_robot_text(cell), code(cell.model_sha256()))], columns="(auto, 1fr)"),
           "== Raw data as received\n"]
    names = cell.raw_names()
    if names:
        info = [(n, cell.raw_info(n)) for n in names]
        out.append(table(["File", "Bytes", "sha256", "Source"],
                         [(n, str(i.get("size", "")), code(i.get("sha256", "")),
                           i.get("source", "")) for n, i in info],
                         columns="(auto, auto, auto, 1fr)"))
    else:
        out.append("_No raw files are stored in this cell._\n")
    out.append("== Step results\n")
    res_rows, used_rows = [], []
    for r in rows:
        if r.state == "not run":
            continue
        try:
            res = cell.read_result(r.step)
        except CellError:
            res_rows.append((r.step, r.state, "–", "unreadable"))
            continue
        prov = res.provenance
        res_rows.append((r.step, r.state, str(prov.get("created", ""))[:10], code(res.sha256)))
        used_rows += [(r.step, f"step {u}", code(h))
                      for u, h in (prov.get("upstream") or {}).items()]
        used_rows += [(r.step, f"raw {n}", code(h))
                      for n, h in (prov.get("inputs") or {}).items()]
    if res_rows:
        out.append(table(["Step", "State", "Recorded", "result.json sha256"], res_rows,
                         columns="(auto, auto, auto, 1fr)"))
    else:
        out.append("_No step has been run._\n")
    if used_rows:
        out.append("== What each result was computed from\n")
        out.append(table(["Step", "Used", "sha256 when used"], used_rows,
                         columns="(auto, auto, 1fr)"))
    return "\n".join(out)


def report_source(cell: Cell, date: _dt.date) -> str:
    """The complete typst source of the report (template + content), for ``root`` = cell folder."""
    from calibkit.report import escape, typst_str

    import calibkit

    load_section_modules()
    version = calibkit.__version__
    day = date.isoformat()
    rows = cell.status()
    parts = [TEMPLATE.read_text(encoding="utf-8"),
             f"#show: report-setup.with(title: {typst_str('Calibration report ' + cell.name)}, "
             f"footer-text: [{escape(cell.name)} -- calibration report -- {escape(day)}])\n",
             _cover(cell, day, version), _summary(rows)]
    if cell.next_step() is not None:
        parts.append(f"Next: {escape(cell.next_action())}\n")
    parts += [_section(cell, r) for r in rows if r.state != "not run"]
    parts.append(_checklists(cell, rows))
    parts.append(_provenance(cell, rows, version))
    return "\n".join(parts)


def build_report(cell: Cell | str | os.PathLike, output: str | os.PathLike | None = None,
                 date: _dt.date | str | None = None) -> Path:
    """Build the PDF report of a cell.

    Parameters
    ----------
    cell : Cell or path-like
        The cell (or its folder).
    output : path-like, optional
        Where to write the PDF (default ``CELL/report/report.pdf``). The typst source is written
        beside it as ``report.typ`` (compile it with ``typst compile --root CELL``).
    date : datetime.date or ISO str, optional
        Date of the run shown in the report (default: today). Same cell content and date give the
        same PDF, byte for byte.

    Returns
    -------
    Path
        The PDF, written atomically.
    """
    import typst

    if not isinstance(cell, Cell):
        cell = Cell.open(cell)
    if date is None:
        date = _dt.date.today()
    elif isinstance(date, str):
        try:
            date = _dt.date.fromisoformat(date)
        except ValueError:
            raise CalibkitError(f"Invalid report date {date!r}.", fix="use YYYY-MM-DD.") from None
    output = Path(output) if output is not None else cell.path / "report" / "report.pdf"
    source = report_source(cell, date)
    src_path = output.with_suffix(".typ")
    atomic_write_bytes(src_path, source.encode("utf-8"))
    stamp = int(_dt.datetime(date.year, date.month, date.day, tzinfo=_dt.timezone.utc).timestamp())
    try:
        pdf = typst.compile(source.encode("utf-8"), root=str(cell.path.resolve()),
                            ignore_system_fonts=True, timestamp=stamp)
    except typst.TypstError as e:
        raise CalibkitError(f"typst could not compile the report: {e.message}.",
                            where=str(src_path),
                            fix="a report section produced invalid markup; check the section "
                                "of the step named near the error in the source file.") from None
    return atomic_write_bytes(output, pdf)
