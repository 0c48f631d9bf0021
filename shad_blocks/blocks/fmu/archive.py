"""Opening an FMU archive safely: checks before extracting, a private folder that always goes.

An FMU is a zip file from somewhere else. Nothing is extracted before every
member has been checked (no absolute path, no ``..``, no drive letter, no
symbolic link, not more than :data:`MAX_UNPACKED_BYTES` in all), and the
folder it is extracted to is removed when its :class:`Unpacked` goes, at
interpreter exit, or on :meth:`Unpacked.cleanup`, also after a failure.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import tempfile
import weakref
import zipfile
from pathlib import Path, PurePosixPath

from .errors import FMUError

__all__ = ["MAX_UNPACKED_BYTES", "Unpacked", "unpack"]

#: refuse archives that would unpack to more than this many bytes
MAX_UNPACKED_BYTES = 4 * 2**30


def _check_members(path: Path, zf: zipfile.ZipFile) -> None:
    """Refuse members that would land outside the extraction folder (before extracting anything)."""
    total = 0
    for info in zf.infolist():
        name = info.filename
        parts = PurePosixPath(name.replace("\\", "/")).parts
        mode = (info.external_attr >> 16) & 0o170000
        if (
            name.startswith(("/", "\\"))
            or re.match(r"^[A-Za-z]:", name)
            or ".." in parts
            or "\0" in name
            or mode == stat.S_IFLNK
        ):
            what = "a symbolic link" if mode == stat.S_IFLNK else "a path outside the extraction folder"
            raise FMUError(
                f"FMU {str(path)!r}: unsafe archive member {name!r} ({what}); refusing to extract "
                "anything from this file"
            )
        total += info.file_size
    if total > MAX_UNPACKED_BYTES:
        raise FMUError(f"FMU {str(path)!r}: unpacks to {total / 2**30:.1f} GiB; refusing to extract it")


class Unpacked:
    """A private extraction folder (mode 0700), removed when this object goes or on :meth:`cleanup`.

    Parameters
    ----------
    path : Path
        The FMU file (for messages).
    zf : zipfile.ZipFile
        The open archive, its members already checked.
    """

    def __init__(self, path: Path, zf: zipfile.ZipFile) -> None:
        #: the folder the archive was extracted to
        self.dir = tempfile.mkdtemp(prefix="shad_fmu_")
        self._finalizer = weakref.finalize(self, shutil.rmtree, self.dir, True)
        try:
            root = os.path.realpath(self.dir)
            for info in zf.infolist():
                target = os.path.realpath(os.path.join(root, info.filename))
                if os.path.commonpath([root, target]) != root:  # belt and braces after _check_members
                    raise FMUError(f"FMU {str(path)!r}: archive member {info.filename!r} escapes the folder")
                zf.extract(info, root)
        except BaseException:
            self.cleanup()
            raise

    def cleanup(self) -> None:
        """Remove the folder now (a second call does nothing)."""
        self._finalizer()

    @property
    def alive(self) -> bool:
        """Whether the folder still exists (not cleaned up)."""
        return self._finalizer.alive


def unpack(path: Path) -> Unpacked:
    """Check the FMU file and extract it into a private folder.

    Parameters
    ----------
    path : Path
        The ``.fmu`` file.

    Returns
    -------
    Unpacked
        The extraction folder; it holds a ``modelDescription.xml``.

    Raises
    ------
    FMUError
        No such file, not a zip archive, a damaged one, an unsafe member,
        or no ``modelDescription.xml`` at its root. Nothing is left behind.
    """
    if not path.is_file():
        raise FMUError(f"FMU {str(path)!r}: no such file")
    if not zipfile.is_zipfile(path):
        raise FMUError(f"FMU {str(path)!r}: not a zip archive (an FMU is a zip file with a modelDescription.xml)")
    try:
        with zipfile.ZipFile(path) as zf:
            _check_members(path, zf)
            if "modelDescription.xml" not in set(zf.namelist()):
                raise FMUError(f"FMU {str(path)!r}: the archive has no modelDescription.xml at its root")
            return Unpacked(path, zf)
    except zipfile.BadZipFile as exc:
        raise FMUError(f"FMU {str(path)!r}: damaged zip archive: {exc}") from None
