"""Documented default values of the SHAD model and controller (SI units).

Every block of :mod:`shad_blocks.shad` takes its defaults from here, so one
table says what the simulation assumes. Values come from the paper (Tables
I-III, Sec. 4.1) where it gives them; the rest are *assumptions*, marked as
such, chosen to be plausible for the hardware and easy to change.

============================  =====================================  ============================
name                          value                                  source
============================  =====================================  ============================
``LINKS``                     (0.8, 0.7, 0.5) m                      Table II
``S1_RANGE``                  (0.0, 2.0) m                           Table II (2000 mm stroke)
``REVOLUTE_RANGE``            (-2 pi, 2 pi) rad                      assumption (not given)
``BALL_SCREW_LEAD``           0.01 m/rev                             Table I (10 mm/rev)
``GEAR_RATIO``                70                                     Table I (planetary 1:70)
``TRANSMISSION``              (2 pi/0.01 rad/m, 70, 70, 70)          Table I
``RATED_SPEED``               3000 rpm = 314.16 rad/s (motor)        assumption (NOTES.md 1)
``VOLTS_AT_RATED``            10 V                                   assumption (NOTES.md 1)
``V_LIMIT``                   10 V                                   Q8 analog output range
``SPEED_LOOP_TAU``            5 ms                                   assumption (NOTES.md 1)
``ENCODER_COUNTS_PER_REV``    10000 (2500 lines x 4)                 assumption (NOTES.md 1)
``KP``                        (10, 10, 10) 1/s                       assumption (not given)
``KQ``                        (5, 5, 5, 5) 1/s                       assumption (not given)
``GAMMA``, ``KG``, ``U``      3 1/m, 1, (1, 1, 1)                    assumption, as avoidance.py
``OBSTACLE_*``                centre (0.75, 0) m, r 0.275 m,         Sec. 4.1 (NOTES.md 3)
                              R_A 0.09 m
``X_START``                   (1.3, 0.0, 1.0) m                      Sec. 4.1; z is an assumption
``TH4_START``                 -1.0 rad                               assumption (redundancy)
``TH_I``                      start_configuration(1.3, 0, 1.0,       derived
                              th4=-1.0)
``M``, ``B``                  100 kg, 100 N s/m                      Table III, experiment 1
``FT_RANGES``                 (125, 125, 500) N                      Sec. 3.1 (ATI Nano25)
``FT_SIGN``                   -1                                     convention, see below
``FT_NOISE_STD``              (0.05, 0.05, 0.1) N                    assumption
``CMD_NOISE_STD``             5 mV rms white noise per channel       assumption (Sec. 3.2 says
                                                                     only "noise")
``CMD_HUM_AMPLITUDE``         10 mV of mains hum per channel         assumption
``CMD_HUM_FREQUENCY``         50 Hz                                  mains (Turkey)
``CMD_OFFSET``                2 mV DC offset per channel             assumption
============================  =====================================  ============================

Notes on the choices
--------------------
* **Speed mode.** The drives' embedded PI speed loop is modelled as a
  first-order lag of ``SPEED_LOOP_TAU`` on motor speed; +-``VOLTS_AT_RATED``
  commands +-``RATED_SPEED``. With these numbers one volt asks for 0.05 m/s
  of the prismatic joint and 0.449 rad/s of a revolute joint.
* **Encoders** count ``ENCODER_COUNTS_PER_REV`` per *motor* revolution, so the
  joint resolution is 1 um for s1 and 2 pi/(10000 * 70) = 8.98 urad for the
  revolute joints.
* **Gains.** ``KP = 10 1/s`` (task error time constant 0.1 s) stays well below
  the speed-loop bandwidth ``1/SPEED_LOOP_TAU = 200 rad/s``; ``KQ = 5 1/s``
  pulls a speed-command offset ``n`` back to a steady joint offset ``n / KQ``.
* **Start.** ``S1_START = 1.0 m`` puts the prismatic joint mid-stroke (the paper
  only says the height is adjusted first and then held). ``TH4_START = -1.0
  rad`` picks one of the redundant configurations reaching (1.3, 0) m; its
  segment clearances to the default obstacle are (0.290, 0.238, 0.202) m.
* **Force sign.** The admittance law is ``V_d = (F_D - F_S) / (M s + B)``
  (eq. 11). With ``FT_SIGN = -1`` the sensor reports ``F_S = -F_human`` (the
  reaction on the handle), so with ``F_D = 0`` the robot moves along the push.
"""

from __future__ import annotations

import math

from .avoidance import DEFAULT_BETA, DEFAULT_GAMMA, DEFAULT_KG, Obstacle
from .kinematics import LINKS, start_configuration

__all__ = [
    "LINKS",
    "S1_RANGE",
    "REVOLUTE_RANGE",
    "JOINT_MIN",
    "JOINT_MAX",
    "BALL_SCREW_LEAD",
    "GEAR_RATIO",
    "TRANSMISSION",
    "RATED_SPEED",
    "VOLTS_AT_RATED",
    "V_LIMIT",
    "SPEED_LOOP_TAU",
    "ENCODER_COUNTS_PER_REV",
    "KP",
    "KQ",
    "GAMMA",
    "KG",
    "BETA",
    "U",
    "OBSTACLE_CENTER",
    "OBSTACLE_RADIUS",
    "LINK_WIDTH",
    "X_START",
    "S1_START",
    "TH4_START",
    "TH_I",
    "M",
    "B",
    "TABLE_III",
    "FT_RANGES",
    "FT_SIGN",
    "FT_NOISE_STD",
    "CMD_NOISE_STD",
    "CMD_HUM_AMPLITUDE",
    "CMD_HUM_FREQUENCY",
    "CMD_OFFSET",
    "rpm",
]


def rpm(value: float) -> float:
    """Convert revolutions per minute to rad/s."""
    return value * 2.0 * math.pi / 60.0


# -- robot (Table II) ------------------------------------------------------
#: Stroke of the prismatic joint s1 in m (Table II: range 2000 mm).
S1_RANGE: tuple[float, float] = (0.0, 2.0)
#: Assumed revolute range in rad: the paper gives none; one turn either way is
#: effectively unlimited for the studied motions yet finite (set the real stops).
REVOLUTE_RANGE: tuple[float, float] = (-2.0 * math.pi, 2.0 * math.pi)
#: Lower joint limits [s1, th2, th3, th4] (m, rad).
JOINT_MIN: tuple[float, ...] = (S1_RANGE[0],) + (REVOLUTE_RANGE[0],) * 3
#: Upper joint limits [s1, th2, th3, th4] (m, rad).
JOINT_MAX: tuple[float, ...] = (S1_RANGE[1],) + (REVOLUTE_RANGE[1],) * 3

# -- actuation (Table I) -----------------------------------------------------
#: Ball-screw lead of P1 in m per motor revolution (10 mm/rev).
BALL_SCREW_LEAD: float = 0.01
#: Planetary reduction of R2..R4 (1:70).
GEAR_RATIO: float = 70.0
#: Motor angle per unit of joint motion: rad/m for s1, rad/rad for th2..th4.
TRANSMISSION: tuple[float, ...] = (2.0 * math.pi / BALL_SCREW_LEAD,) + (GEAR_RATIO,) * 3
#: Rated motor speed in rad/s (3000 rpm), reached at VOLTS_AT_RATED. Assumption.
RATED_SPEED: float = rpm(3000.0)
#: Analog command in V that asks for RATED_SPEED. Assumption.
VOLTS_AT_RATED: float = 10.0
#: Saturation of the analog command in V (Q8 outputs are +-10 V).
V_LIMIT: float = 10.0
#: Time constant in s of the drives' closed speed loop, first order. Assumption.
SPEED_LOOP_TAU: float = 0.005
#: Encoder counts per motor revolution: 2500 lines, x4 quadrature. Assumption.
ENCODER_COUNTS_PER_REV: float = 10000.0

# -- controller (Sec. 3.2-3.3) ------------------------------------------------
#: Diagonal of the task-space gain K_p in 1/s (eq. 4). Assumption.
KP: tuple[float, float, float] = (10.0, 10.0, 10.0)
#: Gains of the speed-command-noise P compensation in 1/s (Fig. 3). Assumption.
KQ: tuple[float, float, float, float] = (5.0, 5.0, 5.0, 5.0)
#: Subtask exponent rate gamma in 1/m (eq. 7b). Assumption, see avoidance.py.
GAMMA: float = DEFAULT_GAMMA
#: Subtask gain k_g (eq. 7a). Assumption, see avoidance.py.
KG: float = DEFAULT_KG
#: Soft-min sharpness in 1/m (softmin subtask only).
BETA: float = DEFAULT_BETA
#: Link weights U_i (eq. 7b). Assumption.
U: tuple[float, float, float] = (1.0, 1.0, 1.0)
#: Obstacle (the operator) centre in m, Sec. 4.1.
OBSTACLE_CENTER: tuple[float, float] = Obstacle().center
#: Obstacle radius in m: the paper's "diameter R_obs = 550 mm" (NOTES.md sec. 3).
OBSTACLE_RADIUS: float = Obstacle().radius
#: Link width R_A in m, Sec. 4.1.
LINK_WIDTH: float = Obstacle().link_width

# -- start configuration (Sec. 4.1) ---------------------------------------------
#: Height of the handle in m: mid-stroke. Assumption (the paper holds z constant).
S1_START: float = 1.0
#: Initial end-effector position in m (x, y from Sec. 4.1).
X_START: tuple[float, float, float] = (1.3, 0.0, S1_START)
#: Wrist angle choosing one of the redundant start configurations, rad.
TH4_START: float = -1.0
#: Initial joint positions th_i [s1, th2, th3, th4] reaching X_START.
TH_I: tuple[float, ...] = tuple(
    float(v) for v in start_configuration(X_START[0], X_START[1], X_START[2], th4=TH4_START)
)

# -- admittance (Sec. 3.4, Table III) -------------------------------------------
#: Admittance mass in kg (Table III, experiment 1).
M: float = 100.0
#: Admittance damping in N s/m (Table III, experiment 1).
B: float = 100.0
#: Table III: (M kg, B N s/m) of experiments 1..8.
TABLE_III: tuple[tuple[float, float], ...] = (
    (100.0, 100.0),
    (200.0, 100.0),
    (300.0, 100.0),
    (400.0, 100.0),
    (100.0, 200.0),
    (200.0, 200.0),
    (300.0, 200.0),
    (400.0, 200.0),
)

# -- sensors and noise ------------------------------------------------------------
#: F/T sensor force ranges in N (ATI Nano25: 125 N in x, y; 500 N in z).
FT_RANGES: tuple[float, float, float] = (125.0, 125.0, 500.0)
#: Sign of the sensor reading: F_S = FT_SIGN * F_human (see module notes).
FT_SIGN: float = -1.0
#: Standard deviation of the sensor noise in N. Assumption.
FT_NOISE_STD: tuple[float, float, float] = (0.05, 0.05, 0.1)
#: Rms white noise on each analog speed command, V. Assumption.
CMD_NOISE_STD: tuple[float, ...] = (0.005,) * 4
#: Amplitude of the mains hum on each analog speed command, V. Assumption.
CMD_HUM_AMPLITUDE: tuple[float, ...] = (0.01,) * 4
#: Mains frequency in Hz (Turkey, like Europe: 50 Hz).
CMD_HUM_FREQUENCY: float = 50.0
#: DC offset on each analog speed command, V. Assumption.
CMD_OFFSET: tuple[float, ...] = (0.002,) * 4
