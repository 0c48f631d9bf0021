"""Writing output files atomically: a reader sees the old file or the whole new one, never a half-written one."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_write"]


def atomic_write(
    path: str | os.PathLike[str], write: Callable[[IO[Any]], object], *, binary: bool = False, fsync: bool = False
) -> Path:
    """Call ``write(f)`` on a temporary file next to ``path``, then rename it onto ``path``.

    On any error (Ctrl-C included) the temporary file is removed and ``path``
    is left as it was.

    Parameters
    ----------
    path : str or path-like
        The file to write; its folder must exist.
    write : callable
        Writes the content into the open file it is given.
    binary : bool
        Open the temporary file in binary mode (else text, UTF-8).
    fsync : bool
        Flush the data to the disk before the rename (survives a power cut, not only a crash).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8") as f:
            write(f)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
