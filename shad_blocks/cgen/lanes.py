"""Lanes inner: a batched compiled run's members as the inner, vectorisable loop.

The member code of a block (its ``output`` and ``update`` sections, written
for one ``sb_model *m``) indexes ``m->S[j]``, ``m->X[j]``, ``m->P[j]``,
``m->K[j]`` and ``m->U[j]``. In a batched run the members are independent and
run the same statements, so :class:`LaneSections` rewrites each block's
statements for a struct of arrays over :data:`LANES` members
(``m->S[j][l_]``, one row of lanes per value) and wraps them in a loop over
the lanes, which gcc turns into SIMD code where the arithmetic allows
(``c/run.c`` gathers the members' structs into such lane groups, runs the
ticks and scatters the signals and states back). The statements, their
order and their association are the member code's own: every member gets
the same bits as the member-by-member loop.

A block whose statements do not rewrite runs its own member code on each
member's struct within the lanes (its signals and states copied in and
back): a helper working on whole vectors (``&m->X[j]``), the struct itself
or another field of it (``m->msg``, ``m->XC``), a write to a parameter or run
constant, or a run-time check before a computed index (a lane goes on past
its failed check, which must not index out of an array). Other run-time
checks (:meth:`.CBlock.fail`) become lane flags: a raised flag re-runs the
tick member by member, which gives the member loop's first failure and its
message. Continuous states keep the whole model member by member
(:attr:`LaneSections.blocker`): their solver steps whole arrays.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .emitter import Slot

#: members per lane group (the inner loop's trip count); a multiple of every SIMD width in use
LANES = 16
#: the model arrays a lane group holds one row of lanes per value of
LANE_ARRAYS = ("S", "X", "P", "K", "U")
#: fields of the model struct that are the same for every member of a group (read as they are)
_SCALAR_FIELDS = ("tick", "sh", "started")

_FIELD = re.compile(r"\bm\s*->\s*([A-Za-z_]\w*)|\bm\b")
_WRITE = re.compile(r"\s*(=(?!=)|[-+*/%&|^]=|<<=|>>=|\+\+|--)")
_FAILS = re.compile(r"\breturn\b|\bgoto\b|\bsnprintf\b")


def _closing_bracket(text: str, start: int) -> int:
    """Index of the ``]`` that closes the ``[`` at ``start`` (-1 when unbalanced)."""
    depth = 0
    for i in range(start, len(text)):
        if text[i] == "[":
            depth += 1
        elif text[i] == "]":
            depth -= 1
            if depth == 0:
                return i
    return -1


class _NotInLanes(Exception):
    """Why a line of member code cannot run in lanes."""


def _rewrite(text: str) -> str:
    """``text`` with every ``m->A[expr]`` of a lane array as ``m->A[expr'][l_]`` (``expr`` rewritten too)."""
    out: list[str] = []
    pos = 0
    while True:
        match = _FIELD.search(text, pos)
        if match is None:
            out.append(text[pos:])
            return "".join(out)
        name = match.group(1)
        if name is None:
            raise _NotInLanes("it passes the model struct itself")
        if name in _SCALAR_FIELDS:
            out.append(text[pos : match.end()])
            pos = match.end()
            continue
        if name not in LANE_ARRAYS:
            raise _NotInLanes(f"it uses m->{name}")
        before = text[: match.start()].rstrip()
        if before.endswith("&") and not before.endswith("&&"):
            raise _NotInLanes(f"it passes a pointer into m->{name} (a helper working on whole vectors)")
        rest = match.end()
        while rest < len(text) and text[rest] == " ":
            rest += 1
        if rest >= len(text) or text[rest] != "[":
            raise _NotInLanes(f"it uses m->{name} as an array (pointer arithmetic or sizeof)")
        close = _closing_bracket(text, rest)
        if close < 0:
            raise _NotInLanes(f"an index into m->{name} spans lines")
        if name != "S" and name != "X" and _WRITE.match(text, close + 1):
            # the lanes hold read-only copies of the parameters and run constants
            raise _NotInLanes(f"it writes m->{name}")
        out.append(f"{text[pos : match.start()]}m->{name}[{_rewrite(text[rest + 1 : close])}][l_]")
        pos = close + 1


_FAIL_TAIL = re.compile(r"\{ snprintf\(m->msg, sizeof m->msg, .*; return 1; \}")
_LITERAL_INDEX = re.compile(r"m->[SXPKU]\[(?!\d+\])")


def lane_check(line: str) -> tuple[str, str] | None:
    """A run-time check ``if (cond) <fail>`` (:meth:`.CBlock.fail`) as a lane flag, or None for other lines.

    Returns ``(code, why)`` as :func:`lane_statement`: the check sets ``f_[l_]``
    when ``cond`` holds; the message comes from re-running the tick member
    by member (``c/run.c``).

    Parameters
    ----------
    line : str
        A C line of a block's output section.
    """
    if not line.startswith("if ("):
        return None
    close, depth = -1, 0
    for i, ch in enumerate(line):
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
            if depth == 0:
                close = i
                break
    if close < 0 or not _FAIL_TAIL.fullmatch(line[close + 1 :].strip()) or line.count("return") != 1:
        return None
    code, why = lane_statement(line[3 : close + 1])
    return (f"f_[l_] |= (int64_t)({code});", "") if not why else ("", why)


def lane_statement(line: str) -> tuple[str, str]:
    """One line of member code rewritten for a lane group: ``(code, "")``, or ``("", why not)``.

    ``m->S[expr]`` becomes ``m->S[expr][l_]`` (likewise X, P, K, U, and within
    ``expr``); ``m->tick``, ``m->started`` and ``m->sh[c]`` stay (one value per group).

    Parameters
    ----------
    line : str
        A C line of a block's output or update section.
    """
    if _FAILS.search(line):
        return "", "it has a run-time check that can fail the run"
    try:
        return _rewrite(line), ""
    except _NotInLanes as why:
        return "", str(why)


def _copies(slots: Sequence[Slot], into_member: bool) -> list[str]:
    """C lines copying ``slots`` between a lane group (``m``, lane ``l_``) and its member ``mm``."""
    lines = []
    for slot in slots:
        arr = slot.array.removeprefix("m->")
        a, b = (f"mm->{arr}[j_]", f"m->{arr}[j_][l_]")
        dst, src = (a, b) if into_member else (b, a)
        lines.append(f"for (int j_ = {slot.offset}; j_ < {slot.offset + slot.size}; j_++) {dst} = {src};")
    return lines


@dataclass(frozen=True)
class _LaneBlock:
    """One block's statements rewritten for the lanes (the body of the loop over ``l_``)."""

    title: str
    guard: str | None
    pre: list[str]
    body: list[str]
    checks: bool  # sets f_[l_] (a run-time check that failed)
    vectorises: bool  # calls nothing gcc cannot vectorise


#: functions gcc vectorises inline (with -mavx/-mfma): a call to any other (libm's sin, exp, log, a helper)
#: leaves the whole loop it is in scalar
_VECTOR_CALLS = frozenset(
    {
        "fabs",
        "sqrt",
        "fma",
        "fmin",
        "fmax",
        "floor",
        "ceil",
        "trunc",
        "copysign",
        "isfinite",
        "isnan",
        "sb_npmax",
        "sb_npmin",
        "if",
        "for",
        "while",
        "switch",
        "sizeof",
        "return",
    }
)
_CALL = re.compile(r"\b([A-Za-z_]\w*)\s*\(")
#: blocks fused into one loop over the lanes at most (bounded loops keep gcc's time per loop bounded)
FUSE_MAX = 8


def _vectorises(body: Sequence[str]) -> bool:
    return all(name in _VECTOR_CALLS for line in body for name in _CALL.findall(line))


def _fused(items: Sequence[_LaneBlock | str]) -> list[str]:
    """The C of a lane section: consecutive unguarded blocks that vectorise alike in one loop over the lanes.

    One loop for a run of blocks instead of one per block: a lane's values stay in registers from block
    to block, and gcc compiles a few long loops faster than many short ones. Lanes are independent, so
    running block after block within one lane computes what block after block over all lanes does. A
    block with run-time checks ends its loop: the flags are read before the next block runs. Blocks that
    call what gcc cannot vectorise are fused apart from those that vectorise (one scalar call leaves its
    whole loop scalar).
    """
    out: list[str] = []
    group: list[_LaneBlock] = []

    def flush() -> None:
        if not group:
            return
        checks = any(b.checks for b in group)
        inner = "".join(
            f"            {{ /* {b.title} */\n"
            + "".join(f"                {ln}\n" for ln in b.pre + b.body)
            + "            }\n"
            for b in group
        )
        text = f"        for (int l_ = 0; l_ < SB_LANES; l_++) {{\n{inner}        }}\n"
        if checks:  # a failed check: the tick again member by member, for the message (c/run.c)
            text = (
                f"        int64_t f_[SB_LANES] = {{0}};\n{text}"
                "        for (int l_ = 0; l_ < m->nl; l_++) if (f_[l_]) return 1;\n"
            )
        title = group[0].title if len(group) == 1 else f"{len(group)} blocks: {group[0].title} .. {group[-1].title}"
        opener = f"if ({group[0].guard}) {{" if group[0].guard else "{"
        out.append(f"    {opener} /* {title} */\n{text}    }}\n")
        group.clear()

    for item in items:
        if isinstance(item, str):
            flush()
            out.append(item)
            continue
        if group and (item.guard or group[0].guard or item.vectorises != group[0].vectorises or len(group) >= FUSE_MAX):
            flush()
        group.append(item)
        if item.checks or item.guard:
            flush()
    flush()
    return out


class LaneSections:
    """The lane-group versions of the blocks' output and update sections.

    Filled block by block as the model is built (:meth:`add`). A block whose
    statements all rewrite (:func:`lane_statement`) runs as a loop over the
    lanes; any other block runs its member code on each member's own struct
    (``m->mem[l_]``), with its signals and states copied in from the lanes and
    back: the members' parameters and run constants are there already, and a
    failing check leaves its message in that member's ``msg``. Continuous
    states keep the whole model member by member (:attr:`blocker`).
    """

    def __init__(self) -> None:
        #: per section, in schedule order: a block in lanes (:class:`_LaneBlock`) or a member-by-member text
        self._items: dict[str, list[_LaneBlock | str]] = {"output": [], "update": []}
        #: the member-code functions of the blocks that run member by member within the lanes
        self.wrappers: list[str] = []
        #: (block, why) of each block that runs member by member within the lanes
        self.per_member: list[tuple[str, str]] = []
        #: why the model runs member by member ('' when it runs in lanes)
        self.blocker = ""

    def block_out(self, who: str, reason: str) -> None:
        """Keep the model on the member-by-member loop because of block ``who`` (the first reason stays)."""
        if not self.blocker:
            self.blocker = f"block {who}: {reason}"

    def add(
        self,
        section: str,
        who: str,
        title: str,
        guard: str | None,
        pre: list[str],
        lines: list[str],
        slots: Sequence[Slot] = (),
    ) -> None:
        """Add one block's ``section`` ("output" or "update"): its ``lines`` under ``guard``, after ``pre``.

        ``pre`` (the held tick of a source) goes first in the block's scope;
        ``guard`` (a period, ``!m->sh[c]``) is the same for every lane and
        stays outside the loop over them.
        ``slots``: every signal and state slot the block's code may read or
        write (its inputs, outputs and state), copied to and from the member
        when the block runs member by member.
        """
        if self.blocker or not lines:
            return
        body = []
        why = ""
        checks = 0
        for line in lines:
            check = lane_check(line) if section == "output" else None
            if check is not None and any(_LITERAL_INDEX.search(ln) for ln in lines):
                # a lane goes on past its failed check: only where no index could then leave an array
                check = ("", "it has a run-time check and computed indices")
            code, why = check if check is not None else lane_statement(line)
            if why:
                break
            checks += check is not None
            body.append(code)
        opener = f"if ({guard}) {{" if guard else "{"
        target = self._items[section]
        if not why:
            target.append(_LaneBlock(title, guard, pre, body, checks > 0, _vectorises(body)))
            return
        # member by member: its own code on each member's struct (none of the idle lanes past m->nl)
        fails = section == "output"
        name = f"sb_member_{section}_{len(self.wrappers)}"
        member_code = "".join(f"    {ln}\n" for ln in pre + lines)
        rtype, ret = ("int", "    return 0;\n") if fails else ("void", "")
        self.wrappers.append(
            f"/* {title}: member by member within the lanes ({why}) */\n"
            f"static {rtype} {name}(sb_model *m, int64_t k) {{\n    (void)k;\n    m->tick = k;\n{member_code}{ret}}}\n"
        )
        call = f"if ({name}(mm, k)) return 1;" if fails else f"{name}(mm, k);"
        inner = "".join(
            f"            {ln}\n"
            for ln in ["sb_model *const mm = m->mem[l_];", *_copies(slots, True), call, *_copies(slots, False)]
        )
        text = f"        for (int l_ = 0; l_ < m->nl; l_++) {{\n{inner}        }}\n"
        target.append(f"    {opener} /* {title} (member by member) */\n{text}    }}\n")
        self.per_member.append((who, why))

    @property
    def output(self) -> list[str]:
        """The C of the lane output section, block by block or fused (:func:`_fused`)."""
        return _fused(self._items["output"])

    @property
    def update(self) -> list[str]:
        """The C of the lane update section."""
        return _fused(self._items["update"])

    def struct_c(self) -> str:
        """The C of the lane group struct ``sb_lanes`` (after ``model.h``'s sizes)."""
        return f"""
/* -- lanes inner (shad_blocks.cgen.lanes): SB_LANES members of a batch as a struct of arrays -- */
#define SB_LANE_MODEL 1
#define SB_LANES {LANES}
typedef struct {{ /* the rows first: 64-byte aligned from an aligned allocation */
    double S[SB_NS > 0 ? SB_NS : 1][SB_LANES];
    double X[SB_NX > 0 ? SB_NX : 1][SB_LANES];
    double P[SB_NP > 0 ? SB_NP : 1][SB_LANES];
    double K[SB_NK > 0 ? SB_NK : 1][SB_LANES];
    uint64_t U[SB_NU > 0 ? SB_NU : 1][SB_LANES];
    sb_model *mem[SB_LANES]; /* the members (the idle lanes past nl repeat the last one) */
    int64_t tick;
    int64_t nl;              /* members in the group */
    int32_t started;
    uint8_t sh[SB_NSH > 0 ? SB_NSH : 1];
}} sb_lanes;
"""
