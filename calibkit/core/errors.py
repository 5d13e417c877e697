"""The one exception family of calibkit.

Every error caused by user input (files, parameters, cell folders) is a
:class:`CalibkitError` whose message says *what* is wrong, *where* (file, row,
column, pose index, joint) and *what to do*. Code paths that read user data
catch low-level exceptions (numpy, yaml, pinocchio) and re-raise one of these.
"""

from __future__ import annotations


class CalibkitError(Exception):
    """Base class of all calibkit errors.

    Parameters
    ----------
    what : str
        What is wrong, in one sentence.
    where : str, optional
        Where it is: a file, row/column, pose index, joint name...
    fix : str, optional
        What the user should do about it.
    """

    def __init__(self, what: str, where: str | None = None, fix: str | None = None):
        self.what = what
        self.where = where
        self.fix = fix
        parts = [what]
        if where:
            parts.append(f"Where: {where}.")
        if fix:
            parts.append(f"What to do: {fix}")
        super().__init__(" ".join(parts))


class ModelError(CalibkitError):
    """A robot model (MDH table, URDF, parameter vector) is invalid."""


class DataError(CalibkitError):
    """Measured or logged data is malformed, inconsistent or in the wrong units."""


class CellError(CalibkitError):
    """A cell folder is missing, corrupted, or a step is run out of order."""
