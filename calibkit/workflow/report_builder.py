"""Assemble the typst source of a cell's report and compile it to PDF."""

from __future__ import annotations

import datetime as _dt
import importlib
import importlib.metadata
import importlib.util
import os
import pkgutil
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


def checklist_rows(cell: Cell, rows) -> list[tuple[str, str, str, str]]:
    """(step, item, who ticked it, when) of every ticked manual checklist item: the engineer,
    a headless script (said so), or the operator's confirmation of a safety item for a
    headless run."""
    import json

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
    return out


def _checklists(cell: Cell, rows) -> str:
    """The table of who ticked each manual checklist item (:func:`checklist_rows`)."""
    from calibkit.report import table

    out = checklist_rows(cell, rows)
    if not out:
        return ""
    n_script = sum(1 for o in out if o[2].startswith("a script"))
    lead = (f"{n_script} of {len(out)} manual items were ticked by a script in a headless run: "
            "nobody attested them.\n" if n_script else "")
    return ("== Checklists: who ticked the manual items\n" + lead
            + table(["Step", "Item", "Ticked by", "When (UTC)"], out,
                    columns="(auto, 1fr, auto, auto)"))


def report_source(cell: Cell, date: _dt.date, site: dict | None = None) -> tuple[str, dict]:
    """The complete typst source of the report (template + content), for ``root`` = cell folder,
    and the provenance record (full hashes) for the sidecar.

    ``site``: customer / robot_serial / operator overriding ``cell.yaml`` ``site:`` (None keeps
    the cell's)."""
    from calibkit.report import escape, typst_str
    from calibkit.report.provenance import provenance_appendix, provenance_record
    from calibkit.workflow.report_summary import not_run_section, summary_page

    import calibkit

    load_section_modules()
    version = calibkit.__version__
    day = date.isoformat()
    rows = cell.status()
    who = {**cell.site, **{k: v for k, v in (site or {}).items() if v}}
    record = provenance_record(cell, rows, version, _robot_text(cell))
    parts = [TEMPLATE.read_text(encoding="utf-8"),
             f"#show: report-setup.with(title: {typst_str('Calibration report ' + cell.name)}, "
             f"footer-text: [{escape(cell.name)} -- calibration report -- {escape(day)}])\n",
             summary_page(cell, rows, day, version, who)]
    parts += [_section(cell, r) for r in rows if r.state != "not run"]
    parts.append(not_run_section(cell, rows))
    parts.append(_checklists(cell, rows))
    parts.append(provenance_appendix(record))
    return "\n".join(parts), record


def build_report(cell: Cell | str | os.PathLike, output: str | os.PathLike | None = None,
                 date: _dt.date | str | None = None, site: dict | None = None) -> Path:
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
    site : dict, optional
        ``customer``, ``robot_serial``, ``operator`` for the first page, overriding the cell's
        ``cell.yaml`` ``site:`` (``calibkit report --customer ...``).

    Returns
    -------
    Path
        The PDF, written atomically; ``provenance.json`` (every file's full sha256) is written
        beside it.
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
    source, record = report_source(cell, date, site)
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
    import json

    atomic_write_bytes(output.with_name("provenance.json"),
                       (json.dumps(record, indent=1, sort_keys=True) + "\n").encode("utf-8"))
    return atomic_write_bytes(output, pdf)
