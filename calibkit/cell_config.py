"""A cell's own settings in ``cell.yaml``: what ``calibkit new`` writes, and the accessors steps use.

A real cell's settings are its own: the accuracy goal agreed with the customer, the measuring
instrument and its MPE, the payload and TCP the controller declares, the hand-eye board, the
site. ``calibkit new`` writes the ones given as options and leaves the others as marked blanks
(``null``); the step that needs a blank raises a :class:`~calibkit.core.errors.CellError` naming the
``cell.yaml`` key and the ``calibkit new`` option (:func:`need`). A virtual cell keeps the
defaults of the demo. Every key is documented in ``docs/cell_yaml.md``.
"""

from __future__ import annotations

import re

import numpy as np

from calibkit.core.errors import CellError

__all__ = ["OPTIONS", "need", "real_cell_sections", "parse_board", "parse_xyz", "site", "board",
           "accuracy_goal_mm", "instrument", "tracker_rough_setup", "annotate_yaml"]

#: cell.yaml key -> the ``calibkit new`` option that sets it.
OPTIONS = {
    "tolerances.accuracy_goal_mm": "--goal-mm",
    "instruments.tracker.kind": "--instrument",
    "instruments.tracker.mpe_um": "--instrument-mpe-um",
    "instruments.tracker.mpe_um_per_m": "--instrument-mpe-um-per-m",
    "tool.mass_kg": "--payload-kg", "tool.com_mm": "--payload-com-mm",
    "tool.tcp_xyz_mm": "--tcp-mm", "tool.tcp_rpy_deg": "--tcp-rpy-deg",
    "handeye.board": "--board",
    "site.customer": "--customer", "site.robot_serial": "--serial", "site.operator": "--operator",
}

INSTRUMENT_KINDS = ("laser_tracker", "mocap", "camera", "probe", "cmm", "other")


def need(cell, key: str, step: str | None = None):
    """The value of a dotted ``cell.yaml`` key; CellError naming it and its option if blank."""
    v = cell.config
    for part in key.split("."):
        v = v.get(part) if isinstance(v, dict) else None
    if v is None:
        opt = OPTIONS.get(key)
        how = f"`calibkit new CELL ... {opt} VALUE` for a new cell, or " if opt else ""
        raise CellError(f"{step + ' needs' if step else 'Needed:'} `{key}` in cell.yaml, which "
                        "is blank (null).", where=str(cell.path / "cell.yaml"),
                        fix=f"{how}set `{key}` in cell.yaml (see docs/cell_yaml.md).")
    return v


def parse_xyz(text, what: str) -> list[float]:
    """``"X,Y,Z"`` -> three floats; CellError naming the option otherwise."""
    try:
        v = [float(s) for s in str(text).split(",")]
    except ValueError:
        v = []
    if len(v) != 3 or not np.all(np.isfinite(v)):
        raise CellError(f"{what} must be three numbers X,Y,Z (got {text!r}).",
                        fix=f"e.g. {what} 0,0,50")
    return v


def parse_board(text) -> dict:
    """A ChArUco board spec ``"5x7,30,22,DICT_5X5_100"`` (squares x, y; square mm; marker mm;
    dictionary) -> dict; CellError otherwise."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*,\s*([\d.]+)\s*,\s*([\d.]+)\s*,\s*"
                     r"(DICT_[A-Z0-9_]+)\s*", str(text))
    if not m or float(m.group(4)) >= float(m.group(3)):
        raise CellError(f"Board spec {text!r} is not SQUARESxSQUARES,SQUARE_MM,MARKER_MM,DICT.",
                        fix="e.g. --board 5x7,30,22,DICT_5X5_100 (marker smaller than square).")
    return {"squares_x": int(m.group(1)), "squares_y": int(m.group(2)),
            "square_mm": float(m.group(3)), "marker_mm": float(m.group(4)),
            "dictionary": m.group(5)}


def real_cell_sections(goal_mm=None, instrument=None, mpe_um=None, mpe_um_per_m=None,
                       payload_kg=None, payload_com_mm=None, tcp_mm=None, tcp_rpy_deg=None,
                       board=None, customer=None, serial=None, operator=None) -> dict:
    """The ``cell.yaml`` sections of a real cell: what was given, ``None`` for the rest."""
    if instrument is not None and instrument not in INSTRUMENT_KINDS:
        raise CellError(f"Unknown instrument {instrument!r}.",
                        fix=f"use one of {', '.join(INSTRUMENT_KINDS)}.")
    return {
        "site": {"customer": customer, "robot_serial": serial, "operator": operator},
        "instruments": {"tracker": {"kind": instrument, "mpe_um": mpe_um,
                                    "mpe_um_per_m": mpe_um_per_m}},
        "tool": {"tcp_xyz_mm": tcp_mm, "tcp_rpy_deg": tcp_rpy_deg, "mass_kg": payload_kg,
                 "com_mm": payload_com_mm},
        "handeye": {"board": board},
        "goal": goal_mm,
    }


_COMMENTS = {
    "site:": "who and where (report title page): --customer --serial --operator",
    "instruments:": "the 3-D measuring instrument (key `tracker` whatever its kind): "
                    "--instrument --instrument-mpe-um --instrument-mpe-um-per-m",
    "tool:": "what the controller declares for the tool: --tcp-mm --tcp-rpy-deg --payload-kg "
             "--payload-com-mm",
    "handeye:": "ChArUco board of the hand-eye step: --board",
    "tolerances:": "accuracy_goal_mm: --goal-mm; the others are the field guide's rules",
}


def annotate_yaml(text: str) -> str:
    """cell.yaml text with a comment above each section and ``# blank`` after each null."""
    out = ["# calibkit cell: every key is documented in docs/cell_yaml.md;",
           "# null = not given yet (the step that needs it says so)."]
    section = None
    for ln in text.splitlines():
        if not ln.startswith(" "):
            section = ln if ln in _COMMENTS else None
        if ln in _COMMENTS:
            out.append(f"# {_COMMENTS[ln]}")
        blank = section and ln.rstrip().endswith(": null") and ln.startswith(" ")
        out.append(ln + ("  # blank: set it before the step that needs it" if blank else ""))
    return "\n".join(out) + "\n"


def site(cell) -> dict:
    """``customer``, ``robot_serial``, ``operator`` (None where blank)."""
    s = cell.config.get("site") or {}
    return {k: s.get(k) for k in ("customer", "robot_serial", "operator")}


def board(cell) -> dict | None:
    """The hand-eye ChArUco board (:func:`parse_board` dict) or None when not declared."""
    b = (cell.config.get("handeye") or {}).get("board")
    return parse_board(b) if isinstance(b, str) else b


def accuracy_goal_mm(cell) -> float:
    """The accuracy goal (mean position error on hold-out poses), mm; CellError when blank."""
    return float(need(cell, "tolerances.accuracy_goal_mm"))


def instrument(cell, step: str | None = None) -> dict:
    """The measuring instrument: ``kind``, ``mpe_um``, ``mpe_um_per_m`` (+ any other keys);
    CellError naming the blank key otherwise."""
    for k in ("kind", "mpe_um", "mpe_um_per_m"):
        need(cell, f"instruments.tracker.{k}", step)
    return dict(cell.config["instruments"]["tracker"])


def instrument_sigma_m(cell, range_m: float, step: str | None = None) -> float:
    """The instrument's stated σ per axis at ``range_m`` from its head, m: MPE / (2√3), with
    MPE = ``mpe_um`` + ``mpe_um_per_m`` · range (the error model of
    the virtual tracker uses the same model); CellError naming the blank key of a real cell."""
    inst = instrument(cell, step)
    mpe = (float(inst["mpe_um"]) + float(inst["mpe_um_per_m"]) * float(range_m)) * 1e-6
    return mpe / (2.0 * np.sqrt(3.0))


def tracker_rough_setup(cell) -> dict | None:
    """What the planner knows about where the instrument is: ``position_m`` (head in the base
    frame), ``target_offset_m`` (target on the tool), ``target_normal`` — from
    ``instruments.tracker`` in cell.yaml (a tape measurement); a virtual cell's engineer tape
    measures its virtual tracker (:func:`calibkit.sim.setup.tape_measured_tracker`). None when a
    real cell gives none (then calibkit plans no poses)."""
    inst = (cell.config.get("instruments") or {}).get("tracker") or {}
    if inst.get("position_m") is not None and inst.get("target_offset_m") is not None:
        return {"position_m": inst["position_m"], "target_offset_m": inst["target_offset_m"],
                "target_normal": inst.get("target_normal", [0.0, 0.0, 1.0])}
    if cell.virtual_seed is not None:
        from calibkit.sim.setup import tape_measured_tracker  # lazy: only virtual cells

        return tape_measured_tracker(cell.model(), cell.virtual_seed)
    return None


def declared_tool(cell, keys=None) -> dict:
    """What is declared for the mounted tool: the TCP of its drawing and the payload the
    controller has been given.

    From the ``tool:`` section of cell.yaml (``tcp_xyz_mm``, ``tcp_rpy_deg``, ``mass_kg``,
    ``com_mm``); a virtual cell fills what it does not give with its own tool's
    declarations (:func:`calibkit.sim.tool.declared_tool`: the drawing's TCP within the
    tool's tolerance of the real one, the data sheet's payload).

    Parameters
    ----------
    keys : iterable of str, optional
        The declarations needed (default all four); CellError if one is missing.

    Returns
    -------
    dict
        The declarations (mm, deg, kg), plus ``source``.
    """
    from calibkit.procedure import TOOL_KEYS

    keys = list(keys) if keys is not None else TOOL_KEYS
    given = {k: v for k, v in (cell.config.get("tool") or {}).items() if v is not None}
    out = {}
    if cell.virtual_seed is not None:
        from calibkit.sim.tool import declared_tool  # lazy: only virtual cells need the sim

        out = declared_tool(cell.virtual_seed)
        if cell.sealed:  # a course fault's wrong declaration reads like the real one
            from calibkit.workflow.scenarios import sealed_declarations

            out.update(sealed_declarations(cell))
    out.update(given)
    if given:
        out["source"] = "cell.yaml"
    missing = [k for k in keys if out.get(k) is None]
    if missing:
        raise CellError(f"cell.yaml declares no {', '.join(missing)} for the tool.",
                        where=str(cell.path / "cell.yaml"),
                        fix="`calibkit new ... --payload-kg --payload-com-mm --tcp-mm "
                            "--tcp-rpy-deg`, or add the controller's declaration, e.g. `tool: "
                            "{tcp_xyz_mm: [0, 0, 150], tcp_rpy_deg: [0, 0, 0], mass_kg: 2.5, "
                            "com_mm: [0, 0, 60]}`, or give the notebook parameter.")
    return out
