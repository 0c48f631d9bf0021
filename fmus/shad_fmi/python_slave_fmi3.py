"""The FMI 3.0 slave of a python-route FMU (pythonfmu3): :class:`~shad_fmi.python_slave_calls.DiagramSlave` for FMI 3.

:func:`shad_fmi.python_route.export_python_fmu` copies this file into the
FMU as ``resources/<slave module>.py``, the rest of the slave (:mod:`shad_fmi.python_slave_calls`,
:mod:`shad_fmi.python_slave` and their helpers) into the package ``resources/<slave module>_core/``;
pythonfmu3's binary imports it in the importer's Python and instantiates :class:`ShadDiagramSlave3`. Arrays are
whole variables (``nValues`` = their size, row-major), as on the native FMI 3
route; ``do_step`` answers pythonfmu3 with a step result.

pythonfmu3 does not pass the start time of ``fmi3EnterInitializationMode`` on
to Python: the run starts at the first ``fmi3DoStep``'s time (outputs read
before it are those of time 0).
"""

from __future__ import annotations

import importlib

from pythonfmu3 import Fmi3Slave
from pythonfmu3.enums import Fmi3Status
from pythonfmu3.fmi3slave import Fmi3StepResult

try:  # in the shad_fmi package
    from . import python_slave_calls as _calls
except ImportError:  # in an FMU: a top-level module, the rest of the slave in the package <this module>_core beside it
    _calls = importlib.import_module(__name__ + "_core.python_slave_calls")


class ShadDiagramSlave3(_calls.DiagramSlave, Fmi3Slave, fmi_version=3, error_status=Fmi3Status.error):
    """FMI 3.0 co-simulation of a pickled diagram (:class:`~shad_fmi.python_slave_calls.DiagramSlave`, pythonfmu3)."""

    def do_step(self, current_time: float, step_size: float) -> Fmi3StepResult:
        """``fmi3DoStep``: run ``step_size / dt`` ticks with the inputs held.

        Parameters
        ----------
        current_time : float
            Time of the start of the step, s (the FMU's time; the first step's is the start time).
        step_size : float
            Length of the step, s: a non-negative multiple of ``dt``.

        Returns
        -------
        pythonfmu3.fmi3slave.Fmi3StepResult
            Status ``ok``, or ``error`` with the reason logged (a bad time
            or step size, the state unchanged; a block that failed).
        """
        ok = self.run.step(current_time, step_size)
        return Fmi3StepResult(status=Fmi3Status.ok if ok else Fmi3Status.error)
