"""I/O conversions between the card's volts and counts and the diagram's SI units.

* :func:`load_calibration` reads an ATI ``.cal`` file (the ``<UserAxis>``
  rows form the 6x6 matrix, units from the ``<Calibration>`` element).
* :class:`FTInput`: six gauge voltages -> force (and torque) in the robot
  frame: ``F = R C (V - V_bias)``, unit conversion to N and N m, optional
  first-order low-pass, saturation, NaN and frozen-ADC detection, tare
  allowed only while the robot is verified at rest.
* :class:`EncoderInput`: 32-bit counter values -> joint motion since the
  start (m, rad), unwrapping the counter's wrap-around.
* :class:`SpeedOutput`: joint speed -> drive command volts with the drive
  scaling of :mod:`shad_blocks.shad.params` (``TRANSMISSION``,
  ``RATED_SPEED``, ``VOLTS_AT_RATED``), clamped to +-10 V, and the drive
  enable line (high = disabled, so an unpowered or tristated line stops the drives).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shad_blocks.shad import params as P

__all__ = [
    "ATICalibration",
    "EncoderInput",
    "FTInput",
    "SpeedOutput",
    "TareRefused",
    "load_calibration",
    "parse_calibration",
]

AXES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
#: factors to N
FORCE_UNITS = {
    "N": 1.0,
    "kN": 1000.0,
    "lbf": 4.4482216152605,
    "klbf": 4448.2216152605,
    "kgf": 9.80665,
    "gf": 9.80665e-3,
}
#: factors to N m
TORQUE_UNITS = {
    "N-m": 1.0,
    "Nm": 1.0,
    "N-mm": 1e-3,
    "Nmm": 1e-3,
    "kN-m": 1000.0,
    "lbf-in": 0.1129848290276167,
    "lbf-ft": 1.3558179483314004,
    "kgf-cm": 0.0980665,
    "kgf-m": 9.80665,
    "gf-cm": 9.80665e-5,
    "ozf-in": 0.00706155181422604,
}


class TareRefused(RuntimeError):
    """Raised when a tare is asked for while the robot is not verified at rest."""


@dataclass(frozen=True)
class ATICalibration:
    """An ATI F/T calibration: ``[F; T] = matrix @ gauge_volts`` in ``force_units``/``torque_units``.

    Attributes
    ----------
    matrix : ndarray, shape (6, 6)
        Rows Fx, Fy, Fz, Tx, Ty, Tz (the file's ``UserAxis`` rows).
    force_units, torque_units : str
        Units of the file (e.g. ``"N"``, ``"N-mm"``).
    max : ndarray, shape (6,)
        Rated range per axis in the file's units (``max`` attributes; NaN if absent).
    serial, body_style : str
        Identification from ``<FTSensor>``.
    output_range : float
        Gauge output span in V (``OutputRange``, 20 = +-10 V for bipolar outputs).
    """

    matrix: np.ndarray
    force_units: str = "N"
    torque_units: str = "N-m"
    max: np.ndarray = field(default_factory=lambda: np.full(6, np.nan))
    serial: str = ""
    body_style: str = ""
    output_range: float = 20.0

    @property
    def si_matrix(self) -> np.ndarray:
        """The matrix scaled to N (rows 0-2) and N m (rows 3-5)."""
        f = FORCE_UNITS[self.force_units]
        t = TORQUE_UNITS[self.torque_units]
        return self.matrix * np.array([f, f, f, t, t, t])[:, None]

    @property
    def force_max_n(self) -> np.ndarray:
        """Rated force range per axis in N, shape (3,)."""
        return self.max[:3] * FORCE_UNITS[self.force_units]


def parse_calibration(text: str, source: str = "<string>") -> ATICalibration:
    """Parse the XML text of an ATI ``.cal`` file (see :func:`load_calibration`).

    Parameters
    ----------
    text : str
        The XML: an ``<FTSensor>`` root holding a ``<Calibration>`` (or a
        bare ``<Calibration>``), with the six ``<UserAxis Name="Fx"
        values="...">`` .. ``Tz`` rows of six numbers each.
    source : str
        Where the text comes from, prefixed to the error messages.

    Returns
    -------
    ATICalibration
        The matrix, the file's force and torque units, the rated ranges
        (``max``; NaN when absent), the serial number and body style (when
        the root is ``<FTSensor>``) and the output range (V, default 20).

    Raises
    ------
    ValueError
        Invalid XML, no ``<Calibration>``, a missing or malformed
        ``<UserAxis>`` row, unknown units, or a non-finite matrix.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"{source}: not a valid ATI calibration XML file: {exc}") from None
    cal = root if root.tag == "Calibration" else root.find("Calibration")
    if cal is None:
        raise ValueError(f"{source}: no <Calibration> element")
    rows: dict[str, list[float]] = {}
    maxima: dict[str, float] = {}
    for el in cal.findall("UserAxis"):
        name = el.get("Name", "")
        try:
            vals = [float(v) for v in el.get("values", "").split()]
        except ValueError:
            raise ValueError(f"{source}: UserAxis {name!r} has non-numeric values") from None
        if len(vals) != 6:
            raise ValueError(f"{source}: UserAxis {name!r} has {len(vals)} values, expected 6")
        rows[name] = vals
        if el.get("max") is not None:
            maxima[name] = float(el.get("max", "nan"))
    missing = [a for a in AXES if a not in rows]
    if missing:
        raise ValueError(f"{source}: missing <UserAxis> rows {missing} (found {sorted(rows)})")
    fu = cal.get("ForceUnits", "N")
    tu = cal.get("TorqueUnits", "N-m")
    if fu not in FORCE_UNITS:
        raise ValueError(f"{source}: unknown ForceUnits {fu!r} (known: {sorted(FORCE_UNITS)})")
    if tu not in TORQUE_UNITS:
        raise ValueError(f"{source}: unknown TorqueUnits {tu!r} (known: {sorted(TORQUE_UNITS)})")
    matrix = np.array([rows[a] for a in AXES])
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{source}: the calibration matrix contains NaN or inf")
    sensor = root if root.tag == "FTSensor" else None
    return ATICalibration(
        matrix=matrix,
        force_units=fu,
        torque_units=tu,
        max=np.array([maxima.get(a, np.nan) for a in AXES]),
        serial=sensor.get("Serial", "") if sensor is not None else "",
        body_style=sensor.get("BodyStyle", "") if sensor is not None else "",
        output_range=float(cal.get("OutputRange", "20")),
    )


def load_calibration(path: str | Path) -> ATICalibration:
    """Read the sensor's ``.cal`` file (``<UserAxis Name="Fx" values="...">`` rows, units from the file).

    Parameters
    ----------
    path : str or pathlib.Path
        The ATI calibration file (UTF-8, with or without a byte-order mark).

    Returns
    -------
    ATICalibration
        As :func:`parse_calibration`.

    Raises
    ------
    OSError
        The file cannot be read.
    ValueError
        The file is not a valid calibration (see :func:`parse_calibration`).
    """
    p = Path(path)
    return parse_calibration(p.read_text(encoding="utf-8-sig"), str(p))


def _lowpass_alpha(cutoff_hz: float, dt: float) -> float:
    """Pole-matched first-order low-pass coefficient, as :class:`shad_blocks.shad.FTSensor`."""
    return 1.0 if cutoff_hz <= 0 else -math.expm1(-2.0 * math.pi * cutoff_hz * dt)


class FTInput:
    """Gauge voltages of the ATI sensor -> force in the robot frame (N).

    Per sample: ``wrench = C_si (V - V_bias)`` (N, N m), ``F = R wrench[:3]``
    (``R`` the sensor-to-robot rotation, with any sign flip of the mounting),
    then a first-order low-pass of ``cutoff`` Hz (0 = none).

    Flags per sample:

    * ``saturated`` (3,): ``|F_i| >= saturation_fraction * ranges_i`` (the
      Nano25's 125/125/500 N by default), or any gauge within 2 % of its
      +-``rail`` (then all three are flagged: the matrix mixes every gauge);
    * ``finite``: every gauge voltage is a number;
    * ``stale``: the six raw voltages were bit-identical for ``frozen_samples``
      samples in a row. A live 16-bit converter on a strain-gauge bridge
      always shows LSB noise, so a frozen reading is a dead converter,
      cable or driver.

    Parameters
    ----------
    calibration : ATICalibration
        From :func:`load_calibration`.
    rotation : array_like, shape (3, 3)
        Sensor frame -> robot frame (default identity). Set its signs so that
        ``f_meas`` follows the diagram's convention (``F_S = FT_SIGN * F_human``).
    ranges : array_like, shape (3,)
        Force ranges in N (default :data:`shad_blocks.shad.params.FT_RANGES`).
    saturation_fraction : float
        Fraction of the range flagged as saturated (default 0.95).
    cutoff : float
        Low-pass cutoff in Hz (0 = none).
    dt : float
        Sample period in s.
    frozen_samples : int
        Identical raw readings in a row that make a sample stale.
    rail : float
        Rail of the gauge outputs in V (default 10: +-10 V). A gauge at 98 %
        of it or more flags the sample saturated and refuses a tare.
    """

    def __init__(
        self,
        calibration: ATICalibration,
        rotation: Any = None,
        ranges: Any = P.FT_RANGES,
        saturation_fraction: float = 0.95,
        cutoff: float = 0.0,
        dt: float = 1e-3,
        frozen_samples: int = 25,
        rail: float = 10.0,
    ) -> None:
        self.cal = calibration
        self.C = calibration.si_matrix
        self._C_inv = np.linalg.inv(self.C)
        self.R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
        self.ranges = np.broadcast_to(np.asarray(ranges, dtype=float), (3,)).copy()
        self.sat_level = saturation_fraction * self.ranges
        self.rail = 0.98 * rail
        self.alpha = _lowpass_alpha(cutoff, dt)
        self.frozen_samples = int(frozen_samples)
        self.bias = np.zeros(6)
        self._y: np.ndarray | None = None
        self._last_raw: np.ndarray | None = None
        self._same = 0
        self.torque = np.zeros(3)

    # -- tare -------------------------------------------------------------------------------------
    def tare(self, volts: Any, at_rest: bool) -> np.ndarray:
        """Set ``V_bias`` to the mean of ``volts`` (shape (n, 6)); only with the robot verified at rest.

        ``at_rest`` must come from a check the caller made (drives disabled
        and the encoders still over the same window, see
        :meth:`shad_hw.quanser.QuanserBackend.tare`). A tare taken while the
        operator pushes would bake that push into every later reading.
        """
        if not at_rest:
            raise TareRefused("F/T tare refused: the robot is not verified at rest (drives disabled, encoders still)")
        v = np.asarray(volts, dtype=float).reshape(-1, 6)
        if not np.all(np.isfinite(v)):
            raise TareRefused("F/T tare refused: the tare samples contain NaN")
        if np.any(np.abs(v) >= self.rail):
            raise TareRefused("F/T tare refused: a gauge is at its rail during the tare")
        self.bias = v.mean(axis=0)
        self._y = None
        return self.bias

    # -- per sample -------------------------------------------------------------------------------
    def convert(self, volts: Any) -> tuple[np.ndarray, np.ndarray, bool, bool]:
        """One sample: ``(f (3,) N, saturated (3,) 0/1, finite, stale)``.

        The torque (N m, robot frame, not filtered) is kept in the attribute ``torque``.
        """
        v = np.asarray(volts, dtype=float)
        finite = bool(np.all(np.isfinite(v)))
        if self._last_raw is not None and np.array_equal(v, self._last_raw):
            self._same += 1
        else:
            self._same = 0
            self._last_raw = v.copy()
        stale = self._same >= self.frozen_samples
        w = self.C @ (v - self.bias)
        f = self.R @ w[:3]
        self.torque = self.R @ w[3:]
        if self.alpha != 1.0 and finite:
            self._y = f if self._y is None else self._y + self.alpha * (f - self._y)
            f = self._y
        sat = np.abs(f) >= self.sat_level
        if finite and np.any(np.abs(v) >= self.rail):
            sat[:] = True
        return f, sat.astype(float), finite, stale

    def volts_for(self, force: Any, torque: Any = (0.0, 0.0, 0.0)) -> np.ndarray:
        """Gauge voltages that read as ``force`` (robot frame, N) and ``torque`` (N m): the inverse map, for fakes."""
        wrench = np.concatenate((self.R.T @ np.asarray(force, float), self.R.T @ np.asarray(torque, float)))
        return self._C_inv @ wrench + self.bias


class EncoderInput:
    """32-bit encoder counters -> joint motion since the start (m, rad).

    The counters are signed 32-bit and wrap; each sample's change is taken
    modulo 2^32 (``((c - c_prev + 2^31) mod 2^32) - 2^31``), which is exact
    while a joint moves less than 2^31 counts per sample. The start position
    (the counts at the first sample, or the counts after
    ``set_encoder_counts``) reads 0: ``q_enc = sign (c - c0) / counts_per_unit``,
    the same quantity as :class:`shad_blocks.shad.Encoder` outputs.

    Parameters
    ----------
    counts_per_rev : float or array_like, shape (4,)
        Counts per motor revolution (x4 quadrature included).
    transmission : array_like, shape (4,)
        Motor rad per joint unit (Table I).
    sign : array_like, shape (4,)
        +1 or -1 per channel (counting direction of the wiring).
    """

    def __init__(
        self, counts_per_rev: Any = P.ENCODER_COUNTS_PER_REV, transmission: Any = P.TRANSMISSION, sign: Any = 1.0
    ) -> None:
        cpr = np.broadcast_to(np.asarray(counts_per_rev, float), (4,))
        tr = np.broadcast_to(np.asarray(transmission, float), (4,))
        self.counts_per_unit = cpr * tr / (2.0 * math.pi)
        self.sign = np.broadcast_to(np.asarray(sign, float), (4,)).copy()
        self._prev: np.ndarray | None = None
        self._acc = np.zeros(4, dtype=np.int64)
        self.last_delta = np.zeros(4, dtype=np.int64)

    def reset(self, counts: Any | None = None) -> None:
        """Make the current (or given) counts the zero position."""
        self._prev = None if counts is None else np.asarray(counts, dtype=np.int64).copy()
        self._acc[:] = 0

    def convert(self, counts: Any) -> np.ndarray:
        """Joint motion since the start for raw counter values (shape (4,))."""
        c = np.asarray(counts, dtype=np.int64)
        if self._prev is None:
            self._prev = c.copy()
        delta = ((c - self._prev + 2**31) % 2**32) - 2**31
        self._prev = c.copy()
        self._acc += delta
        self.last_delta = delta
        return self.sign * self._acc / self.counts_per_unit

    def counts_for(self, q_enc: Any) -> np.ndarray:
        """Counter values (wrapped to int32) for joint motion ``q_enc``: the inverse map, for fakes."""
        c = np.floor(np.asarray(q_enc, float) * self.sign * self.counts_per_unit + 0.5).astype(np.int64)
        return ((c + 2**31) % 2**32) - 2**31


class SpeedOutput:
    """Joint speed commands -> drive volts, and the drive-enable line.

    ``volts = sign * w * transmission * volts_at_rated / rated_speed``,
    clamped to ``+-v_limit`` (the attribute ``saturated``, shape (4,), flags
    the channels clamped by the last :meth:`volts` call). With the defaults
    one volt asks for 0.05 m/s of s1 and 0.449 rad/s of a revolute joint
    (the :class:`shad_blocks.shad.DrivePlant` scaling). Non-finite commands
    are written as 0 V.

    Parameters
    ----------
    transmission, rated_speed, volts_at_rated, v_limit
        Drive scaling, defaults from :mod:`shad_blocks.shad.params`.
    sign : array_like, shape (4,)
        +1 or -1 per channel (drive wiring).
    offset : array_like, shape (4,)
        Volts added to null each drive's input offset (set at commissioning).
    enable_active_low : bool
        True (default): the enable line is driven low to enable; high, open
        or tristated means disabled (what a card gives after its watchdog expired).
    """

    def __init__(
        self,
        transmission: Any = P.TRANSMISSION,
        rated_speed: Any = P.RATED_SPEED,
        volts_at_rated: Any = P.VOLTS_AT_RATED,
        v_limit: float = P.V_LIMIT,
        sign: Any = 1.0,
        offset: Any = 0.0,
        enable_active_low: bool = True,
    ) -> None:
        tr = np.broadcast_to(np.asarray(transmission, float), (4,))
        self.volts_per_unit = (
            np.broadcast_to(np.asarray(volts_at_rated, float), (4,))
            * tr
            / np.broadcast_to(np.asarray(rated_speed, float), (4,))
        )
        self.sign = np.broadcast_to(np.asarray(sign, float), (4,)).copy()
        self.offset = np.broadcast_to(np.asarray(offset, float), (4,)).copy()
        self.v_limit = float(v_limit)
        self.enable_active_low = bool(enable_active_low)
        self.saturated = np.zeros(4, dtype=bool)

    def volts(self, w_cmd: Any) -> np.ndarray:
        """Command volts for joint speeds ``w_cmd`` (4,), clamped to +-v_limit."""
        w = np.asarray(w_cmd, dtype=float)
        v = self.sign * w * self.volts_per_unit + self.offset
        v = np.where(np.isfinite(v), v, 0.0)
        self.saturated = np.abs(v) > self.v_limit
        return np.clip(v, -self.v_limit, self.v_limit)

    def speed(self, volts: Any) -> np.ndarray:
        """Joint speed a drive is asked for by ``volts``: the inverse map, for fakes."""
        return (np.asarray(volts, float) - self.offset) / (self.sign * self.volts_per_unit)

    def enable_level(self, enable: bool) -> int:
        """Digital level of the enable line: 0 (low) enables when active low."""
        return (0 if enable else 1) if self.enable_active_low else (1 if enable else 0)

    def is_enabled(self, level: int) -> bool:
        """Whether a line at ``level`` enables the drives."""
        return (level == 0) if self.enable_active_low else (level == 1)
