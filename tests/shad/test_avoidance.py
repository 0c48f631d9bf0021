"""Tests of shad_blocks.shad.avoidance (paper eq. 4, 6a-8) against independent computations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from shad_blocks.shad import avoidance as av
from shad_blocks.shad import kinematics as kin

# Link 1 along +x from (0, 0) to (0.8, 0); links 2 and 3 vertical at x = 0.8,
# from y = 0 to 0.7 and from 0.7 to 1.2.
Q_L = np.array([0.0, 0.0, np.pi / 2, 0.0])
SMALL = dict(radius=0.1, link_width=0.09)  # r + w/2 = 0.145, r - w/2 = 0.055


def random_q(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack((rng.uniform(-1.0, 1.0, n), rng.uniform(-np.pi, np.pi, (n, 3))))


def nonsingular_q(n: int, seed: int) -> np.ndarray:
    q = random_q(4 * n, seed)
    q = q[kin.manipulability(q) > 0.05][:n]
    assert len(q) == n
    return q


def central_difference(fun, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """d fun / dq by central differences, batched: result (..., *fun_shape, 4)."""
    eye = np.eye(4)
    plus = fun(q[..., None, :] + h * eye)
    minus = fun(q[..., None, :] - h * eye)
    return np.moveaxis((plus - minus) / (2 * h), q.ndim - 1, -1)


def segment_parameters(q: np.ndarray, center) -> np.ndarray:
    """Unclipped projection parameter t of the centre on each link, computed from scratch."""
    pts = kin.joint_points(q)
    start, d = pts[..., :3, :], pts[..., 1:, :] - pts[..., :3, :]
    return np.sum((np.asarray(center) - start) * d, axis=-1) / np.sum(d * d, axis=-1)


def away_from_switches(q: np.ndarray, center) -> np.ndarray:
    """Members whose closest points are all clear of the regime switches t = 0 and t = 1."""
    t = segment_parameters(q, center)
    return np.all((np.abs(t) > 1e-3) & (np.abs(t - 1.0) > 1e-3), axis=-1)


# --------------------------------------------------------------------------
# Obstacle
# --------------------------------------------------------------------------
def test_obstacle_defaults_and_frozen() -> None:
    ob = av.Obstacle()
    assert (ob.center, ob.radius, ob.link_width) == ((0.75, 0.0), 0.275, 0.09)
    with pytest.raises(dataclasses.FrozenInstanceError):
        ob.radius = 1.0  # type: ignore[misc]
    assert hash(av.Obstacle(center=np.array([0.75, 0.0]))) == hash(ob)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(radius=0.0), r"Obstacle\.radius must be finite and > 0"),
        (dict(radius=np.inf), r"Obstacle\.radius must be finite and > 0"),
        (dict(link_width=-0.01), r"Obstacle\.link_width must be finite and >= 0"),
        (dict(center=(np.nan, 0.0)), r"Obstacle\.center must be two finite numbers"),
        (dict(center=(1.0, 2.0, 3.0)), r"Obstacle\.center must be two finite numbers"),
    ],
)
def test_obstacle_validation_names_field(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        av.Obstacle(**kwargs)


# --------------------------------------------------------------------------
# clearances
# --------------------------------------------------------------------------
def test_clearance_obstacle_above_link_middle() -> None:
    ob = av.Obstacle(center=(0.4, 0.5), **SMALL)
    # Link 1: foot (0.4, 0) -> 0.5; link 2 (x = 0.8, y in [0, 0.7]): 0.4;
    # link 3 (x = 0.8, y in [0.7, 1.2]): end point (0.8, 0.7) -> hypot(0.4, 0.2).
    np.testing.assert_allclose(
        link := av.link_clearances(Q_L, ob), [0.355, 0.255, np.hypot(0.4, 0.2) - 0.145], atol=1e-15
    )
    assert link.shape == (3,)
    # Eq. 8: line distances 0.5, 0.4, 0.4 (links 2, 3 vertical), minus (r - w/2).
    np.testing.assert_allclose(av.link_clearances(Q_L, ob, mode="paper"), [0.445, 0.345, 0.345], atol=1e-15)


def test_clearance_obstacle_beyond_link_end() -> None:
    ob = av.Obstacle(center=(1.2, -0.3), **SMALL)
    # Segments: links 1 and 2 closest at (0.8, 0) -> 0.5; link 3 at (0.8, 0.7) -> hypot(0.4, 1.0).
    np.testing.assert_allclose(av.link_clearances(Q_L, ob), [0.355, 0.355, np.hypot(0.4, 1.0) - 0.145], atol=1e-15)
    # Lines: y = 0 -> 0.3, x = 0.8 -> 0.4 (twice).
    np.testing.assert_allclose(av.link_clearances(Q_L, ob, mode="paper"), [0.245, 0.345, 0.345], atol=1e-15)


def test_paper_line_reports_collision_that_segment_does_not() -> None:
    # Link 1's line (y = 0) passes 0.05 m from the centre, its segment ends 0.7 m before it.
    ob = av.Obstacle(center=(1.5, 0.05), radius=0.2, link_width=0.09)
    paper = av.link_clearances(Q_L, ob, mode="paper")[0]
    segment = av.link_clearances(Q_L, ob)[0]
    assert paper == pytest.approx(0.05 - 0.155, abs=1e-15) and paper < 0.0
    assert segment == pytest.approx(np.hypot(0.7, 0.05) - 0.245, abs=1e-15) and segment > 0.0


def test_paper_formula_is_lenient_by_link_width() -> None:
    # Link 1's edge (y = 0.045) reaches 0.01 m into a circle of radius 0.2 centred 0.21 m above its axis.
    ob = av.Obstacle(center=(0.4, 0.21), radius=0.2, link_width=0.09)
    assert av.link_clearances(Q_L, ob)[0] == pytest.approx(-0.035, abs=1e-15)
    assert av.link_clearances(Q_L, ob, mode="paper")[0] == pytest.approx(0.055, abs=1e-15)


def test_segment_clearance_matches_brute_force_sampling() -> None:
    q = random_q(50, seed=10)
    ob = av.Obstacle()
    pts = kin.joint_points(q)
    s = np.linspace(0.0, 1.0, 4001)
    samples = pts[:, :3, None, :] + s[:, None] * (pts[:, 1:, None, :] - pts[:, :3, None, :])
    dist = np.min(np.linalg.norm(samples - np.array(ob.center), axis=-1), axis=-1)
    np.testing.assert_allclose(av.link_clearances(q, ob), dist - ob.radius - 0.5 * ob.link_width, atol=1e-6)


def test_paper_mode_matches_printed_eq8_for_non_vertical_links() -> None:
    q = random_q(50, seed=11)
    ob = av.Obstacle()
    pts = kin.joint_points(q)
    (x0, y0), (x1, y1) = np.moveaxis(pts[:, :3, :], -1, 0), np.moveaxis(pts[:, 1:, :], -1, 0)
    assert np.min(np.abs(x1 - x0)) > 1e-3  # eq. 8 divides by x_{i+1} - x_i
    slope = (y1 - y0) / (x1 - x0)
    xo, yo = ob.center
    eq8 = np.sqrt(((yo - y0) - slope * (xo - x0)) ** 2) / np.sqrt(1 + slope**2) - (ob.radius - 0.5 * ob.link_width)
    np.testing.assert_allclose(av.link_clearances(q, ob, mode="paper"), eq8, atol=1e-12)


def test_clearance_argument_errors() -> None:
    ob = av.Obstacle()
    with pytest.raises(ValueError, match=r"mode must be one of \('segment', 'paper'\); got 'line'"):
        av.link_clearances(Q_L, ob, mode="line")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="obstacle must be an Obstacle; got tuple"):
        av.link_clearances(Q_L, (0.75, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"q must have shape \(\.\.\., 4\)"):
        av.link_clearances(Q_L[:3], ob)


# --------------------------------------------------------------------------
# gradients
# --------------------------------------------------------------------------
def test_segment_clearance_jacobian_matches_finite_differences_in_all_regimes() -> None:
    ob = av.Obstacle()
    q = random_q(300, seed=12)
    q = q[away_from_switches(q, ob.center)]
    t = segment_parameters(q, ob.center)
    assert np.any(t < 0) and np.any((t > 0) & (t < 1)) and np.any(t > 1)  # all three regimes tested
    JD = av.link_clearance_jacobian(q, ob)
    assert JD.shape == (len(q), 3, 4)
    fd = central_difference(lambda x: av.link_clearances(x, ob), q)
    np.testing.assert_allclose(JD, fd, atol=1e-8)
    np.testing.assert_array_equal(JD[..., 0], 0.0)
    # Joints beyond a link do not move it.
    np.testing.assert_array_equal(JD[:, 0, 2:], 0.0)
    np.testing.assert_array_equal(JD[:, 1, 3], 0.0)


def test_paper_clearance_jacobian_matches_finite_differences() -> None:
    ob = av.Obstacle()
    q = random_q(60, seed=13)
    # Away from the kink where the line passes through the centre.
    q = q[np.min(av.link_clearances(q, ob, mode="paper") + ob.radius - 0.5 * ob.link_width, axis=-1) > 1e-3]
    fd = central_difference(lambda x: av.link_clearances(x, ob, mode="paper"), q)
    np.testing.assert_allclose(av.link_clearance_jacobian(q, ob, mode="paper"), fd, atol=1e-8)


def test_clearance_jacobian_with_centre_on_the_link_uses_left_normal() -> None:
    on = av.link_clearance_jacobian(Q_L, av.Obstacle(center=(0.4, 0.0)))
    left = av.link_clearance_jacobian(Q_L, av.Obstacle(center=(0.4, 1e-9)))
    assert np.all(np.isfinite(on))
    np.testing.assert_allclose(on[0], left[0], atol=1e-12)
    assert on[0, 1] == pytest.approx(-0.4)  # rotating link 1 counter-clockwise moves it onto the centre


def test_subtask_value_and_gradient() -> None:
    ob = av.Obstacle()
    q = random_q(100, seed=14)
    q = q[away_from_switches(q, ob.center)]
    U = np.array([1.0, 2.0, 0.5])
    ya, Js = av.subtask(q, ob, gamma=3.0, weights=U)
    np.testing.assert_allclose(ya, np.exp(-3.0 * av.link_clearances(q, ob) @ U), rtol=1e-14)
    fd = central_difference(lambda x: av.subtask(x, ob, gamma=3.0, weights=U)[0], q)
    np.testing.assert_allclose(Js, fd, atol=1e-7 * max(1.0, float(np.max(ya))))


def test_soft_min_subtask_bounds_gradient_and_focus() -> None:
    ob = av.Obstacle()
    q = random_q(100, seed=15)
    beta = 50.0
    ya, Js = av.soft_min_subtask(q, ob, gamma=3.0, beta=beta)
    m = -np.log(ya) / 3.0
    dmin = np.min(av.link_clearances(q, ob), axis=-1)
    assert np.all(m <= dmin + 1e-12) and np.all(m >= dmin - np.log(3.0) / beta - 1e-12)
    fd = central_difference(lambda x: av.soft_min_subtask(x, ob, gamma=3.0, beta=beta)[0], q)
    np.testing.assert_allclose(Js, fd, atol=1e-7 * max(1.0, float(np.max(ya))))
    # Start configuration near the obstacle: links 2, 3 close (~1-2 cm), link 1 far (~0.36 m).
    q0 = kin.start_configuration(1.3, 0.0, th4=0.0)
    D = av.link_clearances(q0, ob)
    JD = av.link_clearance_jacobian(q0, ob)
    ya0, Js0 = av.soft_min_subtask(q0, ob, gamma=3.0, beta=beta, weights=(1.0, 1.0, 0.0))
    # Only link 2 counts (link 3 weight 0, link 1 is exp(-50*0.34) away): the gradient is link 2's.
    assert D[0] - D[1] > 0.3
    np.testing.assert_allclose(Js0 / (-3.0 * ya0), JD[1], atol=1e-6)
    # The paper's sum mixes in the far link's gradient.
    _, Js_sum = av.subtask(q0, ob, gamma=3.0, weights=(1.0, 1.0, 0.0))
    assert np.max(np.abs(Js_sum / (-3.0 * av.subtask(q0, ob, gamma=3.0, weights=(1.0, 1.0, 0.0))[0]) - JD[1])) > 0.1


def test_subtask_argument_errors() -> None:
    ob = av.Obstacle()
    with pytest.raises(ValueError, match="gamma must be a finite number > 0; got 0"):
        av.subtask(Q_L, ob, gamma=0)
    with pytest.raises(ValueError, match=r"weights \(U_1, U_2, U_3\) must be finite and >= 0"):
        av.subtask(Q_L, ob, gamma=1.0, weights=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match=r"weights \(U_1, U_2, U_3\) must have shape \(3,\)"):
        av.subtask(Q_L, ob, gamma=1.0, weights=(1.0, 1.0))
    with pytest.raises(ValueError, match="beta must be a finite number > 0"):
        av.soft_min_subtask(Q_L, ob, gamma=1.0, beta=-1.0)
    with pytest.raises(ValueError, match="must have at least one entry > 0 for soft_min_subtask"):
        av.soft_min_subtask(Q_L, ob, gamma=1.0, weights=(0.0, 0.0, 0.0))


# --------------------------------------------------------------------------
# null-space term and command
# --------------------------------------------------------------------------
@pytest.mark.parametrize("subtask_form", ["sum", "softmin"])
@pytest.mark.parametrize("mode", ["segment", "paper"])
def test_avoidance_velocity_lies_in_null_space(mode: str, subtask_form: str) -> None:
    q = nonsingular_q(50, seed=16)
    J = kin.jacobian(q)
    Jp = kin.pseudo_inverse(J)
    f = av.avoidance_velocity(q, J, Jp, av.Obstacle(), gamma=3.0, kg=5.0, mode=mode, subtask_form=subtask_form)
    assert f.shape == (50, 4)
    assert np.max(np.abs(f)) > 1e-2  # not trivially zero
    np.testing.assert_allclose(np.einsum("nij,nj->ni", J, f), 0.0, atol=1e-12)
    np.testing.assert_array_equal(f[:, 0], 0.0)  # s1 does not affect the planar clearances


def test_avoidance_velocity_matches_eq_6b_7a() -> None:
    q = nonsingular_q(10, seed=17)
    J = kin.jacobian(q)
    Jp = np.linalg.pinv(J)
    ob = av.Obstacle()
    ya, Js = av.subtask(q, ob, gamma=2.0)
    P = np.eye(4) - Jp @ J
    g = -1.5 * np.einsum("nj,n->nj", np.einsum("ni,nij->nj", Js, P), ya)
    f = av.avoidance_velocity(q, J, Jp, ob, gamma=2.0, kg=1.5)
    np.testing.assert_allclose(f, np.einsum("nij,nj->ni", P, g), atol=1e-14)
    np.testing.assert_array_equal(av.avoidance_velocity(q, J, Jp, ob, gamma=2.0, kg=0.0), 0.0)


def test_self_motion_decreases_subtask_and_keeps_end_effector() -> None:
    ob = av.Obstacle()
    q = kin.start_configuration(1.3, 0.0, th4=0.0)  # links 2 and 3 within 2 cm of the obstacle
    X0 = kin.forward_kinematics(q)
    D0 = av.link_clearances(q, ob)
    values = []
    for _ in range(20):  # explicit Euler on q' = f (zero task velocity)
        values.append(av.subtask(q, ob, gamma=3.0)[0])
        J = kin.jacobian(q)
        q = q + 0.01 * av.avoidance_velocity(q, J, kin.pseudo_inverse(J), ob, gamma=3.0, kg=10.0)
    values.append(av.subtask(q, ob, gamma=3.0)[0])
    assert np.all(np.diff(values) < 0.0)
    assert values[-1] < 0.8 * values[0]
    assert np.min(av.link_clearances(q, ob)) > np.min(D0) + 0.03
    # Only the O(dt^2) Euler drift moves the end effector.
    assert np.linalg.norm(kin.forward_kinematics(q) - X0) < 1e-3


def test_velocity_command_without_obstacle_is_eq4() -> None:
    q = nonsingular_q(12, seed=18)
    rng = np.random.default_rng(19)
    X_d = kin.forward_kinematics(q) + rng.uniform(-0.01, 0.01, (12, 3))
    V_d = rng.uniform(-0.05, 0.05, (12, 3))
    Kp = np.array([5.0, 6.0, 7.0])
    w, f = av.velocity_command(q, X_d, V_d, Kp)
    np.testing.assert_array_equal(f, 0.0)
    e = X_d - kin.forward_kinematics(q)
    np.testing.assert_allclose(w, np.einsum("nij,nj->ni", np.linalg.pinv(kin.jacobian(q)), V_d + Kp * e), atol=1e-13)
    # Appendix eq. 12-13: X' = J w = V_d + Kp e, hence e' = -Kp e.
    np.testing.assert_allclose(np.einsum("nij,nj->ni", kin.jacobian(q), w), V_d + Kp * e, atol=1e-13)


def test_velocity_command_with_obstacle_is_eq6a() -> None:
    q = nonsingular_q(12, seed=20)
    rng = np.random.default_rng(21)
    X_d = kin.forward_kinematics(q) + rng.uniform(-0.01, 0.01, (12, 3))
    V_d = rng.uniform(-0.05, 0.05, (12, 3))
    Kp = rng.uniform(1.0, 10.0, (12, 3))  # per-member gains
    ob = av.Obstacle()
    w, f = av.velocity_command(q, X_d, V_d, Kp, obstacle=ob, gamma=3.0, kg=5.0)
    w0, _ = av.velocity_command(q, X_d, V_d, Kp)
    J = kin.jacobian(q)
    np.testing.assert_allclose(f, av.avoidance_velocity(q, J, kin.pseudo_inverse(J), ob, gamma=3.0, kg=5.0), atol=1e-15)
    np.testing.assert_allclose(w, w0 + f, atol=1e-15)
    e = X_d - kin.forward_kinematics(q)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", J, w), V_d + Kp * e, atol=1e-12)  # eq. 14 -> 13


def test_velocity_command_singular_and_damped() -> None:
    q = np.array([0.0, 0.2, 0.0, 0.0])  # stretched
    X = kin.forward_kinematics(q)
    with pytest.raises(kin.SingularConfigurationError, match='method="damped"'):
        av.velocity_command(q, X, np.zeros(3), np.ones(3))
    w, f = av.velocity_command(q, X, np.zeros(3), np.ones(3), obstacle=av.Obstacle(), pinv_method="damped")
    assert np.all(np.isfinite(w)) and np.all(np.isfinite(f))


@pytest.mark.parametrize(
    ("kwargs", "exc", "message"),
    [
        (dict(Kp=[1.0, 0.0, 1.0]), ValueError, r"Kp \(diagonal of K_p\) must be > 0 in every entry"),
        (dict(Kp=[1.0, 1.0]), ValueError, r"Kp must have shape \(\.\.\., 3\)"),
        (dict(gamma=0.0), ValueError, "gamma must be a finite number > 0"),
        (dict(kg=-1.0), ValueError, "kg must be a finite number >= 0"),
        (dict(mode="line"), ValueError, "mode must be one of"),
        (dict(subtask_form="max"), ValueError, r"subtask_form must be one of \('sum', 'softmin'\)"),
        (dict(pinv_method="svd"), ValueError, "method must be one of"),
        (dict(obstacle="human"), TypeError, "obstacle must be an Obstacle"),
        (dict(X_d=[1.0, 0.0]), ValueError, r"X_d must have shape \(\.\.\., 3\)"),
    ],
)
def test_velocity_command_argument_errors(kwargs: dict, exc: type, message: str) -> None:
    q = nonsingular_q(1, seed=22)[0]
    args = dict(X_d=kin.forward_kinematics(q), V_d=np.zeros(3), Kp=np.ones(3), obstacle=av.Obstacle())
    args.update(kwargs)
    with pytest.raises(exc, match=message):
        av.velocity_command(q, args.pop("X_d"), args.pop("V_d"), args.pop("Kp"), **args)


# --------------------------------------------------------------------------
# batching
# --------------------------------------------------------------------------
def test_batched_calls_equal_per_member_calls() -> None:
    q = nonsingular_q(6, seed=23).reshape(3, 2, 4)
    ob = av.Obstacle()
    X_d = kin.forward_kinematics(q) + 0.01
    V_d = np.full((3, 2, 3), 0.02)
    Kp = np.array([4.0, 5.0, 6.0])
    J = kin.jacobian(q)
    Jp = kin.pseudo_inverse(J)
    batched = {
        "D": av.link_clearances(q, ob),
        "Dp": av.link_clearances(q, ob, mode="paper"),
        "JD": av.link_clearance_jacobian(q, ob),
        "sub": av.subtask(q, ob, gamma=3.0),
        "soft": av.soft_min_subtask(q, ob, gamma=3.0),
        "f": av.avoidance_velocity(q, J, Jp, ob, gamma=3.0, kg=2.0),
        "cmd": av.velocity_command(q, X_d, V_d, Kp, obstacle=ob),
    }
    for idx in np.ndindex(3, 2):
        single = {
            "D": av.link_clearances(q[idx], ob),
            "Dp": av.link_clearances(q[idx], ob, mode="paper"),
            "JD": av.link_clearance_jacobian(q[idx], ob),
            "sub": av.subtask(q[idx], ob, gamma=3.0),
            "soft": av.soft_min_subtask(q[idx], ob, gamma=3.0),
            "f": av.avoidance_velocity(q[idx], J[idx], Jp[idx], ob, gamma=3.0, kg=2.0),
            "cmd": av.velocity_command(q[idx], X_d[idx], V_d[idx], Kp, obstacle=ob),
        }
        for key, value in single.items():
            if isinstance(value, tuple):
                for part, bpart in zip(value, batched[key], strict=True):
                    np.testing.assert_array_equal(part, bpart[idx], err_msg=key)
            else:
                np.testing.assert_array_equal(value, batched[key][idx], err_msg=key)
