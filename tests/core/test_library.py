"""Tests of the block library (shad_blocks/blocks) against analytic or independent results.

Every block runs through the one shared harness ``run_block`` (tests/core/conftest.py):
the block alone in a diagram, its inputs given as arrays over ticks.
References come from closed forms, numpy, scipy.signal and python-control.
"""

from __future__ import annotations

import math
import re

import control
import numpy as np
import pytest
import scipy.signal

import shad_blocks as sb


def rand(*shape: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=shape)


# ============================================================================
# the harness itself
# ============================================================================
def test_harness_export_and_fromarray_feeds_agree(run_block) -> None:
    u = rand(51, 3, seed=1)
    for block in (lambda: sb.Gain([1.0, -2.0, 0.5]), lambda: sb.Integrator(shape=3, method="trapezoidal")):
        a = run_block(block(), u, dt=0.01, feed="export")
        b = run_block(block(), u, dt=0.01, feed="fromarray")
        assert a.y.shape == (51, 3)
        np.testing.assert_array_equal(a.y, b.y)
        np.testing.assert_allclose(a.t, np.arange(51) * 0.01)


def test_harness_batched_inputs_both_feeds(run_block) -> None:
    u = rand(3, 21, seed=2)  # (N, T) for a scalar port
    a = run_block(sb.Gain(2.0), u, feed="export")
    b = run_block(sb.Gain(2.0), u, feed="fromarray")
    assert a.y.shape == (3, 21)
    np.testing.assert_array_equal(a.y, 2.0 * u)
    np.testing.assert_array_equal(b.y, 2.0 * u)


# ============================================================================
# sources
# ============================================================================
def test_constant_scalar_matrix_and_batched(run_block) -> None:
    np.testing.assert_array_equal(run_block(sb.Constant(2.5), n=4).y, np.full(5, 2.5))
    m = np.arange(6.0).reshape(2, 3)
    out = run_block(sb.Constant(m), n=3).y
    assert out.shape == (4, 2, 3)
    np.testing.assert_array_equal(out, np.broadcast_to(m, (4, 2, 3)))
    out = run_block(sb.Constant(sb.Batch([1.0, -1.0])), n=2).y
    np.testing.assert_array_equal(out, [[1.0] * 3, [-1.0] * 3])


def test_step_switches_exactly_at_t_step_tick(run_block) -> None:
    r = run_block(sb.Step(amplitude=3.0, t_step=1.0, initial=-1.0), n=2000, dt=1e-3)
    k = np.arange(2001)
    np.testing.assert_array_equal(r.y, np.where(k >= 1000, 2.0, -1.0))
    assert r.y[999] == -1.0 and r.y[1000] == 2.0


@pytest.mark.parametrize(
    ("t_step", "dt", "tick"),
    [(0.3, 0.1, 3), (0.25, 0.1, 3), (0.0, 0.1, 0), (0.7, 0.1, 7), (0.007, 1e-3, 7), (2.5e-3, 1e-3, 3)],
)
def test_step_tick_rounding(run_block, t_step: float, dt: float, tick: int) -> None:
    y = run_block(sb.Step(t_step=t_step), n=10, dt=dt).y
    assert int(np.argmax(y)) == tick and y[tick - 1 if tick else 0] == (0.0 if tick else 1.0)


def test_step_vector_and_batched(run_block) -> None:
    # one switching time per element, and an array initial value with a scalar amplitude
    y = run_block(sb.Step(amplitude=[1.0, 2.0], t_step=[0.1, 0.2]), n=3, dt=0.1).y
    np.testing.assert_array_equal(y, [[0, 0], [1, 0], [1, 2], [1, 2]])
    y = run_block(sb.Step(amplitude=1.0, t_step=0.2, initial=[0.0, 1.0]), n=3, dt=0.1).y
    np.testing.assert_array_equal(y, [[0, 1], [0, 1], [1, 2], [1, 2]])
    y = run_block(sb.Step(amplitude=1.0, t_step=sb.Batch([0.1, 0.2])), n=3, dt=0.1).y
    np.testing.assert_array_equal(y, [[0, 1, 1, 1], [0, 0, 1, 1]])


def test_step_shape_error() -> None:
    with pytest.raises(
        sb.ParameterError, match=r"Step: the shapes of amplitude \(2,\), t_step \(\) and initial \(3,\) differ"
    ):
        sb.Step(amplitude=[1.0, 2.0], initial=[0.0, 0.0, 0.0])


def test_ramp(run_block) -> None:
    dt = 0.01
    r = run_block(sb.Ramp(slope=2.0, t_start=0.105, initial=1.0), n=100, dt=dt)
    t = np.arange(101) * dt
    np.testing.assert_allclose(r.y, 1.0 + 2.0 * np.maximum(t - 0.105, 0.0), rtol=0, atol=1e-14)
    assert r.y[10] == 1.0 and r.y[11] > 1.0


def test_sine(run_block) -> None:
    dt = 1e-3
    r = run_block(sb.Sine(amplitude=2.0, frequency=3.0, phase=0.4, bias=-1.0), n=1000, dt=dt)
    t = np.arange(1001) * dt
    np.testing.assert_allclose(r.y, -1.0 + 2.0 * np.sin(2 * np.pi * 3.0 * t + 0.4), atol=1e-13)
    rb = run_block(sb.Sine(frequency=sb.Batch([1.0, 2.0])), n=1000, dt=dt)
    np.testing.assert_allclose(rb.y, np.sin(2 * np.pi * np.array([[1.0], [2.0]]) * t), atol=1e-13)


def test_chirp_phase_and_instantaneous_frequency(run_block) -> None:
    dt, f0, f1, t1 = 1e-4, 1.0, 9.0, 2.0
    n = 30000  # 3 s: past t1 the sweep continues at the same rate
    y = run_block(sb.Chirp(f0=f0, f1=f1, t1=t1, amplitude=1.5), n=n, dt=dt).y
    t = np.arange(n + 1) * dt
    np.testing.assert_allclose(y, 1.5 * np.sin(2 * np.pi * (f0 * t + (f1 - f0) * t**2 / (2 * t1))), atol=1e-10)
    # Zero crossings are half a turn apart in phase; for a quadratic phase
    # phi(t2) - phi(t1) = 2 pi (t2 - t1) f(t_mid) exactly, so f(t_mid) = 1 / (2 (t2 - t1)).
    s = np.signbit(y)  # y[0] = 0 counts as positive: the start is not a crossing
    idx = np.nonzero(s[1:] != s[:-1])[0]
    tz = t[idx] - y[idx] * dt / (y[idx + 1] - y[idx])  # linear interpolation of each crossing
    f_est = 1.0 / (2.0 * np.diff(tz))
    t_mid = 0.5 * (tz[1:] + tz[:-1])
    np.testing.assert_allclose(f_est, f0 + (f1 - f0) * t_mid / t1, rtol=2e-3)
    assert f_est[-1] > f1  # still sweeping after t1
    with pytest.raises(sb.ParameterError, match="'t1' must be > 0"):
        sb.Chirp(t1=0.0)


def test_fromarray_zoh_linear_and_hold(run_block) -> None:
    times = [0.2, 0.45, 0.5, 1.0]
    values = [1.0, -2.0, 4.0, 0.0]
    dt = 0.05
    t = np.arange(31) * dt  # 0 .. 1.5: before, inside and after the table
    zoh = run_block(sb.FromArray(times, values), n=30, dt=dt).y
    idx = np.clip(np.searchsorted(times, t + 1e-9, side="right") - 1, 0, 3)
    np.testing.assert_array_equal(zoh, np.asarray(values)[idx])
    assert zoh[0] == 1.0 and zoh[-1] == 0.0  # hold before and after
    lin = run_block(sb.FromArray(times, values, interpolation="linear"), n=30, dt=dt).y
    np.testing.assert_allclose(lin, np.interp(t, times, values), atol=1e-13)


def test_fromarray_vector_and_batched_values(run_block) -> None:
    times = [0.0, 1.0]
    v = np.array([[0.0, 10.0], [1.0, 20.0]])
    y = run_block(sb.FromArray(times, v, interpolation="linear"), n=4, dt=0.25).y
    np.testing.assert_allclose(y, [[0, 10], [0.25, 12.5], [0.5, 15], [0.75, 17.5], [1, 20]])
    yb = run_block(sb.FromArray(times, sb.Batch([[0.0, 1.0], [2.0, 4.0]]), interpolation="linear"), n=2, dt=0.5).y
    np.testing.assert_allclose(yb, [[0, 0.5, 1], [2, 3, 4]])


def test_fromarray_error_extrapolation(run_block) -> None:
    ok = run_block(sb.FromArray([0.0, 0.1], [1.0, 2.0], extrapolation="error"), n=1, dt=0.1).y
    np.testing.assert_array_equal(ok, [1.0, 2.0])
    with pytest.raises(sb.SimulationError, match=r"t = 0.2 s is outside the table \(0\.\.0\.1 s\)"):
        run_block(sb.FromArray([0.0, 0.1], [1.0, 2.0], extrapolation="error"), n=3, dt=0.1)
    with pytest.raises(sb.SimulationError, match=r"t = 0 s is outside the table \(0\.1\.\.0\.3 s\)"):
        run_block(sb.FromArray([0.1, 0.3], [1.0, 2.0], extrapolation="error"), n=2, dt=0.1)
    # compiled (what mode="auto" runs for it): the C message names the block and the time the same way
    with pytest.raises(sb.SimulationError, match=r"block 'blk' \(FromArray\): time 0\.2 s is outside the table"):
        run_block(sb.FromArray([0.0, 0.1], [1.0, 2.0], extrapolation="error"), n=3, dt=0.1, mode="auto")


def test_fromarray_construction_errors() -> None:
    with pytest.raises(sb.ParameterError, match="'times' must be a 1-D strictly increasing"):
        sb.FromArray([0.0, 0.0], [1.0, 2.0])
    with pytest.raises(sb.ParameterError, match="'times' must be a 1-D strictly increasing"):
        sb.FromArray([[0.0, 1.0]], [1.0, 2.0])
    with pytest.raises(sb.ParameterError, match=r"'values' must have 2 samples along its first axis"):
        sb.FromArray([0.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(sb.ParameterError, match="interpolation must be 'zoh' or 'linear'"):
        sb.FromArray([0.0, 1.0], [1.0, 2.0], interpolation="cubic")
    with pytest.raises(sb.ParameterError, match="extrapolation must be 'hold' or 'error'"):
        sb.FromArray([0.0, 1.0], [1.0, 2.0], extrapolation="zero")
    with pytest.raises(sb.ParameterError, match="'values' contains NaN or inf"):
        sb.FromArray([0.0, 1.0], [1.0, np.nan])


# ============================================================================
# math
# ============================================================================
def test_gain_scalar_elementwise_matrix(run_block) -> None:
    u3 = rand(11, 3, seed=3)
    np.testing.assert_array_equal(run_block(sb.Gain(2.5), u3[:, 0]).y, 2.5 * u3[:, 0])
    np.testing.assert_array_equal(run_block(sb.Gain(-1.5, shape=3), u3).y, -1.5 * u3)
    k = np.array([1.0, -2.0, 0.25])
    np.testing.assert_array_equal(run_block(sb.Gain(k), u3).y, k * u3)
    K = rand(2, 3, seed=4)
    g = sb.Gain(K)
    assert g.inputs["u"].shape == (3,) and g.outputs["y"].shape == (2,)
    np.testing.assert_allclose(run_block(g, u3).y, u3 @ K.T, rtol=1e-14, atol=1e-15)
    # a 2-D k applied elementwise on request
    u23 = rand(5, 2, 3, seed=5)
    np.testing.assert_array_equal(run_block(sb.Gain(K, multiplication="elementwise"), u23).y, K * u23)
    # a 1x1 "matrix" gain on a length-1 vector
    np.testing.assert_array_equal(run_block(sb.Gain([[3.0]]), u3[:, :1]).y, 3.0 * u3[:, :1])


def test_gain_errors() -> None:
    with pytest.raises(sb.ParameterError, match="multiplication must be 'auto', 'elementwise' or 'matrix'"):
        sb.Gain(1.0, multiplication="dot")
    with pytest.raises(sb.ParameterError, match=r"a matrix gain needs a 2-D k, got shape \(2,\)"):
        sb.Gain([1.0, 2.0], multiplication="matrix")
    with pytest.raises(sb.ParameterError, match=r"k of shape \(2,\) does not fit shape=3"):
        sb.Gain([1.0, 2.0], shape=3)
    with pytest.raises(sb.ParameterError, match="'k' contains NaN or inf"):
        sb.Gain(np.inf)
    with pytest.raises(sb.ParameterError, match="'k' must be numeric"):
        sb.Gain("two")


def test_sum_with_signs(run_block) -> None:
    a, b, c = rand(3, 9, 2, seed=6)
    r = run_block(sb.Sum("+-+", shape=2), {"u1": a, "u2": b, "u3": c})
    np.testing.assert_allclose(r.y, a - b + c, atol=1e-15)
    np.testing.assert_array_equal(run_block(sb.Sum("++", shape=2), {"u1": a, "u2": b}).y, a + b)
    np.testing.assert_array_equal(run_block(sb.Sum("+-", shape=2), {"u1": a, "u2": b}).y, a - b)
    np.testing.assert_array_equal(run_block(sb.Sum("-+", shape=2), {"u1": a, "u2": b}).y, b - a)
    np.testing.assert_array_equal(run_block(sb.Sum([-1, -1], shape=2), {"u1": a, "u2": b}).y, -a - b)
    np.testing.assert_array_equal(run_block(sb.Sum("-", shape=2), {"u1": a}).y, -a)


def test_sum_errors() -> None:
    with pytest.raises(sb.ParameterError, match="signs must be a string of '\\+' and '-'"):
        sb.Sum("+*")
    with pytest.raises(sb.ParameterError, match="signs must be a string of '\\+' and '-'"):
        sb.Sum("")
    with pytest.raises(sb.ParameterError, match="signs must be \\+1 or -1"):
        sb.Sum([1, 2])
    with pytest.raises(sb.ParameterError, match="signs must be \\+1 or -1"):
        sb.Sum([])


def test_product_with_division(run_block) -> None:
    a, b, c = 1.0 + np.abs(rand(3, 9, seed=7))
    np.testing.assert_allclose(run_block(sb.Product("*/"), {"u1": a, "u2": b}).y, a / b, rtol=1e-15)
    np.testing.assert_allclose(run_block(sb.Product("/*"), {"u1": a, "u2": b}).y, b / a, rtol=1e-15)
    np.testing.assert_allclose(run_block(sb.Product("**/"), {"u1": a, "u2": b, "u3": c}).y, a * b / c, rtol=1e-15)
    np.testing.assert_allclose(run_block(sb.Product("/"), {"u1": a}).y, 1.0 / a, rtol=1e-15)
    v = 1.0 + np.abs(rand(2, 4, 3, seed=8))
    np.testing.assert_allclose(run_block(sb.Product("**", shape=3), {"u1": v[0], "u2": v[1]}).y, v[0] * v[1])
    with pytest.raises(sb.ParameterError, match="ops must be a string of '\\*' and '/'"):
        sb.Product("*+")
    with pytest.raises(sb.ParameterError, match="ops must be a string of '\\*' and '/'"):
        sb.Product("")


def test_saturation(run_block) -> None:
    u = 3.0 * rand(40, 2, seed=9)
    lo, hi = np.array([-1.0, -0.5]), np.array([2.0, 0.5])
    np.testing.assert_array_equal(run_block(sb.Saturation(lo, hi, shape=2), u).y, np.clip(u, lo, hi))
    np.testing.assert_array_equal(run_block(sb.Saturation(-1.0, 1.0), u[:, 0]).y, np.clip(u[:, 0], -1, 1))
    np.testing.assert_array_equal(run_block(sb.Saturation(0.3, 0.3), u[:, 0]).y, np.full(40, 0.3))
    # batched scalar lower limits (N = 3) against a vector upper limit
    y = run_block(sb.Saturation(sb.Batch([-1.0, -2.0, -3.0]), hi, shape=2), u).y
    for m, low in enumerate((-1.0, -2.0, -3.0)):
        np.testing.assert_array_equal(y[m], np.clip(u, low, hi))


def test_saturation_errors(run_block) -> None:
    with pytest.raises(sb.ParameterError, match="Saturation: parameter 'lower' must be <= 'upper'"):
        sb.Saturation(lower=1.0, upper=0.0)
    with pytest.raises(sb.ParameterError, match="Saturation: parameter 'lower' must be <= 'upper'"):
        sb.Saturation(lower=sb.Batch([0.0, 2.0]), upper=1.0)
    with pytest.raises(sb.ParameterError, match="Saturation: parameter 'lower' must be <= 'upper'"):
        sb.Saturation(lower=sb.Batch([0.0, 0.0, 0.0]), upper=[1.0, -1.0], shape=2)
    with pytest.raises(sb.ParameterError, match=r"block 'blk' \(Saturation\): parameter 'lower' must be <= 'upper'"):
        run_block(sb.Saturation(), np.zeros(3), params={"lower": 5.0})


def test_dead_zone(run_block) -> None:
    u = np.linspace(-3.0, 3.0, 61)
    expected = np.where(u > 1.0, u - 1.0, np.where(u < -0.5, u + 0.5, 0.0))
    np.testing.assert_allclose(run_block(sb.DeadZone(-0.5, 1.0), u).y, expected, atol=1e-15)
    # vector signal, batched band edge
    uv = np.stack([u, -u], axis=1)
    y = run_block(sb.DeadZone(start=sb.Batch([-1.0, -2.0]), end=1.0, shape=2), uv).y
    for m, start in enumerate((-1.0, -2.0)):
        np.testing.assert_allclose(y[m], np.where(uv > 1, uv - 1, np.where(uv < start, uv - start, 0.0)), atol=1e-15)


def test_dead_zone_errors(run_block) -> None:
    with pytest.raises(sb.ParameterError, match="DeadZone: parameter 'start' must be <= 'end'"):
        sb.DeadZone(start=1.0, end=0.0)
    with pytest.raises(sb.ParameterError, match="DeadZone: parameter 'start' must be <= 'end'"):
        sb.DeadZone(start=sb.Batch([0.0, 2.0]), end=1.0)
    with pytest.raises(sb.ParameterError, match=r"block 'blk' \(DeadZone\): parameter 'start' must be <= 'end'"):
        run_block(sb.DeadZone(), np.zeros(3), params={"start": 3.0})


def test_quantizer(run_block) -> None:
    u = np.concatenate([7.0 * rand(200, seed=10), [-0.25, 0.25, 0.75, -0.75, 0.0]])
    q = 0.5
    np.testing.assert_array_equal(run_block(sb.Quantizer(q), u).y, q * np.floor(u / q + 0.5))
    y = run_block(sb.Quantizer(0.5), np.array([0.25, -0.25, 0.26, 1.0])).y
    np.testing.assert_array_equal(y, [0.5, 0.0, 0.5, 1.0])  # halves round up
    y3 = run_block(sb.Quantizer(0.1, shape=3), np.full((2, 3), 0.123)).y
    np.testing.assert_allclose(y3, np.full((2, 3), 0.1))
    with pytest.raises(sb.ParameterError, match=r"Quantizer: parameter 'interval' must be > 0 \(got 0\.\)"):
        sb.Quantizer(0.0)


def rate_limit_reference(u: np.ndarray, rising: float, falling: float, x0, dt: float) -> np.ndarray:
    y = np.empty_like(u)
    prev = np.asarray(x0, dtype=float)
    for k in range(len(u)):
        step = u[k] - prev
        step = np.minimum(np.maximum(step, falling * dt), rising * dt)
        y[k] = prev = prev + step
    return y


def test_rate_limiter(run_block) -> None:
    dt = 0.01
    u = np.concatenate([np.zeros(5), np.full(40, 1.0), np.full(40, -0.5), 0.1 * rand(20, seed=11)])
    y = run_block(sb.RateLimiter(rising=5.0, falling=-2.0, x0=0.2), u, dt=dt).y
    np.testing.assert_allclose(y, rate_limit_reference(u, 5.0, -2.0, 0.2, dt), atol=1e-14)
    # by hand: from x0 = 0.2, falls 0.02 per step toward 0, then rises 0.05 per step toward 1
    np.testing.assert_allclose(y[:5], [0.18, 0.16, 0.14, 0.12, 0.10], atol=1e-14)
    np.testing.assert_allclose(y[5:9], [0.15, 0.20, 0.25, 0.30], atol=1e-14)
    assert np.all(np.diff(y) <= 5.0 * dt + 1e-12) and np.all(np.diff(y) >= -2.0 * dt - 1e-12)
    # vector signal with a vector initial output
    uv = np.tile([[1.0, -1.0, 0.0]], (10, 1))
    yv = run_block(sb.RateLimiter(rising=1.0, falling=-1.0, x0=[0.0, 0.0, 0.5], shape=3), uv, dt=0.1).y
    np.testing.assert_allclose(yv, rate_limit_reference(uv, 1.0, -1.0, [0.0, 0.0, 0.5], 0.1), atol=1e-14)


def test_rate_limiter_errors() -> None:
    with pytest.raises(sb.ParameterError, match=r"RateLimiter: parameter 'rising' must be > 0"):
        sb.RateLimiter(rising=0.0)
    with pytest.raises(sb.ParameterError, match=r"RateLimiter: parameter 'falling' must be < 0"):
        sb.RateLimiter(falling=1.0)


# ============================================================================
# routing
# ============================================================================
def test_mux_demux(run_block) -> None:
    a, b, c = rand(7, 2, seed=12), rand(7, seed=13), rand(7, 3, seed=14)
    mux = run_block(sb.Mux([2, 1, 3]), {"u1": a, "u2": b, "u3": c}).y
    assert mux.shape == (7, 6)
    np.testing.assert_array_equal(mux, np.column_stack([a, b, c]))
    dem = run_block(sb.Demux([2, 1, 3]), mux)
    assert dem["y2"].shape == (7,)
    np.testing.assert_array_equal(dem["y1"], a)
    np.testing.assert_array_equal(dem["y2"], b)
    np.testing.assert_array_equal(dem["y3"], c)
    # an int means that many scalars
    m3 = sb.Mux(3)
    assert [p.shape for p in m3.inputs.values()] == [(), (), ()]
    d3 = run_block(sb.Demux(3), c)
    for i in range(3):
        np.testing.assert_array_equal(d3[f"y{i + 1}"], c[:, i])


def test_mux_demux_errors() -> None:
    with pytest.raises(sb.ParameterError, match="Mux: sizes must be positive integers"):
        sb.Mux([2, 0])
    with pytest.raises(sb.ParameterError, match="Demux: sizes must be positive integers"):
        sb.Demux(0)


# ============================================================================
# integrators, delays, holds
# ============================================================================
INTEGRATOR_TF = {  # discrete transfer functions (num, den) in z, times T
    "forward_euler": ([1.0], [1.0, -1.0]),
    "backward_euler": ([1.0, 0.0], [1.0, -1.0]),
    "trapezoidal": ([0.5, 0.5], [1.0, -1.0]),
}


@pytest.mark.parametrize("method", sorted(INTEGRATOR_TF))
def test_integrator_matches_discrete_tf(run_block, method: str) -> None:
    dt, gain = 0.01, 1.7
    u = rand(501, seed=15)
    num, den = INTEGRATOR_TF[method]
    _, ref = scipy.signal.dlsim((gain * dt * np.asarray(num), den, dt), u)
    y = run_block(sb.Integrator(method=method, gain=gain), u, dt=dt).y
    np.testing.assert_allclose(y, ref[:, 0], rtol=0, atol=1e-12)
    # the same with python-control's discrete tf
    ref2 = control.forced_response(control.tf(gain * dt * np.asarray(num), den, dt), T=np.arange(501) * dt, U=u)
    np.testing.assert_allclose(y, ref2.outputs, rtol=0, atol=1e-12)
    # forward Euler is the only one without direct feedthrough
    assert sb.Integrator(method=method).outputs["y"].feedthrough == (() if method == "forward_euler" else ("u",))


def test_integrator_x0_and_vector(run_block) -> None:
    u = rand(30, 2, seed=16)
    y = run_block(sb.Integrator(x0=[1.0, -2.0], gain=[2.0, 0.5], method="backward_euler"), u, dt=0.1).y
    expected = np.array([1.0, -2.0]) + 0.1 * np.array([2.0, 0.5]) * np.cumsum(u, axis=0)
    np.testing.assert_allclose(y, expected, atol=1e-13)
    # matrix signal with a scalar x0 broadcast over it
    um = rand(10, 2, 2, seed=17)
    ym = run_block(sb.Integrator(x0=3.0, shape=(2, 2)), um, dt=0.5).y
    np.testing.assert_allclose(ym, 3.0 + 0.5 * np.concatenate([np.zeros((1, 2, 2)), np.cumsum(um, 0)[:-1]]), atol=1e-13)


@pytest.mark.parametrize(("method", "order"), [("forward_euler", 1), ("backward_euler", 1), ("trapezoidal", 2)])
def test_integrator_converges_to_continuous_integral(run_block, method: str, order: int) -> None:
    # y(t) = int_0^t sin(s) ds = 1 - cos(t); the global error of the scheme is O(dt^order).
    # (sin(0) = 0 matters for trapezoidal: with zero initial conditions its tf T/2 (z+1)/(z-1)
    # gives y[0] = T/2 u[0], an O(dt) offset for inputs that do not start at 0.)
    errors = []
    for dt in (0.02, 0.01):
        n = round(3.0 / dt)
        t = np.arange(n + 1) * dt
        y = run_block(sb.Integrator(method=method), np.sin(t), dt=dt).y
        errors.append(np.max(np.abs(y - (1.0 - np.cos(t)))))
    ratio = errors[0] / errors[1]
    assert 2**order * 0.85 < ratio < 2**order * 1.15, (errors, ratio)
    assert errors[1] <= (0.01 if order == 1 else 3.0 * 0.01**2 / 12)  # dt max|u| resp. t_end dt^2 max|u''| / 12


def test_integrator_of_sine_trapezoidal(run_block) -> None:
    dt = 1e-3
    t = np.arange(3001) * dt
    y = run_block(sb.Integrator(method="trapezoidal"), np.sin(t), dt=dt).y
    np.testing.assert_allclose(y, 1.0 - np.cos(t), atol=dt**2)  # error ~ t dt^2 / 12
    y = run_block(sb.Integrator(method="forward_euler"), np.sin(t), dt=dt).y
    np.testing.assert_allclose(y, 1.0 - np.cos(t), atol=dt)


@pytest.mark.parametrize("method", sorted(INTEGRATOR_TF))
def test_multirate_integrator(run_block, method: str) -> None:
    dt, n_per = 0.01, 5
    u = rand(101, seed=18)
    y = run_block(sb.Integrator(method=method, sample_period=n_per * dt), u, dt=dt).y
    # runs at T = 5 dt on the samples u[0], u[5], ... and holds its output in between
    num, den = INTEGRATOR_TF[method]
    T = n_per * dt
    _, slow = scipy.signal.dlsim((T * np.asarray(num), den, T), u[::n_per])
    np.testing.assert_allclose(y, slow[np.arange(101) // n_per, 0], atol=1e-12)


def test_integrator_errors() -> None:
    with pytest.raises(sb.ParameterError, match="Integrator: method must be one of"):
        sb.Integrator(method="rk4")
    with pytest.raises(
        sb.ParameterError, match=r"Integrator: parameter 'gain' of shape \(3,\) does not fit the signal shape \(2,\)"
    ):
        sb.Integrator(gain=[1.0, 2.0, 3.0], shape=2)
    with pytest.raises(sb.ParameterError, match="Integrator: parameter 'x0' contains NaN"):
        sb.Integrator(x0=np.nan)


def test_unit_delay(run_block) -> None:
    u = rand(20, seed=19)
    y = run_block(sb.UnitDelay(x0=4.0), u).y
    np.testing.assert_array_equal(y, np.concatenate([[4.0], u[:-1]]))
    uv = rand(6, 3, seed=20)
    yv = run_block(sb.UnitDelay(x0=[1.0, 2.0, 3.0]), uv).y
    np.testing.assert_array_equal(yv, np.vstack([[1.0, 2.0, 3.0], uv[:-1]]))
    assert sb.UnitDelay().outputs["y"].feedthrough == ()
    # one sample of its own period: samples u every 3 ticks, outputs the previous sample
    ym = run_block(sb.UnitDelay(x0=-1.0, sample_period=0.003), u, dt=1e-3).y
    samples = np.concatenate([[-1.0], u[::3]])
    np.testing.assert_array_equal(ym, samples[np.arange(20) // 3])


def test_zero_order_hold(run_block) -> None:
    dt = 1e-3
    u = rand(53, 2, seed=21)
    y = run_block(sb.ZeroOrderHold(5 * dt, shape=2), u, dt=dt).y
    np.testing.assert_array_equal(y, u[(np.arange(53) // 5) * 5])
    assert np.all(y[1:5] == y[0]) and np.all(y[5] == u[5])


def test_multirate_blocks_across_chunk_boundaries(run_block) -> None:
    # the engine works in chunks of ticks (4096 here); a period of 7 does not divide them
    dt, n = 1e-3, 10_000
    u = rand(n + 1, seed=33)
    k = np.arange(n + 1)
    np.testing.assert_array_equal(run_block(sb.ZeroOrderHold(7 * dt), u, dt=dt).y, u[(k // 7) * 7])
    noise = run_block(sb.WhiteNoise(seed=2, sample_period=7 * dt), n=n, dt=dt).y
    base = run_block(sb.WhiteNoise(seed=2), n=n // 7, dt=dt).y
    np.testing.assert_array_equal(noise, base[k // 7])


def test_zero_length_run(run_block) -> None:
    # t_end = 0: outputs at tick 0 only, no update
    np.testing.assert_array_equal(
        run_block(sb.Integrator(x0=2.0, method="backward_euler"), np.array([3.0]), dt=0.5).y, [3.5]
    )
    np.testing.assert_array_equal(run_block(sb.Step(t_step=0.0), n=0).y, [1.0])


def test_zero_order_hold_errors(run_block) -> None:
    with pytest.raises(sb.SampleTimeError, match="ZeroOrderHold: sample_period must be > 0, got 0.0"):
        sb.ZeroOrderHold(0.0)
    with pytest.raises(sb.SampleTimeError, match="ZeroOrderHold: sample_period must be > 0"):
        sb.ZeroOrderHold(-1e-3)
    with pytest.raises(sb.SampleTimeError, match="is not an integer multiple of the diagram step"):
        run_block(sb.ZeroOrderHold(0.0015), np.zeros(4), dt=1e-3)


# ============================================================================
# LTI: TransferFunction and StateSpace
# ============================================================================
def test_transfer_function_step_first_order(run_block) -> None:
    dt = 1e-3
    sys = control.tf([1.0], [100.0, 100.0])  # the admittance 1/(M s + B)
    n = 3000
    y = run_block(sb.TransferFunction(sys), np.ones(n + 1), dt=dt).y
    ref = control.step_response(control.sample_system(sys, dt, "zoh"), T=np.arange(n + 1) * dt)
    np.testing.assert_allclose(y, ref.outputs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, 0.01 * (1 - np.exp(-np.arange(n + 1) * dt)), atol=1e-12)  # exact zoh samples
    assert sb.TransferFunction(sys).outputs["y"].feedthrough == ()


def test_transfer_function_step_second_order(run_block) -> None:
    dt, wn, zeta = 1e-3, 10.0, 0.3
    sys = control.tf([wn**2], [1.0, 2 * zeta * wn, wn**2])
    n = 2000
    y = run_block(sb.TransferFunction(sys), np.ones(n + 1), dt=dt).y
    T = np.arange(n + 1) * dt
    # the same realisation discretised by control: exact to rounding
    ref = control.step_response(control.sample_system(control.ss(sys), dt, "zoh"), T=T)
    np.testing.assert_allclose(y, ref.outputs, rtol=0, atol=1e-12)
    # the discretised tf (another realisation): rounding differs at the 1e-12 level
    ref_tf = control.step_response(control.sample_system(sys, dt, "zoh"), T=T)
    np.testing.assert_allclose(y, ref_tf.outputs, rtol=0, atol=1e-10)
    # and the continuous step response at the sample instants (zoh is exact for a step)
    _, yc = control.step_response(sys, T=np.arange(n + 1) * dt)
    np.testing.assert_allclose(y, yc, atol=1e-9)


def test_transfer_function_tuple_form(run_block) -> None:
    u = rand(50, seed=22)
    a = run_block(sb.TransferFunction(([2.0], [1.0, 3.0])), u, dt=0.01).y
    b = run_block(sb.TransferFunction(control.tf([2.0], [1.0, 3.0])), u, dt=0.01).y
    np.testing.assert_array_equal(a, b)


def test_state_space_mimo(run_block) -> None:
    A = np.array([[0.0, 1.0, 0.0], [-4.0, -0.8, 1.0], [0.0, 0.0, -3.0]])
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 1.0]])
    D = np.array([[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]])
    sys = control.ss(A, B, C, D)
    dt, n = 0.01, 400
    u = rand(n + 1, 2, seed=23)
    blk = sb.StateSpace(sys)
    assert blk.inputs["u"].shape == (2,) and blk.outputs["y"].shape == (3,)
    assert blk.outputs["y"].feedthrough == ("u",)
    y = run_block(blk, u, dt=dt).y
    ref = control.forced_response(control.sample_system(sys, dt, "zoh"), T=np.arange(n + 1) * dt, U=u.T)
    np.testing.assert_allclose(y, ref.outputs.T, rtol=0, atol=1e-12)


def test_state_space_initial_state(run_block) -> None:
    A = np.array([[-1.0, 2.0], [-2.0, -1.0]])
    sys = control.ss(A, [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])
    dt, x0 = 0.05, np.array([1.0, -0.5])
    y = run_block(sb.StateSpace(sys, x0=x0), np.zeros(41), dt=dt).y
    Ad = control.sample_system(sys, dt, "zoh").A
    expected = [(np.linalg.matrix_power(Ad, k) @ x0)[0] for k in range(41)]
    np.testing.assert_allclose(y, expected, atol=1e-13)


@pytest.mark.parametrize("method", ["tustin", "foh", "backward_diff", "euler", "impulse"])
def test_discretisation_methods_match_control(run_block, method: str) -> None:
    sys = control.tf([3.0, 1.0], [1.0, 2.0, 5.0])
    dt, n = 0.02, 300
    u = rand(n + 1, seed=24)
    blk = sb.TransferFunction(sys, method=method)
    y = run_block(blk, u, dt=dt).y
    dsys = control.sample_system(control.ss(sys), dt, method=method)
    ref = control.forced_response(dsys, T=np.arange(n + 1) * dt, U=u)
    np.testing.assert_allclose(y, ref.outputs, rtol=0, atol=1e-12)
    # feedthrough is declared whenever the discretised system has a D term
    assert (blk.outputs["y"].feedthrough == ("u",)) == bool(np.any(dsys.D != 0))


def test_impulse_method_keeps_feedthrough_first_order(run_block) -> None:
    # impulse invariance gives D_d = C B T != 0 even for a strictly proper system
    sys = control.tf([1.0], [1.0, 2.0])
    y = run_block(sb.TransferFunction(sys, method="impulse"), np.ones(6), dt=0.1).y
    ref = control.forced_response(
        control.sample_system(control.ss(sys), 0.1, "impulse"), T=np.arange(6) * 0.1, U=np.ones(6)
    )
    np.testing.assert_allclose(y, ref.outputs, atol=1e-14)
    assert y[0] == pytest.approx(0.1)


def test_impulse_method_on_biproper_system_errors(run_block) -> None:
    with pytest.raises(sb.ParameterError, match="Impulse method is only applicable to strictly proper"):
        run_block(sb.TransferFunction(control.tf([1.0, 1.0], [1.0, 2.0]), method="impulse"), np.ones(3))


def test_biproper_tf_has_feedthrough(run_block) -> None:
    sys = control.tf([2.0, 3.0], [1.0, 1.0])  # (2s + 3)/(s + 1) = 2 + 1/(s + 1)
    blk = sb.TransferFunction(sys)
    assert blk.outputs["y"].feedthrough == ("u",)
    dt, n = 0.01, 200
    y = run_block(blk, np.ones(n + 1), dt=dt).y
    assert y[0] == pytest.approx(2.0)  # D u[0] at the first tick
    t = np.arange(n + 1) * dt
    np.testing.assert_allclose(y, 2.0 + (1 - np.exp(-t)), atol=1e-12)
    u = rand(n + 1, seed=25)
    ref = control.forced_response(control.sample_system(sys, dt, "zoh"), T=t, U=u)
    np.testing.assert_allclose(run_block(sb.TransferFunction(sys), u, dt=dt).y, ref.outputs, atol=1e-12)


def test_discrete_tf_with_matching_dt(run_block) -> None:
    dt = 0.1
    dsys = control.tf([0.5, 0.1], [1.0, -1.2, 0.5], dt)
    u = rand(60, seed=26)
    y = run_block(sb.TransferFunction(dsys), u, dt=dt).y
    _, ref = scipy.signal.dlsim(([0.5, 0.1], [1.0, -1.2, 0.5], dt), u)
    np.testing.assert_allclose(y, ref[:, 0], atol=1e-12)
    # dt = True (unspecified): takes the block's period
    y2 = run_block(sb.TransferFunction(control.tf([0.5, 0.1], [1.0, -1.2, 0.5], True)), u, dt=dt).y
    np.testing.assert_array_equal(y, y2)
    # a discrete system at a block sample_period of 3 base steps
    y3 = run_block(sb.TransferFunction(control.tf([1.0], [1.0, -0.5], 0.3), sample_period=0.3), u, dt=dt).y
    _, ref3 = scipy.signal.dlsim(([1.0], [1.0, -0.5], 0.3), u[::3])
    np.testing.assert_allclose(y3, ref3[np.arange(60) // 3, 0], atol=1e-14)


def test_discrete_tf_with_mismatched_dt_errors(run_block) -> None:
    with pytest.raises(
        sb.ParameterError,
        match=r"block 'blk' \(TransferFunction\): TransferFunction: discrete "
        r"system has dt = 0.2 s but the block runs every 0.1 s; resample it",
    ):
        run_block(sb.TransferFunction(control.tf([1.0], [1.0, -0.5], 0.2)), np.ones(3), dt=0.1)
    with pytest.raises(sb.ParameterError, match=r"discrete system has dt = 0.1 s but the block runs every 0.2 s"):
        run_block(sb.TransferFunction(control.tf([1.0], [1.0, -0.5], 0.1), sample_period=0.2), np.ones(3), dt=0.1)


def test_discrete_tf_with_mismatched_dt_is_a_sample_time_error(run_block) -> None:
    with pytest.raises(sb.SampleTimeError, match="discrete system has dt = 0.2 s"):
        run_block(sb.TransferFunction(control.tf([1.0], [1.0, -0.5], 0.2)), np.ones(3), dt=0.1)


def test_lti_sample_period_continuous(run_block) -> None:
    sys = control.tf([1.0], [0.5, 1.0])
    dt, n = 0.01, 100
    u = rand(n + 1, seed=27)
    y = run_block(sb.TransferFunction(sys, sample_period=4 * dt), u, dt=dt).y
    slow = control.forced_response(control.sample_system(sys, 4 * dt, "zoh"), T=np.arange(26) * 4 * dt, U=u[::4])
    np.testing.assert_allclose(y, slow.outputs[np.arange(n + 1) // 4], atol=1e-12)


def test_bode_magnitude_at_corner_frequency(run_block) -> None:
    M, B, dt = 2.0, 4.0, 1e-3
    wc = B / M
    sys = control.tf([1.0], [M, B])
    # from the block's own discretised matrices
    r = run_block(sb.TransferFunction(sys), np.zeros(2), dt=dt)
    c = r.consts
    dsys = control.ss(c.A[0], c.B[0], c.C[0], c.D[0], dt)
    mag, phase, _ = control.frequency_response(dsys, [wc])
    mag_db = 20 * np.log10(float(np.squeeze(mag)) * B)  # relative to the DC gain 1/B
    assert mag_db == pytest.approx(-3.0103, abs=1e-3)
    # from a simulated sine at w_c: steady-state amplitude ratio 1 / (B sqrt 2), phase -45 deg - wc dt / 2 (zoh)
    n = 20000
    t = np.arange(n + 1) * dt
    y = run_block(sb.TransferFunction(sys), np.sin(wc * t), dt=dt).y
    tail = t > 10.0  # transients decay as exp(-t B/M)
    X = np.column_stack([np.sin(wc * t[tail]), np.cos(wc * t[tail])])
    (a, b), *_ = np.linalg.lstsq(X, y[tail], rcond=None)
    assert math.hypot(a, b) == pytest.approx(1.0 / (B * math.sqrt(2.0)), rel=1e-4)
    assert math.atan2(b, a) == pytest.approx(-math.pi / 4 - wc * dt / 2, abs=1e-5)


def test_lti_construction_errors() -> None:
    with pytest.raises(
        sb.ParameterError, match=r"improper transfer function \(numerator degree 2 > denominator degree 1\)"
    ):
        sb.TransferFunction(control.tf([1.0, 0.0, 0.0], [1.0, 1.0]))
    with pytest.raises(sb.ParameterError, match="improper"):
        sb.StateSpace(control.tf([1.0, 0.0], [1.0]))
    with pytest.raises(sb.ParameterError, match="expected a python-control TransferFunction or StateSpace, got str"):
        sb.TransferFunction("1/(s+1)")
    with pytest.raises(sb.ParameterError, match="StateSpace: method must be one of"):
        sb.StateSpace(control.tf([1.0], [1.0, 1.0]), method="rk4")
    with pytest.raises(sb.ParameterError, match="batched systems must share state, input and output sizes"):
        sb.TransferFunction(sb.Batch([control.tf([1], [1, 1]), control.tf([1], [1, 1, 1])]))
    with pytest.raises(sb.ParameterError, match=r"StateSpace: x0 must have 2 elements \(the number of states\), got 3"):
        sb.StateSpace(control.tf([1.0], [1.0, 1.0, 1.0]), x0=[0.0, 0.0, 0.0])


def test_unspecified_timebase_is_refused() -> None:
    for sys in (control.tf([1.0], [1.0, 1.0], None), control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]], None)):
        with pytest.raises(sb.ParameterError, match=r"unspecified timebase \(dt=None\); use dt=0 for a continuous"):
            sb.StateSpace(sys)


def test_zero_denominator_is_refused() -> None:
    # python-control refuses a zero denominator itself; one set afterwards is caught by the block
    sys = control.tf([1.0], [1.0, 1.0])
    sys.den_array[0, 0] = np.array([0.0])
    with pytest.raises(sb.ParameterError, match="TransferFunction: transfer function has a zero denominator"):
        sb.TransferFunction(sys)


def test_mimo_transfer_function_without_slycot() -> None:
    mimo = control.tf([[[1.0], [1.0]]], [[[1.0, 1.0], [1.0, 2.0]]])
    try:
        control.ss(mimo)
    except NotImplementedError:
        with pytest.raises(
            sb.ParameterError, match="cannot realise this 1x2 transfer function.*pass a control.StateSpace"
        ):
            sb.TransferFunction(mimo)
    else:  # slycot installed: realised like any other
        assert sb.TransferFunction(mimo).inputs["u"].shape == (2,)


def test_lti_parameter_override_errors(run_block) -> None:
    blk = sb.TransferFunction(control.tf([1.0], [1.0, 1.0]))
    # a system that would need feedthrough the block was not built with
    with pytest.raises(
        sb.ParameterError, match=r"block 'blk' \(TransferFunction\): parameter 'sys' has direct feedthrough"
    ):
        run_block(blk, np.ones(3), params={"sys": control.tf([2.0, 1.0], [1.0, 1.0])})
    with pytest.raises(sb.ParameterError, match="parameter 'sys' must keep 1 states, 1 input"):
        run_block(blk, np.ones(3), params={"sys": control.tf([1.0], [1.0, 1.0, 1.0])})
    with pytest.raises(sb.ParameterError, match=r"block 'blk' \(TransferFunction\): x0 must have 1 elements, got 2"):
        run_block(blk, np.ones(3), params={"x0": [0.0, 0.0]})
    # a fitting override is used
    y = run_block(blk, np.ones(3), dt=0.1, params={"sys": control.tf([3.0], [1.0, 1.0])}).y
    np.testing.assert_allclose(y, 3.0 * (1 - np.exp(-np.arange(3) * 0.1)), atol=1e-14)


# ============================================================================
# noise
# ============================================================================
N_NOISE = 200_000


def test_white_noise_statistics(run_block) -> None:
    y = run_block(sb.WhiteNoise(std=2.0, mean=0.5, seed=7), n=N_NOISE - 1).y
    se = 2.0 / math.sqrt(N_NOISE)
    assert abs(y.mean() - 0.5) < 5 * se
    assert abs(y.std() - 2.0) < 5 * 2.0 / math.sqrt(2 * N_NOISE)
    z = (y - 0.5) / 2.0
    assert abs(np.corrcoef(z[1:], z[:-1])[0, 1]) < 0.01  # white: no lag-1 correlation
    assert abs(np.mean(np.abs(z) < 1.0) - 0.682689) < 0.005  # Gaussian
    assert abs(np.mean(z**4) - 3.0) < 0.06


def test_white_noise_reproducible_and_seeded(run_block) -> None:
    a = run_block(sb.WhiteNoise(seed=3), n=1000).y
    b = run_block(sb.WhiteNoise(seed=3), n=1000).y
    c = run_block(sb.WhiteNoise(seed=4), n=1000).y
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    # chunking cannot change a sample: a long run starts with the short one
    long = run_block(sb.WhiteNoise(seed=3), n=20000).y
    np.testing.assert_array_equal(long[:1001], a)


def test_white_noise_streams_of_different_blocks_uncorrelated(run_block) -> None:
    a = run_block(sb.WhiteNoise(seed=1), n=N_NOISE - 1, name="noise_a").y
    b = run_block(sb.WhiteNoise(seed=1), n=N_NOISE - 1, name="noise_b").y
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.01
    v = run_block(sb.WhiteNoise(seed=1, shape=3), n=N_NOISE // 3).y
    cc = np.corrcoef(v.T)
    assert np.all(np.abs(cc[np.triu_indices(3, 1)]) < 0.01)  # elements are independent too


def test_white_noise_batched_seeds_equal_single_runs(run_block) -> None:
    yb = run_block(sb.WhiteNoise(std=1.5, seed=sb.Batch([1, 2, 3]), shape=2), n=500).y
    assert yb.shape == (3, 501, 2)
    for m, seed in enumerate((1, 2, 3)):
        np.testing.assert_array_equal(yb[m], run_block(sb.WhiteNoise(std=1.5, seed=seed, shape=2), n=500).y)
    # an unbatched seed with a batched std: the same stream scaled per member
    ys = run_block(sb.WhiteNoise(std=sb.Batch([1.0, 3.0]), seed=5), n=100).y
    np.testing.assert_allclose(ys[1], 3.0 * ys[0], rtol=1e-15)


def test_white_noise_held_with_sample_period(run_block) -> None:
    dt = 1e-3
    y = run_block(sb.WhiteNoise(seed=9, sample_period=5 * dt), n=99, dt=dt).y
    assert np.all(y.reshape(20, 5) == y[::5, None])  # held between samples
    assert len(np.unique(y[::5])) == 20
    # the held samples are the block's stream, sample by sample
    base = run_block(sb.WhiteNoise(seed=9), n=19, dt=dt).y
    np.testing.assert_array_equal(y[::5], base)


def test_white_noise_errors(run_block) -> None:
    with pytest.raises(sb.ParameterError, match=r"WhiteNoise: parameter 'std' must be >= 0"):
        sb.WhiteNoise(std=-1.0)
    with pytest.raises(
        sb.ParameterError, match=r"WhiteNoise: parameter 'seed' must be a whole number >= 0 \(got -1\.\)"
    ):
        sb.WhiteNoise(seed=-1)
    with pytest.raises(
        sb.ParameterError, match=r"WhiteNoise: parameter 'seed' must be a whole number >= 0 \(got 1\.5\)"
    ):
        sb.WhiteNoise(seed=1.5)
    with pytest.raises(
        sb.ParameterError, match=r"block 'blk' \(WhiteNoise\): seed must be a whole number in \[0, 2\*\*53\)"
    ):
        run_block(sb.WhiteNoise(seed=2.0**53), n=1)
    with pytest.raises(sb.SampleTimeError, match="sample_period 0.0015 s is not an integer multiple"):
        run_block(sb.WhiteNoise(sample_period=1.5e-3), n=1, dt=1e-3)


def test_band_limited_noise_variance(run_block) -> None:
    dt, Ts, power = 1e-3, 4e-3, 0.02
    n_samples = 50_000
    y = run_block(sb.BandLimitedNoise(noise_power=power, sample_period=Ts, seed=11), n=4 * n_samples - 1, dt=dt).y
    assert np.all(y.reshape(-1, 4) == y[::4, None])
    s = y[::4]
    var = power / Ts
    assert abs(s.var() - var) < 5 * var * math.sqrt(2.0 / n_samples)
    assert abs(s.mean()) < 5 * math.sqrt(var / n_samples)
    # batched power: members scale with sqrt(power) (the seed is shared)
    yb = run_block(sb.BandLimitedNoise(noise_power=sb.Batch([1.0, 4.0]), sample_period=0.1), n=20, dt=0.1).y
    np.testing.assert_allclose(yb[1], 2.0 * yb[0], rtol=1e-15)
    np.testing.assert_allclose(yb[0], run_block(sb.WhiteNoise(std=math.sqrt(10.0)), n=20, dt=0.1).y, rtol=1e-15)


def test_band_limited_noise_errors() -> None:
    with pytest.raises(sb.ParameterError, match="BandLimitedNoise: sample_period must be > 0, got 0"):
        sb.BandLimitedNoise(sample_period=0)
    with pytest.raises(sb.ParameterError, match=r"BandLimitedNoise: parameter 'noise_power' must be >= 0"):
        sb.BandLimitedNoise(noise_power=-1.0)


# ============================================================================
# Function
# ============================================================================
def test_function_with_params_and_time(run_block) -> None:
    dt = 0.1
    f = sb.Function(
        lambda t, u, *, k, b: k * u + b + t, inputs={"u": 2}, outputs={"y": 2}, params={"k": 3.0, "b": [1.0, -1.0]}
    )
    u = rand(11, 2, seed=28)
    y = run_block(f, u, dt=dt).y
    t = np.arange(11) * dt
    np.testing.assert_allclose(y, 3.0 * u + np.array([1.0, -1.0]) + t[:, None], atol=1e-14)
    # parameters are overridable like any block's
    y2 = run_block(f, u, dt=dt, params={"k": -1.0}).y
    np.testing.assert_allclose(y2, -u + np.array([1.0, -1.0]) + t[:, None], atol=1e-14)


def test_function_multiple_outputs_and_feedthrough(run_block) -> None:
    def polar(t, x, y):
        return np.hypot(x, y), np.arctan2(y, x)

    f = sb.Function(polar, inputs={"x": (), "y": ()}, outputs={"r": (), "phi": ()})
    assert all(p.feedthrough == (sb.ALL_INPUTS,) for p in f.outputs.values())
    x, y = rand(2, 15, seed=29)
    r = run_block(f, {"x": x, "y": y})
    np.testing.assert_allclose(r["r"], np.hypot(x, y))
    np.testing.assert_allclose(r["phi"], np.arctan2(y, x))
    assert (
        sb.Function(polar, inputs={"x": (), "y": ()}, outputs={"r": ()}, feedthrough=False).feedthrough_inputs()
        == set()
    )
    part = sb.Function(polar, inputs={"x": (), "y": ()}, outputs={"r": ()}, feedthrough=["y"])
    assert part.feedthrough_inputs() == {"y"}


def test_function_without_inputs(run_block) -> None:
    f = sb.Function(lambda t, *, a: a * np.full((1,), t) ** 2, outputs={"y": ()}, params={"a": 2.0})
    np.testing.assert_allclose(run_block(f, n=10, dt=0.1).y, 2.0 * (np.arange(11) * 0.1) ** 2, atol=1e-14)


def test_function_errors(run_block) -> None:
    with pytest.raises(TypeError, match="Function: fn must be callable, got int"):
        sb.Function(3, outputs={"y": ()})
    with pytest.raises(ValueError, match="Function: declare at least one output"):
        sb.Function(lambda t: t, outputs={})
    with pytest.raises(
        ValueError, match=r"Function: feedthrough names unknown input\(s\) \['v'\]; the inputs are \['u'\]"
    ):
        sb.Function(lambda t, u: u, inputs={"u": ()}, outputs={"y": ()}, feedthrough=["v"])
    with pytest.raises(sb.ParameterError, match="parameter 'k' contains NaN"):
        sb.Function(lambda t, u, k: u, inputs={"u": ()}, outputs={"y": ()}, params={"k": np.nan})
    # the most common mistake: returning one value instead of one per batch member
    bad = sb.Function(lambda t, u: float(u[0]), inputs={"u": ()}, outputs={"y": ()})
    with pytest.raises(sb.DiagramError, match=r"output 'blk.y' returned shape \(\)"):
        run_block(bad, np.ones(3))

    def fail_late(t, u):
        if t > 0.15:
            raise RuntimeError("nope")
        return u

    boom = sb.Function(fail_late, inputs={"u": ()}, outputs={"y": ()})
    with pytest.raises(sb.SimulationError, match=r"block 'blk' \(Function\) raised RuntimeError: nope at tick 2"):
        run_block(boom, np.ones(4), dt=0.1)


# ============================================================================
# parameter shapes: a scalar or the signal's shape, checked where the block is built
# ============================================================================
@pytest.mark.parametrize(
    ("make", "who", "param", "pshape", "shape"),
    [
        (lambda: sb.Ramp(slope=[1.0, 2.0]), "Ramp", "slope", (2,), ()),
        (lambda: sb.Sine(amplitude=[1.0, 2.0]), "Sine", "amplitude", (2,), ()),
        (lambda: sb.Chirp(f1=[1.0, 2.0]), "Chirp", "f1", (2,), ()),
        (lambda: sb.Saturation(lower=[-1.0, -1.0, -1.0], shape=2), "Saturation", "lower", (3,), (2,)),
        (lambda: sb.DeadZone(end=[1.0, 1.0], shape=3), "DeadZone", "end", (2,), (3,)),
        (lambda: sb.Quantizer([0.1, 0.2]), "Quantizer", "interval", (2,), ()),
        (lambda: sb.Integrator(x0=[1.0, 2.0], shape=3), "Integrator", "x0", (2,), (3,)),
        (lambda: sb.UnitDelay(x0=[1.0, 2.0], shape=3), "UnitDelay", "x0", (2,), (3,)),
        (lambda: sb.RateLimiter(x0=[1.0, 2.0], shape=3), "RateLimiter", "x0", (2,), (3,)),
        (lambda: sb.RateLimiter(rising=sb.Batch([[1.0, 2.0]]), shape=3), "RateLimiter", "rising", (2,), (3,)),
        (lambda: sb.WhiteNoise(mean=[1.0, 2.0]), "WhiteNoise", "mean", (2,), ()),
        (lambda: sb.WhiteNoise(std=[[1.0, 2.0]], shape=2), "WhiteNoise", "std", (1, 2), (2,)),
        (lambda: sb.BandLimitedNoise(noise_power=[1.0, 2.0], shape=3), "BandLimitedNoise", "noise_power", (2,), (3,)),
    ],
)
def test_parameter_shape_must_fit_the_signal(make, who: str, param: str, pshape: tuple, shape: tuple) -> None:
    msg = f"{who}: parameter '{param}' of shape {pshape} does not fit the signal shape {shape}"
    with pytest.raises(sb.ParameterError, match=re.escape(msg)):
        make()


def test_parameter_of_the_signal_shape_is_elementwise(run_block) -> None:
    u = np.tile([[0.34, -0.34]], (3, 1))
    np.testing.assert_allclose(run_block(sb.Quantizer([0.1, 0.2], shape=2), u).y, np.tile([[0.3, -0.4]], (3, 1)))
    y = run_block(sb.DeadZone(start=[-1.0, -0.1], end=[0.1, 1.0], shape=2), u).y
    np.testing.assert_allclose(y, np.tile([[0.24, -0.24]], (3, 1)))
    y = run_block(sb.WhiteNoise(std=[1.0, 0.0], mean=[0.0, 5.0], shape=2), n=50).y
    assert np.all(y[:, 1] == 5.0) and y[:, 0].std() > 0.5
    y = run_block(sb.RateLimiter(rising=[1.0, 2.0], falling=-1.0, shape=2), np.ones((3, 2)), dt=0.1).y
    np.testing.assert_allclose(y, [[0.1, 0.2], [0.2, 0.4], [0.3, 0.6]])


# ============================================================================
# batched parameters equal the N single runs, bit for bit
# ============================================================================
def _tf(*den: float) -> control.TransferFunction:
    return control.tf([den[-1]], list(den))


BATCH_CASES = {  # id: (block factory taking the parameter value, per-member values, input shape)
    "gain_scalar": (lambda k: sb.Gain(k), [0.5, -2.0, 3.0], ()),
    "gain_vector": (lambda k: sb.Gain(k), [[1.0, 2.0], [0.1, -0.3], [7.0, 1e-3]], (2,)),
    "gain_matrix": (lambda k: sb.Gain(k), [rand(3, 2, seed=s) for s in (1, 2, 3)], (2,)),
    "tf_first_order": (lambda s: sb.TransferFunction(s), [_tf(0.5, 1.0), _tf(2.0, 1.0), _tf(1.0, 3.0)], ()),
    "tf_second_order": (lambda s: sb.TransferFunction(s), [_tf(1.0, 0.4, 4.0), _tf(1.0, 2.0, 9.0)], ()),
    "tf_tustin": (lambda s: sb.TransferFunction(s, method="tustin"), [_tf(1.0, 1.0, 1.0), _tf(1.0, 3.0, 2.0)], ()),
    "integrator_fe": (lambda g: sb.Integrator(gain=g), [1.0, 2.5, -0.1], ()),
    "integrator_be": (lambda g: sb.Integrator(gain=g, method="backward_euler"), [1.0, 2.5, -0.1], ()),
    "integrator_tr": (lambda g: sb.Integrator(gain=g, method="trapezoidal", shape=2), [1.0, 2.5, -0.1], (2,)),
    "integrator_x0": (lambda x: sb.Integrator(x0=x, method="trapezoidal"), [0.0, 1.0, -4.0], ()),
    "ss_x0": (lambda x: sb.StateSpace(_tf(1.0, 0.4, 4.0), x0=x), [[0.0, 0.0], [1.0, -1.0], [0.5, 2.0]], ()),
    "unit_delay_x0": (lambda x: sb.UnitDelay(x0=x), [0.0, 1.0, -4.0], ()),
    "rate_limiter": (lambda r: sb.RateLimiter(rising=r), [0.5, 2.0, 10.0], ()),
    "saturation": (lambda h: sb.Saturation(-0.5, h), [0.0, 0.3, 2.0], ()),
    "dead_zone": (lambda e: sb.DeadZone(-0.5, e), [0.0, 0.3, 2.0], ()),
    "quantizer": (lambda q: sb.Quantizer(q), [0.1, 0.25, 1.0], ()),
    "function": (
        lambda k: sb.Function(lambda t, u, k: np.sin(k * u), inputs={"u": ()}, outputs={"y": ()}, params={"k": k}),
        [0.5, 1.0, 3.0],
        (),
    ),
}


@pytest.mark.parametrize("case", list(BATCH_CASES))
def test_batched_parameter_equals_single_runs(run_block, case: str) -> None:
    make, values, shape = BATCH_CASES[case]
    u = rand(301, *shape, seed=30)
    batched = run_block(make(sb.Batch(values)), u, dt=0.01).y
    out_shape = make(values[0]).outputs["y"].shape
    assert batched.shape == (len(values), 301, *out_shape)
    for m, v in enumerate(values):
        np.testing.assert_array_equal(batched[m], run_block(make(v), u, dt=0.01).y)


@pytest.mark.parametrize("name", ["gain", "transfer_function", "integrator"])
def test_batched_parameter_override_equals_single_runs(run_block, name: str) -> None:
    # a Batch given at run time through params= instead of to the constructor
    make, param, values = {
        "gain": (lambda: sb.Gain(1.0), "k", [0.5, -2.0, 3.0]),
        "transfer_function": (
            lambda: sb.TransferFunction(_tf(1.0, 0.4, 4.0)),
            "sys",
            [_tf(1.0, 0.4, 4.0), _tf(1.0, 2.0, 9.0), _tf(1.0, 0.1, 1.0)],
        ),
        "integrator": (lambda: sb.Integrator(method="trapezoidal"), "gain", [1.0, 2.5, -0.1]),
    }[name]
    u = rand(201, seed=31)
    batched = run_block(make(), u, dt=0.01, params={param: sb.Batch(values)}).y
    for m, v in enumerate(values):
        np.testing.assert_array_equal(batched[m], run_block(make(), u, dt=0.01, params={param: v}).y)


def test_batched_inputs_equal_single_runs(run_block) -> None:
    # batched signals (not parameters) through stateful blocks
    u = rand(3, 101, seed=32)
    for make in (
        lambda: sb.TransferFunction(_tf(1.0, 0.4, 4.0)),
        lambda: sb.RateLimiter(rising=3.0),
        lambda: sb.Integrator(method="trapezoidal"),
    ):
        batched = run_block(make(), u, dt=0.01).y
        for m in range(3):
            np.testing.assert_array_equal(batched[m], run_block(make(), u[m], dt=0.01).y)
