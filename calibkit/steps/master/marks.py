"""Reference-mark mastering: encoder-zero corrections from the readings at the marks.

Each joint is jogged to its mechanical or optical reference (a notch with a dial gauge, a
vernier, an electronic reference cartridge); the reading there, compared with the reference
angle of the mark, gives the encoder-zero correction ``c = reference − reading`` (the true
angle is ``reading + c``). Its effect at the tool today is ``e ≈ |c| · L``, with ``L`` the
distance of the tool point from the joint axis in the current configuration (the lever arm,
:func:`~calibkit.steps.master.geometry.lever_arms`). This is the only *absolute* zero check: it
does not depend on the rest of the geometry.

Units: readings, references and corrections in rad (m for a prismatic joint), with deg / mm
columns in the table for reading; tolerances in deg and mm (the cell's ``mastering_tol_deg``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError
from calibkit.steps.master.geometry import _revolute_mask, lever_arms


@dataclass
class MasteringCheck:
    """Outcome of :func:`mastering_from_marks`.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per joint (index: joint name): ``reading_rad``, ``reference_rad`` (NaN where
        the joint has no mark), ``correction_rad`` (reference − reading; add it to the reading
        to get the true angle), ``correction_deg``, ``lever_arm_m``, ``tool_effect_mm``
        (``|correction| · lever arm``), ``ok`` (within the tolerance).
    corrections : (n,) array
        rad / m; 0 for joints without a mark.
    tol_deg : float
        Tolerance on a revolute joint's zero error, deg (``mastering_tol_deg``).
    tol_mm : float
        Tolerance on a prismatic joint's zero error, mm.
    """

    table: pd.DataFrame
    corrections: np.ndarray
    tol_deg: float
    tol_mm: float

    @property
    def ok(self) -> bool:
        """Every checked joint is within the tolerance."""
        return bool(self.table["ok"].all())

    @property
    def failing(self) -> list[str]:
        """Joints whose zero is off by more than the tolerance."""
        return [j for j, ok in self.table["ok"].items() if not ok]

    @property
    def needed(self) -> np.ndarray:
        """The corrections of the joints out of tolerance (0 elsewhere), rad / m, (n,)."""
        return np.where(self.table["ok"].to_numpy(bool), 0.0, self.corrections)

    def summary(self) -> dict:
        """Headline numbers (units in the keys)."""
        rev = self.table["type"] == "revolute"
        errs = self.table.loc[rev, "correction_deg"].abs()
        return {"max_zero_error_deg": float(errs.max()) if len(errs) else 0.0,
                "max_tool_effect_mm": float(self.table["tool_effect_mm"].max()),
                "joints_out_of_tolerance": len(self.failing),
                "mastered": self.ok}


def mastering_from_marks(model, marks: pd.DataFrame, q_config=None, tol_deg: float = 0.02,
                         tol_mm: float = 0.01, tool_point=None) -> MasteringCheck:
    """Encoder-zero corrections from the joint readings at their reference marks.

    Parameters
    ----------
    model : KinematicModel
        Nominal model (joint names, types; the lever arms).
    marks : pandas.DataFrame
        One row per joint checked: ``joint`` (name), ``reading_rad`` (the controller's reading
        at the mark, rad / m) and ``reference_rad`` (the mark's reference angle, rad / m).
    q_config : (n,) array_like, optional
        Configuration at which the tool effect is evaluated (the lever arms), rad / m; default
        the readings at the marks (joints without a mark at 0).
    tol_deg : float
        Tolerance of a revolute joint's zero error, deg (the cell's ``mastering_tol_deg``).
    tol_mm : float
        Tolerance of a prismatic joint's zero error, mm.
    tool_point : (3,) array_like, optional
        Tool point in the flange frame for the lever arms, m (see :func:`lever_arms`).

    Returns
    -------
    MasteringCheck

    Raises
    ------
    DataError
        Missing columns, unknown or repeated joints, non-finite values.
    """
    where = "reference-mark readings"
    need = {"joint", "reading_rad", "reference_rad"}
    if not isinstance(marks, pd.DataFrame) or not need <= set(marks.columns):
        raise DataError(f"The mark table needs the columns {sorted(need)}.", where=where,
                        fix="one row per joint: joint, reading_rad, reference_rad.")
    names = list(model.joint_names)
    reading = np.full(model.n_joints, np.nan)
    reference = np.full(model.n_joints, np.nan)
    for row, (j, r, ref) in enumerate(marks[["joint", "reading_rad", "reference_rad"]]
                                      .itertuples(index=False)):
        if j not in names:
            raise DataError(f"Unknown joint {j!r}.", where=f"{where}, row {row}",
                            fix=f"use one of {names}.")
        k = names.index(j)
        if np.isfinite(reading[k]):
            raise DataError(f"Joint {j} appears twice.", where=f"{where}, row {row}",
                            fix="give one reading per joint.")
        try:
            r, ref = float(r), float(ref)
        except (TypeError, ValueError):
            raise DataError(f"Reading {r!r} / reference {ref!r} is not a number.",
                            where=f"{where}, row {row} (joint {j})",
                            fix=("write the reading and the reference as numbers in the file's "
                                 "unit.")) from None
        if not (np.isfinite(r) and np.isfinite(ref)):
            raise DataError("Reading or reference is NaN or infinite.",
                            where=f"{where}, row {row} (joint {j})",
                            fix="jog the joint to its mark again and record the reading.")
        if model.joint_types[k] == "revolute" and max(abs(r), abs(ref)) > 4 * math.pi:
            raise DataError(f"Reading {r:.6g} is beyond ±4π: degrees where radians are "
                            "expected?", where=f"{where}, row {row} (joint {j})",
                            fix="give readings in rad.")
        reading[k], reference[k] = r, ref
    if not np.isfinite(reading).any():
        raise DataError("No joint has a mark reading.", where=where,
                        fix="record at least one joint at its mark.")
    corr = np.where(np.isfinite(reading), reference - reading, 0.0)
    rev = _revolute_mask(model.joint_types)
    # wrap revolute corrections into (-pi, pi]
    corr[rev] = (corr[rev] + np.pi) % (2 * np.pi) - np.pi
    qc = np.where(np.isfinite(reading), reading, 0.0) if q_config is None else \
        np.asarray(q_config, float)
    L = lever_arms(model, qc, tool_point=tool_point)
    effect_mm = np.abs(corr) * L * 1e3
    ok = np.where(rev, np.degrees(np.abs(corr)) <= tol_deg, np.abs(corr) * 1e3 <= tol_mm)
    ok = ok | ~np.isfinite(reading)
    table = pd.DataFrame({
        "type": model.joint_types, "reading_rad": reading, "reference_rad": reference,
        "correction_rad": corr,
        "correction_deg": np.where(rev, np.degrees(corr), np.nan),
        "correction_mm": np.where(rev, np.nan, corr * 1e3),
        "lever_arm_m": L, "tool_effect_mm": effect_mm, "ok": ok,
        "checked": np.isfinite(reading)}, index=pd.Index(names, name="joint"))
    return MasteringCheck(table, corr, float(tol_deg), float(tol_mm))
