"""Logged signals of a run, with numpy, pandas, CSV, NPZ and plot access."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import suggest


class Results:
    """The logged signals of one run.

    ``res.t`` has shape ``(T,)``. ``res["block"]`` (single-output block) or
    ``res["block.port"]`` has shape ``(T, *port shape)`` for an unbatched
    run and ``(N, T, *port shape)`` for a batched one: the batch axis first.
    Blocks inside subsystems are named by path, ``"sub/block.port"``.
    """

    def __init__(
        self,
        t: np.ndarray,
        data: dict[str, np.ndarray],
        batched: bool,
        aliases: dict[str, str] | None = None,
        single_output: dict[str, str] | None = None,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.t = t
        self._data = data  # name -> (T, N, *shape)
        self.batched = batched
        self._aliases = dict(aliases or {})
        self._single = dict(single_output or {})
        self.meta = dict(meta or {})

    @property
    def names(self) -> list[str]:
        """Names of the logged signals (``"path.port"``)."""
        return list(self._data)

    @property
    def n_batch(self) -> int:
        """Batch size N (1 for an unbatched run)."""
        first = next(iter(self._data.values()), None)
        return 1 if first is None else first.shape[1]

    def resolve(self, name: str) -> str:
        """Map a user name (block, block.port, subsystem alias) to a logged name."""
        if name in self._data:
            return name
        if name in self._aliases and self._aliases[name] in self._data:
            return self._aliases[name]
        if name in self._single and self._single[name] in self._data:
            return self._single[name]
        known = list(self._data) + list(self._aliases) + list(self._single)
        raise KeyError(f"no logged signal {name!r}." + suggest(name, known) + " Logged: " + ", ".join(self._data))

    def __getitem__(self, name: str) -> np.ndarray:
        arr = self._data[self.resolve(name)]
        if self.batched:
            return np.moveaxis(arr, 0, 1)
        return arr[:, 0]

    def __contains__(self, name: object) -> bool:
        try:
            self.resolve(str(name))
        except KeyError:
            return False
        return True

    # -- export ------------------------------------------------------------------
    def columns(self) -> dict[str, np.ndarray]:
        """Flat columns ``{"name[i]": (T*N,) values}`` plus ``t`` and ``member``."""
        n, T = self.n_batch, len(self.t)
        cols: dict[str, np.ndarray] = {
            "member": np.repeat(np.arange(n), T),
            "t": np.tile(self.t, n),
        }
        for name, arr in self._data.items():
            flat = np.moveaxis(arr, 0, 1).reshape(n * T, -1)
            if arr.ndim == 2:
                cols[name] = flat[:, 0]
            else:
                idx = np.ndindex(*arr.shape[2:])
                for j, ix in enumerate(idx):
                    cols[f"{name}[{','.join(map(str, ix))}]"] = flat[:, j]
        if not self.batched:
            del cols["member"]
        return cols

    def to_dataframe(self) -> Any:
        """A pandas DataFrame, one row per (member,) time step, one column per element."""
        import pandas as pd

        return pd.DataFrame(self.columns())

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write all columns to CSV atomically (no half-written file on error)."""
        cols = self.columns()
        header = ",".join(cols)
        table = np.column_stack(list(cols.values()))
        return _atomic_write(
            Path(path), lambda f: np.savetxt(f, table, delimiter=",", header=header, comments="", fmt="%.17g")
        )

    def to_npz(self, path: str | os.PathLike[str]) -> Path:
        """Write ``t`` and every signal (batch axis first when batched) to an NPZ file."""
        arrays = {"t": self.t}
        for name in self._data:
            arrays[name] = self[name]
        return _atomic_write(Path(path), lambda f: np.savez(f, **arrays), binary=True)

    def plot(self, *names: str, ax: Any = None, members: Sequence[int] | None = None) -> Any:
        """Plot signals against time with matplotlib; returns the Axes."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(8, 4))
        for name in names or self.names:
            y = self[name]
            if self.batched:
                for m in members if members is not None else range(y.shape[0]):
                    ax.plot(self.t, y[m].reshape(len(self.t), -1), label=f"{name} [{m}]")
            else:
                ax.plot(self.t, y.reshape(len(self.t), -1), label=name)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
        return ax

    def __repr__(self) -> str:
        return f"Results(T={len(self.t)}, N={self.n_batch}, signals={self.names})"


def _atomic_write(path: Path, write: Any, binary: bool = False) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def iter_names(names: Iterable[str]) -> list[str]:
    """Normalise a ``log=`` argument to a list of names."""
    if isinstance(names, str):
        return [names]
    return list(names)
