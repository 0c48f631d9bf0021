"""Block parameters: their declaration, the batch marker, the view ``setup`` reads, and validation.

:meth:`~shad_blocks.core.block.Block.declare_parameter` records a :class:`Param`; a value
wrapped in :class:`Batch` runs N members at once; :meth:`~shad_blocks.core.block.Block.setup`
receives a :class:`ParamView` of the resolved values; :func:`validate_param_value` is the one
check every written value passes (at declaration, ``set_param``, ``simulate(params=...)``,
a sweep), with the reusable rules :func:`positive` and :func:`non_negative`. How the values are
stored (owned, read-only, counted) is :mod:`shad_blocks.core.param_values`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ParameterError
from .param_values import frozen, note_change


class Batch:
    """Mark a parameter value as a batch: its first axis runs over N members.

    ``sb.Gain(k=sb.Batch([1.0, 2.0, 3.0]))`` simulates three runs at once,
    one per gain. Without the wrapper ``[1, 2, 3]`` would be a vector gain.

    Parameters
    ----------
    values : array_like or sequence
        The per-member values; ``len(values)`` is the batch size N.
    """

    def __init__(self, values: Any) -> None:
        if isinstance(values, Batch):
            values = values.values
        if isinstance(values, np.ndarray) and values.dtype != object:
            arr = values
        else:
            items = list(values)
            try:
                arr = np.asarray(items, dtype=float)
            except (TypeError, ValueError):
                arr = np.empty(len(items), dtype=object)
                arr[:] = items
        if arr.ndim == 0 or len(arr) == 0:
            raise ParameterError("Batch(...) needs a non-empty sequence over the batch axis")
        # an owned read-only copy: a batch given as a default cannot change behind a cached run
        self._values: np.ndarray = frozen(arr, "a Batch's values")

    @property
    def values(self) -> np.ndarray:
        """The per-member values, first axis the batch axis (read-only)."""
        return self._values

    def __setstate__(self, state: dict[str, Any]) -> None:
        if "values" in state:  # pickled before the values were kept read-only
            state["_values"] = frozen(state.pop("values"), "a Batch's values")
        self.__dict__.update(state)

    def __len__(self) -> int:
        return len(self.values)

    def __repr__(self) -> str:
        return f"Batch(N={len(self)})"


@dataclass
class Param:
    """A declared block parameter and its validation rule.

    Attributes
    ----------
    name : str
        Parameter name, as in ``simulate(params={"block.name": ...})``.
    value : Any
        The value given to the constructor (may be a :class:`Batch`).
    check : callable, optional
        ``check(array) -> message or None``: the validation rule of a numeric value.
    numeric : bool
        Whether the value is numeric (validated, batched along the batch axis).
    doc : str
        One-line description.
    tunable : bool
        Whether it may change between runs without recompiling (a runtime value of the C code).
    extra : dict
        Block-specific details for code generators.
    unit : str
        Unit (``""``: none; a mixed vector lists its elements' units, ``"m,rad"``).
    kind : {"float", "int", "uint", "bool"}
        What the values are: an FMU exports ``int``/``uint`` (counts, seeds) as
        integer variables and ``bool`` (on/off flags) as Boolean ones.
    owner : str
        The type name of the block that declared it (named by the error of a write to its value).

    Notes
    -----
    ``value`` is stored as :func:`~shad_blocks.core.param_values.frozen` keeps it: an array or a
    list as a read-only owned copy, so it changes only by assignment, and every assignment
    advances :func:`~shad_blocks.core.param_values.change_count` (what lets a cached run be
    checked in constant time).
    """

    name: str
    value: Any
    check: Callable[[np.ndarray], str | None] | None = None
    numeric: bool = True
    doc: str = ""
    tunable: bool = True
    extra: dict[str, Any] = field(default_factory=dict)
    unit: str = ""
    kind: str = "float"
    owner: str = ""

    def __setattr__(self, attr: str, value: Any) -> None:
        if attr == "value":
            value = frozen(value, self._label(), self.name)
        object.__setattr__(self, attr, value)
        if attr == "value":
            note_change()

    def __post_init__(self) -> None:
        self.value = self.value  # named after its block now that ``owner`` is set

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.value = state["value"]  # frozen again (also a Param pickled before values were kept read-only)

    def _label(self) -> str:
        owner = getattr(self, "owner", "")
        return f"{owner}: parameter {self.name!r}" if owner else f"parameter {self.name!r}"


#: The values of ``declare_parameter(kind=...)``
PARAM_KINDS = ("float", "int", "uint", "bool")


class ParamView:
    """Read-only view of a block's parameters for :meth:`~shad_blocks.core.block.Block.setup`.

    Numeric parameters come back as float arrays with a leading batch axis of
    length B (N when the parameter is batched, else 1). Non-numeric ones come
    back as a list of length B.

    Parameters
    ----------
    values : dict
        ``{parameter name: resolved value}``.
    batched : set of str
        Names of the parameters given as a :class:`Batch`.
    path : str
        The block's path in the flattened diagram.
    base_dt : float
        The diagram's base step, s.
    """

    def __init__(self, values: dict[str, Any], batched: set[str], path: str = "", base_dt: float = 1.0) -> None:
        self._values = values
        self._batched = batched
        #: the block's path in the flattened diagram (seeds noise streams)
        self.path = path
        #: the diagram's base step (the block's own step is passed to setup)
        self.base_dt = base_dt

    def __getattr__(self, name: str) -> Any:
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(name) from None

    def is_batched(self, name: str) -> bool:
        """Whether parameter ``name`` was given as a :class:`Batch`."""
        return name in self._batched

    def scalar(self, name: str) -> Any:
        """The unbatched value of a parameter (error if it is batched)."""
        if name in self._batched:
            raise ParameterError(f"parameter {name!r} cannot be batched")
        return self._values[name][0]


def positive(v: np.ndarray) -> str | None:
    """Check rule: every element > 0."""
    return None if np.all(v > 0) else "must be > 0"


def non_negative(v: np.ndarray) -> str | None:
    """Check rule: every element >= 0."""
    return None if np.all(v >= 0) else "must be >= 0"


def validate_param_value(param: Param, value: Any, where: str) -> None:
    """Raise :class:`ParameterError` naming ``where.param`` if ``value`` is invalid."""
    if not param.numeric:
        return
    raw = value.values if isinstance(value, Batch) else value
    try:
        arr = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{where}: parameter {param.name!r} must be numeric, got {type(raw).__name__}") from None
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{where}: parameter {param.name!r} contains NaN or inf")
    if param.check is not None:
        problem = param.check(arr)
        if problem:
            raise ParameterError(f"{where}: parameter {param.name!r} {problem} (got {_brief(arr)})")
    problem = _kind_problem(param.kind, arr)
    if problem:
        raise ParameterError(f"{where}: parameter {param.name!r} {problem} (got {_brief(arr)})")


def _kind_problem(kind: str, arr: np.ndarray) -> str | None:
    """What is wrong with ``arr`` as values of a parameter of ``kind`` (None: nothing)."""
    if kind in ("int", "uint") and not np.all(arr == np.floor(arr)):
        return "must be a whole number"
    if kind == "uint" and not np.all(arr >= 0):
        return "must be a non-negative whole number"
    if kind == "bool" and not np.all((arr == 0) | (arr == 1)):
        return "must be True/False (0 or 1)"
    return None


def _brief(arr: np.ndarray) -> str:
    if arr.size <= 6:
        return np.array2string(arr, separator=", ")
    return f"array of shape {arr.shape}"
