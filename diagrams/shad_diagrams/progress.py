"""Progress of the long offline commands: tqdm bars on a terminal's stderr, nothing otherwise.

A study or command asks :func:`stages` for a bar over its stages and
:func:`simulation` whether ``simulate`` should draw its own bar over ticks.
Both are silent when stderr is not a terminal (CI logs, pipes, files) and
inside :func:`quiet` (``--quiet``). Never used from the 1 kHz loop of a live run.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Any

__all__ = ["enabled", "quiet", "simulation", "stages", "snapshot", "written_since", "describe_written"]

_QUIET: ContextVar[bool] = ContextVar("shad_diagrams_quiet", default=False)


def enabled() -> bool:
    """Whether progress is shown: stderr is a terminal and no :func:`quiet` is in force.

    Returns
    -------
    bool
        True on an interactive terminal without ``--quiet``.
    """
    isatty = getattr(sys.stderr, "isatty", None)
    return not _QUIET.get() and bool(isatty and isatty())


@contextmanager
def quiet(flag: bool = True) -> Iterator[None]:
    """Within this block, show no progress when ``flag`` is true (``--quiet``).

    Parameters
    ----------
    flag : bool
        True to silence the bars; False leaves the terminal check alone.
    """
    token = _QUIET.set(flag or _QUIET.get())
    try:
        yield
    finally:
        _QUIET.reset(token)


def simulation() -> bool:
    """The ``progress=`` to hand ``Diagram.simulate`` from a command: a bar over ticks only when :func:`enabled`.

    Returns
    -------
    bool
        True on a terminal without ``--quiet``, else False.
    """
    return enabled()


def stages(desc: str, total: int, unit: str = "stage") -> Any:
    """A tqdm bar over ``total`` stages named ``desc``, drawn on stderr only when :func:`enabled`.

    Parameters
    ----------
    desc : str
        What the bar counts, e.g. the study's name.
    total : int
        Number of stages.
    unit : str
        The name of one stage in the bar's rate (``stage``, ``step``, ``member``).

    Returns
    -------
    tqdm.tqdm
        Call ``set_postfix_str(name)`` before a stage and ``update()`` after it;
        close it (or use it as a context manager) at the end.
    """
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled(), leave=False, file=sys.stderr)


def snapshot(folder: Path) -> dict[Path, int]:
    """Each file under ``folder`` (hidden ones left out) with its modification time in ns.

    Parameters
    ----------
    folder : Path
        The output folder (missing: an empty snapshot).

    Returns
    -------
    dict of Path to int
        Paths relative to ``folder``.
    """
    if not folder.is_dir():
        return {}
    return {
        p.relative_to(folder): p.stat().st_mtime_ns
        for p in folder.rglob("*")
        if p.is_file() and not any(part.startswith(".") for part in p.relative_to(folder).parts)
    }


def written_since(folder: Path, before: dict[Path, int]) -> list[Path]:
    """The files under ``folder`` created or changed since the :func:`snapshot` ``before``, sorted.

    Parameters
    ----------
    folder : Path
        The output folder.
    before : dict of Path to int
        What :func:`snapshot` returned before the work.

    Returns
    -------
    list of Path
        Relative to ``folder``.
    """
    return sorted(p for p, mtime in snapshot(folder).items() if before.get(p) != mtime)


def describe_written(folder: Path, files: list[Path]) -> str:
    """One line saying what was written where, e.g. ``wrote 3 files into out: a.json, b.csv, c.png``.

    Parameters
    ----------
    folder : Path
        The output folder.
    files : list of Path
        What :func:`written_since` returned.

    Returns
    -------
    str
        The line (``wrote nothing into ...`` when ``files`` is empty).
    """
    if not files:
        return f"wrote nothing into {folder}"
    names = ", ".join(str(f) for f in files)
    return f"wrote {len(files)} file{'s' if len(files) != 1 else ''} into {folder}: {names}"
