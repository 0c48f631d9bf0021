"""Which diagrams and runs the C generator takes, and the messages naming what it cannot take.

A block compiles to C when an emitter is registered for its type
(:func:`.emitter.emitter_for`); a run with continuous states when its solver
is a fixed-step one the generated C has. The refusals name every block at
fault and the way out (another block, ``shad_blocks.cgen.register``, the
interpreter).
"""

from __future__ import annotations

from typing import Any

from ..core.block import Block
from ..core.plan import Plan, plan_of
from .emitter import CodegenError, UnsupportedBlockError, emitter_for, no_emitter_reason, supported_types
from .source import SOLVER_STAGES

#: How the refusal of ``mode="compiled"`` names the way out.
FALLBACK_HINT = 'or pass fallback=True (or mode="auto") to run it interpreted'


def unsupported_message(cd: Plan, bad: list[tuple[str, Block]], purpose: str = "generate C for", hint: str = "") -> str:
    """The message naming every block without an emitter; ``hint`` names the caller's fallback.

    Parameters
    ----------
    cd : Plan
        The plan.
    bad : list of (str, Block)
        The blocks without an emitter: (path, block).
    purpose : str
        What the caller does ("export ... as a C FMU").
    hint : str
        What to do instead ("" : none).
    """
    listed = "; ".join(
        f"block {p!r} ({type(b).__name__})" + (f" ({why})" if (why := no_emitter_reason(b)) else "") for p, b in bad
    )
    types = sorted({type(b).__name__ for _, b in bad})
    return (
        f"cannot {purpose} diagram {cd.diagram.name!r}: {listed} "
        f"{'has' if len(bad) == 1 else 'have'} no C emitter. Blocks with C emitters: "
        f"{', '.join(supported_types())}. Replace the block"
        + (", register" if hint else " or register")
        + f" an emitter for {' / '.join(types)} with shad_blocks.cgen.register(...)"
        + (f", {hint}" if hint else "")
        + "."
    )


def check_supported(cd: Any, purpose: str = "generate C for", hint: str = "") -> None:
    """Raise :class:`UnsupportedBlockError` naming every block without a C emitter.

    Parameters
    ----------
    cd : Plan or CompiledDiagram
        The compiled diagram (or its plan).
    purpose : str
        What the caller does, for the message.
    hint : str
        What to do instead, appended to the message.
    """
    cd = plan_of(cd)
    bad = [(p, b) for p, b in cd.leaves.items() if emitter_for(b) is None]
    if bad:
        raise UnsupportedBlockError(unsupported_message(cd, bad, purpose, hint))


def check_compilable(cd: Any) -> None:
    """Raise :class:`UnsupportedBlockError` naming every block (path and type) without a C emitter.

    Checked once per plan (its blocks never change).

    Parameters
    ----------
    cd : Plan or CompiledDiagram
        The compiled diagram (or its plan).
    """
    cd = plan_of(cd)
    if cd.executor_cache.get("c-compilable"):  # a plan's blocks never change: checked once
        return
    bad = [(p, b) for p, b in cd.leaves.items() if emitter_for(b) is None]
    if not bad:
        cd.executor_cache["c-compilable"] = True
    else:
        raise UnsupportedBlockError(unsupported_message(cd, bad, 'run compiled (mode="compiled") the', FALLBACK_HINT))


def check_compiled_solver(solver: str, cd: Plan | None = None) -> str:
    """``solver`` if the generated C has it (a fixed-step one), else :class:`CodegenError` saying why.

    A variable-step solver (``"dopri5"``) runs interpreted: ``mode="auto"`` and ``fallback=True``
    fall back to the interpreter with this reason.

    Parameters
    ----------
    solver : str
        The run's solver.
    cd : Plan, optional
        The plan (its first continuous block is named in the message).
    """
    if solver in SOLVER_STAGES:
        return solver
    cont = [e for e in cd.entries if e.continuous] if cd is not None else []
    who = f" (block {cont[0].path!r} ({type(cont[0].block).__name__}) has continuous states)" if cont else ""
    raise CodegenError(
        f"solver={solver!r} is variable-step; the generated C integrates continuous states with a fixed-step "
        f'solver only, one of {sorted(SOLVER_STAGES)}{who}: run it interpreted (mode="interpreted" or "auto")'
    )


def unsupported_blocks(cd: Any) -> list[tuple[str, str]]:
    """(path, type) of the blocks without a C emitter.

    Parameters
    ----------
    cd : Plan or CompiledDiagram
        The compiled diagram (or its plan).
    """
    cd = plan_of(cd)
    return [(p, type(b).__name__) for p, b in cd.leaves.items() if emitter_for(b) is None]


def _unsupported_reason(cd: Plan) -> str:
    """What ``mode="auto"`` says when blocks have no C emitter: each, and why when it is known."""
    parts = []
    for p, b in cd.leaves.items():
        if emitter_for(b) is None:
            why = no_emitter_reason(b)
            parts.append(f"block {p!r} ({type(b).__name__})" + (f": {why}" if why else ""))
    return "no C emitter for " + "; ".join(parts)
