"""Analyses built on :meth:`Diagram.simulate`: parameter sweeps (batched, chunked, multi-process, Dask)."""

from .sweep import SweepError, sweep

__all__ = ["SweepError", "sweep"]
