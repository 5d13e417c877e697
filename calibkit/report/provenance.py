"""Provenance appendix of the report (one table, each file once) and its JSON sidecar.

The PDF shows every file of the cell once — raw files as received, each step's sealed files,
the robot model — with the first 12 hex digits of its sha256 and which results used it; the
full hashes, software versions and each result's upstream/input hashes go to
``report/provenance.json`` next to the PDF (:func:`provenance_record`), which a script checks
with ``sha256sum``.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import platform

from calibkit.cell import Cell
from calibkit.core.errors import CellError
from calibkit.report import Markup, code, escape, table

__all__ = ["provenance_record", "provenance_appendix", "SHORT"]

SHORT = 12  #: hex digits of a sha256 shown in the PDF
_SOFTWARE = ("numpy", "scipy", "pin", "pyyaml", "typst")


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _seal(cell: Cell, step: str) -> dict:
    try:
        return json.loads((cell.step_dir(step) / "seal.json").read_text(encoding="utf-8")).get(
            "files") or {}
    except (OSError, ValueError):
        return {}


def provenance_record(cell: Cell, rows, version: str, robot_text: str) -> dict:
    """Everything the appendix shows, with full hashes (the sidecar's content).

    Returns
    -------
    dict
        ``schema``, ``cell``, ``software`` {package: version}, ``model`` {source, sha256},
        ``files``: list of {path, kind, bytes, sha256, source, used_by}, ``results``:
        {step: {state, created, sha256, upstream, inputs}}.
    """
    files: dict[str, dict] = {}
    for n in cell.raw_names():
        i = cell.raw_info(n)
        files[f"raw/{n}"] = {"path": f"raw/{n}", "kind": "raw",
                             "bytes": i.get("size"), "sha256": i.get("sha256"),
                             "source": i.get("source") or "", "used_by": []}
    results = {}
    for r in rows:
        if r.state == "not run":
            continue
        d = cell.step_dir(r.step)
        seal = _seal(cell, r.step)
        try:
            res = cell.read_result(r.step)
        except CellError:
            results[r.step] = {"state": "unreadable"}
            continue
        prov = res.provenance
        results[r.step] = {"state": r.state, "created": prov.get("created"),
                           "sha256": res.sha256, "upstream": prov.get("upstream") or {},
                           "inputs": prov.get("inputs") or {}, "model": prov.get("model")}
        for p in sorted(d.iterdir()):
            if not p.is_file() or p.name in ("seal.json", "checklist.json"):
                continue
            rel = f"steps/{r.step}/{p.name}"
            h = res.sha256 if p.name == "result.json" else seal.get(p.name)
            if h is None:
                h = hashlib.sha256(p.read_bytes()).hexdigest()
            files[rel] = {"path": rel, "kind": "result" if p.name == "result.json" else
                          "sealed" if p.name in seal else "not sealed",
                          "bytes": p.stat().st_size, "sha256": h, "source": "", "used_by": []}
        for name, h in (prov.get("inputs") or {}).items():
            f = files.get(f"raw/{name}")
            if f is not None:
                f["used_by"].append(r.step if h == f["sha256"] else f"{r.step} (other version)")
        for up, h in (prov.get("upstream") or {}).items():
            f = files.get(f"steps/{up}/result.json")
            if f is not None:
                f["used_by"].append(r.step if h == f["sha256"] else f"{r.step} (older result)")
    return {"schema": "calibkit.provenance/1", "cell": cell.name,
            "software": {"calibkit": version, "python": platform.python_version(),
                         **{d: _version(d) for d in _SOFTWARE}},
            "model": {"source": robot_text, "sha256": cell.model_sha256()},
            "files": list(files.values()), "results": results}


def _breakable(path: str) -> str:
    """A path with zero-width spaces after ``/`` and ``_`` so a narrow column can wrap it."""
    return path.replace("/", "/\u200b").replace("_", "_\u200b")


def provenance_appendix(record: dict, sidecar_name: str = "provenance.json") -> str:
    """Typst markup of the appendix: software, model, then one table of files."""
    sw = record["software"]
    out = ["#pagebreak(weak: true)\n= Appendix: provenance\n",
           escape(f"Every file of the cell once, with the first {SHORT} hex digits of its sha256 "
                  "(raw: as received; sealed: written by its step with result.json, hash in "
                  "seal.json; not sealed: figures and plans beside the result); "
                  f"the full hashes are in report/{sidecar_name} beside this PDF. Software: "
                  + ", ".join(f"{k} {v}" for k, v in sw.items()) + ". Robot model: "
                  + record["model"]["source"] + ", ") + code(record["model"]["sha256"][:SHORT])
           + ".\n\n"]
    rows = []
    for f in record["files"]:
        used = ", ".join(dict.fromkeys(f["used_by"]))
        role = f["kind"] + (f"; used by {used}" if used else "")
        name = escape(_breakable(f["path"]))
        if f["source"]:
            name = Markup(f"{name} #text(fill: luma(90))[(from {escape(_breakable(f['source']))})]")
        rows.append((name, str(f["bytes"] if f["bytes"] is not None else "–"),
                     code((f["sha256"] or "–")[:SHORT]), _breakable(role)))
    if rows:
        out.append("#[#set text(size: 7.5pt)\n#set table(inset: (x: 3pt, y: 2.5pt))\n" + table(
            ["File", "Bytes", "sha256", "Role"], rows,
            columns="(2.2fr, auto, auto, 1fr)") + "]\n")
    else:
        out.append("_No file is stored in this cell yet._\n")
    if not record["results"]:
        out.append("_No step has been run._\n")
    return "".join(out)
