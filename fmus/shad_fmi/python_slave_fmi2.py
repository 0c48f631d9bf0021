"""The FMI 2.0 slave of a python-route FMU (pythonfmu): :class:`~shad_fmi.python_slave_calls.DiagramSlave` for FMI 2.

:func:`shad_fmi.python_route.export_python_fmu` copies this file into the
FMU as ``resources/<slave module>.py``, the rest of the slave (:mod:`shad_fmi.python_slave_calls`,
:mod:`shad_fmi.python_slave` and their helpers) into the package ``resources/<slave module>_core/``;
pythonfmu's binary imports it in the importer's Python and instantiates :class:`ShadDiagramSlave`.
What FMI 2 has of its own: ``fmi2SetupExperiment`` brings the start time, and
``do_step`` answers pythonfmu with a bool.
"""

from __future__ import annotations

import importlib

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

try:  # in the shad_fmi package
    from . import python_slave_calls as _calls
except ImportError:  # in an FMU: a top-level module, the rest of the slave in the package <this module>_core beside it
    _calls = importlib.import_module(__name__ + "_core.python_slave_calls")


class ShadDiagramSlave(_calls.DiagramSlave, Fmi2Slave, fmi_version=2, error_status=Fmi2Status.error):
    """FMI 2.0 co-simulation of a pickled diagram (:class:`~shad_fmi.python_slave_calls.DiagramSlave`, pythonfmu)."""

    def setup_experiment(
        self, start_time: float, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        """``fmi2SetupExperiment``: start the run at ``start_time``.

        Parameters
        ----------
        start_time : float
            Start time, s: a non-negative multiple of the diagram's ``dt``.
        stop_time : float, optional
            Stop time, s (ignored: the run has no end).
        tolerance : float, optional
            Tolerance (ignored: the diagram is stepped at its fixed ``dt``).
        """
        self.run.start(start_time)

    def do_step(self, current_time: float, step_size: float) -> bool:
        """``fmi2DoStep``: run ``step_size / dt`` ticks with the inputs held.

        Parameters
        ----------
        current_time : float
            Time of the start of the step, s (the FMU's time).
        step_size : float
            Length of the step, s: a non-negative multiple of ``dt``.

        Returns
        -------
        bool
            True when done; False (pythonfmu's ``fmi2Discard``, the only
            non-fatal failure it has) with the reason logged.
        """
        return bool(self.run.step(current_time, step_size))
