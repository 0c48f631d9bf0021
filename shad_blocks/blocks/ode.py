"""A block around a user's ordinary differential equation: the continuous sibling of ``Function``."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..core.block import ALL_INPUTS, Block, ParamView
from ..core.errors import ParameterError


class ODE(Block):
    """``dx/dt = derivative(t, x, *inputs, **params)``, outputs ``output(t, x, *inputs, **params)``.

    The state ``x`` (shape ``(B, n)``, ``n = size of x0``) is continuous:
    the run's solver integrates it across each base step
    (``simulate(solver="ode4")``; see :mod:`shad_blocks.core.continuous`).
    ``derivative`` returns ``(B, n)`` (or ``(1, n)``); ``output`` returns
    one array for a single output or a tuple, each ``(B or 1, *port shape)``.
    Without ``output`` the block has one output ``x``, the state itself.
    Both must be pure functions, batch-aware over the leading axis, and
    module-level functions if the diagram is to be pickled.

    Parameters
    ----------
    derivative : callable
        ``f(t, x, *inputs, **params) -> dx/dt``.
    x0 : array_like
        Initial state (its size is the number of states; batchable with ``sb.Batch``).
    inputs : mapping of name -> shape, optional
        Input ports.
    outputs : mapping of name -> shape, optional
        Output ports (default ``{"x": (n,)}`` with ``output`` the state).
    output : callable, optional
        ``g(t, x, *inputs, **params)``; required when ``outputs`` is given.
    feedthrough : bool
        Whether ``output`` reads the current inputs (default False: outputs from the state only,
        which lets the block close loops without an algebraic loop).
    params : mapping of name -> value, optional
        Numeric parameters passed to both functions as keyword arguments (batchable, tunable).

    Ports
    -----
    (as declared by ``inputs`` and ``outputs``)

    Examples
    --------
    >>> import numpy as np, shad_blocks as sb
    >>> def decay(t, x, a):
    ...     return -a * x
    >>> d = sb.Diagram("decay", dt=0.01)
    >>> _ = d.add("ode", sb.ODE(decay, x0=[1.0], params={"a": 2.0}))
    >>> res = d.simulate(1.0, solver="ode4")
    >>> bool(abs(res["ode"][-1, 0] - np.exp(-2.0)) < 1e-9)
    True
    """

    c_support = False

    def __init__(
        self,
        derivative: Callable[..., Any],
        x0: Any,
        inputs: Mapping[str, int | Sequence[int]] | None = None,
        outputs: Mapping[str, int | Sequence[int]] | None = None,
        output: Callable[..., Any] | None = None,
        feedthrough: bool = False,
        params: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if not callable(derivative):
            raise TypeError(f"ODE: derivative must be callable, got {type(derivative).__name__}")
        if outputs is not None and output is None:
            raise ValueError("ODE: outputs are declared but no output function is given")
        if output is not None and not callable(output):
            raise TypeError(f"ODE: output must be callable, got {type(output).__name__}")
        first = x0.values[0] if hasattr(x0, "values") else x0
        n = int(np.size(first))
        if n == 0:
            raise ParameterError("ODE: x0 must have at least one element (the number of states)")
        self.derivative_fn = derivative
        self.output_fn = output
        self.n = n
        for name, shape in (inputs or {}).items():
            self.declare_input(name, shape)
        ft = ALL_INPUTS if feedthrough else ()
        outs = dict(outputs) if outputs is not None else {"x": (n,)}
        for name, shape in outs.items():
            self.declare_output(name, shape, feedthrough=ft)
        self.declare_parameter("x0", x0, tunable=False, doc="initial state")
        for name, value in (params or {}).items():
            if name == "x0":
                raise ParameterError("ODE: 'x0' is the initial state; name the parameter otherwise")
            self.declare_parameter(name, value)
        self.declare_continuous_state(n)
        self._single = len(outs) == 1

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        x0 = p.x0.reshape(p.x0.shape[0], -1)
        if x0.shape[1] != self.n:
            raise ParameterError(f"x0 must have {self.n} elements (the number of states), got {x0.shape[1]}")
        return {"x0": x0, "p": {name: getattr(p, name) for name in self.params if name != "x0"}}

    def initial_continuous_state(self, c: Any, n_batch: int) -> np.ndarray:
        return np.array(c["x0"])

    def derivative(self, t: float, x: np.ndarray, u: tuple[np.ndarray, ...], c: Any) -> np.ndarray:
        return np.asarray(self.derivative_fn(t, x, *u, **c["p"]), dtype=float)

    def output(self, t: float, x: np.ndarray, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        if self.output_fn is None:
            return (x,)
        out = self.output_fn(t, x, *u, **c["p"])
        if self._single:
            return (np.asarray(out, dtype=float),)
        return tuple(out)
