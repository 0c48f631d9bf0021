"""Linearise a diagram about an operating point into a python-control model.

The diagram's one-tick map ``x[k+1] = F(x[k], u[k])``, ``y[k] = G(x[k], u[k])``
(every block's state stacked into ``x``; ``u`` the diagram's exported inputs;
``y`` any signals) is differentiated by central differences, giving a
discrete ``control.StateSpace`` with ``dt`` the diagram step. Continuous
blocks are already discretised, so the result is exact for linear diagrams
(to the finite-difference rounding) and the tangent model otherwise.

Non-smooth blocks (quantisers, saturation at its limit, dead zones at their
edges) have no useful derivative there: linearise a variant without them
(e.g. an exact encoder) or away from the kinks.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from . import interpreter
from .compile import CompiledDiagram
from .context import Context
from .diagram import Diagram
from .errors import DiagramError, WiringError, suggest
from .inputs import input_provider

if TYPE_CHECKING:
    import control

_ELEM = re.compile(r"^(?P<name>.+?)(\[(?P<idx>[0-9, ]+)\])?$")


def _parse(spec: str) -> tuple[str, tuple[int, ...] | None]:
    m = _ELEM.match(spec.strip())
    if m is None:
        raise WiringError(f"linearize: cannot read signal name {spec!r}")
    idx = m.group("idx")
    return m.group("name"), (tuple(int(i) for i in idx.split(",")) if idx else None)


def _one_tick(
    cd: CompiledDiagram, ctx: Context, u: Mapping[str, np.ndarray]
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Outputs at ``ctx.tick`` and the next states, for inputs ``u``, without touching ``ctx``."""
    c = ctx.snapshot()
    providers = {
        name: input_provider(name, np.asarray(v), cd.signals[cd.ext_sig[name]].shape, 0, cd.dt) for name, v in u.items()
    }
    k = c.tick
    filled = interpreter.fill_tables(cd.plan, c, k, k + 1, providers)
    interpreter.checked_tick(cd.plan, c, k, k + 1, filled, [], [], 1, 0)
    return c.signals, c.states


def linearize(
    diagram: Diagram,
    inputs: Sequence[str],
    outputs: Sequence[str],
    *,
    u0: Mapping[str, Any] | None = None,
    ticks: int = 0,
    params: Mapping[str, Any] | None = None,
    eps: float = 1e-6,
) -> control.StateSpace:
    """Discrete linear model of ``diagram`` from ``inputs`` to ``outputs``.

    Parameters
    ----------
    diagram : Diagram
        The diagram; its exported inputs are the candidate inputs.
    inputs : sequence of str
        Exported inputs, whole (``"f_human"``) or one element (``"f_human[0]"``).
    outputs : sequence of str
        Signals (``"block.port"``, ``"sub/block.port"``, a single-output
        block name or an exported-output alias), whole or one element.
    u0 : mapping, optional
        Constant input values at the operating point (default zeros).
    ticks : int
        Run this many ticks with ``u0`` first (default 0: linearise at the
        initial state).
    params : mapping, optional
        Parameter overrides, as for ``simulate``.
    eps : float
        Relative finite-difference step.

    Returns
    -------
    control.StateSpace
        Discrete (``dt`` = the diagram step), inputs and outputs named after
        the elements (``"robot.x_handle[0]"`` becomes ``"robot_x_handle[0]"``:
        python-control allows neither ``.`` nor ``/`` in names).
    """
    import control  # slow to import: only when linearising

    cd = diagram.compile()
    if any(e.period > 1 for e in cd.entries):
        slow = [e.path for e in cd.entries if e.period > 1]
        raise DiagramError(f"linearize: multi-rate blocks are not supported (periodic system): {slow}")
    ctx = cd.create_context(params)
    if ctx.batched:
        raise DiagramError("linearize: the diagram has batched parameters; linearise one member at a time")
    u_base = {name: np.zeros(cd.signals[j].shape) for name, j in cd.ext_sig.items()}
    for name, value in (u0 or {}).items():
        if name not in u_base:
            raise WiringError(f"linearize: u0 names no exported input {name!r}." + suggest(name, u_base))
        u_base[name] = np.broadcast_to(np.asarray(value, dtype=float), u_base[name].shape).copy()
    if ticks:
        cd.advance(
            ctx,
            int(ticks),
            providers={n: input_provider(n, v, v.shape, 0, cd.dt) for n, v in u_base.items()},
            final_outputs=False,
        )

    in_elems: list[tuple[str, tuple[int, ...]]] = []
    for spec in inputs:
        name, idx = _parse(spec)
        if name not in cd.ext_sig:
            raise WiringError(f"linearize: no exported input {name!r}." + suggest(name, cd.ext_sig))
        shape = cd.signals[cd.ext_sig[name]].shape
        in_elems += [(name, idx)] if idx is not None else [(name, ix) for ix in np.ndindex(*shape)]
    by_name = {s.name: j for j, s in enumerate(cd.signals)}
    out_elems: list[tuple[int, tuple[int, ...], str]] = []
    for spec in outputs:
        name, idx = _parse(spec)
        full = cd.aliases.get(name, cd.single_output.get(name, name))
        if full not in by_name:
            raise WiringError(f"linearize: no signal {name!r}." + suggest(name, list(by_name) + list(cd.single_output)))
        j = by_name[full]
        shape = cd.signals[j].shape
        for ix in [idx] if idx is not None else list(np.ndindex(*shape)):
            out_elems.append((j, ix, f"{name}[{','.join(map(str, ix))}]" if ix else name))

    sizes = [s.shape[1] for s in ctx.states]
    x0 = np.concatenate([s[0] for s in ctx.states]) if sizes else np.zeros(0)
    offsets = np.cumsum([0, *sizes])

    def evaluate(x: np.ndarray, u: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        probe = ctx.snapshot()
        probe.states = [x[None, offsets[i] : offsets[i + 1]].copy() for i in range(len(sizes))]
        sig, nxt = _one_tick(cd, probe, u)
        y = np.array(
            [np.asarray(sig[j])[0][ix] if ix else np.asarray(sig[j])[0] for j, ix, _ in out_elems], dtype=float
        )
        xn = np.concatenate([s[0] for s in nxt]) if sizes else np.zeros(0)
        return xn, y

    n, m, p = len(x0), len(in_elems), len(out_elems)
    A, Bm, C, D = np.zeros((n, n)), np.zeros((n, m)), np.zeros((p, n)), np.zeros((p, m))
    for i in range(n):
        h = eps * max(1.0, abs(x0[i]))
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        (fp, gp), (fm, gm) = evaluate(xp, u_base), evaluate(xm, u_base)
        A[:, i], C[:, i] = (fp - fm) / (2 * h), (gp - gm) / (2 * h)
    for i, (name, ix) in enumerate(in_elems):
        h = eps * max(1.0, abs(float(u_base[name][ix])))
        up = {k: v.copy() for k, v in u_base.items()}
        um = {k: v.copy() for k, v in u_base.items()}
        up[name][ix] += h
        um[name][ix] -= h
        (fp, gp), (fm, gm) = evaluate(x0, up), evaluate(x0, um)
        Bm[:, i], D[:, i] = (fp - fm) / (2 * h), (gp - gm) / (2 * h)
    in_names = [f"{nm}[{','.join(map(str, ix))}]" if ix else nm for nm, ix in in_elems]

    # python-control signal names may not contain '.' or '/': spell them with '_' and '__'
    def clean(label: str) -> str:
        return label.replace("/", "__").replace(".", "_")

    return control.ss(
        A, Bm, C, D, cd.dt, inputs=[clean(s) for s in in_names], outputs=[clean(lbl) for *_, lbl in out_elems]
    )
