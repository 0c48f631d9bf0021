"""Tests of shad_blocks.shad.kinematics against hand and independent computations."""

from __future__ import annotations

import numpy as np
import pytest

from shad_blocks.shad import kinematics as kin

A2, A3, A4 = kin.LINKS


def random_q(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack((rng.uniform(-1.0, 1.0, n), rng.uniform(-np.pi, np.pi, (n, 3))))


def nonsingular_q(n: int, seed: int = 0, min_w: float = 0.05) -> np.ndarray:
    q = random_q(4 * n, seed)
    q = q[kin.manipulability(q) > min_w][:n]
    assert len(q) == n
    return q


# --------------------------------------------------------------------------
# position level
# --------------------------------------------------------------------------
def test_forward_kinematics_hand_cases() -> None:
    np.testing.assert_allclose(kin.forward_kinematics([0.0, 0.0, 0.0, 0.0]), [2.0, 0.0, 0.0])
    np.testing.assert_allclose(kin.forward_kinematics([0.3, np.pi / 2, 0.0, 0.0]), [0.0, 2.0, 0.3], atol=1e-15)
    # Elbow at 90 degrees: link 1 along x, links 2+3 along y.
    np.testing.assert_allclose(kin.forward_kinematics([-0.2, 0.0, np.pi / 2, 0.0]), [0.8, 1.2, -0.2], atol=1e-15)
    # Folded: 0.8 - 0.7 + 0.5 along x.
    np.testing.assert_allclose(kin.forward_kinematics([0.0, 0.0, np.pi, np.pi]), [0.6, 0.0, 0.0], atol=1e-15)


def test_forward_kinematics_matches_closed_form() -> None:
    q = random_q(20, seed=1)
    t2, t23, t234 = q[:, 1], q[:, 1] + q[:, 2], q[:, 1] + q[:, 2] + q[:, 3]
    x = A2 * np.cos(t2) + A3 * np.cos(t23) + A4 * np.cos(t234)
    y = A2 * np.sin(t2) + A3 * np.sin(t23) + A4 * np.sin(t234)
    np.testing.assert_allclose(kin.forward_kinematics(q), np.column_stack((x, y, q[:, 0])), atol=1e-15)


def test_joint_points_hand_case_and_shape() -> None:
    pts = kin.joint_points([0.0, 0.0, np.pi / 2, 0.0])
    np.testing.assert_allclose(pts, [[0, 0], [0.8, 0], [0.8, 0.7], [0.8, 1.2]], atol=1e-15)
    assert kin.joint_points(np.zeros((5, 2, 4))).shape == (5, 2, 4, 2)


def test_custom_link_lengths() -> None:
    np.testing.assert_allclose(kin.forward_kinematics([0.0, 0.0, 0.0, 0.0], a=(1.0, 2.0, 3.0)), [6.0, 0.0, 0.0])


# --------------------------------------------------------------------------
# Jacobian and manipulability
# --------------------------------------------------------------------------
def test_jacobian_matches_central_differences() -> None:
    q = random_q(50, seed=2)
    h = 1e-6
    eye = np.eye(4)
    # Batched central differences: (50, 4 perturbations, 3) -> (50, 3, 4).
    fd = (kin.forward_kinematics(q[:, None, :] + h * eye) - kin.forward_kinematics(q[:, None, :] - h * eye)) / (2 * h)
    J = kin.jacobian(q)
    assert J.shape == (50, 3, 4)
    np.testing.assert_allclose(J, np.swapaxes(fd, -1, -2), atol=1e-8)
    np.testing.assert_array_equal(J[:, :, 0], np.tile([0.0, 0.0, 1.0], (50, 1)))


def test_manipulability_matches_determinant_and_vanishes_at_singularities() -> None:
    q = random_q(30, seed=3)
    Jp = kin.jacobian(q)[:, :2, 1:]
    expected = np.sqrt(np.linalg.det(Jp @ np.swapaxes(Jp, -1, -2)))
    np.testing.assert_allclose(kin.manipulability(q), expected, rtol=1e-10, atol=1e-12)
    singular = [
        [0.1, 0.4, 0.0, 0.0],
        [0.0, -1.0, np.pi, 0.0],
        [0.0, 2.0, 0.0, np.pi],
        [0.0, 0.0, np.pi, np.pi],
    ]
    assert np.all(kin.manipulability(singular) < 1e-12)
    # th3 = pi alone (th4 != 0) is not singular: joint 4 is off the line.
    assert kin.manipulability([0.0, 0.0, np.pi, 0.5]) > 0.05


# --------------------------------------------------------------------------
# pseudo-inverse and null space
# --------------------------------------------------------------------------
def test_exact_pseudo_inverse_properties() -> None:
    q = nonsingular_q(40, seed=4)
    J = kin.jacobian(q)
    Jp = kin.pseudo_inverse(J)
    assert Jp.shape == (40, 4, 3)
    np.testing.assert_allclose(J @ Jp, np.broadcast_to(np.eye(3), (40, 3, 3)), atol=1e-12)  # eq. 5a
    P = kin.null_space_projector(J, Jp)
    np.testing.assert_allclose(J @ P, 0.0, atol=1e-12)  # eq. 5b
    np.testing.assert_allclose(P @ P, P, atol=1e-12)
    np.testing.assert_allclose(P, np.swapaxes(P, -1, -2), atol=1e-12)
    # Independent: the Moore-Penrose inverse from the SVD.
    np.testing.assert_allclose(Jp, np.linalg.pinv(J), atol=1e-10)


@pytest.mark.parametrize(
    "q",
    [[0.0, 0.3, 0.0, 0.0], [0.2, -1.0, np.pi, 0.0]],
    ids=["stretched", "folded"],
)
def test_exact_pseudo_inverse_refuses_singular(q: list[float]) -> None:
    J = kin.jacobian(q)
    with pytest.raises(
        kin.SingularConfigurationError, match=r"below min_manipulability = 1\.000e-06.*method=\"damped\""
    ):
        kin.pseudo_inverse(J)
    damped = kin.pseudo_inverse(J, method="damped", damping=1e-3)
    assert np.all(np.isfinite(damped))
    # Independent damped least squares from the SVD: sigma / (sigma^2 + lambda^2).
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    expected = Vt.T @ np.diag(s / (s**2 + 1e-6)) @ U.T
    np.testing.assert_allclose(damped, expected, atol=1e-9)


def test_singular_error_names_batch_member_and_value() -> None:
    J = kin.jacobian([[0.0, 1.0, 1.0, 1.0], [0.0, 0.3, 0.0, 0.0]])
    with pytest.raises(
        kin.SingularConfigurationError,
        match=r"manipulability sqrt\(det\(J J\^T\)\) = .* at batch index \(1,\)",
    ):
        kin.pseudo_inverse(J)
    # A lower threshold lets a near-singular member through.
    J = kin.jacobian([0.0, 0.3, 1e-7, 0.0])  # manipulability ~1.04e-7
    with pytest.raises(kin.SingularConfigurationError):
        kin.pseudo_inverse(J)
    assert np.all(np.isfinite(kin.pseudo_inverse(J, min_manipulability=1e-8)))


def test_damped_pseudo_inverse_is_not_exact() -> None:
    J = kin.jacobian(nonsingular_q(5, seed=5))
    damped = kin.pseudo_inverse(J, method="damped", damping=0.1)
    residual = np.abs(J @ damped - np.eye(3)).max()
    assert 1e-4 < residual < 0.1


def test_pseudo_inverse_argument_errors() -> None:
    J = kin.jacobian([0.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"method must be one of \('exact', 'damped'\); got 'svd'"):
        kin.pseudo_inverse(J, method="svd")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="damping must be a finite number > 0"):
        kin.pseudo_inverse(J, method="damped", damping=0.0)
    with pytest.raises(ValueError, match="min_manipulability must be a finite number >= 0"):
        kin.pseudo_inverse(J, min_manipulability=-1.0)
    with pytest.raises(ValueError, match=r"J must have shape \(\.\.\., 3, 4\); got shape \(4, 3\)"):
        kin.pseudo_inverse(J.T)
    with pytest.raises(ValueError, match=r"J_pinv must have shape \(\.\.\., 4, 3\)"):
        kin.null_space_projector(J, J)


def test_input_validation_names_parameter() -> None:
    with pytest.raises(ValueError, match=r"q must have shape \(\.\.\., 4\); got shape \(3,\)"):
        kin.forward_kinematics([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="q contains non-finite values"):
        kin.jacobian([0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"a \(link lengths a2, a3, a4\) must be finite and > 0"):
        kin.joint_points([0.0, 0.0, 0.0, 0.0], a=(0.8, -0.7, 0.5))
    with pytest.raises(ValueError, match=r"a \(link lengths a2, a3, a4\) must have shape \(3,\)"):
        kin.joint_points([0.0, 0.0, 0.0, 0.0], a=(0.8, 0.7))


# --------------------------------------------------------------------------
# inverse kinematics
# --------------------------------------------------------------------------
def test_inverse_kinematics_reaches_targets_near_hint() -> None:
    hint = nonsingular_q(25, seed=6, min_w=0.2)
    rng = np.random.default_rng(7)
    target = kin.forward_kinematics(hint) + np.column_stack(
        (rng.uniform(-0.1, 0.1, (25, 2)), rng.uniform(-0.5, 0.5, 25))
    )
    q = kin.inverse_kinematics(target, hint)
    np.testing.assert_allclose(kin.forward_kinematics(q), target, atol=1e-11)
    # Near the hint: a small target shift gives a small joint change.
    assert np.max(np.abs(q[:, 1:] - hint[:, 1:])) < 0.5


def test_inverse_kinematics_out_of_reach() -> None:
    with pytest.raises(
        ValueError, match=r"X target \(2\.1000, 0\.0000, 0\.0000\) m is out of reach: planar radius 2\.1000 m"
    ):
        kin.inverse_kinematics([2.1, 0.0, 0.0], [0.0, 0.1, 0.5, 0.5])
    # Batch: the first offending member is named.
    with pytest.raises(ValueError, match=r"X target \(0\.0000, 3\.0000, 1\.0000\) m is out of reach"):
        kin.inverse_kinematics([[1.0, 0.0, 0.0], [0.0, 3.0, 1.0]], [0.0, 0.1, 0.5, 0.5])


def test_inverse_kinematics_non_convergence_names_target() -> None:
    with pytest.raises(ValueError, match=r"did not converge for X target \(1\.5000, 0\.5000, 0\.0000\) m"):
        kin.inverse_kinematics([1.5, 0.5, 0.0], [0.0, 0.1, 0.5, 0.5], max_iter=1)


def test_start_configuration_closed_form() -> None:
    q = kin.start_configuration(1.3, 0.0, 0.25, th4=-1.0)
    np.testing.assert_allclose(kin.forward_kinematics(q), [1.3, 0.0, 0.25], atol=1e-14)
    assert q[3] == -1.0
    assert kin.joint_points(q)[1, 1] > 0.0  # elbow up: joint 3 above the x axis
    down = kin.start_configuration(1.3, 0.0, th4=1.0, elbow_up=False)
    assert kin.joint_points(down)[1, 1] < 0.0
    # Batched over targets.
    xs = np.array([0.5, 1.0, 1.5])
    qb = kin.start_configuration(xs, 0.2, th4=0.3)
    np.testing.assert_allclose(kin.forward_kinematics(qb)[:, :2], np.column_stack((xs, np.full(3, 0.2))), atol=1e-14)
    with pytest.raises(
        ValueError, match=r"target \(x, y\) = \(1\.9000, 0\.0000\) m is out of reach with th4 = 1\.0000 rad"
    ):
        kin.start_configuration(1.9, 0.0, th4=1.0)


# --------------------------------------------------------------------------
# batching
# --------------------------------------------------------------------------
def test_batched_calls_equal_per_member_calls() -> None:
    q = nonsingular_q(8, seed=8).reshape(2, 4, 4)
    J = kin.jacobian(q)
    Jp = kin.pseudo_inverse(J)
    Jd = kin.pseudo_inverse(J, method="damped")
    for idx in np.ndindex(2, 4):
        np.testing.assert_array_equal(kin.forward_kinematics(q[idx]), kin.forward_kinematics(q)[idx])
        np.testing.assert_array_equal(kin.jacobian(q[idx]), J[idx])
        np.testing.assert_array_equal(kin.manipulability(q[idx]), kin.manipulability(q)[idx])
        np.testing.assert_array_equal(kin.pseudo_inverse(J[idx]), Jp[idx])
        np.testing.assert_array_equal(kin.pseudo_inverse(J[idx], method="damped"), Jd[idx])
