"""Writing output files atomically, and removing what writers killed mid-write left behind.

A writer builds its output under a hidden partial name next to the target
(``.NAME.<pid>-<host>.<random>.tmp`` for :func:`atomic_write`,
``.NAME.<pid>-<host>.<random>.partial`` for the streamed log of
``simulate(log_to=...)``) and renames it onto the target when done, so a
reader sees the old target or the whole new one. A writer killed with
SIGKILL cannot remove its partial file; the next write of the *same target*
does (:func:`remove_stale_partials`), under this rule:

* a partial file whose name records a process of this machine (pid and a
  tag of the host name) that is no longer running has no writer left: it
  is removed;
* any other partial file of the target (another machine's, one whose pid
  was reused, one of an older version without the tag) is removed only
  once nothing in it has been modified for :data:`STALE_AFTER_S` (one hour):
  a live writer modifies its file all the time, the streamed log every chunk.

Nothing else is touched: only hidden names that start with the target's
own name followed by the writer's tag (another target, ``a.b`` beside ``a``,
is never matched) and end in that writer's suffix.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

__all__ = ["STALE_AFTER_S", "atomic_write", "partial_prefix", "remove_stale_partials"]

#: a partial file untouched this long (s) has no writer left, whoever made it
STALE_AFTER_S = 3600.0

_HOST = hashlib.sha1(socket.gethostname().encode()).hexdigest()[:8]


def partial_prefix(path: str | os.PathLike[str]) -> str:
    """The hidden name prefix of this process's partial files of ``path``: ``.NAME.<pid>-<host>.``.

    Parameters
    ----------
    path : str or path-like
        The target file or folder.

    Returns
    -------
    str
        The prefix for ``tempfile.mkstemp`` / ``tempfile.mkdtemp``,
        which add a random part and the suffix.
    """
    return f".{Path(path).name}.{os.getpid()}-{_HOST}."


def _pid_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # another user's process, or a number we cannot ask about: assume it runs
    return True


def _last_modified(p: Path) -> float:
    """The newest modification time of ``p`` and, for a folder, of everything in it."""
    newest = p.lstat().st_mtime
    if p.is_dir() and not p.is_symlink():
        for root, dirs, files in os.walk(p):
            for n in dirs + files:
                try:
                    newest = max(newest, os.lstat(os.path.join(root, n)).st_mtime)
                except OSError:
                    pass
    return newest


def remove_stale_partials(path: str | os.PathLike[str], suffix: str, now: float | None = None) -> list[Path]:
    """Remove the partial files of ``path`` (ending in ``suffix``) that no writer can still be writing.

    The rule is the module's: the writer's process is gone (same machine),
    or nothing in the partial file changed for :data:`STALE_AFTER_S`.

    Parameters
    ----------
    path : str or path-like
        The target about to be written; its folder is searched.
    suffix : str
        The writer's suffix: ``".tmp"`` (:func:`atomic_write`) or ``".partial"`` (the streamed log).
    now : float, optional
        The present time (``time.time()``), for tests.

    Returns
    -------
    list of pathlib.Path
        What was removed (what could not be removed is left, silently: the write goes on).
    """
    path = Path(path)
    now = time.time() if now is None else now
    tagged = re.compile(rf"^\.{re.escape(path.name)}\.(\d+)-([0-9a-f]{{8}})\.[A-Za-z0-9_]+{re.escape(suffix)}$")
    untagged = re.compile(rf"^\.{re.escape(path.name)}\.[A-Za-z0-9_]+{re.escape(suffix)}$")
    removed: list[Path] = []
    try:
        names = os.listdir(path.parent if str(path.parent) else ".")
    except OSError:
        return removed
    for name in names:
        m = tagged.match(name)
        if m is None and untagged.match(name) is None:
            continue
        p = path.parent / name
        try:
            gone = m is not None and m.group(2) == _HOST and not _pid_running(int(m.group(1)))
            if not gone and now - _last_modified(p) < STALE_AFTER_S:
                continue
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
        except OSError:
            continue
        removed.append(p)
    return removed


def _umask() -> int:
    """The process's umask (read by setting it and setting it back: there is no other portable way)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def temp_dir(prefix: str, suffix: str, parent: str | os.PathLike[str]) -> Path:
    """A new folder in ``parent`` (``tempfile.mkdtemp``) with the mode an ordinary ``mkdir`` would give.

    ``mkdtemp`` makes 0700 whatever the umask; a folder built under a hidden name and renamed into place
    (a streamed log, a study session) must be readable by whoever the umask lets read a plain folder.

    Parameters
    ----------
    prefix, suffix : str
        Of the folder's name.
    parent : path-like
        Where to make it.
    """
    path = Path(tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=parent))
    os.chmod(path, 0o777 & ~_umask())
    return path


def atomic_write(
    path: str | os.PathLike[str], write: Callable[[IO[Any]], object], *, binary: bool = False, fsync: bool = False
) -> Path:
    """Call ``write(f)`` on a temporary file next to ``path``, then rename it onto ``path``.

    On any error (Ctrl-C included) the temporary file is removed and ``path``
    is left as it was. The file gets the mode ``open(path, "w")`` would give
    it (0666 less the umask). Temporary files of ``path`` left by killed writers
    are removed first (:func:`remove_stale_partials`).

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
    remove_stale_partials(path, ".tmp")
    fd, tmp = tempfile.mkstemp(prefix=partial_prefix(path), suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600: give the mode an ordinary open() would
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
