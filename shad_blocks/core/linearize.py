"""Linearise a diagram about an operating point into a python-control model.

``model="discrete"``: the diagram's one-tick map ``x[k+1] = F(x[k], u[k])``,
``y[k] = G(x[k], u[k])`` (every block's discrete states, then its continuous
ones, stacked into ``x``; ``u`` the diagram's exported inputs; ``y`` any
signals) is differentiated by central differences, giving a discrete
``control.StateSpace`` with ``dt`` the diagram step. Zoh-discretised blocks
are exact; continuous states are advanced by the run's fixed-step
``solver`` (``"ode4"``) with the inputs held over the step, exactly what
``simulate`` computes.

``model="continuous"`` (the default for a diagram whose only states are
continuous): ``dx/dt = f(x, u)``, ``y = g(x, u)`` from the blocks'
``derivative`` and the major-step outputs, differentiated the same way,
gives a continuous-time model (``dt = 0``). A diagram with discrete states
too has no continuous-time model: it is refused there.

Either result is exact for linear diagrams (to the finite-difference
rounding) and the tangent model otherwise.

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
from .errors import DiagramError, ParameterError, WiringError, suggest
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


def _providers(cd: CompiledDiagram, u: Mapping[str, np.ndarray]) -> dict[str, Any]:
    return {
        name: input_provider(name, np.asarray(v), cd.signals[cd.ext_sig[name]].shape, 0, cd.dt) for name, v in u.items()
    }


def _one_step(
    cd: CompiledDiagram, ctx: Context, u: Mapping[str, np.ndarray]
) -> tuple[list[np.ndarray], tuple[list[np.ndarray], list[np.ndarray]]]:
    """Outputs at ``ctx.tick`` and the next discrete and continuous states (the run's solver), on ``ctx``."""
    interpreter.advance(cd.plan, ctx, 1, providers=_providers(cd, u), final_outputs=False)
    return ctx.signals, (ctx.states, ctx.cstates)


def _derivatives_at(
    cd: CompiledDiagram, ctx: Context, u: Mapping[str, np.ndarray]
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Outputs at ``ctx.tick`` (the major step) and the continuous states' derivatives there, on ``ctx``."""
    from .continuous import _derivatives, _outputs  # the solver's own evaluation of a major step

    plan, k = cd.plan, ctx.tick
    filled = interpreter.fill_tables(plan, ctx, k, k + 1, _providers(cd, u))
    for _, j in plan.tables:
        ctx.signals[j] = filled[j][0]
    ctx.hoisted = ()
    _outputs(plan, ctx, plan.entries, k, k * plan.dt, ctx.cstates)
    return ctx.signals, _derivatives(plan, ctx, k * plan.dt, ctx.cstates)


def _model_kind(cd: CompiledDiagram, model: str, solver: str) -> str:
    """``"continuous"`` or ``"discrete"`` for ``model``, refusing what the diagram cannot give."""
    from .continuous import SOLVERS

    if solver not in SOLVERS:
        raise ParameterError(f"linearize: solver must be a fixed-step solver {sorted(SOLVERS)}, got {solver!r}")
    discrete = [e for e in cd.entries if e.stateful]
    if model == "auto":
        return "continuous" if cd.plan.has_continuous and not discrete else "discrete"
    if model == "continuous":
        if not cd.plan.has_continuous:
            raise DiagramError("linearize(model='continuous'): the diagram has no continuous states")
        if discrete:
            e = discrete[0]
            raise DiagramError(
                f"linearize(model='continuous'): block {e.path!r} ({type(e.block).__name__}) has discrete states: "
                "a hybrid diagram has no continuous-time model; use model='discrete'"
            )
        return model
    if model == "discrete":
        return model
    raise ParameterError(f"linearize: model must be 'auto', 'continuous' or 'discrete', got {model!r}")


def linearize(
    diagram: Diagram,
    inputs: Sequence[str],
    outputs: Sequence[str],
    *,
    u0: Mapping[str, Any] | None = None,
    ticks: int = 0,
    params: Mapping[str, Any] | None = None,
    eps: float = 1e-6,
    model: str = "auto",
    solver: str = "ode4",
) -> control.StateSpace:
    """Linear model of ``diagram`` from ``inputs`` to ``outputs`` (module docstring).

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
    model : {"auto", "continuous", "discrete"}
        ``"continuous"``: a continuous-time model of a diagram whose states are all continuous;
        ``"discrete"``: the one-tick map; ``"auto"``: continuous when the diagram has continuous
        states and no discrete ones, else discrete.
    solver : {"ode4", "ode2", "ode1"}
        Fixed-step solver of the continuous states in the discrete model and in the ``ticks`` run first.

    Returns
    -------
    control.StateSpace
        Continuous (``dt = 0``) or discrete (``dt`` = the diagram step), named after the diagram, its
        inputs and outputs after the ports' elements (``"robot.x_handle[0]"`` becomes
        ``"robot_x_handle[0]"``: python-control allows neither ``.`` nor ``/`` in names).
    """
    import control  # slow to import: only when linearising

    cd = diagram.compile()
    if any(e.period > 1 for e in cd.entries):
        slow = [e.path for e in cd.entries if e.period > 1]
        raise DiagramError(f"linearize: multi-rate blocks are not supported (periodic system): {slow}")
    kind = _model_kind(cd, model, solver)
    ctx = cd.create_context(params)
    if ctx.batched:
        raise DiagramError("linearize: the diagram has batched parameters; linearise one member at a time")
    ctx.solver = solver
    if cd.plan.has_continuous:
        ctx.checked = True  # no stability warning from the probes: the model's eigenvalues say it all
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

    # the state vector: discrete states (not in a continuous-time model), then continuous ones
    slots = [("d", i, s.shape[1]) for i, s in enumerate(ctx.states) if kind == "discrete"]
    slots += [("c", i, s.shape[1]) for i, s in enumerate(ctx.cstates) if cd.plan.has_continuous]
    offsets = np.cumsum([0, *[size for *_, size in slots]])
    x0 = (
        np.concatenate([(ctx.states if k == "d" else ctx.cstates)[i][0] for k, i, _ in slots]) if slots else np.zeros(0)
    )

    def evaluate(x: np.ndarray, u: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        probe = ctx.snapshot()
        for n, (k, i, _) in enumerate(slots):
            (probe.states if k == "d" else probe.cstates)[i] = x[None, offsets[n] : offsets[n + 1]].copy()
        if kind == "continuous":
            sig, nxt_c = _derivatives_at(cd, probe, u)
            nxt = [nxt_c[i] for _, i, _ in slots]
        elif cd.plan.has_continuous:
            sig, (nd, nc) = _one_step(cd, probe, u)
            nxt = [(nd if k == "d" else nc)[i] for k, i, _ in slots]
        else:
            sig, nd = _one_tick(cd, probe, u)
            nxt = [nd[i] for _, i, _ in slots]
        y = np.array(
            [np.asarray(sig[j])[0][ix] if ix else np.asarray(sig[j])[0] for j, ix, _ in out_elems], dtype=float
        )
        xn = np.concatenate([np.broadcast_to(v, (1, v.shape[1]))[0] for v in nxt]) if slots else np.zeros(0)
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
        A,
        Bm,
        C,
        D,
        0 if kind == "continuous" else cd.dt,
        inputs=[clean(s) for s in in_names],
        outputs=[clean(lbl) for *_, lbl in out_elems],
        name=clean(diagram.name),  # else python-control numbers it: "sys[16]"
    )
