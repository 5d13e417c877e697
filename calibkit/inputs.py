"""The file boundary: what each step reads from ``raw/<step>/``, and how files get there.

Every step reads its inputs only from files stored in the cell folder, under
``raw/<step>/<kind>/<file>``, exactly as received (:meth:`calibkit.cell.Cell.store_raw`: read-only,
hashed in ``raw/index.json``). A real cell's files come from the controller and the instruments
(``calibkit import CELL STEP FILE...``, :func:`import_file`); a virtual cell's files are written by
the virtual operator (:mod:`calibkit.workflow.virtual`) in exactly the same formats. The step
code cannot tell which.

Each step declares the *kinds* of files it reads (:class:`InputKind`: a name, a one-line title,
the reader that checks it, a sniffer that recognises it, whether it is required) with
:func:`register`; the formats are documented in ``docs/formats.md`` (an index) and ``docs/formats/<step>.md``. This module is below the
steps: it knows nothing of any step, the steps register themselves when imported
(:func:`load_all` imports every step package).
"""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from calibkit.cell import STEPS, sha256_bytes
from calibkit.core.errors import CalibkitError, CellError, DataError

__all__ = ["InputKind", "register", "kinds", "kind", "step_name", "SHORT_NAMES", "import_file",
           "store_input", "inputs", "input_paths", "missing", "input_rows", "load_all",
           "import_hint", "FORMATS_DOC"]

FORMATS_DOC = "docs/formats.md"

#: Short names of the steps (``calibkit import CELL master FILE``).
SHORT_NAMES = {"01_master": "master", "02_warmup": "warmup", "03_collect": "collect",
               "04_identify": "identify", "05_tcp_frames": "tcp_frames",
               "06_payload": "payload", "07_handeye": "handeye", "08_validate": "validate"}
_ALIASES = {"tcp": "05_tcp_frames", "frames": "05_tcp_frames", "mastering": "01_master",
            "thermal": "02_warmup", "warm-up": "02_warmup", "iso9283": "08_validate",
            "tcp-frames": "05_tcp_frames", "hand-eye": "07_handeye"}

#: The packages whose import registers each step's input kinds (see :func:`load_all`).
STEP_MODULES: dict[str, str] = {
    "01_master": "calibkit.steps.master", "02_warmup": "calibkit.steps.warmup",
    "03_collect": "calibkit.steps.collect.step", "04_identify": "calibkit.steps.identify.step",
    "05_tcp_frames": "calibkit.steps.tcp_frames", "06_payload": "calibkit.steps.payload",
    "07_handeye": "calibkit.steps.handeye", "08_validate": "calibkit.steps.validate",
}


@dataclass(frozen=True)
class InputKind:
    """One kind of file a step reads.

    Parameters
    ----------
    step : str
        The step's folder name (``"01_master"``).
    name : str
        The kind's name, also its folder under ``raw/<step>/`` (``"marks"``).
    title : str
        What the file is, in the field's words ("reference-mark joint readings").
    read : callable
        ``read(path) -> object``: the documented reader; raises :class:`DataError` (what, where,
        what to do) on a bad file. :func:`import_file` runs it before storing anything.
    sniff : callable, optional
        ``sniff(path) -> bool``: True when the file looks like this kind (a header check);
        used to detect the kind of an imported file. None: only with an explicit kind.
    required : bool
        The step cannot run without at least one file of this kind.
    roles : tuple of str
        Allowed roles (``("train", "validation")``); empty when the kind has none.
    anchor : str
        Section of the step's page ``docs/formats/<step>.md`` documenting the format.
    describe : callable, optional
        ``describe(obj) -> str``: a one-line summary of what was read ("6 joints, 2 readings").
    """

    step: str
    name: str
    title: str
    read: Callable[[Path], Any]
    sniff: Callable[[Path], bool] | None = None
    required: bool = True
    roles: tuple[str, ...] = ()
    anchor: str = ""
    describe: Callable[[Any], str] | None = None

    @property
    def doc(self) -> str:
        return f"docs/formats/{self.step}.md" + (f"#{self.anchor}" if self.anchor else "")


_REGISTRY: dict[str, dict[str, InputKind]] = {s: {} for s in STEPS}


def step_name(step: str) -> str:
    """The step's folder name from its folder name, short name or number (``"master"``,
    ``"01"`` → ``"01_master"``); CalibkitError naming the steps otherwise."""
    s = str(step).strip().lower()
    if s in _REGISTRY:
        return s
    for full, short in SHORT_NAMES.items():
        if s in (short, full[:2], full[3:], short.replace("_", "-")):
            return full
    if s in _ALIASES:
        return _ALIASES[s]
    raise CalibkitError(f"Unknown step {step!r}.",
                        fix="use one of " + ", ".join(f"{k} ({v})" for k, v in
                                                      SHORT_NAMES.items()) + ".")


def register(*new: InputKind) -> None:
    """Declare input kinds of a step (idempotent: a re-import replaces them)."""
    for k in new:
        if k.step not in _REGISTRY:
            raise CalibkitError(f"InputKind {k.name!r} names an unknown step {k.step!r}.",
                                fix="register the kind under one of calibkit.cell.STEPS.")
        if not re.fullmatch(r"[a-z][a-z0-9_]*", k.name):
            raise CalibkitError(f"InputKind name {k.name!r} must be lower_snake_case.",
                                fix=("name the kind in lower_snake_case (it is also its folder "
                                     "name)."))
        _REGISTRY[k.step][k.name] = k


def load_all() -> None:
    """Import every step package so that each registers its input kinds."""
    for mod in STEP_MODULES.values():
        importlib.import_module(mod)


def kinds(step: str) -> list[InputKind]:
    """The input kinds a step reads, in declaration order."""
    step = step_name(step)
    if step in STEP_MODULES and not _REGISTRY[step]:
        importlib.import_module(STEP_MODULES[step])
    return list(_REGISTRY[step].values())


def kind(step: str, name: str) -> InputKind:
    """One input kind of a step; CalibkitError listing the step's kinds otherwise."""
    for k in kinds(step):
        if k.name == name:
            return k
    have = ", ".join(k.name for k in kinds(step)) or "none"
    raise CalibkitError(f"Step {step_name(step)} reads no input kind {name!r}.",
                        fix=f"use one of: {have} (see {FORMATS_DOC}).")


def import_hint(cell, step: str, k: InputKind | None = None) -> str:
    """The command that imports a file for ``step`` (and kind), for error messages."""
    step = step_name(step)
    opt = f" --kind {k.name}" if k is not None and len(kinds(step)) > 1 else ""
    return (f"`calibkit import {cell.path} {SHORT_NAMES[step]} FILE{opt}` "
            f"(format: {k.doc if k is not None else FORMATS_DOC})")


def _detect(step: str, path: Path) -> InputKind:
    ks = kinds(step)
    if not ks:
        raise CalibkitError(f"Step {step} reads no files.", where=str(path),
                            fix="import its files into the step that reads them.")
    cands = []
    for k in ks:
        if k.sniff is None:
            continue
        try:
            if k.sniff(path):
                cands.append(k)
        except (OSError, UnicodeDecodeError, ValueError):
            continue
    if len(cands) == 1:
        return cands[0]
    if len(ks) == 1 and not cands:
        return ks[0]  # the reader says what is wrong with it
    names = ", ".join(k.name for k in (cands or ks))
    raise DataError(("The file could be any of: " if cands else
                     "The file does not look like any input of this step: ") + names + ".",
                    where=str(path),
                    fix=f"name its kind with --kind ({', '.join(k.name for k in ks)}); the "
                        f"formats are in {FORMATS_DOC}.")


def _role_ok(k: InputKind, role: str | None, where: str) -> None:
    if role is None:
        return
    if not k.roles:
        raise CalibkitError(f"Files of kind {k.name!r} have no role.", where=where,
                            fix="leave out --role.")
    if role not in k.roles:
        raise CalibkitError(f"Unknown role {role!r} for {k.name!r}.", where=where,
                            fix=f"use one of: {', '.join(k.roles)}.")


def store_input(cell, step: str, kind_name: str, data: bytes | str | Path, filename: str,
                role: str | None = None, source: str | None = None) -> str:
    """Store one input file of a step as received (no check: the caller has read it).

    Stored at ``raw/<step>/<kind>/<filename>``; a different file under a name already taken
    gets ``_2``, ``_3`` … before its suffix (raw data is never overwritten).

    Returns
    -------
    str
        The raw name (relative to ``raw/``).
    """
    step = step_name(step)
    k = kind(step, kind_name)
    _role_ok(k, role, f"raw/{step}/{k.name}")
    content = data if isinstance(data, bytes) else Path(data).read_bytes()
    base = Path(filename).name
    if not re.fullmatch(r"[A-Za-z0-9._\-]+", base) or base.startswith("."):
        base = re.sub(r"[^A-Za-z0-9._\-]", "_", base).lstrip(".") or "file"
    stem, suffix = Path(base).stem, Path(base).suffix
    names = set(cell.raw_names())
    digest = sha256_bytes(content)
    for i in range(1, 10_000):
        name = f"{step}/{k.name}/{stem if i == 1 else f'{stem}_{i}'}{suffix}"
        if name not in names:
            break
        if cell.raw_info(name)["sha256"] == digest:
            return name  # the same file again: nothing to do
    cell.store_raw(name, content, source=source or (str(data) if not isinstance(data, bytes)
                                                    else "bytes"),
                   meta={"step": step, "kind": k.name, "role": role})
    return name


def import_file(cell, step: str, path: str | Path, kind_name: str | None = None,
                role: str | None = None) -> tuple[str, str]:
    """Check a file exported by a real controller or instrument and store it in the cell.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    step : str
        Folder name or short name of the step (``"01_master"``, ``"master"``).
    path : path-like
        The file, exactly as exported.
    kind_name : str, optional
        Its kind (default: detected from its header).
    role : str, optional
        Its role where the kind has roles (``"train"``, ``"validation"``).

    Returns
    -------
    (str, str)
        The raw name it is stored under and a one-line summary of what was read.

    Raises
    ------
    DataError
        The file is missing, of no kind the step reads, or its reader refuses it (what,
        where, what to do). Nothing is stored then.
    """
    step = step_name(step)
    path = Path(path)
    if not path.is_file():
        raise DataError("File not found." if not path.exists() else "Not a file.",
                        where=str(path), fix="give the path of the exported file.")
    k = kind(step, kind_name) if kind_name else _detect(step, path)
    _role_ok(k, role, str(path))
    obj = k.read(path)
    summary = k.describe(obj) if k.describe is not None else k.title
    name = store_input(cell, step, k.name, path, path.name, role=role, source=str(path))
    return name, summary


def inputs(cell, step: str, kind_name: str | None = None, role: str | None = None) -> list[str]:
    """Raw names stored for a step (optionally of one kind / role), in the order stored."""
    step = step_name(step)
    idx = cell._raw_index()
    out = [(int(v.get("seq", 0)), v.get("stored", ""), n) for n, v in idx.items()
           if v.get("step") == step and (kind_name is None or v.get("kind") == kind_name)
           and (role is None or v.get("role") == role)]
    return [n for *_, n in sorted(out)]


def input_paths(cell, step: str, kind_name: str, role: str | None = None) -> list[Path]:
    """Paths of the stored files of one kind of a step, in the order stored."""
    return [cell.path / "raw" / n for n in inputs(cell, step, kind_name, role)]


def missing(cell, step: str) -> list[InputKind]:
    """The step's required input kinds with no file stored yet."""
    return [k for k in kinds(step) if k.required and not inputs(cell, step, k.name)]


def input_rows(cell, step: str) -> list[dict]:
    """Per input kind of a step: name, title, required, files stored, the format's doc."""
    rows = []
    for k in kinds(step):
        names = inputs(cell, step, k.name)
        rows.append({"step": step_name(step), "kind": k.name, "title": k.title,
                     "required": k.required, "files": len(names),
                     "latest": names[-1].rsplit("/", 1)[-1] if names else None, "format": k.doc})
    return rows


def require(cell, step: str) -> None:
    """CellError naming the first missing required input of ``step`` and how to import it."""
    miss = missing(cell, step)
    if miss:
        k = miss[0]
        others = f" (also missing: {', '.join(m.title for m in miss[1:])})" if miss[1:] else ""
        raise CellError(f"{step_name(step)} needs {k.title}: none in raw/{step_name(step)}/"
                        f"{k.name}/{others}.", where=str(cell.path),
                        fix="export it from the controller / instrument and run "
                            + import_hint(cell, step, k) + ".")
