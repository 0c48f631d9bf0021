"""The FMU file: a zip of the FMU folder, written atomically."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

from shad_blocks.core.files import atomic_write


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
