"""Parameters live in the Context: tunable ones change between ticks and runs, structural ones are refused."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks import cgen


class _CountingGain(sb.Gain):
    """A gain that counts its setup() calls (the constants must be derived once per change, never per tick)."""

    calls = 0

    def setup(self, p, n_batch, dt):
        type(self).calls += 1
        return super().setup(p, n_batch, dt)


cgen.register(_CountingGain)(cgen.emitter_for(sb.Gain(1.0)))  # a Gain's C, for the C stepper


def _gain_loop(gain: sb.Block) -> sb.Diagram:
    d = sb.Diagram("gain_loop", dt=1e-3)
    d.add("k", gain)
    d.add("x", sb.Integrator(method="forward_euler"))
    d.export_input("u", "k")
    d.connect("k", "x")
    d.export_output("y", "k")
    d.export_output("x", "x")
    return d


@pytest.mark.parametrize("executor", ["python", "c"])
def test_a_tunable_gain_changes_between_ticks_and_its_constants_are_derived_once(executor: str) -> None:
    _CountingGain.calls = 0
    st = _gain_loop(_CountingGain(2.0)).compile().stepper(executor=executor)
    jy, jx = st.signal_index("y"), st.signal_index("x")
    calls = _CountingGain.calls
    u = [np.cos(0.01 * k) for k in range(400)]
    ys, xs = [], []
    for k in range(400):
        if k == 200:
            st.set_param("k.k", 5.0)
        st.step([u[k]])
        ys.append(float(st.signal(jy)))
        xs.append(float(st.signal(jx)))
    gains = np.where(np.arange(400) < 200, 2.0, 5.0)
    np.testing.assert_allclose(ys, gains * u, rtol=0, atol=1e-15)
    # forward Euler: x[k] = dt * sum_{i<k} y[i]
    np.testing.assert_allclose(xs, 1e-3 * np.concatenate(([0.0], np.cumsum(gains * u)[:-1])), rtol=1e-13, atol=1e-15)
    assert _CountingGain.calls == calls + 1  # one setup for the change, none per tick
    assert st.get_param("k.k") == 5.0


@pytest.mark.parametrize("executor", ["python", "c"])
def test_a_parameter_change_keeps_the_state_and_uses_the_new_discretisation(executor: str) -> None:
    # an LTI block's coefficients are not numeric parameters: retune through a Gain in front of a first-order lag
    d = sb.Diagram("retuned_lag", dt=1e-3)
    d.add("k", sb.Gain(1.0))
    d.add("z", sb.StateSpace(control.ss([[0.9]], [[0.1]], [[1.0]], [[0.0]], 1e-3)))
    d.export_input("u", "k")
    d.connect("k", "z")
    d.export_output("y", "z")
    st = d.compile().stepper(executor=executor)
    j = st.signal_index("y")
    x, ys, want = 0.0, [], []
    for k in range(300):
        kk = 1.0 if k < 150 else 3.0
        if k == 150:
            st.set_param("k.k", 3.0)
        st.step([1.0])
        ys.append(float(st.signal(j)))
        want.append(x)
        x = 0.9 * x + 0.1 * kk
    np.testing.assert_allclose(ys, want, rtol=1e-13, atol=1e-15)


def test_a_structural_parameter_is_refused_during_a_run_naming_block_and_parameter() -> None:
    d = sb.Diagram("noisy", dt=1e-3)
    d.add("n", sb.WhiteNoise(std=1.0, seed=3))
    d.add("k", sb.Gain(1.0))
    d.connect("n", "k")
    d.export_output("y", "k")
    for executor in ("python", "c"):
        st = d.compile().stepper(executor=executor)
        st.step([])
        with pytest.raises(sb.ParameterError, match=r"block 'n' \(WhiteNoise\): parameter 'seed' is structural"):
            st.set_param("n.seed", 4)
        with pytest.raises(sb.ParameterError, match=r"parameter 'k' has shape \(\) in this run; got \(3,\)"):
            st.set_param("k.k", [1.0, 2.0, 3.0])
        with pytest.raises(sb.ParameterError, match=r"block 'k' \(Gain\) has no parameter 'kk'"):
            st.set_param("k.kk", 1.0)
        with pytest.raises(sb.ParameterError, match="contains NaN"):
            st.set_param("k.k", math.nan)
        assert st.get_param("k.k") == 1.0  # a refused change leaves the run as it was


def test_a_source_parameter_change_reaches_the_precomputed_source_tables() -> None:
    d = sb.Diagram("const", dt=1e-3)
    d.add("c", sb.Constant(1.0))
    d.add("k", sb.Gain(1.0))
    d.connect("c", "k")
    d.export_output("y", "k")
    st = d.compile().stepper(chunk=1000)
    j = st.signal_index("y")
    st.step([])
    st.set_param("c.value", 7.0)
    st.step([])
    assert float(st.signal(j)) == 7.0


def test_runs_with_other_parameters_reuse_the_compiled_diagram_and_the_library() -> None:
    d = _gain_loop(sb.Gain(2.0))
    cd = d.compile()
    a = d.simulate(0.2, inputs={"u": 1.0}, params={"k.k": 3.0}, log=["x"], mode="compiled")
    b = d.simulate(0.2, inputs={"u": 1.0}, params={"k.k": 4.0}, log=["x"], mode="compiled")
    assert d.compile() is cd
    assert b.meta["compile_cache"] == "hit" and b.meta["codegen_time_s"] >= 0.0
    np.testing.assert_allclose(a["x"][-1], 3.0 * 0.2, rtol=1e-12)
    np.testing.assert_allclose(b["x"][-1], 4.0 * 0.2, rtol=1e-12)


@pytest.mark.parametrize("executor", ["python", "c"])
def test_snapshot_and_restore_bring_back_states_and_parameters(executor: str) -> None:
    st = _gain_loop(sb.Gain(2.0)).compile().stepper(executor=executor)
    jx = st.signal_index("x")
    for _ in range(10):
        st.step([1.0])
    snap = st.snapshot()
    st.set_param("k.k", 9.0)
    for _ in range(10):
        st.step([1.0])
    st.restore(snap)
    assert st.get_param("k.k") == 2.0
    for _ in range(10):
        st.step([1.0])
    # x at tick 19 (outputs of the 20th step): 19 steps of dt * 2 * 1
    np.testing.assert_allclose(float(st.signal(jx)), 19 * 2e-3, rtol=1e-13)


def test_a_batched_run_takes_a_batch_of_the_right_size() -> None:
    cd = _gain_loop(sb.Gain(2.0)).compile()
    ctx = cd.create_context({"k.k": sb.Batch([1.0, 2.0, 3.0])})
    cd.set_parameter(ctx, "k.k", sb.Batch([4.0, 5.0, 6.0]))
    np.testing.assert_array_equal(ctx.params["k"]["k"].values, [4.0, 5.0, 6.0])
    with pytest.raises(sb.BatchSizeError, match="a batch of 2 for a run of 3"):
        cd.set_parameter(ctx, "k.k", sb.Batch([1.0, 2.0]))
