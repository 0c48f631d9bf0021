"""Backend for the Quanser Q8 / Q8-USB through ``quanser.hardware.HIL``.

``quanser.hardware`` comes with Quanser's HIL SDK (a cffi layer over the
native ``hil`` library) and is not on PyPI, so it is imported only when the
backend is opened, with a message naming what is missing. Tests pass
``hil_module=shad_hw.fake_hil.fake_quanser(card)`` instead: this module's own
code then runs against the fake card.

Channel map (defaults; see ``hw_io/README.md`` for the wiring):

=====================  ==============================================
card channels          use
=====================  ==============================================
analog inputs 0-5      ATI Nano25 gauges SG0-SG5 (+-10 V)
encoder inputs 0-3     motor encoders of P1, R2, R3, R4 (x4 quadrature)
analog outputs 0-3     speed commands of the four drives (+-10 V)
digital output 0       drive enable, active low (high/tristate = disabled)
=====================  ==============================================

Timing: a hardware-clocked reader task (``task_create_reader`` on analog
inputs 0-5 and encoders 0-3, ``HARDWARE_CLOCK_0`` at 1 kHz) is the loop's
time base: :meth:`QuanserBackend.read` blocks in ``task_read`` until the
next sample. The card watchdog (``watchdog_start``, reloaded after every
read) sends the analog outputs to 0 V and tristates the digital outputs
(the enable line then reads high: drives disabled) if the process stops
reloading it, e.g. because it died.
"""

from __future__ import annotations

import importlib
import time
from array import array
from collections.abc import Sequence
from typing import Any

import numpy as np

from .conversions import EncoderInput, FTInput, SpeedOutput, TareRefused, load_calibration
from .device import Backend, BackendError, Sample

__all__ = ["QuanserBackend", "load_quanser"]

QERR_BUFFER_OVERFLOW = 111


def load_quanser() -> Any:
    """Import ``quanser.hardware``, or raise ImportError naming the missing package and the alternatives."""
    try:
        return importlib.import_module("quanser.hardware")
    except ImportError as exc:  # also OSError-like failures of the native library surface as ImportError
        raise ImportError(
            "the Quanser backend needs the 'quanser' Python package (quanser.hardware) from the Quanser HIL SDK "
            "for Python, with Quanser's native 'hil' library installed; it is not on PyPI. Install the SDK "
            f"(see hw_io/README.md) or use --backend fake / --backend emulator. ({exc})"
        ) from exc


def _u32(values: Sequence[int]) -> array:
    return array("I", [int(v) for v in values])


class QuanserBackend(Backend):
    """The SHAD robot through a Q8 / Q8-USB card.

    Parameters
    ----------
    card_type : str
        ``"q8_usb"`` (default) or ``"q8"`` (PCI).
    card_id : str
        Board identifier, ``"0"`` for the first card.
    calibration : str, Path or ATICalibration, optional
        The sensor's ``.cal`` file; required unless ``ft`` is given.
    ft : FTInput, optional
        F/T conversion (rotation, filter, ranges); built from ``calibration`` if absent.
    encoders : EncoderInput, optional
        Encoder scaling (default: the Table I transmissions, 10000 counts/rev).
    speed : SpeedOutput, optional
        Drive scaling and enable polarity (default: +-10 V <-> 3000 rpm, active-low enable).
    ai_channels, enc_channels, ao_channels : sequence of int
        Card channels of the gauges, encoders and drive commands.
    enable_line : int
        Digital output of the drive enable.
    frequency : float
        Sample rate in Hz (1000; the Q8-USB needs ``card_options="update_rate=fast"`` above 1 kHz).
    samples_in_buffer : int
        Reader task buffer; a loop more than this many samples behind gets a buffer-overflow error.
    watchdog_timeout : float
        Card watchdog timeout in s (default 0.05 s = 50 samples).
    card_options : str
        Passed to ``set_card_specific_options`` when not empty.
    hil_module : module, optional
        Something with ``HIL``, ``HILError``, ``Clock``, ``DigitalState`` and
        ``EncoderQuadratureMode`` (default: ``quanser.hardware``, imported on open).
    clock_ns : callable, optional
        The time base reported by :meth:`now_ns` (a fake card's virtual clock in tests).
    """

    name = "quanser"
    hardware_clock = True
    telemetry_channels = {"volts": (4,), "counts": (4,), "ft_volts": (6,), "torque": (3,)}

    def __init__(
        self,
        card_type: str = "q8_usb",
        card_id: str = "0",
        calibration: Any = None,
        ft: FTInput | None = None,
        encoders: EncoderInput | None = None,
        speed: SpeedOutput | None = None,
        ai_channels: Sequence[int] = (0, 1, 2, 3, 4, 5),
        enc_channels: Sequence[int] = (0, 1, 2, 3),
        ao_channels: Sequence[int] = (0, 1, 2, 3),
        enable_line: int = 0,
        frequency: float = 1000.0,
        samples_in_buffer: int = 100,
        watchdog_timeout: float = 0.05,
        card_options: str = "",
        hil_module: Any = None,
        clock_ns: Any = None,
    ) -> None:
        if ft is None:
            if calibration is None:
                raise ValueError("QuanserBackend: give the F/T sensor's calibration (.cal file) or an FTInput")
            cal = calibration if hasattr(calibration, "matrix") else load_calibration(calibration)
            ft = FTInput(cal, dt=1.0 / frequency)
        self.ft = ft
        self.encoders = encoders if encoders is not None else EncoderInput()
        self.speed = speed if speed is not None else SpeedOutput()
        self.card_type, self.card_id = card_type, str(card_id)
        self.dt = 1.0 / float(frequency)
        self.frequency = float(frequency)
        self.samples_in_buffer = int(samples_in_buffer)
        self.watchdog_timeout = float(watchdog_timeout)
        self.card_options = card_options
        self._q = hil_module
        self._clock_ns = clock_ns
        self.card: Any = None
        self.task: Any = None
        # caller-allocated buffers, reused every tick (no allocation in the loop)
        self.ai_ch, self.enc_ch, self.ao_ch = _u32(ai_channels), _u32(enc_channels), _u32(ao_channels)
        self.do_ch = _u32([enable_line])
        self.abuf = array("d", [0.0] * len(self.ai_ch))
        self.ebuf = array("i", [0] * len(self.enc_ch))
        self.vbuf = array("d", [0.0] * len(self.ao_ch))
        self.dbuf = array("b", [1])
        self.seq = 0
        self._volts = np.zeros(4)
        self._started = False
        self._enabled = False

    # -- life cycle -------------------------------------------------------------------------------
    def open(self) -> None:
        """Open and configure the card; outputs 0 V, drives disabled, encoders zeroed, watchdog armed (not started)."""
        q = self._q if self._q is not None else load_quanser()
        self._q = q
        try:
            self.card = q.HIL(self.card_type, self.card_id)
        except q.HILError as exc:
            raise BackendError(f"cannot open {self.card_type} {self.card_id}: {exc.get_error_message()}") from exc
        c = self.card
        try:
            if self.card_options:
                c.set_card_specific_options(self.card_options, len(self.card_options) + 1)
            na, ne, no = len(self.ai_ch), len(self.enc_ch), len(self.ao_ch)
            c.set_analog_input_ranges(self.ai_ch, na, array("d", [-10.0] * na), array("d", [10.0] * na))
            c.set_analog_output_ranges(self.ao_ch, no, array("d", [-10.0] * no), array("d", [10.0] * no))
            c.write_analog(self.ao_ch, no, array("d", [0.0] * no))
            c.set_encoder_quadrature_mode(self.enc_ch, ne, array("i", [q.EncoderQuadratureMode.X4] * ne))
            c.set_digital_directions(None, 0, self.do_ch, 1)
            self.dbuf[0] = self.speed.enable_level(False)
            c.write_digital(self.do_ch, 1, self.dbuf)
            c.set_encoder_counts(self.enc_ch, ne, array("i", [0] * ne))
            # expiry: analog 0 V and (needed on the Q8 series) the digital outputs tristate -> enable reads high
            c.watchdog_set_analog_expiration_state(self.ao_ch, no, array("d", [0.0] * no))
            c.watchdog_set_digital_expiration_state(self.do_ch, 1, array("i", [q.DigitalState.TRISTATE]))
            self.task = c.task_create_reader(self.samples_in_buffer, self.ai_ch, na, self.enc_ch, ne, None, 0, None, 0)
        except q.HILError as exc:
            self._abort()
            raise BackendError(f"configuring {self.card_type}: {exc.get_error_message()}") from exc
        self.encoders.reset(np.zeros(len(self.enc_ch), dtype=np.int64))

    def tare(self, n_samples: int = 200, max_counts: int = 2) -> np.ndarray:
        """Zero the F/T bias with the robot verified at rest (drives disabled, encoders within ``max_counts``).

        Uses immediate reads before the task starts; raises :class:`TareRefused` otherwise.
        """
        if self._started or self._enabled:
            raise TareRefused("F/T tare refused: only before the loop starts, with the drives disabled")
        c = self.card
        vs, cs = [], []
        pause = 0.0 if self._clock_ns is not None else self.dt  # a fake card's virtual clock needs no pause
        for _ in range(n_samples):
            c.read_analog(self.ai_ch, len(self.ai_ch), self.abuf)
            c.read_encoder(self.enc_ch, len(self.enc_ch), self.ebuf)
            vs.append(list(self.abuf))
            cs.append(list(self.ebuf))
            if pause:
                time.sleep(pause)
        cs_arr = np.array(cs, dtype=np.int64)
        spread = int(np.max(cs_arr.max(axis=0) - cs_arr.min(axis=0)))
        return self.ft.tare(np.array(vs), at_rest=spread <= max_counts)

    def start(self) -> None:
        """Start the watchdog and the 1 kHz reader task."""
        q, c = self._q, self.card
        try:
            c.watchdog_start(self.watchdog_timeout)
            c.task_start(self.task, q.Clock.HARDWARE_CLOCK_0, self.frequency, q.HIL.INFINITE)
        except q.HILError as exc:
            raise BackendError(f"starting the reader task: {exc.get_error_message()}") from exc
        self._started = True

    def now_ns(self) -> int:
        """The loop's time base (a fake card's clock when given, else ``perf_counter_ns``)."""
        return self._clock_ns() if self._clock_ns is not None else time.perf_counter_ns()

    # -- per tick ---------------------------------------------------------------------------------
    def _fail(self, what: str, exc: Exception) -> BackendError:
        msg = exc.get_error_message() if hasattr(exc, "get_error_message") else str(exc)
        expired = False
        try:
            expired = bool(self.card.watchdog_is_expired())
        except Exception:  # noqa: BLE001 - diagnosing a failure; the original error is what matters
            pass
        if getattr(exc, "error_code", 0) == -QERR_BUFFER_OVERFLOW:
            return BackendError(
                f"{what}: the loop fell more than {self.samples_in_buffer} samples behind "
                f"the card's clock (buffer overflow)"
            )
        return BackendError(
            f"{what}: {msg}" + (" (card watchdog expired: outputs at 0 V, drives disabled)" if expired else "")
        )

    def read(self) -> Sample:
        """Wait for the next hardware sample, reload the watchdog, convert."""
        q, c = self._q, self.card
        try:
            n = c.task_read(self.task, 1, self.abuf, self.ebuf, None, None)
            if n != 1:
                raise BackendError("reader task stopped")
            if not c.watchdog_reload():
                raise BackendError("card watchdog had expired: outputs at 0 V, drives disabled")
        except q.HILError as exc:
            raise self._fail("task_read", exc) from exc
        self.seq += 1
        q_enc = self.encoders.convert(self.ebuf)
        f, sat, finite, stale = self.ft.convert(self.abuf)
        if not finite:
            f = np.full(3, np.nan)
        return Sample(q_enc=q_enc, f_meas=f, f_saturated=sat, stale=stale, seq=self.seq)

    def write(self, w_cmd: np.ndarray, enable: bool) -> None:
        """Speed commands to volts (clamped) and the enable line, in one combined write."""
        q, c = self._q, self.card
        v = self.speed.volts(w_cmd)
        for i in range(len(self.vbuf)):
            self.vbuf[i] = v[i]
        self.dbuf[0] = self.speed.enable_level(bool(enable))
        try:
            c.write(self.ao_ch, len(self.ao_ch), None, 0, self.do_ch, 1, None, 0, self.vbuf, None, self.dbuf, None)
            if self._started and not c.watchdog_reload():  # also here: a stop ramp may run without reads
                raise BackendError("card watchdog had expired: outputs at 0 V, drives disabled")
        except q.HILError as exc:
            raise self._fail("write", exc) from exc
        self._volts = v
        self._enabled = bool(enable)

    def telemetry(self) -> dict[str, np.ndarray]:
        """Volts written, raw counts, gauge volts and torque of the last tick."""
        return {
            "volts": self._volts,
            "counts": np.asarray(self.ebuf, float),
            "ft_volts": np.asarray(self.abuf, float),
            "torque": self.ft.torque,
        }

    # -- stopping ---------------------------------------------------------------------------------
    def safe_state(self) -> bool:
        """0 V on every drive command and the enable line high; True if written or the watchdog holds them there."""
        if self.card is None:
            return False
        q, c = self._q, self.card
        try:
            c.write_analog(self.ao_ch, len(self.ao_ch), array("d", [0.0] * len(self.ao_ch)))
            c.write_digital(self.do_ch, 1, array("b", [self.speed.enable_level(False)]))
            self._volts = np.zeros(4)
            self._enabled = False
            return True
        except q.HILError:
            try:
                return bool(c.watchdog_is_expired())  # expired: the card holds 0 V / tristate itself
            except Exception:  # noqa: BLE001
                return False

    def outputs_safe(self) -> bool | None:
        """True after a successful :meth:`safe_state`, or when the expired watchdog holds the outputs."""
        if self.card is None:
            return None
        if not self._enabled and not np.any(self._volts):
            return True
        try:
            return bool(self.card.watchdog_is_expired())
        except Exception:  # noqa: BLE001
            return False

    def _abort(self) -> None:
        try:
            self.card.close()
        except Exception:  # noqa: BLE001
            pass
        self.card = None

    def close(self) -> None:
        """Stop the task and the watchdog (after :meth:`safe_state`) and close the card."""
        if self.card is None:
            return
        q, c = self._q, self.card
        self.safe_state()
        steps = [c.watchdog_stop]
        if self.task is not None:
            task = self.task
            steps = [lambda: c.task_stop(task), lambda: c.task_delete(task), c.watchdog_stop]
        for step in steps:
            try:
                step()
            except q.HILError:
                pass
        self.task = None
        self._started = False
        c.close()
        self.card = None
