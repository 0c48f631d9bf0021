"""The leaf block: declared ports, parameters and state; pure update functions.

A block object holds only its *declaration* (ports, parameter defaults, state
size, sample period). Everything that changes while a diagram runs (state,
held outputs, the tick count) lives in a :class:`~shad_blocks.core.context.Context`,
so one block can serve many runs, a run can be snapshotted by copying its
context, and a batch of runs is one array with a leading batch axis.

Block authors implement

* ``setup(p, n_batch, dt) -> c``: turn parameters into the constants the hot
  loop needs (discretised matrices, broadcast gains). Called once per run,
  never per step.
* ``output(t, x, u, c) -> tuple``: outputs from state ``x`` (shape
  ``(B, num_states)``) and inputs ``u`` (a tuple, each ``(B, *shape)``).
* ``update(t, x, u, c) -> x_next`` for blocks with state.
* ``source_output(ticks, dt, c) -> tuple`` instead of ``output`` for source
  blocks (no inputs, no state): evaluated vectorised over a chunk of ticks.
* optionally ``retune_state(x, old, new) -> x``: the state after a tunable
  parameter changed during a run (default: unchanged).
* for continuous states (:meth:`Block.declare_continuous_state`):
  ``derivative(t, x, u, c) -> dx/dt`` and ``initial_continuous_state(c, n_batch)``;
  ``x`` is then the block's discrete states followed by its continuous ones.
* for zero crossings (:meth:`Block.declare_zero_crossings`):
  ``zero_crossings(t, x, u, c) -> (B, n_z)`` and optionally
  ``on_zero_crossing(t, x, u, c, which) -> new continuous states``; a
  variable-step run (``solver="dopri5"``) locates the sign changes inside a
  base step and applies the resets (:mod:`shad_blocks.core.events`).
* optionally, for a continuous block that must see every accepted solver step
  (:meth:`Block.declare_step_callback`, e.g. a Model Exchange FMU's
  ``completedIntegratorStep`` and event handling):
  ``step_completed(t, x, u, c) -> new continuous states or None``.

A parameter is *tunable* unless declared ``tunable=False``: tunable ones may
change between ticks of a running context (``Plan.set_parameter``, a
stepper's ``set_param``, an FMU's setter), structural ones (shapes, the
initial state, a noise seed) only between runs.

The port records are :mod:`shad_blocks.core.ports`, the parameter records, the batch marker and
validation :mod:`shad_blocks.core.parameters`; their names are importable from here too.

``B`` is the batch size N, or 1 where nothing in the block is batched;
numpy broadcasting between 1 and N is relied upon everywhere.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any, ClassVar

import numpy as np

from . import block_registry
from .errors import ParameterError, suggest
from .param_values import frozen
from .parameters import (
    PARAM_KINDS,
    Batch,
    Param,
    ParamView,
    non_negative,
    positive,
    validate_param_value,
)
from .ports import ALL_INPUTS, InputPort, OutputPort, Shape, as_shape, shape_str

# the port and parameter records live in their own modules; every name stays importable from here
__all__ = [
    "ALL_INPUTS",
    "PARAM_KINDS",
    "Batch",
    "Block",
    "InputPort",
    "OutputPort",
    "Param",
    "ParamView",
    "Shape",
    "as_shape",
    "is_integer_multiple",
    "non_negative",
    "positive",
    "shape_str",
    "validate_param_value",
]


class Block:
    """Base class of every leaf block.

    Subclasses declare their interface in ``__init__`` with
    :meth:`declare_input`, :meth:`declare_output`, :meth:`declare_parameter`,
    :meth:`declare_state` and optionally :attr:`sample_period`, then implement
    the pure functions described in the module docstring.
    """

    #: Whether the block provides a C implementation for code generation.
    c_support: bool = False
    #: The type name a diagram file uses (default: the class name; library classes only, see
    #: :mod:`shad_blocks.core.block_registry`). Set it only to resolve a clash of two class names.
    block_type_name: ClassVar[str | None] = None
    #: Constructor arguments that name files (an FMU's path): a diagram file stores them relative to itself.
    file_arguments: ClassVar[tuple[str, ...]] = ()
    #: Why the block runs only in the Python interpreter (None: a C emitter may exist); said by
    #: ``simulate(mode="auto")`` when it chooses Python and by ``mode="compiled"`` when it refuses.
    interpreted_only: ClassVar[str | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        # every block class records its constructor call (what a diagram file stores) and registers
        # its type name, so a new block needs nothing to be saved and listed
        super().__init_subclass__(**kwargs)
        if "__init__" in cls.__dict__:
            cls.__init__ = _recording_init(cls.__dict__["__init__"])  # type: ignore[method-assign]
        block_registry.register_block_class(cls)

    def __init__(self) -> None:
        self._inputs: dict[str, InputPort] = {}
        self._outputs: dict[str, OutputPort] = {}
        self._params: dict[str, Param] = {}
        self._num_states = 0
        self._num_cstates = 0
        self._zc_direction = np.zeros(0, dtype=int)
        self._zc_resets = False
        #: Sample period in seconds; ``None`` runs at the diagram's base step.
        self.sample_period: float | None = None

    # -- declarations ---------------------------------------------------
    def declare_input(self, name: str, shape: int | Sequence[int] = (), unit: str = "", description: str = "") -> None:
        """Declare an input port of the given shape (``()`` is a scalar)."""
        self._check_name(name, "input port")
        if name in self._inputs:
            raise ValueError(f"{type(self).__name__}: input port {name!r} declared twice")
        self._inputs[name] = InputPort(name, as_shape(shape), unit, description)

    def declare_output(
        self,
        name: str,
        shape: int | Sequence[int] = (),
        unit: str = "",
        description: str = "",
        feedthrough: Iterable[str] | str = ALL_INPUTS,
    ) -> None:
        """Declare an output port.

        ``feedthrough`` lists the inputs whose *current* value the output
        depends on. The default, every input, is the safe assumption; blocks
        whose output depends only on state (integrators, delays, strictly
        proper systems) declare ``feedthrough=()`` so they can break loops.
        """
        self._check_name(name, "output port")
        if name in self._outputs:
            raise ValueError(f"{type(self).__name__}: output port {name!r} declared twice")
        if feedthrough == ALL_INPUTS:
            ft: tuple[str, ...] = (ALL_INPUTS,)
        else:
            ft = tuple(feedthrough)
        self._outputs[name] = OutputPort(name, as_shape(shape), unit, description, ft)

    def declare_parameter(
        self,
        name: str,
        value: Any,
        check: Callable[[np.ndarray], str | None] | None = None,
        numeric: bool = True,
        doc: str = "",
        tunable: bool = True,
        unit: str = "",
        kind: str = "float",
    ) -> None:
        """Declare a parameter with its default value and an optional check.

        Numeric values are checked for NaN/inf and by ``check`` at once, so a
        bad value fails where it is written, not deep inside a run. ``unit``
        (``"kg"``, ``"N s/m"``; ``"m,rad"`` per element of a mixed vector) and
        ``kind`` (``"float"``, ``"int"``, ``"uint"`` or ``"bool"``: whole
        numbers, non-negative ones such as seeds, 0/1 flags) are what an
        exported FMU declares; a value that does not fit its kind is refused.
        """
        self._check_name(name, "parameter")
        if kind not in PARAM_KINDS:
            raise ValueError(
                f"{type(self).__name__}: parameter {name!r} kind must be one of {PARAM_KINDS}, got {kind!r}"
            )
        self._params[name] = Param(
            name, value, check, numeric, doc, tunable, unit=unit, kind=kind, owner=type(self).__name__
        )
        self._validate_param(self._params[name], value, where=type(self).__name__)

    def declare_state(self, size: int) -> None:
        """Declare the number of discrete states (flat, per batch member)."""
        if size < 0:
            raise ValueError("state size must be >= 0")
        self._num_states = int(size)

    def declare_continuous_state(self, size: int) -> None:
        """Declare the number of continuous states (flat, per batch member), integrated by the run's solver.

        The block then implements ``derivative(t, x, u, c) -> dx/dt`` (shape ``(B, size)``) and
        ``initial_continuous_state(c, n_batch)``. Its ``output``, ``update`` and ``derivative``
        receive ``x`` as its discrete states followed by its continuous ones.
        """
        if size < 0:
            raise ValueError("continuous state size must be >= 0")
        self._num_cstates = int(size)

    def declare_zero_crossings(self, size: int, direction: int | Sequence[int] = 0, resets: bool = False) -> None:
        """Declare ``size`` zero-crossing functions, evaluated by :meth:`zero_crossings`.

        A variable-step run (``simulate(solver="dopri5")``) locates where one changes sign inside a
        base step (to 1e-12 s), ends the solver's step there (so it never steps over a switch) and,
        with ``resets``, calls :meth:`on_zero_crossing` for new continuous states. Fixed-step runs
        do not locate them (a block with resets gets a warning there).

        Parameters
        ----------
        size : int
            Number of functions per batch member.
        direction : int or sequence of int
            Per function (or for all): ``+1`` only rising crossings (- to +) count, ``-1`` only
            falling ones, ``0`` both.
        resets : bool
            Whether :meth:`on_zero_crossing` returns new continuous states.
        """
        if size < 0:
            raise ValueError("zero-crossing count must be >= 0")
        dirs = np.broadcast_to(np.asarray(direction, dtype=int), (int(size),)).copy()
        if not np.isin(dirs, (-1, 0, 1)).all():
            raise ValueError(f"zero-crossing direction must be -1, 0 or +1, got {direction!r}")
        self._zc_direction = dirs
        self._zc_resets = bool(resets)

    def declare_step_callback(self) -> None:
        """Have the solver call :meth:`step_completed` after each of its accepted steps.

        For a continuous block that keeps its own model of time (a Model Exchange FMU): fixed-step
        solvers call it at the end of every base step, ``dopri5`` after every accepted internal step
        (after a located zero crossing, at the crossing). What it returns replaces the block's
        continuous states there.
        """
        self._step_callback = True

    # -- introspection ----------------------------------------------------
    @property
    def inputs(self) -> dict[str, InputPort]:
        """Declared input ports, in declaration order."""
        return dict(self._inputs)

    @property
    def outputs(self) -> dict[str, OutputPort]:
        """Declared output ports, in declaration order."""
        return dict(self._outputs)

    @property
    def params(self) -> dict[str, Param]:
        """Declared parameters."""
        return dict(self._params)

    @property
    def num_states(self) -> int:
        """Number of discrete states per batch member."""
        return self._num_states

    @property
    def num_cstates(self) -> int:
        """Number of continuous states per batch member."""
        return getattr(self, "_num_cstates", 0)  # blocks unpickled from before continuous states existed

    @property
    def num_zero_crossings(self) -> int:
        """Number of zero-crossing functions per batch member."""
        return len(getattr(self, "_zc_direction", ()))

    @property
    def zero_crossing_direction(self) -> np.ndarray:
        """Direction of each zero-crossing function (``+1`` rising, ``-1`` falling, ``0`` both)."""
        return np.array(getattr(self, "_zc_direction", np.zeros(0, dtype=int)))

    @property
    def zero_crossing_resets(self) -> bool:
        """Whether a located zero crossing resets the block's continuous states."""
        return bool(getattr(self, "_zc_resets", False))

    @property
    def has_step_callback(self) -> bool:
        """Whether the solver calls :meth:`step_completed` after each accepted step."""
        return bool(getattr(self, "_step_callback", False))

    @property
    def is_source(self) -> bool:
        """True when the block has no inputs, no state and a vectorised source_output."""
        return (
            not self._inputs
            and self._num_states == 0
            and self.num_cstates == 0
            and type(self).source_output is not Block.source_output
        )

    def feedthrough_inputs(self) -> set[str]:
        """Inputs that feed through to at least one output."""
        out: set[str] = set()
        for port in self._outputs.values():
            if ALL_INPUTS in port.feedthrough:
                return set(self._inputs)
            out.update(port.feedthrough)
        return out

    def get_param(self, name: str) -> Any:
        """Current default value of a parameter."""
        try:
            return self._params[name].value
        except KeyError:
            raise ParameterError(
                f"{type(self).__name__} has no parameter {name!r}." + suggest(name, self._params)
            ) from None

    def set_param(self, name: str, value: Any) -> None:
        """Change the default value of a parameter (validated)."""
        if name not in self._params:
            raise ParameterError(f"{type(self).__name__} has no parameter {name!r}." + suggest(name, self._params))
        self._validate_param(self._params[name], value, where=type(self).__name__)
        self._params[name].value = value

    # -- behaviour, overridden by subclasses --------------------------------
    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        """Precompute run constants from parameters (default: the view itself)."""
        return p

    def initial_state(self, c: Any, n_batch: int) -> np.ndarray:
        """Initial state, shape ``(B, num_states)`` (default zeros)."""
        return np.zeros((1, self._num_states))

    def output(self, t: float, x: Any, u: tuple[np.ndarray, ...], c: Any) -> tuple[np.ndarray, ...]:
        """Outputs at time t, as a tuple in port declaration order.

        ``x`` is the state, shape ``(B, num_states)``, or None for a block without state.
        """
        raise NotImplementedError(f"{type(self).__name__} does not implement output()")

    def update(self, t: float, x: np.ndarray, u: tuple[np.ndarray, ...], c: Any) -> np.ndarray:
        """Next state x[k+1] from x[k] and u[k]."""
        raise NotImplementedError(f"{type(self).__name__} does not implement update()")

    def initial_continuous_state(self, c: Any, n_batch: int) -> np.ndarray:
        """Initial continuous state, shape ``(B, num_cstates)`` (default zeros)."""
        return np.zeros((1, self.num_cstates))

    def derivative(self, t: float, x: np.ndarray, u: tuple[np.ndarray, ...], c: Any) -> np.ndarray:
        """``dx/dt`` of the continuous states, shape ``(B, num_cstates)``, at time ``t`` (any time in a step)."""
        raise NotImplementedError(f"{type(self).__name__} declares continuous states but no derivative()")

    def zero_crossings(self, t: float, x: Any, u: tuple[np.ndarray, ...], c: Any) -> np.ndarray:
        """Values of the zero-crossing functions, shape ``(B, num_zero_crossings)``, at time ``t``."""
        raise NotImplementedError(f"{type(self).__name__} declares zero crossings but no zero_crossings()")

    def on_zero_crossing(
        self, t: float, x: Any, u: tuple[np.ndarray, ...], c: Any, which: np.ndarray
    ) -> np.ndarray | None:
        """New continuous states (``(B, num_cstates)``) after the crossings ``which`` at time ``t``, or None.

        ``which`` is a bool array ``(N, num_zero_crossings)``: the functions of each batch member that
        crossed at ``t`` (only those members may change). Called only when the block declared
        ``resets=True``; the default keeps the state.
        """
        return None

    def step_completed(self, t: float, x: Any, u: tuple[np.ndarray, ...], c: Any) -> np.ndarray | None:
        """After an accepted solver step ending at ``t`` (:meth:`declare_step_callback`): new states or None.

        ``x`` and ``u`` are those at the step's end. Return None when nothing changed, else the
        block's continuous states ``(B, num_cstates)`` to continue from (the solver then
        re-evaluates the derivatives and zero crossings there). The default does nothing.
        """
        return None

    def at_rest(self, t: float, x: Any, u: tuple[np.ndarray, ...], c: Any, members: np.ndarray) -> np.ndarray | None:
        """The continuous states at rest (``(B, num_cstates)``) once this block's events accumulate, or None.

        Called by a variable-step run at the block's Zeno time (its zero crossings coming ever closer,
        :mod:`shad_blocks.core.events`) for the batch members ``members`` (a bool array ``(N,)``):
        those members take the returned states and keep them (derivative zero, zero crossings off).
        The default (None) declares no rest condition: the run stops there with its results.
        """
        return None

    def retune_state(self, x: np.ndarray, old: Any, new: Any) -> np.ndarray:
        """The state after a tunable parameter changed during a run, from the run constants before and after.

        Called once per change (``Plan.set_parameter``), never per tick. The default keeps the state;
        a block whose realisation depends on a parameter maps it so that its outputs continue (the
        admittance keeps its velocity when M changes).
        """
        return x

    def source_output(self, ticks: np.ndarray, dt: float, c: Any) -> tuple[np.ndarray, ...]:
        """Outputs of a source block over ``ticks``: each ``(len(ticks), B, *shape)``.

        ``ticks`` counts base steps; ``dt`` is the base step.
        """
        raise NotImplementedError

    # -- helpers -------------------------------------------------------------
    @staticmethod
    def _check_name(name: str, what: str) -> None:
        if not name or not name.replace("_", "a").isalnum() or name[0].isdigit():
            raise ValueError(f"invalid {what} name {name!r}: use letters, digits and '_'")

    def _validate_param(self, param: Param, value: Any, where: str) -> None:
        validate_param_value(param, value, where)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def _recording_init(init: Callable[..., None]) -> Callable[..., None]:
    """Wrap a block class's ``__init__`` so the outermost call is kept as ``(args, kwargs)``."""

    @functools.wraps(init)
    def __init__(self: Block, *args: Any, **kwargs: Any) -> None:
        outermost = "_init_call" not in self.__dict__
        if (
            outermost
        ):  # arrays as they were at the call (the block keeps copies: a later write to the caller's is not it)
            self.__dict__["_init_call"] = (
                tuple(_snapshot(a) for a in args),
                {k: _snapshot(v) for k, v in kwargs.items()},
            )
        init(self, *args, **kwargs)
        if outermost:  # the values the constructor set: a file stores only those changed since
            self.__dict__["_init_params"] = {n: p.value for n, p in self._params.items()}

    return __init__


def _snapshot(value: Any) -> Any:
    """A constructor argument as recorded for the diagram file: arrays (also in lists) frozen, the rest as given."""
    if isinstance(value, np.ndarray) or type(value) in (list, tuple):
        return frozen(value, "recorded constructor argument")
    return value


def is_integer_multiple(period: float, dt: float) -> int | None:
    """Return n when ``period == n * dt`` (relative tolerance 1e-9), else None."""
    n = round(period / dt)
    if n >= 1 and math.isclose(n * dt, period, rel_tol=1e-9, abs_tol=0.0):
        return int(n)
    return None
