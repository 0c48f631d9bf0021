"""Controller blocks of the SHAD robot (paper Sec. 3.2-3.4, Fig. 3-4).

* :class:`ForwardKinematics`: ``X = FK(q)``.
* :class:`Admittance`: ``V_d = (F_D - F_S) / (M s + B)`` per axis (eq. 11) and
  its integral ``X_d``.
* :class:`VelocityCommand`: ``w_CMD = J* (V_d + K_p e) (+ f)`` (eq. 4 / 6a-8).
* :class:`PCompensation`: the P controller against speed-command noise
  (Fig. 3, as read in NOTES.md sec. 2).

The maths lives in :mod:`~shad_blocks.shad.kinematics` and
:mod:`~shad_blocks.shad.avoidance`; these blocks only wire it to ports,
parameters and state. Units are SI: m, rad, s, N.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import control
import numpy as np

from ..blocks.lti import _METHODS, _as_ss, _discretise
from ..core.block import Block, ParamView, non_negative, positive
from ..core.errors import ParameterError
from . import avoidance as av
from . import kinematics as kin
from . import params as P
from ._blockutil import JOINT_POS, JOINT_VEL, check_choice, check_vector, is_flag, member_scalar, member_vector

__all__ = ["ForwardKinematics", "Admittance", "VelocityCommand", "PCompensation"]

# Called every tick of the scalar loop: bound once rather than looked up through the modules.
_velocity_command_scalar = av._velocity_command_scalar
_forward_kinematics_scalar = kin._forward_kinematics_scalar
_isfinite = math.isfinite


def _links(p: ParamView) -> np.ndarray:
    """The link-length parameter ``a``: one (3,) vector for the whole batch."""
    a = p.scalar("a")
    if a.shape != (3,):
        raise ParameterError(f"parameter 'a' (link lengths a2, a3, a4) must have shape (3,), got shape {a.shape}")
    return a


class ForwardKinematics(Block):
    """End-effector position of the SHAD robot, ``X = FK(q)`` (Sec. 2.1).

    Wraps :func:`shad_blocks.shad.kinematics.forward_kinematics`.

    Parameters
    ----------
    a : array_like, shape (3,)
        Link lengths ``(a2, a3, a4)`` in m, > 0; default Table II. Not batchable.

    Ports
    -----
    ======  =======  ======  ===========================================
    name    shape    unit    meaning
    ======  =======  ======  ===========================================
    q       (4,)     m,rad   in: joint positions [s1, th2, th3, th4]
    x       (3,)     m       out: [x, y, z]; feeds through from q
    ======  =======  ======  ===========================================
    """

    #: a pure function of the input: may be evaluated over a chunk of ticks
    time_invariant = True

    def __init__(self, a: Any = P.LINKS) -> None:
        super().__init__()
        self.declare_parameter("a", a, check=positive, doc="link lengths (a2, a3, a4), m")
        self.declare_input("q", 4, JOINT_POS, "joint positions")
        self.declare_output("x", 3, "m", "end-effector position", feedthrough=("q",))

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        return _links(p)

    def output(self, t: float, x: np.ndarray | None, u: tuple, c: np.ndarray) -> tuple:
        q = u[0]
        if q.shape == (1, 4):  # a batch of one: the same floats from Python scalars
            return (np.array(self.scalar_output(t, None, c, q.tolist()[0])),)
        return (self._vectorised(q, c),)

    @staticmethod
    def _vectorised(q: np.ndarray, c: np.ndarray) -> np.ndarray:
        if np.isfinite(q).all():  # c was validated by setup: skip the checks, same arithmetic
            return kin._forward_kinematics_unchecked(q, c)
        return kin.forward_kinematics(q, c)  # raises, naming q

    # A batch of one in Python floats (the scalar loop of shad_blocks.core.codegen): bit-identical steps.
    def scalar_ready(self, c: np.ndarray) -> bool:
        """The scalar protocol (:mod:`shad_blocks.core.codegen`): true when ``c`` allows the float path."""
        return True

    def scalar_output(self, t: float, x: None, c: np.ndarray, q: list[float]) -> tuple:
        """The scalar protocol: :meth:`output` on flat lists of floats, same operations in the same order."""
        if not _isfinite(q[0] + q[1] + q[2] + q[3]):  # (or an overflowing sum) the checked path raises
            return (self._vectorised(np.array([q]), c).tolist()[0],)
        links = self.__dict__.get("_scalar_links")
        if links is None or links[0] is not c:
            links = self._scalar_links = (c, tuple(c.tolist()))
        return (_forward_kinematics_scalar(q, links[1]),)


@functools.lru_cache(maxsize=256)
def _discretised_axis(M: float, B: float, dt: float, method: str, who: str) -> tuple[float, float, float, float]:
    """``(a, b, c, d)`` of ``1/(M s + B)`` discretised at ``dt``.

    Cached: every run's setup asks again, and python-control takes about a
    millisecond per call (a quarter of the fixed cost of a short run).
    """
    a, b, c, d = (float(m[0, 0]) for m in _discretise(_as_ss(control.tf([1.0], [M, B]), who), dt, method, who))
    return a, b, c, d


class Admittance(Block):
    """Per-axis admittance ``V_di = (F_Di - F_Si) / (M_i s + B_i)`` (eq. 10-11).

    Each axis is built as ``control.tf([1], [M_i, B_i])`` and discretised by
    the same machinery as :class:`shad_blocks.TransferFunction`
    (``control.sample_system``, zero-order hold by default). The desired
    position is the forward-Euler integral of the desired velocity,
    ``X_d[k+1] = X_d[k] + dt V_d[k]``, ``X_d[0] = x_d0``.

    Sign convention: exactly eq. 11, ``V_d = (F_D - F_S)/(M s + B)``. The
    :class:`~shad_blocks.shad.sensors.FTSensor` has ``sign = -1`` by default,
    so ``F_S = -F_human`` and, with the paper's ``F_D = 0``, the robot moves
    along the operator's push.

    Parameters
    ----------
    M : float or array_like, shape (3,)
        Virtual mass per axis in kg, > 0 (a scalar applies to all axes).
        Batchable: ``sb.Batch`` over shape (N,) or (N, 3). Default 100 kg
        (Table III, experiment 1).
    B : float or array_like, shape (3,)
        Virtual damping per axis in N s/m, > 0; batchable like ``M``.
        Default 100 N s/m.
    x_d0 : array_like, shape (3,)
        Initial desired position in m (set it to the start position of the
        handle); default :data:`~shad_blocks.shad.params.X_START`. Batchable.
    method : str
        Discretisation of the admittance (any method of
        :class:`shad_blocks.TransferFunction`); ``"zoh"`` (default) is exact
        for a force held over each step and keeps ``V_d`` strictly proper.

    Ports
    -----
    ======  =======  ======  ===================================================
    name    shape    unit    meaning
    ======  =======  ======  ===================================================
    f_d     (3,)     N       in: force set point F_D (the paper uses 0)
    f_s     (3,)     N       in: measured force F_S
    v_d     (3,)     m/s     out: desired task velocity V_d; no feedthrough
                             for ``"zoh"``/``"euler"`` (strictly proper), so a
                             loop through the robot needs no delay
    x_d     (3,)     m       out: desired task position X_d; no feedthrough
    ======  =======  ======  ===================================================

    Raises
    ------
    ParameterError
        ``M`` or ``B`` <= 0, NaN or of the wrong shape (the message names the
        parameter); unknown ``method``.

    Examples
    --------
    >>> import shad_blocks as sb
    >>> from shad_blocks.shad import Admittance
    >>> d = sb.Diagram("adm", dt=1e-3)
    >>> _ = d.add("f", sb.Constant([10.0, 0.0, 0.0]))
    >>> _ = d.add("zero", sb.Constant([0.0, 0.0, 0.0]))
    >>> _ = d.add("adm", Admittance(M=100.0, B=100.0, x_d0=[0.0, 0.0, 0.0]))
    >>> d.connect("zero", "adm.f_d"); d.connect("f", "adm.f_s")
    >>> res = d.simulate(t_end=10.0)
    >>> round(float(res["adm.v_d"][-1, 0]), 4)  # -> -F/B (1 - exp(-10))
    -0.1
    """

    def __init__(self, M: Any = P.M, B: Any = P.B, x_d0: Any = P.X_START, method: str = "zoh") -> None:
        super().__init__()
        who = type(self).__name__
        self.method = check_choice(who, "method", method, _METHODS)
        for name, value in (("M", M), ("B", B), ("x_d0", x_d0)):
            check_vector(who, name, value, 3)
        self.declare_parameter("M", M, check=positive, doc="virtual mass per axis, kg")
        self.declare_parameter("B", B, check=positive, doc="virtual damping per axis, N s/m")
        self.declare_parameter("x_d0", x_d0, doc="initial desired position, m")
        self.declare_input("f_d", 3, "N", "force set point F_D")
        self.declare_input("f_s", 3, "N", "measured force F_S")
        # Whether the discretised 1/(Ms+B) has a direct term depends on the method
        # only (not on M, B > 0): find out once on a unit system.
        d_term = _discretise(_as_ss(control.tf([1.0], [1.0, 1.0]), who), 1.0, self.method, who)[3]
        ft = ("f_d", "f_s") if np.any(d_term != 0) else ()
        self.declare_output("v_d", 3, "m/s", "desired task velocity V_d", feedthrough=ft)
        self.declare_output("x_d", 3, "m", "desired task position X_d", feedthrough=())
        self.declare_state(6)  # 3 admittance states, then 3 positions X_d

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        who = type(self).__name__
        M, B = np.broadcast_arrays(member_vector(p, "M", 3), member_vector(p, "B", 3))
        # Discretise each distinct (M, B) once: a batch of 8 experiments costs 8 calls, not 24.
        pairs = np.column_stack((M.ravel(), B.ravel()))
        uniq, inv = np.unique(pairs, axis=0, return_inverse=True)
        mats = np.array([_discretised_axis(float(mi), float(bi), dt, self.method, who) for mi, bi in uniq])
        abcd = mats[inv.reshape(-1)].reshape(M.shape + (4,))
        a, b, cc, d = (abcd[..., i] for i in range(4))
        # The run constants of a batch of one as Python floats, for the scalar step (None for a batch).
        scalar = tuple(v[0].tolist() for v in (a, b, cc, d)) if len(a) == 1 else None
        return SimpleNamespace(
            a=a, b=b, c=cc, d=d, has_d=bool(np.any(d != 0)), dt=dt, x_d0=member_vector(p, "x_d0", 3), scalar=scalar
        )

    def initial_state(self, c: Any, n_batch: int) -> np.ndarray:
        x_d0 = c.x_d0
        return np.concatenate((np.zeros_like(x_d0), x_d0), axis=1)

    @staticmethod
    def _velocity(x: np.ndarray, u: tuple, c: Any) -> np.ndarray:
        v = c.c * x[:, :3]
        if c.has_d:
            v = v + c.d * (u[0] - u[1])
        return v

    def output(self, t: float, x: np.ndarray, u: tuple, c: Any) -> tuple:
        return (self._velocity(x, u, c), x[:, 3:])

    def update(self, t: float, x: np.ndarray, u: tuple, c: Any) -> np.ndarray:
        if c.scalar is not None and x.shape == (1, 6) and u[0].shape == (1, 3) and u[1].shape == (1, 3):
            return np.array([self.scalar_update(t, x.tolist()[0], c, u[0].tolist()[0], u[1].tolist()[0])])
        dF = u[0] - u[1]
        out = np.empty(x.shape)
        np.add(c.a * x[:, :3], c.b * dF, out=out[:, :3])
        np.add(x[:, 3:], c.dt * self._velocity(x, u, c), out=out[:, 3:])
        return out

    # A batch of one in Python floats (the scalar loop of shad_blocks.core.codegen): the operations of
    # output() and update() in the same order, bit-identical.
    def scalar_ready(self, c: Any) -> bool:
        """The scalar protocol (:mod:`shad_blocks.core.codegen`): true when ``c`` allows the float path."""
        return c.scalar is not None

    def scalar_output(self, t: float, x: list[float], c: Any, f_d: list[float], f_s: list[float]) -> tuple:
        """The scalar protocol: :meth:`output` on flat lists of floats, same operations in the same order."""
        _, _, cc, d = c.scalar
        if not c.has_d:
            return ([cc[0] * x[0], cc[1] * x[1], cc[2] * x[2]], x[3:])
        return ([cc[i] * x[i] + d[i] * (f_d[i] - f_s[i]) for i in range(3)], x[3:])

    def scalar_update(self, t: float, x: list[float], c: Any, f_d: list[float], f_s: list[float]) -> list[float]:
        """The scalar protocol: :meth:`update` on flat lists of floats, same operations in the same order."""
        a, b, cc, d = c.scalar
        dF0, dF1, dF2 = f_d[0] - f_s[0], f_d[1] - f_s[1], f_d[2] - f_s[2]
        v0, v1, v2 = cc[0] * x[0], cc[1] * x[1], cc[2] * x[2]
        if c.has_d:
            v0, v1, v2 = v0 + d[0] * dF0, v1 + d[1] * dF1, v2 + d[2] * dF2
        dt = c.dt
        return [
            a[0] * x[0] + b[0] * dF0,
            a[1] * x[1] + b[1] * dF1,
            a[2] * x[2] + b[2] * dF2,
            x[3] + dt * v0,
            x[4] + dt * v1,
            x[5] + dt * v2,
        ]


@dataclass(frozen=True)
class _Settings:
    """The scalar settings velocity_command takes as floats, for one group of members."""

    avoid: bool
    gamma: float
    kg: float
    beta: float
    obstacle: av.Obstacle
    damping: float
    min_manipulability: float


_MODES = ("segment", "paper")
_FORMS = ("sum", "softmin")
_PINV = ("exact", "damped")
#: parameters velocity_command takes as Python floats: batched values are run group by group
_GROUPED = ("avoidance", "gamma", "kg", "beta", "radius", "link_width", "damping", "min_manipulability")


class VelocityCommand(Block):
    """Joint speed command of eq. 4, or eq. 6a-8 with null-space obstacle avoidance.

    ``e = X_d - FK(q)`` (eq. 3); ``w_CMD = J* (V_d + K_p e) + f`` with
    ``f = 0`` (avoidance off, eq. 4) or ``f = (I - J*J) g`` (eq. 6b-7b), all
    through :func:`shad_blocks.shad.avoidance.velocity_command`. The
    clearances ``D`` and the subtask value ``y_a`` are reported whether the
    avoidance is on or off, so a run without avoidance shows the collisions.

    Parameters
    ----------
    Kp : float or array_like, shape (3,)
        Diagonal of ``K_p`` in 1/s, > 0; default :data:`~shad_blocks.shad.params.KP`.
    avoidance : bool
        Add the null-space term ``f`` (eq. 6a); default True.
    gamma : float
        Subtask exponent rate in 1/m, > 0 (eq. 7b).
    kg : float
        Subtask gain, >= 0 (eq. 7a).
    U : float or array_like, shape (3,)
        Link weights ``U_i`` >= 0 (eq. 7b).
    center : array_like, shape (2,)
        Obstacle (operator) centre in m; default (0.75, 0) (Sec. 4.1).
    radius : float
        Obstacle radius in m, > 0; default 0.275.
    link_width : float
        Link width ``R_A`` in m, >= 0; default 0.09.
    mode : {"segment", "paper"}
        Clearance model: ``"segment"`` (default, geometrically correct) or
        eq. 8 as printed; see :mod:`shad_blocks.shad.avoidance`.
    subtask_form : {"sum", "softmin"}
        Eq. 7b's weighted sum (default) or the soft-min variant.
    beta : float
        Soft-min sharpness in 1/m, > 0 (``"softmin"`` only).
    pinv_method : {"exact", "damped"}
        ``"exact"`` (default): eq. 1; a stretched or folded arm stops the
        run with an error naming the block. ``"damped"``: damped least squares.
    damping : float
        Damping of ``"damped"`` in m, > 0.
    min_manipulability : float
        Singularity threshold of ``"exact"`` in m^2, >= 0.
    a : array_like, shape (3,)
        Link lengths in m; not batchable.

    Every numeric parameter except ``a`` is batchable, and a batch runs as
    one vectorised evaluation (a private fast path of the same maths without
    the per-call argument checks; each member gets the result of its own
    run). Members near a singularity (condition number of ``J J^T`` above
    ~1e3) are computed by ``velocity_command`` itself, once per distinct
    combination of the float settings, and errors are those of
    ``velocity_command``.

    Ports
    -----
    ======  =======  =========  ====================================================
    name    shape    unit       meaning
    ======  =======  =========  ====================================================
    x_d     (3,)     m          in: desired task position X_d
    v_d     (3,)     m/s        in: desired task velocity V_d
    q       (4,)     m,rad      in: measured absolute joint positions
    w_cmd   (4,)     m/s,rad/s  out: joint speed command; feeds through from all
    f       (4,)     m/s,rad/s  out: null-space term (zero when off); from q
    D       (3,)     m          out: link clearances D_1..D_3; from q
    ya      scalar   1          out: subtask value y_a; from q
    e       (3,)     m          out: task error X_d - FK(q); from x_d, q
    ======  =======  =========  ====================================================

    Raises
    ------
    ParameterError
        A parameter out of range, of the wrong shape or an unknown option
        (the message names it).
    SimulationError
        At run time, for a singular configuration with ``pinv_method="exact"``.
    """

    def __init__(
        self,
        Kp: Any = P.KP,
        avoidance: Any = True,
        gamma: Any = P.GAMMA,
        kg: Any = P.KG,
        U: Any = P.U,
        center: Any = P.OBSTACLE_CENTER,
        radius: Any = P.OBSTACLE_RADIUS,
        link_width: Any = P.LINK_WIDTH,
        mode: str = "segment",
        subtask_form: str = "sum",
        beta: Any = P.BETA,
        pinv_method: str = "exact",
        damping: Any = 1e-3,
        min_manipulability: Any = 1e-6,
        a: Any = P.LINKS,
    ) -> None:
        super().__init__()
        who = type(self).__name__
        check_vector(who, "Kp", Kp, 3)
        check_vector(who, "U", U, 3)
        self.declare_parameter("Kp", Kp, check=positive, doc="task gain diagonal, 1/s")
        self.declare_parameter("avoidance", avoidance, check=is_flag, doc="null-space avoidance on/off")
        self.declare_parameter("gamma", gamma, check=positive, doc="subtask exponent rate, 1/m")
        self.declare_parameter("kg", kg, check=non_negative, doc="subtask gain")
        self.declare_parameter("U", U, check=non_negative, doc="link weights")
        self.declare_parameter("center", center, doc="obstacle centre (x, y), m")
        self.declare_parameter("radius", radius, check=positive, doc="obstacle radius, m")
        self.declare_parameter("link_width", link_width, check=non_negative, doc="link width R_A, m")
        self.declare_parameter("beta", beta, check=positive, doc="soft-min sharpness, 1/m")
        self.declare_parameter("damping", damping, check=positive, doc="damped pseudo-inverse factor, m")
        self.declare_parameter(
            "min_manipulability",
            min_manipulability,
            check=non_negative,
            doc="singularity threshold of the exact pseudo-inverse, m^2",
        )
        self.declare_parameter("a", a, check=positive, doc="link lengths (a2, a3, a4), m")
        for name, value, allowed in (
            ("mode", mode, _MODES),
            ("subtask_form", subtask_form, _FORMS),
            ("pinv_method", pinv_method, _PINV),
        ):
            self.declare_parameter(name, check_choice(who, name, value, allowed), numeric=False)
        self.declare_input("x_d", 3, "m", "desired task position")
        self.declare_input("v_d", 3, "m/s", "desired task velocity")
        self.declare_input("q", 4, JOINT_POS, "measured joint positions")
        self.declare_output("w_cmd", 4, JOINT_VEL, "joint speed command")
        self.declare_output("f", 4, JOINT_VEL, "null-space avoidance term", feedthrough=("q",))
        self.declare_output("D", 3, "m", "link clearances", feedthrough=("q",))
        self.declare_output("ya", (), "", "subtask value", feedthrough=("q",))
        self.declare_output("e", 3, "m", "task-space error", feedthrough=("x_d", "q"))

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        who = type(self).__name__
        c = SimpleNamespace(
            n=n_batch,
            Kp=member_vector(p, "Kp", 3),
            U=member_vector(p, "U", 3),
            a=_links(p),
            mode=check_choice(who, "mode", p.scalar("mode"), _MODES),
            form=check_choice(who, "subtask_form", p.scalar("subtask_form"), _FORMS),
            pinv=check_choice(who, "pinv_method", p.scalar("pinv_method"), _PINV),
        )
        center = p.center.reshape(p.center.shape[0], -1)
        if center.shape[1] != 2 or p.center.ndim != 2:
            raise ParameterError(f"parameter 'center' must have shape (2,) per member, got shape {p.center.shape[1:]}")
        cols = [member_scalar(p, name) for name in _GROUPED]
        rows = max(len(col) for col in [*cols, center])
        key = np.column_stack([np.broadcast_to(col, (rows,)) for col in cols] + [np.broadcast_to(center, (rows, 2))])
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        settings = []
        for row in uniq.tolist():
            v = dict(zip((*_GROUPED, "cx", "cy"), row))
            settings.append(
                _Settings(
                    avoid=bool(v["avoidance"]),
                    gamma=v["gamma"],
                    kg=v["kg"],
                    beta=v["beta"],
                    obstacle=av.Obstacle(center=(v["cx"], v["cy"]), radius=v["radius"], link_width=v["link_width"]),
                    damping=v["damping"],
                    min_manipulability=v["min_manipulability"],
                )
            )
        c.single = settings[0] if len(settings) == 1 else None
        inv = inv.reshape(-1)
        c.groups = [] if c.single else [(np.flatnonzero(inv == g), s) for g, s in enumerate(settings)]
        return c

    @staticmethod
    def _command(
        q: np.ndarray, x_d: np.ndarray, v_d: np.ndarray, Kp: np.ndarray, U: np.ndarray, s: _Settings, c: Any
    ) -> tuple:
        w, f = av.velocity_command(
            q,
            x_d,
            v_d,
            Kp,
            obstacle=s.obstacle if s.avoid else None,
            gamma=s.gamma,
            kg=s.kg,
            weights=U,
            mode=c.mode,
            subtask_form=c.form,
            beta=s.beta,
            pinv_method=c.pinv,
            damping=s.damping,
            min_manipulability=s.min_manipulability,
            a=c.a,
        )
        # velocity_command does not return D and y_a: recompute them (the cheap way for eq. 7b).
        D = av.link_clearances(q, s.obstacle, mode=c.mode, a=c.a)
        if c.form == "sum":
            ya = np.exp(-s.gamma * np.sum(U * D, axis=-1))
        else:
            ya = av.soft_min_subtask(q, s.obstacle, gamma=s.gamma, beta=s.beta, weights=U, mode=c.mode, a=c.a)[0]
        e = x_d - kin.forward_kinematics(q, c.a)
        return w, f, D, ya, e

    def output(self, t: float, x: np.ndarray | None, u: tuple, c: Any) -> tuple:
        x_d, v_d, q = u
        # The fast path: the whole batch in one vectorised evaluation without re-validating
        # the settings (setup did), bit-identical D, y_a and e, w_cmd and f to O(kappa eps).
        cache = self._fast_cache_of(c)
        if cache[2] is not None and q.shape == (1, 4) and x_d.shape == (1, 3) and v_d.shape == (1, 3):
            # A batch of one: the same floats from Python scalars, several times faster than numpy on 3-vectors.
            one = av._velocity_command_scalar(q.tolist()[0], x_d.tolist()[0], v_d.tolist()[0], cache[3], cache[2])
            if one is not None:
                w, f, D, ya, e = one
                return np.array([w]), np.array([f]), np.array([D]), np.array(ya), np.array([e])
        return self._vectorised(x_d, v_d, q, c, cache)

    def _fast_cache_of(self, c: Any) -> tuple[Any, ...]:
        """``(c, vectorised settings, scalar settings or None, Kp as floats)``, computed once per run."""
        cache = self.__dict__.get("_fast_cache")
        if cache is None or cache[0] is not c:
            fast = _fast_settings(c)
            scalar = None if fast is None or c.n != 1 else av._scalar_velocity_settings(fast, c.U)
            cache = (c, fast, scalar, c.Kp[0].tolist())
            self._fast_cache = cache
        return cache  # type: ignore[no-any-return]

    # A batch of one in Python floats (the scalar loop of shad_blocks.core.codegen): bit-identical to output().
    def scalar_ready(self, c: Any) -> bool:
        """The scalar protocol (:mod:`shad_blocks.core.codegen`): true when ``c`` allows the float path."""
        return self._fast_cache_of(c)[2] is not None

    def scalar_output(self, t: float, x: None, c: Any, x_d: list[float], v_d: list[float], q: list[float]) -> tuple:
        """The scalar protocol: :meth:`output` on flat lists of floats, same operations in the same order."""
        cache = self.__dict__.get("_fast_cache")  # _fast_cache_of(c), inlined: this runs every tick
        if cache is None or cache[0] is not c:
            cache = self._fast_cache_of(c)
        one = _velocity_command_scalar(q, x_d, v_d, cache[3], cache[2])
        if one is not None:
            return one  # already the scalar protocol's outputs
        # Near a singularity, or a non-finite input: the array path decides (and raises as it does).
        outs = self._vectorised(np.array([x_d]), np.array([v_d]), np.array([q]), c, cache)
        return tuple(np.asarray(o, dtype=float).reshape(-1).tolist() for o in outs)

    def _vectorised(self, x_d: np.ndarray, v_d: np.ndarray, q: np.ndarray, c: Any, cache: tuple[Any, ...]) -> tuple:
        res = None if cache[1] is None else av._velocity_command_unchecked(q, x_d, v_d, c.Kp, c.U, cache[1])
        if res is None:  # a non-finite input (or a soft-min without weights): the checked path raises
            return self._checked(x_d, v_d, q, c)
        outs, bad = res[:5], res[5]
        if bad is None:
            return outs
        # Near-singular members (or an obstacle centre on a link): recompute them the checked way.
        members = np.flatnonzero(np.broadcast_to(bad, (c.n,)))
        try:
            exact = self._checked(x_d, v_d, q, c, members)
        except Exception:
            return self._checked(x_d, v_d, q, c)  # fails with the message of the whole checked run
        merged = []
        for o, v in zip(outs, exact):
            full = np.array(np.broadcast_to(o, (c.n, *o.shape[1:])))
            full[members] = v[members]
            merged.append(full)
        return tuple(merged)

    def _checked(
        self, x_d: np.ndarray, v_d: np.ndarray, q: np.ndarray, c: Any, members: np.ndarray | None = None
    ) -> tuple:
        """The checked path: the public functions, group by group of float settings.

        With ``members`` only those rows of the (n, ...) results are computed
        (the others are left uninitialised).
        """
        if c.single is not None and members is None:  # one set of float settings: the whole batch in one call
            return self._command(q, x_d, v_d, c.Kp, c.U, c.single, c)
        n = c.n
        q, x_d, v_d, Kp, U = (np.broadcast_to(v, (n, *v.shape[1:])) for v in (q, x_d, v_d, c.Kp, c.U))
        groups = c.groups if c.single is None else [(np.arange(n), c.single)]
        if members is not None:
            groups = [(idx, s) for idx, s in ((np.intersect1d(g, members), s) for g, s in groups) if len(idx)]
        outs = [np.empty((n, 4)), np.empty((n, 4)), np.empty((n, 3)), np.empty(n), np.empty((n, 3))]
        for idx, s in groups:
            part = self._command(q[idx], x_d[idx], v_d[idx], Kp[idx], U[idx], s, c)
            for o, v in zip(outs, part):
                o[idx] = v
        return tuple(outs)


def _fast_settings(c: Any) -> av._VCSettings | None:
    """VelocityCommand's run constants as per-member settings of the vectorised fast path."""

    def values(s: _Settings) -> dict[str, Any]:
        ob = s.obstacle
        return {
            "avoid": s.avoid,
            "gamma": s.gamma,
            "kg": s.kg,
            "beta": s.beta,
            "radius": ob.radius,
            "link_width": ob.link_width,
            "damping": s.damping,
            "min_manipulability": s.min_manipulability,
            "center": ob.center,
        }

    if c.single is not None:
        v: dict[str, Any] = values(c.single)
    else:
        v = {k: np.empty((c.n, 2) if k == "center" else c.n) for k in values(c.groups[0][1])}
        for idx, s in c.groups:
            for k, val in values(s).items():
                v[k][idx] = val
    return av._prepare_velocity_command(c.U, mode=c.mode, subtask_form=c.form, pinv_method=c.pinv, a=c.a, **v)


class PCompensation(Block):
    """P compensation of the speed-command noise (Fig. 3, NOTES.md sec. 2).

    The command is integrated from the initial joint positions to a desired
    joint position ``th_d[k+1] = th_d[k] + dt w_cmd[k]`` (forward Euler,
    ``th_d[0] = th_i``), and the deviation of the measured joints from it is
    fed back: ``w_out = w_cmd + K_q (th_d - q)``. A constant command offset
    ``n`` (joint units/s) then leaves a bounded joint offset ``n / K_q``
    instead of a drift growing as ``n t``. ``K_q = 0`` disables it.

    Parameters
    ----------
    th_i : array_like, shape (4,)
        Initial joint positions (m, rad); default
        :data:`~shad_blocks.shad.params.TH_I`. Batchable.
    Kq : float or array_like, shape (4,)
        Gains in 1/s, >= 0; default :data:`~shad_blocks.shad.params.KQ`. Batchable.

    Ports
    -----
    ======  =======  =========  ===============================================
    name    shape    unit       meaning
    ======  =======  =========  ===============================================
    w_cmd   (4,)     m/s,rad/s  in: joint speed command (eq. 4 / 6a)
    q       (4,)     m,rad      in: measured absolute joint positions
    w_out   (4,)     m/s,rad/s  out: command to the drives; feeds through
    ======  =======  =========  ===============================================
    """

    def __init__(self, th_i: Any = P.TH_I, Kq: Any = P.KQ) -> None:
        super().__init__()
        who = type(self).__name__
        check_vector(who, "th_i", th_i, 4)
        check_vector(who, "Kq", Kq, 4)
        self.declare_parameter("th_i", th_i, doc="initial joint positions, m and rad")
        self.declare_parameter("Kq", Kq, check=non_negative, doc="compensation gains, 1/s")
        self.declare_input("w_cmd", 4, JOINT_VEL, "joint speed command")
        self.declare_input("q", 4, JOINT_POS, "measured joint positions")
        self.declare_output("w_out", 4, JOINT_VEL, "compensated command")
        self.declare_state(4)  # th_d

    def setup(self, p: ParamView, n_batch: int, dt: float) -> Any:
        Kq = member_vector(p, "Kq", 4)
        # Kq of a batch of one as Python floats, for the scalar step (None for a batch).
        return SimpleNamespace(
            th_i=member_vector(p, "th_i", 4), Kq=Kq, dt=dt, Kq_scalar=Kq[0].tolist() if len(Kq) == 1 else None
        )

    def initial_state(self, c: Any, n_batch: int) -> np.ndarray:
        return c.th_i

    def output(self, t: float, x: np.ndarray, u: tuple, c: Any) -> tuple:
        return (u[0] + c.Kq * (x - u[1]),)

    def update(self, t: float, x: np.ndarray, u: tuple, c: Any) -> np.ndarray:
        return x + c.dt * u[0]

    # A batch of one in Python floats (the scalar loop of shad_blocks.core.codegen): bit-identical steps.
    def scalar_ready(self, c: Any) -> bool:
        """The scalar protocol (:mod:`shad_blocks.core.codegen`): true when ``c`` allows the float path."""
        return c.Kq_scalar is not None

    def scalar_output(self, t: float, x: list[float], c: Any, w: list[float], q: list[float]) -> tuple:
        """The scalar protocol: :meth:`output` on flat lists of floats, same operations in the same order."""
        k = c.Kq_scalar
        return (
            [
                w[0] + k[0] * (x[0] - q[0]),
                w[1] + k[1] * (x[1] - q[1]),
                w[2] + k[2] * (x[2] - q[2]),
                w[3] + k[3] * (x[3] - q[3]),
            ],
        )

    def scalar_update(self, t: float, x: list[float], c: Any, w: list[float], q: list[float]) -> list[float]:
        """The scalar protocol: :meth:`update` on flat lists of floats, same operations in the same order."""
        dt = c.dt
        return [x[0] + dt * w[0], x[1] + dt * w[1], x[2] + dt * w[2], x[3] + dt * w[3]]
