"""What a step leaves in the cell: the result record (:class:`Result`), a status row
(:class:`StepStatus`), and the JSON they are written as (plain types, atomically)."""

from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from calibkit.core.atomic import atomic_write_bytes
from calibkit.core.errors import CellError
from calibkit.procedure import notebook_for

SCHEMA = "calibkit.result/1"
CELL_SCHEMA = "calibkit.cell/1"
RAW_INDEX_SCHEMA = "calibkit.raw-index/1"

def _version() -> str:
    import calibkit
    return calibkit.__version__


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds").replace("+00:00", "Z")


def sha256_bytes(data: bytes) -> str:
    """Hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def to_jsonable(obj: Any, where: str = "value") -> Any:
    """Convert ``obj`` (numpy arrays/scalars, tuples, Paths, dates...) to plain JSON types.

    Non-finite floats (nan, inf) become ``None``. Anything else unsupported raises CellError
    naming ``where`` (the key path inside the object).
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist(), where)
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v, f"{where}[{k!r}]") for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, (_dt.date, _dt.datetime)):
        return obj.isoformat()
    raise CellError(f"Cannot store a {type(obj).__name__} in a step result.", where=where,
                    fix="convert it to numbers, strings, lists or dicts "
                        "(large arrays go in arrays=).")


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented UTF-8 JSON to ``path`` atomically (:func:`atomic_write_bytes`)."""
    text = json.dumps(to_jsonable(obj), indent=2, ensure_ascii=False, allow_nan=False)
    return atomic_write_bytes(path, (text + "\n").encode("utf-8"))


@dataclass(frozen=True)
class Result:
    """One step's result as read from ``steps/<step>/result.json``.

    Attributes
    ----------
    step : str
    summary : dict
        Headline numbers (keys carry their unit as a suffix, e.g. ``rms_mm``).
    data : dict
        Everything else, JSON types.
    provenance : dict
        ``calibkit_version``, ``created`` (ISO UTC), ``inputs`` {raw name: sha256},
        ``upstream`` {step: sha256 of its result.json}, ``model`` (sha256), ``parameters``.
    path : Path
        The result.json file.
    sha256 : str
        sha256 of result.json as read (what a downstream step records as its upstream).
    """

    step: str
    summary: dict
    data: dict
    provenance: dict
    path: Path
    sha256: str
    arrays_file: Path | None = None

    @functools.cached_property
    def arrays(self) -> dict[str, np.ndarray]:
        """The result's arrays (loaded on first access; empty dict if it has none)."""
        if self.arrays_file is None:
            return {}
        try:
            with np.load(self.arrays_file, allow_pickle=False) as npz:
                return {k: npz[k] for k in npz.files}
        except Exception as e:  # zip/npy format errors have no common base class
            raise CellError(f"Cannot read the arrays file ({e}).", where=str(self.arrays_file),
                            fix=f"re-run {notebook_for(self.step)}.") from None


@dataclass(frozen=True)
class StepStatus:
    """One row of :meth:`Cell.status`: ``state`` is ``"done"``, ``"stale"`` or ``"not run"``."""

    step: str
    state: str
    summary: dict
    reason: str | None = None
    created: str | None = None

    @property
    def notebook(self) -> str:
        return notebook_for(self.step)
