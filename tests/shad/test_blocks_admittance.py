"""Admittance block (eq. 10-11) against the analytic response of 1/(M s + B)."""

from __future__ import annotations

import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.shad import Admittance

DT = 1e-3
F = np.array([10.0, -4.0, 25.0])  # force step per axis, N
M = np.array([100.0, 200.0, 50.0])  # kg
B = np.array([100.0, 50.0, 200.0])  # N s/m
X0 = np.array([1.3, 0.0, 1.0])


def step_diagram(adm: Admittance, t_step: float = 0.0) -> sb.Diagram:
    """F_D = step of F at t_step, F_S = 0: V_d = F / (M s + B)."""
    d = sb.Diagram("adm_step", dt=DT)
    d.add("fd", sb.Step(amplitude=F, t_step=t_step, unit="N"))
    d.add("fs", sb.Constant(np.zeros(3), unit="N"))
    d.add("adm", adm)
    d.connect("fd", "adm.f_d")
    d.connect("fs", "adm.f_s")
    return d


def test_step_response_is_the_zoh_sequence_and_the_continuous_response() -> None:
    res = step_diagram(Admittance(M=M, B=B, x_d0=X0)).simulate(t_end=3.0)
    k = np.arange(len(res.t))[:, None]
    a = np.exp(-B * DT / M)  # zoh pole of 1/(M s + B)
    v_zoh = F / B * (1.0 - a**k)
    v = res["adm.v_d"]
    np.testing.assert_allclose(v, v_zoh, rtol=1e-12, atol=1e-15)
    # For a held step the zoh sequence is the continuous response at the samples.
    t = res.t[:, None]
    np.testing.assert_allclose(v, F / B * (1.0 - np.exp(-B * t / M)), rtol=1e-12, atol=1e-15)
    # X_d: forward-Euler sum of v_d, closed form; and the continuous integral to O(dt).
    xd_sum = X0 + DT * F / B * (k - (1.0 - a**k) / (1.0 - a))
    np.testing.assert_allclose(res["adm.x_d"], xd_sum, rtol=1e-10, atol=1e-13)
    xd_cont = X0 + F / B * (t - M / B * (1.0 - np.exp(-B * t / M)))
    assert np.all(np.abs(res["adm.x_d"] - xd_cont) <= DT * np.abs(F / B) + 1e-12)


def test_sign_follows_eq_11_and_a_late_step_starts_from_rest() -> None:
    d = sb.Diagram("adm_sign", dt=DT)
    d.add("fd", sb.Constant(np.zeros(3), unit="N"))
    d.add("fs", sb.Step(amplitude=F, t_step=0.5, unit="N"))
    d.add("adm", Admittance(M=100.0, B=100.0, x_d0=np.zeros(3)))
    d.connect("fd", "adm.f_d")
    d.connect("fs", "adm.f_s")
    res = d.simulate(t_end=1.5)
    v = res["adm.v_d"]
    assert np.all(v[res.t <= 0.5] == 0.0)
    t = np.maximum(res.t - 0.5, 0.0)[:, None]
    np.testing.assert_allclose(v, -F / 100.0 * (1.0 - np.exp(-t)), rtol=1e-12, atol=1e-15)


def test_scalar_M_B_apply_to_every_axis() -> None:
    r3 = step_diagram(Admittance(M=[150.0] * 3, B=[80.0] * 3)).simulate(t_end=0.5)
    r1 = step_diagram(Admittance(M=150.0, B=80.0)).simulate(t_end=0.5)
    assert np.array_equal(r3["adm.v_d"], r1["adm.v_d"])


@pytest.mark.parametrize(
    "Mb, Bb",
    [
        (
            np.array([[100.0, 200.0, 50.0], [300.0, 100.0, 100.0], [100.0, 100.0, 100.0]]),
            np.array([100.0, 200.0, 50.0]),
        ),
        (np.array([100.0, 400.0, 250.0]), np.array([[100.0, 50.0, 200.0], [200.0, 200.0, 200.0], [75.0, 1.0, 9.0]])),
    ],
    ids=["M(N,3)-B(N,)", "M(N,)-B(N,3)"],
)
def test_batched_M_B_equal_single_runs_exactly(Mb: np.ndarray, Bb: np.ndarray) -> None:
    d = step_diagram(Admittance(M=M, B=B, x_d0=X0))
    batch = d.simulate(t_end=1.0, params={"adm.M": sb.Batch(Mb), "adm.B": sb.Batch(Bb)})
    for m in range(3):
        single = d.simulate(t_end=1.0, params={"adm.M": Mb[m], "adm.B": Bb[m]})
        for port in ("adm.v_d", "adm.x_d"):
            assert np.array_equal(batch[port][m], single[port]), (m, port)


def test_v_d_is_strictly_proper_so_a_loop_needs_no_delay() -> None:
    adm = Admittance(M=10.0, B=10.0, x_d0=np.zeros(3))
    assert adm.outputs["v_d"].feedthrough == () and adm.outputs["x_d"].feedthrough == ()
    # f_s = c v_d (a viscous environment): V_d = F / (M s + B + c).
    d = sb.Diagram("adm_loop", dt=DT)
    d.add("fd", sb.Constant(np.full(3, 5.0), unit="N"))
    d.add("adm", adm)
    d.add("env", sb.Gain(30.0, shape=3, unit_in="m/s", unit_out="N"))
    d.connect("fd", "adm.f_d")
    d.connect("adm.v_d", "env")
    d.connect("env", "adm.f_s")
    res = d.simulate(t_end=6.0)  # 24 closed-loop time constants M / (B + c)
    np.testing.assert_allclose(res["adm.v_d"][-1], 5.0 / 40.0, rtol=1e-9)
    # A method with a direct term feeds through, and the same loop is refused.
    d2 = sb.Diagram("adm_loop_tustin", dt=DT)
    d2.add("fd", sb.Constant(np.full(3, 5.0), unit="N"))
    d2.add("adm", Admittance(M=10.0, B=10.0, method="tustin"))
    d2.add("env", sb.Gain(30.0, shape=3))
    d2.connect("fd", "adm.f_d")
    d2.connect("adm.v_d", "env")
    d2.connect("env", "adm.f_s")
    with pytest.raises(sb.AlgebraicLoopError, match=r"adm\.v_d -> env\.u"):
        d2.compile()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"M": 0.0}, r"Admittance: parameter 'M' must be > 0"),
        ({"M": [100.0, -1.0, 100.0]}, r"Admittance: parameter 'M' must be > 0"),
        ({"M": float("nan")}, r"Admittance: parameter 'M' contains NaN or inf"),
        ({"B": -5.0}, r"Admittance: parameter 'B' must be > 0"),
        ({"B": [1.0, float("nan"), 1.0]}, r"Admittance: parameter 'B' contains NaN or inf"),
        (
            {"M": [1.0, 2.0]},
            r"Admittance: parameter 'M' must be a scalar or have shape \(3,\) per member, got shape \(2,\)",
        ),
        ({"x_d0": [0.0, 0.0]}, r"parameter 'x_d0' must be a scalar or have shape \(3,\)"),
        ({"method": "rk4"}, r"Admittance: parameter 'method' must be one of \['zoh'"),
    ],
)
def test_invalid_parameters_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(sb.ParameterError, match=match):
        Admittance(**kwargs)


def test_invalid_overrides_at_run_time_are_named() -> None:
    d = step_diagram(Admittance())
    with pytest.raises(sb.ParameterError, match=r"block 'adm': parameter 'M' must be > 0"):
        d.simulate(t_end=0.01, params={"adm.M": sb.Batch([100.0, -1.0])})
    with pytest.raises(sb.ParameterError, match=r"block 'adm': parameter 'B' contains NaN"):
        d.simulate(t_end=0.01, params={"adm.B": np.nan})
    with pytest.raises(sb.ParameterError, match=r"parameter 'B' must be a scalar or have shape \(3,\) per member"):
        d.simulate(t_end=0.01, params={"adm.B": sb.Batch(np.ones((2, 4)))})
