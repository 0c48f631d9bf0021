"""Null-space obstacle avoidance of the SHAD robot (paper Sec. 3.3, eq. 4-8).

The human operator is modelled as a circle in the x-y plane
(:class:`Obstacle`). For each planar link ``i`` (base->joint 3, joint 3->joint
4, joint 4->end effector) a clearance ``D_i`` is computed, combined into the
subtask function ``y_a = exp(-gamma sum_i U_i D_i)`` (eq. 7b), and its gradient
``J_s = dy_a/dq`` drives the null-space term (eq. 6b, 7a)::

    g = -k_g (J_s (I - J* J))^T y_a,    f = (I - J* J) g,
    w_CMD = J* (V_d + K_p e) + f                                   (eq. 6a)

so that ``J f = 0``: the avoidance never disturbs the task (eq. 5b).

Clearance models (``mode``)
---------------------------
``"segment"`` (default, geometrically correct)
    ``D_i = dist(c, segment_i) - (r + R_A / 2)``: the distance from the
    obstacle centre ``c`` to the link *segment*, minus the obstacle radius
    ``r`` and half the link width ``R_A``. ``D_i < 0`` means the link body
    overlaps the obstacle.
``"paper"`` (reproduction of eq. 8 as printed)
    ``D_i = dist(c, line_i) - (r - R_A / 2)`` with the distance to the
    *infinite line* through the link end points. It has two defects
    (NOTES.md sec. 3): the line extends beyond the link, so a link that merely
    points at the obstacle from afar reports a collision; and it *adds* half
    the link width instead of subtracting it, so it is lenient by ``R_A`` and
    can report a positive clearance while the link body penetrates the
    obstacle. Eq. 8 is also written with the slope
    ``(y_{i+1} - y_i) / (x_{i+1} - x_i)``, which divides by zero for a
    vertical link; here the equivalent cross-product form
    ``|d x (c - p_i)| / |d|`` is used, which is finite for every link.

Gradients
---------
Both clearances are a distance ``|c - p(t*)|`` from ``c`` to the closest point
``p(t*) = p_i + t* (p_{i+1} - p_i)`` of the link (``t*`` clipped to [0, 1] for
the segment, unclipped for the line). Whether ``t*`` is interior (the envelope
theorem: ``dt*`` does not contribute because the error is normal to the link)
or clamped to an end point (``t*`` is locally constant), the gradient is that
of a point rigidly attached to the link at ``p(t*)``::

    dD_i/dth_j = -n_i . (e_z x (p(t*) - p_j)) = -(p(t*) - p_j) x n_i,   j <= i

with ``n_i`` the unit vector from ``p(t*)`` to ``c`` and ``p_j`` the axis of
revolute joint ``j``; the s1 column is zero. The three regimes (closest point
at the start point, interior, end point) are thus handled by one formula.
At the regime switches ``D_i`` is C^1 for the segment (the one-sided
gradients agree), so nothing jumps. Where ``c`` lies exactly on the link (or
on its line, for ``"paper"``) the distance has a kink and no gradient; there
``n_i`` is taken as the left normal ``e_z x d / |d|`` of the link direction
``d``, i.e. the limit of the gradient as ``c`` approaches from the left of the
link, so the avoidance still pushes (the link to its right) deterministically.

Subtasks
--------
:func:`subtask` is the paper's eq. 7b. Because it weighs the *sum* of the
clearances, a link far from the obstacle can mask a close one (increasing a
large ``D_j`` lowers ``y_a`` as much as increasing the critical one).
:func:`soft_min_subtask` replaces the sum by a smooth soft-min so that the
closest link dominates the gradient.

Default gains
-------------
The paper does not give ``gamma``, ``k_g``, ``U_i`` or ``K_p``. Defaults here:
``gamma = 3 /m`` (``y_a`` changes by a factor e per 1/3 m of summed
clearance, so it stays sensitive over the 0.1-1 m clearances of the Sec. 4.1
scene), ``k_g = 1`` and ``U_i = 1``. For the sum subtask with the exact
pseudo-inverse, ``|f| = k_g gamma y_a^2 |P dS/dq|`` with ``S = sum U_i D_i``
and ``P = I - J*J``: the term grows as ``exp(-2 gamma S)`` when links close
in, and vanishes where ``S`` is already stationary along the self-motion.
They are starting points; tune them with the scenario.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kinematics as kin
from .kinematics import (
    LINKS,
    _as_batch,
    _check_choice,
    _positive,
    forward_kinematics,
    jacobian,
    joint_points,
    null_space_projector,
    pseudo_inverse,
)

__all__ = [
    "DEFAULT_GAMMA",
    "DEFAULT_KG",
    "DEFAULT_BETA",
    "Obstacle",
    "link_clearances",
    "link_clearance_jacobian",
    "subtask",
    "soft_min_subtask",
    "avoidance_velocity",
    "velocity_command",
]

#: Default subtask exponent gamma (1/m); not given in the paper.
DEFAULT_GAMMA: float = 3.0
#: Default subtask gain k_g; not given in the paper.
DEFAULT_KG: float = 1.0
#: Default soft-min sharpness beta (1/m): the soft-min is within ln(3)/beta (~22 mm) of the min.
DEFAULT_BETA: float = 50.0

_MODES = ("segment", "paper")
_SUBTASK_FORMS = ("sum", "softmin")

Mode = Literal["segment", "paper"]


@dataclass(frozen=True)
class Obstacle:
    """A circular obstacle (the human operator) in the x-y plane.

    Parameters
    ----------
    center : tuple of float, optional
        Centre ``(x_obs, y_obs)`` in m; default ``(0.75, 0.0)`` (Sec. 4.1).
    radius : float, optional
        Radius in m, > 0; default 0.275 (the paper's "diameter R_obs = 550 mm"
        read as a diameter, see NOTES.md sec. 3).
    link_width : float, optional
        Width ``R_A`` of the links in m, >= 0; default 0.09 (Sec. 4.1).

    Raises
    ------
    ValueError
        If a field is not finite or out of range; the message names the field.
    """

    center: tuple[float, float] = (0.75, 0.0)
    radius: float = 0.275
    link_width: float = 0.09

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=float)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"Obstacle.center must be two finite numbers (x, y) in m; got {self.center!r}")
        if not (math.isfinite(float(self.radius)) and float(self.radius) > 0.0):
            raise ValueError(f"Obstacle.radius must be finite and > 0 (m); got {self.radius!r}")
        if not (math.isfinite(float(self.link_width)) and float(self.link_width) >= 0.0):
            raise ValueError(f"Obstacle.link_width must be finite and >= 0 (m); got {self.link_width!r}")
        # Store plain floats so the frozen instance is hashable and prints cleanly.
        object.__setattr__(self, "center", (float(c[0]), float(c[1])))
        object.__setattr__(self, "radius", float(self.radius))
        object.__setattr__(self, "link_width", float(self.link_width))


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def _check_obstacle(obstacle: Obstacle) -> Obstacle:
    if not isinstance(obstacle, Obstacle):
        raise TypeError(f"obstacle must be an Obstacle; got {type(obstacle).__name__}")
    return obstacle


def _weights(weights: ArrayLike) -> NDArray[np.float64]:
    w = np.asarray(weights, dtype=float)
    if w.ndim < 1 or w.shape[-1] != 3:
        raise ValueError(f"weights (U_1, U_2, U_3) must have shape (3,) or (..., 3); got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise ValueError(f"weights (U_1, U_2, U_3) must be finite and >= 0; got {w.tolist()}")
    return w


def _cross(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """z component of the planar cross product ``u x v``."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _closest(
    q: ArrayLike, obstacle: Obstacle, mode: str, a: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Clearances and the geometry their gradient needs.

    Returns ``(D, pts, foot, n)``: clearances (..., 3), joint points (..., 4, 2),
    the closest point of each link to the centre (..., 3, 2) and the unit
    vector from it to the centre (..., 3, 2).
    """
    _check_obstacle(obstacle)
    _check_choice("mode", mode, _MODES)
    pts = joint_points(q, a)
    start = pts[..., :3, :]
    d = pts[..., 1:, :] - start
    c = np.asarray(obstacle.center)
    to_c = c - start
    length = np.hypot(d[..., 0], d[..., 1])  # > 0: link lengths are validated positive
    t = np.sum(to_c * d, axis=-1) / length**2
    if mode == "segment":
        t = np.clip(t, 0.0, 1.0)
    foot = start + t[..., None] * d
    v = c - foot
    dist_foot = np.hypot(v[..., 0], v[..., 1])
    if mode == "segment":
        D = dist_foot - (obstacle.radius + 0.5 * obstacle.link_width)
    else:
        # Cross-product form of eq. 8's point-line distance: finite for vertical links.
        D = np.abs(_cross(d, to_c)) / length - (obstacle.radius - 0.5 * obstacle.link_width)
    # On the link (or its line) the distance has no gradient: use the link normal.
    normal = np.stack((-d[..., 1], d[..., 0]), axis=-1) / length[..., None]
    on = dist_foot == 0.0
    n = np.where(on[..., None], normal, v / np.where(on, 1.0, dist_foot)[..., None])
    return D, pts, foot, n


def _clearance_jacobian(
    pts: NDArray[np.float64], foot: NDArray[np.float64], n: NDArray[np.float64]
) -> NDArray[np.float64]:
    """dD_i/dq from the closest points; see the module docstring."""
    # Lever from revolute axis j (rows 0..2 of pts) to the closest point of link i.
    lever = foot[..., :, None, :] - pts[..., None, :3, :]
    dD = -_cross(lever, n[..., :, None, :])
    JD = np.zeros(pts.shape[:-2] + (3, 4))
    # Joint j moves link i only if it sits at or before the link's start (j <= i).
    JD[..., 1:] = dD * np.tril(np.ones((3, 3)))
    return JD


# --------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------
def link_clearances(
    q: ArrayLike, obstacle: Obstacle, *, mode: Mode = "segment", a: ArrayLike = LINKS
) -> NDArray[np.float64]:
    """Clearances ``D_i`` between the three planar links and the obstacle.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Joint coordinates ``[s1, th2, th3, th4]``.
    obstacle : Obstacle
        The circle to avoid, with the link width.
    mode : {"segment", "paper"}, optional
        ``"segment"`` (default): ``dist(centre, link segment) - (radius +
        link_width / 2)``. ``"paper"``: eq. 8 as printed, ``dist(centre,
        infinite line through the link) - (radius - link_width / 2)``; see the
        module docstring for its defects.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        ``D_1, D_2, D_3`` in m for base->joint 3, joint 3->joint 4 and
        joint 4->end effector. Negative means overlap (``"segment"``).

    Raises
    ------
    ValueError
        If ``mode`` is unknown, or ``q`` / ``a`` is malformed.
    TypeError
        If ``obstacle`` is not an :class:`Obstacle`.
    """
    return _closest(q, obstacle, mode, a)[0]


def link_clearance_jacobian(
    q: ArrayLike, obstacle: Obstacle, *, mode: Mode = "segment", a: ArrayLike = LINKS
) -> NDArray[np.float64]:
    """Analytic gradient ``dD_i/dq`` of :func:`link_clearances`.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Joint coordinates ``[s1, th2, th3, th4]``.
    obstacle : Obstacle
        The circle to avoid.
    mode : {"segment", "paper"}, optional
        Clearance model, as in :func:`link_clearances`.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 4)
        Row ``i`` is ``dD_i/dq``; column 0 (s1) is zero, and ``dD_i/dth_j = 0``
        for joints beyond link ``i``. Closest point at either end point or in
        the interior are all covered (module docstring).

    Raises
    ------
    ValueError
        If ``mode`` is unknown, or ``q`` / ``a`` is malformed.
    TypeError
        If ``obstacle`` is not an :class:`Obstacle`.
    """
    _, pts, foot, n = _closest(q, obstacle, mode, a)
    return _clearance_jacobian(pts, foot, n)


def subtask(
    q: ArrayLike,
    obstacle: Obstacle,
    *,
    gamma: float,
    weights: ArrayLike = (1.0, 1.0, 1.0),
    mode: Mode = "segment",
    a: ArrayLike = LINKS,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Paper subtask function ``y_a = exp(-gamma sum_i U_i D_i)`` (eq. 7b) and ``J_s``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Joint coordinates ``[s1, th2, th3, th4]``.
    obstacle : Obstacle
        The circle to avoid.
    gamma : float
        Exponent rate in 1/m, > 0.
    weights : array_like, shape (3,) or (..., 3), optional
        Link priorities ``U_i`` >= 0; default ``(1, 1, 1)``.
    mode : {"segment", "paper"}, optional
        Clearance model, as in :func:`link_clearances`.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m.

    Returns
    -------
    ya : numpy.ndarray, shape (...)
        Subtask value (dimensionless, > 0).
    Js : numpy.ndarray, shape (..., 4)
        ``dy_a/dq = -gamma y_a sum_i U_i dD_i/dq``.

    Raises
    ------
    ValueError
        If ``gamma`` <= 0, ``weights`` are negative or malformed, ``mode`` is
        unknown, or ``q`` / ``a`` is malformed.
    TypeError
        If ``obstacle`` is not an :class:`Obstacle`.
    """
    gamma = _positive("gamma", gamma)
    U = _weights(weights)
    D, pts, foot, n = _closest(q, obstacle, mode, a)
    JD = _clearance_jacobian(pts, foot, n)
    ya = np.exp(-gamma * np.sum(U * D, axis=-1))
    Js = -gamma * ya[..., None] * np.einsum("...i,...ij->...j", np.broadcast_to(U, D.shape), JD)
    return ya, Js


def soft_min_subtask(
    q: ArrayLike,
    obstacle: Obstacle,
    *,
    gamma: float,
    beta: float = DEFAULT_BETA,
    weights: ArrayLike = (1.0, 1.0, 1.0),
    mode: Mode = "segment",
    a: ArrayLike = LINKS,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Alternative subtask ``y_a = exp(-gamma m)`` with a smooth soft-min ``m`` of the ``D_i``.

    ``m = -(1/beta) ln(sum_i U_i exp(-beta D_i))``. With unit weights,
    ``min_i D_i - ln(3)/beta <= m <= min_i D_i``: it never overstates the
    smallest clearance and its gradient ``sum_i p_i dD_i/dq`` (``p_i`` the
    softmax weights, summing to 1) is dominated by the closest link, so a
    link with a large margin cannot mask a close one as in eq. 7b's sum.
    ``U_i = 0`` removes a link; ``U_i > 1`` makes a link count as
    ``ln(U_i)/beta`` closer than it is.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Joint coordinates ``[s1, th2, th3, th4]``.
    obstacle : Obstacle
        The circle to avoid.
    gamma : float
        Exponent rate in 1/m, > 0.
    beta : float, optional
        Soft-min sharpness in 1/m, > 0; default :data:`DEFAULT_BETA`.
    weights : array_like, shape (3,) or (..., 3), optional
        ``U_i`` >= 0, at least one > 0; default ``(1, 1, 1)``.
    mode : {"segment", "paper"}, optional
        Clearance model, as in :func:`link_clearances`.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m.

    Returns
    -------
    ya : numpy.ndarray, shape (...)
        Subtask value.
    Js : numpy.ndarray, shape (..., 4)
        ``dy_a/dq = -gamma y_a sum_i p_i dD_i/dq``.

    Raises
    ------
    ValueError
        If ``gamma`` or ``beta`` <= 0, all ``weights`` are zero or any is
        negative, ``mode`` is unknown, or ``q`` / ``a`` is malformed.
    TypeError
        If ``obstacle`` is not an :class:`Obstacle`.
    """
    gamma = _positive("gamma", gamma)
    beta = _positive("beta", beta)
    U = _weights(weights)
    if np.any(np.all(U == 0.0, axis=-1)):
        raise ValueError("weights (U_1, U_2, U_3) must have at least one entry > 0 for soft_min_subtask")
    D, pts, foot, n = _closest(q, obstacle, mode, a)
    JD = _clearance_jacobian(pts, foot, n)
    # Log-sum-exp with the largest exponent factored out, so large beta*D cannot overflow.
    with np.errstate(divide="ignore"):
        z = -beta * D + np.log(U)
    zmax = np.max(z, axis=-1, keepdims=True)
    ez = np.exp(z - zmax)
    total = np.sum(ez, axis=-1, keepdims=True)
    m = -(zmax[..., 0] + np.log(total[..., 0])) / beta
    p = ez / total  # dm/dD_i
    ya = np.exp(-gamma * m)
    Js = -gamma * ya[..., None] * np.einsum("...i,...ij->...j", p, JD)
    return ya, Js


def avoidance_velocity(
    q: ArrayLike,
    J: ArrayLike,
    J_pinv: ArrayLike,
    obstacle: Obstacle,
    *,
    gamma: float,
    kg: float,
    weights: ArrayLike = (1.0, 1.0, 1.0),
    mode: Mode = "segment",
    subtask_form: Literal["sum", "softmin"] = "sum",
    beta: float = DEFAULT_BETA,
    a: ArrayLike = LINKS,
) -> NDArray[np.float64]:
    """Null-space avoidance term ``f = (I - J*J) g``, ``g = -k_g (J_s (I - J*J))^T y_a``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Joint coordinates ``[s1, th2, th3, th4]``.
    J : array_like, shape (..., 3, 4)
        Task Jacobian at ``q``.
    J_pinv : array_like, shape (..., 4, 3)
        Its pseudo-inverse. With the exact one ``J f = 0`` to round-off;
        with the damped one only approximately.
    obstacle : Obstacle
        The circle to avoid.
    gamma : float
        Subtask exponent rate in 1/m, > 0.
    kg : float
        Subtask gain, >= 0 (0 disables the term).
    weights : array_like, shape (3,) or (..., 3), optional
        ``U_i`` >= 0; default ``(1, 1, 1)``.
    mode : {"segment", "paper"}, optional
        Clearance model, as in :func:`link_clearances`.
    subtask_form : {"sum", "softmin"}, optional
        ``"sum"`` (default): the paper's eq. 7b (:func:`subtask`);
        ``"softmin"``: :func:`soft_min_subtask`.
    beta : float, optional
        Soft-min sharpness (1/m), used by ``"softmin"`` only.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m.

    Returns
    -------
    numpy.ndarray, shape (..., 4)
        Joint velocity ``f`` (m/s for s1, rad/s for th2..th4).

    Raises
    ------
    ValueError
        If ``gamma`` <= 0, ``kg`` < 0, ``subtask_form`` or ``mode`` is
        unknown, or an array is malformed.
    TypeError
        If ``obstacle`` is not an :class:`Obstacle`.
    """
    kg = _positive("kg", kg, allow_zero=True)
    _check_choice("subtask_form", subtask_form, _SUBTASK_FORMS)
    P = null_space_projector(J, J_pinv)
    if subtask_form == "sum":
        ya, Js = subtask(q, obstacle, gamma=gamma, weights=weights, mode=mode, a=a)
    else:
        ya, Js = soft_min_subtask(q, obstacle, gamma=gamma, beta=beta, weights=weights, mode=mode, a=a)
    g = -kg * ya[..., None] * np.einsum("...i,...ij->...j", Js, P)
    return np.einsum("...ij,...j->...i", P, g)


def velocity_command(
    q: ArrayLike,
    X_d: ArrayLike,
    V_d: ArrayLike,
    Kp: ArrayLike,
    *,
    obstacle: Obstacle | None = None,
    gamma: float = DEFAULT_GAMMA,
    kg: float = DEFAULT_KG,
    weights: ArrayLike = (1.0, 1.0, 1.0),
    mode: Mode = "segment",
    subtask_form: Literal["sum", "softmin"] = "sum",
    beta: float = DEFAULT_BETA,
    pinv_method: Literal["exact", "damped"] = "exact",
    damping: float = 1e-3,
    min_manipulability: float = 1e-6,
    a: ArrayLike = LINKS,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Joint speed command of eq. 4 (no obstacle) or eq. 6a (with avoidance).

    ``e = X_d - FK(q)`` (eq. 3), ``w_CMD = J* (V_d + K_p e) + f`` with
    ``f = 0`` when ``obstacle`` is None and :func:`avoidance_velocity`
    otherwise.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Measured joint coordinates ``[s1, th2, th3, th4]``.
    X_d : array_like, shape (..., 3)
        Desired end-effector position in m.
    V_d : array_like, shape (..., 3)
        Desired end-effector velocity in m/s.
    Kp : array_like, shape (3,) or (..., 3)
        Diagonal of the task-space gain ``K_p`` in 1/s, every entry > 0.
    obstacle : Obstacle or None, optional
        Obstacle to avoid; None (default) gives eq. 4.
    gamma : float, optional
        Subtask exponent rate in 1/m, > 0; default :data:`DEFAULT_GAMMA`.
    kg : float, optional
        Subtask gain, >= 0; default :data:`DEFAULT_KG`.
    weights : array_like, shape (3,) or (..., 3), optional
        ``U_i`` >= 0; default ``(1, 1, 1)``.
    mode : {"segment", "paper"}, optional
        Clearance model, as in :func:`link_clearances`.
    subtask_form : {"sum", "softmin"}, optional
        Subtask, as in :func:`avoidance_velocity`.
    beta : float, optional
        Soft-min sharpness (1/m), for ``"softmin"`` only.
    pinv_method : {"exact", "damped"}, optional
        Passed to :func:`pseudo_inverse` as ``method``.
    damping : float, optional
        Passed to :func:`pseudo_inverse`.
    min_manipulability : float, optional
        Passed to :func:`pseudo_inverse`.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m.

    Returns
    -------
    w_cmd : numpy.ndarray, shape (..., 4)
        Joint speed command (m/s for s1, rad/s for th2..th4).
    f : numpy.ndarray, shape (..., 4)
        Its null-space part (zeros when ``obstacle`` is None).

    Raises
    ------
    SingularConfigurationError
        ``pinv_method="exact"`` at a stretched or folded configuration.
    ValueError
        If ``Kp`` has an entry <= 0, ``gamma`` <= 0, ``kg`` < 0, a method or
        mode is unknown, or an array is malformed.
    TypeError
        If ``obstacle`` is neither None nor an :class:`Obstacle`.
    """
    Kp = _as_batch("Kp", Kp, 3)
    if np.any(Kp <= 0.0):
        raise ValueError(f"Kp (diagonal of K_p) must be > 0 in every entry; got {Kp.tolist()}")
    # Checked even without an obstacle, so a bad setting fails before the obstacle appears.
    _positive("gamma", gamma)
    _positive("kg", kg, allow_zero=True)
    X_d = _as_batch("X_d", X_d, 3)
    V_d = _as_batch("V_d", V_d, 3)
    J = jacobian(q, a)
    J_pinv = pseudo_inverse(J, method=pinv_method, damping=damping, min_manipulability=min_manipulability)
    e = X_d - forward_kinematics(q, a)
    w = np.einsum("...ij,...j->...i", J_pinv, V_d + Kp * e)
    if obstacle is None:
        f = np.zeros_like(w)
    else:
        f = avoidance_velocity(
            q,
            J,
            J_pinv,
            obstacle,
            gamma=gamma,
            kg=kg,
            weights=weights,
            mode=mode,
            subtask_form=subtask_form,
            beta=beta,
            a=a,
        )
    return w + f, f


# --------------------------------------------------------------------------
# private fast path for the blocks
# --------------------------------------------------------------------------
#: The fast path leaves a batch member to the checked functions when its planar
#: Gram matrix ``G = Jp Jp^T`` (plus ``damping^2 I``) has ``tr(G)^2 >= _KAPPA_MAX
#: det(G)``, i.e. a condition number above about ``_KAPPA_MAX``. Its closed-form
#: 2x2 solve and LAPACK's LU then differ by up to ~0.75 kappa eps relative
#: (measured), so below the bound the two agree to ~2e-13; above it the
#: checked path computes the member exactly as :func:`velocity_command` does.
_KAPPA_MAX = 1e3
#: Relative margin on ``min_manipulability`` below which the singularity
#: verdict (raise or not) is left to :func:`~shad_blocks.shad.kinematics.pseudo_inverse`.
_THRESHOLD_MARGIN = 1e-6
#: Column orders (1, 2, 0) and (2, 0, 1), for the cross product of the x and y rows of the lever arms.
_ROT = np.array([1, 2, 0, 2, 0, 1])


class _VCSettings:
    """Validated settings of :func:`_velocity_command_unchecked`, shaped for broadcasting.

    Every per-member value is an array with the batch axis first (length 1
    when the batch shares it), already in the shape it is used in; constants
    are pre-broadcast to the (1, ...) shapes of a single run, where numpy's
    same-shape loops are fastest. Build it with :func:`_prepare_velocity_command`.
    """

    __slots__ = (
        "a",
        "paper",
        "softmin",
        "damped",
        "avoid",
        "mask",
        "ngamma",
        "kgg",
        "nbeta",
        "beta",
        "center",
        "rw",
        "lam2",
        "inv1",
        "kthr",
        "kappa",
        "logU",
    )
    a: NDArray[np.float64]  # link lengths, (1, 2, 3)
    paper: bool  # mode == "paper"
    softmin: bool  # subtask_form == "softmin"
    damped: bool  # pinv_method == "damped"
    avoid: bool  # some member avoids
    mask: NDArray[np.bool_] | None  # (B, 1) avoidance flags when they differ between members
    ngamma: Any  # -gamma
    kgg: Any  # kg * gamma
    nbeta: Any  # -beta, against (B, 3)
    beta: Any
    center: NDArray[np.float64]  # (1 or B, 2, 3)
    rw: NDArray[np.float64]  # radius +- link_width / 2, (1 or B, 3)
    lam2: Any  # damping^2 (0 for the exact pseudo-inverse), against (B, 2)
    inv1: Any  # 1 / (1 + damping^2)
    kthr: Any  # _KAPPA_MAX * (min_manipulability (1 + margin))^2
    kappa: NDArray[np.float64]  # [_KAPPA_MAX]
    logU: NDArray[np.float64] | None  # log(weights), soft-min only


def _per_member(value: ArrayLike) -> Any:
    """A float array (B,), or (1,) for a value shared by the batch (numpy's same-shape loops are fastest)."""
    return np.asarray(value, dtype=float).reshape(-1)


def _prepare_velocity_command(
    weights: NDArray[np.float64],
    *,
    avoid: ArrayLike,
    gamma: ArrayLike,
    kg: ArrayLike,
    beta: ArrayLike,
    center: ArrayLike,
    radius: ArrayLike,
    link_width: ArrayLike,
    damping: ArrayLike,
    min_manipulability: ArrayLike,
    mode: str,
    subtask_form: str,
    pinv_method: str,
    a: NDArray[np.float64],
) -> _VCSettings | None:
    """Arrange already validated settings for :func:`_velocity_command_unchecked`.

    ``avoid``, ``gamma``, ``kg``, ``beta``, ``radius``, ``link_width``,
    ``damping`` and ``min_manipulability`` are floats or arrays (B,) over the
    batch; ``center`` is (2,) or (B, 2); ``weights`` (1 or B, 3); ``a`` (3,).
    Nothing is validated: the caller (the block's setup) has done it. Returns
    None when the fast path can never be used (a soft-min subtask with a
    member whose weights are all zero: the checked function raises for it).
    """
    s = _VCSettings()
    s.a = np.broadcast_to(np.asarray(a, dtype=float), (1, 2, 3)).copy()
    s.paper = mode == "paper"
    s.softmin = subtask_form == "softmin"
    s.damped = pinv_method == "damped"
    on = np.asarray(avoid, dtype=bool)
    s.avoid = bool(np.any(on))
    s.mask = None if (not s.avoid or np.all(on)) else on.reshape(-1, 1)
    gamma_ = _per_member(gamma)
    s.ngamma = -gamma_  # (-gamma) * sum, as in subtask()
    s.kgg = _per_member(kg) * gamma_
    beta_ = _per_member(beta)
    s.beta = beta_
    s.nbeta = -beta_[:, None]
    c = np.asarray(center, dtype=float).reshape(-1, 2)
    s.center = np.broadcast_to(c[:, :, None], (len(c), 2, 3)).copy()  # against (B, xy, link) arrays
    r, lw = (np.asarray(v, dtype=float).reshape(-1, 1) for v in (radius, link_width))
    rw = r - 0.5 * lw if s.paper else r + 0.5 * lw  # as in _closest
    s.rw = np.broadcast_to(rw, (len(rw), 3)).copy()
    lam2 = _per_member(damping) ** 2 if s.damped else np.zeros(1)
    s.lam2 = lam2[:, None]
    s.inv1 = 1.0 / (1.0 + lam2)
    thr = np.zeros(1) if s.damped else _per_member(min_manipulability) * (1.0 + _THRESHOLD_MARGIN)
    s.kthr = _KAPPA_MAX * thr * thr
    s.kappa = np.full(1, _KAPPA_MAX)
    s.logU = None
    if s.softmin:
        U = np.asarray(weights, dtype=float)
        if np.any(np.all(U == 0.0, axis=-1)):
            return None
        with np.errstate(divide="ignore"):
            s.logU = np.log(U)
    return s


def _velocity_command_unchecked(
    q: NDArray[np.float64],
    X_d: NDArray[np.float64],
    V_d: NDArray[np.float64],
    Kp: NDArray[np.float64],
    weights: NDArray[np.float64],
    s: _VCSettings,
) -> tuple[Any, ...] | None:
    """:func:`velocity_command` plus its diagnostics, without validation, for the block.

    ``q`` (B, 4), ``X_d``, ``V_d``, ``Kp`` and ``weights`` (B, 3), any of
    them with a batch axis of 1 instead, and ``s`` from
    :func:`_prepare_velocity_command` (``weights`` must be the array it was
    prepared with). Returns None or ``(w_cmd, f, D, y_a, e, bad)``:

    * ``D`` (:func:`link_clearances`), ``y_a`` (:func:`subtask` /
      :func:`soft_min_subtask`) and ``e = X_d - forward_kinematics(q)`` are
      computed with the same arithmetic as the public functions and are
      bit-identical to them;
    * ``w_cmd`` and ``f`` use closed forms: the 2x2 planar block of ``J J^T``
      is inverted by Cramer's rule and, for the exact pseudo-inverse, the
      null-space projector is ``n n^T / |n|^2`` with ``n`` the null vector of
      the planar Jacobian (the cross product of its rows). They agree with
      :func:`velocity_command` to O(kappa eps), see :data:`_KAPPA_MAX`.

    ``bad`` is None, or a boolean array over the batch (length 1 meaning
    every member) marking the members the fast path does not vouch for: a
    Gram matrix below the singularity threshold or with a condition number
    above :data:`_KAPPA_MAX`, or an obstacle centre exactly on a link (with
    avoidance). Their values are placeholders; the caller recomputes them
    with the checked functions, which raise or compute exactly as they
    always did. The whole call returns None for a non-finite input (the
    checked functions then raise). Nothing warns or raises here.

    Per-member settings in ``s`` make a batch one vectorised evaluation; each
    member's result is the one it would get on its own.
    """
    if not np.isfinite(q).all():  # before cos/sin, which would warn on inf
        return None
    B = q.shape[0]
    # Joint points as in kinematics._points, laid out (B, xy, point).
    phi = np.add.accumulate(q[:, 1:], axis=1)  # np.cumsum without its wrapper
    pts = np.empty((B, 2, 3))
    np.cos(phi, out=pts[:, 0])
    np.sin(phi, out=pts[:, 1])
    pts *= s.a
    np.add.accumulate(pts, axis=2, out=pts)  # joint 3, joint 4, end effector
    start = np.zeros((B, 2, 3))  # base, joint 3, joint 4: where each link starts
    start[:, :, 1:] = pts[:, :, :2]
    ee = pts[:, :, 2]
    e = X_d - np.concatenate((ee, q[:, :1]), axis=1)
    u = V_d + Kp * e
    if not np.isfinite(u).all():
        return None
    # Task part w = J* u. Lever arms r_j = ee - p_j; the planar Jacobian is [-r_y; r_x].
    r = ee[:, :, None] - start
    Sd = np.add.reduce(r * r, axis=2)  # (sum r_x^2, sum r_y^2)
    if s.damped:
        Sd = Sd + s.lam2
    sxy = np.add.reduce(r[:, 0] * r[:, 1], axis=1)
    Sxx, Syy = Sd[:, 0], Sd[:, 1]
    det = Sxx * Syy - sxy * sxy
    tr = Sxx + Syy
    ok = s.kappa * det > tr * tr + s.kthr
    bad = None
    if not ok.all():
        bad = ~ok
        det = np.where(ok, det, 1.0)  # placeholder values, no division by zero
    # (J J^T)^-1 u by Cramer's rule, in the frame rotated by -90 deg: w_j = r_xj y_0 - r_yj y_1.
    ux, uy = u[:, 0], u[:, 1]
    y = np.empty((max(len(det), len(u)), 2))
    np.divide(Syy * uy + sxy * ux, det, out=y[:, 0])
    np.divide(Sxx * ux + sxy * uy, det, out=y[:, 1])
    ry = r * y[:, :, None]
    w = np.empty((len(ry), 4))
    w[:, 0] = u[:, 2] * s.inv1 if s.damped else u[:, 2]
    np.subtract(ry[:, 0], ry[:, 1], out=w[:, 1:])
    # Clearances, as in _closest.
    d = pts - start
    to_c = s.center - start
    length = np.hypot(d[:, 0], d[:, 1])
    tcd = to_c * d
    t = (tcd[:, 0] + tcd[:, 1]) / (length * length)
    if not s.paper:  # np.clip(t, 0, 1) without its wrapper
        np.maximum(t, 0.0, out=t)
        np.minimum(t, 1.0, out=t)
    foot = start + t[:, None, :] * d
    v = s.center - foot
    dist = np.hypot(v[:, 0], v[:, 1])
    if s.paper:
        D = np.abs(d[:, 0] * to_c[:, 1] - d[:, 1] * to_c[:, 0]) / length - s.rw
    else:
        D = dist - s.rw
    # Subtask value, as in subtask / soft_min_subtask.
    if s.softmin:
        z = s.nbeta * D + s.logU
        zmax = np.maximum.reduce(z, axis=-1, keepdims=True)
        ez = np.exp(z - zmax)
        total = np.add.reduce(ez, axis=-1, keepdims=True)
        m = -(zmax[..., 0] + np.log(total[..., 0])) / s.beta
        ya = np.exp(s.ngamma * m)
    else:
        ya = np.exp(s.ngamma * np.add.reduce(weights * D, axis=-1))
    if not s.avoid:
        return w, np.zeros((max(len(w), len(D)), 4)), D, ya, e, bad
    if not np.minimum.reduce(dist, axis=None) > 0.0:  # centre on a link: the gradient takes the link normal
        off = np.minimum.reduce(dist, axis=1) > 0.0
        bad = ~off if bad is None else bad | ~off
        dist = np.where(off[:, None], dist, 1.0)  # placeholder values, no division by zero
    # Clearance gradient: dD_i/dth_j = -(foot_i - p_j) x n_i (_clearance_jacobian) = n_i x (c - p_j),
    # because foot_i - p_j = (c - p_j) - |v_i| n_i. So S_j = sum_{i >= j} U_i dD_i/dth_j = W_j x (c - p_j)
    # with the suffix sums W_j = sum_{i >= j} U_i n_i (p_i instead of U_i for the soft-min).
    Un = ((ez / total if s.softmin else weights) / dist)[:, None, :] * v
    W = np.empty(Un.shape)
    np.add.accumulate(Un[:, :, ::-1], axis=2, out=W[:, :, ::-1])
    S = W[:, 0] * to_c[:, 1] - W[:, 1] * to_c[:, 0]  # J_s = -gamma y_a S
    # f = (I - J*J) g = k_g gamma y_a^2 P S, P = I - J*J (symmetric; a projector for the exact J*).
    if s.damped:
        fp = _damped_projection(_damped_projection(S, r, Sd, sxy, det), r, Sd, sxy, det)
    else:
        # P = n n^T / |n|^2 with n = r_x x r_y, the null vector of [-r_y; r_x].
        rr = r.take(_ROT, axis=2)
        n = rr[:, 0, :3] * rr[:, 1, 3:] - rr[:, 1, :3] * rr[:, 0, 3:]
        nn = np.add.reduce(n * n, axis=1)  # = det(Jp Jp^T) (Cauchy-Binet)
        if bad is not None:
            nn = np.where(bad, 1.0, nn)
        fp = (np.add.reduce(n * S, axis=1) / nn)[:, None] * n
    fp = (s.kgg * (ya * ya))[:, None] * fp
    f = np.zeros((len(fp), 4))
    f[:, 1:] = fp
    if s.mask is not None:
        f = np.where(s.mask, f, 0.0)
    return w + f, f, D, ya, e, bad


def _damped_projection(
    x: NDArray[np.float64],
    r: NDArray[np.float64],
    Sd: NDArray[np.float64],
    sxy: NDArray[np.float64],
    det: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``(I - Jp^T (Jp Jp^T + lambda^2 I)^-1 Jp) x`` over the planar joints (damped pseudo-inverse)."""
    gx = np.add.reduce(r * x[:, None, :], axis=2)  # (r_x . x, r_y . x)
    y = (Sd[:, ::-1] * gx - sxy[:, None] * gx[:, ::-1]) / det[:, None]
    return x - np.add.reduce(r * y[:, :, None], axis=1)


# --------------------------------------------------------------------------
# scalar fast path: a batch of one in Python floats
# --------------------------------------------------------------------------
def _scalar_velocity_settings(s: _VCSettings, weights: NDArray[np.float64]) -> tuple[Any, ...] | None:
    """The settings of :func:`_velocity_command_scalar` as Python floats, or None for a batch.

    None when any per-member setting (or ``weights``) has more than one row:
    such runs stay on the vectorised path.
    """
    per_member = (s.ngamma, s.kgg, s.beta, s.center, s.rw, s.lam2, s.inv1, s.kthr, weights)
    if any(len(v) != 1 for v in per_member) or s.mask is not None:
        return None
    a = s.a[0, 0].tolist()
    cx, cy = float(s.center[0, 0, 0]), float(s.center[0, 1, 0])
    logU = None if s.logU is None else s.logU[0].tolist()
    return (
        a,
        cx,
        cy,
        s.rw[0].tolist(),
        s.paper,
        s.softmin,
        s.damped,
        s.avoid,
        float(s.ngamma[0]),
        float(s.kgg[0]),
        float(s.beta[0]),
        float(s.nbeta[0, 0]),
        float(s.lam2[0, 0]),
        float(s.inv1[0]),
        float(s.kthr[0]),
        float(s.kappa[0]),
        np.asarray(weights, dtype=float)[0].tolist(),
        logU,
    )


#: numpy's own exp, log and hypot (the math module's differ from them in the last bit for some arguments)
_exp, _log, _hypot = np.exp, np.log, np.hypot
#: the scalar path's cos, sin (see kinematics._cos) and isfinite, bound once: module attribute look-ups per call add up
_cos, _sin, _isfinite = kin._cos, kin._sin, math.isfinite


def _velocity_command_scalar(
    q: list[float], X_d: list[float], V_d: list[float], Kp: list[float], k: tuple[Any, ...]
) -> tuple[list[float], list[float], list[float], list[float], list[float]] | None:
    """:func:`_velocity_command_unchecked` for a batch of one, in Python floats.

    ``q`` (4 floats), ``X_d``, ``V_d``, ``Kp`` (3 floats each) and ``k`` from
    :func:`_scalar_velocity_settings`. Every value is computed by the same
    IEEE operations in the same order as the vectorised path (numpy's sums of
    three are sequential; ``exp``, ``log`` and ``hypot`` are numpy's own,
    called on the floats), so ``(w_cmd, f, D, y_a, e)`` are bit-identical to
    its batch-of-one result, and a member of a batched run equals its single
    run. Each is a flat list (``[y_a]`` too), as the scalar protocol of
    :mod:`shad_blocks.core.codegen` returns them. Returns None wherever the
    vectorised path would flag the member (non-finite input, ill-conditioned
    Gram matrix, centre on a link): the caller then takes the vectorised
    path, which handles those.
    """
    q0, q1, q2, q3 = q
    if not _isfinite(q0 + q1 + q2 + q3):  # NaN or inf somewhere (or an overflowing sum: just slower)
        return None
    a, cx, cy, rw, paper, softmin, damped, avoid, ngamma, kgg, beta, nbeta, lam2, inv1, kthr, kappa, U, logU = k
    # Joint points: link vectors a_i (cos phi_i, sin phi_i), summed from the base.
    phi1 = q1 + q2
    phi2 = phi1 + q3
    a0, a1, a2 = a
    x0 = _cos(q1) * a0
    y0 = _sin(q1) * a0
    x1 = x0 + _cos(phi1) * a1
    y1 = y0 + _sin(phi1) * a1
    x2 = x1 + _cos(phi2) * a2
    y2 = y1 + _sin(phi2) * a2
    e0, e1, e2 = X_d[0] - x2, X_d[1] - y2, X_d[2] - q0
    ux = V_d[0] + Kp[0] * e0
    uy = V_d[1] + Kp[1] * e1
    uz = V_d[2] + Kp[2] * e2
    if not _isfinite(ux + uy + uz):
        return None
    # Lever arms from the revolute axes (base, joint 3, joint 4) to the end effector (v - 0.0 is v, bit for bit).
    rx0, rx1, rx2 = x2, x2 - x0, x2 - x1
    ry0, ry1, ry2 = y2, y2 - y0, y2 - y1
    Sxx = (rx0 * rx0 + rx1 * rx1) + rx2 * rx2
    Syy = (ry0 * ry0 + ry1 * ry1) + ry2 * ry2
    if damped:
        Sxx = Sxx + lam2
        Syy = Syy + lam2
    sxy = (rx0 * ry0 + rx1 * ry1) + rx2 * ry2
    det = Sxx * Syy - sxy * sxy
    tr = Sxx + Syy
    if not kappa * det > tr * tr + kthr:
        return None
    g0 = (Syy * uy + sxy * ux) / det
    g1 = (Sxx * ux + sxy * uy) / det
    w0, w1, w2, w3 = uz * inv1 if damped else uz, rx0 * g0 - ry0 * g1, rx1 * g0 - ry1 * g1, rx2 * g0 - ry2 * g1
    # Clearances: closest point of each link (from start p to end p + d) to the centre.
    dx0, dx1, dx2 = x0, x1 - x0, x2 - x1
    dy0, dy1, dy2 = y0, y1 - y0, y2 - y1
    tcx0, tcx1, tcx2 = cx, cx - x0, cx - x1
    tcy0, tcy1, tcy2 = cy, cy - y0, cy - y1
    l0, l1, l2 = _hypot((dx0, dx1, dx2), (dy0, dy1, dy2)).tolist()
    t0 = (tcx0 * dx0 + tcy0 * dy0) / (l0 * l0)
    t1 = (tcx1 * dx1 + tcy1 * dy1) / (l1 * l1)
    t2 = (tcx2 * dx2 + tcy2 * dy2) / (l2 * l2)
    if not paper:  # np.maximum(t, 0.0) then np.minimum(t, 1.0), NaN and signed zeros included
        t0 = t0 if t0 > 0.0 or t0 != t0 else 0.0
        t1 = t1 if t1 > 0.0 or t1 != t1 else 0.0
        t2 = t2 if t2 > 0.0 or t2 != t2 else 0.0
        t0 = t0 if t0 < 1.0 or t0 != t0 else 1.0
        t1 = t1 if t1 < 1.0 or t1 != t1 else 1.0
        t2 = t2 if t2 < 1.0 or t2 != t2 else 1.0
    # From the closest point start + t d to the centre.
    vx0, vx1, vx2 = cx - (0.0 + t0 * dx0), cx - (x0 + t1 * dx1), cx - (x1 + t2 * dx2)
    vy0, vy1, vy2 = cy - (0.0 + t0 * dy0), cy - (y0 + t1 * dy1), cy - (y1 + t2 * dy2)
    dist0, dist1, dist2 = _hypot((vx0, vx1, vx2), (vy0, vy1, vy2)).tolist()
    if paper:
        D0 = abs(dx0 * tcy0 - dy0 * tcx0) / l0 - rw[0]
        D1 = abs(dx1 * tcy1 - dy1 * tcx1) / l1 - rw[1]
        D2 = abs(dx2 * tcy2 - dy2 * tcx2) / l2 - rw[2]
    else:
        D0, D1, D2 = dist0 - rw[0], dist1 - rw[1], dist2 - rw[2]
    # Subtask value.
    if softmin:
        z0, z1, z2 = nbeta * D0 + logU[0], nbeta * D1 + logU[1], nbeta * D2 + logU[2]
        zmax = z0 if z0 > z1 or z0 != z0 else z1  # np.maximum.reduce
        zmax = zmax if zmax > z2 or zmax != zmax else z2
        ez0, ez1, ez2 = _exp((z0 - zmax, z1 - zmax, z2 - zmax)).tolist()
        total = (ez0 + ez1) + ez2
        m = -(zmax + float(_log(total))) / beta
        ya = float(_exp(ngamma * m))
    else:
        ya = float(_exp(ngamma * ((U[0] * D0 + U[1] * D1) + U[2] * D2)))
    if not avoid:
        return [w0, w1, w2, w3], [0.0, 0.0, 0.0, 0.0], [D0, D1, D2], [ya], [e0, e1, e2]
    if not (dist0 > 0.0 and dist1 > 0.0 and dist2 > 0.0):  # centre on a link: the vectorised path
        return None
    # Suffix sums W_j = sum_{i >= j} U_i n_i and S_j = W_j x (c - p_j), as in the vectorised path.
    if softmin:
        wd2 = ez2 / total / dist2
        wd1 = ez1 / total / dist1
        wd0 = ez0 / total / dist0
    else:
        wd2 = U[2] / dist2
        wd1 = U[1] / dist1
        wd0 = U[0] / dist0
    Wx2 = wd2 * vx2
    Wy2 = wd2 * vy2
    Wx1 = Wx2 + wd1 * vx1
    Wy1 = Wy2 + wd1 * vy1
    Wx0 = Wx1 + wd0 * vx0
    Wy0 = Wy1 + wd0 * vy0
    S0 = Wx0 * tcy0 - Wy0 * tcx0
    S1 = Wx1 * tcy1 - Wy1 * tcx1
    S2 = Wx2 * tcy2 - Wy2 * tcx2
    if damped:
        p = (S0, S1, S2)
        for _ in range(2):  # _damped_projection applied twice
            gx = (rx0 * p[0] + rx1 * p[1]) + rx2 * p[2]
            gy = (ry0 * p[0] + ry1 * p[1]) + ry2 * p[2]
            hx = (Syy * gx - sxy * gy) / det
            hy = (Sxx * gy - sxy * gx) / det
            p = (p[0] - (rx0 * hx + ry0 * hy), p[1] - (rx1 * hx + ry1 * hy), p[2] - (rx2 * hx + ry2 * hy))
        fp0, fp1, fp2 = p
    else:
        # n = r_x x r_y, the null vector of the planar Jacobian.
        n0 = rx1 * ry2 - ry1 * rx2
        n1 = rx2 * ry0 - ry2 * rx0
        n2 = rx0 * ry1 - ry0 * rx1
        coef = ((n0 * S0 + n1 * S1) + n2 * S2) / ((n0 * n0 + n1 * n1) + n2 * n2)
        fp0, fp1, fp2 = coef * n0, coef * n1, coef * n2
    gain = kgg * (ya * ya)
    f1, f2, f3 = gain * fp0, gain * fp1, gain * fp2
    return [w0 + 0.0, w1 + f1, w2 + f2, w3 + f3], [0.0, f1, f2, f3], [D0, D1, D2], [ya], [e0, e1, e2]
