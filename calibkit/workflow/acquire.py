"""A step's input files: imported from a real cell's exports, or measured on the virtual cell.

``acquire(cell, step, files=...)`` is the one notebook cell that differs between a real and a
virtual cell: everything after it reads ``raw/<step>/`` through the step's readers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping

from calibkit import inputs as _inputs
from calibkit.core.errors import CellError

__all__ = ["acquire", "StepFiles"]


@dataclass
class StepFiles:
    """The files a step reads now: kind -> raw names (oldest first), and what was imported or
    produced by this call."""

    cell: object
    step: str
    names: dict
    new: list

    def paths(self, kind: str, role: str | None = None) -> list[Path]:
        """Paths of the stored files of one kind (oldest first)."""
        return _inputs.input_paths(self.cell, self.step, kind, role)

    def latest(self, kind: str, role: str | None = None) -> Path | None:
        """The most recently stored file of a kind (None if there is none)."""
        p = self.paths(kind, role)
        return p[-1] if p else None

    def table(self):
        """One row per input kind: title, required, files stored, latest, format doc."""
        import pandas as pd

        return pd.DataFrame(_inputs.input_rows(self.cell, self.step)).set_index("kind")

    def _repr_html_(self) -> str:
        return self.table().to_html()

    def __repr__(self) -> str:
        return f"StepFiles({self.step}: " + ", ".join(
            f"{k}={len(v)}" for k, v in self.names.items()) + ")"


def acquire(cell, step: str, files: Iterable | Mapping | str | None = None,
            kind: str | None = None, role: str | None = None, measure: bool | None = None,
            **virtual_options) -> StepFiles:
    """Get the files a step reads into ``raw/<step>/``.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    step : str
        The step (folder or short name).
    files : path, list of paths, or dict kind -> path(s) or role -> path(s), optional
        A real cell's exported files to import (checked by the step's readers first). A dict
        names each file's kind (or its role, e.g. ``{"train": ..., "validation": ...}``);
        otherwise kinds are detected from the files' headers.
    kind, role : str, optional
        Kind / role of every file in ``files`` (when not a dict).
    measure : bool, optional
        Virtual cell: run the virtual operator (:mod:`calibkit.workflow.virtual`). Default:
        when the step's required inputs are missing (or, for a step whose kinds are each
        optional, it has no input at all) and no files were given.
    virtual_options
        Options of the virtual operator (its programme, sizes).

    Returns
    -------
    StepFiles

    Raises
    ------
    CellError
        A required input is still missing: names it and the ``calibkit import`` command.
    """
    step = _inputs.step_name(step)
    new = []
    if files is not None:
        items = []
        if isinstance(files, Mapping):
            kind_names = {k.name for k in _inputs.kinds(step)}
            for k, v in files.items():  # keys: kinds, or roles (then the kind is detected)
                kk, rr = (k, role) if k in kind_names else (kind, k)
                for p in ([v] if isinstance(v, (str, Path)) else list(v)):
                    items.append((kk, rr, p))
        else:
            for p in ([files] if isinstance(files, (str, Path)) else list(files)):
                items.append((kind, role, p))
        for k, r, p in items:
            name, _ = _inputs.import_file(cell, step, p, kind_name=k, role=r)
            new.append(name)
    if measure is None:
        measure = files is None and cell.virtual_seed is not None and (bool(
            _inputs.missing(cell, step)) or not _inputs.inputs(cell, step))
    if measure:
        from calibkit.workflow.virtual import produce

        new.extend(produce(cell, step, **virtual_options))
    _inputs.require(cell, step)
    names = {k.name: _inputs.inputs(cell, step, k.name) for k in _inputs.kinds(step)}
    if not any(names.values()) and _inputs.kinds(step):
        raise CellError(f"{step}: no input files.", where=str(cell.path),
                        fix="export them from the controller / instrument and run "
                            + _inputs.import_hint(cell, step) + ".")
    return StepFiles(cell, step, names, new)
