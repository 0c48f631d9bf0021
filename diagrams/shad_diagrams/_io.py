"""Output files of the studies: written atomically (never a half-written file)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from shad_blocks.core.files import atomic_write


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` via a temporary file and a rename."""

    def dump(f: Any) -> None:
        json.dump(obj, f, indent=2, default=float)
        f.write("\n")

    atomic_write(path, dump)


def cannot_create(path: Path, exc: OSError) -> OSError:
    """The error for an output ``path`` that could not be written: names the user's path, not a temporary file.

    Parameters
    ----------
    path : Path
        The file or folder the user asked for.
    exc : OSError
        What the filesystem said (its ``strerror``, e.g. permission denied).

    Returns
    -------
    OSError
        ``cannot create PATH: permission denied (choose a place you can write to)``, with ``exc``'s errno.
    """
    reason = (exc.strerror or type(exc).__name__).lower()
    err = OSError(f"cannot create {path}: {reason} (choose a place you can write to)")
    err.errno = exc.errno
    return err


def is_about(exc: OSError, path: Path) -> bool:
    """Whether ``exc`` concerns ``path``, its folder or a temporary file beside it (not an input file).

    Parameters
    ----------
    exc : OSError
        The error raised while writing.
    path : Path
        The output file or folder.

    Returns
    -------
    bool
        True when the error's filename is ``path``, one of its parents or lies in ``path``'s folder or below ``path``.
    """
    if exc.filename is None:
        return False
    name = Path(str(exc.filename)).absolute()
    target = path.absolute()
    return name == target or name in target.parents or name.parent in (target, target.parent) or target in name.parents
