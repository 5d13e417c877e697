"""Small helpers the notebooks call, and the conventions every notebook follows.

Conventions
-----------
- **Order.** ``notebooks/NN_<step>.ipynb``, run in ``NN`` order; ``00_start_here`` first.
  The step names are those of :data:`calibkit.cell.STEPS` (``01_master`` ...).
- **Parameters cell.** Each notebook has exactly one code cell tagged ``parameters``
  (the papermill convention: a tool may inject a cell after it that overrides the
  values). It holds every knob the notebook has, with defaults that work from a
  checkout after ``make demo``::

      from calibkit.workflow.notebook import cell_path, smoke_mode
      cell = cell_path("../demo_out/cell")   # the cell folder; $CALIBKIT_CELL overrides
      smoke = smoke_mode()                   # $CALIBKIT_SMOKE=1: small, fast sizes (tests)

  ``cell_path(default)`` is ``os.environ.get("CALIBKIT_CELL", default)`` and
  ``smoke_mode()`` is ``os.environ.get("CALIBKIT_SMOKE") == "1"``;
  :func:`calibkit.workflow.demo.execute_notebook` sets both. The next code cell opens it:
  ``cell = open_cell(cell)`` (a :class:`calibkit.cell.Cell`; safe to re-run).
- **State only through the cell folder.** A notebook reads what earlier steps wrote
  with ``cell.read_result(step)`` / ``cell.require(step)`` and writes its own result
  with ``cell.write_result(...)``; nothing is passed between notebooks otherwise, and
  the working directory is the ``notebooks/`` folder.
- **Thin.** Cells are one- to three-line calls into calibkit; tables are pandas
  DataFrames, plots matplotlib, 3D views :class:`calibkit.viz.Scene` (offline HTML).
  No logic lives only in a notebook.
- **Committed clean.** No outputs, no execution counts (``make clean-notebooks``
  strips them; ``tests/test_notebooks.py`` checks).

Running this module strips outputs: ``python -m calibkit.workflow.notebook strip FILE.ipynb ...``.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Iterable

from calibkit.core.errors import CalibkitError
from calibkit.core.progress import progress_bar  # noqa: F401  (notebooks' progress bars)

__all__ = [
    "CELL_ENV",
    "SMOKE_ENV",
    "cell_path",
    "smoke_mode",
    "open_cell",
    "parameter_table",
    "status_table",
    "strip_outputs",
    "notebook_problems",
]

#: Environment variable naming the cell folder a notebook works on.
CELL_ENV = "CALIBKIT_CELL"
#: Environment variable that turns on smoke mode ("1").
SMOKE_ENV = "CALIBKIT_SMOKE"


def smoke_mode() -> bool:
    """True when ``$CALIBKIT_SMOKE`` is ``"1"``: use small, fast sizes (tests, CI)."""
    return os.environ.get(SMOKE_ENV, "").strip() == "1"


def cell_path(default: str | os.PathLike = "../demo_out/cell") -> str:
    """The cell folder to work on: ``$CALIBKIT_CELL`` if set, else ``default``."""
    value = os.environ.get(CELL_ENV, "").strip()
    return value if value else os.fspath(default)


def open_cell(path):
    """Open the cell folder ``path`` (:meth:`calibkit.cell.Cell.open`).

    An already open :class:`~calibkit.cell.Cell` is returned as is, so the notebook
    line ``cell = open_cell(cell)`` can be run again.

    Raises
    ------
    CalibkitError
        If it does not exist, with the command that creates one.
    """
    from calibkit.cell import Cell

    if isinstance(path, Cell):
        return path
    return Cell.open(path)


# --------------------------------------------------------------------------- tables

_UNITS = {"alpha": "rad", "beta": "rad", "theta": "rad", "rx": "rad", "ry": "rad", "rz": "rad",
          "a": "m", "d": "m", "x": "m", "y": "m", "z": "m"}
_SYMBOLS = {"alpha": "α", "a": "a", "beta": "β", "theta": "θ", "d": "d",
            "x": "x", "y": "y", "z": "z", "rx": "rx", "ry": "ry", "rz": "rz"}


def parameter_table(model, params=None, reference=None):
    """The model's active parameters as a table, SI values plus mm / deg for reading.

    Parameters
    ----------
    model : calibkit.core.kinematics.KinematicModel
        Anything with ``param_names`` and ``nominal_params``.
    params : (P,) array_like, optional
        Parameter values (default: the model's nominal).
    reference : (P,) array_like, optional
        If given, a ``change`` column (params - reference, in mm / deg), e.g.
        calibrated vs nominal.

    Returns
    -------
    pandas.DataFrame
        Index: parameter name (``"j2.a"``, ``"tool.z"``); columns ``group`` (joint,
        ``base`` or ``tool``), ``symbol``, ``value`` (SI), ``unit`` (m / rad),
        ``shown`` (mm / deg), ``shown_unit`` and optionally ``change``.
    """
    import numpy as np
    import pandas as pd

    names = list(model.param_names)
    values = np.asarray(model.nominal_params if params is None else params, dtype=float)
    if values.shape != (len(names),):
        raise CalibkitError(f"params has shape {values.shape}, the model has {len(names)} "
                            "active parameters.", where=f"model {getattr(model, 'name', '?')}",
                            fix="pass a vector in model.param_names order.")
    ref = None if reference is None else np.asarray(reference, dtype=float)
    rows = []
    for k, name in enumerate(names):
        group, _, kind = name.rpartition(".")
        unit = _UNITS.get(kind, "")
        scale = 1e3 if unit == "m" else (180.0 / math.pi if unit == "rad" else 1.0)
        row = {"parameter": name, "group": group, "symbol": _SYMBOLS.get(kind, kind),
               "value": float(values[k]), "unit": unit, "shown": float(values[k]) * scale,
               "shown_unit": {"m": "mm", "rad": "deg"}.get(unit, unit)}
        if ref is not None:
            row["change"] = float(values[k] - ref[k]) * scale
        rows.append(row)
    return pd.DataFrame(rows).set_index("parameter")


def status_table(cell):
    """``cell.status()`` as a table: one row per step, in commissioning order.

    Returns
    -------
    pandas.DataFrame
        Index: step; columns ``title``, ``state`` ("done" / "stale" / "not run"),
        ``reason``, ``created``, ``notebook``.
    """
    import pandas as pd

    try:
        from calibkit.cell import STEP_TITLES
    except ImportError:  # pragma: no cover - cell module older than this helper
        STEP_TITLES = {}
    rows = []
    for s in cell.status():
        get = (s.get if isinstance(s, dict) else lambda k, d=None, _s=s: getattr(_s, k, d))
        step = get("step")
        rows.append({"step": step, "title": STEP_TITLES.get(step, ""), "state": get("state"),
                     "reason": get("reason") or "", "created": get("created") or "",
                     "notebook": get("notebook") or f"notebooks/{step}.ipynb"})
    return pd.DataFrame(rows).set_index("step")


#: Readable names of summary keys in :func:`result_table` (others: the key humanised).
RESULT_LABELS = {
    "level": "level chosen", "n_params": "parameters estimated",
    "condition_number": "condition number", "train_rms_mm": "fit residual (RMS)",
    "validation_rms_mm": "hold-out error (RMS)", "validation_mean_mm": "hold-out error (mean)",
    "validation_max_mm": "hold-out error (largest)",
    "nominal_validation_rms_mm": "hold-out error of the nominal model (RMS)",
    "nominal_validation_mean_mm": "hold-out error of the nominal model (mean)",
    "forecast_validation_rms_mm": "forecast hold-out error (RMS)",
    "accuracy_goal_mm": "accuracy goal (mean)", "meets_goal": "goal met",
    "n_train": "training poses", "n_validation": "hold-out poses",
    "excluded_train": "training poses excluded", "excluded_validation": "hold-out poses excluded",
    "validation_source": "hold-out poses from", "forecast_rms_mm": "forecast fit residual (RMS)",
    # 01_master
    "max_zero_error_deg": "largest zero error as found",
    "residual_zero_error_deg": "largest zero error after correction",
    "max_tool_effect_mm": "largest effect at the tool", "joints_corrected": "joints corrected",
    "joints_out_of_tolerance": "joints out of tolerance", "circle_rms_mm": "circle fit (RMS)",
    "n_sweeps": "joint sweeps", "min_radius_mm": "smallest sweep radius",
    "max_axis_error_deg": "largest axis tilt", "max_axis_offset_mm": "largest axis offset",
    "joints_flagged": "joints flagged",
    # 05_tcp_frames
    "tcp_mm": "TCP position", "tcp_std_mm": "TCP position σ", "tcp_rpy_deg": "TCP orientation",
    "tcp_rot_std_deg": "TCP orientation σ", "n_touches": "touches",
    "min_angle_deg": "smallest angle between touches", "max_residual_mm": "largest touch residual",
    "sweep_mm": "rotate-about-TCP sweep", "sweep_wrong_tcp_mm": "sweep with a wrong TCP",
    "chain_std_mm": "frame chain σ at the TCP", "tracker_frame_std_mm": "tracker frame σ",
    "base_std_mm": "base frame σ", "wobj_std_mm": "work object σ",
    "reteached_max_mm": "largest miss, work object re-taught",
    "not_reteached_max_mm": "largest miss, not re-taught", "touch_verdict": "touch check",
    "model": "robot model",
    # 08_validate
    "ap_before_mm": "pose accuracy AP, nominal", "ap_after_mm": "pose accuracy AP, calibrated",
    "rp_before_mm": "repeatability RP, nominal", "rp_after_mm": "repeatability RP, calibrated",
    "mean_error_before_mm": "mean position error, nominal",
    "mean_error_after_mm": "mean position error, calibrated",
    "repeatability_goal_mm": "repeatability goal", "meets_accuracy_goal": "accuracy goal met",
    "meets_repeatability_goal": "repeatability goal met",
    "identification_validation_rms_mm": "identification hold-out error (RMS)",
    "identification_train_rms_mm": "identification fit residual (RMS)",
    "gap_ratio": "hold-out / fit error ratio", "gap_flagged": "gap flagged",
    "cube_side_mm": "ISO 9283 cube side", "n_cycles": "cycles",
}


def result_table(cell, step: str):
    """The accepted result of ``step`` as a short table with units (what Accept shows).

    Returns
    -------
    pandas.DataFrame
        Index ``quantity`` (readable names, :data:`RESULT_LABELS`), column ``value``: each
        number of the step's summary formatted by :func:`calibkit.core.numbers.fmt` with its unit;
        ``attrs["headline"]``: the step's one-sentence headline.
    """
    import pandas as pd

    from calibkit.headlines import headline
    from calibkit.core.numbers import fmt, limit, plain, split_key, vector

    summary = cell.read_result(step).summary
    rows = []
    for key, v in summary.items():
        if v is None or isinstance(v, dict) or (isinstance(v, str) and len(v) > 60):
            continue  # long explanations stay in the report
        label, unit, digits = split_key(key)
        if isinstance(v, list):
            if not v or not all(isinstance(x, (int, float)) for x in v):
                if v and all(isinstance(x, str) for x in v):
                    rows.append({"quantity": RESULT_LABELS.get(key, label), "value": ", ".join(v)})
                continue
            text = vector(v, unit, digits)
        elif ("goal" in key or "tol" in key) and not isinstance(v, bool):
            text = limit(v, unit)
        else:
            text = fmt(v, unit, 1 if key.startswith("condition") else digits)
        rows.append({"quantity": RESULT_LABELS.get(key, label), "value": plain(text)})
    df = pd.DataFrame(rows).set_index("quantity")
    df.attrs["headline"] = plain(headline(step, summary))
    return df


# --------------------------------------------------------------------------- hygiene


def _load(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibkitError(f"Cannot read the notebook: {exc}", where=str(path),
                            fix="restore it from git (`git checkout -- FILE`).") from exc


def notebook_problems(path: str | os.PathLike) -> list[str]:
    """What keeps a notebook from being committed: outputs, execution counts, no
    ``parameters`` cell. Empty list when it is clean."""
    nb = _load(Path(path))
    problems = []
    tagged = 0
    for k, cell in enumerate(nb.get("cells", [])):
        if "parameters" in cell.get("metadata", {}).get("tags", []):
            tagged += 1
        if cell.get("cell_type") != "code":
            continue
        if cell.get("outputs"):
            problems.append(f"cell {k} has outputs")
        if cell.get("execution_count") is not None:
            problems.append(f"cell {k} has execution_count {cell['execution_count']}")
    if tagged != 1:
        problems.append(f"{tagged} cells tagged 'parameters' (need exactly 1)")
    if "widgets" in nb.get("metadata", {}):
        problems.append("notebook metadata holds widget state")
    return problems


def strip_outputs(path: str | os.PathLike) -> bool:
    """Remove outputs, execution counts and widget state from a notebook, in place.

    Returns
    -------
    bool
        True if the file changed.
    """
    path = Path(path)
    raw = path.read_text(encoding="utf-8")
    nb = _load(path)
    for cell in nb.get("cells", []):
        if cell.get("cell_type") == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
        md = cell.get("metadata", {})
        for key in ("execution", "collapsed", "scrolled"):
            md.pop(key, None)
    meta = nb.get("metadata", {})
    meta.pop("widgets", None)
    if isinstance(meta.get("language_info"), dict):
        meta["language_info"].pop("version", None)  # the Python patch level only makes diffs
    text = json.dumps(nb, indent=1, ensure_ascii=False) + "\n"
    if text == raw:
        return False
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return True


def _main(argv: Iterable[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in ("strip", "check"):
        print("usage: python -m calibkit.workflow.notebook strip|check FILE.ipynb ...", file=sys.stderr)
        return 2
    cmd, files = args[0], args[1:]
    bad = 0
    for f in files:
        if cmd == "strip":
            if strip_outputs(f):
                print(f"stripped {f}")
        else:
            for p in notebook_problems(f):
                print(f"{f}: {p}")
                bad += 1
    return 1 if bad else 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main())
