"""Build and cache the compiled-run libraries: the system C compiler, the disk cache, ctypes loading.

:func:`library` turns the C source of a run (the generated model plus the
run wrapper ``c/run.c``, :func:`run_source`) into a loaded
:class:`Library`. It is keyed by the SHA-256 of the source, the compiler's
identity and the flags; kept in memory and on disk in :func:`cache_dir`, so
a structure is compiled once per machine, whatever its parameters.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .emitter import CodegenError
from .model import GeneratedModel

#: gcc flags of the compiled mode: those of the FMU export (no FMA contraction, no
#: fast-math, so the C arithmetic is numpy's)
CFLAGS: tuple[str, ...] = ("-O2", "-shared", "-fPIC", "-fvisibility=hidden", "-ffp-contract=off")


def host_cflags() -> tuple[str, ...]:
    """Flags for this machine: ``-mfma`` where the CPU has FMA, so the emitters' explicit ``fma()``
    (BLAS's fused kernels) is one instruction instead of a libm call. Same results: ``fma`` is
    exact either way, and ``-ffp-contract=off`` still forbids contracting anything else."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return ("-mfma",) if "fma" in line.split(":", 1)[1].split() else ()
    except OSError:
        pass
    return ()


_LAYOUT_FIELDS = (
    "size",
    "S",
    "X",
    "P",
    "K",
    "U",
    "msg",
    "tick",
    "ns",
    "nx",
    "np",
    "nk",
    "nu",
    "msg_len",
    "XC",
    "solver",
    "nxc",
    "sh",
    "nsh",
)

#: the run wrapper around the generated model (package data: C kept as C)
_RUN_C = (resources.files(__package__) / "c" / "run.c").read_text()


# -- build and cache ------------------------------------------------------------------
def cache_dir() -> Path:
    """Where compiled libraries are kept: ``$SHAD_BLOCKS_CACHE_DIR``, else the user cache dir.

    The user cache dir is ``$XDG_CACHE_HOME/shad_blocks/compiled`` (default
    ``~/.cache/...``); when it is not writable, a folder in the temp dir.
    Delete the folder (or call :func:`clear_cache`) to rebuild everything.
    """
    env = os.environ.get("SHAD_BLOCKS_CACHE_DIR")
    candidates = [Path(env)] if env else []
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    candidates.append(Path(base) / "shad_blocks" / "compiled")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    candidates.append(Path(tempfile.gettempdir()) / f"shad_blocks-{uid}" / "compiled")
    for d in candidates:
        try:
            d.mkdir(parents=True, exist_ok=True)
            if os.access(d, os.W_OK):
                return d
        except OSError:
            continue
    raise CodegenError(f"no writable cache folder for compiled runs (tried {', '.join(map(str, candidates))})")


@dataclass
class Library:
    """A loaded compiled-run library and the struct layout it reports."""

    key: str
    path: Path
    dll: ctypes.CDLL
    layout: dict[str, int]
    fn: dict[str, Any] = field(default_factory=dict)


@dataclass
class BuildInfo:
    """How the library of a run was obtained."""

    cache: str  # "hit" (memory or disk) or "miss" (compiled now)
    where: str  # "memory", "disk" or "compiled"
    compile_time_s: float  # the C compiler's time (0 on a hit)
    key: str
    path: Path


_LIBS: dict[str, Library] = {}
_HOST: list[tuple[str, ...]] = []


def _host_flags() -> tuple[str, ...]:  # looked up once per process
    if not _HOST:
        _HOST.append(host_cflags())
    return _HOST[0]


_LOCK = threading.Lock()
_COMPILER_IDS: dict[str, str] = {}


_WHICH: dict[str, str | None] = {}


def find_compiler(cc: str | None) -> str:
    """The C compiler to use: ``cc``, else ``$CC``, else gcc; :class:`CodegenError` if it is not installed."""
    compiler = cc or os.environ.get("CC") or "gcc"
    if compiler not in _WHICH:
        _WHICH[compiler] = shutil.which(compiler)
    if _WHICH[compiler] is None:
        del _WHICH[compiler]  # look again next time (it may be installed by then)
        raise CodegenError(f"compiled mode: C compiler {compiler!r} not found: install gcc (or set $CC)")
    return compiler


def _compiler_id(compiler: str) -> str:
    """The compiler's path and version (part of the cache key), looked up once per process."""
    if compiler not in _COMPILER_IDS:
        try:
            out = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=30).stdout
        except (OSError, subprocess.SubprocessError):
            out = ""
        _COMPILER_IDS[compiler] = f"{_WHICH.get(compiler)}|{out.splitlines()[0] if out else '?'}"
    return _COMPILER_IDS[compiler]


def run_source(gm: GeneratedModel) -> str:
    """The one C translation unit of a compiled run: model.h, model.c and the run wrapper."""
    body = gm.files["model.c"].replace('#include "model.h"\n', gm.files["model.h"], 1)
    return body + _RUN_C


def library(source: str, cc: str | None = None, extra_cflags: Sequence[str] = ()) -> tuple[Library, BuildInfo]:
    """Load (from memory or the disk cache) or build the library of ``source``."""
    compiler = find_compiler(cc)
    flags = (*CFLAGS, *_host_flags(), *extra_cflags)
    digest = hashlib.sha256()
    digest.update(_compiler_id(compiler).encode())
    digest.update("\0".join(flags).encode())
    digest.update(b"\0")
    digest.update(source.encode())
    key = digest.hexdigest()[:32]
    with _LOCK:
        lib = _LIBS.get(key)
        if lib is not None:
            return lib, BuildInfo("hit", "memory", 0.0, key, lib.path)
        folder = cache_dir()
        so = folder / f"sb_{key}.so"
        where, seconds = "disk", 0.0
        if not so.is_file():
            seconds = _compile(compiler, flags, source, folder, so)
            where = "compiled"
        lib = _load(key, so)
        _LIBS[key] = lib
    return lib, BuildInfo("miss" if where == "compiled" else "hit", where, seconds, key, so)


def _compile(compiler: str, flags: Sequence[str], source: str, folder: Path, so: Path) -> float:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="sb_build-", dir=folder) as tmp:
        src = Path(tmp) / "run.c"
        src.write_text(source)
        out = Path(tmp) / "run.so"
        cmd = [compiler, *flags, str(src), "-o", str(out), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise CodegenError(f"compiled mode: compiling the run failed ({' '.join(cmd)}):\n{proc.stderr[-4000:]}")
        (folder / (so.stem + ".c")).write_text(source)  # kept for inspection
        os.replace(out, so)  # atomic: another process sees the whole library or none
    return time.perf_counter() - t0


def _load(key: str, so: Path) -> Library:
    dll = ctypes.CDLL(str(so))
    i64, vp = ctypes.c_int64, ctypes.c_void_p
    fns = {}
    for name, res, args in (
        ("sb_run_layout", None, [vp]),
        ("sb_run_init", None, [vp, i64]),
        ("sb_run_configure", i64, [vp, i64]),
        (
            "sb_run_ticks",
            i64,
            [vp, i64, i64, i64, i64, i64, i64, i64, i64, i64, vp, vp, i64, vp, vp, i64, i64, vp, i64, vp],
        ),
        ("sb_run_step", i64, [vp]),
        ("sb_run_retune", i64, [vp, i64]),
    ):
        f = getattr(dll, name)
        f.restype = res
        f.argtypes = args
        fns[name] = f
    out = np.zeros(len(_LAYOUT_FIELDS), dtype=np.int64)
    fns["sb_run_layout"](out.ctypes.data)
    return Library(key, so, dll, dict(zip(_LAYOUT_FIELDS, (int(v) for v in out))), fns)


def loaded(key: str) -> Library | None:
    """The library of ``key`` (:attr:`BuildInfo.key`) if this process still holds it (not cleared)."""
    return _LIBS.get(key)


def clear_cache(disk: bool = True) -> None:
    """Forget the libraries loaded in this process; with ``disk`` also delete the cache folder's files."""
    with _LOCK:
        _LIBS.clear()
        if disk:
            for f in cache_dir().glob("sb_*"):
                if f.is_file():
                    f.unlink(missing_ok=True)
