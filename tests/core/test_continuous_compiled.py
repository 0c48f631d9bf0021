"""Continuous states in the generated C: compiled runs and the C stepper against the interpreter.

The generated solver repeats the stage arithmetic of ``core/continuous.py`` operation by operation, so
compiled and interpreted runs agree to 1e-12 (in practice bit for bit); the test also checks a few
runs against closed forms so that an error shared by both executors would show.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.cgen import CodegenError
from shad_blocks.cgen.stepper import CStepper

TOL = 1e-12
SOLVERS = ("ode1", "ode2", "ode4")
A = np.array([[0.0, 1.0], [-4.0, -0.4]])  # the lightly damped oscillator of test_continuous.py
X0 = np.array([1.0, 0.0])


def _oscillator(dt: float) -> sb.Diagram:
    d = sb.Diagram("oscillator", dt=dt)
    d.add("zero", sb.Constant(0.0))
    d.add("osc", sb.StateSpace(control.ss(A, [[0.0], [1.0]], np.eye(2), np.zeros((2, 1))), method="continuous", x0=X0))
    d.connect("zero", "osc")
    return d


def _loop(w: float = 2.0, gain: object = 1.0) -> sb.Diagram:
    # x'' = -w^2 x as Integrator -> Integrator -> Gain -> back: the Gain runs at every minor step
    d = sb.Diagram("loop", dt=0.01)
    d.add("v", sb.Integrator(x0=0.0, gain=gain, method="continuous"))
    d.add("x", sb.Integrator(x0=1.0, method="continuous"))
    d.add("k", sb.Gain(-(w**2)))
    d.connect("v", "x")
    d.connect("x", "k")
    d.connect("k", "v")
    return d


def _both(d: sb.Diagram, t_end: float, solver: str, **kw: object) -> tuple[sb.Results, sb.Results]:
    a = d.simulate(t_end, solver=solver, mode="interpreted", **kw)
    b = d.simulate(t_end, solver=solver, mode="compiled", **kw)
    assert b.meta["mode"] == "compiled" and b.meta["solver"] == solver
    return a, b


def _close(a: sb.Results, b: sb.Results, names: list[str]) -> None:
    for name in names:
        assert np.asarray(a[name]).shape == np.asarray(b[name]).shape, name
        np.testing.assert_allclose(b[name], a[name], rtol=0, atol=TOL, err_msg=name)


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_oscillator_compiled_equals_interpreted(solver: str) -> None:
    a, b = _both(_oscillator(0.01), 5.0, solver)
    _close(a, b, ["osc"])
    # and both follow the exact solution to the solver's order (ode1 loosely: its error is O(dt))
    t = b.t
    exact = np.array([_expm(A * tk) @ X0 for tk in t])
    bound = {"ode1": 0.2, "ode2": 2e-3, "ode4": 1e-7}[solver]
    assert np.max(np.abs(b["osc"] - exact)) < bound


def _expm(M: np.ndarray) -> np.ndarray:
    import scipy.linalg

    return np.asarray(scipy.linalg.expm(M))


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_integrator_gain_integrator_loop_compiled_equals_interpreted(solver: str) -> None:
    w = 2.0
    a, b = _both(_loop(w), 3.0, solver)
    _close(a, b, ["x", "v", "k"])
    # one step of the solver on x'' = -w^2 x is multiplication by R(dt A), R the stability polynomial
    z = 0.01 * np.array([[0.0, 1.0], [-(w**2), 0.0]])  # state (x, v)
    R = {
        "ode1": np.eye(2) + z,
        "ode2": np.eye(2) + z + z @ z / 2,
        "ode4": np.eye(2) + z + z @ z / 2 + z @ z @ z / 6 + z @ z @ z @ z / 24,
    }[solver]
    s, want = np.array([1.0, 0.0]), []
    for _ in range(len(b.t)):
        want.append(s[0])
        s = R @ s
    np.testing.assert_allclose(b["x"], want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_mixed_discrete_continuous_diagram_compiled_equals_interpreted(solver: str) -> None:
    # a sampled PI controller (every 5 ticks, held) on a continuous plant with feedthrough (D != 0),
    # a sine reference, a discrete transfer function beside the continuous one
    d = sb.Diagram("mixed", dt=0.002)
    d.add("ref", sb.Sine(amplitude=1.0, frequency=0.7))
    d.add("err", sb.Sum("+-"))
    d.add("ctl", sb.TransferFunction(control.tf([2.0, 3.0], [1.0, 0.0]), sample_period=0.01))
    d.add("plant", sb.TransferFunction(control.tf([1.0, 1.0], [1.0, 3.0, 2.0]), method="continuous"))
    d.add("lead", sb.TransferFunction(control.tf([1.0, 2.0], [1.0, 5.0]), method="continuous"))
    d.add("sat", sb.Saturation(-0.2, 0.2))
    d.add("pos", sb.Integrator(x0=0.1, method="continuous"))
    d.add("filt", sb.TransferFunction(control.tf([1.0], [0.05, 1.0])))  # zoh-discretised
    d.connect("ref", "err.u1")
    d.connect("pos", "err.u2")
    d.connect("err", "ctl")
    d.connect("ctl", "plant")
    d.connect("plant", "lead")
    d.connect("lead", "sat")
    d.connect("sat", "pos")
    d.connect("pos", "filt")
    plan = d.compile().plan
    assert {e.path for e in plan.minor_entries} >= {"plant", "lead", "sat", "pos"}
    assert "ctl" not in {e.path for e in plan.minor_entries}
    a, b = _both(d, 4.0, solver)
    _close(a, b, ["ctl", "plant", "lead", "sat", "pos", "filt", "err"])
    assert np.ptp(b["pos"]) > 0.15 and np.max(np.abs(b["sat"])) == 0.2  # the run went somewhere


def test_a_batch_compiled_equals_interpreted_and_the_single_runs() -> None:
    gains = [0.5, 1.0, 2.0]
    a, b = _both(_loop(gain=sb.Batch(gains)), 2.0, "ode4")
    _close(a, b, ["x", "v"])
    assert b["x"].shape == (3, len(b.t))
    for i, g in enumerate(gains):
        single = _loop(gain=g).simulate(2.0, solver="ode4", mode="compiled")
        np.testing.assert_array_equal(b["x"][i], single["x"])


def test_the_c_stepper_equals_the_python_stepper_on_a_continuous_diagram() -> None:
    d = _loop()
    plan = d.compile().plan
    for solver in ("ode2", "ode4"):
        py = d.compile().stepper(solver=solver)
        cs = d.compile().stepper(executor="c", solver=solver)
        assert isinstance(cs, CStepper)
        jp, jc = py.signal_index("x"), cs.signal_index("x")
        got_py, got_c = [], []
        for k in range(200):
            if k == 100:
                snap = cs.snapshot()
            py.step([])
            cs.step([])
            got_py.append(py.signal(jp).copy())
            got_c.append(cs.signal(jc).copy())
        np.testing.assert_allclose(np.array(got_c), np.array(got_py), rtol=0, atol=TOL)
        ref = d.simulate(1.99, solver=solver, mode="interpreted")["x"]
        np.testing.assert_allclose(np.array(got_c).reshape(-1), ref, rtol=0, atol=TOL)
        cs.restore(snap)  # the snapshot holds the continuous states too
        cs.step([])
        np.testing.assert_allclose(cs.signal(jc), got_py[100], rtol=0, atol=TOL)
    # the solver reaches the C stepper: ode1 and ode4 differ
    c1 = CStepper(plan, solver="ode1")
    c4 = CStepper(plan, solver="ode4")
    for _ in range(3):
        c1.step([])
        c4.step([])
    assert abs(float(c1.signal(jc)) - float(c4.signal(jc))) > 1e-6


def test_a_variable_step_solver_runs_interpreted_with_the_reason() -> None:
    d = _oscillator(0.01)
    res = d.simulate(1.0, solver="dopri5")  # auto: falls back to the interpreter
    assert res.meta["mode"] == "interpreted"
    assert "solver='dopri5' is variable-step" in res.meta["fallback_reason"]
    assert "block 'osc' (StateSpace)" in res.meta["fallback_reason"]
    with pytest.raises(CodegenError, match=r"solver='dopri5' is variable-step; the generated C .*\(block 'osc'"):
        d.simulate(1.0, solver="dopri5", mode="compiled")
    with pytest.raises(sb.ParameterError, match="variable-step, but a per-tick stepper"):
        CStepper(d.compile().plan, solver="dopri5")


def test_auto_compiles_a_fixed_step_continuous_diagram_and_runs_an_ode_block_interpreted() -> None:
    res = _oscillator(0.01).simulate(0.1)
    assert res.meta["mode"] == "compiled" and res.meta["solver"] == "ode4"
    d = sb.Diagram("ode", dt=0.01)
    d.add("x", sb.ODE(lambda t, x: -x, x0=[1.0]))
    res = d.simulate(0.1)
    assert res.meta["mode"] == "interpreted"
    assert "no C emitter for block 'x' (ODE)" in res.meta["mode_reason"]
