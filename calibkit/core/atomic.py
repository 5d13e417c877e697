"""Files written whole or not at all, and their hashes (used by the cell, the readers' writers
and the report)."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

from calibkit.core.errors import CellError

__all__ = ["atomic_write_bytes", "sha256_file", "CellWriteError"]


def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of the file at ``path``, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def atomic_write_bytes(path: str | os.PathLike, data: bytes, mode: int = 0o644) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, os.replace).

    Parameters
    ----------
    path : path-like
        Destination; its folder is created if needed. An existing file is replaced only once the
        new content is fully on disk, so an interrupted write leaves the previous file intact.
    data : bytes
        The new content.
    mode : int
        Permission bits of the written file.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as e:  # a file in the way, a read-only folder, a full disk
        raise _write_error(path, e) from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(e, OSError):
            raise _write_error(path, e) from None
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return path


class CellWriteError(CellError, OSError):
    """A file of the cell (or an output the user named) cannot be written; still an OSError
    for callers that catch those."""


def _write_error(path: Path, e: OSError) -> CellError:
    why = ("it is a folder" if path.is_dir() else "a file is in the way of its folder"
           if isinstance(e, (NotADirectoryError, FileExistsError)) else
           "the folder is read-only" if isinstance(e, PermissionError) else e.strerror or str(e))
    return CellWriteError(f"Cannot write {path.name}: {why}.", where=str(path),
                     fix="choose a file path in a folder you can write to (check its "
                         "permissions and free space).")
