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


def yaml_problem(exc: Exception, path) -> tuple[str, str]:
    """One line saying what is wrong in a YAML file, and where (the file, line, column).

    PyYAML's own message is 5–7 lines and names ``<unicode string>`` when the text was read
    first; this keeps its problem and mark and names ``path`` instead.

    Parameters
    ----------
    exc : Exception
        A ``yaml.YAMLError`` (or ``UnicodeDecodeError``) raised while reading ``path``.
    path : str or Path
        The file that was read.

    Returns
    -------
    what : str
        The problem in one line ("mapping values are not allowed here").
    where : str
        ``"<path>, line L, column C"`` (or only the path when YAML gives no position).
    """
    mark = getattr(exc, "problem_mark", None)
    at = f", line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    if isinstance(exc, UnicodeDecodeError):
        what = f"not UTF-8 text (byte {exc.start})"
    else:
        what = " ".join(str(getattr(exc, "problem", None) or exc).split())
        what = what.replace("<unicode string>", str(path))
    return what, f"{path}{at}"
