"""The cell's hand-eye configuration: the ChArUco board and the setup, from ``cell.yaml``.

.. code-block:: yaml

    handeye:
      setup: eye_in_hand          # or eye_to_hand
      board: {squares_x: 9, squares_y: 7, square_mm: 30, marker_mm: 22,
              dictionary: DICT_5X5_100}

The board is what was printed (measure a square); the step never guesses it. A virtual cell
records the board of its virtual rig there when it first takes images
(:mod:`calibkit.workflow.virtual.handeye`).
"""

from __future__ import annotations

from calibkit.core.errors import CellError, DataError
from calibkit.steps.handeye.data import SETUPS

__all__ = ["BOARD_KEY", "board_from_config", "board_for_cell", "setup_for_cell", "set_handeye"]

BOARD_KEY = "handeye.board"


def board_from_config(d, where: str = f"cell.yaml {BOARD_KEY}"):
    """A :class:`~calibkit.core.vision.CharucoBoardSpec` from a ``cell.yaml`` board mapping.

    Accepts ``square_mm`` / ``marker_mm`` (mm) or ``square_length`` / ``marker_length`` (m).
    """
    from calibkit.core.vision import CharucoBoardSpec

    if isinstance(d, CharucoBoardSpec):
        return d
    if not isinstance(d, dict):
        raise CellError(f"{BOARD_KEY} is not a mapping.", where=where,
                        fix="give squares_x, squares_y, square_mm, marker_mm, dictionary.")
    try:
        sq = float(d["square_mm"]) * 1e-3 if "square_mm" in d else float(d["square_length"])
        mk = float(d["marker_mm"]) * 1e-3 if "marker_mm" in d else float(d["marker_length"])
        return CharucoBoardSpec(int(d["squares_x"]), int(d["squares_y"]), sq, mk,
                                str(d.get("dictionary", "DICT_5X5_100")),
                                bool(d.get("legacy_pattern", False)))
    except KeyError as e:
        raise CellError(f"{BOARD_KEY} has no {e.args[0]!r}.", where=where,
                        fix="give squares_x, squares_y, square_mm, marker_mm, dictionary "
                            "(as printed on the board).") from None
    except (TypeError, ValueError) as e:
        raise CellError(f"{BOARD_KEY} has a value that is not a number ({e}).",
                        where=where, fix="squares_x/y are counts, square_mm/marker_mm mm.") from None
    except DataError as e:
        raise CellError(f"{BOARD_KEY}: {e.what}", where=where, fix=e.fix) from None


def board_for_cell(cell, required: bool = True):
    """The cell's ChArUco board (``cell.yaml`` ``handeye.board``), or None.

    Raises
    ------
    CellError
        ``required`` and the cell declares no board (images cannot be detected without it).
    """
    b = None
    try:
        b = getattr(cell, "board", None)  # the Cell accessor, where it exists
        if callable(b):
            b = b()
    except (CellError, DataError, AttributeError, KeyError, TypeError):
        b = None
    if b is not None:
        return board_from_config(b, f"{cell.path}/cell.yaml")
    d = (cell.config.get("handeye") or {}).get("board")
    if d is None:
        if not required:
            return None
        raise CellError(f"The cell declares no ChArUco board ({BOARD_KEY} in cell.yaml), so the "
                        "hand-eye images cannot be read.", where=f"{cell.path}/cell.yaml",
                        fix="add `handeye: {board: {squares_x: 9, squares_y: 7, square_mm: 30, "
                            "marker_mm: 22, dictionary: DICT_5X5_100}}` with the printed "
                            "board's values (or `calibkit new --board`).")
    return board_from_config(d, f"{cell.path}/cell.yaml")


def setup_for_cell(cell, given: str | None = None, hint: str | None = None) -> str:
    """The hand-eye setup: ``given`` (notebook parameter), else ``cell.yaml``
    ``handeye.setup``, else what the pose file's format implies, else eye-in-hand."""
    s = given or (cell.config.get("handeye") or {}).get("setup") or hint or "eye_in_hand"
    if s not in SETUPS:
        raise CellError(f"Unknown hand-eye setup {s!r}.", where=f"{cell.path}/cell.yaml "
                        "handeye.setup", fix="use eye_in_hand (camera on the flange) or "
                                             "eye_to_hand (camera fixed in the cell).")
    return s


def set_handeye(cell, board=None, setup: str | None = None) -> None:
    """Record the board (and setup) under ``handeye`` in ``cell.yaml`` (kept if present)."""
    import yaml

    from calibkit.cell import atomic_write_bytes

    yml = cell.path / "cell.yaml"
    config = yaml.safe_load(yml.read_text(encoding="utf-8")) or {}
    he = dict(config.get("handeye") or {})
    if board is not None and he.get("board") is None:
        he["board"] = {"squares_x": int(board.squares_x), "squares_y": int(board.squares_y),
                       "square_mm": round(board.square_length * 1e3, 6),
                       "marker_mm": round(board.marker_length * 1e3, 6),
                       "dictionary": board.dictionary}
    if setup is not None and he.get("setup") is None:
        he["setup"] = setup
    config["handeye"] = he
    atomic_write_bytes(yml, yaml.safe_dump(config, sort_keys=False, allow_unicode=True).encode())
    cell.config = config
