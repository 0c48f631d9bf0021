"""Generate the run loop of a compiled diagram as Python source.

One function per diagram structure and log selection: every signal is a
local variable, every block's functions and constants are bound once, and
multi-rate blocks are guarded by ``k % n``. Parameters enter only through
the constants list, so changing them never regenerates code. The same
schedule walk emits C for the FMU export and the compiled mode.

Scalar loop
-----------
For a batch of one, a numpy call on a 3- or 4-vector costs about a
microsecond, mostly allocation and dispatch, so a loop of small blocks
spends its time creating arrays. When every block of the loop offers the
optional scalar methods below, a second loop is generated in which every
signal and state is a flat list of Python floats; the run uses it when the
run is a batch of one, every block's ``scalar_ready(c)`` agrees and the
piece is at least :data:`MIN_SCALAR_TICKS` ticks long (the lists are
converted from and back to the ``(1, *shape)`` arrays once per piece, and
the logged rows are written once per piece). The methods::

    scalar_ready(c) -> bool                       # the run constants allow it (a batch of one)
    scalar_output(t, x, c, *u) -> tuple[list]     # output(), one flat list per output port
    scalar_update(t, x, c, *u) -> list            # update() (stateful blocks)

take ``x`` (a list, or None) and the inputs ``u`` as positional arguments,
one list per input port (no tuple is built per call), flattened in C order.
They must return new lists (never mutate an argument or a returned list)
holding exactly the floats ``output``/``update`` compute: the two loops give
bit-identical runs, which the tests check by running both
(:data:`SCALAR_LOOP` switches the scalar loop off).

Neither loop records which block it is calling: an exception names the block
from the line of the generated source it left the loop through (each call
line ends in ``# block i``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import SimulationError

if TYPE_CHECKING:
    from .graph import Entry
    from .plan import Plan

#: Use the scalar loop where it applies (see the module docstring); False forces the array loop.
SCALAR_LOOP = True
#: Shortest piece of a run given to the scalar loop: below it the conversions would cost more than they save.
MIN_SCALAR_TICKS = 16


def generate_source(
    cd: Plan, entries: list[Entry], table_sigs: list[int], log_sig: list[int], decimated: bool = True
) -> str:
    """Python source of ``run(k0, k1, kup, dt, S, X, C, T, L, li, dec) -> li``.

    ``entries`` are the blocks run per tick, ``table_sigs`` the signals read
    per tick from the precomputed chunk tables ``T``.
    """
    w: list[str] = []
    emit = w.append
    emit("def run(k0, k1, kup, dt, S, X, C, T, L, li, dec):")
    if has_scalar_methods(entries):
        emit("    if SCALAR_READY(k1 - k0, S, X, C, T, L):")
        emit("        return RUN_SCALAR(k0, k1, kup, dt, S, X, C, T, L, li, dec)")
    used = _used_signals(entries, table_sigs, log_sig)
    for j in used:
        emit(f"    s{j} = S[{j}]")
    for e in entries:
        if e.stateful:
            emit(f"    x{e.index} = X[{e.index}]")
        emit(f"    c{e.index} = C[{e.index}]")
    for ti in range(len(table_sigs)):
        emit(f"    T{ti} = T[{ti}]")
    for m in range(len(log_sig)):
        emit(f"    L{m} = L[{m}]")
    emit("    k = k0")
    emit("    try:")
    emit("        for k in range(k0, k1):")
    emit("            t = k * dt")
    if table_sigs:
        emit("            j = k - k0")
    for ti, j in enumerate(table_sigs):
        emit(f"            s{j} = T{ti}[j]")
    for e in entries:
        if not e.out_idx:
            continue
        ind = "            "
        if e.period > 1:
            emit(f"{ind}if k % {e.period} == 0:")
            ind += "    "
        outs = "".join(f"s{j}, " for j in e.out_idx)
        ins = "(" + "".join(f"s{j}, " for j in e.in_idx) + ")"
        x = f"x{e.index}" if e.stateful else "None"
        emit(f"{ind}{outs}= O{e.index}(t, {x}, {ins}, c{e.index})  # block {e.index}")
    if log_sig and decimated:
        emit("            if k % dec == 0:")
        for m, j in enumerate(log_sig):
            emit(f"                L{m}[li] = s{j}")
        emit("                li += 1")
    elif log_sig:
        for m, j in enumerate(log_sig):
            emit(f"            L{m}[li] = s{j}")
        emit("            li += 1")
    stateful = [e for e in entries if e.stateful]
    if stateful:
        emit("            if k < kup:")
        for e in stateful:
            ind = "                "
            if e.period > 1:
                emit(f"{ind}if k % {e.period} == 0:")
                ind += "    "
            ins = "(" + "".join(f"s{j}, " for j in e.in_idx) + ")"
            emit(f"{ind}x{e.index} = U{e.index}(t, x{e.index}, {ins}, c{e.index})  # block {e.index}")
    emit("    except Exception as exc:")
    emit("        raise FAIL(exc.__traceback__.tb_lineno, k, dt, exc) from exc")
    for j in used:
        emit(f"    S[{j}] = s{j}")
    for e in stateful:
        emit(f"    X[{e.index}] = x{e.index}")
    emit("    return li")
    return "\n".join(w) + "\n"


def _used_signals(entries: list[Entry], table_sigs: list[int], log_sig: list[int]) -> list[int]:
    return sorted({j for e in entries for j in e.in_idx + e.out_idx} | set(table_sigs) | set(log_sig))


def has_scalar_methods(entries: list[Entry]) -> bool:
    """Whether the loop has blocks and every one offers the scalar methods (module docstring)."""
    return bool(entries) and all(
        callable(getattr(e.block, "scalar_ready", None))
        and callable(getattr(e.block, "scalar_output", None))
        and (not e.stateful or callable(getattr(e.block, "scalar_update", None)))
        for e in entries
    )


def generate_scalar_source(
    cd: Plan, entries: list[Entry], table_sigs: list[int], log_sig: list[int], decimated: bool = True
) -> str:
    """Python source of the scalar loop ``run_scalar``, same arguments and result as :func:`generate_source`.

    Signals and states are flat lists of floats inside the loop; the arrays
    of ``S``, ``X`` and ``T`` are converted on entry, and ``S``, ``X`` and the
    logged rows of ``L`` written back on exit.
    """
    w: list[str] = []
    emit = w.append
    emit("def run_scalar(k0, k1, kup, dt, S, X, C, T, L, li, dec):")
    used = _used_signals(entries, table_sigs, log_sig)
    for j in used:
        emit(f"    s{j} = S[{j}].reshape(-1).tolist()")
    for e in entries:
        if e.stateful:
            emit(f"    x{e.index} = X[{e.index}].reshape(-1).tolist()")
        emit(f"    c{e.index} = C[{e.index}]")
    # Tables and logged rows as flat lists of floats: one object each for the garbage collector (a list
    # per tick would make it scan thousands of survivors, and its full passes over the heap cost ~0.1 s).
    for ti in range(len(table_sigs)):
        emit(f"    T{ti} = T[{ti}].reshape(-1).tolist()")
    for m in range(len(log_sig)):
        emit(f"    R{m} = []")
        emit(f"    A{m} = R{m}.extend")
    emit("    li0 = li")
    emit("    k = k0")
    emit("    try:")
    emit("        for k in range(k0, k1):")
    emit("            t = k * dt")
    if table_sigs:
        emit("            j = k - k0")
    widths = [math.prod(cd.signals[j].shape) for j in table_sigs]
    for n in sorted(set(widths)):  # the row offset of each table width, once per tick
        emit(f"            j{n} = {n} * j")
    for ti, (j, n) in enumerate(zip(table_sigs, widths)):
        emit(f"            s{j} = T{ti}[j{n}:j{n} + {n}]")
    for e in entries:
        if not e.out_idx:
            continue
        ind = "            "
        if e.period > 1:
            emit(f"{ind}if k % {e.period} == 0:")
            ind += "    "
        outs = "".join(f"s{j}, " for j in e.out_idx)
        ins = "".join(f", s{j}" for j in e.in_idx)
        x = f"x{e.index}" if e.stateful else "None"
        emit(f"{ind}{outs}= O{e.index}(t, {x}, c{e.index}{ins})  # block {e.index}")
    if log_sig:
        ind = "            "
        if decimated:
            emit("            if k % dec == 0:")
            ind += "    "
        for m, j in enumerate(log_sig):
            emit(f"{ind}A{m}(s{j})")
        emit(f"{ind}li += 1")
    stateful = [e for e in entries if e.stateful]
    if stateful:
        emit("            if k < kup:")
        for e in stateful:
            ind = "                "
            if e.period > 1:
                emit(f"{ind}if k % {e.period} == 0:")
                ind += "    "
            ins = "".join(f", s{j}" for j in e.in_idx)
            emit(f"{ind}x{e.index} = U{e.index}(t, x{e.index}, c{e.index}{ins})  # block {e.index}")
    emit("    except Exception as exc:")
    emit("        raise FAIL(exc.__traceback__.tb_lineno, k, dt, exc) from exc")
    for m in range(len(log_sig)):
        emit(f"    if R{m}:")
        emit(f"        L[{m}][li0:li] = ARRAY(R{m}).reshape((li - li0,) + L[{m}].shape[1:])")
    for j in used:
        emit(f"    S[{j}] = ARRAY(s{j}).reshape((1,) + {tuple(cd.signals[j].shape)!r})")
    for e in stateful:
        emit(f"    X[{e.index}] = ARRAY(x{e.index}).reshape(1, -1)")
    emit("    return li")
    return "\n".join(w) + "\n"


def _scalar_ready(cd: Plan, loop: list[Entry], table_sigs: list[int], log_sig: list[int]) -> Callable[..., bool]:
    """The run-time test of the scalar loop: enabled, long enough, a batch of one, every block agreeing."""
    used = _used_signals(loop, table_sigs, log_sig)
    shapes = [(j, (1, *cd.signals[j].shape)) for j in used]
    states = [(e.index, (1, e.block.num_states)) for e in loop if e.stateful]
    blocks = [(e.index, getattr(e.block, "scalar_ready")) for e in loop]  # noqa: B009 - optional method

    def ready(n: int, S: list[Any], X: list[Any], C: list[Any], T: list[Any], L: list[Any]) -> bool:
        if not SCALAR_LOOP or n < MIN_SCALAR_TICKS:
            return False
        if any(np.shape(S[j]) != shape for j, shape in shapes) or any(np.shape(X[i]) != shape for i, shape in states):
            return False
        if any(np.shape(tb)[1:2] != (1,) for tb in T) or any(np.shape(buf)[1:2] != (1,) for buf in L):
            return False
        return all(is_ready(C[i]) for i, is_ready in blocks)

    return ready


def make_runner(
    cd: Plan, loop: list[Entry], table_sigs: list[int], log_sig: list[int], decimated: bool = True
) -> Callable[..., int]:
    """Compile the generated source into a function bound to the blocks."""
    src = generate_source(cd, loop, table_sigs, log_sig, decimated)
    entries = cd.entries

    def fail_of(source: str) -> Callable[[int, int, float, Exception], Exception]:
        # The loops set no "current block" variable per call (a store per call costs ~1 % of a tick): the
        # line the exception left the loop through names the block, from the "# block i" comment on it.
        block_at = {
            n: int(line.rsplit("# block ", 1)[1]) for n, line in enumerate(source.splitlines(), 1) if "# block " in line
        }

        def fail(line: int, k: int, dt: float, exc: Exception) -> Exception:
            b = block_at.get(line, -1)
            if isinstance(exc, SimulationError) or b < 0:
                return exc
            e = entries[b]
            return SimulationError(
                f"block {e.path!r} ({type(e.block).__name__}) raised {type(exc).__name__}: {exc} "
                f"at tick {k} (t = {k * dt:g} s)"
            )

        return fail

    env: dict[str, Any] = {"FAIL": fail_of(src)}
    for e in loop:
        env[f"O{e.index}"] = e.block.output
        if e.stateful:
            env[f"U{e.index}"] = e.block.update
    scalar_src = ""
    if has_scalar_methods(loop):
        scalar_src = generate_scalar_source(cd, loop, table_sigs, log_sig, decimated)
        scalar_env: dict[str, Any] = {"FAIL": fail_of(scalar_src), "ARRAY": np.array}
        for e in loop:
            scalar_env[f"O{e.index}"] = getattr(e.block, "scalar_output")  # noqa: B009 - optional method
            if e.stateful:
                scalar_env[f"U{e.index}"] = getattr(e.block, "scalar_update")  # noqa: B009 - optional method
        exec(compile(scalar_src, f"<shad_blocks scalar run loop of {cd.diagram.name}>", "exec"), scalar_env)
        env["RUN_SCALAR"] = scalar_env["run_scalar"]
        env["SCALAR_READY"] = _scalar_ready(cd, loop, table_sigs, log_sig)
    code = compile(src, f"<shad_blocks run loop of {cd.diagram.name}>", "exec")
    exec(code, env)
    run = env["run"]
    run.__source__ = src + ("\n" + scalar_src if scalar_src else "")  # kept for inspection and debugging
    return run  # type: ignore[no-any-return]
