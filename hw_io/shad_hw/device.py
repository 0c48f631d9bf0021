"""The device interface every live backend implements.

A backend is the robot's I/O seen from the controller: it reads the sensor
side (``q_enc`` encoder positions relative to ``th_i``, ``f_meas`` forces)
once per tick and writes the joint speed commands ``w_cmd`` with a drive
enable. Units at this interface are the diagram's: m and rad, m/s and
rad/s, N. Volts and counts stay inside the backend (see
:mod:`shad_hw.conversions`).

Life cycle, driven by :func:`shad_hw.runner.run_live`::

    backend.open()            # connect, configure, outputs at 0 V, drives disabled
    backend.start()           # start the hardware clock and the card watchdog
    loop: backend.read() -> Sample ; backend.write(w, enable)
    backend.safe_state()      # 0 V and drives disabled (idempotent, never raises)
    backend.close()           # stop clocks and watchdog, release the device
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Backend", "BackendError", "Sample"]


class BackendError(RuntimeError):
    """An I/O failure of a backend (lost device, watchdog expired, buffer overflow)."""


@dataclass
class Sample:
    """One reading of the sensor side.

    Attributes
    ----------
    q_enc : ndarray, shape (4,)
        Encoder positions relative to the start (m, rad).
    f_meas : ndarray, shape (3,)
        Measured force F_S in the robot frame (N).
    f_saturated : ndarray, shape (3,)
        1 where the force channel is at or near its range (or a gauge is at its rail).
    stale : bool
        The backend judges this reading not fresh (no new packet, frozen ADC, lost sample).
    seq : int
        Device sample counter (hardware sample index, packet tick).
    extra : dict
        Backend-specific values also logged (e.g. ``x_handle`` from the emulator).
    """

    q_enc: np.ndarray
    f_meas: np.ndarray
    f_saturated: np.ndarray = field(default_factory=lambda: np.zeros(3))
    stale: bool = False
    seq: int = 0
    extra: dict[str, np.ndarray] = field(default_factory=dict)


class Backend(ABC):
    """Base class of the live backends (fake HIL, Quanser Q8, emulated robot).

    Attributes
    ----------
    name : str
        Short name used in logs.
    dt : float
        Sample period in s (1 ms).
    hardware_clock : bool
        True when :meth:`read` blocks until the device's next sample, so the
        device paces the loop; False when the runner must keep time itself.
    telemetry_channels : dict
        Name -> shape of the backend values logged every tick (:meth:`telemetry`).
    """

    name = "backend"
    dt = 1e-3
    hardware_clock = False
    telemetry_channels: dict[str, tuple[int, ...]] = {}

    @abstractmethod
    def open(self) -> None:
        """Connect and configure; leave outputs at 0 V with the drives disabled."""

    def start(self) -> None:  # noqa: B027 - optional hook, a no-op for backends without clock or watchdog
        """Start the sample clock and the watchdog (called right before the loop)."""

    @abstractmethod
    def read(self) -> Sample:
        """The next sample (blocks until it is due when ``hardware_clock``)."""

    @abstractmethod
    def write(self, w_cmd: np.ndarray, enable: bool) -> None:
        """Send joint speed commands (m/s, rad/s) and the drive enable."""

    @abstractmethod
    def safe_state(self) -> bool:
        """Command 0 V and disable the drives; True when the outputs are known safe. Never raises."""

    @abstractmethod
    def close(self) -> None:
        """Stop clocks and watchdog and release the device (after :meth:`safe_state`)."""

    def now_ns(self) -> int:
        """The time base of this backend in ns (monotonic; a virtual clock for simulated cards)."""
        return time.perf_counter_ns()

    def telemetry(self) -> dict[str, np.ndarray]:
        """Backend values of the last tick, one per :attr:`telemetry_channels`."""
        return {}

    def describe(self) -> dict[str, str]:
        """What the run's record says about this backend: its ``name`` and the class that ran.

        Returns
        -------
        dict
            ``{"name": ..., "class": "module.Class"}``.
        """
        return {"name": self.name, "class": f"{type(self).__module__}.{type(self).__qualname__}"}

    def outputs_safe(self) -> bool | None:
        """Whether the outputs are verifiably at 0 V with drives disabled (None: cannot tell)."""
        return None

    def __enter__(self) -> Backend:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.safe_state()
        self.close()
