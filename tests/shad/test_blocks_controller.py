"""ForwardKinematics, VelocityCommand (eq. 4, 6a-8) and PCompensation (Fig. 3) blocks."""

from __future__ import annotations

import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.shad import (
    ForwardKinematics,
    IdealKinematicPlant,
    PCompensation,
    VelocityCommand,
    params,
)
from shad_blocks.shad import avoidance as av
from shad_blocks.shad import kinematics as kin

DT = 1e-3
TH_I = np.array(params.TH_I)
X0 = kin.forward_kinematics(TH_I)
E0 = np.array([0.01, -0.02, 0.005])  # initial task error, m
V = np.array([0.02, -0.01, 0.004])  # reference velocity, m/s (paper: ~20 mm/s)
KP = np.array([5.0, 8.0, 10.0])


def tracking_loop(vc: VelocityCommand) -> sb.Diagram:
    """X_d(t) = X0 + E0 + V t, V_d = V, fed to eq. 4/6a and an ideal plant."""
    d = sb.Diagram("tracking", dt=DT)
    d.add("vc", vc)
    d.add("plant", IdealKinematicPlant(q0=TH_I))
    d.add("vd", sb.Constant(V, unit="m/s"))
    d.connect("vd", "vc.v_d")
    d.connect("plant.q", "vc.q")
    d.connect("vc.w_cmd", "plant.w_cmd")
    d.export_input("x_d", "vc.x_d")
    return d


def x_ref(t: np.ndarray) -> np.ndarray:
    return X0 + E0 + V * np.asarray(t)[..., None]


def test_forward_kinematics_block_matches_the_function() -> None:
    q = np.array([[0.3, 0.2, -0.4, 1.1], [1.9, -2.0, 0.1, -0.3]])
    d = sb.Diagram("fk", dt=DT)
    d.add("fk", ForwardKinematics())
    d.export_input("q", "fk.q")
    res = d.simulate(t_end=DT, inputs={"q": lambda t: q[np.minimum(np.round(t / DT).astype(int), 1)]})
    np.testing.assert_array_equal(res["fk"], kin.forward_kinematics(q))


@pytest.mark.parametrize("avoidance", [False, True])
def test_tracking_error_decays_as_minus_Kp_e(avoidance: bool) -> None:
    res = tracking_loop(VelocityCommand(Kp=KP, avoidance=avoidance)).simulate(t_end=1.0, inputs={"x_d": x_ref})
    q = res["plant.q"]
    e = x_ref(res.t) - kin.forward_kinematics(q)  # independent of the block's own e
    np.testing.assert_allclose(res["vc.e"], e, rtol=0, atol=1e-15)
    k = np.arange(len(res.t))[:, None]
    # e[k+1] = (1 - Kp dt) e[k] + O(dt^2): the O(dt^2) curvature of FK over a step piles up to O(dt).
    e_discrete = (1.0 - KP * DT) ** k * E0
    assert np.max(np.abs(e - e_discrete)) < 0.1 * DT * np.max(np.abs(E0))
    # eq. 13; (1 - Kp dt)^k differs from exp(-Kp t) by at most |e0| Kp dt / (2 e) (at Kp t = 1)
    e_continuous = np.exp(-KP * res.t[:, None]) * E0
    assert np.max(np.abs(e - e_continuous)) < DT * np.max(KP * np.abs(E0)) / (2 * np.e) * 1.1
    assert np.all(np.abs(e[-1]) < np.abs(E0) * np.exp(-KP * 1.0) * 1.01 + 1e-6)
    f = res["vc.f"]
    if avoidance:
        assert np.max(np.linalg.norm(f, axis=1)) > 1e-3  # the null-space term is really acting
        Jf = np.einsum("kij,kj->ki", kin.jacobian(q), f)
        assert np.max(np.abs(Jf)) < 1e-9  # eq. 5b: it never disturbs the task
    else:
        assert np.all(f == 0.0)


def test_diagnostics_D_and_ya_match_independent_computations() -> None:
    vc = VelocityCommand(avoidance=False, gamma=2.0, U=[1.0, 0.5, 2.0], center=[0.8, 0.1], radius=0.2)
    res = tracking_loop(vc).simulate(t_end=0.05, inputs={"x_d": x_ref})
    q = res["plant.q"]
    ob = av.Obstacle(center=(0.8, 0.1), radius=0.2)
    D = av.link_clearances(q, ob)
    np.testing.assert_allclose(res["vc.D"], D, rtol=0, atol=1e-15)
    np.testing.assert_allclose(res["vc.ya"], np.exp(-2.0 * (D[:, 0] + 0.5 * D[:, 1] + 2.0 * D[:, 2])), rtol=1e-14)
    # the start configuration of params.py has the documented clearances to the default obstacle
    np.testing.assert_allclose(av.link_clearances(TH_I, av.Obstacle()), [0.2896, 0.2384, 0.2025], atol=1e-4)


def test_softmin_and_paper_options_reach_the_avoidance_functions() -> None:
    vc = VelocityCommand(subtask_form="softmin", mode="paper", beta=30.0)
    res = tracking_loop(vc).simulate(t_end=0.02, inputs={"x_d": x_ref})
    q = res["plant.q"]
    ob = av.Obstacle()
    ya, _ = av.soft_min_subtask(q, ob, gamma=params.GAMMA, beta=30.0, mode="paper")
    np.testing.assert_allclose(res["vc.ya"], ya, rtol=1e-14)
    np.testing.assert_allclose(res["vc.D"], av.link_clearances(q, ob, mode="paper"), atol=1e-15)
    w, f = av.velocity_command(
        q,
        x_ref(res.t),
        np.broadcast_to(V, q[:, :3].shape),
        params.KP,
        obstacle=ob,
        subtask_form="softmin",
        mode="paper",
        beta=30.0,
    )
    np.testing.assert_allclose(res["vc.w_cmd"], w, rtol=1e-13, atol=1e-15)


def test_batched_settings_equal_single_runs_exactly() -> None:
    # Members 0 and 4 share the float settings (one vectorised group); the others run alone.
    d = tracking_loop(VelocityCommand(Kp=KP))
    c0, c1 = params.OBSTACLE_CENTER, (0.7, -0.1)
    batch = {
        "vc.gamma": sb.Batch([2.0, 3.0, 2.0, 5.0, 2.0]),
        "vc.kg": sb.Batch([1.0, 1.0, 1.0, 0.0, 1.0]),
        "vc.avoidance": sb.Batch([1, 1, 0, 1, 1]),
        "vc.Kp": sb.Batch([KP, KP, 2 * KP, KP, 3 * KP]),
        "vc.center": sb.Batch([c0, c1, c0, c0, c0]),
    }
    res = d.simulate(t_end=0.1, inputs={"x_d": x_ref}, params=batch)
    for m in range(5):
        single = d.simulate(t_end=0.1, inputs={"x_d": x_ref}, params={k: v.values[m] for k, v in batch.items()})
        for port in ("vc.w_cmd", "vc.f", "vc.D", "vc.ya", "plant.q"):
            assert np.array_equal(res[port][m], single[port]), (m, port)
    assert np.all(res["vc.f"][2] == 0.0) and np.all(res["vc.f"][3] == 0.0)  # avoidance off, kg = 0


def test_singular_configuration_stops_the_run_or_is_damped() -> None:
    stretched = np.array([1.0, 0.0, 0.0, 0.0])
    d = sb.Diagram("sing", dt=DT)
    d.add("vc", VelocityCommand())
    d.add("xd", sb.Constant([2.0, 0.0, 1.0], unit="m"))
    d.add("vd", sb.Constant(np.zeros(3), unit="m/s"))
    d.add("q", sb.Constant(stretched))
    d.connect("xd", "vc.x_d")
    d.connect("vd", "vc.v_d")
    d.connect("q", "vc.q")
    with pytest.raises(sb.SimulationError, match=r"block 'vc' \(VelocityCommand\).*J is singular"):
        d.simulate(t_end=0.0)
    res = d.simulate(t_end=0.0, params={"vc.pinv_method": "damped", "vc.damping": 0.01})
    assert np.all(np.isfinite(res["vc.w_cmd"]))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"Kp": 0.0}, r"VelocityCommand: parameter 'Kp' must be > 0"),
        ({"Kp": [1.0, 2.0]}, r"parameter 'Kp' must be a scalar or have shape \(3,\)"),
        ({"gamma": -1.0}, r"parameter 'gamma' must be > 0"),
        ({"kg": -0.1}, r"parameter 'kg' must be >= 0"),
        ({"U": [1.0, -1.0, 1.0]}, r"parameter 'U' must be >= 0"),
        ({"radius": 0.0}, r"parameter 'radius' must be > 0"),
        ({"avoidance": 2}, r"parameter 'avoidance' must be True/False"),
        ({"mode": "line"}, r"parameter 'mode' must be one of \['segment', 'paper'\], got 'line'"),
        ({"subtask_form": "min"}, r"parameter 'subtask_form' must be one of \['sum', 'softmin'\]"),
        ({"pinv_method": "svd"}, r"parameter 'pinv_method' must be one of \['exact', 'damped'\]"),
    ],
)
def test_invalid_velocity_command_parameters_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(sb.ParameterError, match=match):
        VelocityCommand(**kwargs)


def test_invalid_velocity_command_overrides_are_named() -> None:
    d = tracking_loop(VelocityCommand())
    run = dict(t_end=0.0, inputs={"x_d": x_ref})
    with pytest.raises(sb.ParameterError, match=r"parameter 'a' cannot be batched"):
        d.simulate(**run, params={"vc.a": sb.Batch([params.LINKS, params.LINKS])})
    with pytest.raises(sb.ParameterError, match=r"parameter 'center' must have shape \(2,\)"):
        d.simulate(**run, params={"vc.center": [0.7, 0.0, 0.0]})
    with pytest.raises(sb.ParameterError, match=r"parameter 'mode' must be one of"):
        d.simulate(**run, params={"vc.mode": "line"})


# --------------------------------------------------------------------------
# PCompensation
# --------------------------------------------------------------------------
W0 = np.array([0.01, 0.05, -0.02, 0.03])  # constant speed command, m/s and rad/s
NOISE = np.array([2e-4, 9e-4, -9e-4, 5e-4])  # constant command offset reaching the joints


def compensation_loop() -> sb.Diagram:
    """w_cmd constant; the plant receives w_out + NOISE; q fed back to the compensator."""
    d = sb.Diagram("pcomp", dt=DT)
    d.add("cmd", sb.Constant(W0))
    d.add("pc", PCompensation(th_i=TH_I))
    d.add("noise", sb.Constant(NOISE))
    d.add("sum", sb.Sum("++", shape=4))
    d.add("plant", IdealKinematicPlant(q0=TH_I))
    d.connect("cmd", "pc.w_cmd")
    d.connect("plant.q", "pc.q")
    d.connect("pc.w_out", "sum.u1")
    d.connect("noise", "sum.u2")
    d.connect("sum", "plant.w_cmd")
    return d


def test_drift_is_linear_without_and_bounded_with_compensation() -> None:
    kq = np.array([0.0, 2.0, 5.0])
    d = compensation_loop()
    res = d.simulate(t_end=4.0, params={"pc.Kq": sb.Batch(kq)})
    k = np.arange(len(res.t))[:, None]
    th_d = TH_I + k * DT * W0  # the compensator's reference, integrated from th_i
    drift = res["plant.q"] - th_d
    # Kq = 0: drift grows without bound, with the slope of the offset.
    np.testing.assert_allclose(drift[0], k * DT * NOISE, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.polyfit(res.t, drift[0], 1)[0], NOISE, rtol=1e-8)
    # Kq > 0: delta[k] = (n / Kq)(1 - (1 - Kq dt)^k) -> n / Kq.
    for m in (1, 2):
        expected = NOISE / kq[m] * (1.0 - (1.0 - kq[m] * DT) ** k)
        np.testing.assert_allclose(drift[m], expected, rtol=1e-7, atol=1e-12)
        assert np.all(np.abs(drift[m]) <= np.abs(NOISE) / kq[m] + 1e-11)  # bounded by the steady state
    np.testing.assert_allclose(drift[2][-1], NOISE / 5.0, rtol=1e-8)  # (1 - 5 dt)^4000 ~ 2e-9: steady


def test_without_noise_compensation_changes_nothing() -> None:
    d = compensation_loop()
    res = d.simulate(t_end=0.5, params={"noise.value": np.zeros(4)})
    np.testing.assert_array_equal(res["pc.w_out"], np.broadcast_to(W0, res["pc.w_out"].shape))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"Kq": -1.0}, r"PCompensation: parameter 'Kq' must be >= 0"),
        ({"Kq": [1.0, 1.0, 1.0]}, r"parameter 'Kq' must be a scalar or have shape \(4,\)"),
        ({"th_i": [0.0, 0.0, 0.0]}, r"parameter 'th_i' must be a scalar or have shape \(4,\)"),
    ],
)
def test_invalid_compensation_parameters_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(sb.ParameterError, match=match):
        PCompensation(**kwargs)
