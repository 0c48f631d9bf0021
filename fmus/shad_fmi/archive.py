"""The FMU file: a zip of the FMU folder, written atomically."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any

from shad_blocks.core.files import atomic_write

from .errors import ExportError


def output_path(path: str | os.PathLike[str]) -> Path:
    """The ``.fmu`` to write, checked before any work: its folder must exist (no folders are made).

    Parameters
    ----------
    path : str or path-like
        The FMU file to write.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ExportError
        The folder of ``path`` does not exist, or ``path`` is a folder.
    """
    out = Path(path)
    if not out.parent.is_dir():
        raise ExportError(f"cannot write the FMU {str(out)!r}: the folder {str(out.parent)!r} does not exist")
    if out.is_dir():
        raise ExportError(f"cannot write the FMU {str(out)!r}: it is a directory")
    return out


def write_fmu_zip(root: Path, out: Path) -> None:
    """Zip the FMU folder ``root`` into ``out`` atomically (a temporary file renamed when complete).

    Parameters
    ----------
    root : pathlib.Path
        The FMU folder (``modelDescription.xml``, ``binaries/``,
        ``sources/``); every file under it is stored under its path
        relative to ``root``.
    out : pathlib.Path
        The ``.fmu`` file to write; its folder must exist. On an error the
        temporary file is removed and ``out`` is left as it was.
    """

    def pack(fh: Any) -> None:
        with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(root.rglob("*")):
                if f.is_file():
                    zf.write(f, f.relative_to(root).as_posix())

    atomic_write(out, pack, binary=True)
