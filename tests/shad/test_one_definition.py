"""The one definition of the velocity command (eq. 4, 6a-8) against independent computations.

The reference here is built from scratch: forward kinematics from cos/sin
sums, the Jacobian by central differences, the pseudo-inverse by
``np.linalg.pinv`` (SVD), the projector ``I - J* J`` as a matrix and the
subtask gradient by central differences of a brute-force clearance. Poses:
ordinary, near-singular (condition number of ``J J^T`` about 1e6) and with
the obstacle centre exactly on a link. The public function and the block run
the same private maths, so each check covers both.
"""

from __future__ import annotations

import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.core.block import ParamView
from shad_blocks.shad import IdealKinematicPlant, VelocityCommand, params
from shad_blocks.shad import avoidance as av
from shad_blocks.shad import kinematics as kin

A = np.array(kin.LINKS)
OB = av.Obstacle(center=(0.75, 0.0), radius=0.275, link_width=0.09)


def fk(q: np.ndarray) -> np.ndarray:
    """End effector [x, y, z] from scratch."""
    phi = np.cumsum(q[..., 1:], axis=-1)
    return np.stack((A @ np.cos(phi).T, A @ np.sin(phi).T, q[..., 0]), axis=-1) if q.ndim == 1 else None


def points(q: np.ndarray) -> np.ndarray:
    """Base, joint 3, joint 4, end effector as (4, 2), from scratch."""
    phi = np.cumsum(q[1:])
    p = [np.zeros(2)]
    for length, angle in zip(A, phi):
        p.append(p[-1] + length * np.array([np.cos(angle), np.sin(angle)]))
    return np.array(p)


def clearances(q: np.ndarray, ob: av.Obstacle) -> np.ndarray:
    """Segment clearances by the textbook point-segment distance."""
    p, c = points(q), np.array(ob.center)
    out = []
    for i in range(3):
        d = p[i + 1] - p[i]
        t = min(1.0, max(0.0, float(np.dot(c - p[i], d) / np.dot(d, d))))
        out.append(np.linalg.norm(c - (p[i] + t * d)) - (ob.radius + 0.5 * ob.link_width))
    return np.array(out)


def derivative(fun, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of fun at q: (*fun_shape, 4)."""
    cols = [(np.asarray(fun(q + h * e)) - np.asarray(fun(q - h * e))) / (2 * h) for e in np.eye(4)]
    return np.stack(cols, axis=-1)


def eq6a(q, X_d, V_d, Kp, ob, gamma, kg, U=(1.0, 1.0, 1.0)):
    """w_cmd and f of eq. 6a-7b from pinv, an explicit projector and a numerical gradient."""
    J = derivative(fk, q)
    Jp = np.linalg.pinv(J)
    P = np.eye(4) - Jp @ J
    U = np.asarray(U)

    def ya(qq):
        return np.exp(-gamma * np.dot(U, clearances(qq, ob)))

    Js = derivative(ya, q)
    g = -kg * ya(q) * (Js @ P)
    f = P @ g
    return Jp @ (V_d + Kp * (X_d - fk(q))) + f, f, J


def near_singular_pose(kappa: float) -> np.ndarray:
    """A folded-wrist pose th3 = th4 = delta whose planar Gram matrix has condition number ~kappa."""
    lo, hi = 1e-8, 1.0
    for _ in range(200):  # bisection on delta (the condition number falls as delta grows)
        mid = np.sqrt(lo * hi)
        Jp = kin.jacobian([0.0, 0.3, mid, mid])[:2, 1:]
        if np.linalg.cond(Jp @ Jp.T) > kappa:
            lo = mid
        else:
            hi = mid
    return np.array([0.1, 0.3, hi, hi])


def block_consts(block: sb.Block, n: int = 1, **values) -> object:
    vals = {}
    for name, spec in block.params.items():
        v = values.get(name, spec.value)
        vals[name] = np.asarray(v, dtype=float)[None] if spec.numeric else [v]
    return block.setup(ParamView(vals, set(), "vc", 1e-3), n, 1e-3)


ORDINARY = np.array([0.05, 0.4, -1.1, 0.9])


@pytest.mark.parametrize(("q", "rtol"), [(ORDINARY, 1e-7), (near_singular_pose(1e6), 1e-4)])
def test_velocity_command_is_eq6a_from_pinv_and_an_explicit_projector(q: np.ndarray, rtol: float) -> None:
    """The central differences carry ~1e-9 relative error, amplified by the conditioning near the singularity."""
    X_d = fk(q) + np.array([0.01, -0.02, 0.005])
    V_d = np.array([0.03, 0.01, -0.02])
    Kp = np.array([5.0, 4.0, 3.0])
    w_ref, f_ref, J = eq6a(q, X_d, V_d, Kp, OB, gamma=3.0, kg=5.0)
    w, f = av.velocity_command(q, X_d, V_d, Kp, obstacle=OB, gamma=3.0, kg=5.0, min_manipulability=0.0)
    scale = np.max(np.abs(w_ref))
    np.testing.assert_allclose(w, w_ref, rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=rtol * max(np.max(np.abs(f_ref)), 1e-12))
    # J f = 0 (eq. 5b) with the analytic Jacobian, to round-off, however close the singularity.
    assert np.max(np.abs(kin.jacobian(q) @ f)) <= 1e-12 * max(1.0, np.max(np.abs(f)))
    # The block evaluates the same maths: bit for bit.
    vc = VelocityCommand(Kp=Kp, gamma=3.0, kg=5.0, min_manipulability=0.0)
    out = vc.output(0.0, None, (X_d[None], V_d[None], q[None]), block_consts(vc))
    assert np.array_equal(out[0][0], w) and np.array_equal(out[1][0], f)


def test_near_singular_pose_matches_the_pseudo_inverse_to_kappa_eps() -> None:
    """Without avoidance eq. 4 is J* u exactly: closed form and SVD agree to ~kappa eps."""
    q = near_singular_pose(1e6)
    J = kin.jacobian(q)
    assert 5e5 < np.linalg.cond(J[:2, 1:] @ J[:2, 1:].T) < 2e6
    u = np.array([0.02, -0.01, 0.03])
    X_d = kin.forward_kinematics(q)  # e = 0: w = J* V_d
    w, f = av.velocity_command(q, X_d, u, np.ones(3), min_manipulability=0.0)
    ref = np.linalg.pinv(J) @ u
    np.testing.assert_allclose(w, ref, rtol=0, atol=1e6 * 2.2e-16 * 10 * np.max(np.abs(ref)))
    assert np.all(f == 0.0)


def test_centre_on_a_link_takes_the_left_normal_limit() -> None:
    """Centre exactly on link 1 (along +x): f is the limit of f as the centre approaches from the left (+y)."""
    q = np.array([0.0, 0.0, 0.8, -0.5])  # th2 = 0: link 1 runs from (0, 0) to (0.8, 0) exactly
    on, left = np.array([0.4, 0.0]), np.array([0.0, 1.0])
    X_d, V_d, Kp = fk(q), np.zeros(3), np.ones(3)
    w, f = av.velocity_command(q, X_d, V_d, Kp, obstacle=av.Obstacle(center=tuple(on)), kg=5.0)
    assert np.all(np.isfinite(f)) and np.max(np.abs(f)) > 1e-3
    for eps in (1e-7, 1e-9):
        near = av.Obstacle(center=tuple(on + eps * left))
        _, f_near = av.velocity_command(q, X_d, V_d, Kp, obstacle=near, kg=5.0)
        np.testing.assert_allclose(f, f_near, rtol=0, atol=50 * eps * np.max(np.abs(f)))
    # Independent check away from the kink: eq. 6a from scratch at the nearby centre.
    near = av.Obstacle(center=tuple(on + 1e-4 * left))
    _, f_ref, _ = eq6a(q, X_d, V_d, Kp, near, gamma=av.DEFAULT_GAMMA, kg=5.0)
    _, f_near = av.velocity_command(q, X_d, V_d, Kp, obstacle=near, kg=5.0)
    np.testing.assert_allclose(f_near, f_ref, rtol=0, atol=1e-6 * np.max(np.abs(f_ref)))


@pytest.mark.parametrize("form", ["sum", "softmin"])
def test_subtask_gradient_matches_central_differences(form: str) -> None:
    rng = np.random.default_rng(3)
    q = np.column_stack((rng.uniform(-1, 1, 20), rng.uniform(-np.pi, np.pi, (20, 3))))
    U = np.array([1.0, 0.5, 2.0])
    if form == "sum":
        fun = lambda qq: av.subtask(qq, OB, gamma=3.0, weights=U)  # noqa: E731
    else:
        fun = lambda qq: av.soft_min_subtask(qq, OB, gamma=3.0, weights=U)  # noqa: E731
    ya, Js = fun(q)
    fd = np.stack([derivative(lambda qq: fun(qq)[0], qi) for qi in q])
    np.testing.assert_allclose(Js, fd, rtol=0, atol=1e-7 * np.max(np.abs(fd)))
    if form == "sum":  # y_a from the textbook clearances
        ref = np.exp(-3.0 * np.array([np.dot(U, clearances(qi, OB)) for qi in q]))
        np.testing.assert_allclose(ya, ref, rtol=1e-13)


def test_exact_pseudo_inverse_refuses_below_min_manipulability() -> None:
    q = near_singular_pose(1e6)
    w = float(kin.manipulability(q))
    X_d = kin.forward_kinematics(q)
    with pytest.raises(kin.SingularConfigurationError, match=r"J is singular: manipulability .* is below min_manip"):
        av.velocity_command(q, X_d, np.zeros(3), np.ones(3), min_manipulability=2.0 * w)
    av.velocity_command(q, X_d, np.zeros(3), np.ones(3), min_manipulability=0.5 * w)  # above it: computed
    # In a batch the message names the worst member, and the block raises the same.
    qs = np.stack((ORDINARY, q, np.array([0.0, 0.2, 0.0, 0.0])))
    X = kin.forward_kinematics(qs)
    message = r"J is singular: manipulability sqrt\(det\(J J\^T\)\) = .* m\^2 at batch index \(2,\)"
    with pytest.raises(kin.SingularConfigurationError, match=message):
        av.velocity_command(qs, X, np.zeros(3), np.ones(3), obstacle=OB)
    vc = VelocityCommand()
    with pytest.raises(kin.SingularConfigurationError, match=r"at batch index \(2,\)"):
        vc.output(0.0, None, (X, np.zeros((1, 3)), qs), block_consts(vc))


def test_batch_equals_single_calls_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    q = np.column_stack((rng.uniform(-1, 1, 9), rng.uniform(-np.pi, np.pi, (9, 3))))
    q = q[kin.manipulability(q) > 0.05]
    q[0] = near_singular_pose(1e6)
    p = kin.joint_points(q[1])
    q_on = q[1]  # member 1 with the centre on its link 3 below
    center = tuple(p[2] + 0.5 * (p[3] - p[2]))
    ob = av.Obstacle(center=center)
    X_d = kin.forward_kinematics(q) + 0.01
    V_d = rng.uniform(-0.05, 0.05, q.shape[:1] + (3,))
    for kw in ({}, {"pinv_method": "damped"}, {"subtask_form": "softmin", "mode": "paper"}):
        w, f = av.velocity_command(q, X_d, V_d, np.ones(3), obstacle=ob, min_manipulability=0.0, **kw)
        for m in range(len(q)):
            wm, fm = av.velocity_command(q[m], X_d[m], V_d[m], np.ones(3), obstacle=ob, min_manipulability=0.0, **kw)
            assert np.array_equal(w[m], wm) and np.array_equal(f[m], fm), (kw, m)
    assert np.all(np.isfinite(av.velocity_command(q_on, X_d[1], V_d[1], np.ones(3), obstacle=ob)[1]))


def test_block_errors_name_the_block_and_the_input() -> None:
    """A stretched arm stops the run naming the block; a NaN input names the block and the tick."""
    d = sb.Diagram("reach", dt=1e-3)
    d.add("vc", VelocityCommand(Kp=20.0, min_manipulability=0.3))  # (1.09 m^2 at the start)
    d.add("plant", IdealKinematicPlant(q0=params.TH_I))
    d.add("vd", sb.Constant([0.0, 0.0, 0.0]))
    d.connect("vd", "vc.v_d")
    d.connect("plant.q", "vc.q")
    d.connect("vc.w_cmd", "plant.w_cmd")
    d.export_input("x_d", "vc.x_d")
    with pytest.raises(sb.SimulationError, match=r"block 'vc' \(VelocityCommand\) raised SingularConfiguration"):
        d.simulate(5.0, inputs={"x_d": [3.0, 0.0, 0.5]}, mode="interpreted")
    nan_after = {"x_d": lambda t: np.where(np.asarray(t)[..., None] < 0.3, 1.0, np.nan) * [1.0, 1.0, 0.5]}
    with pytest.raises(sb.SimulationError, match=r"block 'vc' .*X_d contains non-finite values .* at tick 300 "):
        d.simulate(1.0, inputs=nan_after, mode="interpreted")
    fkb = sb.shad.ForwardKinematics()
    q = np.zeros((3, 4))
    q[1, 2] = np.inf
    with pytest.raises(ValueError, match="q contains non-finite values"):
        fkb.output(0.0, None, (q,), A)
