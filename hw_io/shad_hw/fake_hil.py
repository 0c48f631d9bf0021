"""A fake Quanser HIL card with the method names and signatures of ``quanser.hardware.HIL``.

The Quanser backend's own code runs against it in CI. What it models:

* **Buffers.** Channel lists, analog and encoder buffers are caller-allocated
  (``array('I')`` or ``'i'`` / ``array('d')`` / ``array('i')``, or numpy
  arrays of those types) and filled in place; a list, a wrong element type or
  a short buffer is refused (the real cffi layer would silently reinterpret
  the bytes).
* **Converters.** 16-bit quantisation over the configured ranges (+-10 V by
  default) for the analog inputs and outputs, with clipping to the range;
  32-bit encoder counters that wrap.
* **Clock.** Hardware-clocked reader tasks (``task_create_reader``,
  ``task_start``, ``task_read``) on a :class:`RealClock` (``task_read``
  blocks until the sample is due) or a :class:`VirtualClock` (time jumps to
  the next sample, so tests run as fast as the code and are deterministic;
  ``clock.advance()`` makes the reader fall behind). A reader that falls more
  than ``samples_in_buffer`` samples behind gets ``HILError`` with
  ``QERR_BUFFER_OVERFLOW`` (-111), as the real default buffer mode does. The
  Q8-USB refuses more than 1 kHz unless the card-specific options select
  ``update_rate=fast`` (8 kHz).
* **Watchdog** (latching). ``watchdog_start(timeout)``; each
  ``watchdog_reload()`` restarts it (False once expired). On expiry the
  analog outputs go to their expiration states, the digital outputs with a
  ``TRISTATE`` expiration state become inputs pulled high, and every further
  I/O call raises ``HILError`` until ``watchdog_clear()``. On Q8-series cards
  (as the SDK documents) the outputs are only reset when both the analog
  (0 V only) and the digital (tristate) expiration states are configured;
  otherwise they keep their values.
* **State in a file** (optional). With ``path=`` the card's registers live in
  a memory-mapped file, so another process can look at the outputs after the
  owner died: :meth:`FakeCard.attach` then
  :meth:`FakeCard.effective_analog_outputs` evaluates the watchdog against
  the shared monotonic clock, like the card's own timer would.
* **Plant.** :class:`FakePlant` turns the analog outputs into joint motion
  (drive scaling of :class:`shad_hw.conversions.SpeedOutput`, a first-order
  speed loop), encoder counts, and F/T gauge voltages for a settable
  operator force (through the inverse of the calibration matrix), with
  noise and fault switches.

Use :func:`fake_quanser` to get a stand-in for the ``quanser.hardware``
module whose ``HIL`` opens the given cards.
"""

from __future__ import annotations

import math
import os
import time
import types
from pathlib import Path
from typing import Any

import numpy as np

from .conversions import ATICalibration, EncoderInput, FTInput, SpeedOutput

__all__ = [
    "Clock",
    "DigitalState",
    "EncoderQuadratureMode",
    "FakeCard",
    "FakeHIL",
    "FakePlant",
    "HILError",
    "RealClock",
    "VirtualClock",
    "default_calibration",
    "fake_quanser",
]

# -- error codes (values of the Quanser SDK's quanser_errors.h; the watchdog one is the fake's own)
QERR_FUNCTION_NOT_SUPPORTED = 94
QERR_INVALID_TASK_HANDLE = 105
QERR_BOARD_NOT_FOUND = 108
QERR_BOARD_IN_USE = 109
QERR_BUFFER_OVERFLOW = 111
QERR_INVALID_BOARD_HANDLE = 113
QERR_INVALID_ANALOG_INPUT_CHANNEL = 121
QERR_INVALID_ENCODER_INPUT_CHANNEL = 124
QERR_INVALID_DIGITAL_INPUT_CHANNEL = 127
QERR_INVALID_ANALOG_OUTPUT_CHANNEL = 133
QERR_INVALID_DIGITAL_OUTPUT_CHANNEL = 139
QERR_CLOCK_NOT_SUPPORTED = 144
QERR_CLOCK_FREQUENCY_TOO_HIGH = 150
QERR_TOO_MANY_SAMPLES_FOR_BUFFER = 159
QERR_INVALID_NUMBER_OF_SAMPLES_IN_BUFFER = 320
QERR_INVALID_ANALOG_OUTPUT_RANGE = 398
QERR_BUFFER_IS_NULL = 429
#: The fake's code for "access refused after watchdog expiry" (the real number is not relied upon:
#: backends check ``watchdog_is_expired()`` after an HILError).
QERR_FAKE_WATCHDOG_EXPIRED = 10001

_MESSAGES = {
    QERR_FUNCTION_NOT_SUPPORTED: "The function is not supported by this card.",
    QERR_INVALID_TASK_HANDLE: "Invalid task handle.",
    QERR_BOARD_NOT_FOUND: "The board was not found.",
    QERR_BOARD_IN_USE: "The board is in use by another process.",
    QERR_BUFFER_OVERFLOW: "The task buffer has overflowed: the reader fell behind the sampling clock.",
    QERR_INVALID_BOARD_HANDLE: "Invalid board handle (the card is not open).",
    QERR_INVALID_ANALOG_INPUT_CHANNEL: "Invalid analog input channel.",
    QERR_INVALID_ENCODER_INPUT_CHANNEL: "Invalid encoder input channel.",
    QERR_INVALID_DIGITAL_INPUT_CHANNEL: "Invalid digital input channel.",
    QERR_INVALID_ANALOG_OUTPUT_CHANNEL: "Invalid analog output channel.",
    QERR_INVALID_DIGITAL_OUTPUT_CHANNEL: "Invalid digital output channel.",
    QERR_CLOCK_NOT_SUPPORTED: "The clock is not supported by this card.",
    QERR_CLOCK_FREQUENCY_TOO_HIGH: "The clock frequency is too high for this card.",
    QERR_TOO_MANY_SAMPLES_FOR_BUFFER: "More samples requested than the task buffer holds.",
    QERR_INVALID_NUMBER_OF_SAMPLES_IN_BUFFER: "Invalid number of samples in the task buffer.",
    QERR_INVALID_ANALOG_OUTPUT_RANGE: "Invalid analog output range (or expiration state) for this card.",
    QERR_BUFFER_IS_NULL: "A required buffer is None.",
    QERR_FAKE_WATCHDOG_EXPIRED: "The watchdog has expired: access to the card is refused until watchdog_clear().",
}


class HILError(Exception):
    """Error of a HIL call; ``error_code`` is negative, as in ``quanser.hardware.HILError``.

    Parameters
    ----------
    error_code : int
        The negated Quanser error number (e.g. ``-QERR_BOARD_NOT_FOUND``);
        kept as the attribute ``error_code``.
    """

    def __init__(self, error_code: int) -> None:
        super().__init__(error_code)
        self.error_code = error_code

    def get_error_message(self, locale: Any = None, buffer_size: int = -1) -> str:
        """Text for the error code."""
        return _MESSAGES.get(-self.error_code, f"HIL error {self.error_code}")

    def __str__(self) -> str:
        return f"HILError({self.error_code}): {self.get_error_message()}"


class Clock:
    """Clock constants (as ``quanser.hardware.Clock``)."""

    SYSTEM_CLOCK_1 = -1
    HARDWARE_CLOCK_0 = 0
    HARDWARE_CLOCK_1 = 1
    HARDWARE_CLOCK_2 = 2


class DigitalState:
    """Watchdog expiration states of digital outputs (as ``quanser.hardware.DigitalState``)."""

    LOW = 0
    HIGH = 1
    TRISTATE = 2
    NO_CHANGE = 3


class EncoderQuadratureMode:
    """Encoder quadrature modes (as ``quanser.hardware.EncoderQuadratureMode``)."""

    NONE = 0
    X1 = 1
    X2 = 2
    X4 = 4


# -- clocks --------------------------------------------------------------------------------------
class RealClock:
    """The system's monotonic clock (shared by all processes, so watchdogs can be judged from outside)."""

    virtual = False

    def now_ns(self) -> int:
        """Monotonic time in ns."""
        return time.monotonic_ns()

    def wait_until(self, t_ns: int) -> None:
        """Block until ``t_ns`` (sleep, then a short spin for the last 200 us)."""
        while True:
            rem = t_ns - time.monotonic_ns()
            if rem <= 0:
                return
            if rem > 200_000:
                time.sleep((rem - 200_000) / 1e9)


class VirtualClock:
    """A clock that moves only when told: ``wait_until`` jumps to the time, ``advance`` adds a stall.

    Parameters
    ----------
    start_ns : int
        The time it starts at, ns.
    """

    virtual = True

    def __init__(self, start_ns: int = 0) -> None:
        self.t = int(start_ns)

    def now_ns(self) -> int:
        """Current virtual time in ns."""
        return self.t

    def wait_until(self, t_ns: int) -> None:
        """Jump forward to ``t_ns`` (never backwards)."""
        if t_ns > self.t:
            self.t = int(t_ns)

    def advance(self, dt_ns: int) -> None:
        """Let ``dt_ns`` pass, e.g. to make a reader fall behind."""
        self.t += int(dt_ns)


# -- card registers ------------------------------------------------------------------------------
N_AI, N_AO, N_ENC, N_DIO = 8, 8, 8, 16
_MAGIC = 0x5348_4144_4843_4144  # "SHADHCAD"
_DTYPE = np.dtype(
    [
        ("magic", "<u8"),
        ("owner_pid", "<i8"),
        ("q8", "u1"),
        ("clock_virtual", "u1"),
        ("clock_ns", "<i8"),
        ("ao", "<f8", N_AO),
        ("ao_exp", "<f8", N_AO),
        ("ao_exp_set", "u1", N_AO),
        ("ao_min", "<f8", N_AO),
        ("ao_max", "<f8", N_AO),
        ("ai_min", "<f8", N_AI),
        ("ai_max", "<f8", N_AI),
        ("ai", "<f8", N_AI),
        ("enc", "<i8", N_ENC),
        ("enc_mode", "<i4", N_ENC),
        ("dio_dir", "u1", N_DIO),
        ("dio_out", "u1", N_DIO),
        ("dio_level", "u1", N_DIO),
        ("dio_exp", "<i4", N_DIO),
        ("dio_tristate", "u1", N_DIO),
        ("wd_running", "u1"),
        ("wd_expired", "u1"),
        ("wd_timeout_ns", "<i8"),
        ("wd_deadline_ns", "<i8"),
        ("wd_expirations", "<i8"),
    ]
)


def default_calibration() -> ATICalibration:
    """A plausible Nano25-like calibration (N, N-mm) for fakes and tests; not any real sensor's."""
    # Six gauges at 60 degree spacing, about 30 N/V in x and y, 90 N/V in z (125/125/500 N over ~+-5 V).
    g = np.arange(6) * math.pi / 3.0
    fx = 30.0 * np.cos(g) * [1, -1, 1, -1, 1, -1]
    fy = 30.0 * np.sin(g + 0.3) * [1, 1, -1, -1, 1, 1]
    fz = np.full(6, 90.0) * [1, 1, 1, 1.02, 0.98, 1]
    tx = 800.0 * np.sin(g + 1.1)
    ty = 800.0 * np.cos(g + 0.7)
    tz = 600.0 * np.array([1, -1, 1, -1, 1, -1]) + 15.0 * np.cos(g)
    m = np.array([fx, fy, fz, tx, ty, tz])
    m[0, 0] += 1.5
    m[1, 1] -= 2.0
    return ATICalibration(
        matrix=m,
        force_units="N",
        torque_units="N-mm",
        max=np.array([125.0, 125.0, 500.0, 3000.0, 3000.0, 3000.0]),
        serial="FAKE0001",
        body_style="Nano25",
    )


class FakePlant:
    """Joint motion, encoders and F/T voltages behind a fake card.

    The drives follow ``SpeedOutput.speed(volts)`` through a first-order
    speed loop of ``tau`` while the enable line enables them (and stop
    otherwise); joint motion becomes encoder counts through
    :class:`~shad_hw.conversions.EncoderInput`'s scaling. The F/T gauges
    read ``force`` (robot frame, N) through the inverse calibration, with
    ``noise_v`` rms noise.

    Fault switches (set from a test at any time): ``freeze_ft`` (gauges stop
    changing), ``nan_ft`` (gauges read NaN), ``encoder_glitch`` (counts added
    to a channel once), ``force``.

    Parameters
    ----------
    ft : FTInput
        The conversion the backend uses (its calibration and rotation).
    encoders : EncoderInput
        Encoder scaling.
    speed : SpeedOutput
        Drive scaling and enable polarity.
    ao_channels, ai_channels, enc_channels : sequence of int
        Card channels of the drives, the gauges and the encoders.
    enable_line : int
        Digital line of the drive enable.
    tau : float
        Speed-loop time constant in s.
    noise_v : float
        Gauge noise rms in V.
    seed : int
        Noise seed.
    """

    def __init__(
        self,
        ft: FTInput | None = None,
        encoders: EncoderInput | None = None,
        speed: SpeedOutput | None = None,
        ao_channels: Any = (0, 1, 2, 3),
        ai_channels: Any = (0, 1, 2, 3, 4, 5),
        enc_channels: Any = (0, 1, 2, 3),
        enable_line: int = 0,
        tau: float = 0.005,
        noise_v: float = 0.0015,
        seed: int = 0,
    ) -> None:
        self.ft = ft if ft is not None else FTInput(default_calibration())
        self.encoders = encoders if encoders is not None else EncoderInput()
        self.speed_out = speed if speed is not None else SpeedOutput()
        self.ao = list(ao_channels)
        self.ai = list(ai_channels)
        self.enc = list(enc_channels)
        self.enable_line = int(enable_line)
        self.tau = float(tau)
        self.noise_v = float(noise_v)
        self.rng = np.random.default_rng(seed)
        self.force = np.zeros(3)
        self.q = np.zeros(4)  # joint motion since power-up, m and rad
        self.w = np.zeros(4)
        self.freeze_ft = False
        self.nan_ft = False
        self.encoder_glitch = np.zeros(4, dtype=np.int64)
        self._t: int | None = None
        self._counts_done = np.zeros(4, dtype=np.int64)
        self._frozen: np.ndarray | None = None
        self.enabled = False

    def step(self, card: FakeCard, t_ns: int) -> None:
        """Advance to ``t_ns`` with the card's current outputs (zero-order hold) and update its inputs."""
        s = card.state
        if self._t is None:
            self._t = t_ns
        elapsed = max(0, t_ns - self._t) / 1e9
        self._t = max(self._t, t_ns)
        self.enabled = self.speed_out.is_enabled(int(s["dio_level"][self.enable_line]))
        if elapsed <= 0 and self._frozen is not None and not self.encoder_glitch.any():
            return  # same instant: inputs unchanged (new noise only with a new sample)
        r = self.speed_out.speed(s["ao"][self.ao]) if self.enabled else np.zeros(4)
        if elapsed > 0:
            a = math.exp(-elapsed / self.tau)
            self.q = self.q + elapsed * r + self.tau * (1 - a) * (self.w - r)
            self.w = a * self.w + (1 - a) * r
        counts = np.floor(self.q * self.encoders.sign * self.encoders.counts_per_unit + 0.5).astype(np.int64)
        s["enc"][self.enc] += counts - self._counts_done + self.encoder_glitch
        self._counts_done = counts
        self.encoder_glitch = np.zeros(4, dtype=np.int64)
        if self.nan_ft:
            v = np.full(6, np.nan)
        elif self.freeze_ft and self._frozen is not None:
            v = self._frozen
        else:
            v = self.ft.volts_for(self.force) + self.noise_v * self.rng.standard_normal(6)
            self._frozen = v
        s["ai"][self.ai] = v


class _Task:
    def __init__(self, samples_in_buffer: int, a_ch: list[int], e_ch: list[int], d_ch: list[int]) -> None:
        self.samples_in_buffer = samples_in_buffer
        self.a_ch, self.e_ch, self.d_ch = a_ch, e_ch, d_ch
        self.running = False
        self.deleted = False
        self.t0 = 0
        self.period = 0
        self.consumed = 0
        self.total = -1
        self.overflowed = False


class FakeCard:
    """The registers, clock and plant of one fake card (optionally in a memory-mapped file).

    Parameters
    ----------
    card_type : str
        ``"q8_usb"`` (default) or ``"q8"``: Q8-series watchdog rules and
        clock limits apply to both.
    path : str or Path, optional
        File for the registers (created; another process may :meth:`attach`).
    clock : RealClock or VirtualClock
        Time base; default a :class:`VirtualClock`.
    plant : FakePlant, optional
        What the outputs drive; ``None`` leaves the inputs at 0 V / 0 counts.
    """

    def __init__(
        self,
        card_type: str = "q8_usb",
        path: str | os.PathLike[str] | None = None,
        clock: RealClock | VirtualClock | None = None,
        plant: FakePlant | None = None,
    ) -> None:
        self.card_type = card_type
        self.clock = clock if clock is not None else VirtualClock()
        self.plant = plant
        self.path = Path(path) if path is not None else None
        if self.path is not None:
            self._mm = np.memmap(self.path, dtype=_DTYPE, mode="w+", shape=(1,))
            rec = self._mm
        else:
            self._mm = None
            rec = np.zeros(1, dtype=_DTYPE)
        self._rec = rec
        s = rec[0]
        s["magic"] = _MAGIC
        s["owner_pid"] = os.getpid()
        s["q8"] = 1 if card_type.startswith("q8") else 0
        s["clock_virtual"] = 1 if self.clock.virtual else 0
        s["ao_min"], s["ao_max"] = -10.0, 10.0
        s["ai_min"], s["ai_max"] = -10.0, 10.0
        s["dio_exp"] = DigitalState.NO_CHANGE
        s["dio_level"] = 1  # every line is an input pulled high at power-up
        self.options = ""
        self.tasks: list[_Task] = []
        self.open_count = 0
        self.reads = 0

    @property
    def state(self) -> Any:
        """The register record (a numpy structured scalar view)."""
        return self._rec[0]

    @classmethod
    def attach(cls, path: str | os.PathLike[str]) -> FakeCard:
        """Open the registers of a file-backed card from another process (read-mostly observer)."""
        obj = cls.__new__(cls)
        obj.path = Path(path)
        obj._mm = np.memmap(obj.path, dtype=_DTYPE, mode="r+", shape=(1,))
        obj._rec = obj._mm
        if int(obj.state["magic"]) != _MAGIC:
            raise ValueError(f"{path}: not a fake card register file")
        obj.card_type = "q8_usb" if obj.state["q8"] else "other"
        obj.clock = RealClock() if not obj.state["clock_virtual"] else VirtualClock(int(obj.state["clock_ns"]))
        obj.plant = None
        obj.options = ""
        obj.tasks = []
        obj.open_count = 0
        obj.reads = 0
        return obj

    def flush(self) -> None:
        """Push the registers to the file (the owner does it on every write)."""
        if self._mm is not None:
            self._mm.flush()

    # -- watchdog ---------------------------------------------------------------------------------
    def _outputs_reset_allowed(self) -> bool:
        s = self.state
        if not s["q8"]:
            return True
        return bool(np.any(s["ao_exp_set"])) and bool(np.any(s["dio_exp"] == DigitalState.TRISTATE))

    def _overdue(self, now: int) -> bool:
        s = self.state
        return bool(s["wd_running"]) and not s["wd_expired"] and now > int(s["wd_deadline_ns"])

    def check_watchdog(self) -> bool:
        """Latch expiry if the timer ran out (the card does this by itself); True when expired."""
        s = self.state
        now = self.clock.now_ns()
        s["clock_ns"] = now
        if self._overdue(now):
            s["wd_expired"] = 1
            s["wd_expirations"] += 1
            if self._outputs_reset_allowed():
                set_ = s["ao_exp_set"].astype(bool)
                s["ao"][set_] = s["ao_exp"][set_]
                tri = s["dio_exp"] == DigitalState.TRISTATE
                s["dio_tristate"][tri] = 1
                lo = s["dio_exp"] == DigitalState.LOW
                hi = s["dio_exp"] == DigitalState.HIGH
                s["dio_out"][lo] = 0
                s["dio_out"][hi] = 1
                self._levels()
            self.flush()
        return bool(s["wd_expired"])

    def effective_analog_outputs(self) -> np.ndarray:
        """Analog output volts as the hardware drives them now, the watchdog's verdict included."""
        s = self.state
        ao = np.array(s["ao"], dtype=float)
        if (s["wd_expired"] or self._overdue(self.clock.now_ns())) and self._outputs_reset_allowed():
            set_ = s["ao_exp_set"].astype(bool)
            ao[set_] = s["ao_exp"][set_]
        return ao

    def effective_digital_levels(self) -> np.ndarray:
        """Digital line levels now (tristated or input lines read high: pulled up)."""
        s = self.state
        lv = np.array(s["dio_level"], dtype=int)
        if (s["wd_expired"] or self._overdue(self.clock.now_ns())) and self._outputs_reset_allowed():
            lv[s["dio_exp"] == DigitalState.TRISTATE] = 1
        return lv

    def watchdog_expired_now(self) -> bool:
        """Whether the watchdog has expired (or is overdue), judged from the registers and the clock."""
        s = self.state
        return bool(s["wd_expired"]) or self._overdue(self.clock.now_ns())

    def _levels(self) -> None:
        """Line levels: an output that is not tristated drives its value; anything else reads high (pull-up)."""
        s = self.state
        driven = (s["dio_tristate"] == 0) & (s["dio_dir"] == 1)
        s["dio_level"] = np.where(driven, s["dio_out"], 1)

    def step_plant(self) -> None:
        """Bring the plant (and so the inputs) to the clock's current time."""
        if self.plant is not None:
            self.plant.step(self, self.clock.now_ns())


def _view(buf: Any, kind: str, n: int, name: str, writable: bool = False) -> np.ndarray:
    """A numpy view of a caller's buffer after the HIL buffer rules (element type, length, writability)."""
    if buf is None:
        raise HILError(-QERR_BUFFER_IS_NULL)
    if isinstance(buf, (list, tuple)):
        codes = {
            "u32": "array('I')",
            "f64": "array('d')",
            "i32": "array('i')",
            "bool": "array('b')",
            "i32e": "array('i')",
        }
        raise TypeError(
            f"{name}: HIL buffers are caller-allocated arrays ({codes[kind]} or a numpy array), "
            f"not a {type(buf).__name__}"
        )
    try:
        mv = memoryview(buf)
    except TypeError:
        raise TypeError(f"{name}: expected a buffer (array.array or numpy array), got {type(buf).__name__}") from None
    fmt = mv.format.lstrip("@=<")
    ok = {
        "u32": mv.itemsize == 4 and fmt in ("I", "i", "L", "l"),
        "i32": mv.itemsize == 4 and fmt in ("i", "l"),
        "i32e": mv.itemsize == 4 and fmt in ("i", "l", "I", "L"),
        "f64": mv.itemsize == 8 and fmt == "d",
        "bool": mv.itemsize == 1 and fmt in ("b", "B", "?", "c"),
    }[kind]
    if not ok:
        want = {
            "u32": "32-bit integers ('I')",
            "i32": "signed 32-bit integers ('i')",
            "i32e": "32-bit integers",
            "f64": "doubles ('d')",
            "bool": "bytes ('b')",
        }[kind]
        raise TypeError(f"{name}: buffer of element type {mv.format!r} (size {mv.itemsize}); expected {want}")
    if mv.ndim != 1 or mv.shape[0] < n:
        raise ValueError(f"{name}: buffer holds {mv.shape[0] if mv.ndim == 1 else mv.shape} elements, need {n}")
    if writable and mv.readonly:
        raise ValueError(f"{name}: buffer is read-only; the HIL fills it in place")
    return np.asarray(mv)


def _quantise(v: np.ndarray, lo: np.ndarray, hi: np.ndarray, bits: int = 16) -> np.ndarray:
    """Clip to the range and round to the converter's 2^bits codes (LSB = span / 2^bits, 0 V exact on
    a bipolar range, top code = hi - LSB); NaN stays NaN (a fault injected upstream)."""
    lsb = (hi - lo) / 2**bits
    code = np.clip(np.round((v - lo) / lsb), 0, 2**bits - 1)
    return np.where(np.isnan(v), np.nan, lo + code * lsb)


class FakeHIL:
    """Stand-in for ``quanser.hardware.HIL`` (same method names and signatures).

    Opened cards come from the class's ``_cards`` registry; use
    :func:`fake_quanser` to make a module with a registry.

    Parameters
    ----------
    card_type : str, optional
        The card type (``"q8_usb"``, ``"q8"``) of the registered card to
        open at once; with neither argument the HIL is created closed
        (open it with :meth:`open`).
    card_identifier : str, optional
        The card identifier (``"0"``) of that card.

    Raises
    ------
    HILError
        No card is registered under ``(card_type, card_identifier)``, or it
        is already open.
    """

    INFINITE = -1
    _cards: dict[tuple[str, str], FakeCard] = {}

    def __init__(self, card_type: str | None = None, card_identifier: str | None = None) -> None:
        self._card: FakeCard | None = None
        if card_type is not None or card_identifier is not None:
            self.open(card_type, card_identifier)

    # -- life cycle -------------------------------------------------------------------------------
    def open(self, card_type: str | None, card_identifier: str | None) -> None:
        """Open the fake card registered as (card_type, card_identifier)."""
        self.close()
        card = self._cards.get((str(card_type), str(card_identifier)))
        if card is None:
            raise HILError(-QERR_BOARD_NOT_FOUND)
        if card.open_count:
            raise HILError(-QERR_BOARD_IN_USE)
        card.open_count += 1
        self._card = card

    def close(self) -> None:
        """Close the card (tasks are stopped; the watchdog keeps running, as on the hardware)."""
        if self._card is None:
            return
        for t in self._card.tasks:
            t.running = False
        self._card.open_count -= 1
        self._card.flush()
        self._card = None

    @classmethod
    def close_all(cls) -> None:
        """Close every card opened through this class."""
        for card in cls._cards.values():
            card.open_count = 0
            for t in card.tasks:
                t.running = False

    def is_valid(self) -> bool:
        """Whether the card is open."""
        return self._card is not None

    def _c(self, io: bool = True) -> FakeCard:
        if self._card is None:
            raise HILError(-QERR_INVALID_BOARD_HANDLE)
        card = self._card
        if io and card.check_watchdog():
            raise HILError(-QERR_FAKE_WATCHDOG_EXPIRED)
        return card

    @staticmethod
    def _chan(ch: Any, n: int, limit: int, code: int, name: str) -> list[int]:
        if n == 0:
            return []
        idx = [int(c) for c in _view(ch, "u32", n, name)[:n]]
        if any(c < 0 or c >= limit for c in idx):
            raise HILError(-code)
        return idx

    # -- configuration ----------------------------------------------------------------------------
    def set_card_specific_options(self, options: str, size: int) -> None:
        """Card options string (``update_rate=fast`` allows 8 kHz on the Q8-USB)."""
        self._c(io=False).options = str(options)[: int(size)]

    def set_analog_input_ranges(self, channels: Any, num_channels: int, minima: Any, maxima: Any) -> None:
        """Input ranges in V."""
        card = self._c()
        idx = self._chan(channels, num_channels, N_AI, QERR_INVALID_ANALOG_INPUT_CHANNEL, "channels")
        card.state["ai_min"][idx] = _view(minima, "f64", num_channels, "minima")[:num_channels]
        card.state["ai_max"][idx] = _view(maxima, "f64", num_channels, "maxima")[:num_channels]

    def set_analog_output_ranges(self, channels: Any, num_channels: int, minima: Any, maxima: Any) -> None:
        """Output ranges in V (at most +-10 V)."""
        card = self._c()
        idx = self._chan(channels, num_channels, N_AO, QERR_INVALID_ANALOG_OUTPUT_CHANNEL, "channels")
        lo = _view(minima, "f64", num_channels, "minima")[:num_channels]
        hi = _view(maxima, "f64", num_channels, "maxima")[:num_channels]
        if np.any(lo < -10.0) or np.any(hi > 10.0) or np.any(lo >= hi):
            raise HILError(-QERR_INVALID_ANALOG_OUTPUT_RANGE)
        card.state["ao_min"][idx] = lo
        card.state["ao_max"][idx] = hi

    def set_encoder_quadrature_mode(self, channels: Any, num_channels: int, modes: Any) -> None:
        """Quadrature mode per encoder channel."""
        card = self._c()
        idx = self._chan(channels, num_channels, N_ENC, QERR_INVALID_ENCODER_INPUT_CHANNEL, "channels")
        card.state["enc_mode"][idx] = _view(modes, "i32e", num_channels, "modes")[:num_channels]

    def set_encoder_filter_frequency(self, channels: Any, num_channels: int, frequencies: Any) -> None:
        """Accepted and ignored (the fake has no edge filter)."""
        self._c()
        self._chan(channels, num_channels, N_ENC, QERR_INVALID_ENCODER_INPUT_CHANNEL, "channels")
        _view(frequencies, "f64", num_channels, "frequencies")

    def set_digital_directions(
        self, input_channels: Any, num_input_channels: int, output_channels: Any, num_output_channels: int
    ) -> None:
        """Make lines inputs or outputs (an output starts low)."""
        card = self._c()
        ins = self._chan(input_channels, num_input_channels, N_DIO, QERR_INVALID_DIGITAL_INPUT_CHANNEL, "inputs")
        outs = self._chan(output_channels, num_output_channels, N_DIO, QERR_INVALID_DIGITAL_OUTPUT_CHANNEL, "outputs")
        card.state["dio_dir"][ins] = 0
        card.state["dio_dir"][outs] = 1
        card.state["dio_out"][outs] = 0
        card._levels()
        card.flush()

    def set_encoder_counts(self, channels: Any, num_channels: int, counts: Any) -> None:
        """Load the encoder counters."""
        card = self._c()
        card.step_plant()
        idx = self._chan(channels, num_channels, N_ENC, QERR_INVALID_ENCODER_INPUT_CHANNEL, "channels")
        card.state["enc"][idx] = _view(counts, "i32", num_channels, "counts")[:num_channels]

    # -- immediate I/O ----------------------------------------------------------------------------
    def _sample_inputs(self, card: FakeCard) -> None:
        card.step_plant()
        card.reads += 1

    def read_analog(self, channels: Any, num_channels: int, buffer: Any) -> None:
        """Read analog inputs (V, 16-bit, clipped to the range) into ``buffer``."""
        card = self._c()
        idx = self._chan(channels, num_channels, N_AI, QERR_INVALID_ANALOG_INPUT_CHANNEL, "channels")
        out = _view(buffer, "f64", num_channels, "buffer", writable=True)
        self._sample_inputs(card)
        self._fill_analog(card, idx, out)

    @staticmethod
    def _fill_analog(card: FakeCard, idx: list[int], out: np.ndarray) -> None:
        s = card.state
        out[: len(idx)] = _quantise(s["ai"][idx], s["ai_min"][idx], s["ai_max"][idx])

    @staticmethod
    def _fill_encoder(card: FakeCard, idx: list[int], out: np.ndarray) -> None:
        c = card.state["enc"][idx].astype(np.int64)
        out[: len(idx)] = ((c + 2**31) % 2**32) - 2**31

    def read_encoder(self, channels: Any, num_channels: int, buffer: Any) -> None:
        """Read encoder counters (int32, wrapping) into ``buffer``."""
        card = self._c()
        idx = self._chan(channels, num_channels, N_ENC, QERR_INVALID_ENCODER_INPUT_CHANNEL, "channels")
        out = _view(buffer, "i32", num_channels, "buffer", writable=True)
        self._sample_inputs(card)
        self._fill_encoder(card, idx, out)

    def read_digital(self, channels: Any, num_channels: int, buffer: Any) -> None:
        """Read digital line levels (input or tristated lines read high)."""
        card = self._c()
        idx = self._chan(channels, num_channels, N_DIO, QERR_INVALID_DIGITAL_INPUT_CHANNEL, "channels")
        out = _view(buffer, "bool", num_channels, "buffer", writable=True)
        out[:num_channels] = card.state["dio_level"][idx]

    def write_analog(self, channels: Any, num_channels: int, buffer: Any) -> None:
        """Write analog outputs (V, clipped to the range, 16-bit)."""
        self._c().step_plant()  # the old outputs held until now
        self._write_analog(channels, num_channels, buffer)

    def _write_analog(self, channels: Any, num_channels: int, buffer: Any) -> None:
        card = self._c()
        idx = self._chan(channels, num_channels, N_AO, QERR_INVALID_ANALOG_OUTPUT_CHANNEL, "channels")
        v = _view(buffer, "f64", num_channels, "buffer")[:num_channels]
        s = card.state
        q = _quantise(np.asarray(v, float), s["ao_min"][idx], s["ao_max"][idx])
        s["ao"][idx] = np.where(np.isnan(q), 0.0, q)
        card.flush()

    def write_digital(self, channels: Any, num_channels: int, buffer: Any) -> None:
        """Write digital outputs (lines must be outputs)."""
        self._c().step_plant()
        self._write_digital(channels, num_channels, buffer)

    def _write_digital(self, channels: Any, num_channels: int, buffer: Any) -> None:
        card = self._c()
        idx = self._chan(channels, num_channels, N_DIO, QERR_INVALID_DIGITAL_OUTPUT_CHANNEL, "channels")
        if any(not card.state["dio_dir"][i] for i in idx):
            raise HILError(-QERR_INVALID_DIGITAL_OUTPUT_CHANNEL)
        v = _view(buffer, "bool", num_channels, "buffer")[:num_channels]
        card.state["dio_out"][idx] = np.asarray(v, dtype=np.uint8) != 0
        card._levels()
        card.flush()

    def read(
        self,
        analog_channels: Any,
        num_analog_channels: int,
        encoder_channels: Any,
        num_encoder_channels: int,
        digital_channels: Any,
        num_digital_channels: int,
        other_channels: Any,
        num_other_channels: int,
        analog_buffer: Any,
        encoder_buffer: Any,
        digital_buffer: Any,
        other_buffer: Any,
    ) -> None:
        """Combined immediate read (other channels are not supported by the fake)."""
        if num_other_channels:
            raise HILError(-QERR_FUNCTION_NOT_SUPPORTED)
        if num_analog_channels:
            self.read_analog(analog_channels, num_analog_channels, analog_buffer)
        if num_encoder_channels:
            self.read_encoder(encoder_channels, num_encoder_channels, encoder_buffer)
        if num_digital_channels:
            self.read_digital(digital_channels, num_digital_channels, digital_buffer)

    def write(
        self,
        analog_channels: Any,
        num_analog_channels: int,
        pwm_channels: Any,
        num_pwm_channels: int,
        digital_channels: Any,
        num_digital_channels: int,
        other_channels: Any,
        num_other_channels: int,
        analog_buffer: Any,
        pwm_buffer: Any,
        digital_buffer: Any,
        other_buffer: Any,
    ) -> None:
        """Combined immediate write (no PWM or other channels in the fake)."""
        if num_pwm_channels or num_other_channels:
            raise HILError(-QERR_FUNCTION_NOT_SUPPORTED)
        self._c().step_plant()  # the old outputs held until now, then both change at once
        if num_analog_channels:
            self._write_analog(analog_channels, num_analog_channels, analog_buffer)
        if num_digital_channels:
            self._write_digital(digital_channels, num_digital_channels, digital_buffer)

    def read_analog_write_analog(
        self,
        input_channels: Any,
        num_input_channels: int,
        output_channels: Any,
        num_output_channels: int,
        input_buffer: Any,
        output_buffer: Any,
    ) -> None:
        """Read analog inputs, then write analog outputs, in one call."""
        self.read_analog(input_channels, num_input_channels, input_buffer)
        self.write_analog(output_channels, num_output_channels, output_buffer)

    def read_write(
        self,
        analog_input_channels: Any,
        num_analog_input_channels: int,
        encoder_input_channels: Any,
        num_encoder_input_channels: int,
        digital_input_lines: Any,
        num_digital_input_lines: int,
        other_input_channels: Any,
        num_other_input_channels: int,
        analog_output_channels: Any,
        num_analog_output_channels: int,
        pwm_output_channels: Any,
        num_pwm_output_channels: int,
        digital_output_lines: Any,
        num_digital_output_lines: int,
        other_output_channels: Any,
        num_other_output_channels: int,
        analog_input_buffer: Any,
        encoder_input_buffer: Any,
        digital_input_buffer: Any,
        other_input_buffer: Any,
        analog_output_buffer: Any,
        pwm_output_buffer: Any,
        digital_output_buffer: Any,
        other_output_buffer: Any,
    ) -> None:
        """Combined read then write."""
        self.read(
            analog_input_channels,
            num_analog_input_channels,
            encoder_input_channels,
            num_encoder_input_channels,
            digital_input_lines,
            num_digital_input_lines,
            other_input_channels,
            num_other_input_channels,
            analog_input_buffer,
            encoder_input_buffer,
            digital_input_buffer,
            other_input_buffer,
        )
        self.write(
            analog_output_channels,
            num_analog_output_channels,
            pwm_output_channels,
            num_pwm_output_channels,
            digital_output_lines,
            num_digital_output_lines,
            other_output_channels,
            num_other_output_channels,
            analog_output_buffer,
            pwm_output_buffer,
            digital_output_buffer,
            other_output_buffer,
        )

    # -- hardware-clocked tasks -------------------------------------------------------------------
    def task_create_reader(
        self,
        samples_in_buffer: int,
        analog_channels: Any,
        num_analog_channels: int,
        encoder_channels: Any,
        num_encoder_channels: int,
        digital_channels: Any,
        num_digital_channels: int,
        other_channels: Any,
        num_other_channels: int,
    ) -> _Task:
        """A reader task over analog, encoder and digital inputs."""
        card = self._c()
        if samples_in_buffer < 1:
            raise HILError(-QERR_INVALID_NUMBER_OF_SAMPLES_IN_BUFFER)
        if num_other_channels:
            raise HILError(-QERR_FUNCTION_NOT_SUPPORTED)
        task = _Task(
            int(samples_in_buffer),
            self._chan(analog_channels, num_analog_channels, N_AI, QERR_INVALID_ANALOG_INPUT_CHANNEL, "analog"),
            self._chan(encoder_channels, num_encoder_channels, N_ENC, QERR_INVALID_ENCODER_INPUT_CHANNEL, "encoder"),
            self._chan(digital_channels, num_digital_channels, N_DIO, QERR_INVALID_DIGITAL_INPUT_CHANNEL, "digital"),
        )
        card.tasks.append(task)
        return task

    def task_create_analog_reader(self, samples_in_buffer: int, channels: Any, num_channels: int) -> _Task:
        """A reader task over analog inputs."""
        return self.task_create_reader(samples_in_buffer, channels, num_channels, None, 0, None, 0, None, 0)

    def task_create_encoder_reader(self, samples_in_buffer: int, channels: Any, num_channels: int) -> _Task:
        """A reader task over encoder inputs."""
        return self.task_create_reader(samples_in_buffer, None, 0, channels, num_channels, None, 0, None, 0)

    def _task(self, task: Any) -> _Task:
        card = self._c(io=False)
        if not isinstance(task, _Task) or task.deleted or task not in card.tasks:
            raise HILError(-QERR_INVALID_TASK_HANDLE)
        return task

    def task_start(self, task: Any, clock: int, frequency: float, num_samples: int) -> None:
        """Start sampling at ``frequency`` Hz on ``clock`` (``num_samples`` or ``INFINITE``)."""
        t = self._task(task)
        card = self._c()
        if clock not in (Clock.HARDWARE_CLOCK_0, Clock.HARDWARE_CLOCK_1, Clock.HARDWARE_CLOCK_2, Clock.SYSTEM_CLOCK_1):
            raise HILError(-QERR_CLOCK_NOT_SUPPORTED)
        limit = 8000.0 if "update_rate=fast" in card.options else 1000.0
        if card.state["q8"] and clock >= 0 and frequency > limit:
            raise HILError(-QERR_CLOCK_FREQUENCY_TOO_HIGH)
        t.period = round(1e9 / float(frequency))
        t.t0 = card.clock.now_ns()
        t.consumed = 0
        t.total = int(num_samples)
        t.running = True
        t.overflowed = False

    def task_read(
        self,
        task: Any,
        num_samples: int,
        analog_buffer: Any,
        encoder_buffer: Any,
        digital_buffer: Any,
        other_buffer: Any,
    ) -> int:
        """Block until ``num_samples`` more samples exist and copy them out (oldest first); returns the count."""
        t = self._task(task)
        card = self._c()
        if num_samples > t.samples_in_buffer:
            raise HILError(-QERR_TOO_MANY_SAMPLES_FOR_BUFFER)
        na, ne, nd = len(t.a_ch), len(t.e_ch), len(t.d_ch)
        a = _view(analog_buffer, "f64", na * num_samples, "analog_buffer", writable=True) if na else None
        e = _view(encoder_buffer, "i32", ne * num_samples, "encoder_buffer", writable=True) if ne else None
        d = _view(digital_buffer, "bool", nd * num_samples, "digital_buffer", writable=True) if nd else None
        if not t.running:
            return 0
        if t.total >= 0 and t.consumed >= t.total:
            return 0
        available = (card.clock.now_ns() - t.t0) // t.period + 1
        if t.overflowed or available - t.consumed > t.samples_in_buffer:
            t.overflowed = True
            raise HILError(-QERR_BUFFER_OVERFLOW)
        for m in range(num_samples):
            i = t.consumed
            card.clock.wait_until(t.t0 + i * t.period)
            if card.check_watchdog():
                raise HILError(-QERR_FAKE_WATCHDOG_EXPIRED)
            # the sample is taken at its own instant: the plant is stepped to that time
            if card.plant is not None:
                card.plant.step(card, t.t0 + i * t.period)
            card.reads += 1
            if a is not None:
                self._fill_analog(card, t.a_ch, a[m * na : (m + 1) * na])
            if e is not None:
                self._fill_encoder(card, t.e_ch, e[m * ne : (m + 1) * ne])
            if d is not None:
                d[m * nd : (m + 1) * nd] = card.state["dio_level"][t.d_ch]
            t.consumed += 1
        return num_samples

    def task_read_encoder(self, task: Any, num_samples: int, buffer: Any) -> int:
        """``task_read`` for an encoder reader."""
        return self.task_read(task, num_samples, None, buffer, None, None)

    def task_read_analog(self, task: Any, num_samples: int, buffer: Any) -> int:
        """``task_read`` for an analog reader."""
        return self.task_read(task, num_samples, buffer, None, None, None)

    def task_stop(self, task: Any) -> None:
        """Stop sampling."""
        self._task(task).running = False

    def task_delete(self, task: Any) -> None:
        """Delete a task."""
        t = self._task(task)
        t.running = False
        t.deleted = True
        self._c(io=False).tasks.remove(t)

    # -- watchdog ---------------------------------------------------------------------------------
    def watchdog_set_analog_expiration_state(self, channels: Any, num_channels: int, voltages: Any) -> None:
        """Volts the outputs go to on expiry (Q8 series: 0 V only)."""
        card = self._c()
        idx = self._chan(channels, num_channels, N_AO, QERR_INVALID_ANALOG_OUTPUT_CHANNEL, "channels")
        v = _view(voltages, "f64", num_channels, "voltages")[:num_channels]
        if card.state["q8"] and np.any(v != 0.0):
            raise HILError(-QERR_INVALID_ANALOG_OUTPUT_RANGE)
        card.state["ao_exp"][idx] = v
        card.state["ao_exp_set"][idx] = 1
        card.flush()

    def watchdog_set_digital_expiration_state(self, channels: Any, num_channels: int, states: Any) -> None:
        """``DigitalState`` per line on expiry."""
        card = self._c()
        idx = self._chan(channels, num_channels, N_DIO, QERR_INVALID_DIGITAL_OUTPUT_CHANNEL, "channels")
        st = _view(states, "i32e", num_channels, "states")[:num_channels]
        for i, v in zip(idx, st):
            if int(v) != DigitalState.NO_CHANGE:
                card.state["dio_exp"][i] = int(v)
        card.flush()

    def watchdog_start(self, timeout: float) -> None:
        """Start the watchdog with ``timeout`` seconds."""
        card = self._c()
        s = card.state
        s["wd_timeout_ns"] = round(float(timeout) * 1e9)
        s["wd_deadline_ns"] = card.clock.now_ns() + int(s["wd_timeout_ns"])
        s["wd_running"] = 1
        card.flush()

    def watchdog_reload(self) -> bool:
        """Restart the timer; False when it had already expired."""
        card = self._c(io=False)
        if card.check_watchdog():
            return False
        s = card.state
        if s["wd_running"]:
            s["wd_deadline_ns"] = card.clock.now_ns() + int(s["wd_timeout_ns"])
        return True

    def watchdog_is_expired(self) -> bool:
        """Whether the watchdog has expired."""
        return self._c(io=False).check_watchdog()

    def watchdog_clear(self) -> None:
        """Leave the protected state: access allowed again, digital outputs restored, timer stopped."""
        card = self._c(io=False)
        s = card.state
        s["wd_expired"] = 0
        s["wd_running"] = 0
        s["dio_tristate"] = 0
        card._levels()
        card.flush()

    def watchdog_stop(self) -> None:
        """Stop the timer (an expiry already latched stays until ``watchdog_clear``)."""
        card = self._c(io=False)
        card.check_watchdog()
        card.state["wd_running"] = 0
        card.flush()


def fake_quanser(*cards: tuple[str, str, FakeCard] | FakeCard) -> types.SimpleNamespace:
    """A stand-in for the ``quanser.hardware`` module whose ``HIL`` opens ``cards``.

    Each card is registered as ``(card.card_type, "0")`` or, given as a
    tuple, ``(card_type, card_identifier, card)``.
    """
    registry: dict[tuple[str, str], FakeCard] = {}
    for c in cards:
        if isinstance(c, FakeCard):
            registry[(c.card_type, "0")] = c
        else:
            registry[(str(c[0]), str(c[1]))] = c[2]
    hil = type("HIL", (FakeHIL,), {"_cards": registry, "__doc__": FakeHIL.__doc__})
    return types.SimpleNamespace(
        HIL=hil,
        HILError=HILError,
        Clock=Clock,
        DigitalState=DigitalState,
        EncoderQuadratureMode=EncoderQuadratureMode,
        cards=registry,
    )
