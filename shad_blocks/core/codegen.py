"""Generate the run loop of a compiled diagram as Python source.

One function per diagram structure and log selection: every signal is a
local variable, every block's functions and constants are bound once, and
multi-rate blocks are guarded by ``k % n``. Parameters enter only through
the constants list, so changing them never regenerates code. The same
schedule walk emits C for the FMU export and the compiled mode.

The loop records no block it is calling: an exception names the block
from the line of the generated source it left the loop through (each call
line ends in ``# block i``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from .errors import SimulationError, StopSimulation

if TYPE_CHECKING:
    from .graph import Entry
    from .plan import Plan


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


def make_runner(
    cd: Plan, loop: list[Entry], table_sigs: list[int], log_sig: list[int], decimated: bool = True
) -> Callable[..., int]:
    """Compile the generated source into a function bound to the blocks."""
    src = generate_source(cd, loop, table_sigs, log_sig, decimated)
    entries = cd.entries

    def fail_of(source: str) -> Callable[[int, int, float, Exception], Exception]:
        # The loop sets no "current block" variable per call (a store per call costs ~1 % of a tick): the
        # line the exception left the loop through names the block, from the "# block i" comment on it.
        block_at = {
            n: int(line.rsplit("# block ", 1)[1]) for n, line in enumerate(source.splitlines(), 1) if "# block " in line
        }
        update_lines = {n for n, line in enumerate(source.splitlines(), 1) if n in block_at and " = U" in line}

        def fail(line: int, k: int, dt: float, exc: Exception) -> Exception:
            b = block_at.get(line, -1)
            if isinstance(exc, StopSimulation) and b >= 0:  # an update line comes after the tick's log row
                exc.block, exc.tick, exc.logged = entries[b].path, k, line in update_lines
                return exc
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
    code = compile(src, f"<shad_blocks run loop of {cd.diagram.name}>", "exec")
    exec(code, env)
    run = env["run"]
    run.__source__ = src  # kept for inspection and debugging
    return run  # type: ignore[no-any-return]
