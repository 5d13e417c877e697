"""The ChArUco board: its spec (squares, sizes, dictionary), 3-D corners, printable image."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calibkit.core.errors import DataError


#: Predefined ArUco dictionaries by name (``"DICT_5X5_100"`` ...).
DICTIONARIES = {name: getattr(cv2.aruco, name) for name in dir(cv2.aruco)
                if name.startswith("DICT_") and name == name.upper()}

# Dictionaries tried when no marker of the board's own dictionary is found, to tell the user
# that the board spec names the wrong one.
_PROBE_DICTIONARIES = ("DICT_4X4_1000", "DICT_5X5_1000", "DICT_6X6_1000", "DICT_7X7_1000",
                       "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_36H11", "DICT_APRILTAG_16H5")


# --------------------------------------------------------------------------- board


@dataclass(frozen=True)
class CharucoBoardSpec:
    """A ChArUco board: a chessboard with ArUco markers in its white squares.

    Parameters
    ----------
    squares_x, squares_y : int
        Number of squares along x (columns) and y (rows).
    square_length : float
        Side of a chessboard square, m (as printed: measure it).
    marker_length : float
        Side of a marker, m (smaller than the square).
    dictionary : str
        ArUco dictionary name, one of :data:`DICTIONARIES` (``"DICT_5X5_100"``).
    legacy_pattern : bool
        OpenCV < 4.6 layout (the first square is white when ``squares_y`` is even).

    Examples
    --------
    >>> board = CharucoBoardSpec(9, 7, 0.030, 0.022)
    >>> board.n_corners
    48
    """

    squares_x: int = 9
    squares_y: int = 7
    square_length: float = 0.030
    marker_length: float = 0.022
    dictionary: str = "DICT_5X5_100"
    legacy_pattern: bool = False

    def __post_init__(self):
        where = "CharucoBoardSpec"
        if int(self.squares_x) < 3 or int(self.squares_y) < 3:
            raise DataError(f"A ChArUco board needs at least 3 x 3 squares, got "
                            f"{self.squares_x} x {self.squares_y}.", where=where,
                            fix="count the squares of the printed board.")
        for name in ("square_length", "marker_length"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise DataError(f"{name} must be a positive length in m, got {v!r}.", where=where,
                                fix="give the length in metres (> 0).")
            if v > 1.0:
                raise DataError(f"{name} = {v} m is larger than 1 m: millimetres given where "
                                "metres are expected?", where=where,
                                fix=f"give {name} in metres (e.g. 0.03 for 30 mm).")
        if self.marker_length >= self.square_length:
            raise DataError(f"marker_length {self.marker_length} m is not smaller than "
                            f"square_length {self.square_length} m.", where=where,
                            fix="the marker sits inside a white square: check the two values.")
        if self.dictionary not in DICTIONARIES:
            close = [d for d in DICTIONARIES if self.dictionary.upper().replace("DICT_", "")
                     in d]
            raise DataError(f"Unknown ArUco dictionary {self.dictionary!r}.", where=where,
                            fix=f"use one of {close or sorted(DICTIONARIES)[:8]} ...")
        n_markers = (self.squares_x * self.squares_y) // 2
        size = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary]).bytesList.shape[0]
        if n_markers > size:
            raise DataError(f"The board needs {n_markers} markers but {self.dictionary} has "
                            f"only {size}.", where=where, fix="use a larger dictionary.")

    # -- OpenCV objects
    @functools.cached_property
    def cv_board(self) -> cv2.aruco.CharucoBoard:
        """The :class:`cv2.aruco.CharucoBoard`."""
        d = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary])
        b = cv2.aruco.CharucoBoard((int(self.squares_x), int(self.squares_y)),
                                   float(self.square_length), float(self.marker_length), d)
        b.setLegacyPattern(bool(self.legacy_pattern))
        return b

    @property
    def n_corners(self) -> int:
        """Number of inner chessboard corners (the ChArUco corners)."""
        return (int(self.squares_x) - 1) * (int(self.squares_y) - 1)

    @property
    def n_markers(self) -> int:
        return len(self.cv_board.getIds())

    @property
    def size(self) -> tuple[float, float]:
        """(width, height) of the squared area, m."""
        return self.squares_x * self.square_length, self.squares_y * self.square_length

    @property
    def corners(self) -> np.ndarray:
        """(n_corners, 3) ChArUco corner positions in the target frame, m (index = corner id)."""
        return np.asarray(self.cv_board.getChessboardCorners(), dtype=float).reshape(-1, 3)

    @property
    def center(self) -> np.ndarray:
        """(3,) centre of the board in the target frame, m."""
        w, h = self.size
        return np.array([w / 2, h / 2, 0.0])

    # -- printing
    def image(self, px_per_m: float = 10_000.0, margin: float = 0.0) -> np.ndarray:
        """The board as an image (white 255 / black 0), one pixel = ``1 / px_per_m`` m.

        Parameters
        ----------
        px_per_m : float
            Resolution, pixels per metre (10 000: 0.1 mm per pixel).
        margin : float
            White margin around the squares, m.

        Returns
        -------
        (H, W) uint8 array
            Pixel (u, v) covers target x in [(u - m) / px_per_m, (u + 1 - m) / px_per_m), with
            ``m = margin * px_per_m``, likewise v and y.
        """
        w, h = self.size
        wp, hp = int(round(w * px_per_m)), int(round(h * px_per_m))
        img = self.cv_board.generateImage((wp, hp), marginSize=0, borderBits=1)
        m = int(round(margin * px_per_m))
        if m > 0:
            img = cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
        return img

    def save_printable(self, path, dpi: int = 300, margin_mm: float = 10.0) -> Path:
        """Write the board for printing at 100 % scale.

        Parameters
        ----------
        path : str or Path
            ``.png`` (with the dpi recorded, so that a print dialog at 100 % gives the right
            size) or ``.pdf`` (exact physical page size).
        dpi : int
            Dots per inch of the PNG.
        margin_mm : float
            White margin, mm.

        Returns
        -------
        Path
            The file written. Measure a printed square and put the measured value in
            ``square_length`` (printers scale by a fraction of a percent).
        """
        path = Path(path)
        px_per_m = dpi / 0.0254
        img = self.image(px_per_m, margin_mm * 1e-3)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix.lower() == ".pdf":
            from matplotlib.figure import Figure

            hp, wp = img.shape
            fig = Figure(figsize=(wp / px_per_m / 0.0254, hp / px_per_m / 0.0254))
            ax = fig.add_axes((0, 0, 1, 1))
            ax.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
            ax.set_axis_off()
            fig.text(0.01, 0.003, self.describe(), fontsize=5, color="0.4")
            fig.savefig(path)
        else:
            from PIL import Image

            Image.fromarray(img).save(path, dpi=(dpi, dpi))
        return path

    def describe(self) -> str:
        """One line for reports and print-outs."""
        return (f"ChArUco {self.squares_x}x{self.squares_y}, square "
                f"{self.square_length * 1e3:g} mm, marker {self.marker_length * 1e3:g} mm, "
                f"{self.dictionary}")

    def to_dict(self) -> dict:
        return {"squares_x": int(self.squares_x), "squares_y": int(self.squares_y),
                "square_length": float(self.square_length),
                "marker_length": float(self.marker_length), "dictionary": self.dictionary,
                "legacy_pattern": bool(self.legacy_pattern)}

    @classmethod
    def from_dict(cls, d: dict) -> "CharucoBoardSpec":
        try:
            return cls(**{k: d[k] for k in ("squares_x", "squares_y", "square_length",
                                             "marker_length", "dictionary")},
                       legacy_pattern=bool(d.get("legacy_pattern", False)))
        except (KeyError, TypeError) as e:
            raise DataError(f"Board description is incomplete ({e}).", where="board",
                            fix="give squares_x, squares_y, square_length, marker_length, "
                                "dictionary.") from None
