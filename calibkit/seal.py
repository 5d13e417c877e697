"""A step's outputs committed together and sealed: ``steps/<step>/seal.json``.

:meth:`calibkit.cell.Cell.write_result` writes ``result.json``, its arrays file and the step's
exports (e.g. ``calibrated.urdf``, ``calibrated_mdh.yaml`` of 04_identify) through
:func:`commit`, a small journal:

1. every file is written to ``.staged.<name>`` (fsynced);
2. ``seal.json`` is written atomically with ``pending`` = those names and ``files`` =
   {name: sha256} — **the commit point**;
3. the staged files are renamed onto their names, superseded files removed, and
   ``seal.json`` rewritten without ``pending``.

:func:`recover` (run before every read and write) finishes a commit interrupted after step 2
(roll forward) and deletes what an interrupted write left before it (staged and temporary
files: roll back), so a reader sees the old outputs or the new ones, never a mix.

The seal's hashes make the outputs tamper-evident: :func:`verify` names the file that differs
from what the step wrote, :func:`input_problems` re-hashes the raw files a result was computed
from, :func:`model_problem` says when the cell's model file is gone.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Mapping

from calibkit.core.errors import CellError

SEAL = "seal.json"
SEAL_SCHEMA = "calibkit.seal/1"
_STAGED = ".staged."


def _sha(path: Path) -> str:
    from calibkit.cell import sha256_file

    return sha256_file(path)


def _write_seal(d: Path, files: dict, pending: list, remove: list) -> None:
    from calibkit.cell import atomic_write_json

    atomic_write_json(d / SEAL, {"schema": SEAL_SCHEMA, "files": dict(sorted(files.items())),
                                 "pending": pending, "remove": remove})


def read_seal(d: Path) -> dict | None:
    """The seal of a step folder, or None (no seal: a result written before seals existed)."""
    p = Path(d) / SEAL
    if not p.is_file():
        return None
    try:
        rec = json.loads(p.read_bytes())
        if rec.get("schema") != SEAL_SCHEMA or not isinstance(rec.get("files"), dict):
            raise ValueError("not a calibkit seal")
        return rec
    except (ValueError, AttributeError, UnicodeDecodeError) as e:
        raise CellError(f"The step's seal is corrupted ({e}).", where=str(p),
                        fix="re-run the step's notebook to write its outputs again.") from None


def _leftover(name: str) -> bool:
    """A staged file or a temporary file of one of the sealed writes."""
    return name.startswith(_STAGED) or (name.endswith(".tmp") and name.startswith(
        ("." + _STAGED, f".{SEAL}.", ".result.json.", ".arrays.")))


def recover(d: Path, cleanup: bool = False) -> None:
    """Finish (roll forward) an interrupted :func:`commit` in ``d``; ``cleanup``: also delete
    what a write interrupted before its commit point left (staged and temporary files; done
    by the next write, as a reader must not delete a concurrent writer's files)."""
    d = Path(d)
    if not d.is_dir():
        return
    try:
        seal = read_seal(d)
        if seal and seal.get("pending"):
            for name in seal["pending"]:
                try:
                    os.replace(d / f"{_STAGED}{name}", d / name)
                except FileNotFoundError:  # already in place
                    pass
            for name in seal.get("remove") or []:
                (d / name).unlink(missing_ok=True)
            _write_seal(d, seal["files"], [], [])
        if cleanup:
            for p in d.iterdir():
                if _leftover(p.name):
                    p.unlink(missing_ok=True)
    except OSError:  # a read-only cell: readers still see the committed state via verify()
        pass


def commit(d: Path, files: Mapping[str, bytes], remove=()) -> dict[str, str]:
    """Write ``files`` {name: bytes} into the step folder ``d`` as one atomic change.

    Parameters
    ----------
    d : Path
        The step folder.
    files : mapping name -> bytes
        Every output of the step (``result.json`` included); names are plain file names.
    remove : iterable of str
        Files the new outputs supersede (deleted once the new ones are in place).

    Returns
    -------
    dict name -> sha256 of what was written (the seal's ``files``).
    """
    from calibkit.cell import atomic_write_bytes, sha256_bytes

    d = Path(d)
    recover(d, cleanup=True)
    old = read_seal(d)
    sealed = dict(old["files"]) if old else {}
    for name in list(sealed):
        if not (d / name).exists() and name not in files:
            sealed.pop(name)
    digests = {}
    for name, blob in files.items():
        if "/" in name or name.startswith("."):
            raise CellError(f"Output name {name!r} is not a plain file name.", where=str(d),
                            fix="name step outputs like 'calibrated.urdf'.")
        atomic_write_bytes(d / f"{_STAGED}{name}", blob)
        digests[name] = sha256_bytes(blob)
    remove = [r for r in remove if r not in files]
    for r in remove:
        sealed.pop(r, None)
    sealed.update(digests)
    _write_seal(d, sealed, list(files), remove)  # the commit point
    recover(d)
    return digests


def verify(d: Path, names=None) -> list[str]:
    """Files of the step folder ``d`` that differ from the seal: ``["steps/…/x: why", …]``."""
    d = Path(d)
    seal = read_seal(d)
    if not seal:
        return []
    out = []
    rel = f"steps/{d.name}"
    for name, sha in seal["files"].items():
        if names is not None and name not in names:
            continue
        p = d / name
        if not p.is_file():
            out.append(f"{rel}/{name} is missing")
        elif _sha(p) != sha:
            out.append(f"{rel}/{name} was changed after the step wrote it "
                       f"(sha256 {_sha(p)[:12]}, sealed {sha[:12]})")
    return out


def changed(d: Path) -> list[str]:
    """:func:`verify`, or nothing when the seal itself is unreadable (its own error says so)."""
    try:
        return verify(d)
    except CellError:
        return []


def check(d: Path, step: str) -> None:
    """:class:`CellError` naming the step's first output that differs from its seal."""
    bad = verify(d)
    if bad:
        from calibkit.cell import notebook_for

        raise CellError(f"Tampered: {'; '.join(bad)}.", where=str(d),
                        fix=f"restore the file, or re-run {notebook_for(step)} to write the "
                            "step's outputs again (a hand-edited result is not a calibration).")


#: Files in a step's folder recorded with its result: plans and robot programmes.
PROGRAMME_SUFFIXES = (".csv", ".script")


def programmes(d: Path, exports: Mapping = {}) -> dict[str, str]:
    """sha256 of the plans and robot programmes in a step's folder (``*.csv``, ``*.script``:
    what the robot ran for the result being written), recorded in the result's provenance so
    that :func:`programme_problems` names one edited later (they are written before the
    result, not with it). ``exports``: files committed with the result (sealed instead)."""
    d = Path(d)
    return {p.name: _sha(p) for p in sorted(d.glob("*"))
            if p.suffix in PROGRAMME_SUFFIXES and p.is_file() and not p.name.startswith(".")
            and p.name not in exports}


def programme_problems(d: Path, provenance: dict) -> list[str]:
    """The recorded programmes of a result that are gone or differ from what the robot ran."""
    d, out = Path(d), []
    for name, sha in (provenance.get("programmes") or {}).items():
        p = d / name
        if not p.is_file():
            out.append(f"steps/{d.name}/{name} (the programme of this result) is missing")
        elif _sha(p) != sha:
            out.append(f"steps/{d.name}/{name} was changed after the result was written (the "
                       "result belongs to the programme as it was)")
    return out


def input_problems(cell, provenance: dict) -> list[str]:
    """Raw files of a result whose content no longer matches the sha256 recorded at import."""
    out = []
    for name in provenance.get("inputs") or {}:
        p = cell.path / "raw" / name
        try:
            recorded = cell.raw_sha256(name)
        except CellError:
            continue  # reported by the status as missing from the index
        if not p.is_file():
            out.append(f"raw file {name} is missing")
        elif _sha(p) != recorded:
            out.append(f"raw file raw/{name} was edited after it was stored (sha256 "
                       f"{_sha(p)[:12]}, recorded {recorded[:12]})")
    return out


def model_problem(cell) -> str | None:
    """The cell's model file is gone (a config/ file the cell.yaml names), or None."""
    src = cell.robot.get("source", "")
    if src.startswith("config/") and not (cell.path / src).is_file():
        return (f"the robot model file {src} named in cell.yaml is missing: restore it "
                "(every step using the model is stale until then)")
    return None


def render(writers: Mapping[str, object]) -> dict[str, bytes]:
    """Bytes of exports written by ``{name: fn(path)}`` functions (e.g. ``model.to_urdf``), to
    pass as ``exports=`` to :meth:`~calibkit.cell.Cell.write_result`."""
    import tempfile

    out = {}
    with tempfile.TemporaryDirectory(prefix="calibkit-export-") as tmp:
        for name, fn in writers.items():
            p = Path(tmp) / name
            fn(p)
            out[name] = p.read_bytes()
    return out
