"""Kinematics of the SHAD robot (PRRR), vectorised over a leading batch axis.

The robot (paper Sec. 2.1, Table II) has joints ``q = [s1, th2, th3, th4]``:
``s1`` is prismatic along z, ``th2..th4`` are *relative* revolute angles about
z. The task is the end-effector position ``X = [x, y, z]``::

    x = a2 c2 + a3 c23 + a4 c234
    y = a2 s2 + a3 s23 + a4 s234
    z = s1

with ``c23 = cos(th2 + th3)`` etc. All quantities are SI (m, rad, s). Every
function accepts arrays with any leading batch shape ``(...)``: ``q`` has
shape ``(..., 4)`` and the results carry the same leading shape.

Singularities
-------------
``J J^T`` is block diagonal (the z row is ``[1, 0, 0, 0]`` and the planar rows
have a zero s1 column), so ``det(J J^T) = det(Jp Jp^T)`` with ``Jp`` the planar
2x3 block. It vanishes exactly when the base axis, joint 3, joint 4 and the end
effector are collinear, i.e. ``th3`` and ``th4`` are both 0 or pi (stretched or
folded arm). :func:`pseudo_inverse` either refuses such configurations
(``method="exact"``, eq. 1) or regularises them (``method="damped"``).
"""

from __future__ import annotations

import itertools
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "LINKS",
    "SingularConfigurationError",
    "joint_points",
    "forward_kinematics",
    "jacobian",
    "manipulability",
    "pseudo_inverse",
    "null_space_projector",
    "inverse_kinematics",
    "start_configuration",
]

#: Link lengths (a2, a3, a4) in metres, paper Table II (800, 700, 500 mm).
LINKS: tuple[float, float, float] = (0.8, 0.7, 0.5)

_PINV_METHODS = ("exact", "damped")


class SingularConfigurationError(ValueError):
    """The Jacobian is (numerically) rank deficient, so eq. 1 has no solution."""


# --------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------
def _as_batch(name: str, value: ArrayLike, last: int | tuple[int, ...]) -> NDArray[np.float64]:
    """Return ``value`` as a finite float array whose trailing shape is ``last``."""
    arr = np.asarray(value, dtype=float)
    tail = (last,) if isinstance(last, int) else last
    if arr.ndim < len(tail) or arr.shape[arr.ndim - len(tail) :] != tail:
        shape = ", ".join(str(n) for n in tail)
        raise ValueError(f"{name} must have shape (..., {shape}); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")
    return arr


def _links(a: ArrayLike) -> NDArray[np.float64]:
    """Validate the link lengths: three finite, strictly positive numbers."""
    arr = np.asarray(a, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"a (link lengths a2, a3, a4) must have shape (3,); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ValueError(f"a (link lengths a2, a3, a4) must be finite and > 0; got {arr.tolist()}")
    return arr


def _positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Validate a finite scalar that must be > 0 (or >= 0)."""
    v = float(value)
    ok = np.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}; got {value!r}")
    return v


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    """Validate a string option against its allowed values."""
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}; got {value!r}")
    return value


def _fmt(vec: NDArray[np.float64]) -> str:
    """Format a small vector for an error message, e.g. ``(2.1000, 0.0000, 0.0000)``."""
    return "(" + ", ".join(f"{float(v):.4f}" for v in np.ravel(vec)) + ")"


# --------------------------------------------------------------------------
# position level
# --------------------------------------------------------------------------
def joint_points(q: ArrayLike, a: ArrayLike = LINKS) -> NDArray[np.float64]:
    """Planar positions of the joint axes and of the end effector.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Joint coordinates ``[s1, th2, th3, th4]`` (m, rad, rad, rad).
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m; default :data:`LINKS`.

    Returns
    -------
    numpy.ndarray, shape (..., 4, 2)
        Rows: base joint axis (always ``(0, 0)``), joint 3, joint 4, end
        effector, as ``(x, y)`` in m. Link ``i`` (0-based) runs from row ``i``
        to row ``i + 1``.

    Raises
    ------
    ValueError
        If ``q`` does not have shape (..., 4) or is not finite, or if ``a`` is
        not three positive lengths.
    """
    return _points(_as_batch("q", q, 4), _links(a))


def _points(q: NDArray[np.float64], a: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`joint_points` for already validated ``q`` and ``a``."""
    pts = np.swapaxes(_planar_points(q, a), -1, -2)
    return np.concatenate((np.zeros(q.shape[:-1] + (1, 2)), pts), axis=-2)


def _planar_points(q: NDArray[np.float64], a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Joint 3, joint 4 and the end effector as the columns of an (..., 2, 3) array (rows x, y).

    The one definition of the SHAD position kinematics: :func:`forward_kinematics`,
    :func:`joint_points`, :func:`jacobian`, the avoidance and the blocks all
    start here. ``q`` (..., 4) must be finite and ``a`` (3,) validated; nothing
    is checked. The (xy, point) layout keeps every later sum over the points a
    reduction along the last axis. ``a`` may also be :func:`_link_scale` of
    the lengths (the blocks' per-run constant, for ``q`` of two dimensions):
    the same values, without numpy's broadcast of a (3,) row on every call.
    """
    phi = np.add.accumulate(q[..., 1:], axis=-1)  # absolute link angles (np.cumsum without its wrapper)
    pts = np.empty(q.shape[:-1] + (2, 3))
    np.cos(phi, out=pts[..., 0, :])
    np.sin(phi, out=pts[..., 1, :])
    pts *= a  # the link vectors; their running sum gives the joint positions
    np.add.accumulate(pts, axis=-1, out=pts)
    return pts


def _link_scale(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Validated link lengths as a (1, 2, 3) array, the shape of one member's points in :func:`_planar_points`."""
    return np.array(np.broadcast_to(a, (1, 2, 3)))


def _link_starts(pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """The start of each link (base, joint 3, joint 4) in the layout of :func:`_planar_points`."""
    start = np.zeros(pts.shape)
    start[..., 1:] = pts[..., :2]
    return start


def _forward_kinematics(q: NDArray[np.float64], a: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`forward_kinematics` for a finite ``q`` (..., 4) and validated ``a``: the blocks' per-tick call."""
    return np.concatenate((_planar_points(q, a)[..., 2], q[..., :1]), axis=-1)


def _jacobian(pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`jacobian` from the points of :func:`_planar_points`."""
    r = pts[..., 2:3] - _link_starts(pts)  # lever arms from each revolute axis to the end effector
    J = np.zeros(pts.shape[:-2] + (3, 4))
    J[..., 0, 1:] = -r[..., 1, :]
    J[..., 1, 1:] = r[..., 0, :]
    J[..., 2, 0] = 1.0
    return J


def forward_kinematics(q: ArrayLike, a: ArrayLike = LINKS) -> NDArray[np.float64]:
    """End-effector position ``X = [x, y, z]``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Joint coordinates ``[s1, th2, th3, th4]``.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m; default :data:`LINKS`.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        ``[x, y, z]`` in m, with ``z = s1``.

    Raises
    ------
    ValueError
        If ``q`` or ``a`` is malformed (see :func:`joint_points`).
    """
    return _forward_kinematics(_as_batch("q", q, 4), _links(a))


def jacobian(q: ArrayLike, a: ArrayLike = LINKS) -> NDArray[np.float64]:
    """Analytic Jacobian ``J = dX/dq``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Joint coordinates ``[s1, th2, th3, th4]``.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m; default :data:`LINKS`.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 4)
        Column 0 is ``[0, 0, 1]`` (s1 moves z only); column ``j`` (j = 1..3)
        is ``[-(y_ee - y_j), x_ee - x_j, 0]``: the end-effector velocity for a
        unit rate of the revolute joint at point ``j - 1`` of
        :func:`joint_points`.

    Raises
    ------
    ValueError
        If ``q`` or ``a`` is malformed (see :func:`joint_points`).
    """
    return _jacobian(_planar_points(_as_batch("q", q, 4), _links(a)))


def _gram_sqrt_det(J: NDArray[np.float64]) -> NDArray[np.float64]:
    """``sqrt(det(J J^T))`` via Cauchy-Binet: a sum of squared maximal minors.

    Written this way (instead of ``det(J @ J.T)``) so that the result is never
    negative from round-off and is exactly zero for exactly dependent rows.
    """
    m, n = J.shape[-2:]
    if m == 2:
        # 2x2 minors of a 2 x n matrix.
        i, j = np.triu_indices(n, k=1)
        minors = J[..., 0, i] * J[..., 1, j] - J[..., 0, j] * J[..., 1, i]
    else:
        cols = itertools.combinations(range(n), m)
        minors = np.linalg.det(np.stack([J[..., :, list(c)] for c in cols], axis=-3))
    return np.sqrt(np.sum(minors**2, axis=-1))


def manipulability(q: ArrayLike, a: ArrayLike = LINKS) -> NDArray[np.float64]:
    """Yoshikawa manipulability of the planar arm, ``sqrt(det(Jp Jp^T))``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Joint coordinates ``[s1, th2, th3, th4]``.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m; default :data:`LINKS`.

    Returns
    -------
    numpy.ndarray, shape (...)
        Manipulability in m^2 (``Jp`` is the 2x3 planar block of
        :func:`jacobian`). Zero when the arm is stretched or folded; equal to
        ``sqrt(det(J J^T))`` of the full Jacobian because the z row decouples.

    Raises
    ------
    ValueError
        If ``q`` or ``a`` is malformed (see :func:`joint_points`).
    """
    return _gram_sqrt_det(jacobian(q, a)[..., :2, 1:])


# --------------------------------------------------------------------------
# velocity level
# --------------------------------------------------------------------------
def pseudo_inverse(
    J: ArrayLike,
    *,
    method: Literal["exact", "damped"] = "exact",
    damping: float = 1e-3,
    min_manipulability: float = 1e-6,
) -> NDArray[np.float64]:
    """Right pseudo-inverse ``J*`` of the task Jacobian.

    Parameters
    ----------
    J : array_like, shape (..., 3, 4)
        Task Jacobian(s), e.g. from :func:`jacobian`.
    method : {"exact", "damped"}, optional
        ``"exact"`` (default): eq. 1, ``J* = J^T (J J^T)^-1``; satisfies
        ``J J* = I`` (eq. 5a) and ``J (I - J* J) = 0`` (eq. 5b) to round-off,
        and refuses near-singular Jacobians. ``"damped"``: damped least
        squares ``J* = J^T (J J^T + damping^2 I)^-1``; finite everywhere, but
        ``J J* = I - damping^2 (J J^T + damping^2 I)^-1`` is no longer the
        identity, so the task is tracked with a small error and the null-space
        term leaks into the task by ``O(damping^2 / sigma_min^2)``.
    damping : float, optional
        Damping factor lambda of ``"damped"``, in the units of J's singular
        values (m for the planar block); must be > 0. Ignored by ``"exact"``.
    min_manipulability : float, optional
        ``"exact"`` raises when ``sqrt(det(J J^T))`` (m^2) of any batch member
        is below this threshold; must be >= 0. Ignored by ``"damped"``.

    Returns
    -------
    numpy.ndarray, shape (..., 4, 3)
        The pseudo-inverse, same leading shape as ``J``.

    Raises
    ------
    SingularConfigurationError
        ``method="exact"`` and some member's ``sqrt(det(J J^T))`` is below
        ``min_manipulability``.
    ValueError
        If ``J`` is not (..., 3, 4) and finite, ``method`` is unknown, or
        ``damping`` / ``min_manipulability`` are out of range.
    """
    J = _as_batch("J", J, (3, 4))
    _check_choice("method", method, _PINV_METHODS)
    JJt = J @ np.swapaxes(J, -1, -2)
    if method == "exact":
        threshold = _positive("min_manipulability", min_manipulability, allow_zero=True)
        w = _gram_sqrt_det(J)
        # A zero threshold still must not let an exactly singular J reach solve().
        bad = (w < threshold) | (w == 0.0)
        if np.any(bad):
            # Report the worst member so the user sees how far from the threshold it is.
            idx = np.unravel_index(np.argmin(np.where(bad, w, np.inf)), w.shape)
            _raise_singular(float(w[idx]), idx if w.ndim else None, threshold)
    else:
        lam = _positive("damping", damping)
        JJt = JJt + lam**2 * np.eye(3)
    # J* = J^T A^-1 = (A^-1 J)^T because A = J J^T (+ lambda^2 I) is symmetric.
    return np.swapaxes(np.linalg.solve(JJt, J), -1, -2)


def _raise_singular(w: float, index: tuple[Any, ...] | None, threshold: float) -> None:
    """Raise the error of eq. 1 at a singular member (``index`` None for an unbatched call)."""
    where = "" if index is None else f" at batch index {tuple(int(i) for i in index)}"
    raise SingularConfigurationError(
        f"J is singular: manipulability sqrt(det(J J^T)) = {w:.3e} m^2{where}"
        f" is below min_manipulability = {threshold:.3e} m^2 (arm stretched or"
        ' folded); use method="damped" to regularise the pseudo-inverse'
    )


def null_space_projector(J: ArrayLike, J_pinv: ArrayLike) -> NDArray[np.float64]:
    """Null-space projector ``I - J* J`` (eq. 5b, 6b).

    Parameters
    ----------
    J : array_like, shape (..., 3, 4)
        Task Jacobian.
    J_pinv : array_like, shape (..., 4, 3)
        Its pseudo-inverse from :func:`pseudo_inverse`. With the exact
        pseudo-inverse the result is symmetric, idempotent and ``J P = 0``;
        with the damped one these hold only approximately.

    Returns
    -------
    numpy.ndarray, shape (..., 4, 4)
        ``I - J_pinv @ J`` (leading shapes broadcast).

    Raises
    ------
    ValueError
        If ``J`` is not (..., 3, 4) or ``J_pinv`` not (..., 4, 3), or either
        is not finite.
    """
    J = _as_batch("J", J, (3, 4))
    J_pinv = _as_batch("J_pinv", J_pinv, (4, 3))
    return np.eye(4) - J_pinv @ J


# --------------------------------------------------------------------------
# inverse kinematics (for start configurations)
# --------------------------------------------------------------------------
def _check_reach(X: NDArray[np.float64], a: NDArray[np.float64], tol: float) -> None:
    """Raise if any planar target lies outside the annulus the arm can reach."""
    r = np.hypot(X[..., 0], X[..., 1])
    r_max = float(np.sum(a))
    # Inner hole: exists only if one link is longer than the other two together.
    r_min = max(0.0, float(2.0 * np.max(a) - np.sum(a)))
    out = (r > r_max + tol) | (r < r_min - tol)
    if np.any(out):
        idx = np.argwhere(out)[0] if out.ndim else ()
        target = X[tuple(idx)]
        raise ValueError(
            f"X target {_fmt(target)} m is out of reach: planar radius"
            f" {float(r[tuple(idx)]):.4f} m is outside [{r_min:.4f}, {r_max:.4f}] m"
            f" (a2+a3+a4 = {r_max:.4f} m)"
        )


def inverse_kinematics(
    X: ArrayLike,
    elbow_hint_q: ArrayLike,
    a: ArrayLike = LINKS,
    *,
    tol: float = 1e-12,
    max_iter: int = 200,
    damping: float = 1e-4,
) -> NDArray[np.float64]:
    """Numerical inverse kinematics: a configuration near a hint reaching ``X``.

    ``s1 = z`` is set directly; the planar angles are found by damped Newton
    (Levenberg-Marquardt) steps ``dq = Jp^T (Jp Jp^T + damping^2 I)^-1 e``
    started at the hint. Each step is the minimum-norm correction, so the
    solution stays close to the hint (it is not the exact nearest solution).
    Steps are limited to 0.5 rad so that the iteration does not jump to
    another branch. The whole batch is iterated together.

    Parameters
    ----------
    X : array_like, shape (..., 3)
        Target end-effector positions ``[x, y, z]`` in m.
    elbow_hint_q : array_like, shape (..., 4)
        Starting configuration(s); broadcast against ``X``. Its ``s1`` is
        ignored. Choose it on the intended elbow/wrist branch and away from
        the stretched/folded singularity.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m; default :data:`LINKS`.
    tol : float, optional
        Convergence threshold on the planar position error (m); > 0.
    max_iter : int, optional
        Maximum number of iterations; >= 1.
    damping : float, optional
        Levenberg-Marquardt damping (m); > 0.

    Returns
    -------
    numpy.ndarray, shape (..., 4)
        Joint coordinates with ``forward_kinematics(q) == X`` to ``tol``.

    Raises
    ------
    ValueError
        If a target is outside the reachable annulus (message names the
        target), if the iteration does not converge for a target (e.g. a
        target on the boundary approached from a poor hint), or if an
        argument is malformed.
    """
    X = _as_batch("X", X, 3)
    hint = _as_batch("elbow_hint_q", elbow_hint_q, 4)
    a = _links(a)
    tol = _positive("tol", tol)
    lam = _positive("damping", damping)
    if int(max_iter) < 1:
        raise ValueError(f"max_iter must be >= 1; got {max_iter!r}")
    _check_reach(X, a, tol)
    shape = np.broadcast_shapes(X.shape[:-1], hint.shape[:-1])
    X = np.broadcast_to(X, shape + (3,))
    q = np.array(np.broadcast_to(hint, shape + (4,)))
    q[..., 0] = X[..., 2]
    for _ in range(int(max_iter)):
        err = X[..., :2] - forward_kinematics(q, a)[..., :2]
        if np.all(np.linalg.norm(err, axis=-1) <= tol):
            return q
        Jp = jacobian(q, a)[..., :2, 1:]
        A = Jp @ np.swapaxes(Jp, -1, -2) + lam**2 * np.eye(2)
        dq = np.einsum("...ji,...j->...i", Jp, np.linalg.solve(A, err[..., None])[..., 0])
        # Limit the step so one iteration cannot leap to another IK branch.
        scale = np.minimum(1.0, 0.5 / np.maximum(np.max(np.abs(dq), axis=-1), 1e-300))
        q[..., 1:] += scale[..., None] * dq
    err = np.linalg.norm(X[..., :2] - forward_kinematics(q, a)[..., :2], axis=-1)
    bad = np.argwhere(err > tol)[0] if err.ndim else ()
    raise ValueError(
        f"inverse_kinematics did not converge for X target"
        f" {_fmt(X[tuple(bad)])} m (residual {float(err[tuple(bad)]):.2e} m"
        f" after {int(max_iter)} iterations); the target may be unreachable from this"
        " elbow_hint_q (try another hint, or a larger max_iter)"
    )


def start_configuration(
    x: ArrayLike,
    y: ArrayLike,
    z: ArrayLike = 0.0,
    *,
    th4: ArrayLike = 0.0,
    elbow_up: bool = True,
    a: ArrayLike = LINKS,
) -> NDArray[np.float64]:
    """Closed-form configuration reaching ``(x, y, z)`` with a chosen wrist angle.

    With ``th4`` fixed, joint 3 to the end effector is one rigid link of length
    ``L = |a3 + a4 exp(i th4)|``, so the arm is a two-link arm (a2, L) solved
    by the law of cosines.

    Parameters
    ----------
    x, y : array_like
        Planar target in m; broadcast together with ``z`` and ``th4``.
    z : array_like, optional
        Height in m (``s1 = z``); default 0.
    th4 : array_like, optional
        Relative wrist angle in rad; default 0 (links 2 and 3 aligned).
    elbow_up : bool, optional
        True (default) puts joint 3 on the counter-clockwise side of the line
        from the base to the target (seen from +z; "above" it for a target on
        the +x axis); False mirrors the arm about that line.
    a : array_like, shape (3,), optional
        Link lengths ``(a2, a3, a4)`` in m; default :data:`LINKS`.

    Returns
    -------
    numpy.ndarray, shape (..., 4)
        ``[s1, th2, th3, th4]``.

    Raises
    ------
    ValueError
        If a target cannot be reached with this ``th4`` (message names the
        target and the reachable radii), or an argument is not finite.
    """
    a = _links(a)
    x, y, z, th4 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, z, th4)))
    for name, v in (("x", x), ("y", y), ("z", z), ("th4", th4)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} contains non-finite values (NaN or inf)")
    a2, a3, a4 = a
    # Virtual link from joint 3 to the end effector.
    L = np.hypot(a3 + a4 * np.cos(th4), a4 * np.sin(th4))
    delta = np.arctan2(a4 * np.sin(th4), a3 + a4 * np.cos(th4))
    r2 = x**2 + y**2
    c = (r2 - a2**2 - L**2) / (2.0 * a2 * L)
    out = np.abs(c) > 1.0 + 1e-12
    if np.any(out):
        idx = tuple(np.argwhere(out)[0]) if out.ndim else ()
        raise ValueError(
            f"target (x, y) = ({float(x[idx]):.4f}, {float(y[idx]):.4f}) m is out of reach with"
            f" th4 = {float(th4[idx]):.4f} rad: planar radius {float(np.sqrt(r2[idx])):.4f} m is"
            f" outside [{float(abs(a2 - L[idx])):.4f}, {float(a2 + L[idx]):.4f}] m"
        )
    # phi: angle of the virtual link relative to link 2; phi < 0 lifts the elbow
    # counter-clockwise of the base-to-target line.
    phi = np.arccos(np.clip(c, -1.0, 1.0)) * (-1.0 if elbow_up else 1.0)
    th2 = np.arctan2(y, x) - np.arctan2(L * np.sin(phi), a2 + L * np.cos(phi))
    return np.stack((z, th2, phi - delta, th4), axis=-1)
